"""One compiled MuJoCo scene: the robot on a terrain, with the control rate's physics step."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from biro_model.contract import ControlRate
from biro_model.errors import ConfigError
from biro_model.mujoco_model import RobotIndex, load_robot_spec
from biro_model.robot_config import RobotConfig
from biro_model.terrain import Terrain, build_terrain
from biro_model.terrain_spec import TerrainSpec, parse_terrain

SPAWN_CLEARANCE = 0.002  # m between the lower foot and the ground at spawn


@dataclass
class Scene:
    robot: RobotConfig
    terrain: Terrain
    rate: ControlRate
    model: mujoco.MjModel
    index: RobotIndex
    default_qpos: np.ndarray  # (nq,) standing pose at the origin, lower foot just above the ground

    def spawn_qpos(self, joint_pos: np.ndarray) -> np.ndarray:
        """Standing at the origin with joints ``joint_pos`` (6,), the lower foot SPAWN_CLEARANCE above the pad."""
        qpos = self.default_qpos.copy()
        qpos[self.index.qpos_joints] = joint_pos
        data = mujoco.MjData(self.model)  # spawn poses of single robots only: the env spawns in batch
        data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, data)
        foot_z = min(data.site_xpos[self.model.site(f"{f}_site").id, 2] for f in self.robot.foot_frames)
        qpos[2] += self.robot.contact.foot_radius + SPAWN_CLEARANCE - foot_z
        return qpos


def build_scene(
    robot: RobotConfig | None = None, terrain: str | TerrainSpec = "flat", rate: ControlRate | None = None
) -> Scene:
    robot = robot or RobotConfig()
    rate = rate or ControlRate()
    if robot.contact.solref_timeconst < 2 * rate.physics_dt:
        raise ConfigError(
            f"ContactConfig.solref_timeconst: expected >= 2 x ControlRate.physics_dt = {2 * rate.physics_dt} s "
            f"(MuJoCo's stability rule), found {robot.contact.solref_timeconst} s"
        )
    spec = load_robot_spec(robot)
    spec.option.timestep = rate.physics_dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    _add_visuals(spec)
    terrain_obj = build_terrain(parse_terrain(terrain), spec.worldbody, spec, robot.contact)
    model = spec.compile()
    index = RobotIndex.of(model, robot)
    qpos = model.qpos0.copy()
    qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    scene = Scene(robot, terrain_obj, rate, model, index, qpos)
    scene.default_qpos = scene.spawn_qpos(np.asarray(robot.default_joint_pos))
    return scene


def _add_visuals(spec: mujoco.MjSpec) -> None:
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.32, 0.36, 0.40],
        rgb2=[0.22, 0.25, 0.28],
        width=256,
        height=256,
    )
    spec.add_material(name="terrain", textures=["", "grid"], texrepeat=[4, 4], texuniform=True, reflectance=0.05)
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.6, 0.75, 0.9],
        rgb2=[0.1, 0.15, 0.25],
        width=256,
        height=256,
    )
    spec.worldbody.add_light(
        name="sun",
        pos=[0, 0, 5],
        dir=[-0.3, 0.2, -1],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.8, 0.8, 0.8],
    )
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 720
