"""Merge demo datasets with alignment checks, and summarise a dataset per source and cell.

Merging refuses inputs whose metadata differ in any MUST_MATCH field (the error names the field,
both files and both values), drops episodes whose values break the contract (each reported with
its reason), keeps episode boundaries and source labels, optionally balances steps per source or
per (source, speed, terrain) cell, and writes the output atomically without touching the inputs.
"""

from __future__ import annotations

import datetime
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biro_model.contract import STATE_SLICES
from biro_model.data.io import STEP_FIELDS, DatasetError, DatasetReader, DatasetWriter, Episode
from biro_model.data.schema import MUST_MATCH, RECORDING_FIELDS, get_field, same_value
from biro_model.data.validate import validate
from biro_model.robot_config import RobotConfig

ACTION_TOLERANCE = 1e-5  # rad outside the joint range (float32 storage)
GRAVITY_TOLERANCE = 1e-3
TIME_TOLERANCE = 1e-6  # s


@dataclass
class DroppedEpisode:
    file: str
    episode: int
    reason: str


@dataclass
class MergeReport:
    output: str
    episodes: int
    steps: int
    dropped: list[DroppedEpisode] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    # seconds per stage: read (the inputs' arrays), validate (table and value checks), write,
    # check (the output reopened, every checksum verified, before the rename), summary
    timings: dict[str, float] = field(default_factory=dict)


def check_alignment(readers: list[DatasetReader]) -> None:
    first = readers[0]
    for other in readers[1:]:
        for name in MUST_MATCH:
            a, b = get_field(first.metadata, name), get_field(other.metadata, name)
            if not same_value(a, b):
                raise DatasetError(
                    f"cannot merge: field {name!r} differs: {first.path} has {_short(a)}, {other.path} has {_short(b)}"
                )


def _short(value) -> str:
    text = repr(value)
    return text if len(text) < 160 else text[:157] + "..."


def finite_steps(data: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) True where every float field of the step is finite (the fields present in ``data``)."""
    finite = np.ones(len(next(iter(data.values()))), dtype=bool)
    for name, (_, dtype) in STEP_FIELDS.items():
        if dtype.startswith("float") and name in data:
            finite &= np.all(np.isfinite(data[name].reshape(len(finite), -1)), axis=1)
    return finite


def episode_problems(
    reader: DatasetReader, episodes: list[Episode], data: dict[str, np.ndarray], finite: np.ndarray | None = None
) -> dict[int, str]:
    """Reason per bad episode, from vectorised per-step checks reduced per episode. ``data``: the
    step arrays (states, actions and time at least); ``finite``: the steps whose every field is
    finite, when the caller checked fields it does not keep (default: those in ``data``)."""
    meta = reader.metadata
    if not episodes:
        return {}
    robot = RobotConfig()  # the current code's ranges, not the file's own (which could be widened)
    lower = np.asarray(robot.joint_lower) - ACTION_TOLERANCE
    upper = np.asarray(robot.joint_upper) + ACTION_TOLERANCE
    dt = 1.0 / meta["control_hz"]
    finite = finite_steps(data) if finite is None else finite
    actions = data["actions"]
    in_range = np.all((actions >= lower) & (actions <= upper), axis=1) | ~finite
    gravity = np.linalg.norm(data["states"][:, STATE_SLICES["projected_grav"]], axis=1)
    unit = (np.abs(gravity - 1.0) < GRAVITY_TOLERANCE) | ~finite
    problems = {}
    for ep in episodes:
        sl = slice(ep.start, ep.start + ep.length)
        if ep.length == 0:
            problems[ep.index] = "empty episode"
        elif not finite[sl].all():
            problems[ep.index] = f"NaN/Inf at step {int(np.argmin(finite[sl]))}"
        elif not in_range[sl].all():
            k = int(np.argmin(in_range[sl]))
            problems[ep.index] = f"joint target outside the joint range at step {k}: {np.round(actions[sl][k], 4)}"
        elif not unit[sl].all():
            k = int(np.argmin(unit[sl]))
            problems[ep.index] = f"projected gravity of norm {gravity[sl][k]:.4f} (expected 1) at step {k}"
        elif ep.length > 1 and np.abs(np.diff(data["time"][sl]) - dt).max() > TIME_TOLERANCE:
            steps = np.diff(data["time"][sl])
            problems[ep.index] = f"irregular time steps ({steps.min():.5f}..{steps.max():.5f} s, expected {dt:.5f})"
    return problems


def _balance_lengths(keep: list[tuple[int, Episode]], key_of, target_of) -> dict[tuple[int, int], int]:
    """Steps to take from each kept episode so that every group (key) has the same total."""
    totals: dict = defaultdict(int)
    for _, ep in keep:
        totals[key_of(ep)] += ep.length
    target = target_of(totals)
    taken: dict = defaultdict(int)
    lengths = {}
    for file_index, ep in keep:
        key = key_of(ep)
        take = min(ep.length, target - taken[key])
        lengths[(file_index, ep.index)] = max(take, 0)
        taken[key] += max(take, 0)
    return lengths


def _check_inputs(inputs: list[str | Path], output: Path, balance: str, overwrite: bool) -> None:
    """Refuse, before any file is opened: an unknown balance, no input, an input given twice (also
    through a link), the output among the inputs, an existing output without ``overwrite``."""
    if balance not in ("none", "source", "cell"):
        raise DatasetError(f"--balance: expected none, source or cell, found {balance!r}")
    if not inputs:
        raise DatasetError("merge: expected at least one input dataset")
    resolved = [Path(p).resolve() for p in inputs]
    for k, path in enumerate(resolved):
        if path in resolved[:k]:
            raise DatasetError(
                f"{inputs[k]}: given twice (as {inputs[resolved.index(path)]}); each input is merged once"
            )
    if output.resolve() in resolved:
        raise DatasetError(f"{output}: the output path is also an input; choose another output")
    if output.exists() and not overwrite:
        raise DatasetError(f"{output}: output already exists (pass --overwrite to replace it)")


def _sort_episodes(readers: list[DatasetReader], strict: bool, timings: dict[str, float]):
    """Every input's step arrays, and its episodes split into kept (file index, episode) and
    dropped (with the reason: the episode table's defects, then the value checks)."""
    started = time.perf_counter()
    table_problems = [validate(r, strict=strict) for r in readers]
    timings["validate"] = time.perf_counter() - started
    keep: list[tuple[int, Episode]] = []
    dropped: list[DroppedEpisode] = []
    blocks = []
    for f, reader in enumerate(readers):
        started = time.perf_counter()
        data = {name: reader.read(name) for name in STEP_FIELDS}
        timings["read"] = timings.get("read", 0.0) + time.perf_counter() - started
        started = time.perf_counter()
        episodes = reader.episodes()
        source = reader.metadata["source"].get("kind", "unknown")
        for ep in episodes:  # a teacher's episodes carry its source kind unless already labelled
            ep.source = ep.source or source
        problems = {**episode_problems(reader, episodes, data), **table_problems[f]}
        timings["validate"] += time.perf_counter() - started
        if strict and problems:  # the table's defects refused in validate; the values' here
            index = min(problems)
            raise DatasetError(f"{reader.path}: episode {index}: {problems[index]} (strict mode)")
        for ep in episodes:
            if ep.index in problems:
                dropped.append(DroppedEpisode(str(reader.path), ep.index, problems[ep.index]))
            else:
                keep.append((f, ep))
        blocks.append(data)
    return blocks, keep, dropped


def _merged_metadata(readers: list[DatasetReader], balance: str, dropped: list[DroppedEpisode]) -> dict:
    """The shared fields (robot, rate, layout) are the first input's, equal in all; how each input
    was recorded (seeds, DART noise, cells, perturbations, report) stays with that input."""
    meta = {k: v for k, v in readers[0].metadata.items() if k not in RECORDING_FIELDS}
    meta["created"] = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    meta["source"] = {
        "kind": "merged",
        "inputs": [
            {
                "path": str(r.path),
                "source": r.metadata["source"],
                "episodes": r.num_episodes,
                **{k: r.metadata[k] for k in RECORDING_FIELDS if k in r.metadata},
            }
            for r in readers
        ],
        "balance": balance,
    }
    meta["dropped"] = [vars(d) for d in dropped]
    return meta


def _write(output: Path, meta: dict, blocks: list[dict], keep, lengths: dict, overwrite: bool, timings) -> Path:
    """The kept steps of each input, in input order (``lengths``: steps taken per episode)."""
    started = time.perf_counter()
    writer = DatasetWriter(output, meta, overwrite=overwrite)
    try:
        for f, data in enumerate(blocks):
            rows = [(f, ep) for fi, ep in keep if fi == f and lengths[(f, ep.index)] > 0]
            if not rows:
                continue
            index = np.concatenate([np.arange(ep.start, ep.start + lengths[(f, ep.index)]) for _, ep in rows])
            start, table = writer.steps, []
            for _, ep in rows:
                n = lengths[(f, ep.index)]
                table.append((start, n, ep.source, ep.terrain, ep.speed, ep.seed))
                start += n
            writer.append_block({name: data[name][index] for name in STEP_FIELDS}, table)
        path = writer.close()
        timings["check"] = writer.check_s
        timings["write"] = time.perf_counter() - started - writer.check_s
        return path
    except BaseException:
        writer.abort()
        raise


def merge_datasets(
    inputs: list[str | Path], output: str | Path, balance: str = "none", overwrite: bool = False, strict: bool = False
) -> MergeReport:
    """Check, drop, balance, write; -> the report (kept, dropped with reasons, warnings, summary)."""
    output = Path(output)
    _check_inputs(inputs, output, balance, overwrite)
    timings: dict[str, float] = {}
    readers = [DatasetReader(p) for p in inputs]
    try:
        check_alignment(readers)
        blocks, keep, dropped = _sort_episodes(readers, strict, timings)
        if not keep:
            raise DatasetError("merge: no valid episodes in the inputs (empty dataset or every episode dropped)")
        contributing = {f for f, _ in keep}
        warnings = [f"{r.path}: contributes no episode" for f, r in enumerate(readers) if f not in contributing]
        if balance == "none":
            lengths = {(f, ep.index): ep.length for f, ep in keep}
        else:
            key_of = (lambda ep: ep.source) if balance == "source" else (lambda ep: (ep.source, ep.speed, ep.terrain))
            lengths = _balance_lengths(keep, key_of, lambda totals: min(totals.values()))
        path = _write(output, _merged_metadata(readers, balance, dropped), blocks, keep, lengths, overwrite, timings)
    finally:
        for r in readers:
            r.close()
    started = time.perf_counter()
    with DatasetReader(path) as merged:
        summary = summarise(merged)
    timings["summary"] = time.perf_counter() - started
    return MergeReport(str(path), summary["episodes"], summary["steps"], dropped, summary, warnings, timings)


FEET = ("left", "right")  # foot_contact columns, the robot config's foot order


def first_swing(contact: np.ndarray, time: np.ndarray, episodes: list[Episode], window_s: float = 1.0) -> dict:
    """How many episodes that start from rest (time 0) lift each foot first: at the first step of
    the first ``window_s`` with exactly one foot on the ground, the other one is swinging.
    -> {"left": n, "right": n, "none": n} ("none": no single support in the window)."""
    counts = {"left": 0, "right": 0, "none": 0}
    for ep in episodes:
        if ep.length == 0 or time[ep.start] > 1e-9:
            continue
        c = contact[ep.start : ep.start + ep.length][time[ep.start : ep.start + ep.length] <= window_s] > 0
        single = np.flatnonzero(c.sum(axis=1) == 1)
        if len(single) == 0:
            counts["none"] += 1
        else:
            counts[FEET[int(np.argmin(c[single[0]]))]] += 1
    return counts


def leading_foot(counts: dict) -> str | None:
    """The foot most episodes of a source lift first from rest (``first_swing``'s counts); None when
    none of them had a single support."""
    return max(FEET, key=lambda f: counts[f]) if counts["left"] + counts["right"] > 0 else None


def first_swing_of(path: str | Path) -> str | None:
    """The foot most episodes of a dataset (over its sources) lift first from rest, e.g. the RL
    demos' for the MPC teacher to start the same way; None when none had a single support."""
    with DatasetReader(path) as reader:
        return leading_foot(first_swing(reader.read("foot_contact"), reader.read("time"), reader.episodes()))


def start_mode_warning(per_source: dict) -> str | None:
    """A warning when sources lift different feet first from rest: for one observation at rest the
    learner then sees two actions (two modes), which measured as policies that fall at start and a
    student that walks on from a start it did not learn (docs/2026-12-17-curriculum-student.md)."""
    leading = {src: leading_foot(s["first_swing"]) for src, s in per_source.items()}
    majority = {src: foot for src, foot in leading.items() if foot is not None}
    if len(set(majority.values())) > 1:
        found = ", ".join(f"{src} {foot}" for src, foot in majority.items())
        warning = f"warning: the sources lift different feet first from rest ({found}): two modes at start"
        others = {foot for src, foot in majority.items() if src != "mpc"}
        if "mpc" in majority and len(others) == 1 and majority["mpc"] not in others:
            # the MPC's start foot is a setting: record its demos again to agree with the others
            warning += f"; record the MPC's demos with `mpc-demos --first-swing {others.pop()}`"
        return warning
    return None


def summarise(reader: DatasetReader, episodes: list[Episode] | None = None) -> dict:
    """Episodes, steps, sources and per-(source, speed, terrain) cells with state/action statistics
    (of ``episodes``, all the file's by default)."""
    episodes = reader.episodes() if episodes is None else episodes
    states, actions = reader.read("states"), reader.read("actions")
    contact, time = reader.read("foot_contact"), reader.read("time")
    source_default = reader.metadata["source"].get("kind", "unknown")
    cells: dict = defaultdict(list)
    sources: dict = defaultdict(list)
    for ep in episodes:
        src = ep.source or source_default
        cells[(src, ep.speed, ep.terrain)].append(ep)
        sources[src].append(ep)

    def stats(group: list[Episode]) -> dict:
        index = np.concatenate([np.arange(ep.start, ep.start + ep.length) for ep in group])
        s, a = states[index], actions[index]
        return {
            "episodes": len(group),
            "steps": len(index),
            "mean_speed": float(s[:, STATE_SLICES["base_lin_vel"]][:, 0].mean()),  # base-frame forward velocity
            "state_mean": s.mean(axis=0).round(4).tolist(),
            "state_std": s.std(axis=0).round(4).tolist(),
            "action_mean": a.mean(axis=0).round(4).tolist(),
            "action_std": a.std(axis=0).round(4).tolist(),
            "first_swing": first_swing(contact, time, group),
        }

    per_source = {src: stats(group) for src, group in sorted(sources.items())}
    return {
        "file": str(reader.path),
        "episodes": len(episodes),
        "steps": int(sum(ep.length for ep in episodes)),
        "control_hz": reader.metadata["control_hz"],
        "robot": reader.metadata["robot"]["name"],
        "sources": {src: int(sum(ep.length for ep in group)) for src, group in sorted(sources.items())},
        "per_source": per_source,
        "start_mode_warning": start_mode_warning(per_source),
        "cells": [
            {"source": src, "speed": speed, "terrain": terrain, **stats(group)}
            for (src, speed, terrain), group in sorted(cells.items())
        ],
    }


def format_summary(summary: dict) -> str:
    lines = [
        f"{summary['file']}: {summary['episodes']} episodes, {summary['steps']} steps, "
        f"{summary['control_hz']} Hz, robot {summary['robot']}",
        "",
        f"{'source':<10} {'speed':>6} {'terrain':<22} {'episodes':>8} {'steps':>9} {'mean vx':>8} "
        f"{'|q-q0| mean':>11} {'qd std':>7} {'action std (per joint)':>32}",
    ]
    joint_pos, joint_vel = STATE_SLICES["joint_pos"], STATE_SLICES["joint_vel"]
    for c in summary["cells"]:
        q = np.abs(np.asarray(c["state_mean"])[joint_pos]).mean()
        qd = np.asarray(c["state_std"])[joint_vel].mean()
        lines.append(
            f"{c['source']:<10} {c['speed']:>6.2f} {c['terrain']:<22} {c['episodes']:>8} {c['steps']:>9} "
            f"{c['mean_speed']:>8.3f} {q:>11.3f} {qd:>7.3f} {' '.join(f'{v:.3f}' for v in c['action_std']):>32}"
        )
    lines.append("")
    lines.append(
        "per source: "
        + ", ".join(
            f"{src}: {s['steps']} steps, mean vx {s['mean_speed']:.3f} m/s, action mean "
            f"{np.round(s['action_mean'], 3).tolist()}"
            for src, s in summary["per_source"].items()
        )
    )
    lines.append(
        "first swing foot from rest: "
        + ", ".join(
            f"{src}: " + " ".join(f"{foot} {n}" for foot, n in s["first_swing"].items() if n)
            for src, s in summary["per_source"].items()
        )
    )
    if summary.get("start_mode_warning"):
        lines.append(summary["start_mode_warning"])
    return "\n".join(lines)
