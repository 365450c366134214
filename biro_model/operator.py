"""The operator's joystick: a forward-speed command with yaw rate steering back to heading 0.

Terrains run along +x, so every consumer (RL training, demo recording, evaluation) commands
(speed, 0, -gain * heading), clipped to the yaw-rate range.
"""

from __future__ import annotations

import numpy as np

HEADING_GAIN = 1.0  # (rad/s) per rad
MAX_YAW_RATE = 0.5  # rad/s
LANE_GAIN = 0.3  # rad of heading per m off the lane's centre line y = 0
MAX_LANE_HEADING = 0.3  # rad
ACCELERATION = 1.0  # m/s^2: the forward command ramps up from rest (a step to 1 m/s trips a robot at rest)


def heading(quat_wxyz: np.ndarray) -> np.ndarray:
    """Yaw angle (N,) of base orientations (N, 4) in (w, x, y, z) order."""
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz), -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def steer_command(
    speed: np.ndarray | float,
    quat_wxyz: np.ndarray,
    lateral: np.ndarray | float = 0.0,
    time: np.ndarray | float | None = None,
    lane_y: np.ndarray | None = None,
) -> np.ndarray:
    """(N, 3) commands: forward ``speed`` (ramped over the first seconds when ``time`` is given),
    ``lateral``, and a yaw rate back to heading 0, or, given the base's ``lane_y``, to the heading
    that brings it back to the lane's centre line (terrains are 4 m wide)."""
    target = 0.0 if lane_y is None else np.clip(-LANE_GAIN * np.asarray(lane_y), -MAX_LANE_HEADING, MAX_LANE_HEADING)
    error = np.angle(np.exp(1j * (target - heading(quat_wxyz))))
    yaw_rate = np.clip(HEADING_GAIN * error, -MAX_YAW_RATE, MAX_YAW_RATE)
    speed = np.broadcast_to(np.asarray(speed, dtype=float), yaw_rate.shape)
    if time is not None:
        speed = np.sign(speed) * np.minimum(np.abs(speed), ACCELERATION * np.asarray(time, dtype=float))
    lateral = np.broadcast_to(np.asarray(lateral, dtype=float), yaw_rate.shape)
    return np.stack([speed, lateral, yaw_rate], axis=-1)
