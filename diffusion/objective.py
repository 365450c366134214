"""The training loss of one batch (the paper's Algorithm 1 objective, and the BC baseline's), with
the training observation noise and how its noisy observations are labelled.

Noise-prediction MSE: E_{t, eps} || eps - eps_theta(sqrt(abar_t) a + sqrt(1 - abar_t) eps, M(o), t) ||^2
over DDPM steps t and Gaussian eps; BC: || a_theta(o) - a ||^2. With ``TrainConfig.obs_noise``
each training observation o gets uniform noise n of the env's per-field half-widths; its label is
the recorded one (``noise_labels="clean"``), or the recorded one plus the RL teacher's response to
the noise, a + T(o + n) - T(o) (``"teacher"``): on the teacher's own labels (a = T(o)) exactly what
the teacher does on the observation the student reads. ``"labeller"`` takes that response, per
sample, from the teacher that gave the sample's label (several RL teachers label a DAgger run's
states; a recorded label is its labeller's action clipped to the joint ranges, so the teacher whose
clipped action on the clean observation equals the label is the one), and from the first teacher
for a label none of them gave (an MPC demo's), as the env executes it: clipped to the joint ranges
(on a teacher's own label, the noisy observation's label is clip(T(o + n))). For a chunk of H
actions the response moves the chunk's first action only: the noise is a misreading of the state
at t, and the actions after it are labelled on their own states, which the teacher reads afresh
(each with noise of its own, zero in the mean).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from biro_model.contract import ACTION_DIM, HISTORY
from biro_model.data.loader import DemoLoader
from biro_model.devices import autocast
from biro_model.errors import ConfigError
from biro_model.perturbations import Perturbations
from diffusion.config import DiffusionConfig, TrainConfig
from diffusion.model import DiffusionNet
from diffusion.normalizer import Normalizer
from diffusion.schedule import make_schedule


class NoiseLoss:
    """E_{t, eps} || eps - eps_theta(sqrt(abar_t) a + sqrt(1 - abar_t) eps, M(o), t) ||^2."""

    def __init__(self, config: DiffusionConfig):
        schedule = make_schedule(config)
        self.sqrt_abar = torch.tensor(np.sqrt(schedule.alpha_bar), dtype=torch.float32)
        self.sqrt_one_minus = torch.tensor(np.sqrt(1 - schedule.alpha_bar), dtype=torch.float32)
        self.steps = config.steps

    def __call__(self, net: DiffusionNet, obs, actions, generator=None):
        # Drawn on the CPU generator, then moved: the same draws on every device.
        t = torch.randint(0, self.steps, (len(obs),), generator=generator)
        eps = torch.randn(actions.shape, generator=generator)
        a, b = self.sqrt_abar[t, None], self.sqrt_one_minus[t, None]
        if actions.device.type != "cpu":
            t, eps, a, b = (x.to(actions.device) for x in (t, eps, a, b))
        noisy = a * actions + b * eps
        return torch.mean((net(noisy, obs, t).float() - eps) ** 2)


# The RL teacher as a function: raw observations (B, 150) -> joint targets (B, 6), both float32 numpy.
Teacher = Callable[[np.ndarray], np.ndarray]


class NoiseLabeller(Protocol):
    """What labels a training's noisy observations: the response to the noise of each sample's
    labelling teacher, and what a run records of it."""

    @property
    def record(self) -> dict: ...

    def response(self, clean: np.ndarray, noisy: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """(B, 150) raw clean and noisy observations, (B, 6) recorded first actions -> (B, 6) rad."""
        ...


@dataclass(frozen=True)
class NoiseTeacher:
    """The teacher that labels the noisy observations of ``noise_labels="teacher"``: its policy, and
    what a run records of it (e.g. its checkpoint and fingerprint), so the labels can be traced."""

    act: Teacher
    record: dict

    def response(self, clean: np.ndarray, noisy: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """T(o + n) - T(o) for every sample, whoever labelled it."""
        return self.act(noisy) - self.act(clean)


# A recorded label is its labeller's action clipped to the joint ranges, to float32 precision.
LABEL_MATCH_RAD = 1e-5


@dataclass(frozen=True)
class SampleLabellers:
    """The labeller of ``noise_labels="labeller"``: several teachers, each answering for the samples
    whose recorded label is its own action on the clean observation, clipped to the joint ranges the
    labels were recorded in; the first answers for the rest (labels none of them gave). The response
    is taken as the env executes it, clipped: clip(T_k(o + n)) - clip(T_k(o)), so that on a teacher's
    own label (clip(T_k(o))) the noisy observation's label is clip(T_k(o + n)), what that teacher
    does there, also where it commands past a joint's range. ``clip_response=False``: the response
    unclipped, T_k(o + n) - T_k(o), as ``"teacher"``'s (the owners are found as before)."""

    teachers: tuple[NoiseTeacher, ...]
    joint_lower: np.ndarray  # (6,) rad, the dataset's (robot.joint_lower)
    joint_upper: np.ndarray
    clip_response: bool = True

    @property
    def record(self) -> dict:
        return {"per_sample": [t.record for t in self.teachers], "response": "clipped" if self.clip_response else "raw"}

    def clip(self, actions: np.ndarray) -> np.ndarray:
        """(B, 6) joint targets as the env executes them: clipped to the joint ranges."""
        return np.clip(actions, self.joint_lower, self.joint_upper)

    def _owners(self, executed: list[np.ndarray], labels: np.ndarray) -> np.ndarray:
        owner = np.full(len(labels), -1)
        for k, own in enumerate(executed):
            match = np.all(np.abs(own - labels) <= LABEL_MATCH_RAD, axis=1) & (owner < 0)
            owner[match] = k
        return np.maximum(owner, 0)

    def owners(self, clean: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """(B,) index of the teacher that gave each label: the first whose clipped action matches it
        on every joint, 0 where none does."""
        return self._owners([self.clip(t.act(clean)) for t in self.teachers], labels)

    def response(self, clean: np.ndarray, noisy: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """clip(T_k(o + n)) - clip(T_k(o)), k each sample's teacher (``owners``)."""
        actions = [t.act(clean) for t in self.teachers]  # K x (B, 6)
        executed = [self.clip(a) for a in actions]
        owner = self._owners(executed, labels)
        out = np.zeros(labels.shape, dtype=np.float32)
        for k, teacher in enumerate(self.teachers):
            mine = owner == k
            if not mine.any():
                continue
            if self.clip_response:
                out[mine] = self.clip(teacher.act(noisy[mine])) - executed[k][mine]
            else:
                out[mine] = teacher.act(noisy[mine]) - actions[k][mine]
        return out


class Objective:
    """The loss of one batch: normalise, optionally add the training observation noise (labelled
    with ``teacher``'s response to it where given), then the noise-prediction MSE (diffusion) or the
    action MSE (BC)."""

    def __init__(
        self,
        kind: str,
        model_cfg: DiffusionConfig,
        normalizer: Normalizer,
        obs_noise: float,
        device=None,
        precision: str = "fp32",
        teacher: NoiseLabeller | None = None,
    ):
        self.normalizer, self.teacher = normalizer, teacher
        self.device, self.precision = device or torch.device("cpu"), precision
        self.noise_loss = NoiseLoss(model_cfg) if kind == "diffusion" else None
        # (150,) uniform noise half-width per observation entry, the same for each of the 5 states
        self.noise_width = torch.tensor(
            np.tile(Perturbations(obs_noise=obs_noise).noise_std(), HISTORY), dtype=torch.float32
        )
        self.augment = obs_noise > 0

    def __call__(self, model, obs, act, generator=None, augment: bool = False) -> torch.Tensor:
        obs_t, act_t = self.inputs(obs, act, generator, augment)
        with autocast(self.precision, self.device):
            if self.noise_loss is not None:
                return self.noise_loss(model, obs_t, act_t, generator)
            return torch.mean((model(obs_t).float() - act_t) ** 2)

    def inputs(self, obs, act, generator=None, augment: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw (B, 150) observations and (B, 6H) actions -> the normalised pair trained on, with the
        training noise (and its labels) where ``augment``."""
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        act_t = torch.as_tensor(act, dtype=torch.float32)
        if augment and self.augment:
            noisy = obs_t + (2 * torch.rand(obs_t.shape, generator=generator) - 1) * self.noise_width
            if self.teacher is not None:  # (B, 6): T(obs + noise) - T(obs), onto the chunk's first action
                first = act_t[:, :ACTION_DIM].numpy()
                response = self.teacher.response(obs_t.numpy(), noisy.numpy(), first)
                act_t = act_t.clone()
                act_t[:, :ACTION_DIM] += torch.as_tensor(response, dtype=torch.float32)
            obs_t = noisy
        return self.normalizer.obs(obs_t.to(self.device)), self.normalizer.action(act_t.to(self.device))

    def validate(self, model, val_set: DemoLoader) -> float:
        """Mean loss over the validation split, with the same noise draws every epoch."""
        generator = torch.Generator().manual_seed(12345)
        total, count = 0.0, 0
        with torch.no_grad():
            for obs, act in val_set.batches(8192, shuffle=False):
                total += float(self(model, obs, act, generator)) * len(obs)
                count += len(obs)
        return total / max(count, 1)


def check_noise_labels(cfg: TrainConfig, has_teacher: bool) -> None:
    """Teacher labels for noisy observations need the teacher."""
    if cfg.noise_labels != "clean" and not has_teacher:
        raise ConfigError(
            f"noise_labels {cfg.noise_labels}: labels noisy observations by the RL teacher; no teacher given"
        )
