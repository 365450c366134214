"""``birodiff bench eval``: the same evaluation with local worker processes and on Ray, episodes per
second of each and their ratio (the Ray backend's cost on one machine, before it scales out), and
whether the two gave the same results cell by cell.

Ray's instance is started before the timing (a cluster is up before its jobs); each backend then
runs the evaluation once untimed (local: Python's workers spawn per job; Ray: its workers start
once) and once timed.
"""

from __future__ import annotations

import time

from biro_model.parallel import Backend


def bench_eval(workers: int = 2, episodes: int = 4, duration: float = 10.0, seed: int = 0, ray: str = "local") -> dict:
    from biro_model.parallel import check_ray
    from eval.controllers import parse_controller
    from eval.evaluate import EvalConfig, evaluate

    check_ray()
    controllers = dict([parse_controller("rl", seed), parse_controller("diffusion", seed)])
    config = EvalConfig(terrains=("flat", "rough"), speeds=(0.3, 1.0), episodes=episodes, duration=duration, seed=seed)
    total = len(controllers) * len(config.terrains) * len(config.speeds) * episodes
    rates, results = {}, {}
    for name, backend in (("local", Backend(workers=workers)), ("ray", Backend(workers=workers, ray=ray))):
        if name == "ray":
            evaluate(controllers, EvalConfig(terrains=("flat",), speeds=(0.3,), episodes=1, duration=0.2),
                     progress=False, backend=backend)  # fmt: skip  # Ray up and its workers started
        started = time.perf_counter()
        results[name] = evaluate(controllers, config, progress=False, backend=backend)
        rates[name] = total / (time.perf_counter() - started)
    ratio = rates["ray"] / rates["local"]
    return {
        "episodes": total,
        "cells": len(results["local"]["cells"]),
        "workers": workers,
        "local_episodes_per_s": rates["local"],
        "ray_episodes_per_s": rates["ray"],
        "ray_vs_local": ratio,
        "results_equal": results["local"]["cells"] == results["ray"]["cells"],
        "target_ratio": 0.9,
        "target_met": bool(ratio >= 0.9 and results["local"]["cells"] == results["ray"]["cells"]),
    }
