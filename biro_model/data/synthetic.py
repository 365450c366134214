"""A synthetic but valid dataset (finite, in-range joint targets, unit projected gravity, regular
time), written through the project's writer: the data the benches and tests use when no teacher
has to walk."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biro_model.contract import ACTION_DIM, STATE_DIM, STATE_SLICES, ControlRate
from biro_model.data.io import DatasetWriter
from biro_model.data.schema import build_metadata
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
    """``steps`` steps in episodes of ``episode_steps``, all of ``source``, seeded; -> the path."""
    robot = robot or RobotConfig()
    rng = np.random.default_rng(seed)
    rate = ControlRate(control_hz=control_hz)
    writer = DatasetWriter(path, build_metadata(robot, rate, {"kind": source, "config_hash": "synthetic"}))
    lower, upper = np.asarray(robot.joint_lower), np.asarray(robot.joint_upper)
    block, rows = 50_000, []
    written = 0
    while written < steps:
        n = min(block, steps - written)
        states = rng.normal(0, 0.3, (n, STATE_DIM)).astype(np.float32)
        gravity = rng.normal([0, 0, -1], 0.05, (n, 3))
        states[:, STATE_SLICES["projected_grav"]] = gravity / np.linalg.norm(gravity, axis=1, keepdims=True)
        t = (np.arange(n) % episode_steps) / control_hz
        data: dict[str, np.ndarray] = {
            "states": states,
            "actions": rng.uniform(lower, upper, (n, ACTION_DIM)).astype(np.float32),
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
