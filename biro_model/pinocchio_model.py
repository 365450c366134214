"""The Pinocchio model of the robot (free-flyer base), built from the config's URDF.

Configuration q (nq = 13): base position (3, world), base quaternion (x, y, z, w), joints (6).
Velocity v (nv = 12): base linear and angular velocity in the base frame (LOCAL), joints (6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from biro_model.errors import ConfigError
from biro_model.robot_config import RobotConfig


@dataclass
class PinocchioRobot:
    config: RobotConfig
    model: pin.Model
    data: pin.Data
    foot_frame_ids: tuple[int, int]
    joint_q_index: np.ndarray  # (6,) index in q of each config joint
    joint_v_index: np.ndarray  # (6,) index in v of each config joint

    def neutral(self) -> np.ndarray:
        """Default standing configuration with the base at the origin, (nq,)."""
        q = pin.neutral(self.model)
        q[self.joint_q_index] = self.config.default_joint_pos
        return q

    def foot_positions(self, q: np.ndarray) -> np.ndarray:
        """World positions of (left, right) foot frames, (2, 3)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.stack([self.data.oMf[i].translation.copy() for i in self.foot_frame_ids])

    def center_of_mass(self, q: np.ndarray) -> np.ndarray:
        return pin.centerOfMass(self.model, self.data, q).copy()


def build_pinocchio(config: RobotConfig) -> PinocchioRobot:
    model = pin.buildModelFromUrdf(str(config.urdf_path), pin.JointModelFreeFlyer())
    data = model.createData()
    missing = [name for name in config.joint_names if not model.existJointName(name)]
    if missing:
        raise ConfigError(f"RobotConfig.joint_names: {missing} not in {config.urdf_path}")
    q_index = np.array([model.joints[model.getJointId(n)].idx_q for n in config.joint_names])
    v_index = np.array([model.joints[model.getJointId(n)].idx_v for n in config.joint_names])
    feet = []
    for name in config.foot_frames:
        if not model.existFrame(name):
            raise ConfigError(f"RobotConfig.foot_frames: frame {name!r} not in {config.urdf_path}")
        feet.append(model.getFrameId(name))
    # The config's limits and reflected rotor inertia, as in the MuJoCo model (the URDF's are placeholders).
    model.lowerPositionLimit[q_index] = config.joint_lower
    model.upperPositionLimit[q_index] = config.joint_upper
    model.effortLimit[v_index] = config.torque_limit
    model.armature[v_index] = config.armature
    return PinocchioRobot(config, model, data, (feet[0], feet[1]), q_index, v_index)
