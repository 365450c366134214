"""The operator's joystick: a forward-speed command with yaw rate steering back to heading 0.

Terrains run along +x, so every consumer (RL training, demo recording, evaluation) commands
(speed, 0, -gain * heading), clipped to the yaw-rate range.
"""

from __future__ import annotations

import numpy as np

HEADING_GAIN = 1.0  # (rad/s) per rad
MAX_YAW_RATE = 0.5  # rad/s


def heading(quat_wxyz: np.ndarray) -> np.ndarray:
    """Yaw angle (N,) of base orientations (N, 4) in (w, x, y, z) order."""
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz), -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def steer_command(speed: np.ndarray, quat_wxyz: np.ndarray, lateral: np.ndarray | float = 0.0) -> np.ndarray:
    """(N, 3) commands: forward ``speed``, ``lateral``, and yaw rate back to heading 0."""
    yaw_rate = np.clip(-HEADING_GAIN * heading(quat_wxyz), -MAX_YAW_RATE, MAX_YAW_RATE)
    speed = np.broadcast_to(np.asarray(speed, dtype=float), yaw_rate.shape)
    lateral = np.broadcast_to(np.asarray(lateral, dtype=float), yaw_rate.shape)
    return np.stack([speed, lateral, yaw_rate], axis=-1)
