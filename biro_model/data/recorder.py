"""Record demonstrations of any controller into the dataset format: the one loop both teacher
demo commands (``rl-demos``, ``mpc-demos``) use.

For each (speed, terrain) cell, N robots walk under the operator's command (speed, 0, heading
hold) until the cell has ``steps_per_cell`` steps of finished episodes (Table I: equal steps per
cell). Episodes that end in a fall are not kept (their steps are counted in the report). With
DART noise (``action_noise`` > 0), the executed action is the controller's action plus Gaussian
noise of that standard deviation (rad) while the clean action is logged. DART's noise must stay
within what the teacher recovers from: with ``noise_backoff_fall_rate`` set, a round of episodes
in which more than that share of robots fell halves the cell's noise for its next rounds (the
noise each cell ended with is in the report). A cell whose controller falls too often to fill it
within ``max_rounds`` batches is written short and named in the report's ``short_cells`` (kept in
the file's metadata), never silently.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from biro_model.contract import ControlRate
from biro_model.controller import Controller
from biro_model.data.io import DatasetWriter, partial_paths
from biro_model.data.schema import build_metadata
from biro_model.episodes import Transition, bind_controller, controller_statistics, run_episodes
from biro_model.errors import ConfigError
from biro_model.parallel import Backend, run_tasks
from biro_model.walk_batch import BatchWalkEnv, WalkConfig


@dataclass(frozen=True)
class RecordConfig:
    speeds: tuple[float, ...] = (0.3, 1.0)
    terrains: tuple[str, ...] = ("flat", "slope:deg=5.7", "slope:deg=10.2")
    steps_per_cell: int = 2000
    episode_s: float = 20.0
    num_envs: int = 16
    seed: int = 0
    action_noise: float = 0.0
    control_hz: float = 50.0
    max_rounds: int = 50  # give up on a cell after this many batches of episodes
    noise_backoff_fall_rate: float | None = None  # halve a cell's noise after a round with more falls
    # Keep an episode that ends in a fall (its steps up to the fall): DAgger rounds do, since the
    # states before a student's fall are the ones its teacher's labels are most needed on.
    keep_fallen: bool = False

    def __post_init__(self) -> None:
        for name in ("steps_per_cell", "num_envs", "max_rounds"):
            if getattr(self, name) < 1:
                raise ConfigError(f"RecordConfig.{name}: expected >= 1, found {getattr(self, name)}")
        if self.episode_s <= 0 or self.control_hz <= 0 or self.action_noise < 0:
            raise ConfigError(
                "RecordConfig: expected episode_s > 0, control_hz > 0, action_noise >= 0; found "
                f"{self.episode_s}, {self.control_hz}, {self.action_noise}"
            )
        rate = self.noise_backoff_fall_rate
        if rate is not None and not 0 <= rate < 1:
            raise ConfigError(f"RecordConfig.noise_backoff_fall_rate: expected 0 <= rate < 1 or None, found {rate}")


@dataclass(frozen=True)
class Mixing:
    """DAgger's mixed policy: the actor (the student) acts, the teacher labels; at each step each
    robot executes the teacher's action with probability ``beta`` instead."""

    make_actor: Callable[[int, ControlRate], Controller]
    beta: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.beta <= 1:
            raise ConfigError(f"Mixing.beta: expected 0 <= beta <= 1, found {self.beta}")


def record_demos(
    make_controller: Callable[[int, ControlRate], Controller],
    config: RecordConfig,
    out: str | Path,
    source: dict,
    overwrite: bool = False,
    progress: bool = True,
    walk: WalkConfig | None = None,
    workers: int = 1,
    mixing: Mixing | None = None,
    resume: bool = False,
    backend: Backend | None = None,
) -> dict:
    """Record every cell (in parallel processes with ``workers`` > 1, or on Ray with ``backend``)
    and write them in cell order, so the same seed gives the same file whatever runs them.

    Each cell is written as it finishes: a killed or interrupted recording keeps its finished cells
    in its partial file (complete = false), and ``resume`` continues it after them, ending with the
    same arrays as an uninterrupted run (every cell is seeded on its own)."""
    rate = ControlRate(control_hz=config.control_hz)
    walk = replace(walk or WalkConfig(), rate=rate, episode_s=config.episode_s)
    writer = _open_writer(Path(out), _metadata(config, walk, rate, source), overwrite, resume)
    cells = [
        (terrain, speed, config.seed + 100_000 * k)
        for k, (terrain, speed) in enumerate((t, v) for t in config.terrains for v in config.speeds)
    ]
    jobs = [(make_controller, walk, terrain, speed, seed, config, rate, mixing) for terrain, speed, seed in cells]
    done = list(writer.metadata.get("record_cells", []))  # cells a resumed job already has
    report: dict = {"cells": done, "workers": workers}
    bar = tqdm(
        total=len(cells),
        initial=len(done),
        desc=f"{source.get('kind', 'demos')} demo cells",
        unit="cell",
        disable=not progress,
    )

    def write_cell(k: int, result) -> None:
        (terrain, speed, _), (episodes, falls, stats) = cells[k], result
        for steps, seed in episodes:
            writer.append_episode(steps, source=source.get("kind", "unknown"), terrain=terrain, speed=speed, seed=seed)
        kept = sum(len(steps["states"]) for steps, _ in episodes)
        report["cells"].append({"terrain": terrain, "speed": speed, "steps": kept, "fallen_episodes": falls, **stats})
        writer.set_metadata(record_cells=report["cells"])  # flushed: a kill keeps this cell
        bar.update(1)

    todo = list(range(len(done), len(jobs)))
    try:
        backend = backend or Backend(workers=workers, start_method="fork")
        for i, result in run_tasks(_record_cell_job, [jobs[k] for k in todo], backend, ordered=True):
            write_cell(todo[i], result)
        report["short_cells"] = _short_cells(report["cells"], config.steps_per_cell)
        bar.close()
        path = writer.close({"record_report": report})
    except KeyboardInterrupt:
        bar.close()
        writer.keep()  # the finished cells stay in the partial file: --resume continues
        raise
    except BaseException:
        bar.close()
        writer.abort()
        raise
    report["path"] = str(path)
    report["steps"] = sum(c["steps"] for c in report["cells"])
    return report


def _metadata(config: RecordConfig, walk: WalkConfig, rate: ControlRate, source: dict) -> dict:
    """The file's metadata: the contract's fields, the recording's seed, noise, cells and perturbations."""
    return build_metadata(
        walk.robot,
        rate,
        source,
        {"seed": config.seed},
        config.action_noise,
        extra={
            "cells": {
                "speeds": list(config.speeds),
                "terrains": list(config.terrains),
                "steps_per_cell": config.steps_per_cell,
            },
            "perturb": asdict(walk.perturb),  # the recording env's perturbations (none by default)
        },
    )


def _open_writer(out: Path, meta: dict, overwrite: bool, resume: bool) -> DatasetWriter:
    """A new writer, or (``resume``) the interrupted recording's partial file, reopened."""
    if not resume:
        return DatasetWriter(out, meta, overwrite=overwrite)
    partials = partial_paths(out)
    if not partials:
        raise ConfigError(f"{out}: no interrupted recording to resume (no partial file beside it)")
    return DatasetWriter.reopen(partials[-1], out, meta, overwrite=overwrite)


def _short_cells(cells: list[dict], steps_per_cell: int) -> list[str]:
    """One line per cell written with fewer than ``steps_per_cell`` steps."""
    return [
        f"{c['terrain']}@{c['speed']:g}: {c['steps']} of {steps_per_cell} steps "
        f"({c['fallen_episodes']} fallen episodes)"
        for c in cells
        if c["steps"] < steps_per_cell
    ]


def _record_cell_job(job) -> tuple[list, int, dict]:
    return _record_cell(*job)


STEP_KEYS = ("states", "actions", "time", "base_pos", "base_quat", "foot_contact", "command", "terrain_height")


def _record_cell(make_controller, walk, terrain, speed, seed, config, rate, mixing=None) -> tuple[list, int, dict]:
    """-> (episodes [(steps dict, seed)], fallen episodes, controller statistics).

    The labelling controller (the teacher) reads the clean observation and its action is the logged
    label. It also acts, unless ``mixing`` is set: then each robot at each step executes the teacher's
    action with probability ``mixing.beta`` and the actor's (the student's, on the observation the env
    gives it, noisy when observation noise is on) otherwise: DAgger's mixed policy."""
    n = config.num_envs
    env = BatchWalkEnv(replace(walk, terrain=terrain), num_envs=n, seed=seed)
    controller = make_controller(n, rate)
    bind_controller(controller, env)
    actor = mixing.make_actor(n, rate) if mixing is not None else None
    if actor is not None:
        bind_controller(actor, env)
    noise_rng = np.random.default_rng(seed + 1)
    mix_rng = np.random.default_rng(seed + 2)
    kept, falls, episodes = 0, 0, []
    noise = config.action_noise
    label = np.zeros((n, 6))
    teacher_steps, mixed_steps = 0, 0  # robot-steps the teacher executed, of those mixed

    def policy(obs: np.ndarray, info: dict) -> np.ndarray:
        nonlocal teacher_steps, mixed_steps
        label[:] = controller.act(env.clean_observations(), info)
        executed = label
        if actor is not None:
            teacher_acts = mix_rng.random(n) < mixing.beta
            executed = np.where(teacher_acts[:, None], label, actor.act(obs, info))
            teacher_steps += int(teacher_acts.sum())
            mixed_steps += n
        return executed + (noise_rng.normal(0, noise, label.shape) if noise else 0)

    for _ in range(config.max_rounds):
        if kept >= config.steps_per_cell:
            break
        buffers: list[dict[str, list]] = [{k: [] for k in STEP_KEYS} for _ in range(n)]

        def on_step(t: Transition, buffers=buffers) -> None:
            nonlocal falls
            labels = np.clip(label, env.joint_lower, env.joint_upper)
            for i in np.flatnonzero(t.alive):
                b = buffers[i]
                b["states"].append(t.states[i])
                b["actions"].append(labels[i])
                for key in STEP_KEYS[2:]:
                    b[key].append(t.info[key][i])
            falls += int(np.sum(t.terminated & t.alive))

        if actor is not None:
            actor.reset(np.arange(n))
        alive = run_episodes(env, controller, speed, on_step, policy=policy, reset_finished=True)
        rate_limit = config.noise_backoff_fall_rate
        if rate_limit is not None and np.mean(~alive) > rate_limit:
            noise /= 2
        for i in range(n) if config.keep_fallen else np.flatnonzero(alive):
            if kept >= config.steps_per_cell or not buffers[i]["states"]:
                break
            take = min(len(buffers[i]["states"]), config.steps_per_cell - kept)
            episodes.append(({k: np.asarray(v[:take]) for k, v in buffers[i].items()}, seed + i))
            kept += take
    stats = controller_statistics(controller)
    if config.noise_backoff_fall_rate is not None:
        stats["action_noise_final"] = noise
    if actor is not None:
        stats["teacher_acted_share"] = teacher_steps / max(mixed_steps, 1)
    return episodes, falls, stats
