"""The DDPM noise schedule and the true posterior q(x_{t-1} | x_t, x_0) (Ho et al. 2020).

Indices t = 0 .. T-1 (t = 0 is the least noisy step).
    x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps
    posterior mean  = c0_t x_0 + ct_t x_t,  c0_t = beta_t sqrt(abar_{t-1}) / (1 - abar_t),
                                            ct_t = (1 - abar_{t-1}) sqrt(alpha_t) / (1 - abar_t)
    posterior var   = beta_t (1 - abar_{t-1}) / (1 - abar_t)   (abar_{-1} = 1)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from diffusion.config import DiffusionConfig


@dataclass(frozen=True)
class Schedule:
    betas: np.ndarray  # (T,) float64
    alphas: np.ndarray
    alpha_bar: np.ndarray
    alpha_bar_prev: np.ndarray
    posterior_c0: np.ndarray
    posterior_ct: np.ndarray
    posterior_var: np.ndarray

    @property
    def steps(self) -> int:
        return len(self.betas)


def make_schedule(config: DiffusionConfig) -> Schedule:
    scale = config.beta_scale_to / config.steps if config.beta_scale_to else 1.0
    betas = np.linspace(config.beta_start * scale, config.beta_end * scale, config.steps, dtype=np.float64)
    if betas.max() >= 1:
        raise ValueError(f"beta schedule reaches {betas.max():.3f} >= 1: use fewer scaled steps")
    alphas = 1.0 - betas
    alpha_bar = np.cumprod(alphas)
    alpha_bar_prev = np.concatenate([[1.0], alpha_bar[:-1]])
    return Schedule(
        betas=betas,
        alphas=alphas,
        alpha_bar=alpha_bar,
        alpha_bar_prev=alpha_bar_prev,
        posterior_c0=betas * np.sqrt(alpha_bar_prev) / (1.0 - alpha_bar),
        posterior_ct=(1.0 - alpha_bar_prev) * np.sqrt(alphas) / (1.0 - alpha_bar),
        posterior_var=betas * (1.0 - alpha_bar_prev) / (1.0 - alpha_bar),
    )
