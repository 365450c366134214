"""Reward terms: small named functions returning unscaled (N,) values; scaled and summed in one
place (``total_reward``) and each logged. Inputs are the contract states and the env's info."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biro_model.contract import STATE_SLICES
from biro_model.conventions import world_to_base
from rl_teacher.config import RewardParams


@dataclass
class RewardInputs:
    states: np.ndarray  # (N, 30) contract states after the step
    raw_action: np.ndarray  # (N, 6) policy output (before scaling)
    prev_raw_action: np.ndarray  # (N, 6)
    info: dict  # BatchWalkEnv.info() after the step
    first_contact: np.ndarray  # (N, 2) bool: the foot touched down in this step
    air_time: np.ndarray  # (N, 2) s the foot was in the air before touching down
    foot_vel: np.ndarray  # (N, 2, 3) m/s, world frame, finite difference over the control step
    foot_clearance: np.ndarray  # (N, 2) m, foot point above the terrain directly under it
    joint_pos: np.ndarray  # (N, 6) rad, absolute
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    default_joint_pos: np.ndarray
    terrain_rate: np.ndarray  # (N,) m/s, rate of change of the terrain height under the base
    terminated: np.ndarray  # (N,) bool
    params: RewardParams


def _s(x: RewardInputs, name: str) -> np.ndarray:
    return x.states[:, STATE_SLICES[name]]


def tracking_lin_vel(x: RewardInputs) -> np.ndarray:
    err = _s(x, "base_lin_vel")[:, :2] - _s(x, "command")[:, :2]
    return np.exp(-np.sum(err**2, axis=1) / x.params.tracking_sigma)


def tracking_ang_vel(x: RewardInputs) -> np.ndarray:
    err = _s(x, "base_ang_vel")[:, 2] - _s(x, "command")[:, 2]
    return np.exp(-(err**2) / x.params.tracking_sigma)


def lin_vel_z(x: RewardInputs) -> np.ndarray:
    # World vertical velocity minus the terrain's own rise under the base (walking uphill rises).
    return (x.info["base_lin_vel_world"][:, 2] - x.terrain_rate) ** 2


def ang_vel_xy(x: RewardInputs) -> np.ndarray:
    return np.sum(_s(x, "base_ang_vel")[:, :2] ** 2, axis=1)


def orientation(x: RewardInputs) -> np.ndarray:
    return np.sum(_s(x, "projected_grav")[:, :2] ** 2, axis=1)


def base_height(x: RewardInputs) -> np.ndarray:
    height = x.info["base_pos"][:, 2] - x.info["terrain_height"]
    return np.minimum(height - x.params.base_height_target, 0.0) ** 2  # only too low is penalised


def torques(x: RewardInputs) -> np.ndarray:
    return np.sum(x.info["joint_torque"] ** 2, axis=1)


def joint_vel(x: RewardInputs) -> np.ndarray:
    return np.sum(_s(x, "joint_vel") ** 2, axis=1)


def action_rate(x: RewardInputs) -> np.ndarray:
    return np.sum((x.raw_action - x.prev_raw_action) ** 2, axis=1)


def joint_limits(x: RewardInputs) -> np.ndarray:
    mid, half = (x.joint_upper + x.joint_lower) / 2, (x.joint_upper - x.joint_lower) / 2
    excess = np.abs(x.joint_pos - mid) - x.params.soft_joint_limit * half
    return np.sum(np.clip(excess, 0.0, None), axis=1)


def feet_air_time(x: RewardInputs) -> np.ndarray:
    """legged_gym's term: sum over touchdowns of (air time - target), when commanded to move."""
    moving = np.linalg.norm(_s(x, "command")[:, :2], axis=1) > 0.05
    reward = np.sum((np.minimum(x.air_time, 0.5) - x.params.air_time_target) * x.first_contact, axis=1)
    return reward * moving


def single_stance(x: RewardInputs) -> np.ndarray:
    return (np.sum(x.info["foot_contact"], axis=1) == 1).astype(float)


def feet_slip(x: RewardInputs) -> np.ndarray:
    return np.sum(np.sum(x.foot_vel[:, :, :2] ** 2, axis=2) * x.info["foot_contact"], axis=1)


def feet_clearance(x: RewardInputs) -> np.ndarray:
    """Sum over feet of |v_xy| * max(target - clearance, 0): a foot that moves forward while low is
    penalised, so the swing lifts before it travels and drops near-vertically at the end (the shape
    that clears a riser it cannot see; mujoco_playground's feet_clearance, one-sided here)."""
    speed_xy = np.linalg.norm(x.foot_vel[:, :, :2], axis=2)  # (N, 2)
    deficit = np.clip(x.params.foot_clearance_target - x.foot_clearance, 0.0, None)
    return np.sum(speed_xy * deficit, axis=1)


def feet_crossing(x: RewardInputs) -> np.ndarray:
    """Left foot must stay left of the right foot (base frame): the model has no leg-leg collisions."""
    rel = x.info["foot_pos"] - x.info["base_pos"][:, None, :]  # (N, 2, 3)
    quat = np.repeat(x.info["base_quat"][:, None, :], 2, axis=1)
    local = world_to_base(quat, rel)
    gap = local[:, 0, 1] - local[:, 1, 1]
    return np.clip(x.params.min_feet_distance - gap, 0.0, None)


def hip_abduction(x: RewardInputs) -> np.ndarray:
    return np.sum((x.joint_pos[:, [0, 3]] - x.default_joint_pos[[0, 3]]) ** 2, axis=1)


def termination(x: RewardInputs) -> np.ndarray:
    return x.terminated.astype(float)


TERMS = {
    f.__name__: f
    for f in (
        tracking_lin_vel,
        tracking_ang_vel,
        lin_vel_z,
        ang_vel_xy,
        orientation,
        base_height,
        torques,
        joint_vel,
        action_rate,
        joint_limits,
        feet_air_time,
        single_stance,
        feet_slip,
        feet_clearance,
        feet_crossing,
        hip_abduction,
        termination,
    )
}


def total_reward(x: RewardInputs, scales: dict[str, float], dt: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """sum_k scale_k * dt * term_k(x), clipped at 0 before the termination penalty (legged_gym's
    only_positive_rewards), and each scaled term for logging."""
    parts = {name: scales[name] * dt * TERMS[name](x) for name in scales}
    total = sum(v for k, v in parts.items() if k != "termination")
    total = np.clip(total, 0.0, None) + parts.get("termination", 0.0)
    return total, parts
