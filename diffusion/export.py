"""The diffusion policy and the BC baseline as ONNX graphs: the normalisers, the whole sampling loop
and the joint-range clip inside, so a robot-side program runs one graph per control step.

Why the whole loop as one graph (noise an input) rather than the latent and denoiser graphs and a
loop outside: the sampler's coefficients, the step order and the clamp travel with the weights, a
robot-side program has nothing to re-implement, and one call per action costs less than T + 1
calls. The noise is an input, so a run is reproducible: the same observation and noise give the
same joint targets as the project's sampler (to ~1e-6, ``tests/test_export.py``).

The loop is the fast path's (diffusion/fast_sampler.py), over the same per-step table
(``schedule.sampling_steps``):
    z = M(obs_n);  c = W1_z z                       (once per action)
    h = W1_x x + c + E[t];  eps = MLP(h)           (per step; E[t] = W1_e emb(t) + b1, constants)
    x0 = clamp((x - sqrt(1 - abar) eps) / sqrt(abar));  x = c0 x0 + ct x + sigma n_k
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from biro_model.onnx_file import export_module, file_digest
from biro_model.robot_config import RobotConfig
from biro_model.shipped import portable_path
from diffusion import checkpoint
from diffusion.model import BCNet, DiffusionNet
from diffusion.normalizer import Normalizer
from diffusion.schedule import make_schedule, sampling_steps


class _Normalised(nn.Module):
    """The checkpoint's normalisers and the robot's joint ranges, as constants of the graph."""

    obs_mean: torch.Tensor
    obs_std: torch.Tensor
    action_low: torch.Tensor
    action_high: torch.Tensor
    joint_lower: torch.Tensor
    joint_upper: torch.Tensor

    def __init__(self, normalizer: Normalizer, horizon: int, robot: RobotConfig):
        super().__init__()
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        self.register_buffer("obs_mean", f32(normalizer.obs_mean))
        self.register_buffer("obs_std", f32(normalizer.obs_std))
        self.register_buffer("action_low", f32(normalizer.action_low))
        self.register_buffer("action_high", f32(normalizer.action_high))
        self.register_buffer("joint_lower", f32(robot.joint_lower))
        self.register_buffer("joint_upper", f32(robot.joint_upper))
        self.horizon = horizon

    def observation(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.obs_mean) / self.obs_std

    def joint_targets(self, action: torch.Tensor) -> torch.Tensor:
        """(N, 6H) normalised -> (N, H, 6) rad, clipped to the joint ranges."""
        action = (action + 1.0) * 0.5 * (self.action_high - self.action_low) + self.action_low
        action = action.reshape(action.shape[0], self.horizon, -1)
        return torch.minimum(torch.maximum(action, self.joint_lower), self.joint_upper)


class SamplerGraph(nn.Module):
    """(observation (N, 150), noise (S + 1, N, 6H)) -> joint targets (N, H, 6): DDPM with all T
    steps (``ddim_steps`` None) or DDIM with ``ddim_steps`` and ``eta``; ``deterministic`` adds no noise after x_T."""

    w_x: torch.Tensor
    w_z: torch.Tensor
    time_part: torch.Tensor

    def __init__(
        self,
        net: DiffusionNet,
        normalizer: Normalizer,
        robot: RobotConfig,
        ddim_steps: int | None = None,
        deterministic: bool = False,
        eta: float = 0.0,
    ):
        super().__init__()
        cfg = net.config
        a, z = cfg.chunk_dim, cfg.latent_dim
        first = net.denoiser[0]
        assert isinstance(first, nn.Linear)
        w1 = first.weight.detach()
        self.io = _Normalised(normalizer, cfg.horizon, robot)
        self.latent = net.latent
        self.register_buffer("w_x", w1[:, :a].T.contiguous())  # (6H, hidden)
        self.register_buffer("w_z", w1[:, a : a + z].T.contiguous())  # (latent, hidden)
        self.register_buffer("time_part", (net.time_table() @ w1[:, a + z :].T + first.bias).detach())  # (T, hidden)
        self.rest = net.denoiser[1:]
        self.loop = sampling_steps(make_schedule(cfg), ddim_steps, eta)
        self.clip = float(cfg.clip_sample or 0.0)
        self.deterministic = deterministic

    def forward(self, observation: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        c = self.latent(self.io.observation(observation)) @ self.w_z  # (N, hidden)
        x, loop = noise[0], self.loop
        for k, t in enumerate(loop.timesteps.tolist()):  # unrolled: constants per step
            eps = self.rest(x @ self.w_x + c + self.time_part[t])
            x0 = (x - float(loop.sqrt_one_minus[k]) * eps) / float(loop.sqrt_abar[k])
            if self.clip:
                x0 = x0.clamp(-self.clip, self.clip)
            x = float(loop.c0[k]) * x0 + float(loop.ct[k]) * x
            if not self.deterministic and loop.sigma[k] > 0:
                x = x + float(loop.sigma[k]) * noise[k + 1]
        return self.io.joint_targets(x)


class BCGraph(nn.Module):
    """observation (N, 150) -> joint targets (N, H, 6): the BC baseline."""

    def __init__(self, net: BCNet, normalizer: Normalizer, robot: RobotConfig):
        super().__init__()
        self.io = _Normalised(normalizer, net.config.horizon, robot)
        self.net = net

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.io.joint_targets(self.net(self.io.observation(observation)))


def noise_steps(sampler: str, steps: int, schedule_steps: int) -> int:
    """The number of noise draws per action: x_T and one per denoising step."""
    return (schedule_steps if sampler == "ddpm" else steps) + 1


def export_checkpoint(
    path: str | Path,
    out: str | Path,
    sampler: str = "ddpm",
    steps: int = 10,
    deterministic: bool = False,
    execute: int | None = None,
    eta: float = 0.0,
    robot: RobotConfig | None = None,
    zero_noise: bool = False,
) -> dict:
    """A diffusion or BC checkpoint -> an ONNX file at ``out``; returns the metadata written.
    ``zero_noise``: the policy of the controller option (a deterministic graph whose metadata says its
    noise input is all zeros)."""
    robot = robot or RobotConfig()
    kind, net, normalizer, _info, _ = checkpoint.load(path)
    cfg = net.config
    observation = torch.zeros(1, cfg.obs_dim)
    policy = {
        "kind": kind,
        "checkpoint": portable_path(path),
        "checkpoint_sha256": file_digest(path),
        "horizon": cfg.horizon,
        "execute": execute or cfg.execute,
    }
    if isinstance(net, BCNet):
        return export_module(BCGraph(net, normalizer, robot), (observation,), out, policy, robot)
    assert isinstance(net, DiffusionNet)
    draws = noise_steps(sampler, steps, cfg.steps)
    deterministic = deterministic or zero_noise
    graph = SamplerGraph(net, normalizer, robot, steps if sampler == "ddim" else None, deterministic, eta)
    policy |= {
        "sampler": sampler,
        "sampler_steps": cfg.steps if sampler == "ddpm" else steps,
        "deterministic": deterministic,
        "noise_shape": [draws, "robots", cfg.chunk_dim],
        "zero_noise": zero_noise,  # feed a noise of zeros: the same action for the same observation
    }
    if sampler == "ddim":
        policy["eta"] = eta
    return export_module(graph, (observation, torch.zeros(draws, 1, cfg.chunk_dim)), out, policy, robot)
