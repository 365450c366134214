"""Closed-loop evaluation of any controller on terrains and speeds: per-episode and per-cell metrics.

Episodes of one cell run as one batch (robots in parallel on all cores; a learned policy samples
for all robots at once). The operator commands (speed, 0, heading hold). Metrics per episode:
survival time (to a fall or the duration), distance along +x, mean forward speed, speed-tracking
error, fall cause. Per cell: success rate (survived the whole duration), mean and minimum
survival, mean speed and tracking error.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from biro_model.atomic import write_bytes
from biro_model.controller import Controller
from biro_model.episodes import walk_cell
from biro_model.errors import ConfigError
from biro_model.parallel import Backend, one_blas_thread, run_tasks
from biro_model.perturbations import Perturbations
from biro_model.terrain_spec import parse_terrain
from biro_model.walk_batch import BatchWalkEnv, WalkConfig
from eval.cell_journal import CellJournal, controller_identity, task_key

# Named terrain sets of ``birodiff eval --terrains``. "paper": the evaluation set of the paper's
# Table III (flat ground, the training slopes and a slope sweep, rough ground, rough slopes, steps,
# discrete blocks); "training": the cells the teachers' demos cover (Table I).
TERRAIN_SETS = {
    "training": ("flat", "slope:deg=5.7", "slope:deg=10.2"),
    "paper": ("flat", "slope:deg=5.7", "slope:deg=10.2", "rough", "rough_slope", "steps", "discrete"),
}
PAPER_SWEEP = "slope:deg=12..24:2"  # the hardest slope survived, with the "paper" set


def sweeps_for(terrains: str, given: list[str] | None) -> tuple[str, ...]:
    """The sweeps a command runs: those given, else the paper's slope sweep with the "paper" set;
    each checked here, before any work."""
    sweeps = tuple(given or ((PAPER_SWEEP,) if terrains == "paper" else ()))
    for text in sweeps:
        kind, key, values = parse_sweep(text)
        parse_terrain(f"{kind}:{key}={values[0]:g}")  # an unknown terrain or key fails here
    return sweeps


MAX_SPEED = 1.5  # m/s: the command range evaluated (the teachers trained up to 1.2)


@dataclass(frozen=True)
class EvalConfig:
    terrains: tuple[str, ...] = ("flat", "slope:deg=5.7", "slope:deg=10.2")
    speeds: tuple[float, ...] = (0.3, 1.0)
    episodes: int = 5
    duration: float = 60.0
    seed: int = 0
    perturb: Perturbations = field(default_factory=Perturbations)
    warmup_s: float = 2.0  # speed statistics skip the start-up transient

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"eval --episodes: expected >= 1, found {self.episodes}")
        if self.duration <= 0:
            raise ConfigError(f"eval --duration: expected > 0 s, found {self.duration}")
        if not self.terrains or not self.speeds:
            raise ConfigError("eval: expected at least one terrain and one speed")
        for speed in self.speeds:
            if not -MAX_SPEED <= speed <= MAX_SPEED:
                raise ConfigError(f"eval --speeds: {speed:g} m/s is outside the robot's command range +-{MAX_SPEED:g}")
        for terrain in self.terrains:
            parse_terrain(terrain)  # a typo fails here, before any work


def run_cell(controller: Controller, terrain: str, speed: float, config: EvalConfig) -> list[dict]:
    """Episodes of one cell, robot i with episode seed config.seed + i."""
    return record_cell(controller, terrain, speed, config, record=False)[0]


def record_cell(
    controller: Controller, terrain: str, speed: float, config: EvalConfig, record: bool = True
) -> tuple[list[dict], np.ndarray, BatchWalkEnv]:
    """A cell's episodes, its trajectory (T, N, nq; empty unless ``record``) and the env (for rendering)."""
    walk = WalkConfig(terrain=terrain, episode_s=config.duration, perturb=config.perturb)
    metrics, env = walk_cell(
        controller, walk, config.episodes, speed, config.seed, config.warmup_s, _env_threads, record
    )
    episodes = [
        {"terrain": terrain, "speed": speed, "episode": i, "seed": config.seed + i, **row}
        for i, row in enumerate(metrics.episodes())
    ]
    return episodes, np.array(metrics.trajectory or []), env


def _mean_known(values: list[float | None]) -> float | None:
    """The mean of the episodes that have the value (a speed needs a live step after the warm-up)."""
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def cell_metrics(episodes: list[dict]) -> dict:
    survival = np.array([e["survival_s"] for e in episodes])
    return {
        "episodes": len(episodes),
        "success_rate": float(np.mean([e["survived"] for e in episodes])),
        "survival_mean_s": float(survival.mean()),
        "survival_min_s": float(survival.min()),
        "speed_mean": _mean_known([e["speed_mean"] for e in episodes]),
        "speed_error_mean": _mean_known([e["speed_error_mean"] for e in episodes]),
        "fall_causes": sorted({e["fall_cause"] for e in episodes if e["fall_cause"] != "none"}),
    }


def parse_sweep(text: str) -> tuple[str, str, np.ndarray]:
    """``slope:deg=0..25:1`` -> (base spec "slope", key "deg", values 0, 1, ..., 25)."""
    from biro_model.errors import ConfigError

    kind, _, rest = text.partition(":")
    key, eq, span = rest.partition("=")
    lo, dots, tail = span.partition("..")
    hi, _, step = tail.partition(":")
    try:
        values = np.arange(float(lo), float(hi) + 1e-9, float(step or 1.0))
    except ValueError as error:
        raise ConfigError(f"--sweep {text!r}: expected KIND:key=LO..HI:STEP, e.g. slope:deg=0..25:1") from error
    if not (eq and dots) or len(values) == 0:
        raise ConfigError(f"--sweep {text!r}: expected KIND:key=LO..HI:STEP, e.g. slope:deg=0..25:1")
    return kind, key.strip(), values


def sweep(controller: Controller, text: str, speed: float, config: EvalConfig) -> dict:
    """The hardest value of the swept parameter that every episode survives for the whole duration
    (values scanned upward; the scan stops at the first value with a fall)."""
    kind, key, values = parse_sweep(text)
    tried, best = [], None
    for value in values:
        result = cell_metrics(run_cell(controller, f"{kind}:{key}={value:g}", speed, config))
        tried.append({"value": float(value), **result})
        if result["success_rate"] < 1.0:
            break
        best = float(value)
    return {"sweep": text, "kind": kind, "key": key, "speed": speed, "hardest_survived": best, "tried": tried}


_env_threads = 0  # MuJoCo batch threads per cell: all cores serially, one in a parallel worker


def _worker_init() -> None:
    """One thread per worker process: the workers already fill the cores."""
    global _env_threads
    import torch

    _env_threads = 1
    torch.set_num_threads(1)


def _cell_task(name, make, terrain, speed, config, video_dir, video_format) -> list[dict]:
    """One (controller, terrain, speed) cell: its episodes, and its video when asked for."""
    controller = make()
    if video_dir is not None:
        result, trajectory, env = record_cell(controller, terrain, speed, config)
        _write_video(video_dir, name, terrain, speed, trajectory, env, video_format)
    else:
        result = run_cell(controller, terrain, speed, config)
    for e in result:
        e["controller"] = name
    return result


def _sweep_task(name, make, text, speed, config) -> dict:
    return {"controller": name, **sweep(make(), text, speed, config)}


@dataclass(frozen=True)
class _Tasks:
    """The evaluation's task function: the factories travel once inside it (Ray: one object in the
    store), a task names its controller. ``videos_by_value``: render into a folder of the worker and
    return the files' bytes, for the driver to write (no shared filesystem)."""

    factories: dict
    videos_by_value: bool = False

    def __call__(self, task):
        with one_blas_thread():  # a cell's episodes are the same in the driver, a worker or on Ray
            return self._run(task)

    def _run(self, task):
        kind, (name, *rest) = task
        make = self.factories[name]
        if kind == "sweep":
            return _sweep_task(name, make, *rest)
        terrain, speed, config, video_dir, video_format = rest
        if video_dir is None or not self.videos_by_value:
            return _cell_task(name, make, terrain, speed, config, video_dir, video_format)
        import tempfile

        with tempfile.TemporaryDirectory() as local:
            episodes = _cell_task(name, make, terrain, speed, config, local, video_format)
            files = {p.name: p.read_bytes() for p in Path(local).iterdir()}
        return {"episodes": episodes, "video_files": files}


def _kept(journal: CellJournal | None, protocol: dict, controllers: dict, tasks: list) -> tuple[list[str], list]:
    """Each task's journal key, and its output where the journal holds it (None: to run)."""
    if journal is None:
        return [], [None] * len(tasks)
    identity = {name: controller_identity(name, make) for name, make in controllers.items()}
    keys = [task_key(protocol, identity[args[0]], (kind, args[1], args[2])) for kind, args in tasks]
    saved = journal.load()
    return keys, [saved.get(key) for key in keys]


def evaluate(
    controllers: dict[str, Callable[[], Controller]],
    config: EvalConfig,
    progress: bool = True,
    sweeps: tuple[str, ...] = (),
    video_dir=None,
    video_format: str = "mp4",
    workers: int = 1,
    backend: Backend | None = None,
    journal: CellJournal | None = None,
) -> dict:
    """Every cell (and sweep) of every controller, in this process, in ``workers`` local processes
    or on Ray (``backend``; the factories must then be picklable: classes or functools.partial, as
    parse_controller's are; on Ray each checkpoint travels by value). The results are identical to
    a serial run's, in the same order. ``journal``: the cells it holds for this protocol and these
    controllers are kept, not run again (their videos neither), and every cell run is added to it."""
    backend = backend or Backend(workers=workers)
    protocol = {**{k: v for k, v in vars(config).items() if k != "perturb"}, "perturb": vars(config.perturb)}
    tasks: list[tuple[str, tuple]] = []
    for name in controllers:
        for terrain in config.terrains:
            for speed in config.speeds:
                tasks.append(("cell", (name, terrain, speed, config, video_dir, video_format)))
        for text in sweeps:
            for speed in config.speeds:
                tasks.append(("sweep", (name, text, speed, config)))
    if backend.ray is not None:
        from eval.controllers import by_value

        run = _Tasks({name: by_value(make) for name, make in controllers.items()}, videos_by_value=True)
    else:
        run = _Tasks(dict(controllers))
    keys, outputs = _kept(journal, protocol, controllers, tasks)
    todo = [k for k, output in enumerate(outputs) if output is None]
    if journal is not None and progress and len(todo) < len(tasks):
        tqdm.write(f"{journal.path}: {len(tasks) - len(todo)} of {len(tasks)} cells kept")
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc="eval cells", unit="cell", disable=not progress)

    def done(k: int, output) -> None:
        kind, args = tasks[k]
        if isinstance(output, dict) and "video_files" in output:
            for file, data in output["video_files"].items():
                write_bytes(Path(video_dir) / file, data)
            output = output["episodes"]
        outputs[k] = output
        if journal is not None:
            journal.append(keys[k], output)
        if kind == "cell":
            bar.set_postfix(last=f"{args[0]} {args[1]} {args[2]}: {cell_metrics(output)['success_rate']:.0%}")
        else:
            bar.set_postfix(last=f"{args[0]} {args[1]} {args[2]}: up to {output['hardest_survived']}")
        bar.update(1)

    parallel = backend.parallel and len(todo) > 1
    pending = [tasks[k] for k in todo]
    for j, output in run_tasks(run, pending, backend if parallel else Backend(), _worker_init if parallel else None):
        done(todo[j], output)
    bar.close()
    return _results(protocol, tasks, outputs)


def _results(protocol: dict, tasks: list, outputs: list) -> dict:
    """The evaluation's record: its protocol, per-cell metrics, every episode, every sweep."""
    cells: list[dict] = []
    episodes: list[dict] = []
    sweep_results: list[dict] = []
    for (kind, args), output in zip(tasks, outputs, strict=True):
        if kind == "cell":
            episodes += output
            cells.append({"controller": args[0], "terrain": args[1], "speed": args[2], **cell_metrics(output)})
        else:
            sweep_results.append(output)
    return {"config": protocol, "cells": cells, "episodes": episodes, "sweeps": sweep_results}


def _write_video(folder, name: str, terrain: str, speed: float, trajectory: np.ndarray, env, fmt: str) -> None:
    """Episode 0 of the cell as MP4 (25 frames/s) or GIF (12.5 frames/s), until its fall or the end."""
    from pathlib import Path

    from biro_model.render import Renderer, write_video

    renderer = Renderer(env.scene)
    stride = max(round(1.0 / ((25.0 if fmt == "mp4" else 12.5) * env.control_dt)), 1)
    frames = [renderer.frame(q[0]) for q in trajectory[::stride] if np.all(np.isfinite(q[0]))]  # until a fall
    renderer.close()
    safe = f"{name}_{terrain}_{speed:g}".replace(":", "-").replace("=", "").replace(",", "_").replace("/", "_")
    write_video(frames, Path(folder) / f"{safe}.{fmt}", fps=1.0 / (stride * env.control_dt))
