"""The two teachers' response to the consolidation's observation noise on the same states.

Run from the repository root: python docs/results/push_teacher_labels/noise_response.py LABELS.h5...
(e.g. runs/chainQ/rounds/4/labels.h5, a push round's, and runs/chainQ/rounds/1/labels.h5). Prints,
per joint over 20,000 states, each teacher's response T(o + n) - T(o) (rms), the rms of their
difference and their correlation, with the consolidation's noise (the env's scale, obs_noise 1).
"""

import sys

import numpy as np
import torch

from biro_model.contract import HISTORY
from biro_model.data.loader import DemoLoader
from biro_model.perturbations import Perturbations
from rl_teacher.policy import RLController

torch.set_num_threads(1)


def rms(x: np.ndarray) -> np.ndarray:
    """(N, 6) -> (6,) root mean square per joint."""
    return np.sqrt(np.mean(x**2, axis=0)).round(3)


shipped = RLController("checkpoints/rl/policy.pt").act
push = RLController("checkpoints/rl_push/policy.pt").act
width = np.tile(Perturbations(obs_noise=1.0).noise_std(), HISTORY).astype(np.float32)  # (150,) half-widths
for path in sys.argv[1:]:
    obs, _ = next(DemoLoader(path, split="all").batches(20000, shuffle=True))
    noisy = obs + (2 * np.random.default_rng(0).random(obs.shape, dtype=np.float32) - 1) * width
    a, b = shipped(noisy) - shipped(obs), push(noisy) - push(obs)  # (N, 6) each

    print(path)
    print("  shipped teacher's response, rms per joint:", rms(a))
    print("  push teacher's response, rms per joint:   ", rms(b))
    print("  their difference, rms per joint:          ", rms(a - b))
    print(
        "  correlation per joint:                    ",
        [round(float(np.corrcoef(a[:, j], b[:, j])[0, 1]), 2) for j in range(6)],
    )
