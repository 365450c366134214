"""The diffusion policy's config: the paper's Table II as defaults, every size a field."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from biro_model.contract import ACTION_DIM, OBS_DIM
from biro_model.errors import ConfigError
from biro_model.key_values import parse_key_values

# The sizes of the network that `birodiff train --net KEY=VALUE,...` sets (a new run only); with the
# chunk (horizon, execute) they make the architecture a run continued or fine-tuned keeps.
NETWORK_SIZES = (
    "latent_hidden",
    "latent_layers",
    "latent_dim",
    "denoiser_hidden",
    "denoiser_layers",
    "time_embedding",
)
ARCHITECTURE = (*NETWORK_SIZES, "horizon", "execute")


@dataclass(frozen=True)
class DiffusionConfig:
    obs_dim: int = OBS_DIM  # 30 x 5 history
    action_dim: int = ACTION_DIM
    latent_hidden: int = 48  # latent MLP M: 3 hidden layers of 48, GELU, output 48
    latent_layers: int = 3
    latent_dim: int = 48
    denoiser_hidden: int = 256  # denoiser: 7 hidden layers of 256, GELU
    denoiser_layers: int = 7
    time_embedding: int = 128  # sinusoidal
    steps: int = 60  # DDPM steps T
    # Linear betas. The paper's 1e-4..0.02 over 60 steps leaves alpha_bar_T = 0.55 (training never
    # sees pure noise, sampling starts from it). DDPM's 1e-4..0.02 was tuned for T = 1000; scaling
    # both ends by 1000 / T keeps the same total noise: alpha_bar_T = 1.1e-5 for T = 60 (tested).
    beta_start: float = 1e-4
    beta_end: float = 0.02
    beta_scale_to: int = 1000  # betas are scaled by beta_scale_to / steps (0 = unscaled, the paper's)
    clip_sample: float = 1.0  # clamp predicted x0 to +-1 (actions are min-max normalised to [-1, 1])
    # Action chunks: each sample is the next ``horizon`` actions (6 x horizon values, one diffusion
    # variable); the controller executes ``execute`` of them, then samples again (receding horizon).
    # horizon = execute = 1 is the paper's single-step policy.
    horizon: int = 1
    execute: int = 1

    @property
    def chunk_dim(self) -> int:
        """The size of one sample: action_dim x horizon (the denoiser's input and output width)."""
        return self.action_dim * self.horizon

    def __post_init__(self) -> None:
        for name in ("obs_dim", "action_dim", *NETWORK_SIZES, "steps", "horizon", "execute"):
            if getattr(self, name) < 1:
                raise ConfigError(f"DiffusionConfig.{name}: expected >= 1, found {getattr(self, name)}")
        if self.time_embedding % 2:
            raise ConfigError(f"DiffusionConfig.time_embedding: expected an even size, found {self.time_embedding}")
        if self.execute > self.horizon:
            raise ConfigError(f"DiffusionConfig.execute: expected <= horizon ({self.horizon}), found {self.execute}")
        if not 0 < self.beta_start < self.beta_end < 1:
            raise ConfigError(
                f"DiffusionConfig.beta_start/beta_end: expected 0 < start < end < 1, "
                f"found {self.beta_start}, {self.beta_end}"
            )


def parse_network(text: str) -> dict[str, int]:
    """``--net`` text, e.g. ``"latent_dim=128,denoiser_hidden=512"`` -> {"latent_dim": 128, ...}
    (sizes left out keep the paper's; each is checked >= 1 by DiffusionConfig)."""
    return parse_key_values(text, "--net", NETWORK_SIZES, lambda _key, raw: int(raw), "a whole number")


NOISE_LABELS = ("clean", "teacher", "labeller")  # TrainConfig.noise_labels


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 150  # the shipped recipe (make checkpoints)
    batch_size: int = 4000  # the paper's
    lr: float = 1e-3  # the shipped recipe (Adam; the paper's 1e-4 needs its 10,000 epochs)
    seed: int = 0
    # The seed of the train/validation split of whole episodes (None: ``seed``). One split for several
    # seeds makes their validation losses comparable: each is measured on the same episodes.
    split_seed: int | None = None
    val_fraction: float = 0.2
    ema_decay: float = 0.995  # 0 disables EMA
    save_every: int = 25
    lr_warmup_steps: int = 100
    lr_schedule: str = "cosine"  # "cosine" or "constant"
    # Noisy observations with clean labels: each training observation gets uniform noise of this
    # scale times the env's per-field half-widths (biro_model.perturbations.NOISE_STD; 1 = the env's
    # obs_noise=1). Validation stays clean. 0 = off.
    obs_noise: float = 0.0
    # What a noisy training observation is labelled with: "clean" (its recorded label) or "teacher"
    # (the recorded label plus the RL teacher's response to the noise, T(obs + noise) - T(obs); on the
    # teacher's own labels that is T(obs + noise) exactly: what the teacher does on what the student
    # reads), or "labeller" (that response, per sample, of the teacher whose clipped action is the
    # sample's label, among several given, clipped to the joint ranges as the env executes it:
    # clip(T(obs + noise)) on a teacher's own label; diffusion.objective.SampleLabellers). Both need the
    # teacher(s) given to ``train``; for a chunk the response moves its first action.
    noise_labels: str = "clean"
    device: str = "auto"  # auto (CUDA when present), cpu, cuda
    precision: str = "fp32"  # fp32, or bf16 autocast (GPUs; CPUs with AMX / AVX512-BF16)

    def __post_init__(self) -> None:
        checks = {
            "epochs": self.epochs >= 1,
            "batch_size": self.batch_size >= 1,
            "lr": self.lr > 0,
            "val_fraction": 0 <= self.val_fraction < 1,
            "ema_decay": 0 <= self.ema_decay < 1,
            "save_every": self.save_every >= 1,
            "lr_schedule": self.lr_schedule in ("cosine", "constant"),
            "obs_noise": self.obs_noise >= 0,
            "noise_labels": self.noise_labels in NOISE_LABELS,
            "device": self.device.partition(":")[0] in ("auto", "cpu", "cuda"),
            "precision": self.precision in ("fp32", "bf16"),
        }
        for name, ok in checks.items():
            if not ok:
                raise ConfigError(f"diffusion TrainConfig.{name}: invalid value {getattr(self, name)!r}")
        if self.noise_labels != "clean" and self.obs_noise <= 0:
            raise ConfigError(f"diffusion TrainConfig.noise_labels {self.noise_labels}: needs obs_noise > 0")


def recorded_train_settings(recorded: dict) -> dict:
    """A run's recorded ``TrainConfig`` fields, each one it does not record (a setting added after
    it was trained) read as its default: what that run trained with."""
    return {**asdict(TrainConfig()), **recorded}
