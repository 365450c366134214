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


def ddim_timesteps(total: int, steps: int) -> np.ndarray:
    """Descending timesteps (k,) from T-1 to 0, evenly spread."""
    return np.unique(np.round(np.linspace(0, total - 1, steps)).astype(int))[::-1].copy()


@dataclass(frozen=True)
class SamplingSteps:
    """One sampler's loop as per-step coefficients, k = 0 .. K-1 in the order they run:

        x0 = clamp((x - sqrt_one_minus[k] eps) / sqrt_abar[k]);   x = c0[k] x0 + ct[k] x + sigma[k] n_k

    DDPM ancestral (all T steps, the true posterior) and DDIM (``ddim_steps`` of them, any eta)
    are all of this form. The compiled fast path and the exported ONNX graph run this table.
    """

    timesteps: np.ndarray  # (K,) int64, descending
    sqrt_abar: np.ndarray  # (K,) float64
    sqrt_one_minus: np.ndarray
    c0: np.ndarray
    ct: np.ndarray
    sigma: np.ndarray  # 0 where no noise is added (t = 0, and every step of DDIM with eta 0)


def sampling_steps(schedule: Schedule, ddim_steps: int | None = None, eta: float = 0.0) -> SamplingSteps:
    """The loop of DDPM (``ddim_steps`` None) or of DDIM with ``ddim_steps`` steps and ``eta``
    (0: deterministic given x_T; 1: ancestral sampling on the strided steps, DDPM respaced)."""
    if ddim_steps is None:  # DDPM ancestral with the true posterior
        t = np.arange(schedule.steps - 1, -1, -1)
        return SamplingSteps(
            t.astype(np.int64),
            np.sqrt(schedule.alpha_bar[t]),
            np.sqrt(1 - schedule.alpha_bar[t]),
            schedule.posterior_c0[t],
            schedule.posterior_ct[t],
            np.where(t > 0, np.sqrt(schedule.posterior_var[t]), 0.0),
        )
    # DDIM (Song et al. 2021, eq. 12), abar' the next step's (1 after the last):
    #   sigma = eta sqrt((1 - abar') / (1 - abar) (1 - abar / abar'))
    #   x_prev = sqrt(abar') x0 + sqrt(1 - abar' - sigma^2) (x - sqrt(abar) x0) / sqrt(1 - abar) + sigma n
    t = ddim_timesteps(schedule.steps, ddim_steps)
    abar = schedule.alpha_bar[t]
    prev = np.concatenate([abar[1:], [1.0]])
    sigma = eta * np.sqrt((1 - prev) / (1 - abar) * (1 - abar / prev))
    ratio = np.sqrt(np.maximum(1 - prev - sigma**2, 0.0)) / np.sqrt(1 - abar)
    c0 = np.sqrt(prev) - ratio * np.sqrt(abar)
    return SamplingSteps(t.astype(np.int64), np.sqrt(abar), np.sqrt(1 - abar), c0, ratio, sigma)
