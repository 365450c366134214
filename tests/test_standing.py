"""The joint PD at the default pose carries the robot's weight for 5 s.

A point-foot biped cannot stand on its own (two contact points: the support is a line and the
centre of mass falls off it in about a second, see test_walk_env), so the robot stands on a
vertical rail here, as on a test gantry: free to sink or bounce, unable to tip.
"""

import mujoco
import numpy as np

from biro_model.mujoco_model import load_robot_spec
from biro_model.robot_config import RobotConfig


def test_default_pose_under_pd_carries_the_weight_for_5_s():
    robot = RobotConfig()
    spec = load_robot_spec(robot, base_joint="rail")
    spec.option.timestep = 0.005
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], contype=1, conaffinity=0, priority=1)
    model = spec.compile()
    data = mujoco.MjData(model)
    joints = [model.joint(n).qposadr[0] for n in robot.joint_names]
    data.qpos[joints] = robot.default_joint_pos
    data.qpos[0] = 0.3428  # the spawn height on flat ground
    data.ctrl[:] = robot.default_joint_pos
    heights = []
    while data.time < 5.0:
        mujoco.mj_step(model, data)
        heights.append(data.qpos[0])
    feet = [model.sensor(f"{f}_contact").adr[0] for f in robot.foot_frames]
    assert all(data.sensordata[i] > 0 for i in feet)  # both feet on the ground
    assert min(heights[-200:]) > 0.25 and max(heights[-200:]) < 0.36  # standing, settled
    assert np.ptp(heights[-200:]) < 1e-3  # at rest
    torque = data.actuator_force
    assert np.all(np.abs(torque) < robot.torque_limit[0])  # within the actuators' limits
    sag = np.abs(data.qpos[joints] - robot.default_joint_pos)
    assert sag.max() < 0.3  # Kp 4 N m/rad holds the pose within 0.3 rad under the body weight
