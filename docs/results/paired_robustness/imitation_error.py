"""How far students' actions are from the RL teacher's on states the students visited, as the robot
executes them (both clipped to the joint ranges).

On the 6,000 clean observations of ``docs/results/noise_labels/agreement.py`` (a dataset's
validation split, its ``rl_dagger`` episodes: states students visited under the recipe's
perturbations), per command speed, the RMS over joints and samples (rad) of

- ``error``: clip(S(o)) - clip(T(o)), the student (a controller spec: a diffusion checkpoint acts
  with one DDPM-60 draw, BC deterministically) against the teacher;
- ``spread``: the RMS difference of two draws over sqrt(2), the part of ``error`` that is the
  sampler's randomness (error^2 = bias^2 + spread^2);
- ``bias``: sqrt(error^2 - spread^2).

    python docs/results/paired_robustness/imitation_error.py runs/chainF/rounds/5/aggregate.h5 NAME=SPEC ...
    python docs/results/paired_robustness/imitation_error.py --noise runs/chainF/rounds/5/aggregate.h5 NAME=SPEC ...

(SPEC: a controller spec of ``birodiff eval``, e.g. ``diffusion:CKPT`` or ``bc:CKPT``; a bare .pt path is a
diffusion checkpoint.)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from biro_model.robot_config import RobotConfig
from eval.controllers import parse_controller
from rl_teacher.policy import RLController

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "noise_labels"))
from agreement import observation_noise, rms, visited_states  # the same 6,000 states


def students_of(specs: list[str]):
    """NAME=SPEC arguments -> (name, controller), a bare .pt path read as a diffusion checkpoint."""
    for spec in specs:
        name, _, path = spec.partition("=")
        yield name, parse_controller(f"diffusion:{path}" if path.endswith(".pt") and ":" not in path else path)[1]()


def main(data: str, students: list[str]) -> dict:
    torch.set_num_threads(2)
    o, speed, _ = visited_states(data)
    robot = RobotConfig()
    lower, upper = np.asarray(robot.joint_lower), np.asarray(robot.joint_upper)
    teacher = np.clip(RLController().act(o), lower, upper)
    out: dict = {"data": data, "samples": len(o)}
    for name, student in students_of(students):
        first, second = (np.clip(student.act(o, {}), lower, upper) for _ in range(2))
        for v in (0.3, 1.0):
            k = speed == v
            error, spread = rms(first[k] - teacher[k]), rms(first[k] - second[k]) / np.sqrt(2)
            bias = float(np.sqrt(max(error**2 - spread**2, 0.0)))
            out[f"{name}@{v:g}"] = {"error": error, "spread": spread, "bias": bias}
    return out


def noise_response(data: str, students: list[str]) -> dict:
    """``--noise``: on the same states with one draw of the env's observation noise (obs_noise = 1),
    both clipped as executed, the RMS of S(o + n) - T(o + n) (``noisy``), of the student's response
    S(o + n) - S(o) and the teacher's, and the cosine of the two responses."""
    torch.set_num_threads(2)
    o, speed, rng = visited_states(data)
    noisy = observation_noise(o, rng)
    robot = RobotConfig()
    lower, upper = np.asarray(robot.joint_lower), np.asarray(robot.joint_upper)
    rl = RLController()
    t_clean, t_noisy = (np.clip(rl.act(x), lower, upper) for x in (o, noisy))
    out: dict = {"data": data, "samples": len(o)}
    for name, student in students_of(students):
        s_clean, s_noisy = (np.clip(student.act(x, {}), lower, upper) for x in (o, noisy))
        for v in (0.3, 1.0):
            k = speed == v
            s_resp, t_resp = s_noisy[k] - s_clean[k], t_noisy[k] - t_clean[k]
            cosine = float(np.sum(s_resp * t_resp) / np.sqrt(np.sum(s_resp**2) * np.sum(t_resp**2)))
            out[f"{name}@{v:g}"] = {
                "noisy": rms(s_noisy[k] - t_noisy[k]),
                "student_response": rms(s_resp),
                "teacher_response": rms(t_resp),
                "response_correlation": cosine,
            }
    return out


if __name__ == "__main__":
    args = sys.argv[1:]
    if args[0] == "--noise":
        print(json.dumps(noise_response(args[1], args[2:]), indent=1))
    else:
        print(json.dumps(main(args[0], args[1:]), indent=1))
