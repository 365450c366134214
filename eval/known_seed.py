"""Seeds of a study trained and evaluated elsewhere (``seed-study --known``): their figures read from
an ``eval`` results.json after a check that they were measured under the study's protocol."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from biro_model.errors import ConfigError
from eval.evaluate import EvalConfig

# What makes two evaluations of a cell the same measurement (the cells themselves may differ: each
# of the study's cells must be among those evaluated).
PROTOCOL_KEYS = ("episodes", "duration", "seed", "warmup_s", "perturb")


@dataclass(frozen=True)
class KnownSeed:
    """A seed of the recipe trained and evaluated elsewhere under the study's protocol (the shipped
    checkpoints, in ``make table``'s results): its stages' figures are read from ``results`` (an
    ``eval`` results.json) under their controller names, not trained or run again. Evaluation is
    deterministic per checkpoint and episode seed, so they are what the study would measure."""

    seed: int
    results: str
    names: dict[str, str]  # stage -> the controller's name in ``results``


def parse_known(text: str) -> KnownSeed:
    """``SEED:RESULTS.json:student=NAME,dagger=NAME,delay=NAME`` -> KnownSeed. A name is a controller
    label of the results, which may hold colons and options (``diffusion:runs/x/best.pt?steps=10``)."""
    head, _, rest = text.partition(":")
    path, found, pairs = rest.partition(":student=")
    pairs = f"student={pairs}" if found else ""
    names = dict(pair.split("=", 1) for pair in pairs.split(",") if "=" in pair)
    if not head.strip().lstrip("-").isdigit() or not path or not names or len(names) != len(pairs.split(",")):
        raise ConfigError(f"--known {text!r}: expected SEED:RESULTS.json:student=NAME[,dagger=NAME[,delay=NAME]]")
    return KnownSeed(int(head), path, names)


def known_results(known: KnownSeed, stages: tuple[str, ...], config: EvalConfig, sweeps: tuple[str, ...]) -> dict:
    """A known seed's cells and sweeps (each controller renamed ``<name> (seed <s>)``), after checking
    that they were measured under the study's protocol and cover its cells: a clear error otherwise."""
    where = f"--known {known.seed}: {known.results}"
    if sorted(known.names) != sorted(stages):
        raise ConfigError(f"{where}: expected the stages {', '.join(stages)}, found {', '.join(sorted(known.names))}")
    try:
        results = json.loads(Path(known.results).read_text())
        found = results["config"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ConfigError(f"{where}: not an eval results.json ({error})") from None
    expected = json.loads(json.dumps({k: v for k, v in vars(config).items() if k in PROTOCOL_KEYS}, default=vars))
    for key in PROTOCOL_KEYS:
        if found.get(key) != expected[key]:
            raise ConfigError(f"{where}: evaluated with {key} = {found.get(key)}, the study's is {expected[key]}")
    renamed = {name: f"{name} (seed {known.seed})" for name in known.names.values()}
    cells = [
        {**c, "controller": renamed[c["controller"]]} for c in results.get("cells", []) if c["controller"] in renamed
    ]
    tops = [
        {**w, "controller": renamed[w["controller"]]}
        for w in results.get("sweeps", [])
        if w["controller"] in renamed and w["sweep"] in sweeps
    ]
    for stage, name in known.names.items():
        have = {(c["terrain"], c["speed"]) for c in cells if c["controller"] == renamed[name]}
        missing = [f"{t} @ {v:g}" for t in config.terrains for v in config.speeds if (t, v) not in have]
        swept = {(w["sweep"], w["speed"]) for w in tops if w["controller"] == renamed[name]}
        missing += [f"sweep {w} @ {v:g}" for w in sweeps for v in config.speeds if (w, v) not in swept]
        if missing:
            raise ConfigError(f"{where}: controller {name!r} ({stage}) lacks {', '.join(missing[:3])}")
    return {"cells": cells, "sweeps": tops, "names": {st: renamed[n] for st, n in known.names.items()}}
