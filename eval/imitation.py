"""How closely a policy reproduces a dataset's labels, open loop: the action error per source, cell,
joint and episode phase, with its tail and its worst steps.

A validation loss is one number, averaged over every step; a student that fits a teacher's gait
well but misses the first steps from rest, or one joint at one phase, has nearly the same loss as
one that does not. This report splits the error where closed-loop failures start: the episode start
(the first ``start_s`` seconds from rest, where two teachers' start modes can conflict for one
observation) against the walk after it, per (source, terrain, speed) cell and per joint, with the
quantiles of the absolute error and the worst steps themselves.

The policy acts on each step's observation (the contract history of the recorded states, as in
training) and its first action is compared with the label; nothing is stepped in physics. Only
controllers that read the observation alone can be scored: the MPC teacher's action depends on its
own gait state, which a recorded step does not carry.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biro_model.contract import histories_from_episode
from biro_model.data.io import DatasetReader, Episode
from biro_model.errors import ConfigError

QUANTILES = (0.5, 0.99, 0.999, 1.0)


@dataclass(frozen=True)
class ImitationConfig:
    # Episodes drawn per (source, terrain, speed) cell, at random with ``seed`` (0: every episode).
    episodes_per_cell: int = 16
    # The start phase: steps of an episode that starts from rest (time 0) up to this time (s).
    start_s: float = 1.0
    worst: int = 5  # the worst steps listed (largest absolute error of one joint)
    batch: int = 2048  # observations per policy call
    seed: int = 0

    def __post_init__(self) -> None:
        if self.episodes_per_cell < 0:
            raise ConfigError(f"ImitationConfig.episodes_per_cell: expected >= 0, found {self.episodes_per_cell}")
        if self.start_s < 0:
            raise ConfigError(f"ImitationConfig.start_s: expected >= 0 s, found {self.start_s}")
        if self.batch < 1:
            raise ConfigError(f"ImitationConfig.batch: expected >= 1, found {self.batch}")


def _draw(episodes: list[Episode], config: ImitationConfig) -> dict[tuple, list[Episode]]:
    """(source, terrain, speed) -> the cell's episodes to score, in file order."""
    cells: dict[tuple, list[Episode]] = defaultdict(list)
    for ep in episodes:
        if ep.length > 0:
            cells[(ep.source, ep.terrain, ep.speed)].append(ep)
    rng = np.random.default_rng(config.seed)
    chosen: dict[tuple, list[Episode]] = {}
    for key in sorted(cells):
        group = cells[key]
        if config.episodes_per_cell and len(group) > config.episodes_per_cell:
            picked = np.sort(rng.choice(len(group), config.episodes_per_cell, replace=False))
            group = [group[i] for i in picked]
        chosen[key] = group
    return chosen


def _stats(error: np.ndarray) -> dict:
    """(n, 6) action errors (rad) -> the summary of one group of steps."""
    if len(error) == 0:
        return {"steps": 0}
    absolute = np.abs(error)
    return {
        "steps": len(error),
        "mse": float(np.mean(error**2)),
        "rmse_per_joint": np.sqrt(np.mean(error**2, axis=0)).round(5).tolist(),
        "bias_per_joint": error.mean(axis=0).round(5).tolist(),
        "abs_quantiles": {f"{q:g}": float(np.quantile(absolute, q)) for q in QUANTILES},
    }


def imitation_report(controller_spec: str, data: str | Path, config: ImitationConfig | None = None) -> dict:
    """Score ``controller_spec`` (a controller spec of ``birodiff eval``) on the labels of ``data``.

    -> {"controller", "data", "config", "joint_names", "cells": [...], "overall": {...}, "worst": [...]};
    each cell is {source, terrain, speed, episodes, start: stats, walk: stats, start_share}, where
    ``start_share`` is the start phase's share of the cell's total squared error."""
    from eval.controllers import parse_controller, resolve

    config = config or ImitationConfig()
    name, kind = resolve(controller_spec)[:2]
    if not kind.observation_only:
        raise ConfigError(
            f"controller {controller_spec!r}: cannot be scored on recorded steps (a {name} controller's "
            "action depends on its own episode's state, not on the observation alone)"
        )
    with DatasetReader(data) as reader:
        joint_names = list(reader.metadata["robot"]["joint_names"])
        by_cell = _draw(reader.episodes(), config)
        episodes = [ep for group in by_cell.values() for ep in group]
        if not episodes:
            raise ConfigError(f"{data}: no episodes to score")
        observations, labels, times, owner = [], [], [], []
        for k, ep in enumerate(episodes):
            states = reader.read("states", ep.start, ep.start + ep.length)
            observations.append(histories_from_episode(states))
            labels.append(reader.read("actions", ep.start, ep.start + ep.length))
            times.append(reader.read("time", ep.start, ep.start + ep.length))
            owner.append(np.full(ep.length, k))
    obs, label = np.concatenate(observations), np.concatenate(labels).astype(np.float64)
    time, owner_of = np.concatenate(times), np.concatenate(owner)

    controller = parse_controller(controller_spec, config.seed)[1]()
    actions = np.empty_like(label)
    for lo in range(0, len(obs), config.batch):
        hi = min(lo + config.batch, len(obs))
        controller.reset(np.arange(hi - lo))  # each row is its own robot: no chunk carries over
        actions[lo:hi] = controller.act(obs[lo:hi], {})  # no env info: the observation alone
    error = actions - label  # (T, 6) rad

    starts_at_rest = np.array([t[0] <= 1e-9 for t in times])  # (episodes,) recorded from time 0
    in_start = starts_at_rest[owner_of] & (time <= config.start_s)
    cells, first = [], 0
    for (source, terrain, speed), group in by_cell.items():
        # ``episodes`` lists the cells one after another: this cell's are first .. first + len(group)
        rows = (owner_of >= first) & (owner_of < first + len(group))
        first += len(group)
        start, walk = error[rows & in_start], error[rows & ~in_start]
        total = float(np.sum(error[rows] ** 2))
        cells.append(
            {
                "source": source,
                "terrain": terrain,
                "speed": float(speed),
                "episodes": len(group),
                "start": _stats(start),
                "walk": _stats(walk),
                "start_share": float(np.sum(start**2) / total) if total > 0 else 0.0,
            }
        )
    flat = np.argsort(-np.abs(error).ravel())[: config.worst]
    worst = []
    for index in flat:
        row, joint = divmod(int(index), error.shape[1])
        ep = episodes[owner_of[row]]
        worst.append(
            {
                "source": ep.source,
                "terrain": ep.terrain,
                "speed": float(ep.speed),
                "episode_seed": int(ep.seed),
                "time_s": float(time[row]),
                "joint": joint_names[joint],
                "label": float(label[row, joint]),
                "action": float(actions[row, joint]),
            }
        )
    return {
        "controller": controller_spec,
        "data": str(data),
        "config": dataclasses.asdict(config),
        "joint_names": joint_names,
        "overall": {**_stats(error), "start": _stats(error[in_start]), "walk": _stats(error[~in_start])},
        "cells": cells,
        "worst": worst,
    }


def table_markdown(report: dict) -> str:
    """One row per cell and phase: steps, MSE, the |error| quantiles and the worst joint's RMSE."""
    names = report["joint_names"]
    lines = [
        f"{report['controller']} on {report['data']}: open-loop action error (rad); start = the first "
        f"{report['config']['start_s']:g} s from rest",
        "",
        "| source | terrain | speed | phase | steps | MSE | abs p50 | p99 | p99.9 | max | worst joint (RMSE) "
        "| start share |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cell in report["cells"]:
        for phase in ("start", "walk"):
            s = cell[phase]
            if not s["steps"]:
                continue
            q = s["abs_quantiles"]
            j = int(np.argmax(s["rmse_per_joint"]))
            share = f"{cell['start_share']:.0%}" if phase == "start" else ""
            lines.append(
                f"| {cell['source']} | {cell['terrain']} | {cell['speed']:g} | {phase} | {s['steps']} | "
                f"{s['mse']:.5f} | {q['0.5']:.3f} | {q['0.99']:.3f} | {q['0.999']:.3f} | {q['1']:.3f} | "
                f"{names[j]} ({s['rmse_per_joint'][j]:.3f}) | {share} |"
            )
    o = report["overall"]
    lines += [
        "",
        f"overall: MSE {o['mse']:.5f} over {o['steps']} steps (start {o['start'].get('mse', 0):.5f}, "
        f"walk {o['walk'].get('mse', 0):.5f})",
        "",
        "worst steps:",
    ]
    for w in report["worst"]:
        lines.append(
            f"- {w['source']} {w['terrain']} {w['speed']:g} m/s, episode seed {w['episode_seed']}, "
            f"t = {w['time_s']:.2f} s, {w['joint']}: label {w['label']:+.3f}, policy {w['action']:+.3f}"
        )
    return "\n".join(lines) + "\n"
