"""Reference samplers in PyTorch, batched over robots: DDPM ancestral sampling with the true
posterior, DDIM with any number of steps, and a deterministic option.

Noise can be passed in (``noise``: (T + 1, B, 6H) for DDPM, (k + 1, B, 6H) for DDIM: the initial
x_T first, then one draw per step) so other implementations can be compared on the same draws.
H is the chunk's horizon (1: one action).
"""

from __future__ import annotations

import numpy as np
import torch

from diffusion.model import DiffusionNet
from diffusion.schedule import Schedule, ddim_timesteps


def _predict_x0(x, eps, abar, clip):
    x0 = (x - np.sqrt(1.0 - abar) * eps) / np.sqrt(abar)
    return x0.clamp(-clip, clip) if clip else x0


@torch.no_grad()
def ddpm_sample(
    net: DiffusionNet,
    schedule: Schedule,
    obs: torch.Tensor,
    noise: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
    deterministic: bool = False,
) -> torch.Tensor:
    """(B, 150) normalised obs -> (B, 6H) normalised action chunks. deterministic: no noise after x_T."""
    steps, batch, dim = schedule.steps, obs.shape[0], net.config.chunk_dim
    if noise is None:
        noise = torch.randn((steps + 1, batch, dim), generator=generator)
    latent = net.latent(obs)
    x = noise[0]
    clip = net.config.clip_sample
    for k, t in enumerate(range(steps - 1, -1, -1)):
        eps = net.denoise(x, latent, torch.full((batch,), t, dtype=torch.long))
        x0 = _predict_x0(x, eps, schedule.alpha_bar[t], clip)
        mean = float(schedule.posterior_c0[t]) * x0 + float(schedule.posterior_ct[t]) * x
        x = mean if (t == 0 or deterministic) else mean + float(np.sqrt(schedule.posterior_var[t])) * noise[k + 1]
    return x


@torch.no_grad()
def ddim_sample(
    net: DiffusionNet,
    schedule: Schedule,
    obs: torch.Tensor,
    steps: int = 10,
    eta: float = 0.0,
    noise: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
    deterministic: bool = False,
) -> torch.Tensor:
    """DDIM (Song et al. 2021); eta = 0 is deterministic given x_T, eta = 1 is ancestral sampling on
    the strided steps. deterministic: no noise after x_T whatever eta."""
    timesteps = ddim_timesteps(schedule.steps, steps)
    batch, dim = obs.shape[0], net.config.chunk_dim
    if noise is None:
        noise = torch.randn((len(timesteps) + 1, batch, dim), generator=generator)
    latent = net.latent(obs)
    x = noise[0]
    clip = net.config.clip_sample
    for k, t in enumerate(timesteps):
        abar = schedule.alpha_bar[t]
        abar_prev = schedule.alpha_bar[timesteps[k + 1]] if k + 1 < len(timesteps) else 1.0
        eps = net.denoise(x, latent, torch.full((batch,), int(t), dtype=torch.long))
        x0 = _predict_x0(x, eps, abar, clip)
        eps = (x - np.sqrt(abar) * x0) / np.sqrt(1.0 - abar)  # consistent with the clamped x0
        sigma = eta * np.sqrt((1 - abar_prev) / (1 - abar) * (1 - abar / abar_prev))
        x = np.sqrt(abar_prev) * x0 + np.sqrt(max(1 - abar_prev - sigma**2, 0.0)) * eps
        if sigma > 0 and not deterministic:
            x = x + sigma * noise[k + 1]
    return x
