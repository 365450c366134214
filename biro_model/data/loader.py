"""The training loader: (observation (150), action (6 x horizon)) pairs from a demo dataset.

- Observations are 5-step histories built inside episodes only (padded at an episode's start by
  repeating its first state, never crossing into the previous episode): the contract's rule.
- Actions are chunks of the next ``horizon`` actions (1: the step's own action), built inside
  episodes the same way (padded at an episode's end by repeating its last action).
- Train/validation split by whole episodes (``val_fraction``, seeded); the split is recorded.
- Datasets whose states and actions fit ``memory_budget`` are loaded once (float32, 144 bytes per
  step); larger ones are streamed in shuffled blocks of whole episodes straight from the file.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from biro_model.contract import ACTION_DIM, HISTORY, STATE_DIM, ControlRate
from biro_model.data.io import STEP_FIELDS, DatasetError, DatasetReader
from biro_model.data.merge import episode_problems, finite_steps
from biro_model.data.validate import validate

BYTES_PER_STEP = (STATE_DIM + ACTION_DIM) * 4


class DemoLoader:
    def __init__(
        self,
        path: str | Path,
        split: str = "train",
        val_fraction: float = 0.2,
        seed: int = 0,
        memory_budget: float = 4e9,
        horizon: int = 1,
    ):
        if split not in ("train", "val", "all"):
            raise DatasetError(f"DemoLoader split: expected train, val or all, found {split!r}")
        if horizon < 1:
            raise DatasetError(f"DemoLoader horizon: expected >= 1, found {horizon}")
        self.horizon = horizon
        self.reader = DatasetReader(path)
        self.metadata = self.reader.metadata
        # One validation for every consumer: metadata against this code (at the contract's control
        # rate, the rate every controller runs at), the episode table strictly, and (data in memory)
        # every value: a bad file is refused before any epoch; merge drops bad episodes instead.
        validate(self.reader, strict=True, control_hz=ControlRate().control_hz)
        episodes = [ep for ep in self.reader.episodes() if ep.length > 0]
        if not episodes:
            raise DatasetError(f"{path}: dataset has no episodes")
        order = np.random.default_rng(seed).permutation(len(episodes))
        n_val = round(val_fraction * len(episodes)) if len(episodes) > 1 else 0
        val = set(order[:n_val].tolist())
        chosen = {
            "train": [i for i in range(len(episodes)) if i not in val],
            "val": sorted(val),
            "all": list(range(len(episodes))),
        }[split]
        self.split_record = {
            "seed": seed,
            "val_fraction": val_fraction,
            "val_episodes": sorted(episodes[i].index for i in val),
        }
        self.episodes = [episodes[i] for i in chosen]
        self.num_samples = int(sum(ep.length for ep in self.episodes))
        self.streaming = self.reader.total_steps * BYTES_PER_STEP > memory_budget
        self.block_steps = max(int(memory_budget / BYTES_PER_STEP / 4), 1)
        if not self.streaming:
            # Every field's values are checked, one field at a time: only states, actions and time
            # are held (peak memory near the two arrays the loader keeps).
            data = {name: self.reader.read(name) for name in ("states", "actions", "time")}
            finite = finite_steps(data)
            for name in STEP_FIELDS:
                if name not in data:
                    finite &= finite_steps({name: self.reader.read(name)})
            problems = episode_problems(self.reader, self.episodes, data, finite)
            if problems:
                index = min(problems)
                raise DatasetError(
                    f"{path}: episode {index}: {problems[index]} ({len(problems)} bad episodes; "
                    "`birodiff merge` drops them into a clean file)"
                )
            self.states = data["states"].astype(np.float32, copy=False)
            self.actions = data["actions"].astype(np.float32, copy=False)
            del data, finite

    def __len__(self) -> int:
        return self.num_samples

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """All (observations (N, 150), actions (N, 6H)) of the split, in episode order (small data)."""
        return next(self.batches(self.num_samples, shuffle=False))

    def batches(self, batch_size: int, shuffle: bool = True, seed: int = 0) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        rng = np.random.default_rng(seed)
        future = np.arange(self.horizon)[None, :]
        for states, actions, steps, ep_start, ep_last in self._blocks(rng if shuffle else None):
            if shuffle:
                rng.shuffle(steps)
            for k in range(0, len(steps), batch_size):
                t = steps[k : k + batch_size]
                # history index (B, HISTORY): t-4 .. t, clamped at the episode's first step
                idx = np.maximum(t[:, None] + np.arange(-HISTORY + 1, 1)[None, :], ep_start[t][:, None])
                # chunk index (B, horizon): t .. t+H-1, clamped at the episode's last step
                ahead = np.minimum(t[:, None] + future, ep_last[t][:, None])
                yield states[idx].reshape(len(t), -1), actions[ahead].reshape(len(t), -1)

    def _blocks(self, rng: np.random.Generator | None):
        """(states, actions, sample steps, episode start and last step per step) for groups of whole episodes.
        In memory: one group, indices into the loaded arrays (no copy). Streaming: blocks read
        from the file."""
        episodes = list(self.episodes)
        if rng is not None:
            episodes = [episodes[i] for i in rng.permutation(len(episodes))]
        if not self.streaming:
            ep_start = np.zeros(self.reader.total_steps, dtype=np.int64)
            ep_last = np.zeros(self.reader.total_steps, dtype=np.int64)
            for ep in episodes:
                ep_start[ep.start : ep.start + ep.length] = ep.start
                ep_last[ep.start : ep.start + ep.length] = ep.start + ep.length - 1
            steps = np.concatenate([np.arange(ep.start, ep.start + ep.length) for ep in episodes])
            yield self.states, self.actions, steps, ep_start, ep_last
            return
        limit = self.num_samples if not self.streaming else self.block_steps
        group: list = []
        size = 0
        for ep in episodes:
            if group and size + ep.length > limit:
                yield self._load(group)
                group, size = [], 0
            group.append(ep)
            size += ep.length
        if group:
            yield self._load(group)

    def _load(self, group) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        states = np.concatenate([self.reader.read("states", ep.start, ep.start + ep.length) for ep in group])
        actions = np.concatenate([self.reader.read("actions", ep.start, ep.start + ep.length) for ep in group])
        starts = np.concatenate([[0], np.cumsum([ep.length for ep in group])[:-1]])
        lengths = [ep.length for ep in group]
        ep_start = np.repeat(starts, lengths)
        ep_last = ep_start + np.repeat(lengths, lengths) - 1
        return states.astype(np.float32), actions.astype(np.float32), np.arange(len(states)), ep_start, ep_last

    def close(self) -> None:
        self.reader.close()
