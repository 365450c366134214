"""How far students' actions are from the RL teacher's on states the students visited, as the robot
executes them (both clipped to the joint ranges).

On 6,000 clean observations of a dataset's validation split (its ``rl_dagger`` episodes: states
students visited under the recipe's perturbations), per command speed, the RMS over joints and
samples (rad) of

- ``error``: clip(S(o)) - clip(T(o)), the student (a controller spec: a diffusion checkpoint acts
  with one DDPM-60 draw, BC deterministically) against the teacher;
- ``spread``: the RMS difference of two draws over sqrt(2), the part of ``error`` that is the
  sampler's randomness (error^2 = bias^2 + spread^2);
- ``bias``: sqrt(error^2 - spread^2).

    python docs/results/paired_robustness/imitation_error.py runs/chainF/rounds/5/aggregate.h5 NAME=SPEC ...

(SPEC: a controller spec of ``birodiff eval``, e.g. ``diffusion:CKPT`` or ``bc:CKPT``; a bare .pt path is a
diffusion checkpoint.)
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch

from biro_model.data.loader import DemoLoader
from biro_model.robot_config import RobotConfig
from eval.controllers import parse_controller
from rl_teacher.policy import RLController


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def main(data: str, students: list[str]) -> dict:
    torch.set_num_threads(2)
    loader = DemoLoader(data, "val", 0.2, 0)
    obs, _ = loader.arrays()
    source = np.concatenate([[ep.source] * ep.length for ep in loader.episodes])
    speed = np.concatenate([[ep.speed] * ep.length for ep in loader.episodes])
    rng = np.random.default_rng(0)
    chosen = np.sort(rng.choice(np.flatnonzero(source == "rl_dagger"), 6000, replace=False))
    o = obs[chosen].astype(np.float32)
    robot = RobotConfig()
    lower, upper = np.asarray(robot.joint_lower), np.asarray(robot.joint_upper)
    teacher = np.clip(RLController().act(o), lower, upper)
    out: dict = {"data": data, "samples": len(o)}
    for spec in students:
        name, _, path = spec.partition("=")
        student = parse_controller(f"diffusion:{path}" if path.endswith(".pt") and ":" not in path else path)[1]()
        first, second = (np.clip(student.act(o, {}), lower, upper) for _ in range(2))
        for v in (0.3, 1.0):
            k = speed[chosen] == v
            error, spread = rms(first[k] - teacher[k]), rms(first[k] - second[k]) / np.sqrt(2)
            bias = float(np.sqrt(max(error**2 - spread**2, 0.0)))
            out[f"{name}@{v:g}"] = {"error": error, "spread": spread, "bias": bias}
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], sys.argv[2:]), indent=1))
