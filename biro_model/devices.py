"""Which device a training runs on, and in which precision: one resolution for both trainers.

``auto`` picks CUDA when torch sees a GPU, else the CPU; ``cuda`` on a machine without one is a
user's mistake, refused before any work. Mixed precision (``bf16``): autocast to bfloat16, where it
pays: on GPUs, and on CPUs with AMX or AVX512-BF16 (oneDNN's bf16 kernels; elsewhere it is emulated
and slower, and refused). Checkpoints are read onto the CPU (``map_location``) whatever trained them.
"""

from __future__ import annotations

import platform
from pathlib import Path

from biro_model.errors import ConfigError

DEVICES = ("auto", "cpu", "cuda")
PRECISIONS = ("fp32", "bf16")


def resolve_device(name: str):
    """``auto`` | ``cpu`` | ``cuda`` (or ``cuda:N``) -> a torch.device."""
    import torch

    base = name.partition(":")[0]
    if base not in DEVICES:
        raise ConfigError(f"--device: expected one of {', '.join(DEVICES)}, found {name!r}")
    if base == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if base == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {name}: torch sees no CUDA GPU here (torch {torch.__version__}); use cpu or auto")
    return torch.device(name)


def _cpuinfo() -> str:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo's first ``model name``), else the platform's."""
    for line in _cpuinfo().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown model"


def cpu_has_bf16() -> bool:
    """Whether this CPU has native bfloat16 matrix instructions (Linux: AMX or AVX512-BF16 flags)."""
    flags = _cpuinfo()
    return any(flag in flags for flag in ("amx_bf16", "avx512_bf16"))


def check_precision(precision: str, device) -> None:
    if precision not in PRECISIONS:
        raise ConfigError(f"--precision: expected one of {', '.join(PRECISIONS)}, found {precision!r}")
    if precision == "bf16" and device.type == "cpu" and not cpu_has_bf16():
        raise ConfigError("--precision bf16: this CPU has neither AMX nor AVX512-BF16 (bf16 would be emulated, slower)")


def autocast(precision: str, device):
    """The autocast context of a forward pass: bfloat16 for ``bf16``, a no-op for ``fp32``."""
    import torch

    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")
