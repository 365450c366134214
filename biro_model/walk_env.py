"""``BiRoWalk-v0``: the single-robot Gymnasium env, the batched env's code on the serial backend.

    env = gymnasium.make("BiRoWalk-v0", terrain="slope:deg=10.2", command=(1.0, 0.0, 0.0), seed=0)

Observation (150,): the last 5 contract states, oldest first. Action (6,): joint-angle targets
(rad), clipped to the joint ranges. Reward: legged_gym's velocity-tracking term
exp(-|v_xy - cmd_xy|^2 / 0.25) (a convenience; teachers compute their own). Terminated on a fall
(base low, tilt, body contact); truncated at ``episode_s``. ``info`` carries base pose and
velocity, foot contacts and positions, joint torques and the terrain height under the base.
"""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np

from biro_model.contract import OBS_DIM
from biro_model.walk_batch import FALL_CAUSES, BatchWalkEnv, WalkConfig


class BiRoWalkEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}  # noqa: RUF012 - gymnasium.Env declares it so

    def __init__(self, config: WalkConfig | None = None, seed: int = 0, render_mode: str | None = None, **overrides):
        config = replace(config or WalkConfig(), **overrides)
        self.walk = BatchWalkEnv(config, num_envs=1, seed=seed, backend="serial")
        self._seed = seed
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(config.rate.control_hz))
        lower, upper = self.walk.joint_lower, self.walk.joint_upper
        self.action_space = gym.spaces.Box(lower.astype(np.float32), upper.astype(np.float32), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32)
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:  # a new seed restarts the robot's random stream
            self.walk.rngs[0] = np.random.default_rng(seed)
        if options and "command" in options:
            self.walk.set_command(np.asarray(options["command"], dtype=float))
        obs = self.walk.reset()
        return obs[0].astype(np.float32), self._info(self.walk.info())

    def step(self, action):
        obs, terminated, truncated, info = self.walk.step(np.asarray(action, dtype=float)[None])
        out = self._info(info)
        out["fall_cause"] = FALL_CAUSES[int(info["fall_cause"][0])]
        if len(info["done_ids"]):  # the single env leaves the reset to the caller, as Gymnasium expects
            obs = info["final_observation"]
        vel_error = info["base_lin_vel"][0, :2] - info["command"][0, :2]
        reward = float(np.exp(-np.sum(vel_error**2) / 0.25))
        return obs[0].astype(np.float32), reward, bool(terminated[0]), bool(truncated[0]), out

    @staticmethod
    def _info(info: dict) -> dict:
        return {
            key: np.asarray(value)[0] for key, value in info.items() if key not in ("final_observation", "done_ids")
        }

    def render(self):
        from biro_model.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.walk.scene)
        return self._renderer.frame(self.walk.physics.qpos[0])

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
