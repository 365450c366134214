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
from biro_model.dataset_io import DatasetWriter
from biro_model.dataset_schema import build_metadata
from biro_model.errors import ConfigError
from biro_model.operator import steer_command
from biro_model.walk_batch import BatchWalkEnv, WalkConfig


@dataclass(frozen=True)
class RecordConfig:
    speeds: tuple[float, ...] = (0.3, 1.0)
    terrains: tuple[str, ...] = ("flat", "slope:deg=5.7", "slope:deg=10.2")
    steps_per_cell: int = 2000
    episode_s: float = 10.0
    num_envs: int = 32
    seed: int = 0
    action_noise: float = 0.0
    control_hz: float = 50.0
    max_rounds: int = 50  # give up on a cell after this many batches of episodes
    noise_backoff_fall_rate: float | None = None  # halve a cell's noise after a round with more falls

    def __post_init__(self) -> None:
        rate = self.noise_backoff_fall_rate
        if rate is not None and not 0 <= rate < 1:
            raise ConfigError(f"RecordConfig.noise_backoff_fall_rate: expected 0 <= rate < 1 or None, found {rate}")


def record_demos(
    make_controller: Callable[[int, ControlRate], Controller],
    config: RecordConfig,
    out: str | Path,
    source: dict,
    overwrite: bool = False,
    progress: bool = True,
    walk: WalkConfig | None = None,
    workers: int = 1,
) -> dict:
    """Record every cell (in parallel processes with ``workers`` > 1) and write them in cell order,
    so the same seed gives the same file whatever the number of workers."""
    rate = ControlRate(control_hz=config.control_hz)
    walk = replace(walk or WalkConfig(), rate=rate, episode_s=config.episode_s)
    meta = build_metadata(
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
    writer = DatasetWriter(out, meta, overwrite=overwrite)
    cells = [
        (terrain, speed, config.seed + 100_000 * k)
        for k, (terrain, speed) in enumerate((t, v) for t in config.terrains for v in config.speeds)
    ]
    jobs = [(make_controller, walk, terrain, speed, seed, config, rate) for terrain, speed, seed in cells]
    report = {"cells": [], "workers": workers}
    bar = tqdm(total=len(cells), desc=f"{source.get('kind', 'demos')} demo cells", unit="cell", disable=not progress)
    try:
        if workers > 1:
            import multiprocessing

            with multiprocessing.get_context("fork").Pool(workers) as pool:
                results = []
                for result in pool.imap(_record_cell_job, jobs):
                    results.append(result)
                    bar.update(1)
        else:
            results = []
            for job in jobs:
                results.append(_record_cell_job(job))
                bar.update(1)
        for (terrain, speed, _), (episodes, falls, stats) in zip(cells, results, strict=True):
            for steps, seed in episodes:
                writer.append_episode(
                    steps, source=source.get("kind", "unknown"), terrain=terrain, speed=speed, seed=seed
                )
            kept = sum(len(steps["states"]) for steps, _ in episodes)
            report["cells"].append(
                {"terrain": terrain, "speed": speed, "steps": kept, "fallen_episodes": falls, **stats}
            )
        report["short_cells"] = [
            f"{c['terrain']}@{c['speed']:g}: {c['steps']} of {config.steps_per_cell} steps "
            f"({c['fallen_episodes']} fallen episodes)"
            for c in report["cells"]
            if c["steps"] < config.steps_per_cell
        ]
        bar.close()
        path = writer.close({"record_report": report})
    except BaseException:
        bar.close()
        writer.abort()
        raise
    report["path"] = str(path)
    report["steps"] = sum(c["steps"] for c in report["cells"])
    return report


def _record_cell_job(job) -> tuple[list, int, dict]:
    return _record_cell(*job)


def _record_cell(make_controller, walk, terrain, speed, seed, config, rate) -> tuple[list, int, dict]:
    """-> (episodes [(steps dict, seed)], fallen episodes, controller statistics)."""
    n = config.num_envs
    env = BatchWalkEnv(replace(walk, terrain=terrain), num_envs=n, seed=seed)
    controller = make_controller(n, rate)
    if hasattr(controller, "bind"):
        controller.bind(env)
    noise_rng = np.random.default_rng(seed + 1)
    kept, falls, episodes = 0, 0, []
    noise = config.action_noise
    for _ in range(config.max_rounds):
        if kept >= config.steps_per_cell:
            break
        env.set_command(np.array([0.0, 0.0, 0.0]))  # the operator ramps the speed up from rest
        obs = env.reset()
        controller.reset(np.arange(n))
        info = env.info()
        buffers = [
            {
                k: []
                for k in (
                    "states",
                    "actions",
                    "time",
                    "base_pos",
                    "base_quat",
                    "foot_contact",
                    "command",
                    "terrain_height",
                )
            }
            for _ in range(n)
        ]
        alive = np.ones(n, dtype=bool)
        for step in range(env.max_episode_steps):
            clean = controller.act(obs, info)
            executed = clean + (noise_rng.normal(0, noise, clean.shape) if noise else 0)
            state_before = env.states.copy()
            info_before = info
            obs, terminated, truncated, step_info = env.step(executed)
            for i in np.flatnonzero(alive):
                b = buffers[i]
                b["states"].append(state_before[i])
                b["actions"].append(np.clip(clean[i], env.joint_lower, env.joint_upper))
                b["time"].append(info_before["time"][i])
                b["base_pos"].append(info_before["base_pos"][i])
                b["base_quat"].append(info_before["base_quat"][i])
                b["foot_contact"].append(info_before["foot_contact"][i])
                b["command"].append(info_before["command"][i])
                b["terrain_height"].append(info_before["terrain_height"][i])
            falls += int(np.sum(terminated & alive))
            alive &= ~terminated
            if np.any(terminated | truncated):
                controller.reset(step_info["done_ids"])
            info = env.info()
            env.set_command(
                steer_command(speed, info["base_quat"], time=(step + 1) * env.control_dt, lane_y=info["base_pos"][:, 1])
            )
            if not alive.any() or truncated.any():
                break
        rate_limit = config.noise_backoff_fall_rate
        if rate_limit is not None and np.mean(~alive) > rate_limit:
            noise /= 2
        for i in np.flatnonzero(alive):
            if kept >= config.steps_per_cell:
                break
            take = min(len(buffers[i]["states"]), config.steps_per_cell - kept)
            episodes.append(({k: np.asarray(v[:take]) for k, v in buffers[i].items()}, seed + i))
            kept += take
    stats = controller.statistics() if hasattr(controller, "statistics") else {}
    if config.noise_backoff_fall_rate is not None:
        stats["action_noise_final"] = noise
    return episodes, falls, stats
