"""Evaluation outputs: results.json, the paper's Table III side by side with ours, and plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from biro_model import curves
from biro_model.atomic import atomic_path, write_json, write_text
from biro_model.errors import ConfigError
from biro_model.terrain_spec import parse_terrain

# The paper's Table III (diffusion policy on Stoch BiRo): per speed and terrain kind.
PAPER_TABLE = {
    1.0: {
        "flat": "ok",
        "slope": "up to 18.4 deg",
        "rough": "20 s",
        "rough_slope": "up to 13.0 deg (25 s)",
        "steps": "ok",
        "discrete": "25 s",
    },
    0.3: {
        "flat": "ok",
        "slope": "up to 16.7 deg",
        "rough": "ok",
        "rough_slope": "fail",
        "steps": "fail",
        "discrete": "ok",
    },
}
KINDS = ("flat", "slope", "rough", "rough_slope", "steps", "discrete")


def _num(value: float | None) -> str:
    """A table entry: three decimals, or n/a for a missing value (no speed before the warm-up)."""
    return "n/a" if value is None else f"{value:.3f}"


def _or_nan(value: float | None) -> float:
    return np.nan if value is None else value


def write_outputs(results: dict, out: str | Path) -> dict[str, Path]:
    """results.json, table.md and results.png in ``out`` (each written atomically)."""
    out = Path(out)
    paths = {"results": out / "results.json", "table": out / "table.md", "plot": out / "results.png"}
    write_json(paths["results"], results)
    write_text(paths["table"], table_markdown(results))
    plot_results(results, paths["plot"])
    return paths


def parse_sweep_top(text: str) -> float:
    from eval.evaluate import parse_sweep

    return float(parse_sweep(text)[2][-1])


def _read_results(path: Path) -> dict:
    if not path.exists():
        raise ConfigError(f"{path}: no such results file")
    try:
        results = json.loads(path.read_text())
        results["config"], results["cells"]
    except (json.JSONDecodeError, KeyError, TypeError) as error:
        raise ConfigError(f"{path}: not an eval results.json ({error})") from error
    return results


def robustness_results(paths: list[str | Path]) -> list[dict] | None:
    """The files read, where every one is a ``birodiff robustness`` result (rows and a summary);
    None where none is; a mix of the two kinds is refused."""
    read = []
    for path in map(Path, paths):
        if not path.exists():
            raise ConfigError(f"{path}: no such results file")
        try:
            read.append(json.loads(path.read_text()))
        except json.JSONDecodeError as error:
            raise ConfigError(f"{path}: not a results.json ({error})") from error
    kinds = ["summary" in r and "rows" in r for r in read]
    if any(kinds) and not all(kinds):
        raise ConfigError("report: robustness and eval results do not mix; give one kind")
    return read if all(kinds) else None


def _check_protocol(keys: tuple[str, ...], reference: tuple[Path, dict], path: Path, config: dict) -> None:
    """A table that mixes, say, 60-s and 10-s cells would read as one measurement."""
    for key in keys:
        if config.get(key) != reference[1].get(key):
            raise ConfigError(
                f"{path}: config {key!r} is {config.get(key)!r}, but {reference[0]} has "
                f"{reference[1].get(key)!r}: only results of one protocol combine"
            )


def _cell_key(row: dict) -> tuple[str, str, float]:
    return row["controller"], row["terrain"], row["speed"]


def combine_results(paths: list[str | Path]) -> dict:
    """Several ``eval`` results.json files of the same protocol -> one results dict.

    The protocol (episodes, duration, seed, perturbations, warm-up) must agree. A (controller,
    terrain, speed) cell measured twice keeps the later file's cell and episodes (re-measuring a
    controller replaces its rows). Draws of other episode seeds add up with ``pool_results``.
    """
    if not paths:
        raise ConfigError("report: expected at least one results.json")
    protocol_keys = ("episodes", "duration", "seed", "perturb", "warmup_s")
    combined: dict = {"config": {}, "commands": []}
    reference: tuple[Path, dict] | None = None
    cells: dict = {}
    sweeps: dict = {}
    episodes: dict = {}
    for path in map(Path, paths):
        results = _read_results(path)
        if reference is None:
            reference, combined["config"] = (path, results["config"]), dict(results["config"])
        _check_protocol(protocol_keys, reference, path, results["config"])
        for c in results["cells"]:
            cells[_cell_key(c)] = c
            episodes[_cell_key(c)] = []
        for e in results.get("episodes", []):
            episodes.setdefault(_cell_key(e), []).append(e)
        for sw in results.get("sweeps", []):
            sweeps[(sw["controller"], sw.get("kind"), sw["speed"])] = sw
        # An eval file has one command; a combined one (report's own output) lists its sources'.
        combined["commands"] += results.get("commands", [results.get("command", str(path))])
    combined["cells"] = list(cells.values())
    combined["episodes"] = [e for key in cells for e in episodes.get(key, [])]
    combined["sweeps"] = list(sweeps.values())
    return _with_cells_listed(combined)


def pool_results(paths: list[str | Path]) -> dict:
    """Draws of one protocol that differ in their episode seeds (``eval --seed 0``, ``--seed 10``,
    ...) -> one results dict whose cells hold the episodes of every draw, their metrics computed
    over all of them (``cell_metrics``), with ``walked`` (episodes that lasted the whole duration)
    and ``walked_per_draw`` (in the order of ``paths``). An episode seed met twice in a cell is
    refused: the same draw given twice would count twice. A sweep keeps its hardest value over the
    draws as the lowest of them (every draw survived it), with ``hardest_per_draw``."""
    from eval.evaluate import cell_metrics

    if not paths:
        raise ConfigError("report: expected at least one results.json")
    protocol_keys = ("duration", "perturb", "warmup_s")
    pooled: dict = {"config": {}, "commands": []}
    reference: tuple[Path, dict] | None = None
    episodes: dict = {}
    walked: dict = {}
    seen: dict = {}  # cell -> {episode seed: the file it came from}
    sweeps: dict = {}
    draw_seeds = []
    for path in map(Path, paths):
        results = _read_results(path)
        if reference is None:
            reference, pooled["config"] = (path, results["config"]), dict(results["config"])
        _check_protocol(protocol_keys, reference, path, results["config"])
        draw_seeds.append(results["config"].get("seed"))
        rows: dict = {}
        for e in results.get("episodes", []):
            rows.setdefault(_cell_key(e), []).append(e)
        for c in results["cells"]:
            key = _cell_key(c)
            if not rows.get(key):
                raise ConfigError(f"{path}: cell {_cell_name(key)} has no episode rows to pool")
            for e in rows[key]:
                if e["seed"] in seen.setdefault(key, {}):
                    raise ConfigError(
                        f"{path}: cell {_cell_name(key)} episode seed {e['seed']} is already in "
                        f"{seen[key][e['seed']]}: a draw counts once (give each --seed once)"
                    )
                seen[key][e["seed"]] = path
            episodes.setdefault(key, []).extend(rows[key])
            walked.setdefault(key, []).append(sum(bool(e["survived"]) for e in rows[key]))
        for sw in results.get("sweeps", []):
            sweeps.setdefault((sw["controller"], sw.get("kind"), sw["speed"]), []).append(sw)
        pooled["commands"] += results.get("commands", [results.get("command", str(path))])
    pooled["cells"] = [
        {
            "controller": k[0],
            "terrain": k[1],
            "speed": k[2],
            **cell_metrics(rows),
            "walked": sum(walked[k]),
            "walked_per_draw": walked[k],
        }
        for k, rows in episodes.items()
    ]
    pooled["episodes"] = [e for rows in episodes.values() for e in rows]
    pooled["sweeps"] = [_pooled_sweep(draws) for draws in sweeps.values()]
    totals = sorted({c["episodes"] for c in pooled["cells"]})
    pooled["config"].update(
        episodes=totals[0] if len(totals) == 1 else totals,
        seed=list(dict.fromkeys(draw_seeds)),  # the draws' first episode seeds
        draws=max(len(counts) for counts in walked.values()),
    )
    return _with_cells_listed(pooled)


def _pooled_sweep(draws: list[dict]) -> dict:
    hardest = [d["hardest_survived"] for d in draws]
    lowest = min(draws, key=lambda d: -np.inf if d["hardest_survived"] is None else d["hardest_survived"])
    return {**lowest, "hardest_per_draw": hardest}


def _cell_name(key: tuple[str, str, float]) -> str:
    return f"{key[0]} {key[1]} @ {key[2]:g} m/s"


def _with_cells_listed(results: dict) -> dict:
    results["config"]["terrains"] = list(dict.fromkeys(c["terrain"] for c in results["cells"]))
    results["config"]["speeds"] = sorted({c["speed"] for c in results["cells"]})
    return results


def _ours(cells: list[dict], controller: str, kind: str, speed: float, sweeps: dict | None) -> str:
    if sweeps and (controller, kind, speed) in sweeps:
        found = sweeps[(controller, kind, speed)]
        best, tried = found["hardest_survived"], [t["value"] for t in found.get("tried", [])]
        if best is None:
            return (f"fails at {tried[0]:g} deg" if tried else "fail") + _per_draw(found)
        top = "sweep" in found and best >= parse_sweep_top(found["sweep"])
        return f"up to {best:g} deg" + (" (top of the sweep)" if top else "") + _per_draw(found)
    rows = [
        c
        for c in cells
        if c["controller"] == controller and c["speed"] == speed and parse_terrain(c["terrain"]).kind == kind
    ]
    if not rows:
        return "-"
    parts = []
    for c in rows:
        label = "ok" if c["success_rate"] == 1.0 else f"{c['success_rate']:.0%}, mean {c['survival_mean_s']:.0f} s"
        spec = parse_terrain(c["terrain"])
        parts.append(label if kind in ("flat", "rough", "steps", "discrete") else f"{spec.deg:g} deg: {label}")
    return "; ".join(parts)


def _per_draw(sweep: dict) -> str:
    """A pooled sweep: every draw's hardest value (its label is the lowest of them)."""
    hardest = sweep.get("hardest_per_draw", [])
    if len(hardest) < 2:
        return ""
    if len(set(hardest)) == 1:
        return f" (each of {len(hardest)} draws)"
    return " (per draw: " + ", ".join("fails" if h is None else f"{h:g}" for h in hardest) + ")"


def _walked(cell: dict) -> str:
    """Episodes that lasted the whole duration, of the cell's; a pooled cell adds each draw's."""
    walked = cell.get("walked", round(cell["success_rate"] * cell["episodes"]))
    draws = cell.get("walked_per_draw", [])
    return f"{walked} of {cell['episodes']}" + (f" ({', '.join(map(str, draws))})" if len(draws) > 1 else "")


def table_markdown(results: dict) -> str:
    cells = results["cells"]
    sweeps = {(s["controller"], s["kind"], s["speed"]): s for s in results.get("sweeps", [])}
    controllers = list(dict.fromkeys(c["controller"] for c in cells))
    speeds = sorted({c["speed"] for c in cells}, reverse=True)
    config = results["config"]
    episodes = config["episodes"]
    if isinstance(episodes, list):  # pooled cells of different sizes
        episodes = f"{min(episodes)}-{max(episodes)}"
    pooled = (
        f" pooled from {config['draws']} draws (seeds {', '.join(map(str, config['seed']))})"
        if "draws" in config
        else ""
    )
    lines = [
        f"Closed-loop results, {episodes} episodes per cell{pooled}, {config['duration']:g} s each "
        "(ok = every episode survived the whole duration). Paper: its Table III (Stoch BiRo).",
        "",
    ]
    header = "| controller | speed | " + " | ".join(KINDS) + " |"
    lines += [header, "|" + "---|" * (len(KINDS) + 2)]
    for speed in speeds:
        paper = PAPER_TABLE.get(speed)
        if paper:
            lines.append(f"| paper (diffusion) | {speed:g} m/s | " + " | ".join(paper[k] for k in KINDS) + " |")
        for name in controllers:
            lines.append(
                f"| {name} | {speed:g} m/s | " + " | ".join(_ours(cells, name, k, speed, sweeps) for k in KINDS) + " |"
            )
    lines += [
        "",
        "| controller | terrain | speed | success | walked | survival mean / min (s) | speed (m/s) | error (m/s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        lines.append(
            f"| {c['controller']} | {c['terrain']} | {c['speed']:g} | {c['success_rate']:.0%} | {_walked(c)} | "
            f"{c['survival_mean_s']:.1f} / {c['survival_min_s']:.1f} | {_num(c['speed_mean'])} | "
            f"{_num(c['speed_error_mean'])} |"
        )
    return "\n".join(lines) + "\n"


def plot_results(results: dict, path: Path) -> Path:
    plt = curves.pyplot()

    cells = results["cells"]
    controllers = list(dict.fromkeys(c["controller"] for c in cells))
    terrains = list(dict.fromkeys(c["terrain"] for c in cells))
    speeds = sorted({c["speed"] for c in cells})
    fig, axes = plt.subplots(len(speeds), 2, figsize=(12, 3.2 * len(speeds)), squeeze=False)
    width = 0.8 / max(len(controllers), 1)
    x = np.arange(len(terrains))
    for row, speed in enumerate(speeds):
        for k, name in enumerate(controllers):
            pick = {c["terrain"]: c for c in cells if c["controller"] == name and c["speed"] == speed}
            surv = [pick[t]["survival_mean_s"] if t in pick else np.nan for t in terrains]
            err = [_or_nan(pick[t]["speed_error_mean"]) if t in pick else np.nan for t in terrains]
            axes[row, 0].bar(x + k * width, surv, width, label=name)
            axes[row, 1].bar(x + k * width, err, width, label=name)
        for col, title in enumerate(["mean survival (s)", "speed-tracking error (m/s)"]):
            ax = axes[row, col]
            ax.set_title(f"{title} at {speed:g} m/s")
            ax.set_xticks(x + width * (len(controllers) - 1) / 2, terrains, rotation=20, fontsize=7)
            ax.grid(alpha=0.3, axis="y")
        axes[row, 0].legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return path
