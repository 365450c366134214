"""Gain search for the optimal-control teacher, scored closed loop in MuJoCo.

The teacher's gains (gait timing, step-QP weights, whole-body task gains) interact through the
robot's 2.7 N m joints and soft position PD; hand-tuning them one at a time did not make Bolt walk
uphill at 1 m/s, a search over all of them at once did: the shipped MPCConfig defaults come from
this algorithm (three runs, each started from the last one's best). Use it for another robot or
harder cells: ``birodiff mpc-tune``.

Score of a candidate config, the sum over cells (terrain, speed), each the mean over episodes of
    survival / duration * clip(1 - 3 |v_mean - v_cmd|, 0, 1)
so a cell gives at most 1 (every episode survives, on speed). Cells run in the given order and a
cell whose mean survival is under ``reject_below`` of the duration ends the candidate (put the
hardest cell first: most candidates are then rejected after one short cell).

Search: a (1 + lambda) evolution strategy with random restarts over the fields of SPACE, each
normalised to u in [0, 1] (log-uniform where marked). Generation 0 is the start config and
``population - 1`` Gaussian perturbations of it (sigma0); each later generation is
``population - restarts`` perturbations of the best so far (sigma shrinks by ``sigma_decay`` per
generation down to ``sigma_min``) and ``restarts`` uniform samples. Episodes are deterministic for
a seed, so the same TuneConfig gives the same trials.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from biro_model.errors import ConfigError
from biro_model.parallel import Backend, run_tasks
from mpc_teacher.config import MPCConfig

# MPCConfig field: (low, high, log-uniform)
SPACE: dict[str, tuple[float, float, bool]] = {
    "step_time": (0.14, 0.34, False),
    "step_time_min": (0.06, 0.30, False),  # repaired to <= step_time
    "step_width": (0.06, 0.16, False),
    "max_step_length": (0.2, 0.4, False),
    "weight_time": (0.1, 100.0, True),
    "weight_offset": (3.0, 3000.0, True),
    "base_height": (0.30, 0.40, False),
    "base_pitch_deg": (-8.0, 6.0, False),
    "swing_height": (0.015, 0.07, False),
    "kp_swing": (200.0, 1200.0, True),
    "kd_swing": (15.0, 60.0, True),
    "kp_base_height": (50.0, 300.0, True),
    "kp_orientation": (100.0, 600.0, True),
    "weight_base": (1.0, 20.0, True),
    "weight_orientation": (0.5, 30.0, True),
    "speed_integral": (0.0, 0.6, False),
    "max_acceleration": (0.1, 1.2, False),
    "damping_compensation": (0.0, 1.0, False),
    "swing_lead": (0.7, 1.0, False),
    "touchdown_fraction": (0.4, 0.9, False),
}


@dataclass(frozen=True)
class TuneConfig:
    # (terrain spec, commanded speed m/s), hardest first
    cells: tuple[tuple[str, float], ...] = (("slope:deg=10.2", 1.0), ("slope:deg=5.7", 1.0), ("flat", 1.0))
    episodes: int = 4  # robots per cell
    duration: float = 25.0  # s per episode
    eval_seed: int = 100  # the cells' episode seed (keep it apart from the final evaluation's)
    trials: int = 160  # candidates in all
    population: int = 10  # candidates per generation
    restarts: int = 2  # uniform samples per generation after the first
    sigma0: float = 0.2
    sigma_decay: float = 0.93
    sigma_min: float = 0.05
    reject_below: float = 0.3  # share of the duration
    seed: int = 3  # the search's own random stream
    workers: int = 2  # candidates scored in parallel processes

    def __post_init__(self) -> None:
        if not self.cells:
            raise ConfigError("TuneConfig.cells: expected at least one (terrain, speed) cell")
        if self.population < self.restarts + 1:
            raise ConfigError(
                f"mpc-tune --population: expected >= {self.restarts + 1} (each generation keeps {self.restarts} "
                f"uniform restarts besides its mutants), found {self.population}"
            )
        for name, ok in (
            ("trials", self.trials >= 1),
            ("episodes", self.episodes >= 1),
            ("duration", self.duration > 0),
        ):
            if not ok:
                raise ConfigError(f"mpc-tune --{name}: expected > 0, found {getattr(self, name)}")


def encode(config: MPCConfig) -> np.ndarray:
    """MPCConfig -> u (len(SPACE),) in [0, 1] (values outside the space are clipped)."""
    u = []
    for name, (low, high, log) in SPACE.items():
        value = float(getattr(config, name))
        if log:
            u.append((math.log(max(value, low)) - math.log(low)) / (math.log(high) - math.log(low)))
        else:
            u.append((value - low) / (high - low))
    return np.clip(np.array(u), 0.0, 1.0)


def decode(u: np.ndarray, base: MPCConfig) -> MPCConfig:
    """u in [0, 1] -> ``base`` with the SPACE fields replaced."""
    values: dict[str, Any] = {}
    for (name, (low, high, log)), x in zip(SPACE.items(), np.clip(u, 0.0, 1.0), strict=True):
        values[name] = math.exp(math.log(low) + x * (math.log(high) - math.log(low))) if log else low + x * (high - low)
    values["step_time_min"] = min(values["step_time_min"], values["step_time"])
    return replace(base, **values)


def cell_score(survival_s: np.ndarray, speed_mean: np.ndarray, duration: float, command: float) -> float:
    """Mean over episodes of survival share times speed-tracking share (see the module docstring)."""
    share = np.asarray(survival_s) / duration
    tracking = np.clip(1.0 - 3.0 * np.abs(np.asarray(speed_mean) - command), 0.0, 1.0)
    return float(np.mean(share * tracking))


def score(config: MPCConfig, tune: TuneConfig) -> dict:
    """Closed-loop score of one config: {"score", "cells": [{terrain, speed, survival, speed_mean, score}]}."""
    from biro_model.episodes import walk_cell
    from biro_model.walk_batch import WalkConfig
    from mpc_teacher.controller import MPCController

    total, cells = 0.0, []
    for terrain, speed in tune.cells:
        walk = WalkConfig(terrain=terrain, episode_s=tune.duration)
        metrics, _ = walk_cell(MPCController(tune.episodes, config), walk, tune.episodes, speed, tune.eval_seed)
        episodes = metrics.episodes()
        survival = np.array([e["survival_s"] for e in episodes])
        speed_mean = np.array([e["speed_mean"] or 0.0 for e in episodes])  # no speed: no tracking
        s = cell_score(survival, speed_mean, tune.duration, speed)
        total += s
        cells.append(
            {
                "terrain": terrain,
                "speed": speed,
                "survival_share": float(survival.mean() / tune.duration),
                "speed_mean": float(speed_mean.mean()),
                "score": s,
            }
        )
        if survival.mean() < tune.reject_below * tune.duration:
            break
    return {"score": total, "cells": cells}


def _score_task(item: tuple[MPCConfig, TuneConfig]) -> dict:
    return score(*item)


def tune(
    tune_config: TuneConfig,
    out: str | Path,
    start: MPCConfig | None = None,
    progress: bool = True,
    ray: str | None = None,
) -> dict:
    """Run the search (candidates in ``workers`` local processes, or on Ray: ``ray`` "local" or a
    cluster address); write ``out``/trials.jsonl (one line per candidate, appended as each generation
    ends) and ``out``/best.json (the best config so far, rewritten atomically after every generation,
    loadable by ``mpc_teacher.config.load_config``). Returns the summary (also in best.json)."""
    from tqdm import tqdm

    from biro_model.atomic import write_json

    out = Path(out)
    trials_path = out / "trials.jsonl"
    if trials_path.exists():
        raise ConfigError(f"{trials_path}: exists; choose a fresh --out (a search is not resumed into old trials)")
    out.mkdir(parents=True, exist_ok=True)
    start = start or MPCConfig()
    rng = np.random.default_rng(tune_config.seed)
    dim = len(SPACE)
    best_u, best = encode(start), {"score": -math.inf}
    sigma = tune_config.sigma0
    population = [best_u] + [
        np.clip(best_u + sigma * rng.standard_normal(dim), 0, 1) for _ in range(tune_config.population - 1)
    ]
    done, began = 0, time.perf_counter()
    bar = tqdm(total=tune_config.trials, desc="mpc-tune candidates", unit="cfg", disable=not progress)
    pool = None
    backend = Backend(workers=tune_config.workers, ray=ray) if ray else None
    if tune_config.workers > 1 and backend is None:
        import multiprocessing

        pool = multiprocessing.get_context("spawn").Pool(tune_config.workers)
    try:
        with trials_path.open("a") as log:
            while done < tune_config.trials:
                population = population[: tune_config.trials - done]
                configs = [decode(u, start) for u in population]
                if done == 0:
                    configs[0] = start  # exactly (decode(encode(x)) rounds in the last digits)
                tasks = [(c, tune_config) for c in configs]
                if backend is not None:  # Ray: each candidate a task, results in candidate order
                    results = [r for _, r in run_tasks(_score_task, tasks, backend, ordered=True)]
                else:
                    results = pool.map(_score_task, tasks) if pool else [_score_task(t) for t in tasks]
                for u, config, result in zip(population, configs, results, strict=True):
                    record = {"trial": done, **result, "config": asdict(config)}
                    log.write(json.dumps(record) + "\n")
                    done += 1
                    if result["score"] > best["score"]:
                        best_u, best = u, record
                log.flush()
                write_json(out / "best.json", {**best, "tune": asdict(tune_config), "trials_done": done})
                bar.update(len(population))
                bar.set_postfix(best=f"{best['score']:.3f} of {len(tune_config.cells)}")
                sigma = max(tune_config.sigma_min, sigma * tune_config.sigma_decay)
                population = [
                    np.clip(best_u + sigma * rng.standard_normal(dim), 0, 1)
                    for _ in range(tune_config.population - tune_config.restarts)
                ] + [rng.uniform(0, 1, dim) for _ in range(tune_config.restarts)]
    finally:
        bar.close()
        if pool:
            pool.close()
            pool.join()
    return {
        "best_score": best["score"],
        "max_score": float(len(tune_config.cells)),
        "best_cells": best["cells"],
        "trials": done,
        "wall_s": time.perf_counter() - began,
        "best": str(out / "best.json"),
        "trials_log": str(trials_path),
    }
