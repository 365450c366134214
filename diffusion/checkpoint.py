"""Checkpoints of the diffusion policy and the BC baseline: tensors and JSON strings only, so
``torch.load(weights_only=True)`` reads them without executing code."""

from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path

import torch

from biro_model.atomic import atomic_path
from biro_model.errors import ConfigError
from diffusion.config import DiffusionConfig
from diffusion.model import BCNet, DiffusionNet
from diffusion.normalizer import Normalizer


def save(
    path: Path,
    kind: str,
    config: DiffusionConfig,
    model: torch.nn.Module,
    normalizer: Normalizer,
    info: dict,
    ema: torch.nn.Module | None = None,
    optimizer=None,
) -> Path:
    payload = {
        "kind": kind,
        "config_json": json.dumps(asdict(config)),
        "model": model.state_dict(),
        "normalizer": normalizer.state_dict(),
        "info_json": json.dumps(info),
    }
    if ema is not None:
        payload["ema"] = ema.state_dict()
    if optimizer is not None:
        payload["optimizer"] = optimizer.state_dict()
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def config_of(payload: dict) -> DiffusionConfig:
    """The network config stored in a checkpoint payload."""
    names = {f.name for f in fields(DiffusionConfig)}
    return DiffusionConfig(**{k: v for k, v in json.loads(payload["config_json"]).items() if k in names})


def read_payload(path: str | Path):
    """A checkpoint file's contents, read with ``weights_only=True`` (no code executes); a missing
    or unreadable file is one clear error."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such checkpoint")
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as error:
        raise ConfigError(f"{path}: not a readable checkpoint ({error.__class__.__name__})") from error


def load(path: str | Path, use_ema: bool = True) -> tuple[str, DiffusionNet | BCNet, Normalizer, dict, dict]:
    """-> (kind, model in eval mode, normalizer, info, raw payload)."""
    payload = read_payload(path)
    if not isinstance(payload, dict) or payload.get("kind") not in ("diffusion", "bc"):
        raise ConfigError(f"{path}: not a diffusion or BC checkpoint")
    config = config_of(payload)
    kind = payload["kind"]
    model = DiffusionNet(config) if kind == "diffusion" else BCNet(config)
    state = payload["ema"] if use_ema and "ema" in payload else payload["model"]
    model.load_state_dict(state)
    model.eval()
    return kind, model, Normalizer.from_state_dict(payload["normalizer"]), json.loads(payload["info_json"]), payload
