"""A DAgger chain's consolidation again with per-sample labeller noise labels, other variants of them.

Run from the repository root:
    python docs/results/labeller_labels/consolidate.py CHAIN OUT RESPONSE [TEACHER ...]
RESPONSE ``raw`` or ``clipped``, TEACHER shipped RL checkpoints by name (default: rl rl_push).
E.g. ``runs/chainQ runs/chainQL_raw raw``: the consolidation of ``birodiff dagger``'s recipe (its
settings and seed, from CHAIN's last round, on its last aggregate) with ``noise_labels="labeller"``
and ``SampleLabellers(clip_response=False)``: each sample's noise labelled with the unclipped response
of the teacher that gave its label. ``runs/chainQ runs/chainQ_clip clipped rl``: the recipe's one
teacher, its response clipped to the joint ranges. ``dagger --consolidate-labels labeller`` is
``clipped rl rl_push``; the recipe (``teacher``) is ``raw rl``.
"""

import json
import sys
from dataclasses import replace
from pathlib import Path

from biro_model.shipped import shipped_checkpoint
from diffusion.continuation import continue_training
from eval.dagger import DaggerConfig
from eval.relabel import sample_labellers

chain, out, response = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
assert response in ("raw", "clipped"), f"RESPONSE: expected raw or clipped, found {response!r}"
names = sys.argv[4:] or ["rl", "rl_push"]
last = chain / "rounds" / str(DaggerConfig().total_rounds)
recipe = DaggerConfig().consolidate
assert recipe is not None
seed = json.loads((chain / "dagger.json").read_text())["settings"]["seed"]  # as `birodiff dagger --seed`
config = replace(recipe, seed=seed, noise_labels="labeller")
labellers = sample_labellers([shipped_checkpoint(n) for n in names], last / "aggregate.h5")
labellers = replace(labellers, clip_response=response == "clipped")
summary = continue_training(
    last / "aggregate.h5", out, config, kind="diffusion", init=str(last / "train" / "latest.pt"), teacher=labellers
)
print(summary)
