"""rsl-rl-lib's VecEnv over the batched walking env: one BatchWalkEnv per training terrain.

The actor sees exactly the contract's observation (150) so that the policy it learns can be
cloned from its logs; the critic also sees privileged terms (height above the terrain, foot
contacts, foot heights, air times, friction-free velocity). Actions: joint targets =
default + action_scale * a. Commands are resampled per robot every ``resample_s``; a share of
robots steer to heading 0 with a yaw-rate command (as the evaluation's operator does).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from biro_model.contract import ACTION_DIM, STATE_SLICES, ControlRate
from biro_model.kinematics import BatchKinematics
from biro_model.operator import heading
from biro_model.walk_batch import BatchWalkEnv, WalkConfig
from rl_teacher.config import RLEnvConfig
from rl_teacher.rewards import RewardInputs, total_reward

PRIVILEGED_DIM = 1 + 2 + 2 + 2 + 3


class BoltVecEnv(VecEnv):
    def __init__(self, config: RLEnvConfig | None = None, seed: int = 0, device: str = "cpu"):
        self.cfg = config = config or RLEnvConfig()
        self.device = device
        self.num_actions = ACTION_DIM
        rate = ControlRate(control_hz=config.control_hz)
        counts = np.floor(np.array([w for _, w in config.terrains]) * config.num_envs).astype(int)
        counts[0] += config.num_envs - counts.sum()
        self.groups: list[BatchWalkEnv] = []
        offset = 0
        for (terrain, _), count in zip(config.terrains, counts, strict=True):
            walk = WalkConfig(terrain=terrain, rate=rate, episode_s=config.episode_s, perturb=config.perturb)
            self.groups.append(BatchWalkEnv(walk, num_envs=int(count), seed=seed + offset))
            offset += int(count)
        self.num_envs = int(counts.sum())
        first = self.groups[0]
        self.dt = first.control_dt
        self.max_episode_length = first.max_episode_steps
        self.default_joint_pos = first.default_joint_pos
        self.joint_lower, self.joint_upper = first.joint_lower, first.joint_upper
        self.rng = np.random.default_rng(seed + 10**6)
        # Foot positions for rewards and the critic come from the Pinocchio model.
        self.kinematics = BatchKinematics(first.config.robot)
        n = self.num_envs
        self.raw_action = np.zeros((n, ACTION_DIM))
        self.air_time = np.zeros((n, 2))
        self.last_contact = np.zeros((n, 2), dtype=bool)
        self.command_timer = np.zeros(n)
        self.steer = np.zeros(n, dtype=bool)
        self.command = np.zeros((n, 3))
        self.scales = config.rewards.active()
        self.episode_sums = {k: np.zeros(n) for k in self.scales}
        self.episode_sums["tracking_error"] = np.zeros(n)
        self._obs = np.concatenate([g.reset() for g in self.groups])
        self._info = self._gather_info()
        self.prev_foot_pos = self._info["foot_pos"].copy()
        self.prev_terrain = self._info["terrain_height"].copy()
        self._resample(np.arange(n))
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=device)

    # ---- helpers ---------------------------------------------------------------------------
    def _slices(self):
        start = 0
        for group in self.groups:
            yield group, slice(start, start + group.num_envs)
            start += group.num_envs

    def _gather_info(self, infos: list[dict] | None = None, moved: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
        """The groups' info, concatenated, with Pinocchio's foot positions. ``moved`` = (feet (N, 2, 3),
        ids): feet still right for every robot but ``ids``, whose kinematics alone run again (after a
        step: the step's feet, and the robots reset since)."""
        infos = infos or [g.info() for g in self.groups]
        skip = ("final_observation", "done_ids")
        info = {k: np.concatenate([i[k] for i in infos]) for k in infos[0] if k not in skip}
        if moved is None:
            info["foot_pos"] = self.kinematics.feet(info["qpos"])
        else:
            feet, ids = moved
            info["foot_pos"] = feet.copy()
            info["foot_pos"][ids] = self.kinematics.feet(info["qpos"][ids])
        info["foot_clearance"] = info["foot_pos"][:, :, 2] - self._terrain_under(info["foot_pos"])
        return info

    def _terrain_under(self, points: np.ndarray) -> np.ndarray:
        """(N, 2, 3) world points -> (N, 2) terrain height under each, from its robot's terrain."""
        height = np.empty(points.shape[:2])
        for group, sl in self._slices():
            p = points[sl]
            height[sl] = group.scene.terrain.height_at(p[..., 0].ravel(), p[..., 1].ravel()).reshape(p.shape[:2])
        return height

    def _resample(self, ids: np.ndarray) -> None:
        c = self.cfg.commands
        n = len(ids)
        vx = self.rng.uniform(*c.lin_vel_x, n)
        fixed = self.rng.random(n) < c.fixed_share
        vx[fixed] = self.rng.choice(c.fixed_speeds, fixed.sum())
        vy = self.rng.uniform(*c.lin_vel_y, n) * ~fixed
        yaw = self.rng.uniform(*c.yaw_rate, n) * ~fixed
        self.command[ids] = np.stack([vx, vy, yaw], axis=1)
        self.steer[ids] = fixed | (self.rng.random(n) < c.heading_share)
        self.command_timer[ids] = c.resample_s

    def _apply_commands(self, quat: np.ndarray) -> None:
        steer = np.flatnonzero(self.steer)
        self.command[steer, 2] = np.clip(-self.cfg.commands.heading_gain * heading(quat[steer]), -0.5, 0.5)
        for group, sl in self._slices():
            group.set_command(self.command[sl])

    def _privileged(self, info: dict) -> np.ndarray:
        height = info["base_pos"][:, 2] - info["terrain_height"]
        foot_height = info["foot_pos"][:, :, 2] - info["terrain_height"][:, None]
        return np.concatenate(
            [
                height[:, None],
                info["foot_contact"].astype(float),
                foot_height,
                np.minimum(self.air_time, 1.0),
                info["base_lin_vel"],
            ],
            axis=1,
        )

    def _obs_dict(self, obs: np.ndarray, info: dict) -> TensorDict:
        return TensorDict(
            {
                "policy": torch.as_tensor(obs, dtype=torch.float32, device=self.device),
                "privileged": torch.as_tensor(self._privileged(info), dtype=torch.float32, device=self.device),
            },
            batch_size=[self.num_envs],
        )

    # ---- VecEnv ----------------------------------------------------------------------------
    def get_observations(self) -> TensorDict:
        return self._obs_dict(self._obs, self._info)

    def step(self, actions: torch.Tensor):
        raw = np.clip(actions.detach().cpu().numpy().astype(float), -self.cfg.action_clip, self.cfg.action_clip)
        targets = self.default_joint_pos + self.cfg.action_scale * raw
        self._apply_commands(self._info["base_quat"])
        results = []
        for group, sl in self._slices():
            results.append(group.step(targets[sl]))
        obs = np.concatenate([r[0] for r in results])
        terminated = np.concatenate([r[1] for r in results])
        truncated = np.concatenate([r[2] for r in results])
        step_infos = [r[3] for r in results]
        info = self._gather_info(step_infos)
        states = info.pop("state")
        fall_cause = info.pop("fall_cause")

        contact = info["foot_contact"]
        filtered = contact | self.last_contact
        first_contact = (self.air_time > 0) & filtered
        self.air_time += self.dt
        foot_vel = (info["foot_pos"] - self.prev_foot_pos) / self.dt
        terrain_rate = (info["terrain_height"] - self.prev_terrain) / self.dt
        joint_pos = states[:, STATE_SLICES["joint_pos"]] + self.default_joint_pos
        inputs = RewardInputs(
            states,
            raw,
            self.raw_action,
            info,
            first_contact,
            self.air_time.copy(),
            foot_vel,
            info["foot_clearance"],
            joint_pos,
            self.joint_lower,
            self.joint_upper,
            self.default_joint_pos,
            terrain_rate,
            terminated,
            self.cfg.reward_params,
        )
        reward, parts = total_reward(inputs, self.scales, self.dt)
        self.air_time *= ~filtered
        self.last_contact = contact
        self.raw_action = raw

        for name, value in parts.items():
            self.episode_sums[name] += value
        velocity_xy = states[:, STATE_SLICES["base_lin_vel"]][:, :2]
        err = np.linalg.norm(velocity_xy - states[:, STATE_SLICES["command"]][:, :2], axis=1)
        self.episode_sums["tracking_error"] += err
        done = terminated | truncated
        done_ids = np.flatnonzero(done)
        log = {}
        if len(done_ids):
            lengths = np.maximum(self.episode_length_buf.numpy()[done_ids] + 1, 1)
            for name, sums in self.episode_sums.items():
                per_second = sums[done_ids] / (lengths * self.dt)
                log[f"/reward/{name}" if name != "tracking_error" else "/metrics/tracking_error"] = float(
                    np.mean(sums[done_ids] / lengths if name == "tracking_error" else per_second)
                )
                sums[done_ids] = 0.0
            log["/metrics/fall_rate"] = float(np.mean(fall_cause[done_ids] > 0))
            log["/metrics/episode_s"] = float(np.mean(lengths * self.dt))
            self.air_time[done_ids] = 0.0
            self.last_contact[done_ids] = False
            self.raw_action[done_ids] = 0.0
            self._resample(done_ids)
        # Post-reset kinematics of the robots that were reset in this step.
        fresh = self._gather_info(moved=(info["foot_pos"], done_ids))
        self.prev_foot_pos = fresh["foot_pos"].copy()
        self.prev_terrain = fresh["terrain_height"].copy()
        self.command_timer -= self.dt
        expired = np.flatnonzero(self.command_timer <= 0)
        if len(expired):
            self._resample(expired)

        self.episode_length_buf += 1
        self.episode_length_buf[torch.as_tensor(done_ids, dtype=torch.long, device=self.device)] = 0
        self._obs, self._info = obs, fresh
        extras = {"time_outs": torch.as_tensor(truncated, dtype=torch.float32, device=self.device), "log": log}
        return (
            self._obs_dict(obs, fresh),
            torch.as_tensor(reward, dtype=torch.float32, device=self.device),
            torch.as_tensor(done, dtype=torch.long, device=self.device),
            extras,
        )

    def set_randomisation_strength(self, strength: float) -> None:
        """Put a share in [0, 1] of the configured randomisation in force on every robot."""
        for group in self.groups:
            group.set_perturbation_strength(strength)

    def with_config(self, **changes) -> RLEnvConfig:
        return replace(self.cfg, **changes)
