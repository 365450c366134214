"""An exported policy (an ONNX file of ``birodiff export``) as a controller, run by onnxruntime.

The file's contract is checked against this robot before it runs (joint order, default pose, rate,
observation layout: the fields a dataset merge requires). A diffusion export draws its noise as
the PyTorch policy does (one seeded torch generator, (S + 1, n, 6H) per sampling of n robots), so
``onnx:FILE`` with seed s walks the episodes of ``diffusion:CKPT`` with seed s; a chunked export
runs receding horizon with the same bookkeeping (diffusion/receding.py); one exported with
``zero_noise=1`` is fed zeros.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from biro_model.onnx_file import INPUT_NOISE, INPUT_OBSERVATION, check_contract, read_metadata
from diffusion.receding import RecedingHorizon


def session(path: str | Path, threads: int = 1):
    """An onnxruntime CPU session of ``threads`` intra-op threads (1: next to a joint loop)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


class ONNXController:
    def __init__(self, path: str | Path, seed: int = 0, threads: int = 1):
        self.path = Path(path)
        self.meta = read_metadata(self.path)
        check_contract(self.path, self.meta)
        self.policy = self.meta["policy"]
        self.name = f"onnx:{self.path}"
        self.session = session(self.path, threads)
        self.noise_shape = self.policy.get("noise_shape")  # [S + 1, "robots", 6H] or None
        self.zero_noise = bool(self.policy.get("zero_noise"))  # exported with zero_noise=1: feed zeros
        self.generator = torch.Generator().manual_seed(seed)
        self.chunks = RecedingHorizon(int(self.policy["horizon"]), int(self.policy["execute"]))

    def reset(self, ids: np.ndarray) -> None:
        self.chunks.reset(np.atleast_1d(ids))

    def act(self, observations: np.ndarray, info: dict | None = None) -> np.ndarray:
        """(N, 150) -> (N, 6) joint targets."""
        return self.chunks.act(observations, self._sample)

    def _sample(self, observations: np.ndarray, robots: np.ndarray) -> np.ndarray:
        """(n, 150) -> (n, H, 6) joint-target chunks."""
        feed = {INPUT_OBSERVATION: np.ascontiguousarray(observations, dtype=np.float32)}
        if self.noise_shape is not None:
            draws, _, width = self.noise_shape
            shape = (draws, len(observations), width)
            noise = (
                np.zeros(shape, np.float32) if self.zero_noise else torch.randn(shape, generator=self.generator).numpy()
            )
            feed[INPUT_NOISE] = noise
        return self.session.run(None, feed)[0].astype(np.float64)
