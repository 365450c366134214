"""``birodiff ship``: turn a training run into a shipped checkpoint folder under ``checkpoints/``.

A shipped diffusion/BC folder holds ``policy.pt`` (the run's best checkpoint reduced to the
weights used at run time: the EMA weights where the run kept them, the normaliser, the config;
no optimiser state), ``curve.csv``/``curve.png`` and ``manifest.json``: what data, which command,
seed, epochs, wall clock, final losses, the code revision and, once measured, the closed-loop
evaluation (``--evaluation results.json`` copies that controller's cells in).

Every file is written to a temporary name and renamed, so a failed ship leaves the previous
folder as it was.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
from pathlib import Path

import torch

from biro_model.atomic import atomic_path, write_json
from biro_model.devices import cpu_model
from biro_model.errors import ConfigError
from biro_model.provenance import code_revision
from biro_model.shipped import portable_path, portable_record
from diffusion import checkpoint
from eval.startup import StartupCheckConfig, describe, startup_check

DEFAULT_STARTUP_CHECK = StartupCheckConfig()


def _copy_curve(run_dir: Path, out: Path) -> None:
    for name in ("curve.csv", "curve.png"):
        if (run_dir / name).exists():
            with atomic_path(out / name) as tmp:
                shutil.copyfile(run_dir / name, tmp)


def machine() -> str:
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return f"{os.cpu_count()}-core {platform.machine()} CPU ({cpu_model()}), {gpu}"


def evaluation_cells(results_path: str | Path, controller: str) -> dict:
    """The cells of ``controller`` in an ``eval`` results.json, with its protocol."""
    path = Path(results_path)
    if not path.exists():
        raise ConfigError(f"{path}: no such evaluation results file")
    results = json.loads(path.read_text())
    cells = [c for c in results.get("cells", []) if c.get("controller") == controller]
    if not cells:
        found = sorted({c.get("controller") for c in results.get("cells", [])})
        raise ConfigError(f"{path}: no cells of controller {controller!r} (found {found})")
    sweeps = [s for s in results.get("sweeps", []) if s.get("controller") == controller]
    return {"results": str(path), "config": results.get("config"), "cells": cells, "sweeps": sweeps}


def weights_digest(model: torch.nn.Module) -> str:
    """sha256 (first 16 hex digits) of the run-time weights: names, shapes and bytes, in order."""
    sha = hashlib.sha256()
    for name, tensor in model.state_dict().items():
        sha.update(f"{name}:{tuple(tensor.shape)}".encode())
        sha.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return sha.hexdigest()[:16]


def ship_run(
    run: str | Path,
    out: str | Path,
    command: str,
    evaluation: str | Path | None = None,
    controller: str | None = None,
    startup: StartupCheckConfig | None = DEFAULT_STARTUP_CHECK,
) -> Path:
    """Ship ``run`` (a training folder with best.pt, or a .pt file) to the folder ``out``.

    ``startup``: the start-up check (eval/startup.py) run on the policy first; a policy with more
    falls than it allows is refused before anything is written. None skips it."""
    run = Path(run)
    best = run if run.suffix == ".pt" else run / "best.pt"
    kind, model, normalizer, info, payload = checkpoint.load(best, use_ema=True)
    startup_result = None
    if startup is not None:
        from eval.controllers import parse_controller

        startup_result = startup_check(parse_controller(f"{kind}:{best}")[1], startup)
        if not startup_result["passed"]:
            raise ConfigError(
                f"{best}: not shipped: {describe(startup_result)}; expected at most {startup.max_falls} falls "
                "per speed (retrain with another --seed, or ship with --startup-max-falls N to accept it)"
            )
    shipping_revision = code_revision()  # before this ship rewrites tracked files
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    info = portable_record(info)  # the shipped record names no machine's paths
    checkpoint.save(out / "policy.pt", kind, model.config, model, normalizer, info)
    _copy_curve(best.parent, out)
    curve = info.get("curve", [])
    manifest = {
        "artefact": portable_path(out / "policy.pt"),
        "kind": kind,
        "weights": f"the EMA weights of {best.name}" if "ema" in payload else f"the weights of {best.name}",
        "command": command,
        "data": portable_path(info["data"]) if info.get("data") else None,
        "data_digest": info.get("data_digest"),  # the file's (its metadata records the code revision)
        "data_arrays_digest": info.get("data_arrays_digest"),  # the arrays' only: equal data, equal digest
        "data_source": info.get("source"),
        "train_samples": info.get("train_samples"),
        "val_samples": info.get("val_samples"),
        "split": info.get("split"),
        "seed": info.get("train_config", {}).get("seed"),
        "epochs": len(curve),
        "best_epoch": info.get("epoch"),
        "train_config": info.get("train_config"),
        "noise_teacher": info.get("noise_teacher"),  # the teacher that labelled noisy observations, if one did
        "wall_clock_s": curve[-1]["wall_s"] if curve else None,
        "machine": machine(),
        "final_train_mse": info.get("final_train_mse"),
        "final_val_mse": info.get("final_val_mse"),
        "best_val_mse": info.get("best_val"),
        "code_revision": info.get("code", shipping_revision),  # the training's, where the run recorded it
        "weights_digest": weights_digest(model),
        "startup_check": startup_result,
        "evaluation": None,
    }
    if (out / "manifest.json").exists() and evaluation is None:
        old = json.loads((out / "manifest.json").read_text())
        if old.get("weights_digest") == manifest["weights_digest"]:
            manifest["evaluation"] = old.get("evaluation")  # the same weights keep their measurement
    if evaluation is not None:
        manifest["evaluation"] = evaluation_cells(evaluation, controller or kind)
    write_json(out / "manifest.json", manifest)
    return out


def add_evaluation(folder: str | Path, evaluation: str | Path, controller: str) -> Path:
    """Copy ``controller``'s cells of an evaluation into ``folder``/manifest.json (any shipped kind)."""
    path = Path(folder) / "manifest.json"
    if not path.exists():
        raise ConfigError(f"{path}: no manifest to add the evaluation to")
    manifest = json.loads(path.read_text())
    manifest["evaluation"] = evaluation_cells(evaluation, controller)
    write_json(path, manifest)
    return path


def ship_rl(run_checkpoint: str | Path, out: str | Path, command: str) -> Path:
    """Ship an rl-train checkpoint (full state: resumable) with a manifest."""
    src = Path(run_checkpoint)
    if not src.exists():
        raise ConfigError(f"{src}: no such RL checkpoint")
    state = torch.load(src, weights_only=True)
    # The full state (actor, critic, optimiser: resumable), its recorded config with every absolute
    # path made portable (rl-train records its --out as given), so the shipped file names no machine.
    config = portable_record(json.loads(state["config_json"]))
    state["config_json"] = json.dumps(config)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "policy.pt") as tmp:
        torch.save(state, tmp)
    _copy_curve(src.parent, out)
    manifest = {
        "artefact": portable_path(out / "policy.pt"),
        "kind": "rl",
        "what": "RL teacher: PPO (rsl-rl-lib) actor MLP with empirical obs normalisation; input = the contract "
        "observation (150), output a, joint targets = default + 0.5 a",
        "command": command,
        "seed": config.get("seed"),
        "iterations": int(state["iteration"]) + 1,
        "wall_clock_s": float(state["wall_s"]),
        "machine": machine(),
        "train_config": config,
        "extra": json.loads(state.get("extra_json", "{}")),
        "code_revision": code_revision(),
        "evaluation": None,
    }
    write_json(out / "manifest.json", manifest)
    return out
