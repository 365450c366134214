"""``birodiff pipeline --preset smoke|quick|paper``: RL demos (shipped RL checkpoint), MPC demos,
merge with checks, train the diffusion policy, evaluate: one command with embedded defaults.

Both teachers are recorded in the six training cells (the paper's Table I: flat and 5.7/10.2 deg
slopes at 0.3 and 1.0 m/s), equal steps per cell, and merged unbalanced (equal already). The
``quick`` preset is the shipped recipe (`make data`, the diffusion_merged training) with a short
evaluation: the same seeds give the same data (arrays digests equal to `make data`'s) and the same
training.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

from biro_model.data.merge import merge_datasets
from biro_model.data.recorder import RecordConfig, record_demos
from diffusion.config import TrainConfig
from diffusion.train import train
from eval.controllers import parse_controller
from eval.evaluate import EvalConfig, evaluate
from eval.report import write_outputs
from eval.startup import startup_check


@dataclass(frozen=True)
class Preset:
    steps_per_cell: int
    episode_s: float
    envs: int
    epochs: int
    batch: int
    eval_episodes: int
    eval_duration: float
    eval_terrains: tuple[str, ...]
    eval_speeds: tuple[float, ...] = (0.3, 1.0)
    noise_backoff: float | None = None  # RecordConfig.noise_backoff_fall_rate of both teachers' demos
    note: str = ""  # printed with the results


PRESETS = {
    "smoke": Preset(
        steps_per_cell=150,
        episode_s=3.0,
        envs=2,
        epochs=2,
        batch=500,
        eval_episodes=1,
        eval_duration=3.0,
        eval_terrains=("flat",),
        eval_speeds=(0.3,),
        note="smoke checks that every stage runs (seconds of data, 2 epochs): its policy is not expected to walk",
    ),
    # The shipped checkpoints' scale (250,000 pairs, 150 epochs) with a short evaluation. Smaller
    # recipes measured worse: 30 epochs on 4,000 steps per cell fell at once everywhere, 100 epochs
    # on 10,000 steps per cell walked a third of the episodes.
    "quick": Preset(
        steps_per_cell=25_000,
        episode_s=5.0,
        envs=8,
        epochs=150,
        batch=4000,
        eval_episodes=3,
        eval_duration=20.0,
        eval_terrains=("flat", "slope:deg=10.2", "rough", "rough_slope", "steps", "discrete"),
    ),
    # The paper's scale: 500,500 pairs (12 cells, 6 per teacher, of 41,709: 500,508), its evaluation set.
    # Its 20 s episodes need the noise back-off: under DART noise 0.03 the MPC teacher falls on the
    # 10.2 deg slope at 1 m/s within 2.6-13 s (16 of 16 robots in 20 s; 13 of 16 at 0.02, 1 of 16 at
    # 0.01, none without noise), which filled 17,000 of that cell's 41,709 steps in 50 rounds.
    # (5 s MPC episodes instead filled it, but trained a policy that walked like the MPC-only one.)
    "paper": Preset(
        steps_per_cell=41_709,
        episode_s=20.0,
        noise_backoff=0.5,
        envs=16,
        epochs=200,
        batch=4000,
        eval_episodes=10,
        eval_duration=60.0,
        eval_terrains=("flat", "slope:deg=10.2", "slope:deg=18.4", "rough", "rough_slope", "steps", "discrete"),
    ),
}
CELLS = (("flat", "slope:deg=5.7", "slope:deg=10.2"), (0.3, 1.0))  # (terrains, speeds) of both teachers


def _record_teachers(p: Preset, data: Path, seed: int, progress: bool, timings: dict) -> tuple[dict, dict, str]:
    """Both teachers' demos in the training cells, with the Makefile recipe's recording settings
    (`make data`): RL with DART noise 0.05 on twice ``envs`` robots, then MPC with 0.03 on ``envs``,
    starting from rest on the foot the RL teacher lifts first (one start mode in the merged data,
    docs/2026-12-17-curriculum-student.md), so `quick` reproduces the shipped data exactly.
    -> (rl report, mpc report, that foot)."""
    from biro_model.data.merge import first_swing_of
    from biro_model.provenance import code_revision
    from mpc_teacher.config import MPCConfig
    from mpc_teacher.controller import demo_source, make_mpc
    from rl_teacher.policy import DEFAULT_CHECKPOINT, RLController

    base = RecordConfig(
        steps_per_cell=p.steps_per_cell,
        episode_s=p.episode_s,
        num_envs=p.envs,
        seed=seed,
        action_noise=0.03,
        noise_backoff_fall_rate=p.noise_backoff,
        terrains=CELLS[0],
        speeds=CELLS[1],
    )
    t0 = time.time()
    rl_path = data / "rl.h5"
    checkpoint = str(DEFAULT_CHECKPOINT)
    rl_report = record_demos(
        lambda n, rate: RLController(checkpoint),
        replace(base, seed=seed + 10, num_envs=2 * p.envs, action_noise=0.05),
        rl_path,
        {"kind": "rl", "checkpoint": checkpoint, "code": code_revision()},
        overwrite=True,
        progress=progress,
    )
    timings["rl_demos_s"] = time.time() - t0
    foot = first_swing_of(rl_path) or MPCConfig().first_swing
    t0 = time.time()
    config = MPCConfig(first_swing=foot)
    mpc_report = record_demos(
        partial(make_mpc, config=config),
        base,
        data / "mpc.h5",
        demo_source(config),
        overwrite=True,
        progress=progress,
        workers=2,
    )
    timings["mpc_demos_s"] = time.time() - t0
    return rl_report, mpc_report, foot


def run_pipeline(preset: str, out: str | Path, seed: int = 0, progress: bool = True) -> dict:
    p = PRESETS[preset]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict = {}
    start = time.time()
    data = out / "data"
    rl_report, mpc_report, first_swing = _record_teachers(p, data, seed, progress, timings)
    rl_path, mpc_path = data / "rl.h5", data / "mpc.h5"
    short_cells = [f"mpc {c}" for c in mpc_report["short_cells"]] + [f"rl {c}" for c in rl_report["short_cells"]]
    for cell in short_cells:
        print(f"warning: demo cell {cell}: the teacher fell too often to fill it", file=sys.stderr)
    t0 = time.time()
    merged = merge_datasets([rl_path, mpc_path], data / "merged.h5", balance="none", overwrite=True)
    timings["merge_s"] = time.time() - t0
    t0 = time.time()
    summary = train(
        data / "merged.h5",
        out / "diffusion",
        TrainConfig(epochs=p.epochs, batch_size=p.batch, lr=1e-3, seed=seed, save_every=max(p.epochs // 4, 1)),
        progress=progress,
    )
    timings["train_s"] = time.time() - t0
    t0 = time.time()
    policy = parse_controller(f"diffusion:{out / 'diffusion' / 'best.pt'}", seed)
    startup = startup_check(policy[1])  # the check `birodiff ship` gates on, reported here
    timings["startup_check_s"] = time.time() - t0
    t0 = time.time()
    controllers = dict([policy, parse_controller("rl", seed)])
    config = EvalConfig(
        terrains=p.eval_terrains, speeds=p.eval_speeds, episodes=p.eval_episodes, duration=p.eval_duration, seed=seed
    )
    results = evaluate(controllers, config, progress=progress, workers=os.cpu_count() or 1)
    timings["eval_s"] = time.time() - t0
    results["command"] = f"birodiff pipeline --preset {preset} --seed {seed} --out {out}"
    results["pipeline"] = {
        "preset": preset,
        "timings": timings,
        "total_s": time.time() - start,
        "merged_steps": merged.steps,
        "first_swing": first_swing,  # of both teachers from rest
        "short_cells": short_cells,
        "train": summary,
        "startup_check": startup,
    }
    write_outputs(results, out)
    (out / "pipeline.json").write_text(json.dumps(results["pipeline"], indent=2, default=str))
    return results
