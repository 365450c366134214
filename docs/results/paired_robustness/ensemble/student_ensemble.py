"""The `birodiff` command line with one more controller: ``ens:A.pt+B.pt+...``, the mean joint
target of several diffusion students, each sampling with its own seed (the options of ``diffusion``
apply to every member). A measurement, not a shipped controller:

    python docs/results/paired_robustness/ensemble/student_ensemble.py robustness --controller rl \
        --controller "ens:A.pt+B.pt+C.pt" --perturbations all --episodes 40 --seed 100 --workers 2 --out DIR

The registration runs at import, so the spawned evaluation workers (which import this file as their
main module) know the kind too.
"""

from __future__ import annotations

import sys

import numpy as np

from eval import controllers as registry


class MeanOfStudents:
    """(N, 150) observations -> (N, 6) rad: the mean of every member's joint targets."""

    name = "ens"

    def __init__(self, members: list) -> None:
        self.members = members

    def reset(self, ids: np.ndarray) -> None:
        for member in self.members:
            member.reset(ids)

    def act(self, observations: np.ndarray, info: dict | None = None) -> np.ndarray:
        return np.mean([member.act(observations, info) for member in self.members], axis=0)


def _build(path: str | None, options: dict[str, str], seed: int) -> MeanOfStudents:
    paths = str(path).split("+")
    return MeanOfStudents([registry._build_diffusion(p, options, seed + 7919 * i) for i, p in enumerate(paths)])


_resolve = registry.resolve


def _resolve_ensemble(spec: str):
    """``ens:A+B`` is no one file: each member is checked to be a diffusion checkpoint instead."""
    if not spec.startswith("ens:"):
        return _resolve(spec)
    head, _, query = spec.partition("?")
    kind = registry.REGISTRY["ens"]
    for path in head[len("ens:") :].split("+"):
        found = registry.checkpoint_kind(path)
        if found != "diffusion":
            raise registry.ConfigError(f"{path}: a {found} checkpoint, expected diffusion (controller {spec!r})")
    return "ens", kind, head[len("ens:") :], registry._options(spec, kind, query)


registry.resolve = _resolve_ensemble
registry.register("ens", registry.ControllerKind(_build, options=registry.DIFFUSION_OPTIONS, help="students' mean"))

if __name__ == "__main__":
    from eval.cli import main

    sys.exit(main(sys.argv[1:]))
