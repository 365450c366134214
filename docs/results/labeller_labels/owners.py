"""Who labelled each sample of a DAgger aggregate, and how the consolidation's noise labels move.

Run from the repository root: python docs/results/labeller_labels/owners.py AGGREGATE.h5 TEACHER PUSH_TEACHER
(e.g. runs/chainQ/rounds/5/aggregate.h5 checkpoints/rl/policy.pt checkpoints/rl_push/policy.pt).
On 40,000 samples drawn from the aggregate: the share each teacher labelled (its clipped action on the
clean observation is the label, ``SampleLabellers.owners``; neither: the MPC demos), the share of
labels with a joint at its range, and, with the consolidation's noise (the env's scale), the rms per
joint of the noisy-observation labels of ``--consolidate-labels labeller`` minus those of ``teacher``.
"""

import json
import sys

import numpy as np
import torch

from biro_model.contract import HISTORY
from biro_model.data.loader import DemoLoader
from biro_model.perturbations import Perturbations
from diffusion.objective import LABEL_MATCH_RAD
from eval.relabel import noise_teacher, sample_labellers

torch.set_num_threads(1)
aggregate, teacher, push_teacher = sys.argv[1:4]
obs, labels = next(DemoLoader(aggregate, split="all").batches(40000, shuffle=True))
width = np.tile(Perturbations(obs_noise=1.0).noise_std(), HISTORY).astype(np.float32)  # (150,) half-widths
noisy = obs + (2 * np.random.default_rng(0).random(obs.shape, dtype=np.float32) - 1) * width
labellers = sample_labellers([teacher, push_teacher], aggregate)
owner = labellers.owners(obs, labels)
ends = [labellers.clip(t.act(obs)) for t in labellers.teachers]  # clipped actions, per teacher
own = np.stack([np.all(np.abs(e - labels) <= LABEL_MATCH_RAD, axis=1) for e in ends])  # (2, N) the label is its
at_range = np.any((labels <= labellers.joint_lower + 1e-6) | (labels >= labellers.joint_upper - 1e-6), axis=1)
one = noise_teacher(teacher)
moved = labellers.response(obs, noisy, labels) - one.response(obs, noisy, labels)  # labeller - teacher labels
print(
    json.dumps(
        {
            "samples": len(obs),
            "teacher": round(float(own[0].mean()), 4),
            "push_teacher": round(float((own[1] & ~own[0]).mean()), 4),
            "neither": round(float((~own.any(axis=0)).mean()), 4),
            "label_at_a_joint_range": round(float(at_range.mean()), 4),
            "labeller_minus_teacher_rms_per_joint": np.sqrt(np.mean(moved**2, axis=0)).round(4).tolist(),
            "on_push_teacher_samples_rms_per_joint": np.sqrt(np.mean(moved[owner == 1] ** 2, axis=0)).round(4).tolist(),
            "on_teacher_samples_rms_per_joint": np.sqrt(np.mean(moved[own[0]] ** 2, axis=0)).round(4).tolist(),
        },
        indent=1,
    )
)
