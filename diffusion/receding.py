"""Receding-horizon execution of action chunks, per robot: one piece of bookkeeping for every
chunked controller (the PyTorch policy and an exported ONNX one).

A robot with no action left samples a chunk of H actions, executes its first k over its next k
control steps, then samples again; robots due at the same step are sampled together; a reset drops
the rest of a robot's chunk. H = k = 1 samples every step (the paper's policy).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# (n, 150) observations of the robots due, their indices (n,) -> (n, H, 6) joint-target chunks
SampleChunks = Callable[[np.ndarray, np.ndarray], np.ndarray]


class RecedingHorizon:
    def __init__(self, horizon: int, execute: int):
        if not 1 <= execute <= horizon:
            raise ValueError(f"RecedingHorizon: expected 1 <= execute <= horizon, found {execute}, {horizon}")
        self.horizon, self.execute = horizon, execute
        self._plan: np.ndarray | None = None  # (N, H, 6) each robot's current chunk
        self._left = np.zeros(0, dtype=np.int64)  # (N,) actions of it still to execute

    @property
    def robots(self) -> int:
        """How many robots the chunks are kept for (0 before the first step)."""
        return len(self._left)

    def reset(self, ids: np.ndarray) -> None:
        if len(self._left):
            self._left[np.atleast_1d(ids)] = 0

    def act(self, observations: np.ndarray, sample: SampleChunks) -> np.ndarray:
        """(N, 150) -> (N, 6): each robot's next action of its chunk, sampling the robots due."""
        n = len(observations)
        if self.horizon == 1:
            return sample(observations, np.arange(n))[:, 0]
        if len(self._left) != n:  # a new batch of robots: every one samples now
            self._plan, self._left = None, np.zeros(n, dtype=np.int64)
        due = np.flatnonzero(self._left == 0)
        if len(due):
            chunks = sample(observations[due], due)
            if self._plan is None:
                self._plan = np.zeros((n, *chunks.shape[1:]))
            self._plan[due] = chunks
            self._left[due] = self.execute
        assert self._plan is not None
        step = self.execute - self._left  # (N,) the index of each robot's next action in its chunk
        self._left -= 1
        return self._plan[np.arange(n), step]
