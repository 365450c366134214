"""The MuJoCo model of the robot, compiled from the same URDF as the Pinocchio model.

- Free joint on the base link (the URDF has no floating base; ``fusestatic`` off so the base and
  the feet stay bodies).
- Collisions: only small foot spheres and box primitives on the fall links (for fall detection);
  every URDF mesh stays visual. Robot geoms have contype 0 / conaffinity 1 and terrain geoms
  contype 1 / conaffinity 0, so the robot collides with the terrain and never with itself.
- Joint PD at the physics rate as MuJoCo position actuators:
  tau = clip(kp (q_target - q) - kd qdot, -tau_max, tau_max), ctrl = q_target (rad), clamped to
  the joint range.
- Sensors: per foot, a contact sensor with the world (found, net force) and the foot position;
  per fall link, a contact sensor with the world.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np

from biro_model.errors import ConfigError
from biro_model.robot_config import RobotConfig

ROBOT_CONTYPE, ROBOT_CONAFFINITY = 0, 1
TERRAIN_CONTYPE, TERRAIN_CONAFFINITY = 1, 0
VISUAL_GROUP, COLLISION_GROUP, TERRAIN_GROUP = 1, 3, 0


def load_robot_spec(config: RobotConfig, base_joint: str = "free") -> mujoco.MjSpec:
    """The URDF as an MjSpec with a free base, no mesh collisions, and the config's joint PD.

    ``base_joint="rail"`` mounts the base on a vertical slide instead (a test gantry: the legs
    carry the weight but cannot tip the robot over)."""
    urdf = config.urdf_path.read_text()
    compiler = (
        f'<mujoco><compiler meshdir="{config.mesh_path}" strippath="true" fusestatic="false" '
        'discardvisual="false" balanceinertia="false" inertiafromgeom="false"/></mujoco>'
    )
    urdf, count = re.subn(r"(<robot[^>]*>)", r"\1" + compiler, urdf, count=1)
    if count != 1:
        raise ConfigError(f"RobotConfig.urdf: no <robot> element in {config.urdf_path}")
    spec = mujoco.MjSpec.from_string(urdf)
    spec.modelname = config.name
    base = spec.body(config.base_link)
    if base is None:
        raise ConfigError(f"RobotConfig.base_link: body {config.base_link!r} not in {config.urdf_path}")
    if base_joint == "free":
        base.add_freejoint(name="root")
    elif base_joint == "rail":
        base.add_joint(name="rail", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
    else:
        raise ConfigError(f"base_joint: expected 'free' or 'rail', found {base_joint!r}")
    for geom in spec.geoms:  # URDF meshes: visual only
        geom.contype, geom.conaffinity, geom.group = 0, 0, VISUAL_GROUP
    _add_collision_primitives(spec, config)
    _add_joint_pd(spec, config)
    _add_sensors(spec, config)
    return spec


def _add_collision_primitives(spec: mujoco.MjSpec, config: RobotConfig) -> None:
    contact = config.contact
    for foot in config.foot_frames:
        body = spec.body(foot)
        if body is None:
            raise ConfigError(f"RobotConfig.foot_frames: body {foot!r} not in {config.urdf_path}")
        body.add_geom(
            name=f"{foot}_sphere",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[contact.foot_radius, 0, 0],
            contype=ROBOT_CONTYPE,
            conaffinity=ROBOT_CONAFFINITY,
            condim=3,
            friction=[contact.friction, 0.005, 0.0001],
            group=COLLISION_GROUP,
            rgba=[0.9, 0.3, 0.1, 1],
        )
        body.add_site(name=f"{foot}_site", size=[contact.foot_radius, 0, 0])
    # Fall links: one box per visual mesh, fitted to the mesh's bounding box (from a first compile).
    visual = spec.compile()
    for link in config.fall_links:
        body = spec.body(link)
        if body is None:
            raise ConfigError(f"RobotConfig.fall_links: body {link!r} not in {config.urdf_path}")
        body_id = visual.body(link).id
        mesh_geoms = [g for g in range(visual.ngeom) if visual.geom_bodyid[g] == body_id]
        for k, g in enumerate(mesh_geoms[:1]):  # visual and collision meshes coincide: one box
            center, half = visual.geom_aabb[g, :3], visual.geom_aabb[g, 3:]
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, visual.geom_quat[g])
            body.add_geom(
                name=f"{link}_fall_box{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=visual.geom_pos[g] + rot.reshape(3, 3) @ center,
                quat=visual.geom_quat[g],
                size=half,
                contype=ROBOT_CONTYPE,
                conaffinity=ROBOT_CONAFFINITY,
                group=COLLISION_GROUP,
                rgba=[0.2, 0.4, 0.9, 0.3],
            )


def _add_joint_pd(spec: mujoco.MjSpec, config: RobotConfig) -> None:
    for i, name in enumerate(config.joint_names):
        joint = spec.joint(name)
        if joint is None:
            raise ConfigError(f"RobotConfig.joint_names: joint {name!r} not in {config.urdf_path}")
        joint.range = [config.joint_lower[i], config.joint_upper[i]]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.armature = config.armature[i]
        actuator = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=config.kp[i], kv=config.kd[i])
        actuator.ctrlrange = [config.joint_lower[i], config.joint_upper[i]]
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-config.torque_limit[i], config.torque_limit[i]]
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _contact_sensor(spec: mujoco.MjSpec, name: str, body: str) -> None:
    # intprm = (dataspec: found | force, reduce: netforce, num: 1) -> sensordata (found, fx, fy, fz)
    spec.add_sensor(
        name=name,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        objname=body,
        reftype=mujoco.mjtObj.mjOBJ_BODY,
        refname="world",
        intprm=[3, 3, 1],
    )


def _add_sensors(spec: mujoco.MjSpec, config: RobotConfig) -> None:
    for foot in config.foot_frames:
        _contact_sensor(spec, f"{foot}_contact", foot)
    for foot in config.foot_frames:
        spec.add_sensor(
            name=f"{foot}_pos",
            type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"{foot}_site",
        )
    for link in config.fall_links:
        _contact_sensor(spec, f"{link}_contact", link)


@dataclass(frozen=True)
class RobotIndex:
    """Addresses into a compiled model's arrays, looked up by name once."""

    qpos_joints: np.ndarray  # (6,) qpos address of each config joint
    qvel_joints: np.ndarray  # (6,) qvel address of each config joint
    actuators: np.ndarray  # (6,) actuator id of each config joint (ctrl order)
    base_body: int
    foot_contact: np.ndarray  # (2,) sensordata address of each foot's 'found' value
    foot_force: np.ndarray  # (2, 3) sensordata addresses of each foot's net force
    foot_pos: np.ndarray  # (2, 3) sensordata addresses of each foot's world position
    fall_contact: np.ndarray  # (n_fall_links,) sensordata address of each 'found' value

    @staticmethod
    def of(model: mujoco.MjModel, config: RobotConfig) -> RobotIndex:
        def sensor(name: str) -> int:
            return int(model.sensor_adr[model.sensor(name).id])

        return RobotIndex(
            qpos_joints=np.array([model.jnt_qposadr[model.joint(n).id] for n in config.joint_names]),
            qvel_joints=np.array([model.jnt_dofadr[model.joint(n).id] for n in config.joint_names]),
            actuators=np.array([model.actuator(n).id for n in config.joint_names]),
            base_body=model.body(config.base_link).id,
            foot_contact=np.array([sensor(f"{f}_contact") for f in config.foot_frames]),
            foot_force=np.array([sensor(f"{f}_contact") + 1 + np.arange(3) for f in config.foot_frames]),
            foot_pos=np.array([sensor(f"{f}_pos") + np.arange(3) for f in config.foot_frames]),
            fall_contact=np.array([sensor(f"{link}_contact") for link in config.fall_links]),
        )
