"""The walking environment for N robots at once: arrays in, arrays out, one contract.

``BatchWalkEnv.step(actions (N, 6))`` applies joint-angle targets for one control step (the PD
runs inside every physics step), then returns (observations (N, 150), terminated (N,),
truncated (N,), info). Robots that finish are reset in the same step: their returned observation
is the first of the new episode and ``info["final_observation"]`` holds the last of the old one.
Robot i of a batch seeded s draws exactly what a single env seeded s + i draws (same reset noise,
perturbations, pushes), so both produce the same trajectories for the same actions.

The env computes no reward: each consumer (the RL teacher, the evaluation) computes its own from
the states and ``info``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from biro_model.contract import (
    ACTION_DIM,
    OBS_DIM,
    STATE_DIM,
    STATE_SLICES,
    ControlRate,
    ObservationHistory,
    build_state,
)
from biro_model.conventions import world_to_base
from biro_model.errors import ConfigError
from biro_model.perturbations import Perturbations
from biro_model.physics import BatchPhysics, SerialPhysics
from biro_model.robot_config import RobotConfig
from biro_model.scene import SPAWN_CLEARANCE, Scene, build_scene
from biro_model.terrain_spec import TerrainSpec

FALL_CAUSES = ("", "base_low", "tilt", "body_contact")


@dataclass(frozen=True)
class WalkConfig:
    robot: RobotConfig = field(default_factory=RobotConfig)
    terrain: str | TerrainSpec = "flat"
    rate: ControlRate = field(default_factory=ControlRate)
    command: tuple[float, float, float] = (0.3, 0.0, 0.0)  # vx (m/s), vy (m/s), yaw rate (rad/s)
    episode_s: float = 20.0  # truncation time limit
    reset_joint_noise: float = 0.05  # rad, uniform half-width around the default pose
    fall_height: float = 0.18  # m: base below this height above the terrain is a fall
    fall_tilt_deg: float = 60.0  # base tilt beyond this is a fall
    perturb: Perturbations = field(default_factory=Perturbations)

    def __post_init__(self) -> None:
        if self.episode_s <= 0:
            raise ConfigError(f"WalkConfig.episode_s: expected > 0, found {self.episode_s}")
        if len(self.command) != 3:
            raise ConfigError(f"WalkConfig.command: expected (vx, vy, yaw_rate), found {self.command}")
        if self.reset_joint_noise < 0:
            raise ConfigError(f"WalkConfig.reset_joint_noise: expected >= 0, found {self.reset_joint_noise}")


class BatchWalkEnv:
    def __init__(
        self,
        config: WalkConfig | None = None,
        num_envs: int = 1,
        seed: int = 0,
        backend: str = "batch",
        nthread: int = 0,
        scene: Scene | None = None,
    ):
        self.config = config = config or WalkConfig()
        self.num_envs = num_envs
        self.scene = scene or build_scene(config.robot, config.terrain, config.rate)
        self.physics: BatchPhysics | SerialPhysics
        if backend == "batch":
            self.physics = BatchPhysics(self.scene.model, num_envs, nthread)
        elif backend == "serial":
            self.physics = SerialPhysics(self.scene.model, num_envs)
        else:
            raise ConfigError(f"BatchWalkEnv backend: expected 'batch' or 'serial', found {backend!r}")
        model, index = self.scene.model, self.scene.index
        self.index = index
        self.decimation = config.rate.decimation
        self.control_dt = config.rate.control_dt
        self.max_episode_steps = round(config.episode_s / self.control_dt)
        self.default_joint_pos = np.asarray(config.robot.default_joint_pos)
        self.joint_lower = np.asarray(config.robot.joint_lower)
        self.joint_upper = np.asarray(config.robot.joint_upper)
        self.terrain_geoms = np.array([g for g in range(model.ngeom) if model.geom(g).name.startswith("terrain")])
        self.base_mass = float(model.body_mass[index.base_body])
        # The perturbations in force: the config's, or a fraction of them (set_perturbation_strength).
        # Buffers (the delay FIFO, the clean history) are sized for the config's.
        self.perturb = config.perturb
        self.noise_std = config.perturb.noise_std()
        self.min_gravity_z = -np.cos(np.radians(config.fall_tilt_deg))

        n = num_envs
        self.rngs = [np.random.default_rng(seed + i) for i in range(n)]
        self.command = np.tile(np.asarray(config.command, dtype=float), (n, 1))
        self.prev_action = np.tile(self.default_joint_pos, (n, 1))
        # Action delay FIFO (N, max_delay + 1, 6): the newest action last; robot i executes the one
        # delay[i] control steps old.
        self.max_delay = config.perturb.delay_bounds()[1]
        self.pending = np.tile(self.default_joint_pos, (n, self.max_delay + 1, 1))
        self.delay = np.full(n, self.max_delay)
        # The robot of each current episode: its ground friction and base mass offset (kg), drawn
        # where randomised, else the model's (the delay is ``self.delay``).
        self.drawn_friction = np.full(n, float(model.geom_friction[self.terrain_geoms[0], 0]))
        self.drawn_mass_offset = np.zeros(n)
        self.episode_step = np.zeros(n, dtype=int)
        self.next_push = np.zeros(n)
        # The episode's last push: its velocity kick (N, 2) m/s in the world x, y, and its episode time
        # (s); a zero kick at 0 s until the first push.
        self.last_push = np.zeros((n, 2))
        self.last_push_s = np.zeros(n)
        self.history = ObservationHistory(n)
        # The noise-free history beside the observed one (only kept when observations are noisy): what
        # a teacher labelling the robot's states reads (clean labels for noisy observations).
        self.clean_history = ObservationHistory(n) if config.perturb.obs_noise > 0 else None
        self.states = np.zeros((n, STATE_DIM))
        self.observation_space_dim, self.action_space_dim = OBS_DIM, ACTION_DIM

    # ---- reset -------------------------------------------------------------------------------
    def reset(self, ids: np.ndarray | None = None) -> np.ndarray:
        """Reset robots ``ids`` (all by default); returns all observations (N, 150)."""
        ids = np.arange(self.num_envs) if ids is None else np.asarray(ids)
        if len(ids):
            self._reset(ids)
        return self.history.observations()

    def _reset(self, ids: np.ndarray) -> None:
        cfg, perturb = self.config, self.perturb
        noise = cfg.reset_joint_noise
        joints = np.stack([self.rngs[i].uniform(-noise, noise, ACTION_DIM) for i in ids]) + self.default_joint_pos
        if perturb.friction is not None:
            friction = np.array([self.rngs[i].uniform(*perturb.friction) for i in ids])
            self.physics.set_friction(ids, self.terrain_geoms, friction)
            self.drawn_friction[ids] = friction
        if perturb.mass is not None:
            offset = np.array([self.rngs[i].uniform(*perturb.mass) for i in ids])
            self.physics.set_mass(ids, self.index.base_body, self.base_mass + offset)
            self.drawn_mass_offset[ids] = offset
        lo, hi = perturb.delay_bounds()
        if lo < hi:
            self.delay[ids] = [self.rngs[i].integers(lo, hi + 1) for i in ids]
        else:
            self.delay[ids] = hi
        self.next_push[ids] = perturb.push_every
        self.last_push[ids], self.last_push_s[ids] = 0.0, 0.0
        qpos = np.tile(self.scene.default_qpos, (len(ids), 1))
        qpos[:, self.index.qpos_joints] = np.clip(joints, self.joint_lower, self.joint_upper)
        qvel = np.zeros((len(ids), self.scene.model.nv))
        ctrl = np.tile(self.default_joint_pos, (len(ids), 1))
        # Spawn: place the lower foot SPAWN_CLEARANCE above the pad (feet positions from a forward pass).
        self.physics.reset(ids, qpos, qvel, ctrl)
        foot_z = self.physics.sensordata[np.ix_(ids, self.index.foot_pos[:, 2])].min(axis=1)
        qpos[:, 2] += self.config.robot.contact.foot_radius + SPAWN_CLEARANCE - foot_z
        self.physics.reset(ids, qpos, qvel, ctrl)
        self.prev_action[ids] = self.default_joint_pos
        self.pending[ids] = self.default_joint_pos
        self.episode_step[ids] = 0
        states = self._states(ids)
        self.states[ids] = states
        self.history.reset(ids, self._observe(ids, states))
        if self.clean_history is not None:
            self.clean_history.reset(ids, states)

    # ---- step --------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.num_envs, ACTION_DIM):
            raise ConfigError(
                f"BatchWalkEnv.step: expected actions of shape {(self.num_envs, ACTION_DIM)}, found {actions.shape}"
            )
        if not np.all(np.isfinite(actions)):
            raise ConfigError("BatchWalkEnv.step: actions contain NaN or Inf")
        actions = np.clip(actions, self.joint_lower, self.joint_upper)
        # Action delay: execute the action of `delay` control steps ago.
        self.pending = np.concatenate([self.pending[:, 1:], actions[:, None]], axis=1)
        all_ids = np.arange(self.num_envs)
        self.physics.ctrl[:, self.index.actuators] = self.pending[all_ids, self.max_delay - self.delay]
        self._push()
        self.physics.step(self.decimation)
        self.prev_action[:] = actions
        self.episode_step += 1

        self.states = self._states(all_ids)
        self.history.push(self._observe(all_ids, self.states))
        if self.clean_history is not None:
            self.clean_history.push(self.states)
        info = self.info()
        cause = self._fall_cause(info)
        terminated = cause > 0
        truncated = (self.episode_step >= self.max_episode_steps) & ~terminated
        info["fall_cause"] = cause
        info["state"] = self.states.copy()
        done = np.flatnonzero(terminated | truncated)
        info["final_observation"] = self.history.observations()[done]
        info["done_ids"] = done
        if len(done):
            self._reset(done)
        return self.history.observations(), terminated, truncated, info

    def _push(self) -> None:
        perturb = self.perturb
        if perturb.push <= 0:
            return
        time = self.episode_step * self.control_dt
        for i in np.flatnonzero(time >= self.next_push):
            kick = self.rngs[i].uniform(-perturb.push, perturb.push, 2)
            self.physics.qvel[i, 0:2] += kick
            self.last_push[i], self.last_push_s[i] = kick, time[i]
            self.next_push[i] += perturb.push_every

    def _states(self, ids: np.ndarray) -> np.ndarray:
        return build_state(
            self.physics.qpos[ids],
            self.physics.qvel[ids],
            self.command[ids],
            self.prev_action[ids],
            self.default_joint_pos,
            self.index.qpos_joints,
            self.index.qvel_joints,
        )

    def _observe(self, ids: np.ndarray, states: np.ndarray) -> np.ndarray:
        """The states the controller sees: with observation noise when it is on."""
        if self.perturb.obs_noise <= 0:
            return states
        noise = np.stack([self.rngs[i].uniform(-1.0, 1.0, states.shape[1]) for i in ids])
        return states + noise * self.noise_std

    def _fall_cause(self, info: dict) -> np.ndarray:
        """Index into FALL_CAUSES per robot; 0 = no fall. Body contact wins over tilt over height."""
        height = info["base_pos"][:, 2] - info["terrain_height"]
        cause = np.zeros(self.num_envs, dtype=int)
        cause[height < self.config.fall_height] = 1
        cause[self.states[:, STATE_SLICES["projected_grav"]][:, 2] > self.min_gravity_z] = 2  # gravity z
        cause[info["body_contact"]] = 3
        return cause

    def set_perturbation_strength(self, strength: float) -> None:
        """Put a fraction in [0, 1] of the config's perturbations in force (a randomisation
        curriculum): kicks and observation noise from the next step, friction, mass and delay from
        each robot's next reset."""
        self.perturb = self.config.perturb.scaled(strength, self.config.robot.contact.friction)
        self.noise_std = self.perturb.noise_std()

    # ---- queries -----------------------------------------------------------------------------
    def clean_observations(self) -> np.ndarray:
        """(N, 150) the current observations without observation noise (the observations themselves
        when the noise is off)."""
        return (self.clean_history or self.history).observations()

    def set_command(self, command: np.ndarray, ids: np.ndarray | None = None) -> None:
        """Command (vx, vy, yaw rate) per robot, (len(ids), 3) or (3,)."""
        self.command[slice(None) if ids is None else ids] = command

    def info(self) -> dict:
        qpos, qvel, sensors = self.physics.qpos, self.physics.qvel, self.physics.sensordata
        base_pos = qpos[:, 0:3].copy()
        return {
            "time": self.episode_step * self.control_dt,
            "base_pos": base_pos,
            "base_quat": qpos[:, 3:7].copy(),  # (w, x, y, z)
            "base_lin_vel_world": qvel[:, 0:3].copy(),
            "base_lin_vel": world_to_base(qpos[:, 3:7], qvel[:, 0:3]),
            "foot_contact": sensors[:, self.index.foot_contact] > 0,
            "foot_force": np.linalg.norm(sensors[:, self.index.foot_force], axis=-1),
            "foot_pos": sensors[:, self.index.foot_pos],  # sensors: from the last physics step's start (5 ms)
            "body_contact": np.any(sensors[:, self.index.fall_contact] > 0, axis=1),
            "joint_torque": self.physics.actuator_force[:, self.index.actuators].copy(),
            "terrain_height": self.scene.terrain.height_at(base_pos[:, 0], base_pos[:, 1]),
            "command": self.command.copy(),
            "qpos": qpos.copy(),  # full MuJoCo state, for teachers that read privileged state
            "qvel": qvel.copy(),
            # The robot of the current episode (drawn where randomised, else the model's).
            "friction": self.drawn_friction.copy(),
            "mass_offset_kg": self.drawn_mass_offset.copy(),
            "delay_steps": self.delay.copy(),
            "last_push": self.last_push.copy(),  # (N, 2) m/s, the episode's last kick (0 before any)
            "last_push_s": self.last_push_s.copy(),
        }
