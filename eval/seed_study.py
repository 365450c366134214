"""``birodiff seed-study`` and ``train --seeds``: one training recipe under several training seeds,
each evaluated on the same cells, and per cell the minimum and mean over seeds: what a claim on
unseen terrain can rest on (one training is one draw).

Trainings are tasks of the backend (this process, local processes, or Ray). In this process and in
local processes a seed trains straight into ``OUT/seed_<s>/`` and a killed training continues from
its ``latest.pt``. On Ray nothing assumes a shared filesystem: a task receives the dataset by value
(one object in the store, written once per worker process), trains in a temporary folder and
returns its checkpoints and curve as bytes, which the driver writes under ``OUT/seed_<s>/`` (a seed
cut off there trains again from the start). A seed whose ``OUT/seed_<s>/done.json`` exists is not
trained again: the same command continues a killed study. With DAgger (the robustness recipe), each seed's student
(its EMA weights, as shipped: ``seed_stages.dagger_start``)
then goes through ``birodiff dagger`` with the same seed into ``OUT/seed_<s>/dagger/`` (resumed like
any DAgger run; with ``--workers`` > 1 the seeds' rounds run side by side in local processes,
``eval/seed_stages.py``), and both stages are evaluated: the student before and after its rounds. With the
delay stage (``eval/delay_stage.py``, the retired ``diffusion_dagger_delay``'s recipe) each seed's DAgger run then
goes on into ``OUT/seed_<s>/delay/``, a third stage evaluated beside the other two. The
evaluation runs every stage's checkpoint on the backend as ``birodiff eval`` would, each after the
start-up check, and keeps each stage's results beside its checkpoint, so a study run again or grown
by a seed evaluates only what is new.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from biro_model.atomic import write_bytes, write_json, write_text
from biro_model.errors import ConfigError
from biro_model.parallel import Backend, materialise, run_tasks, threads_per_worker
from diffusion.config import DiffusionConfig, TrainConfig
from eval.dagger import DaggerConfig
from eval.delay_stage import DelayStage
from eval.evaluate import EvalConfig, evaluate
from eval.known_seed import KnownSeed, known_results
from eval.seed_stages import STAGES, recipe_stages, stage_checkpoint

RUN_FILES = ("best.pt", "latest.pt", "curve.csv", "curve.png")


def _train_into(data, folder: Path, train_cfg: TrainConfig, kind: str, model_cfg, progress: bool, teacher=None) -> dict:
    """One seed's training straight into ``folder``; a training killed there continues from its last
    checkpoint (``latest.pt``), drawing the same batches as an uninterrupted run. ``teacher``: the
    labeller of its noisy observations (``noise_labels="teacher"``), a ``NoiseTeacher``."""
    from diffusion.train import train

    latest = folder / "latest.pt"
    resume = str(latest) if latest.exists() else None
    return train(data, folder, train_cfg, kind, model_cfg, resume=resume, progress=progress, teacher=teacher)


@dataclass(frozen=True)
class _Labeller:
    """The RL teacher that labels every seed's noisy observations, as a task can carry it: its
    checkpoint by path (shared filesystem) or as (name, bytes) (Ray), with the record of the original."""

    checkpoint: str | tuple[str, bytes]
    record: dict

    def build(self):
        from eval.relabel import noise_teacher

        path = self.checkpoint if isinstance(self.checkpoint, str) else str(materialise(*self.checkpoint))
        return noise_teacher(path, self.record)


@dataclass(frozen=True)
class _TrainSeed:
    """The task function: one seed's training. ``data`` is a path (shared filesystem) or the
    dataset's (name, bytes) (Ray). With ``out`` (local processes, which share this filesystem) the
    task trains into ``out/seed_<s>/`` and resumes there; without it (Ray) in a temporary folder,
    returning the run's files as bytes."""

    data: str | tuple[str, bytes]
    train: TrainConfig
    kind: str
    model: DiffusionConfig | None
    threads: int
    out: str | None = None
    labeller: _Labeller | None = None

    def __call__(self, seed: int) -> dict:
        import torch

        if self.threads:
            torch.set_num_threads(self.threads)
        data = self.data if isinstance(self.data, str) else str(materialise(*self.data))
        cfg = replace(self.train, seed=seed)
        teacher = None if self.labeller is None else self.labeller.build()
        if self.out is not None:
            summary = _train_into(data, Path(self.out) / f"seed_{seed}", cfg, self.kind, self.model, False, teacher)
            return {"seed": seed, "summary": summary, "files": {}}
        with tempfile.TemporaryDirectory() as folder:
            summary = _train_into(data, Path(folder), cfg, self.kind, self.model, False, teacher)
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


def _train_here(
    data, out: Path, seeds: list[int], train_cfg: TrainConfig, kind: str, model_cfg, progress, teacher=None
) -> dict:
    """Each seed trained in this process straight into ``out/seed_<s>/``, with its progress bar."""
    summaries = {}
    for seed in seeds:
        folder = out / f"seed_{seed}"
        summary = _train_into(data, folder, replace(train_cfg, seed=seed), kind, model_cfg, progress, teacher)
        summaries[seed] = {**summary, "out_dir": str(folder), "seed": seed}
        write_json(folder / "done.json", summaries[seed])  # last: the seed counts as done
    return summaries


def train_seeds(
    data: str | Path,
    out: str | Path,
    seeds: tuple[int, ...],
    train_cfg: TrainConfig,
    kind: str = "diffusion",
    model_cfg: DiffusionConfig | None = None,
    backend: Backend | None = None,
    progress: bool = True,
    teacher: str | Path | None = None,
) -> dict[int, dict]:
    """Train every seed not done yet into ``out/seed_<s>/``; -> {seed: training summary}.
    ``teacher``: the RL checkpoint that labels the noisy observations (``noise_labels="teacher"``)."""
    from tqdm import tqdm

    from eval.relabel import noise_teacher, teacher_record

    backend = backend or Backend()
    out = Path(out)
    todo = [s for s in seeds if not (out / f"seed_{s}" / "done.json").exists()]
    summaries = {s: json.loads((out / f"seed_{s}" / "done.json").read_text()) for s in seeds if s not in todo}
    teacher = teacher if train_cfg.noise_labels == "teacher" else None
    if not backend.parallel and backend.ray is None:  # in this process: into the folder, resumable
        labeller = None if teacher is None else noise_teacher(teacher)
        summaries.update(_train_here(data, out, todo, train_cfg, kind, model_cfg, progress, labeller))
        return {s: summaries[s] for s in seeds}
    by_value: str | tuple[str, bytes] = (Path(data).name, Path(data).read_bytes()) if backend.ray else str(data)
    parallel = min(backend.workers, len(todo)) if backend.ray is None else backend.workers
    threads = threads_per_worker(parallel) if backend.parallel else 0
    shared = None if backend.ray else str(out)  # local processes train into the folder and resume there
    carried = None
    if teacher is not None:
        file = (Path(teacher).name, Path(teacher).read_bytes()) if backend.ray else str(teacher)
        carried = _Labeller(file, teacher_record(teacher))
    task = _TrainSeed(by_value, train_cfg, kind, model_cfg, threads, shared, carried)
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


def seed_table(results: dict, names: dict[str, dict[int, str]]) -> dict:
    """Per stage and cell: each seed's success rate and mean survival, and their minimum and mean over
    seeds. ``names``: stage -> {seed: the controller's name in ``results``}."""
    names = {stage: dict(sorted(by_seed.items())) for stage, by_seed in names.items()}  # per-seed lists in seed order
    rows = []
    for stage, by_seed in names.items():
        seeds = list(by_seed)
        by_cell: dict[tuple[str, float], dict[int, dict]] = {}
        seed_of = {name: s for s, name in by_seed.items()}
        for cell in results["cells"]:
            if cell["controller"] in seed_of:
                by_cell.setdefault((cell["terrain"], cell["speed"]), {})[seed_of[cell["controller"]]] = cell
        for (terrain, speed), cells in by_cell.items():
            success = [cells[s]["success_rate"] for s in seeds]
            survival = [cells[s]["survival_mean_s"] for s in seeds]
            rows.append(
                {
                    "stage": stage,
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
    sweeps = []
    for stage, by_seed in names.items():
        by_sweep: dict[tuple[str, float], dict[int, float | None]] = {}
        seed_of = {name: s for s, name in by_seed.items()}
        for sweep in results.get("sweeps", []):
            if sweep["controller"] in seed_of:
                key = (sweep["sweep"], sweep["speed"])
                by_sweep.setdefault(key, {})[seed_of[sweep["controller"]]] = sweep["hardest_survived"]
        for (text, speed), tops in by_sweep.items():
            per_seed = [tops[s] for s in by_seed]
            # None: not even the sweep's first value was walked by every episode (counted as its floor).
            walked = [v for v in per_seed if v is not None]
            sweeps.append(
                {
                    "stage": stage,
                    "sweep": text,
                    "speed": speed,
                    "hardest_per_seed": per_seed,
                    "hardest_min": min(walked) if len(walked) == len(per_seed) else None,
                    "hardest_mean": float(np.mean(walked)) if len(walked) == len(per_seed) else None,
                }
            )
    seeds = sorted({s for by_seed in names.values() for s in by_seed})
    return {"seeds": seeds, "stages": list(names), "cells": rows, "sweeps": sweeps}


def table_markdown(
    table: dict, config: EvalConfig, startup: dict | None = None, known: tuple[KnownSeed, ...] = ()
) -> str:
    seeds = table["seeds"]
    lines = [
        f"Seed study: {len(seeds)} training seeds ({', '.join(map(str, seeds))}), each {config.episodes} episodes "
        f"x {config.duration:g} s per cell (episode seeds {config.seed}..{config.seed + config.episodes - 1}).",
        "",
    ]
    for k in known:
        stages = ", ".join(f"{stage} = {name}" for stage, name in k.names.items())
        lines += [f"- seed {k.seed}, read from {k.results} (not run again): {stages}"]
    if known:
        lines.append("")
    if startup:
        from eval.startup import describe

        lines += [f"- {stage}, seed {seed}: {describe(result)}" for (stage, seed), result in startup.items()]
        lines.append("")
    lines += [
        "| stage | terrain | speed | success per seed | success min / mean | survival mean (s) per seed | min / mean |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in table["cells"]:
        per = " / ".join(f"{v:.0%}" for v in r["success_per_seed"])
        surv = " / ".join(f"{v:.1f}" for v in r["survival_mean_per_seed"])
        lines.append(
            f"| {r['stage']} | {r['terrain']} | {r['speed']:g} | {per} | {r['success_min']:.0%} / "
            f"{r['success_mean']:.0%} | {surv} | {r['survival_mean_min']:.1f} / {r['survival_mean_mean']:.1f} |"
        )
    if table.get("sweeps"):
        lines += [
            "",
            'Hardest value of each sweep walked by every episode ("fails": not even its first value):',
            "",
            "| stage | sweep | speed | per seed | min / mean |",
            "|---|---|---|---|---|",
        ]
        for r in table["sweeps"]:
            per = " / ".join("fails" if v is None else f"{v:g}" for v in r["hardest_per_seed"])
            summary = "fails" if r["hardest_min"] is None else f"{r['hardest_min']:g} / {r['hardest_mean']:.1f}"
            lines.append(f"| {r['stage']} | {r['sweep']} | {r['speed']:g} | {per} | {summary} |")
    return "\n".join(lines) + "\n"


def _evaluate_stages(out: Path, specs, controllers, eval_cfg: EvalConfig, sweeps, backend, progress) -> dict:
    """Every stage's evaluation, each kept in ``seed_<s>/eval_<stage>.json`` with what it was run on
    (the checkpoint's fingerprint and the protocol): a study run again, or grown by a seed, evaluates
    only what it has not (evaluation is deterministic per checkpoint and episode seed). A stage's
    evaluation stopped on the way keeps its finished cells in ``eval_<stage>.cells.jsonl``."""
    from biro_model.provenance import file_fingerprint
    from eval.cell_journal import CellJournal

    protocol = {"eval": {k: v for k, v in vars(eval_cfg).items() if k != "perturb"}, "sweeps": list(sweeps)}
    protocol["perturb"] = vars(eval_cfg.perturb)
    kept: dict[str, dict] = {}
    for stage, by_seed in specs.items():
        for seed, spec in by_seed.items():
            key = {**protocol, "checkpoint": file_fingerprint(spec.partition(":")[2])}
            path = out / f"seed_{seed}" / f"eval_{stage}.json"
            if path.exists() and (saved := json.loads(path.read_text()))["key"] == json.loads(json.dumps(key)):
                kept[spec] = saved["results"]
                continue
            todo = {spec: controllers[spec]}
            journal = CellJournal(path.with_suffix(".cells.jsonl"))  # a stopped evaluation goes on from its cells
            kept[spec] = evaluate(todo, eval_cfg, progress=progress, sweeps=sweeps, backend=backend, journal=journal)
            write_json(path, {"key": key, "results": kept[spec]})
            journal.clear()
    every = list(kept.values())
    return {
        "config": every[0]["config"],
        **{part: [row for r in every for row in r[part]] for part in ("cells", "episodes", "sweeps")},
    }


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
    dagger_cfg: DaggerConfig | None = None,
    teacher: str | None = None,
    sweeps: tuple[str, ...] = (),
    known: tuple[KnownSeed, ...] = (),
    delay: DelayStage | None = None,
) -> dict:
    """Train every seed (``teacher`` labels its noisy observations with ``noise_labels="teacher"``),
    run each seed's DAgger rounds when ``dagger_cfg`` is given (labelled by the RL teacher checkpoint
    ``teacher``) and then the delay stage when ``delay`` is, evaluate every
    stage after its start-up check, and tabulate
    per stage and cell (and sweep) over seeds, ``known`` seeds included (read, not run). Writes
    ``out/seed_<s>/``, ``out/eval/`` (the study's own evaluations: results.json, table.md, plots),
    ``out/seeds.json`` and ``out/seeds.md``."""
    from eval.controllers import parse_controller
    from eval.report import write_outputs
    from eval.startup import startup_check

    out = Path(out)
    if dagger_cfg is not None and teacher is None:
        raise ConfigError("seed-study: DAgger needs the labelling teacher's checkpoint")
    if delay is not None and dagger_cfg is None:
        raise ConfigError("seed-study: the delay stage follows the DAgger rounds: it needs --dagger")
    if delay is not None and dagger_cfg is not None and dagger_cfg.consolidate is not None:
        raise ConfigError(
            "seed-study: the delay stage starts from the last DAgger round: drop --consolidate or --delay-stage"
        )
    stages = STAGES[: 1 + (dagger_cfg is not None) + (delay is not None)]
    read = {k.seed: known_results(k, stages, eval_cfg, sweeps) for k in known}  # before any work
    clash = sorted(set(read) & set(seeds))
    if clash or len(read) != len(known):
        raise ConfigError(f"seed-study: a --known seed is given twice or is among --seeds ({clash or 'twice'})")
    trainings = train_seeds(data, out, seeds, train_cfg, kind, model_cfg, backend, progress, teacher)
    daggers, delays = {}, {}
    if dagger_cfg is not None:
        daggers, delays = recipe_stages(out, str(data), str(teacher), dagger_cfg, delay, seeds, backend, progress)
    specs = {st: {s: f"{kind}:{stage_checkpoint(out, s, st, dagger_cfg)}" for s in seeds} for st in stages}
    controllers = dict(parse_controller(spec, eval_cfg.seed) for by_seed in specs.values() for spec in by_seed.values())
    startup = {(st, s): startup_check(controllers[spec]) for st in stages for s, spec in specs[st].items()}
    results = _evaluate_stages(out, specs, controllers, eval_cfg, sweeps, backend, progress)
    write_outputs(results, out / "eval")
    names = {st: {**by_seed, **{s: r["names"][st] for s, r in read.items()}} for st, by_seed in specs.items()}
    every = {part: results[part] + [row for r in read.values() for row in r[part]] for part in ("cells", "sweeps")}
    table = seed_table(every, names)
    record = {
        **table,
        "known": [{**asdict(k), "controllers": read[k.seed]["names"]} for k in known],
        "startup_check": [{"stage": st, "seed": s, **result} for (st, s), result in startup.items()],
        "data": str(data),
        "train": asdict(train_cfg),
        "network": asdict(model_cfg or DiffusionConfig()),
        "dagger": asdict(dagger_cfg) if dagger_cfg is not None else None,
        "delay": asdict(delay) if delay is not None else None,
        "eval": {k: v for k, v in vars(eval_cfg).items() if k != "perturb"},
        "trainings": trainings,
        "daggers": daggers,
        "delays": delays,
        "backend": (backend or Backend()).describe(),
    }
    write_json(out / "seeds.json", record)
    write_text(out / "seeds.md", table_markdown(table, eval_cfg, startup, known))
    return record
