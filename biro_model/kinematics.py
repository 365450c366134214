"""Batched kinematics of N robots from the Pinocchio model: what rewards, critics and teachers need
beyond the contract (foot positions), from the one model both teachers use."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from biro_model.conventions import mujoco_to_pinocchio
from biro_model.pinocchio_model import build_pinocchio
from biro_model.robot_config import RobotConfig


class BatchKinematics:
    def __init__(self, robot: RobotConfig | None = None):
        self.robot = build_pinocchio(robot or RobotConfig())

    def feet(self, qpos: np.ndarray) -> np.ndarray:
        """MuJoCo qpos (N, 13) -> world foot positions (N, 2, 3), one robot at a time: the joint
        placements, then the placements of the two foot frames alone (no velocities, no other frame)."""
        model, data = self.robot.model, self.robot.data
        left, right = self.robot.foot_frame_ids
        q_all, _ = mujoco_to_pinocchio(qpos, np.zeros((len(qpos), model.nv)))
        feet = np.empty((len(qpos), 2, 3))
        for i, q in enumerate(q_all):
            pin.forwardKinematics(model, data, q)
            feet[i, 0] = pin.updateFramePlacement(model, data, left).translation
            feet[i, 1] = pin.updateFramePlacement(model, data, right).translation
        return feet
