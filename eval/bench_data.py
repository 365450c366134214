"""``birodiff bench data``: merge and load throughput on a generated dataset pair, and peak memory.

The pair is synthetic but valid (finite, in-range targets, unit gravity, regular time), 250,000
steps each (500,000 together), written through the project's writer.
"""

from __future__ import annotations

import resource
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from biro_model.contract import ControlRate
from biro_model.dataset_io import DatasetWriter
from biro_model.dataset_merge import merge_datasets
from biro_model.dataset_schema import build_metadata
from biro_model.demo_loader import DemoLoader
from biro_model.robot_config import RobotConfig


def synthetic_dataset(
    path: Path,
    steps: int,
    source: str,
    seed: int,
    episode_steps: int = 500,
    control_hz: float = 50.0,
    robot: RobotConfig | None = None,
) -> Path:
    robot = robot or RobotConfig()
    rng = np.random.default_rng(seed)
    rate = ControlRate(control_hz=control_hz)
    writer = DatasetWriter(path, build_metadata(robot, rate, {"kind": source, "config_hash": "synthetic"}))
    lower, upper = np.asarray(robot.joint_lower), np.asarray(robot.joint_upper)
    block, rows = 50_000, []
    written = 0
    while written < steps:
        n = min(block, steps - written)
        states = rng.normal(0, 0.3, (n, 30)).astype(np.float32)
        gravity = rng.normal([0, 0, -1], 0.05, (n, 3))
        states[:, 6:9] = gravity / np.linalg.norm(gravity, axis=1, keepdims=True)
        t = (np.arange(n) % episode_steps) / control_hz
        data = {
            "states": states,
            "actions": rng.uniform(lower, upper, (n, 6)).astype(np.float32),
            "time": t,
            "base_pos": rng.normal(0, 1, (n, 3)).astype(np.float32),
            "base_quat": np.tile([1, 0, 0, 0], (n, 1)).astype(np.float32),
            "foot_contact": rng.integers(0, 2, (n, 2)).astype(np.uint8),
            "command": np.tile([1.0, 0, 0], (n, 1)).astype(np.float32),
            "terrain_height": np.zeros(n, dtype=np.float32),
        }
        starts = np.arange(0, n, episode_steps)
        rows = [(written + s, min(episode_steps, n - s), source, "flat", 1.0, seed) for s in starts]
        writer.append_block(data, rows)
        written += n
    return writer.close()


def bench_data(steps: int = 500_000, seed: int = 0, folder: str | None = None) -> dict:
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        tmp = Path(tmp)
        a = synthetic_dataset(tmp / "a.h5", steps // 2, "rl", seed)
        b = synthetic_dataset(tmp / "b.h5", steps - steps // 2, "mpc", seed + 1)
        disk = a.stat().st_size + b.stat().st_size
        start = time.perf_counter()
        report = merge_datasets([a, b], tmp / "merged.h5")
        merge_s = time.perf_counter() - start
        merged_disk = (tmp / "merged.h5").stat().st_size

        tracemalloc.start()
        start = time.perf_counter()
        loader = DemoLoader(tmp / "merged.h5", split="all")
        samples = 0
        for obs, _ in loader.batches(4000, shuffle=True, seed=seed):
            samples += len(obs)
        load_s = time.perf_counter() - start
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        loader.close()
    return {
        "steps": report.steps,
        "merge_s": merge_s,
        "merge_steps_per_s": report.steps / merge_s,
        "load_steps_per_s": samples / load_s,
        "dataset_bytes_on_disk": merged_disk,
        "inputs_bytes_on_disk": disk,
        "load_peak_bytes": peak,
        "load_peak_over_disk": peak / merged_disk,
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "target_merge_s": 10.0,
        "target_peak_over_disk": 2.0,
    }
