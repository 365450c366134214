"""``birodiff robustness``: controllers side by side under each perturbation of the env, one at a time
and all together, on the training cells (flat ground and the training slopes at both speeds).

A robustness claim is relative: the first controller given is the baseline (the teacher) and each
other controller's survival is compared with it in the same run, cell by cell, and episode by
episode: an episode's seed draws the same robot (friction, mass, delay) and the same pushes and
noise for every controller, so the episodes pair up. Of the pairs where exactly one of the two fell,
``baseline_only`` are those the controller fell in alone, ``controller_only`` those the baseline fell
in alone; McNemar's exact test (two-sided) says how likely a split at least that uneven is when
neither controller is the more robust. The perturbations are those the teacher trained under
(rl_teacher.config.TEACHER_RANDOMISATION), at its scales.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from biro_model.controller import Controller
from biro_model.errors import ConfigError
from biro_model.parallel import Backend
from biro_model.perturbations import parse_perturbations
from eval.cell_journal import CellJournal
from eval.evaluate import EvalConfig, evaluate

# name -> perturbation spec (biro_model.perturbations); "none" is the clean baseline.
PERTURBATIONS = {
    "none": "",
    "obs_noise": "obs_noise=1",
    "push": "push=0.5,push_every=5",
    "delay_1": "delay=1",
    "delay_2": "delay=2",
    "mass_-20%": "mass=-0.123:-0.123",
    "mass_+20%": "mass=0.123:0.123",
    "friction": "friction=0.4:1.5",
    "all": "obs_noise=1,push=0.5,push_every=5,delay=0:2,mass=-0.123:0.123,friction=0.4:1.5",
}


@dataclass(frozen=True)
class RobustnessConfig:
    terrains: tuple[str, ...] = ("flat", "slope:deg=5.7", "slope:deg=10.2")
    speeds: tuple[float, ...] = (0.3, 1.0)
    episodes: int = 10
    duration: float = 30.0
    seed: int = 0
    perturbations: tuple[str, ...] = tuple(PERTURBATIONS)

    def __post_init__(self) -> None:
        unknown = [p for p in self.perturbations if p not in PERTURBATIONS]
        if unknown:
            raise ConfigError(f"perturbations {unknown}: expected names from {', '.join(PERTURBATIONS)}")


def robustness(
    controllers: dict[str, Callable[[], Controller]],
    config: RobustnessConfig | None = None,
    progress: bool = True,
    workers: int = 1,
    backend: Backend | None = None,
    journal: CellJournal | None = None,
) -> dict:
    """-> {"config", "rows": [{perturbation, spec, controller, terrain, speed, survived, episodes,
    survival_mean_s}], "episodes": [{perturbation, controller, terrain, speed, seed, survived,
    survival_s, fall_cause, robot (its friction, base mass offset and delay), push_before_fall}],
    "summary": [{perturbation, controller, survived, episodes, cells_below_baseline, paired,
    falls_after_push (with pushes)}]}.
    ``journal``: one for every perturbation (each cell's key holds its perturbation), as in evaluate."""
    config = config or RobustnessConfig()
    base = EvalConfig(
        terrains=config.terrains,
        speeds=config.speeds,
        episodes=config.episodes,
        duration=config.duration,
        seed=config.seed,
    )
    rows, episodes = [], []
    for name in config.perturbations:
        spec = PERTURBATIONS[name]
        config_k = replace(base, perturb=parse_perturbations(spec))
        result = evaluate(controllers, config_k, progress, backend=backend or Backend(workers=workers), journal=journal)
        for cell in result["cells"]:
            rows.append(
                {
                    "perturbation": name,
                    "spec": spec,
                    "controller": cell["controller"],
                    "terrain": cell["terrain"],
                    "speed": cell["speed"],
                    "survived": round(cell["success_rate"] * cell["episodes"]),
                    "episodes": cell["episodes"],
                    "survival_mean_s": cell["survival_mean_s"],
                }
            )
        episodes += [
            {"perturbation": name, **{k: e[k] for k in EPISODE_KEYS}, **{k: e.get(k) for k in EPISODE_ROBOT_KEYS}}
            for e in result["episodes"]
        ]
    baseline = next(iter(controllers))
    return {"config": vars(config), "rows": rows, "episodes": episodes, "summary": summarise(rows, baseline, episodes)}


EPISODE_KEYS = ("controller", "terrain", "speed", "seed", "survived", "survival_s", "fall_cause")
EPISODE_ROBOT_KEYS = ("robot", "push_before_fall")  # None in a journal of cells walked before they were kept


def summarise(rows: list[dict], baseline: str, episodes: list[dict] | None = None) -> list[dict]:
    """Per (perturbation, controller): episodes survived over all cells, the cells in which it
    survived fewer episodes than the baseline (none = at least as often everywhere), and with
    ``episodes`` each other controller's episode-by-episode comparison with it (``paired``)."""
    by_cell = {(r["perturbation"], r["controller"], r["terrain"], r["speed"]): r for r in rows}
    summary: dict[tuple[str, str], dict] = {}
    for r in rows:
        key = (r["perturbation"], r["controller"])
        s = summary.setdefault(
            key,
            {"perturbation": key[0], "controller": key[1], "survived": 0, "episodes": 0, "cells_below_baseline": []},
        )
        s["survived"] += r["survived"]
        s["episodes"] += r["episodes"]
        ref = by_cell[(r["perturbation"], baseline, r["terrain"], r["speed"])]
        if r["survived"] < ref["survived"]:
            s["cells_below_baseline"].append(f"{r['terrain']}@{r['speed']:g}")
    if episodes is not None:
        specs = {r["perturbation"]: r["spec"] for r in rows}
        for (perturbation, controller), s in summary.items():
            if controller != baseline:
                s["paired"] = paired(episodes, perturbation, controller, baseline)
            if parse_perturbations(specs[perturbation]).push > 0:
                s["falls_after_push"] = falls_after_push(episodes, perturbation, controller)
    return list(summary.values())


KICK_DIRECTIONS = ("forward", "backward", "lateral")


def kick_direction(kick: list[float]) -> str:
    """A push's kick (world x, y; the robots walk along +x): forward, backward, or lateral (|y| > |x|)."""
    x, y = kick
    return "lateral" if abs(y) > abs(x) else ("forward" if x > 0 else "backward")


def falls_after_push(episodes: list[dict], perturbation: str, controller: str, within_s: float = 1.5) -> dict:
    """The falls of ``controller`` under ``perturbation`` that came within ``within_s`` of a push, by the
    kick's direction: -> {falls, forward, backward, lateral} (falls: every fall, after a push or not)."""
    mine = [e for e in episodes if e["perturbation"] == perturbation and e["controller"] == controller]
    fell = [e for e in mine if not e["survived"]]
    pushes = [e.get("push_before_fall") for e in fell]
    directions = [kick_direction(p["kick_mps"]) for p in pushes if p is not None and p["s_before_fall"] <= within_s]
    return {"falls": len(fell), **{d: directions.count(d) for d in KICK_DIRECTIONS}}


def paired(episodes: list[dict], perturbation: str, controller: str, baseline: str) -> dict:
    """The episodes of ``controller`` and ``baseline`` under ``perturbation`` paired by cell and
    seed: -> {pairs, baseline_only (the baseline walked, the controller fell), controller_only,
    p_value (McNemar's exact two-sided test on the pairs where one fell)}."""
    survived: dict[str, dict] = {controller: {}, baseline: {}}
    for e in episodes:
        if e["perturbation"] == perturbation and e["controller"] in survived:
            survived[e["controller"]][(e["terrain"], e["speed"], e["seed"])] = e["survived"]
    mine, ref = survived[controller], survived[baseline]
    pairs = [key for key in mine if key in ref]
    baseline_only = sum(ref[k] and not mine[k] for k in pairs)
    controller_only = sum(mine[k] and not ref[k] for k in pairs)
    return {
        "pairs": len(pairs),
        "baseline_only": baseline_only,
        "controller_only": controller_only,
        "p_value": mcnemar_exact(baseline_only, controller_only),
    }


def mcnemar_exact(b: int, c: int) -> float:
    """McNemar's exact test: of n = b + c discordant pairs, under the null each is b or c with
    probability 1/2, so p = P(min(X, n - X) <= min(b, c)) for X ~ Binomial(n, 1/2), two-sided."""
    n, k = b + c, min(b, c)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def table_markdown(result: dict) -> str:
    """Rows: perturbations; columns: controllers; each entry survived/episodes over the cells, and
    the cells where it falls below the first controller."""
    summary = result["summary"]
    controllers = list(dict.fromkeys(s["controller"] for s in summary))
    perturbations = list(dict.fromkeys(s["perturbation"] for s in summary))
    index = {(s["perturbation"], s["controller"]): s for s in summary}
    lines = [
        "| perturbation | " + " | ".join(controllers) + " |",
        "|---" * (len(controllers) + 1) + "|",
    ]
    for p in perturbations:
        entries = []
        for c in controllers:
            s = index[(p, c)]
            notes = [f"below in {', '.join(s['cells_below_baseline'])}"] if s["cells_below_baseline"] else []
            if s.get("paired"):
                b, c, p_value = (s["paired"][k] for k in ("baseline_only", "controller_only", "p_value"))
                notes.append(f"fell alone {b}, walked alone {c}, p {p_value:.2g}")
            kicks = s.get("falls_after_push")
            if kicks and kicks["falls"]:
                after = " / ".join(str(kicks[d]) for d in KICK_DIRECTIONS)
                notes.append(f"falls after a kick forward / backward / sideways {after}")
            entries.append(f"{s['survived']}/{s['episodes']}" + (f" ({'; '.join(notes)})" if notes else ""))
        lines.append(f"| {p} (`{PERTURBATIONS[p] or 'none'}`) | " + " | ".join(entries) + " |")
    c = result["config"]
    lines.append("")
    episodes = "/".join(map(str, c["episodes"])) if isinstance(c["episodes"], list) else c["episodes"]
    seeds = ", ".join(f"{s}.." for s in c["seed"]) if isinstance(c["seed"], list) else f"{c['seed']}.."
    lines.append(
        f"Survived episodes of {episodes} x {c['duration']:g} s per cell over {', '.join(c['terrains'])} at "
        f"{', '.join(f'{v:g}' for v in c['speeds'])} m/s; seeds {seeds}; baseline: {controllers[0]}. "
        f"Paired with the baseline episode by episode (the same seed): fell alone = the baseline walked it, "
        f"walked alone = the baseline fell; p: McNemar's exact test. Falls after a kick: those within 1.5 s of "
        f"a push, by its direction (the robots walk forward, +x; sideways: more across than along)."
    )
    return "\n".join(lines) + "\n"


def pool_robustness(paths: list, results: list[dict]) -> dict:
    """Robustness runs of one protocol that differ in their episode seeds (``--seed 100``, ``--seed
    200``) -> one result: per cell every draw's episodes, the summary and the paired comparisons over
    all of them, the baseline the first file's. Refused: a file without its episodes (written before
    they were kept), another protocol (terrains, speeds, duration), and an episode met twice (the same
    draw given twice would count twice)."""
    keys = ("terrains", "speeds", "duration")  # the protocol a pooled cell must share
    reference = results[0]["config"]
    episodes: dict[tuple, dict] = {}
    for path, result in zip(paths, results, strict=True):
        if "episodes" not in result:
            raise ConfigError(f"{path}: a robustness result without its episodes (run it again to pool it)")
        for name in keys:
            found, expected = result["config"].get(name), reference.get(name)
            if found != expected:
                raise ConfigError(f"{path}: another protocol ({name} {found}, {paths[0]} has {expected})")
        for e in result["episodes"]:
            key = (e["perturbation"], e["controller"], e["terrain"], e["speed"], e["seed"])
            if key in episodes:
                cell = f"{e['controller']} {e['terrain']}@{e['speed']:g} ({e['perturbation']})"
                raise ConfigError(f"{path}: episode seed {e['seed']} of {cell} met twice; give each draw once")
            episodes[key] = e
    rows: dict[tuple, dict] = {}
    specs = {r["perturbation"]: r["spec"] for result in results for r in result["rows"]}
    for (perturbation, controller, terrain, speed, _), e in episodes.items():
        row = rows.setdefault(
            (perturbation, controller, terrain, speed),
            {"perturbation": perturbation, "spec": specs[perturbation], "controller": controller, "terrain": terrain,
             "speed": speed, "survived": 0, "episodes": 0, "survival_mean_s": 0.0},
        )  # fmt: skip
        row["survived"] += int(e["survived"])
        row["episodes"] += 1
        row["survival_mean_s"] += e["survival_s"]
    for row in rows.values():
        row["survival_mean_s"] /= row["episodes"]
    config = {**reference, "seed": [r["config"]["seed"] for r in results]}
    counts = sorted({r["episodes"] for r in rows.values()})
    config["episodes"] = counts[0] if len(counts) == 1 else counts  # per cell
    baseline = results[0]["rows"][0]["controller"]
    listed = list(episodes.values())
    return {
        "config": config,
        "rows": list(rows.values()),
        "episodes": listed,
        "summary": summarise(list(rows.values()), baseline, listed),
    }
