"""Normalisation fitted on the training split and saved in the checkpoint.

Observations: per-entry mean/std (std floored). Actions: min-max to [-1, 1] per joint, so the
sampler's x0 clamp at +-1 is the data's own range (diffusion_policy / LeRobot convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

STD_FLOOR = 1e-3
RANGE_FLOOR = 1e-4


@dataclass
class Normalizer:
    obs_mean: np.ndarray  # (150,)
    obs_std: np.ndarray
    action_low: np.ndarray  # (6H,): per joint and step of the chunk
    action_high: np.ndarray

    @staticmethod
    def fit(obs: np.ndarray, actions: np.ndarray) -> Normalizer:
        low, high = actions.min(axis=0), actions.max(axis=0)
        pad = np.maximum(high - low, RANGE_FLOOR) * 0.02  # 2% margin so the data's extremes are reachable
        return Normalizer(obs.mean(axis=0), np.maximum(obs.std(axis=0), STD_FLOOR), low - pad, high + pad)

    def obs(self, obs):
        return (obs - self._t(self.obs_mean, obs)) / self._t(self.obs_std, obs)

    def action(self, action):
        low, high = self._t(self.action_low, action), self._t(self.action_high, action)
        return 2.0 * (action - low) / (high - low) - 1.0

    def unaction(self, normalised):
        low, high = self._t(self.action_low, normalised), self._t(self.action_high, normalised)
        return (normalised + 1.0) * 0.5 * (high - low) + low

    @staticmethod
    def _t(array: np.ndarray, like):
        if isinstance(like, torch.Tensor):
            return torch.as_tensor(array, dtype=like.dtype, device=like.device)
        return array.astype(like.dtype) if hasattr(like, "dtype") else array

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {
            k: torch.as_tensor(getattr(self, k), dtype=torch.float64)
            for k in ("obs_mean", "obs_std", "action_low", "action_high")
        }

    @staticmethod
    def from_state_dict(state: dict) -> Normalizer:
        return Normalizer(*(state[k].numpy() for k in ("obs_mean", "obs_std", "action_low", "action_high")))
