"""``birodiff train``: the paper's Algorithm 1 (latent MLP and denoiser trained jointly on the
noise-prediction MSE), and the BC baseline (``--kind bc``: MSE on actions).

Per epoch: train and validation MSE (validation = whole held-out episodes, fixed noise draws);
CSV + PNG curve; checkpoints every K epochs, at the best validation loss and at the end; resume;
EMA weights; the same seed gives the same model.
"""

from __future__ import annotations

import copy
import ctypes
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from biro_model import curves
from biro_model.data.io import DatasetError, DatasetReader
from biro_model.data.loader import DemoLoader
from biro_model.devices import check_precision, resolve_device
from biro_model.errors import ConfigError
from biro_model.provenance import code_revision, file_fingerprint
from diffusion import checkpoint
from diffusion.config import ARCHITECTURE, DiffusionConfig, TrainConfig
from diffusion.model import BCNet, DiffusionNet
from diffusion.normalizer import Normalizer
from diffusion.objective import NoiseLabeller, Objective, check_noise_labels


def arrays_digest(path: Path) -> str:
    """The digest of a dataset's arrays (not its metadata): the data a run trained on."""
    with DatasetReader(path) as reader:
        return reader.arrays_digest()


def keep_freed_memory() -> bool:
    """Let glibc malloc keep and reuse freed memory (no-op elsewhere); True where it applied.

    By default every buffer above 128 kB is a fresh mmap, returned to the kernel on free, so each
    training step page-faults its activations (4 MB per (4000, 256) tensor) in afresh: the profile
    shows it as a slow bias copy and GELU per layer. Keeping freed memory in the heap: 4-7% more
    samples/s at batch 4000 here.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3  # mallopt parameters (malloc.h)
        return bool(libc.mallopt(m_mmap_threshold, 1 << 30) and libc.mallopt(m_trim_threshold, 1 << 30))
    except (OSError, AttributeError):
        return False


def make_optimizer(net: torch.nn.Module, lr: float) -> torch.optim.Adam:
    """The paper's Adam; the multi-tensor (foreach) update: 4% faster per step here, bit-identical."""
    return torch.optim.Adam(net.parameters(), lr=lr, foreach=True)


@dataclass
class _Run:
    """What one training run holds between epochs: the model, its EMA copy, the optimiser, the
    normaliser fitted on the training split, and the curve so far."""

    net: torch.nn.Module
    ema: torch.nn.Module | None
    optimizer: torch.optim.Adam
    normalizer: Normalizer
    start_epoch: int = 0
    rows: list[dict] = field(default_factory=list)
    best: float = float("inf")
    wall_before: float = 0.0


def learning_rate(cfg: TrainConfig, step: int, total_steps: int) -> float:
    """Linear warm-up over ``lr_warmup_steps``, then cosine decay to 0 at ``total_steps`` (or flat)."""
    warm = min(1.0, (step + 1) / max(cfg.lr_warmup_steps, 1))
    if cfg.lr_schedule == "cosine":
        return cfg.lr * warm * 0.5 * (1 + math.cos(math.pi * min(step / max(total_steps, 1), 1.0)))
    return cfg.lr * warm


def _split(data: Path, cfg: TrainConfig, horizon: int) -> tuple[DemoLoader, DemoLoader]:
    """The train and validation loaders (whole episodes, action chunks of ``horizon``), refused
    when either would be empty."""
    split_seed = cfg.seed if cfg.split_seed is None else cfg.split_seed
    train_set = DemoLoader(data, "train", cfg.val_fraction, split_seed, horizon=horizon)
    val_set = DemoLoader(data, "val", cfg.val_fraction, split_seed, horizon=horizon)
    if len(val_set) == 0 or len(train_set) == 0:
        episodes = len(train_set.episodes) + len(val_set.episodes)
        needed = math.ceil(0.5 / cfg.val_fraction) if cfg.val_fraction > 0 else "(val_fraction > 0)"
        raise DatasetError(
            f"{data}: {episodes} episodes are too few for a validation split of {cfg.val_fraction:g}; "
            f"at least {needed} needed"
        )
    return train_set, val_set


def _build(
    kind: str, model_cfg: DiffusionConfig, cfg: TrainConfig, train_set: DemoLoader, init_payload, device=None
) -> _Run:
    """A new model, with the normaliser fitted on the training split, or another run's weights,
    EMA and normaliser (``init_payload``) under a fresh optimiser."""
    obs_all, act_all = train_set.arrays() if len(train_set) <= 2_000_000 else next(train_set.batches(200_000))
    normalizer = Normalizer.fit(obs_all.astype(np.float64), act_all.astype(np.float64))
    del obs_all, act_all
    net = DiffusionNet(model_cfg) if kind == "diffusion" else BCNet(model_cfg)
    if init_payload is not None:
        net.load_state_dict(init_payload["model"])
        normalizer = Normalizer.from_state_dict(init_payload["normalizer"])
    ema = copy.deepcopy(net) if cfg.ema_decay > 0 else None
    if ema is not None and init_payload is not None and "ema" in init_payload:
        ema.load_state_dict(init_payload["ema"])
    if device is not None and device.type != "cpu":  # before the optimiser: its state follows the weights
        net.to(device)
        if ema is not None:
            ema.to(device)
    return _Run(net, ema, make_optimizer(net, cfg.lr), normalizer)


def other_labeller(info: dict, cfg: TrainConfig, teacher: NoiseLabeller | None) -> str | None:
    """Where a run's record (``info``) names another teacher than ``teacher`` (these settings') as
    the labeller of its noisy observations: what differs, in words; else None (the same teacher, or
    clean labels on either side; a run recorded before labellers were reads as clean)."""
    labeller = info.get("noise_teacher")
    if not labeller or teacher is None or cfg.noise_labels == "clean" or labeller == teacher.record:
        return None
    return f"noise labels by another teacher ({labeller.get('checkpoint', labeller)})"


def _restore(
    run: _Run, resume: str, kind: str, data: Path, digest: str, other_data: bool, cfg: TrainConfig, teacher
) -> dict:
    """Continue ``resume``'s run in place: weights, EMA, optimiser, normaliser, epoch and curve;
    -> its record. Refused for another kind, for another dataset (``digest``: the arrays' of
    ``data``) unless ``other_data``, and for noise another teacher than these settings' labelled."""
    resume_kind, _, _, info, payload = checkpoint.load(resume, use_ema=False)
    if resume_kind != kind:
        raise ConfigError(f"{resume}: a {resume_kind} run, resumed as --kind {kind}")
    other = other_labeller(info, cfg, teacher)
    if other:
        raise ConfigError(f"{resume}: {other}; resume it with that teacher, or train a new run")
    recorded = info.get("data_arrays_digest")
    if not other_data and recorded is not None and recorded != digest:
        raise ConfigError(
            f"{resume}: trained on other data (arrays digest {recorded}, {data} has {digest}); "
            "give the run's dataset, or --other-data to continue on this one"
        )
    run.net.load_state_dict(payload["model"])
    if run.ema is not None and "ema" in payload:
        run.ema.load_state_dict(payload["ema"])
    run.optimizer.load_state_dict(payload["optimizer"])
    run.normalizer = Normalizer.from_state_dict(payload["normalizer"])
    run.start_epoch, run.rows, run.best, run.wall_before = (
        info["epoch"],
        info["curve"],
        info["best_val"],
        info["wall_s"],
    )
    return info


def _train_epoch(run: _Run, objective: Objective, train_set: DemoLoader, cfg: TrainConfig, epoch: int, data) -> float:
    """One pass over the training split (seeded per epoch, so a resumed run draws the same batches
    and noise) -> the mean training loss. A non-finite loss stops the run before any checkpoint."""
    steps_per_epoch = math.ceil(len(train_set) / cfg.batch_size)
    total_steps = steps_per_epoch * cfg.epochs
    generator = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)
    run.net.train()
    total, count = 0.0, 0
    for k, (obs, act) in enumerate(train_set.batches(cfg.batch_size, shuffle=True, seed=cfg.seed * 7919 + epoch)):
        for group in run.optimizer.param_groups:
            group["lr"] = learning_rate(cfg, epoch * steps_per_epoch + k, total_steps)
        loss = objective(run.net, obs, act, generator, augment=True)
        if not torch.isfinite(loss):
            raise DatasetError(
                f"{data}: training loss is {float(loss.detach())} at epoch {epoch + 1}, step {k + 1}; stopped "
                "(no checkpoint written from it)"
            )
        run.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        run.optimizer.step()
        if run.ema is not None:
            with torch.no_grad():  # ema <- decay * ema + (1 - decay) * net
                for p_ema, p in zip(run.ema.parameters(), run.net.parameters(), strict=True):
                    p_ema.lerp_(p, 1.0 - cfg.ema_decay)
        total += float(loss.detach()) * len(obs)
        count += len(obs)
    run.net.eval()
    return total / count


def _network(kind: str, model_cfg: DiffusionConfig | None, init: str | None, resume: str | None):
    """The network config of the run, and the fine-tuning start's payload (``init``): a continued or
    fine-tuned run keeps its checkpoint's network (sizes and chunks); another one asked is refused."""
    init_payload = None
    if init:
        init_kind, _, _, _, init_payload = checkpoint.load(init, use_ema=False)
        if init_kind != kind:
            raise ConfigError(f"{init}: a {init_kind} checkpoint, expected {kind} to fine-tune")
    base = init or resume
    if base:
        base_cfg = checkpoint.config_of(init_payload if init_payload is not None else checkpoint.read_payload(base))
        differ = [
            f"{name} {getattr(base_cfg, name)} (asked {getattr(model_cfg, name)})"
            for name in ARCHITECTURE
            if model_cfg is not None and getattr(model_cfg, name) != getattr(base_cfg, name)
        ]
        if differ:
            raise ConfigError(
                f"{base}: a run continued or fine-tuned keeps its network; the checkpoint's differs in "
                + ", ".join(differ)
            )
        model_cfg = base_cfg
    return model_cfg or DiffusionConfig(), init_payload


def _record(data: Path, digest: str, kind: str, cfg: TrainConfig, train_set, val_set, device, init) -> dict:
    """What a checkpoint records of its run (the start of its ``info``)."""
    return {
        "data": str(data),
        "data_digest": file_fingerprint(data),
        "data_arrays_digest": digest,
        "kind": kind,
        "train_config": asdict(cfg),
        "split": train_set.split_record,
        "train_samples": len(train_set),
        "val_samples": len(val_set),
        "source": train_set.metadata["source"],
        "code": code_revision(),  # the code that trained it (ship records it in the manifest)
        "device": str(device),
        "init": str(init) if init else None,
    }


def train(
    data: str | Path,
    out_dir: str | Path,
    train_cfg: TrainConfig | None = None,
    kind: str = "diffusion",
    model_cfg: DiffusionConfig | None = None,
    resume: str | None = None,
    progress: bool = True,
    init: str | None = None,
    other_data: bool = False,
    tensorboard: str | Path | None = None,
    teacher: NoiseLabeller | None = None,
) -> dict:
    """Train on ``data`` into ``out_dir`` (and TensorBoard scalars into ``tensorboard``).
    ``teacher``: the RL teacher (or, for ``noise_labels="labeller"``, the teachers) whose response to
    the training noise labels the noisy observations (the run records ``teacher.record``).
    ``resume``: continue a run from its checkpoint (same data unless ``other_data``, optimiser
    state, epoch). ``init``: fine-tune, starting from another run's weights, EMA and normaliser with
    a fresh optimiser and epoch count (a DAgger round on its aggregated data)."""
    cfg = train_cfg or TrainConfig()
    model_cfg, init_payload = _network(kind, model_cfg, init, resume)
    data, out = Path(data), Path(out_dir)
    check_noise_labels(cfg, teacher is not None)
    torch.manual_seed(cfg.seed)
    keep_freed_memory()
    device = resolve_device(cfg.device)
    check_precision(cfg.precision, device)
    train_set, val_set = _split(data, cfg, model_cfg.horizon)
    run = _build(kind, model_cfg, cfg, train_set, init_payload, device)
    digest = arrays_digest(data)  # read once: the resume check and the run's record
    if resume:  # a continued fine-tune still records the weights it started from
        init = init or _restore(run, resume, kind, data, digest, other_data, cfg, teacher).get("init")
    out.mkdir(parents=True, exist_ok=True)  # only once the data and the run passed every check
    labeller = teacher if cfg.noise_labels != "clean" else None
    objective = Objective(kind, model_cfg, run.normalizer, cfg.obs_noise, device, cfg.precision, labeller)
    info = _record(data, digest, kind, cfg, train_set, val_set, device, init)
    info["noise_teacher"] = None if labeller is None else labeller.record  # which teacher labelled the noise
    start = time.time()
    steps_per_epoch = math.ceil(len(train_set) / cfg.batch_size)
    epochs = range(run.start_epoch, cfg.epochs)
    bar = tqdm(
        epochs, desc=f"train {kind}", unit="epoch", disable=not progress, initial=run.start_epoch, total=cfg.epochs
    )
    board = curves.TensorBoardLog(tensorboard, "epoch") if tensorboard else None
    curves.pyplot()  # imported before the first epoch, not in the middle of the run (see there)
    for epoch in bar:
        train_mse = _train_epoch(run, objective, train_set, cfg, epoch, data)
        val = objective.validate(run.ema if run.ema is not None else run.net, val_set)
        row = {
            "epoch": epoch + 1,
            "train_mse": train_mse,
            "val_mse": val,
            "lr": learning_rate(cfg, (epoch + 1) * steps_per_epoch - 1, steps_per_epoch * cfg.epochs),
            "wall_s": round(run.wall_before + time.time() - start, 2),
        }
        run.rows.append(row)
        if board is not None:
            board.add(row)
        bar.set_postfix(train=f"{train_mse:.4f}", val=f"{val:.4f}")
        improved, run.best = val < run.best, min(run.best, val)
        info.update(epoch=epoch + 1, curve=run.rows, best_val=run.best, wall_s=row["wall_s"])
        info.update(final_train_mse=train_mse, final_val_mse=val)
        saved = (run.net, run.normalizer, info, run.ema, run.optimizer)
        if improved:
            checkpoint.save(out / "best.pt", kind, model_cfg, *saved)
        if (epoch + 1) % cfg.save_every == 0 or epoch + 1 == cfg.epochs:
            checkpoint.save(out / "latest.pt", kind, model_cfg, *saved)
            _write_curve(out, run.rows)
    _write_curve(out, run.rows)
    if board is not None:
        board.close()
    train_set.close()
    val_set.close()
    return run_summary(out, cfg.epochs, run.rows, run.best)


def run_summary(out: Path, epochs: int, rows: list[dict], best: float) -> dict:
    """What a training returns (and ``train --json`` prints): its folder, length and losses."""
    return {
        "out_dir": str(out),
        "epochs": epochs,
        "wall_s": rows[-1]["wall_s"] if rows else 0.0,
        "final_train_mse": rows[-1]["train_mse"] if rows else None,
        "final_val_mse": rows[-1]["val_mse"] if rows else None,
        "best_val_mse": best,
    }


def _write_curve(out: Path, rows: list[dict]) -> None:
    if not rows:
        return
    curves.write_csv(out / "curve.csv", rows, list(rows[0]))
    mse = curves.Panel("noise-prediction MSE", (("train_mse", "train"), ("val_mse", "validation")), "MSE", log_y=True)
    curves.plot(out / "curve.png", rows, "epoch", [mse])
