"""THE observation/action contract. Everything that reads or writes states, observations or
actions imports it from here; nothing else defines a field, an order, a unit or a rate.

State (30), physical units, in this order:
    base_lin_vel    3  m/s    base linear velocity, base frame
    base_ang_vel    3  rad/s  base angular velocity, base frame
    projected_grav  3  1      gravity direction in the base frame (unit vector; (0,0,-1) upright)
    command         3  m/s, m/s, rad/s   commanded (vx, vy, yaw rate), base-heading frame
    joint_pos       6  rad    joint positions minus the default pose, URDF joint order
    joint_vel       6  rad/s  joint velocities
    prev_action     6  rad    the previous action (joint-angle targets)
Observation (150) = the last HISTORY states, oldest first; at an episode start the history is
padded by repeating the first state, and it never crosses an episode boundary.
Action (6) = joint-angle targets (rad, absolute, URDF joint order), tracked by the joint PD.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biro_model.conventions import world_to_base
from biro_model.errors import ConfigError


@dataclass(frozen=True)
class StateField:
    name: str
    size: int
    unit: str
    meaning: str


STATE_FIELDS: tuple[StateField, ...] = (
    StateField("base_lin_vel", 3, "m/s", "base linear velocity, base frame"),
    StateField("base_ang_vel", 3, "rad/s", "base angular velocity, base frame"),
    StateField("projected_grav", 3, "1", "gravity direction in the base frame"),
    StateField("command", 3, "m/s,m/s,rad/s", "commanded vx, vy, yaw rate"),
    StateField("joint_pos", 6, "rad", "joint position minus default pose, URDF joint order"),
    StateField("joint_vel", 6, "rad/s", "joint velocity, URDF joint order"),
    StateField("prev_action", 6, "rad", "previous joint-angle targets"),
)
STATE_DIM = sum(f.size for f in STATE_FIELDS)  # 30
HISTORY = 5
OBS_DIM = STATE_DIM * HISTORY  # 150
ACTION_DIM = 6
ACTION_MEANING = "joint_angle_targets_rad_absolute_urdf_order"


def _slices() -> dict[str, slice]:
    out, start = {}, 0
    for f in STATE_FIELDS:
        out[f.name] = slice(start, start + f.size)
        start += f.size
    return out


STATE_SLICES: dict[str, slice] = _slices()


def state_layout() -> list[dict]:
    """The layout as records (name, start, stop, unit, meaning): what datasets store."""
    return [
        {
            "name": f.name,
            "start": STATE_SLICES[f.name].start,
            "stop": STATE_SLICES[f.name].stop,
            "unit": f.unit,
            "meaning": f.meaning,
        }
        for f in STATE_FIELDS
    ]


@dataclass(frozen=True)
class ControlRate:
    """Control at ``control_hz``; physics at ``physics_dt`` with the PD inside every physics step."""

    control_hz: float = 50.0
    physics_dt: float = 0.005  # s (200 Hz, as legged_gym and Bolt RL work use)

    def __post_init__(self) -> None:
        if self.control_hz <= 0 or self.physics_dt <= 0:
            raise ConfigError(f"ControlRate: expected positive rates, found {self.control_hz} Hz / {self.physics_dt} s")
        ratio = 1.0 / (self.control_hz * self.physics_dt)
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ConfigError(
                f"ControlRate.control_hz: expected 1/(control_hz * physics_dt) to be a whole number of physics "
                f"steps, found {ratio:.4f} for {self.control_hz} Hz and dt {self.physics_dt} s"
            )

    @property
    def decimation(self) -> int:
        """Physics steps per control step."""
        return round(1.0 / (self.control_hz * self.physics_dt))

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz


def build_state(
    qpos: np.ndarray,
    qvel: np.ndarray,
    command: np.ndarray,
    prev_action: np.ndarray,
    default_joint_pos: np.ndarray,
    qpos_joints: np.ndarray,
    qvel_joints: np.ndarray,
) -> np.ndarray:
    """MuJoCo (qpos (N, nq), qvel (N, nv)) + command (N, 3) + prev_action (N, 6) -> states (N, 30)."""
    quat = qpos[:, 3:7]  # (w, x, y, z)
    gravity = np.broadcast_to(np.array([0.0, 0.0, -1.0]), (len(qpos), 3))
    return np.concatenate(
        [
            world_to_base(quat, qvel[:, 0:3]),  # free joint: world-frame linear velocity
            qvel[:, 3:6],  # free joint: base-frame angular velocity
            world_to_base(quat, gravity),
            command,
            qpos[:, qpos_joints] - default_joint_pos,
            qvel[:, qvel_joints],
            prev_action,
        ],
        axis=1,
    )


class ObservationHistory:
    """The last HISTORY states of N robots, (N, HISTORY, 30), oldest first."""

    def __init__(self, num: int, history: int = HISTORY):
        self.buffer = np.zeros((num, history, STATE_DIM))

    def reset(self, ids: np.ndarray, states: np.ndarray) -> None:
        """Start the history of robots ``ids`` with their first state repeated (padding)."""
        self.buffer[ids] = states[:, None, :]

    def push(self, states: np.ndarray, ids: np.ndarray | None = None) -> None:
        rows = slice(None) if ids is None else ids
        self.buffer[rows] = np.concatenate([self.buffer[rows, 1:], states[:, None, :]], axis=1)

    def observations(self) -> np.ndarray:
        """(N, HISTORY * 30), oldest state first."""
        return self.buffer.reshape(len(self.buffer), -1).copy()


def histories_from_episode(states: np.ndarray, history: int = HISTORY) -> np.ndarray:
    """An episode's states (T, 30) -> the observation at every step (T, history * 30), padded at
    the start by repeating the first state; the same rule as ObservationHistory."""
    index = np.arange(len(states))[:, None] + np.arange(-history + 1, 1)[None, :]  # (T, history)
    return states[np.clip(index, 0, None)].reshape(len(states), -1)
