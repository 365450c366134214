"""The diffusion policy (and the BC baseline) as a controller: observations in, joint targets out.

A policy of action chunks (``DiffusionConfig.horizon`` > 1) runs receding horizon: each robot
executes ``execute`` actions of its chunk, then samples a new one (the trained value, or another
given at run time: 1 resamples every control step), or, with ``ensemble``, samples every step and
executes the temporal ensemble of its overlapping chunks (diffusion/ensemble.py).

Sampling uses the compiled fast path for one robot (the real-time case) and for batches of up to
FAST_MAX_BATCH robots (their hidden layers share each weight load); the batched PyTorch samplers
beyond. Noise comes from a seeded generator.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from biro_model.errors import ConfigError
from diffusion import checkpoint
from diffusion.ensemble import TemporalEnsemble
from diffusion.fast_sampler import FastSampler
from diffusion.model import DiffusionNet
from diffusion.receding import RecedingHorizon
from diffusion.samplers import ddim_sample, ddpm_sample
from diffusion.schedule import make_schedule

# Measured per robot, 60-step DDPM: fast path on one core 0.42 / 0.40 / 0.47 / 0.39 ms at 16 / 32 /
# 64 / 128 robots, eager PyTorch on two threads 1.73 / 1.07 / 0.68 / 0.51 ms (0.33 ms at 256).
FAST_MAX_BATCH = 128


class DiffusionController:
    def __init__(
        self,
        path: str,
        sampler: str = "ddpm",
        steps: int = 10,
        eta: float = 0.0,
        deterministic: bool = False,
        seed: int = 0,
        joint_lower=None,
        joint_upper=None,
        fast: bool = True,
        fixed_noise: bool = False,
        zero_noise: bool = False,
        execute: int | None = None,
        ensemble: float | None = None,
    ):
        self.kind, self.net, self.normalizer, self.info, _ = checkpoint.load(path)
        if execute is not None:
            # Execute another number of the chunk's actions than trained (1: resample every step).
            horizon = self.net.config.horizon
            if not 1 <= execute <= horizon:
                raise ConfigError(f"{path}: execute {execute}: expected 1..{horizon} (the checkpoint's horizon)")
            self.net.config = dataclasses.replace(self.net.config, execute=execute)
        self.name = f"{self.kind}:{path}"
        self.sampler, self.steps, self.eta, self.deterministic = sampler, steps, eta, deterministic
        self.schedule = make_schedule(self.net.config) if self.kind == "diffusion" else None
        self.generator = torch.Generator().manual_seed(seed)
        self.lower, self.upper = joint_lower, joint_upper
        self.fixed_noise = fixed_noise  # one noise draw per robot and episode: a consistent mode choice
        # Every noise of the sampler zero (x_T = 0, nothing added after it): the same action for the
        # same observation, a deterministic policy as the teacher and the BC baseline are.
        self.zero_noise = zero_noise
        self._noise: torch.Tensor | None = None
        self.chunks: RecedingHorizon | TemporalEnsemble = (
            RecedingHorizon(self.net.config.horizon, self.net.config.execute)
            if ensemble is None
            else TemporalEnsemble(self.net.config.horizon, ensemble)  # a sample every step
        )
        self.fast: FastSampler | None = None
        if fast and isinstance(self.net, DiffusionNet) and self.schedule is not None:
            self.fast = FastSampler(self.net, self.schedule, ddim_steps=steps if sampler == "ddim" else None, eta=eta)

    def reset(self, ids: np.ndarray) -> None:
        """The observation carries the history; a chunked policy drops the rest of these robots'
        chunks, and a fixed-noise policy redraws their noise."""
        ids = np.atleast_1d(ids)
        self.chunks.reset(ids)
        if self._noise is not None:
            self._noise[:, ids] = torch.randn(
                (self._noise.shape[0], len(ids), self._noise.shape[2]), generator=self.generator
            )

    def act(self, observations: np.ndarray, info: dict | None = None) -> np.ndarray:
        """(N, 150) -> (N, 6) joint targets. With action chunks (``horizon`` H, ``execute`` k), a
        robot samples a chunk of H actions, executes its first k over k calls, then samples again;
        the robots due for a new chunk are sampled together."""
        return self.chunks.act(observations, self._sample)

    def _sample(self, observations: np.ndarray, robots: np.ndarray) -> np.ndarray:
        """(n, 150) observations of these robots -> (n, H, 6) joint-target chunks."""
        cfg = self.net.config
        obs = self.normalizer.obs(torch.as_tensor(observations, dtype=torch.float32))
        if not isinstance(self.net, DiffusionNet) or self.schedule is None:  # the BC baseline
            with torch.no_grad():
                action = self.net(obs)
        else:
            n_noise = (self.schedule.steps if self.sampler == "ddpm" else self.steps) + 1
            if self.zero_noise:
                noise = torch.zeros((n_noise, len(obs), cfg.chunk_dim))
            elif self.fixed_noise:
                total = len(obs) if cfg.horizon == 1 else self.chunks.robots
                if self._noise is None or self._noise.shape[1] != total:
                    self._noise = torch.randn((n_noise, total, cfg.chunk_dim), generator=self.generator)
                noise = self._noise if len(robots) == total else self._noise[:, robots]
            else:
                noise = torch.randn((n_noise, len(obs), cfg.chunk_dim), generator=self.generator)
            if self.fast is not None and len(obs) == 1:
                action = torch.as_tensor(self.fast.sample(obs[0].numpy(), noise[:, 0].numpy(), self.deterministic))[
                    None
                ]
            elif self.fast is not None and len(obs) <= FAST_MAX_BATCH:
                action = torch.as_tensor(self.fast.sample_batch(obs.numpy(), noise.numpy(), self.deterministic))
            elif self.sampler == "ddpm":
                action = ddpm_sample(self.net, self.schedule, obs, noise=noise, deterministic=self.deterministic)
            else:
                action = ddim_sample(
                    self.net,
                    self.schedule,
                    obs,
                    steps=self.steps,
                    eta=self.eta,
                    noise=noise,
                    deterministic=self.deterministic,
                )
        targets = self.normalizer.unaction(action.double()).numpy().reshape(len(obs), cfg.horizon, cfg.action_dim)
        if self.lower is not None:
            targets = np.clip(targets, self.lower, self.upper)
        return targets
