"""Batched kinematics of N robots from the Pinocchio model: what rewards, critics and teachers need
beyond the contract (foot positions, centre of mass), from the one model both teachers use."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from biro_model.conventions import mujoco_to_pinocchio
from biro_model.pinocchio_model import build_pinocchio
from biro_model.robot_config import RobotConfig


class BatchKinematics:
    def __init__(self, robot: RobotConfig | None = None):
        self.robot = build_pinocchio(robot or RobotConfig())

    def feet_and_com(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo qpos (N, 13) -> world foot positions (N, 2, 3) and centres of mass (N, 3)."""
        model, data, frames = self.robot.model, self.robot.data, self.robot.foot_frame_ids
        q_all, _ = mujoco_to_pinocchio(qpos, np.zeros((len(qpos), model.nv)))
        feet = np.empty((len(qpos), 2, 3))
        com = np.empty((len(qpos), 3))
        for i, q in enumerate(q_all):
            com[i] = pin.centerOfMass(model, data, q)  # runs forward kinematics
            pin.updateFramePlacements(model, data)
            feet[i, 0] = data.oMf[frames[0]].translation
            feet[i, 1] = data.oMf[frames[1]].translation
        return feet, com
