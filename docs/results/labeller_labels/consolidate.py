"""A DAgger chain's consolidation again with per-sample labeller noise labels, the response unclipped.

Run from the repository root: python docs/results/labeller_labels/consolidate.py CHAIN OUT
(e.g. runs/chainQ runs/chainQL_raw): the consolidation of ``birodiff dagger``'s recipe (its settings
and seed 0, from CHAIN's last round, on its last aggregate) with ``noise_labels="labeller"`` and
``SampleLabellers(clip_response=False)``: each sample's noise labelled with the unclipped response
of the teacher that gave its label (the shipped teacher, the push rounds' rl_push). ``dagger
--consolidate-labels labeller`` is the same with the response clipped.
"""

import sys
from dataclasses import replace
from pathlib import Path

from biro_model.shipped import shipped_checkpoint
from diffusion.continuation import continue_training
from eval.dagger import DaggerConfig
from eval.relabel import sample_labellers

chain, out = Path(sys.argv[1]), Path(sys.argv[2])
last = chain / "rounds" / str(DaggerConfig().total_rounds)
recipe = DaggerConfig().consolidate
assert recipe is not None
config = replace(recipe, seed=0, noise_labels="labeller")
teachers = [shipped_checkpoint("rl"), shipped_checkpoint("rl_push")]
labellers = replace(sample_labellers(teachers, last / "aggregate.h5"), clip_response=False)
summary = continue_training(
    last / "aggregate.h5", out, config, kind="diffusion", init=str(last / "train" / "latest.pt"), teacher=labellers
)
print(summary)
