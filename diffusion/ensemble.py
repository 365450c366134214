"""Temporal ensembling of overlapping action chunks (ACT, Zhao et al. 2023): every robot samples a
chunk of H actions at every control step, and executes the weighted mean of what the chunks of the
last H steps predicted for this step,

    a_t = sum_j w_j c_{t-j}[j] / sum_j w_j,   w_j = exp(m j),   j = 0 .. H-1 (the chunk's age),

over the chunks this robot sampled since its episode began (a reset forgets the older ones). m = 0
is the plain mean; m > 0 weighs older chunks more (ACT's exp(-m i) with i counted from the oldest),
which smooths; m < 0 follows the newest. Same interface as RecedingHorizon.
"""

from __future__ import annotations

import numpy as np

from diffusion.receding import SampleChunks


class TemporalEnsemble:
    def __init__(self, horizon: int, weight: float = 0.0):
        self.horizon, self.weight = horizon, weight
        self._chunks = np.zeros((0, horizon, horizon, 0))  # (N, age, H, 6): the chunk sampled age steps ago
        self._valid = np.zeros((0, horizon), dtype=bool)  # (N, age): sampled in this episode

    @property
    def robots(self) -> int:
        return len(self._valid)

    def reset(self, ids: np.ndarray) -> None:
        if len(self._valid):
            self._valid[np.atleast_1d(ids)] = False

    def act(self, observations: np.ndarray, sample: SampleChunks) -> np.ndarray:
        """(N, 150) -> (N, 6): every robot samples; the ensemble of its chunks' predictions for now."""
        n = len(observations)
        chunks = sample(observations, np.arange(n))  # (N, H, 6)
        if len(self._valid) != n or self._chunks.shape[3] != chunks.shape[2]:
            self._chunks = np.zeros((n, self.horizon, self.horizon, chunks.shape[2]))
            self._valid = np.zeros((n, self.horizon), dtype=bool)
        self._chunks = np.roll(self._chunks, 1, axis=1)  # every chunk one step older
        self._valid = np.roll(self._valid, 1, axis=1)
        self._chunks[:, 0], self._valid[:, 0] = chunks, True
        ages = np.arange(self.horizon)
        predictions = self._chunks[:, ages, ages]  # (N, age, 6): chunk of that age, its action for now
        w = np.exp(self.weight * ages)[None, :] * self._valid  # (N, age)
        return np.einsum("na,nad->nd", w, predictions) / w.sum(axis=1, keepdims=True)
