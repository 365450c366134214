"""Configs of the RL teacher: rewards, commands, training terrains, randomisation, PPO.

Training terrains are flat ground and uphill slopes (the paper's Table I: 5.7 and 10.2 deg, plus
14 deg for margin). Rough ground, rough slopes, steps and discrete terrain stay OUT of training on
purpose: the diffusion policy's claim is generalisation to terrain it never saw, and its data
comes from this teacher.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

from biro_model.errors import ConfigError
from biro_model.key_values import parse_key_values
from biro_model.perturbations import Perturbations


@dataclass(frozen=True)
class RewardScales:
    """Weights of the named reward terms in rl_teacher/rewards.py (each multiplied by dt)."""

    tracking_lin_vel: float = 1.5
    tracking_ang_vel: float = 0.5
    lin_vel_z: float = -2.0
    ang_vel_xy: float = -0.05
    orientation: float = -5.0
    base_height: float = -30.0
    torques: float = -1e-3
    joint_vel: float = -1e-4
    action_rate: float = -0.01
    joint_limits: float = -5.0
    feet_air_time: float = 2.0
    single_stance: float = 0.3
    feet_slip: float = -0.2
    # A foot that travels while low (under foot_clearance_target) costs |v_xy| x the deficit: the
    # swing lifts, then travels, then drops. With it the teacher climbs steps at 1 m/s, which it never
    # trained on, at a cost on rough ground at 1 m/s (docs/2026-12-16-rl-teacher-swing.md).
    feet_clearance: float = -4.0
    feet_crossing: float = -50.0
    hip_abduction: float = -0.5
    termination: float = -20.0

    def active(self) -> dict[str, float]:
        return {k: v for k, v in vars(self).items() if v != 0.0}


@dataclass(frozen=True)
class RewardParams:
    tracking_sigma: float = 0.15  # (m/s)^2 in exp(-err^2 / sigma)
    base_height_target: float = 0.31  # m above the terrain
    air_time_target: float = 0.25  # s, a step for 0.4 m legs (legged_gym's 0.5 s is for ANYmal)
    min_feet_distance: float = 0.06  # m, lateral (base frame): the model has no leg-leg collisions
    soft_joint_limit: float = 0.9  # fraction of the joint range before the limit penalty starts
    foot_clearance_target: float = 0.08  # m, foot point over the ground under it (sphere centre)


def with_floats(config, text: str, flag: str):
    """``"feet_clearance=-2,feet_slip=-0.1"`` -> a copy of the float-field dataclass ``config`` with
    those fields set; an unknown name or a non-number fails naming ``flag``, the name and the choices."""
    names = {f.name for f in fields(config)}
    return replace(config, **parse_key_values(text, flag, names, lambda _key, raw: float(raw)))


@dataclass(frozen=True)
class CommandRanges:
    lin_vel_x: tuple[float, float] = (0.0, 1.2)  # m/s
    lin_vel_y: tuple[float, float] = (-0.15, 0.15)  # m/s
    yaw_rate: tuple[float, float] = (-0.5, 0.5)  # rad/s
    resample_s: float = 8.0
    heading_gain: float = 1.0  # a share of robots steer back to heading 0 (as eval does)
    heading_share: float = 0.5
    fixed_speeds: tuple[float, ...] = (0.3, 1.0)  # a share of commands are exactly the eval speeds
    fixed_share: float = 0.4


# Domain randomisation of the teacher, each term as Bolt is trained for the field (Gepetto/BoltLocomotion,
# Isaac Lab) unless said: ground friction 0.4-1.5; base mass +-20% (of the 0.614 kg base); 0-2 control
# steps of action delay, drawn per episode; base xy velocity kicks (legged_gym kicks U[-1, 1] m/s every
# 15 s for a 30 kg ANYmal; 0.5 m/s every 7 s for the 1.25 kg Bolt); observation noise at legged_gym's
# noise scales (biro_model.perturbations.NOISE_STD, noise level 1).
TEACHER_RANDOMISATION = Perturbations(
    friction=(0.4, 1.5), mass=(-0.123, 0.123), push=0.5, push_every=7.0, obs_noise=1.0, delay=(0, 2)
)


@dataclass(frozen=True)
class RLEnvConfig:
    num_envs: int = 1024
    terrains: tuple[tuple[str, float], ...] = (
        ("flat", 0.35),
        ("slope:deg=5.7", 0.2),
        ("slope:deg=10.2", 0.3),
        ("slope:deg=14", 0.15),
    )
    episode_s: float = 20.0
    action_scale: float = 0.5  # joint target = default + action_scale * a (Bolt RL work)
    action_clip: float = 6.0
    control_hz: float = 50.0
    perturb: Perturbations = field(default_factory=lambda: TEACHER_RANDOMISATION)
    # A randomisation curriculum: the perturbations grow linearly from none to ``perturb`` over the
    # first ``randomisation_ramp`` PPO iterations (0: in full from the first), so the gait is learnt
    # before it is made robust (docs/2026-12-17-teacher-curriculum.md; 200 of make teacher's 700
    # iterations, chosen over 300 on the training cells: docs/2026-12-18-teacher-40-minutes.md).
    randomisation_ramp: int = 200
    commands: CommandRanges = field(default_factory=CommandRanges)
    rewards: RewardScales = field(default_factory=RewardScales)
    reward_params: RewardParams = field(default_factory=RewardParams)

    def randomisation_strength(self, iteration: int) -> float:
        """The share in [0, 1] of ``perturb`` in force during PPO iteration ``iteration`` (from 0)."""
        if self.randomisation_ramp == 0:
            return 1.0
        return min(1.0, iteration / self.randomisation_ramp)

    def __post_init__(self) -> None:
        if self.randomisation_ramp < 0:
            raise ConfigError(
                f"RLEnvConfig.randomisation_ramp: expected >= 0 iterations, found {self.randomisation_ramp}"
            )
        if self.num_envs < len(self.terrains):
            raise ConfigError(f"RLEnvConfig.num_envs: expected >= {len(self.terrains)} (one per terrain)")
        if abs(sum(w for _, w in self.terrains) - 1.0) > 1e-6:
            raise ConfigError(f"RLEnvConfig.terrains: expected weights summing to 1, found {self.terrains}")


@dataclass(frozen=True)
class PPOConfig:
    """rsl-rl-lib 5 PPO settings (legged_gym's, with a smaller network for 2 CPU cores)."""

    actor_hidden: tuple[int, ...] = (256, 128, 64)
    critic_hidden: tuple[int, ...] = (256, 128, 64)
    activation: str = "elu"
    init_std: float = 0.8
    num_steps_per_env: int = 24
    learning_rate: float = 1e-3
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    entropy_coef: float = 0.005
    desired_kl: float = 0.01
    max_grad_norm: float = 1.0

    def runner_dict(self) -> dict:
        """The rsl-rl 5 runner config: separate actor and critic MLPModels, GaussianDistribution."""

        def model(hidden: tuple[int, ...], distribution: bool) -> dict:
            out = {
                "class_name": "MLPModel",
                "hidden_dims": list(hidden),
                "activation": self.activation,
                "obs_normalization": True,
            }
            if distribution:
                out["distribution_cfg"] = {"class_name": "GaussianDistribution", "init_std": self.init_std}
            return out

        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": 10**9,
            "obs_groups": {"actor": ["policy"], "critic": ["policy", "privileged"]},
            "actor": model(self.actor_hidden, True),
            "critic": model(self.critic_hidden, False),
            "algorithm": {
                "class_name": "PPO",
                "learning_rate": self.learning_rate,
                "num_learning_epochs": self.num_learning_epochs,
                "num_mini_batches": self.num_mini_batches,
                "clip_param": self.clip_param,
                "gamma": self.gamma,
                "lam": self.lam,
                "entropy_coef": self.entropy_coef,
                "desired_kl": self.desired_kl,
                "max_grad_norm": self.max_grad_norm,
                "schedule": "adaptive",
            },
        }
