"""The paper's network (Table II): a latent MLP M of the observation and a denoiser MLP.

    z   = M(obs)                      (B, 150) -> (B, 48)     3 hidden layers of 48, GELU
    e_t = sinusoidal(t)               (B,) -> (B, 128)
    eps = D([x_t, z, e_t])            (B, 6H + 48 + 128) -> (B, 6H)   7 hidden layers of 256, GELU
Both networks are trained jointly (the paper's Algorithm 1). x_t is a chunk of the next H actions
(``DiffusionConfig.horizon``; H = 1, the paper's, is one action of 6 joint targets).
"""

from __future__ import annotations

import math
from typing import cast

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
    config: DiffusionConfig
    latent: nn.Sequential
    denoiser: nn.Sequential

    def __init__(self, config: DiffusionConfig):
        super().__init__()
        self.config = config
        self.latent = mlp(config.obs_dim, config.latent_hidden, config.latent_layers, config.latent_dim)
        inputs = config.chunk_dim + config.latent_dim + config.time_embedding
        self.denoiser = mlp(inputs, config.denoiser_hidden, config.denoiser_layers, config.chunk_dim)

    def forward(self, noisy_action: torch.Tensor, obs: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Predicted noise (B, 6H) from x_t (B, 6H), normalised obs (B, 150), steps t (B,)."""
        return self.denoise(noisy_action, self.latent(obs), t)

    def denoise(self, noisy_action: torch.Tensor, latent: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The denoiser on [x_t, z, e_t], its first layer computed by input block (the same sum):

            W [x; z; e_t] + b = W_x x + W_z z + (E W_e^T)[t] + b

        E (steps, 128) is the embedding of every step. For a training batch (B > steps) the time
        block costs one (steps, 128) x (128, 256) product instead of (B, 128) x (128, 256): 7% of the
        network's FLOPs; a small sampling batch gathers its rows of E first, the cheaper order there.
        """
        first = cast(nn.Linear, self.denoiser[0])
        a, z = self.config.chunk_dim, self.config.latent_dim
        weight = first.weight  # (hidden, a + z + time_embedding)
        w_time = weight[:, a + z :]
        # index_select: its backward (index_add) sums rows in a fixed order, so training stays bit-reproducible.
        if len(t) > self.config.steps:
            time = torch.index_select(self.time_table() @ w_time.T, 0, t)  # (steps, hidden) -> (B, hidden)
        else:
            time = torch.index_select(self.time_table(), 0, t) @ w_time.T  # (B, 128) -> (B, hidden)
        h = noisy_action @ weight[:, :a].T + latent @ weight[:, a : a + z].T + time + first.bias
        return self.denoiser[1:](h)

    def time_table(self) -> torch.Tensor:
        """(steps, time_embedding): the sinusoidal embedding of every diffusion step, cached."""
        table = getattr(self, "_time_table", None)
        if table is None:
            table = sinusoidal_embedding(torch.arange(self.config.steps), self.config.time_embedding)
            self._time_table = table
        return table


class BCNet(nn.Module):
    """The deterministic baseline: the same latent network + an MLP of the denoiser's size, MSE."""

    config: DiffusionConfig

    def __init__(self, config: DiffusionConfig):
        super().__init__()
        self.config = config
        self.latent = mlp(config.obs_dim, config.latent_hidden, config.latent_layers, config.latent_dim)
        self.head = mlp(config.latent_dim, config.denoiser_hidden, config.denoiser_layers, config.chunk_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.latent(obs))
