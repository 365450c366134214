"""A run folder continued, kept or started: ``birodiff train --continue`` and every fine-tune of a
DAgger run. A run is identified by what it trains: its kind, dataset arrays, network and training
settings; its ``latest.pt`` records them all, so a killed job goes on where its last save left it
(epochs are seeded on their own: the same weights as an uninterrupted run) and a finished one is
kept untouched."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from biro_model.errors import ConfigError
from diffusion import checkpoint
from diffusion.config import ARCHITECTURE, DiffusionConfig, TrainConfig, recorded_train_settings
from diffusion.objective import NoiseLabeller
from diffusion.train import arrays_digest, other_labeller, run_summary, train


def continue_training(
    data: str | Path,
    out_dir: str | Path,
    train_cfg: TrainConfig | None = None,
    kind: str = "diffusion",
    model_cfg: DiffusionConfig | None = None,
    init: str | None = None,
    progress: bool = True,
    tensorboard: str | Path | None = None,
    replace_other: bool = False,
    teacher: NoiseLabeller | None = None,
) -> dict:
    """The run of these settings in ``out_dir``, continued from its ``latest.pt`` where a killed job
    left it (epochs are seeded on their own: the same weights as an uninterrupted run), kept as it is
    where it is finished, started (from ``init``'s weights, or new) where ``out_dir`` holds none.

    A run is these settings when its kind, dataset arrays, network (``model_cfg``; None: kept) and
    training settings (but how often it saves) are these; one that is not is refused, naming what
    differs, or with ``replace_other`` trained again from the start over it. ``teacher``: as
    ``train``'s (the labeller of noisy observations); a run whose noise another teacher labelled is
    another run."""
    cfg = train_cfg or TrainConfig()
    data, out = Path(data), Path(out_dir)
    latest = out / "latest.pt"
    if latest.is_file():
        done_kind, _, _, info, payload = checkpoint.load(latest, use_ema=False)
        differ = _other_run(done_kind, info, checkpoint.config_of(payload), data, kind, model_cfg, cfg)
        other = other_labeller(info, cfg, teacher)
        if other:
            differ.append(other)
        if not differ and info["epoch"] >= cfg.epochs:  # finished: nothing to do
            return {**run_summary(out, cfg.epochs, info["curve"], info["best_val"]), "continued": "finished"}
        if not differ:
            summary = train(
                data, out, cfg, kind, resume=str(latest), progress=progress, tensorboard=tensorboard, teacher=teacher
            )
            return {**summary, "continued": f"from epoch {info['epoch']}"}
        if not replace_other:
            raise ConfigError(
                f"{latest}: a run with other settings ({', '.join(differ)}); choose another output, or "
                "--overwrite to train again over it"
            )
    elif out.exists() and any(out.iterdir()) and not replace_other:
        raise ConfigError(f"{out}: not empty and holds no run (no latest.pt); choose another output, or --overwrite")
    summary = train(
        data, out, cfg, kind, model_cfg, progress=progress, init=init, tensorboard=tensorboard, teacher=teacher
    )
    return {**summary, "continued": "started"}


def _other_run(
    done_kind: str,
    info: dict,
    done_cfg: DiffusionConfig,
    data: Path,
    kind: str,
    model_cfg: DiffusionConfig | None,
    cfg: TrainConfig,
) -> list[str]:
    """What makes the run a checkpoint records another run than these settings would train."""
    differ = [] if done_kind == kind else [f"kind {done_kind}"]
    if info.get("data_arrays_digest") != arrays_digest(data):
        differ.append(f"trained on other data than {data}")
    if model_cfg is not None:
        differ += [f"{k} {getattr(done_cfg, k)}" for k in ARCHITECTURE if getattr(model_cfg, k) != getattr(done_cfg, k)]
    asked, recorded = asdict(cfg), recorded_train_settings(info.get("train_config", {}))
    differ += [f"{k} {recorded.get(k)}" for k in asked if k != "save_every" and recorded.get(k) != asked[k]]
    return differ
