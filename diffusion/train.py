"""``birodiff train``: the paper's Algorithm 1 (latent MLP and denoiser trained jointly on the
noise-prediction MSE), and the BC baseline (``--kind bc``: MSE on actions).

Per epoch: train and validation MSE (validation = whole held-out episodes, fixed noise draws);
CSV + PNG curve; checkpoints every K epochs, at the best validation loss and at the end; resume;
EMA weights; the same seed gives the same model.
"""

from __future__ import annotations

import copy
import csv
import ctypes
import hashlib
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from biro_model.atomic import atomic_path
from biro_model.contract import HISTORY
from biro_model.data.io import DatasetError, DatasetReader
from biro_model.data.loader import DemoLoader
from biro_model.errors import ConfigError
from biro_model.perturbations import Perturbations
from biro_model.provenance import code_revision
from diffusion import checkpoint
from diffusion.config import DiffusionConfig, TrainConfig
from diffusion.model import BCNet, DiffusionNet
from diffusion.normalizer import Normalizer
from diffusion.schedule import make_schedule


def file_digest(path: Path, limit: int = 64 << 20) -> str:
    """sha256 of the first 64 MiB and the size: identifies a dataset cheaply."""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        digest.update(f.read(limit))
    return f"{digest.hexdigest()[:16]}-{path.stat().st_size}"


def _arrays_digest(path: Path) -> str:
    with DatasetReader(path) as reader:
        return reader.arrays_digest()


class NoiseLoss:
    """E_{t, eps} || eps - eps_theta(sqrt(abar_t) a + sqrt(1 - abar_t) eps, M(o), t) ||^2."""

    def __init__(self, config: DiffusionConfig):
        schedule = make_schedule(config)
        self.sqrt_abar = torch.tensor(np.sqrt(schedule.alpha_bar), dtype=torch.float32)
        self.sqrt_one_minus = torch.tensor(np.sqrt(1 - schedule.alpha_bar), dtype=torch.float32)
        self.steps = config.steps

    def __call__(self, net: DiffusionNet, obs, actions, generator=None):
        t = torch.randint(0, self.steps, (len(obs),), generator=generator)
        eps = torch.randn(actions.shape, generator=generator)
        noisy = self.sqrt_abar[t, None] * actions + self.sqrt_one_minus[t, None] * eps
        return torch.mean((net(noisy, obs, t) - eps) ** 2)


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


def train(  # noqa: C901 - one loop: resume or fine-tune, EMA, validation, checkpoints (see the docstring)
    data: str | Path,
    out_dir: str | Path,
    train_cfg: TrainConfig | None = None,
    kind: str = "diffusion",
    model_cfg: DiffusionConfig | None = None,
    resume: str | None = None,
    progress: bool = True,
    init: str | None = None,
) -> dict:
    """Train on ``data`` into ``out_dir``. ``resume``: continue a run from its checkpoint (same data,
    optimizer state, epoch). ``init``: fine-tune, starting from another run's weights, EMA and
    normaliser with a fresh optimizer and epoch count (a DAgger round on its aggregated data)."""
    cfg, model_cfg = train_cfg or TrainConfig(), model_cfg or DiffusionConfig()
    init_payload = None
    if init:
        init_kind, _, _, _, init_payload = checkpoint.load(init, use_ema=False)
        if init_kind != kind:
            raise ConfigError(f"{init}: a {init_kind} checkpoint, expected {kind} to fine-tune")
        model_cfg = checkpoint.config_of(init_payload)
    data, out = Path(data), Path(out_dir)
    torch.manual_seed(cfg.seed)
    keep_freed_memory()
    train_set = DemoLoader(data, "train", cfg.val_fraction, cfg.seed)
    val_set = DemoLoader(data, "val", cfg.val_fraction, cfg.seed)
    if len(val_set) == 0 or len(train_set) == 0:
        episodes = len(train_set.episodes) + len(val_set.episodes)
        needed = math.ceil(0.5 / cfg.val_fraction) if cfg.val_fraction > 0 else "(val_fraction > 0)"
        raise DatasetError(
            f"{data}: {episodes} episodes are too few for a validation split of {cfg.val_fraction:g}; "
            f"at least {needed} needed"
        )
    out.mkdir(parents=True, exist_ok=True)  # only once the data passed every check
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
    optimizer = make_optimizer(net, cfg.lr)
    loss_fn = NoiseLoss(model_cfg) if kind == "diffusion" else None
    steps_per_epoch = math.ceil(len(train_set) / cfg.batch_size)
    total_steps = steps_per_epoch * cfg.epochs

    def lr_at(step: int) -> float:
        warm = min(1.0, (step + 1) / max(cfg.lr_warmup_steps, 1))
        if cfg.lr_schedule == "cosine":
            return cfg.lr * warm * 0.5 * (1 + math.cos(math.pi * min(step / max(total_steps, 1), 1.0)))
        return cfg.lr * warm

    start_epoch, rows, best, wall_before = 0, [], float("inf"), 0.0
    if resume:
        resume_kind, _, _, info, payload = checkpoint.load(resume, use_ema=False)
        if resume_kind != kind:
            raise ConfigError(f"{resume}: a {resume_kind} run, resumed as --kind {kind}")
        net.load_state_dict(payload["model"])
        if ema is not None and "ema" in payload:
            ema.load_state_dict(payload["ema"])
        optimizer.load_state_dict(payload["optimizer"])
        normalizer = Normalizer.from_state_dict(payload["normalizer"])
        start_epoch, rows, best, wall_before = info["epoch"], info["curve"], info["best_val"], info["wall_s"]

    # (150,) uniform noise half-width per observation entry, the same for each of the 5 states
    noise_width = torch.tensor(
        np.tile(Perturbations(obs_noise=cfg.obs_noise).noise_std(), HISTORY), dtype=torch.float32
    )

    def batch_loss(model, obs, act, generator=None, augment=False):
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        if augment and cfg.obs_noise > 0:
            obs_t = obs_t + (2 * torch.rand(obs_t.shape, generator=generator) - 1) * noise_width
        obs_t = normalizer.obs(obs_t)
        act_t = normalizer.action(torch.as_tensor(act, dtype=torch.float32))
        if kind == "diffusion":
            return loss_fn(model, obs_t, act_t, generator)
        return torch.mean((model(obs_t) - act_t) ** 2)

    def validate(model) -> float:
        generator = torch.Generator().manual_seed(12345)  # the same draws every epoch
        total, count = 0.0, 0
        with torch.no_grad():
            for obs, act in val_set.batches(8192, shuffle=False):
                total += float(batch_loss(model, obs, act, generator)) * len(obs)
                count += len(obs)
        return total / max(count, 1)

    info = {
        "data": str(data),
        "data_digest": file_digest(data),
        "data_arrays_digest": _arrays_digest(data),
        "kind": kind,
        "train_config": asdict(cfg),
        "split": train_set.split_record,
        "train_samples": len(train_set),
        "val_samples": len(val_set),
        "source": train_set.metadata["source"],
        "code": code_revision(),  # the code that trained it (ship records it in the manifest)
        "init": str(init) if init else None,
    }
    start = time.time()
    bar = tqdm(
        range(start_epoch, cfg.epochs),
        desc=f"train {kind}",
        unit="epoch",
        disable=not progress,
        initial=start_epoch,
        total=cfg.epochs,
    )
    generator = torch.Generator()
    for epoch in bar:
        generator.manual_seed(cfg.seed * 100_003 + epoch)  # resume-exact per epoch
        net.train()
        total, count = 0.0, 0
        for k, (obs, act) in enumerate(train_set.batches(cfg.batch_size, shuffle=True, seed=cfg.seed * 7919 + epoch)):
            for group in optimizer.param_groups:
                group["lr"] = lr_at(epoch * steps_per_epoch + k)
            loss = batch_loss(net, obs, act, generator, augment=True)
            if not torch.isfinite(loss):
                raise DatasetError(
                    f"{data}: training loss is {float(loss)} at epoch {epoch + 1}, step {k + 1}; stopped "
                    "(no checkpoint written from it)"
                )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if ema is not None:
                with torch.no_grad():
                    for p_ema, p in zip(ema.parameters(), net.parameters(), strict=True):
                        p_ema.lerp_(p, 1.0 - cfg.ema_decay)
            total += float(loss.detach()) * len(obs)
            count += len(obs)
        net.eval()
        val = validate(ema if ema is not None else net)
        row = {
            "epoch": epoch + 1,
            "train_mse": total / count,
            "val_mse": val,
            "lr": lr_at((epoch + 1) * steps_per_epoch - 1),
            "wall_s": round(wall_before + time.time() - start, 2),
        }
        rows.append(row)
        bar.set_postfix(train=f"{row['train_mse']:.4f}", val=f"{val:.4f}")
        improved = val < best
        best = min(best, val)
        info.update(
            epoch=epoch + 1,
            curve=rows,
            best_val=best,
            wall_s=row["wall_s"],
            final_train_mse=row["train_mse"],
            final_val_mse=val,
        )
        save_now = (epoch + 1) % cfg.save_every == 0 or epoch + 1 == cfg.epochs
        if improved:
            checkpoint.save(out / "best.pt", kind, model_cfg, net, normalizer, info, ema, optimizer)
        if save_now:
            checkpoint.save(out / "latest.pt", kind, model_cfg, net, normalizer, info, ema, optimizer)
            _write_curve(out, rows)
    _write_curve(out, rows)
    train_set.close()
    val_set.close()
    return {
        "out_dir": str(out),
        "epochs": cfg.epochs,
        "wall_s": rows[-1]["wall_s"] if rows else 0.0,
        "final_train_mse": rows[-1]["train_mse"] if rows else None,
        "best_val_mse": best,
    }


def _write_curve(out: Path, rows: list[dict]) -> None:
    if not rows:
        return
    with atomic_path(out / "curve.csv") as tmp, tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot([r["epoch"] for r in rows], [r["train_mse"] for r in rows], label="train")
    ax.plot([r["epoch"] for r in rows], [r["val_mse"] for r in rows], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(out / "curve.png") as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
