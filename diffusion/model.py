"""The paper's network (Table II): a latent MLP M of the observation and a denoiser MLP.

    z   = M(obs)                      (B, 150) -> (B, 48)     3 hidden layers of 48, GELU
    e_t = sinusoidal(t)               (B,) -> (B, 128)
    eps = D([x_t, z, e_t])            (B, 6 + 48 + 128) -> (B, 6)   7 hidden layers of 256, GELU
Both networks are trained jointly (the paper's Algorithm 1).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from diffusion.config import DiffusionConfig


def mlp(inputs: int, hidden: int, layers: int, outputs: int) -> nn.Sequential:
    modules: list[nn.Module] = []
    width = inputs
    for _ in range(layers):
        modules += [nn.Linear(width, hidden), nn.GELU()]
        width = hidden
    modules.append(nn.Linear(width, outputs))
    return nn.Sequential(*modules)


def sinusoidal_embedding(t: torch.Tensor, size: int) -> torch.Tensor:
    """(B,) integer steps -> (B, size): [sin(t w_k), cos(t w_k)], w_k = 10000^(-k / (size/2 - 1))."""
    half = size // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / max(half - 1, 1))
    angles = t.float()[:, None] * freqs[None, :]
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=1)


class DiffusionNet(nn.Module):
    def __init__(self, config: DiffusionConfig):
        super().__init__()
        self.config = config
        self.latent = mlp(config.obs_dim, config.latent_hidden, config.latent_layers, config.latent_dim)
        inputs = config.action_dim + config.latent_dim + config.time_embedding
        self.denoiser = mlp(inputs, config.denoiser_hidden, config.denoiser_layers, config.action_dim)

    def forward(self, noisy_action: torch.Tensor, obs: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Predicted noise (B, 6) from x_t (B, 6), normalised obs (B, 150), steps t (B,)."""
        return self.denoise(noisy_action, self.latent(obs), t)

    def denoise(self, noisy_action: torch.Tensor, latent: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        embedding = sinusoidal_embedding(t, self.config.time_embedding)
        return self.denoiser(torch.cat([noisy_action, latent, embedding], dim=1))


class BCNet(nn.Module):
    """The deterministic baseline: the same latent network + an MLP of the denoiser's size, MSE."""

    def __init__(self, config: DiffusionConfig):
        super().__init__()
        self.config = config
        self.latent = mlp(config.obs_dim, config.latent_hidden, config.latent_layers, config.latent_dim)
        self.head = mlp(config.latent_dim, config.denoiser_hidden, config.denoiser_layers, config.action_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.latent(obs))
