"""The one place that converts between MuJoCo's and Pinocchio's state conventions.

MuJoCo free joint:  qpos = [p (world, 3), quat (w, x, y, z), joints]
                    qvel = [v (world frame, 3), omega (base frame, 3), joint rates]
Pinocchio free-flyer: q = [p (world, 3), quat (x, y, z, w), joints]
                      v = [v (base frame, 3), omega (base frame, 3), joint rates]
Both follow the URDF's joint order here (the MuJoCo model is compiled from the same URDF).
All functions accept a leading batch dimension.
"""

from __future__ import annotations

import numpy as np


def quat_wxyz_to_xyzw(quat: np.ndarray) -> np.ndarray:
    return np.concatenate([quat[..., 1:4], quat[..., 0:1]], axis=-1)


def quat_xyzw_to_wxyz(quat: np.ndarray) -> np.ndarray:
    return np.concatenate([quat[..., 3:4], quat[..., 0:3]], axis=-1)


def quat_to_rotation(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in (w, x, y, z) order."""
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz, dtype=float), -1, 0)
    rot = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )  # fmt: skip
    return rot.reshape(*rot.shape[:-1], 3, 3)


def world_to_base(quat_wxyz: np.ndarray, vec_world: np.ndarray) -> np.ndarray:
    """R^T v: a world-frame vector (..., 3) expressed in the base frame."""
    rot = quat_to_rotation(quat_wxyz)
    return np.einsum("...ji,...j->...i", rot, vec_world)


def mujoco_to_pinocchio(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(qpos (..., 13), qvel (..., 12)) of MuJoCo -> (q, v) of Pinocchio."""
    quat = qpos[..., 3:7]
    q = np.concatenate([qpos[..., 0:3], quat_wxyz_to_xyzw(quat), qpos[..., 7:]], axis=-1)
    v = np.concatenate([world_to_base(quat, qvel[..., 0:3]), qvel[..., 3:]], axis=-1)
    return q, v


def pinocchio_to_mujoco(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q (..., 13), v (..., 12)) of Pinocchio -> (qpos, qvel) of MuJoCo."""
    quat = quat_xyzw_to_wxyz(q[..., 3:7])
    rot = quat_to_rotation(quat)
    qpos = np.concatenate([q[..., 0:3], quat, q[..., 7:]], axis=-1)
    qvel = np.concatenate([np.einsum("...ij,...j->...i", rot, v[..., 0:3]), v[..., 3:]], axis=-1)
    return qpos, qvel
