"""Perturbations for robustness work, all off by default. Each robot draws its own from its rng.

Spec string for commands: ``friction=0.5:1.25,mass=-0.1:0.2,push=1.0,push_every=5,obs_noise=1,delay=1``;
``delay=0:2`` draws each robot's delay per episode from {0, 1, 2} control steps.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from biro_model.contract import STATE_DIM, STATE_SLICES
from biro_model.errors import ConfigError
from biro_model.key_values import parse_key_values

# Observation noise per state field at obs_noise = 1 (legged_gym's noise_scales, physical units).
NOISE_STD = {
    "base_lin_vel": 0.1,
    "base_ang_vel": 0.2,
    "projected_grav": 0.05,
    "command": 0.0,
    "joint_pos": 0.01,
    "joint_vel": 1.5,
    "prev_action": 0.0,
}


@dataclass(frozen=True)
class Perturbations:
    friction: tuple[float, float] | None = None  # ground friction U[lo, hi] per episode
    mass: tuple[float, float] | None = None  # kg added to the base U[lo, hi] per episode
    push: float = 0.0  # m/s: base xy velocity kick U[-push, push] per axis
    push_every: float = 15.0  # s between kicks (legged_gym: 15 s)
    obs_noise: float = 0.0  # scale of NOISE_STD (uniform noise of that half-width, as legged_gym)
    # Control steps between an action and its execution: a fixed count, or (lo, hi) drawn per episode.
    delay: int | tuple[int, int] = 0

    def __post_init__(self) -> None:
        for name in ("friction", "mass"):
            value = getattr(self, name)
            if value is not None and (len(value) != 2 or value[0] > value[1]):
                raise ConfigError(f"perturbation {name!r}: expected a range lo:hi with lo <= hi, found {value}")
        if self.friction is not None and self.friction[0] <= 0:
            raise ConfigError(f"perturbation 'friction': expected > 0, found {self.friction}")
        if isinstance(self.delay, list):  # read back from JSON
            object.__setattr__(self, "delay", tuple(self.delay))
        lo, hi = self.delay_bounds()
        if self.push < 0 or self.push_every <= 0 or self.obs_noise < 0 or lo < 0 or lo > hi:
            raise ConfigError(
                f"perturbations: expected push, obs_noise, delay >= 0 (delay lo <= hi) and push_every > 0, found {self}"
            )

    def delay_bounds(self) -> tuple[int, int]:
        """(lo, hi) control steps of action delay; lo == hi for a fixed delay."""
        if isinstance(self.delay, tuple):
            return int(self.delay[0]), int(self.delay[1])
        return int(self.delay), int(self.delay)

    def scaled(self, strength: float, nominal_friction: float) -> Perturbations:
        """These perturbations at ``strength`` in [0, 1]: 0 = none of them (friction at its nominal
        value, no mass change, no kick, no noise, no delay), 1 = these; linear between (ranges shrink
        toward the nominal value, delay bounds are rounded). A randomisation curriculum's step."""
        if not 0.0 <= strength <= 1.0:
            raise ConfigError(f"Perturbations.scaled: expected a strength in [0, 1], found {strength}")

        def toward(value: tuple[float, float] | None, nominal: float) -> tuple[float, float] | None:
            if value is None:
                return None
            return (nominal + strength * (value[0] - nominal), nominal + strength * (value[1] - nominal))

        lo, hi = self.delay_bounds()
        return replace(
            self,
            friction=toward(self.friction, nominal_friction),
            mass=toward(self.mass, 0.0),
            push=self.push * strength,
            obs_noise=self.obs_noise * strength,
            delay=(round(lo * strength), round(hi * strength)),
        )

    def noise_std(self) -> np.ndarray:
        """(30,) uniform noise half-width per state entry."""
        std = np.zeros(STATE_DIM)
        for name, value in NOISE_STD.items():
            std[STATE_SLICES[name]] = value * self.obs_noise
        return std


def _perturbation_value(key: str, raw: str) -> Any:
    """friction, mass: LO:HI (or one value); delay: N or LO:HI control steps; the rest: a number."""
    lo, colon, hi = raw.partition(":")
    if key in ("friction", "mass"):
        return float(lo), float(hi or lo)
    if key == "delay":
        return (int(lo), int(hi)) if colon else int(raw)
    return float(raw)


def _expected_value(key: str) -> str:
    return {"friction": "LO:HI numbers", "mass": "LO:HI kg", "delay": "N or LO:HI whole steps"}.get(key, "a number")


def parse_perturbations(text: str | None, base: Perturbations | None = None) -> Perturbations:
    """``"friction=0.5:1.25,push=1"`` -> Perturbations: the terms given set over ``base`` (none by
    default); an empty string is ``base`` as it is."""
    base = base or Perturbations()
    if not text:
        return base
    names = {f.name for f in fields(Perturbations)}
    terms = parse_key_values(text, f"perturbation {text!r}", names, _perturbation_value, _expected_value)
    return replace(base, **terms)
