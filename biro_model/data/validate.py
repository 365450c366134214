"""One validation of a dataset against the current code, used by every reader that consumes data
(merge, data-info, the training loader, train).

Checks, each failing with one line that names the file, the field, what is expected and what was
found:
- metadata: a schema version this code knows; the robot identity recomputed from the robot config
  and its URDF; joint names and order; default pose; the joint ranges' shapes; the control rate (a
  number > 0; ``control_hz`` when the consumer needs one); the state layout, the action meaning and
  the history length of the contract;
- the episode table: lengths >= 1, inside the steps, no overlaps, no duplicates (bad episodes are
  reported; ``strict`` refuses the file instead).
Values per episode (finite, joint targets inside the robot config's ranges, unit gravity, regular
time) are checked by ``biro_model.data.merge.episode_problems`` with the same robot config.
"""

from __future__ import annotations

import itertools

import numpy as np

from biro_model.contract import ACTION_MEANING, HISTORY, state_layout
from biro_model.data.io import DatasetError, DatasetReader, Episode
from biro_model.data.schema import SCHEMA_VERSION, same_value
from biro_model.robot_config import RobotConfig

KNOWN_SCHEMA_VERSIONS = (SCHEMA_VERSION,)


def _fail(reader: DatasetReader, field: str, expected, found) -> DatasetError:
    text = repr(found)
    text = text[:80] + "..." if len(text) > 80 else text
    return DatasetError(f"{reader.path}: metadata {field!r}: expected {expected!r}, found {text}")


def check_metadata(reader: DatasetReader, robot: RobotConfig | None = None, control_hz: float | None = None) -> None:
    """Refuse a file whose metadata does not match this code (the module docstring lists what)."""
    robot = robot or RobotConfig()
    meta = reader.metadata
    version = meta.get("schema_version")
    if version not in KNOWN_SCHEMA_VERSIONS:
        raise _fail(reader, "schema_version", f"one of {KNOWN_SCHEMA_VERSIONS}", version)
    rob = meta.get("robot")
    if not isinstance(rob, dict):
        raise _fail(reader, "robot", "a mapping", rob)
    expected = {
        "robot.joint_names": list(robot.joint_names),
        "robot.default_joint_pos": list(robot.default_joint_pos),
        "robot.name": robot.name,
        "robot.hash": robot.identity_hash(),
        "state_layout": state_layout(),
        "action_meaning": ACTION_MEANING,
        "history": HISTORY,
    }
    for field, value in expected.items():
        found = rob.get(field[6:]) if field.startswith("robot.") else meta.get(field)
        if not same_value(value, found):
            raise _fail(reader, field, value, found)
    for field in ("joint_lower", "joint_upper"):
        found = rob.get(field)
        if not isinstance(found, list) or len(found) != len(robot.joint_names):
            raise _fail(reader, f"robot.{field}", f"{len(robot.joint_names)} numbers", found)
    hz = meta.get("control_hz")
    if isinstance(hz, bool) or not isinstance(hz, (int, float)) or not hz > 0:
        raise _fail(reader, "control_hz", "a rate > 0 (Hz)", hz)
    if control_hz is not None and abs(hz - control_hz) > 1e-9:
        raise _fail(reader, "control_hz", control_hz, hz)


def episode_table_problems(reader: DatasetReader, episodes: list[Episode]) -> dict[int, str]:
    """Reason per bad row of the episode table: length < 1, outside the steps, overlapping an
    earlier row, or a duplicate of one."""
    problems: dict[int, str] = {}
    total = reader.total_steps
    seen: dict[tuple[int, int], int] = {}
    spans = []
    for ep in episodes:
        if ep.length < 1:
            problems[ep.index] = f"episode length {ep.length} (expected >= 1)"
        elif ep.start < 0 or ep.start + ep.length > total:
            problems[ep.index] = f"steps {ep.start}..{ep.start + ep.length} outside the file's {total} steps"
        elif (ep.start, ep.length) in seen:
            problems[ep.index] = f"duplicate of episode {seen[(ep.start, ep.length)]}"
        else:
            seen[(ep.start, ep.length)] = ep.index
            spans.append((ep.start, ep.start + ep.length, ep.index))
    spans.sort()
    for (_, end, first), (start, _, second) in itertools.pairwise(spans):
        if start < end:
            problems[second] = f"overlaps episode {first} (steps from {start})"
    return problems


def validate(
    reader: DatasetReader, strict: bool = False, robot: RobotConfig | None = None, control_hz: float | None = None
) -> dict[int, str]:
    """Metadata against the code (raises) and the episode table; -> {episode: reason} of bad rows,
    or a DatasetError naming the first one when ``strict``."""
    check_metadata(reader, robot, control_hz)
    problems = episode_table_problems(reader, reader.episodes())
    if strict and problems:
        index = min(problems)
        raise DatasetError(f"{reader.path}: episode {index}: {problems[index]} (strict mode)")
    return problems


def covered_exactly(reader: DatasetReader, episodes: list[Episode]) -> bool:
    """Whether the episodes cover every step exactly once (a writer's files do)."""
    covered = np.zeros(reader.total_steps, dtype=np.int64)
    for ep in episodes:
        covered[max(ep.start, 0) : ep.start + max(ep.length, 0)] += 1
    return bool(np.all(covered == 1))
