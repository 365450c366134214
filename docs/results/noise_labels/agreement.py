"""How closely students follow the RL teacher on clean and on noisy observations.

On 6,000 observations of a dataset's validation split (its ``rl_dagger`` episodes: states the students
visited under the recipe's perturbations), each with one draw of the env's observation noise
(obs_noise = 1): the RMS over joints and samples (rad) of

- ``clean``: S(o) - T(o), the student against the teacher on the clean observation;
- ``noisy``: S(o + n) - T(o + n), against what the teacher does on the noisy one;
- ``student_response`` / ``teacher_response``: S(o + n) - S(o) and T(o + n) - T(o);
- ``response_correlation``: the cosine of the two responses.

S is the student's deterministic DDIM-10 sample (its mean action, not one draw of it).

    python docs/results/noise_labels/agreement.py runs/chainA/rounds/5/aggregate.h5 NAME=CKPT ... > agreement.json
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch

from biro_model.data.loader import DemoLoader
from biro_model.perturbations import Perturbations
from diffusion.policy import DiffusionController
from rl_teacher.policy import RLController


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def visited_states(data: str, samples: int = 6000) -> tuple[np.ndarray, np.ndarray, np.random.Generator]:
    """``samples`` observations (float32, (n, 150)) of the validation split's ``rl_dagger`` episodes,
    each one's command speed, and the generator that drew them (its next draws: the noise)."""
    loader = DemoLoader(data, "val", 0.2, 0)
    obs, _ = loader.arrays()
    source = np.concatenate([[ep.source] * ep.length for ep in loader.episodes])
    speed = np.concatenate([[ep.speed] * ep.length for ep in loader.episodes])
    rng = np.random.default_rng(0)
    chosen = np.sort(rng.choice(np.flatnonzero(source == "rl_dagger"), samples, replace=False))
    return obs[chosen].astype(np.float32), speed[chosen], rng


def observation_noise(o: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One draw of the env's observation noise (obs_noise = 1) on each observation."""
    width = np.tile(Perturbations(obs_noise=1).noise_std(), 5).astype(np.float32)  # (150,)
    return o + rng.uniform(-1, 1, o.shape).astype(np.float32) * width


def main(data: str, students: list[str]) -> dict:
    torch.set_num_threads(1)
    o, speed, rng = visited_states(data)
    noisy = observation_noise(o, rng)
    teacher = RLController()
    t_clean, t_noisy = teacher.act(o), teacher.act(noisy)
    out: dict = {"data": data, "samples": len(o)}
    for spec in students:
        name, _, path = spec.partition("=")
        student = DiffusionController(path, sampler="ddim", steps=10, deterministic=True)
        s_clean, s_noisy = student.act(o), student.act(noisy)
        for v in (0.3, 1.0):
            k = speed == v
            s_resp, t_resp = s_noisy[k] - s_clean[k], t_noisy[k] - t_clean[k]
            out[f"{name}@{v:g}"] = {
                "clean": rms(s_clean[k] - t_clean[k]),
                "noisy": rms(s_noisy[k] - t_noisy[k]),
                "student_response": rms(s_resp),
                "teacher_response": rms(t_resp),
                "response_correlation": float(np.sum(s_resp * t_resp) / np.sqrt(np.sum(s_resp**2) * np.sum(t_resp**2))),
            }
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], sys.argv[2:]), indent=1))
