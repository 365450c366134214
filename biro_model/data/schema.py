"""The demo dataset's metadata: what every file records and what a merge requires to match.

A dataset is aligned with another only if the robot, the joint order, the default pose, the
control rate, the state layout, the action meaning, the history length and the schema version
are the same (the paper's condition for mixing source controllers, end of its section III).
"""

from __future__ import annotations

import datetime
import json

import numpy as np

from biro_model.contract import ACTION_DIM, ACTION_MEANING, HISTORY, STATE_DIM, ControlRate, state_layout
from biro_model.robot_config import RobotConfig

SCHEMA_VERSION = 1

# Fields that must be equal for datasets to be merged, in the order they are checked (the most
# specific first, so a swapped joint order is reported as such rather than as "another robot").
MUST_MATCH = (
    "schema_version",
    "robot.joint_names",
    "robot.default_joint_pos",
    "control_hz",
    "state_layout",
    "action_meaning",
    "history",
    "robot.name",
    "robot.hash",
)
REQUIRED = (*MUST_MATCH, "robot.joint_lower", "robot.joint_upper", "source", "complete")
# How one recording was made: a merge keeps these per input (source.inputs), not at the top level.
RECORDING_FIELDS = ("created", "seeds", "action_noise", "cells", "perturb", "record_report")


def contract_metadata(robot: RobotConfig, rate: ControlRate) -> dict:
    """The contract an artefact was made under: the robot (joint order, default pose, PD gains,
    joint ranges), the control rate, the state layout, the action's meaning and the history. Demo
    datasets, exported policies (ONNX metadata) and exported datasets (LeRobot) all carry it."""
    return {
        "schema_version": SCHEMA_VERSION,
        "robot": {
            "name": robot.name,
            "hash": robot.identity_hash(),
            "joint_names": list(robot.joint_names),
            "default_joint_pos": list(robot.default_joint_pos),
            "kp": list(robot.kp),
            "kd": list(robot.kd),
            "joint_lower": list(robot.joint_lower),
            "joint_upper": list(robot.joint_upper),
        },
        "control_hz": rate.control_hz,
        "physics_dt": rate.physics_dt,
        "state_dim": STATE_DIM,
        "state_layout": state_layout(),
        "action_dim": ACTION_DIM,
        "action_meaning": ACTION_MEANING,
        "history": HISTORY,
    }


def build_metadata(
    robot: RobotConfig,
    rate: ControlRate,
    source: dict,
    seeds: dict | None = None,
    action_noise: float = 0.0,
    extra: dict | None = None,
) -> dict:
    """The metadata a teacher's demo job writes. ``source``: {kind, checkpoint or config_hash, code}."""
    contract = contract_metadata(robot, rate)
    return {
        "schema_version": contract.pop("schema_version"),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        **contract,
        "source": source,
        "seeds": seeds or {},
        "action_noise": action_noise,
        "complete": False,
        **(extra or {}),
    }


def get_field(meta: dict, dotted: str):
    """meta["robot"]["hash"] for "robot.hash"; KeyError names the dotted field."""
    value = meta
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            raise KeyError(dotted)
        value = value[part]
    return value


def same_value(a, b) -> bool:
    if isinstance(a, (list, tuple)) and a and isinstance(a[0], (int, float)):
        return len(a) == len(b) and bool(np.allclose(a, b, rtol=0, atol=1e-12))
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
