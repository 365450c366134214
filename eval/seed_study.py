"""``birodiff seed-study`` and ``train --seeds``: one training recipe under several training seeds,
each evaluated on the same cells, and per cell the minimum and mean over seeds: what a claim on
unseen terrain can rest on (one training is one draw).

Trainings are tasks of the backend (this process, local processes, or Ray): a task receives the
dataset by value on Ray (one object in the store, written once per worker process), trains, and
returns its checkpoints and curve as bytes, which the driver writes under ``OUT/seed_<s>/``; nothing
assumes a shared filesystem. A seed whose ``OUT/seed_<s>/done.json`` exists is not trained again:
the same command continues a killed study. The evaluation then runs every seed's ``best.pt`` on the
backend as ``birodiff eval`` would.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from biro_model.atomic import write_bytes, write_json, write_text
from biro_model.errors import ConfigError
from biro_model.parallel import Backend, materialise, run_tasks
from diffusion.config import DiffusionConfig, TrainConfig
from eval.evaluate import EvalConfig, evaluate

RUN_FILES = ("best.pt", "latest.pt", "curve.csv", "curve.png")


@dataclass(frozen=True)
class _TrainSeed:
    """The task function: one seed's training. ``data`` is a path (shared filesystem) or the
    dataset's (name, bytes) (Ray)."""

    data: str | tuple[str, bytes]
    train: TrainConfig
    kind: str
    model: DiffusionConfig | None
    threads: int

    def __call__(self, seed: int) -> dict:
        import torch

        from diffusion.train import train

        if self.threads:
            torch.set_num_threads(self.threads)
        data = self.data if isinstance(self.data, str) else str(materialise(*self.data))
        with tempfile.TemporaryDirectory() as folder:
            summary = train(data, folder, replace(self.train, seed=seed), self.kind, self.model, progress=False)
            files = {name: (Path(folder) / name).read_bytes() for name in RUN_FILES if (Path(folder) / name).exists()}
        return {"seed": seed, "summary": summary, "files": files}


def parse_seeds(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise ConfigError(f"--seeds: expected comma-separated integers, found {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds: expected distinct seeds, found {text!r}")
    return seeds


def train_seeds(
    data: str | Path,
    out: str | Path,
    seeds: tuple[int, ...],
    train_cfg: TrainConfig,
    kind: str = "diffusion",
    model_cfg: DiffusionConfig | None = None,
    backend: Backend | None = None,
    progress: bool = True,
) -> dict[int, dict]:
    """Train every seed not done yet into ``out/seed_<s>/``; -> {seed: training summary}."""
    from tqdm import tqdm

    backend = backend or Backend()
    out = Path(out)
    todo = [s for s in seeds if not (out / f"seed_{s}" / "done.json").exists()]
    summaries = {s: json.loads((out / f"seed_{s}" / "done.json").read_text()) for s in seeds if s not in todo}
    by_value: str | tuple[str, bytes] = (Path(data).name, Path(data).read_bytes()) if backend.ray else str(data)
    parallel = min(backend.workers, len(todo)) if backend.ray is None else backend.workers
    threads = max(1, (os.cpu_count() or 1) // max(parallel, 1)) if backend.parallel else 0
    task = _TrainSeed(by_value, train_cfg, kind, model_cfg, threads)
    bar = tqdm(
        total=len(seeds), initial=len(seeds) - len(todo), desc="seed trainings", unit="seed", disable=not progress
    )
    for _, result in run_tasks(task, todo, backend if len(todo) > 1 else Backend()):
        folder = out / f"seed_{result['seed']}"
        for name, blob in result["files"].items():
            write_bytes(folder / name, blob)
        summary = {**result["summary"], "out_dir": str(folder), "seed": result["seed"]}
        write_json(folder / "done.json", summary)  # last: the seed counts as done once its files are in
        summaries[result["seed"]] = summary
        bar.update(1)
    bar.close()
    return {s: summaries[s] for s in seeds}


def seed_table(results: dict, seeds: tuple[int, ...]) -> dict:
    """Per cell: each seed's success rate and mean survival, and their minimum and mean over seeds."""
    rows = []
    by_cell: dict[tuple[str, float], dict[int, dict]] = {}
    for cell in results["cells"]:
        seed = int(cell["controller"].rsplit("seed_", 1)[1].split("/")[0])
        by_cell.setdefault((cell["terrain"], cell["speed"]), {})[seed] = cell
    for (terrain, speed), cells in by_cell.items():
        success = [cells[s]["success_rate"] for s in seeds]
        survival = [cells[s]["survival_mean_s"] for s in seeds]
        rows.append(
            {
                "terrain": terrain,
                "speed": speed,
                "success_per_seed": success,
                "success_min": float(np.min(success)),
                "success_mean": float(np.mean(success)),
                "survival_mean_per_seed": survival,
                "survival_mean_min": float(np.min(survival)),
                "survival_mean_mean": float(np.mean(survival)),
            }
        )
    return {"seeds": list(seeds), "cells": rows}


def table_markdown(table: dict, config: EvalConfig) -> str:
    seeds = table["seeds"]
    lines = [
        f"Seed study: {len(seeds)} training seeds ({', '.join(map(str, seeds))}), each {config.episodes} episodes "
        f"x {config.duration:g} s per cell (episode seeds {config.seed}..{config.seed + config.episodes - 1}).",
        "",
        "| terrain | speed | success per seed | success min / mean | survival mean (s) per seed | min / mean |",
        "|---|---|---|---|---|---|",
    ]
    for r in table["cells"]:
        per = " / ".join(f"{v:.0%}" for v in r["success_per_seed"])
        surv = " / ".join(f"{v:.1f}" for v in r["survival_mean_per_seed"])
        lines.append(
            f"| {r['terrain']} | {r['speed']:g} | {per} | {r['success_min']:.0%} / {r['success_mean']:.0%} | "
            f"{surv} | {r['survival_mean_min']:.1f} / {r['survival_mean_mean']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def seed_study(
    data: str | Path,
    out: str | Path,
    seeds: tuple[int, ...],
    train_cfg: TrainConfig,
    eval_cfg: EvalConfig,
    kind: str = "diffusion",
    model_cfg: DiffusionConfig | None = None,
    backend: Backend | None = None,
    progress: bool = True,
) -> dict:
    """Train every seed, evaluate each seed's best checkpoint, and tabulate per cell over seeds.
    Writes ``out/seed_<s>/``, ``out/eval/`` (results.json, table.md, plots), ``out/seeds.json``
    and ``out/seeds.md``."""
    from eval.controllers import parse_controller
    from eval.report import write_outputs

    out = Path(out)
    trainings = train_seeds(data, out, seeds, train_cfg, kind, model_cfg, backend, progress)
    controllers = dict(parse_controller(f"{kind}:{out / f'seed_{s}' / 'best.pt'}", eval_cfg.seed) for s in seeds)
    results = evaluate(controllers, eval_cfg, progress=progress, backend=backend)
    write_outputs(results, out / "eval")
    table = seed_table(results, seeds)
    record = {
        **table,
        "data": str(data),
        "train": asdict(train_cfg),
        "eval": {k: v for k, v in vars(eval_cfg).items() if k != "perturb"},
        "trainings": trainings,
        "backend": (backend or Backend()).describe(),
    }
    write_json(out / "seeds.json", record)
    write_text(out / "seeds.md", table_markdown(table, eval_cfg))
    return record
