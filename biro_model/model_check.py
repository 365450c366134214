"""Pinocchio vs MuJoCo: the two models built from one URDF must describe the same robot.

Checks (tolerances stated beside them): total and per-link mass; per-link spatial inertia (mass,
centre of mass, rotational inertia) in the world frame, the robot's centre of mass, both foot
positions and velocities (which also checks the velocity conventions) at random configurations;
joint limits, torque limits and armature.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from biro_model.conventions import mujoco_to_pinocchio
from biro_model.pinocchio_model import PinocchioRobot, build_pinocchio
from biro_model.robot_config import RobotConfig
from biro_model.scene import Scene, build_scene

TOLERANCES = {
    "mass_rel": 1e-9,  # relative
    "position_m": 1e-6,  # m
    "inertia_kgm2": 1e-9,  # kg m^2, entries of the world-frame rotational inertia
    "velocity_mps": 1e-6,  # m/s
    "limit": 1e-12,  # rad, N m, kg m^2
}


@dataclass
class CheckRow:
    name: str
    max_error: float
    tolerance: float

    @property
    def ok(self) -> bool:
        return bool(self.max_error <= self.tolerance)


@dataclass
class _Models:
    """The two models of one robot, and the MuJoCo bodies each Pinocchio joint carries (fixed links
    merge into their parent)."""

    robot: RobotConfig
    scene: Scene
    mj_data: mujoco.MjData
    pr: PinocchioRobot
    groups: dict[int, list[int]]


def _models(robot: RobotConfig) -> _Models:
    scene = build_scene(robot, "flat")
    pr = build_pinocchio(robot)
    groups: dict[int, list[int]] = {}
    for b in range(1, scene.model.nbody):
        frame = pr.model.getFrameId(scene.model.body(b).name, pin.BODY)
        groups.setdefault(pr.model.frames[frame].parentJoint, []).append(b)
    return _Models(robot, scene, mujoco.MjData(scene.model), pr, groups)


def _mass_rows(m: _Models) -> list[CheckRow]:
    mj_model, model = m.scene.model, m.pr.model
    mj_total = float(mj_model.body_mass.sum())
    pin_total = float(sum(inertia.mass for inertia in model.inertias))
    link_mass = max(
        abs(mj_model.body_mass[bodies].sum() - model.inertias[j].mass) / max(model.inertias[j].mass, 1e-12)
        for j, bodies in m.groups.items()
    )
    return [
        CheckRow("total mass (rel)", abs(mj_total - pin_total) / pin_total, TOLERANCES["mass_rel"]),
        CheckRow(f"per-link mass ({len(m.groups)} links, rel)", link_mass, TOLERANCES["mass_rel"]),
    ]


def _set_random_state(m: _Models, rng: np.random.Generator) -> np.ndarray:
    """Both models at one random state (base anywhere in a 2 m cube, any orientation, joints in
    range, random velocities) -> Pinocchio's q."""
    qpos = m.scene.default_qpos.copy()
    qpos[0:3] = rng.uniform(-1, 1, 3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[m.scene.index.qpos_joints] = rng.uniform(np.asarray(m.robot.joint_lower), np.asarray(m.robot.joint_upper))
    qvel = rng.normal(size=m.scene.model.nv)
    m.mj_data.qpos[:], m.mj_data.qvel[:] = qpos, qvel
    mujoco.mj_forward(m.scene.model, m.mj_data)
    q, v = mujoco_to_pinocchio(qpos, qvel)
    pin.forwardKinematics(m.pr.model, m.pr.data, q, v)
    pin.updateFramePlacements(m.pr.model, m.pr.data)
    return q


def _state_errors(m: _Models, q: np.ndarray, errors: dict[str, float]) -> None:
    """Raise ``errors`` to this state's largest gaps between the two models."""
    mj_model, mj_data, model, data = m.scene.model, m.mj_data, m.pr.model, m.pr.data
    for j, bodies in m.groups.items():
        mj_inertia = pin.Inertia.Zero()
        for b in bodies:
            rot = mj_data.ximat[b].reshape(3, 3)
            local = pin.Inertia(mj_model.body_mass[b], np.zeros(3), rot @ np.diag(mj_model.body_inertia[b]) @ rot.T)
            mj_inertia += pin.SE3(np.eye(3), mj_data.xipos[b].copy()).act(local)
        pin_inertia = data.oMi[j].act(model.inertias[j])
        errors["link_com"] = max(errors["link_com"], np.abs(mj_inertia.lever - pin_inertia.lever).max())
        errors["inertia"] = max(errors["inertia"], np.abs(mj_inertia.inertia - pin_inertia.inertia).max())
    com = pin.centerOfMass(model, data, q)
    errors["robot_com"] = max(errors["robot_com"], np.abs(com - mj_data.subtree_com[m.scene.index.base_body]).max())
    for k, frame in enumerate(m.pr.foot_frame_ids):
        site = mj_model.site(f"{m.robot.foot_frames[k]}_site").id
        errors["foot"] = max(errors["foot"], np.abs(data.oMf[frame].translation - mj_data.site_xpos[site]).max())
        vel6 = np.zeros(6)
        mujoco.mj_objectVelocity(mj_model, mj_data, mujoco.mjtObj.mjOBJ_SITE, site, vel6, 0)  # world frame
        pin_vel = pin.getFrameVelocity(model, data, frame, pin.LOCAL_WORLD_ALIGNED).linear
        errors["foot_vel"] = max(errors["foot_vel"], np.abs(pin_vel - vel6[3:]).max())


def _limit_rows(m: _Models) -> list[CheckRow]:
    mj_model, model, pr, index = m.scene.model, m.pr.model, m.pr, m.scene.index
    joints = [mj_model.joint(name).id for name in m.robot.joint_names]
    ranges = max(
        np.abs(mj_model.jnt_range[joints, 0] - model.lowerPositionLimit[pr.joint_q_index]).max(),
        np.abs(mj_model.jnt_range[joints, 1] - model.upperPositionLimit[pr.joint_q_index]).max(),
    )
    torque = np.abs(mj_model.actuator_forcerange[index.actuators, 1] - model.effortLimit[pr.joint_v_index]).max()
    armature = np.abs(mj_model.dof_armature[index.qvel_joints] - model.armature[pr.joint_v_index]).max()
    return [
        CheckRow("joint ranges (rad)", ranges, TOLERANCES["limit"]),
        CheckRow("torque limits (N m)", torque, TOLERANCES["limit"]),
        CheckRow("armature (kg m^2)", armature, TOLERANCES["limit"]),
    ]


def run_model_check(robot: RobotConfig | None = None, configurations: int = 25, seed: int = 0) -> list[CheckRow]:
    m = _models(robot or RobotConfig())
    rng = np.random.default_rng(seed)
    errors = {"link_com": 0.0, "inertia": 0.0, "robot_com": 0.0, "foot": 0.0, "foot_vel": 0.0}
    for _ in range(configurations):
        _state_errors(m, _set_random_state(m, rng), errors)
    n = configurations
    return [
        *_mass_rows(m),
        CheckRow(f"link centres of mass ({n} configs, m)", errors["link_com"], TOLERANCES["position_m"]),
        CheckRow(f"link inertias, world frame ({n} configs, kg m^2)", errors["inertia"], TOLERANCES["inertia_kgm2"]),
        CheckRow(f"robot centre of mass ({n} configs, m)", errors["robot_com"], TOLERANCES["position_m"]),
        CheckRow(f"foot positions ({n} configs, m)", errors["foot"], TOLERANCES["position_m"]),
        CheckRow(f"foot velocities ({n} configs, m/s)", errors["foot_vel"], TOLERANCES["velocity_mps"]),
        *_limit_rows(m),
    ]


def format_rows(rows: list[CheckRow]) -> str:
    width = max(len(r.name) for r in rows)
    lines = [f"{'check':<{width}}  {'max error':>11}  {'tolerance':>9}  result", "-" * (width + 34)]
    lines += [
        f"{r.name:<{width}}  {r.max_error:11.3e}  {r.tolerance:9.0e}  {'ok' if r.ok else 'MISMATCH'}" for r in rows
    ]
    return "\n".join(lines)
