"""Terrain spec strings: ``KIND[:key=value,...]``, parsed into a typed, validated record.

The defaults are the evaluation's fixed definition for a robot with 0.4 m legs (Bolt: thigh and
shank 0.2 m), scaled from legged_gym's terrain generator (legged_gym/utils/terrain.py), which is
tuned for ANYmal-size quadrupeds with ~0.5 m legs at difficulty d in [0, 1]:
- rough: legged_gym's random_uniform_terrain uses +-5 cm noise on 0.25 m features; scaled to
  Bolt's 2 cm swing apex we take uniform noise of amplitude 0.015 m (heights in [-amp, amp]) on
  features ~0.2 m wide (a grid of 0.2 m, linearly interpolated).
- rough_slope: the paper's 10.2 deg training slope plus the rough noise above.
- steps: legged_gym's stairs rise 0.05 + 0.18 d on 0.31 m treads; with 0.4 m legs and a 2-5 cm
  swing height, 0.03 m rise on 0.30 m treads is the hard-but-fair setting.
- discrete: legged_gym's discrete obstacles are 1-2 m rectangles of height 0.05 + 0.2 d for a
  quadruped; for Bolt, blocks 0.3-0.6 m wide raised or lowered by up to 0.03 m.
- slope: a straight ramp (uphill by default) starting 0.5 m ahead of the robot.
Every terrain is ``length`` m long (default 80 m: 60 s at 1.2 m/s with margin) and seeded by
``seed`` (the terrain's own seed; the episode seed is separate).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from biro_model.errors import ConfigError
from biro_model.key_values import parse_key_values

KINDS = ("flat", "slope", "rough", "rough_slope", "steps", "discrete")


@dataclass(frozen=True)
class TerrainSpec:
    kind: str = "flat"
    deg: float = 0.0  # ramp angle, degrees (slope, rough_slope)
    amp: float = 0.015  # noise amplitude, m: heights in [-amp, amp] (rough, rough_slope)
    feature: float = 0.2  # noise feature size, m (rough, rough_slope)
    rise: float = 0.03  # stair rise, m (steps)
    tread: float = 0.30  # stair tread, m (steps)
    height: float = 0.03  # largest block offset, m: blocks in [-height, height] (discrete)
    block_min: float = 0.3  # block width range, m (discrete)
    block_max: float = 0.6
    dir: str = "up"  # "up" or "down" (slope, rough_slope, steps)
    start: float = 0.5  # m ahead of the robot where the feature begins (flat pad before it)
    length: float = 80.0  # m along +x
    width: float = 4.0  # m along y, centred on the robot
    seed: int = 0  # the terrain's own random seed

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"terrain kind: expected one of {', '.join(KINDS)}, found {self.kind!r}")
        if self.dir not in ("up", "down"):
            raise ConfigError(f"terrain {self.kind} key 'dir': expected 'up' or 'down', found {self.dir!r}")
        if not 0.0 <= self.deg < 45.0:
            raise ConfigError(f"terrain {self.kind} key 'deg': expected 0 <= deg < 45, found {self.deg}")
        for key in ("amp", "rise", "height"):
            if getattr(self, key) < 0:
                raise ConfigError(f"terrain {self.kind} key {key!r}: expected >= 0, found {getattr(self, key)}")
        for key in ("feature", "tread", "block_min", "length", "width"):
            if getattr(self, key) <= 0:
                raise ConfigError(f"terrain {self.kind} key {key!r}: expected > 0, found {getattr(self, key)}")
        if self.block_min > self.block_max:
            raise ConfigError(
                f"terrain {self.kind} keys block_min/block_max: expected min <= max, "
                f"found {self.block_min} > {self.block_max}"
            )
        if self.start < 0:
            raise ConfigError(f"terrain {self.kind} key 'start': expected >= 0, found {self.start}")

    @property
    def sign(self) -> float:
        """+1 uphill / upstairs, -1 downhill / downstairs."""
        return 1.0 if self.dir == "up" else -1.0

    def to_string(self) -> str:
        """The canonical spec string: kind plus the keys that differ from the kind's defaults."""
        base = parse_terrain(self.kind)
        keys = [f.name for f in fields(self) if f.name != "kind" and getattr(self, f.name) != getattr(base, f.name)]
        if not keys:
            return self.kind
        return self.kind + ":" + ",".join(f"{k}={getattr(self, k)}" for k in keys)


# Keys each kind reads (a key of another kind is an error: it would be silently ignored).
KIND_KEYS = {
    "flat": set(),
    "slope": {"deg", "dir"},
    "rough": {"amp", "feature"},
    "rough_slope": {"deg", "amp", "feature", "dir"},
    "steps": {"rise", "tread", "dir"},
    "discrete": {"height", "block_min", "block_max"},
}
COMMON_KEYS = {"start", "length", "width", "seed"}
KIND_DEFAULTS = {"slope": {"deg": 10.2}, "rough_slope": {"deg": 10.2}}


def parse_terrain(text: str | TerrainSpec) -> TerrainSpec:
    """``"slope:deg=5.7,dir=down"`` -> TerrainSpec. Errors name the bad key and value."""
    if isinstance(text, TerrainSpec):
        return text
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"terrain spec: expected 'KIND[:key=value,...]', found {text!r}")
    kind, _, rest = text.strip().partition(":")
    if kind not in KINDS:
        raise ConfigError(f"terrain spec {text!r}: kind expected one of {', '.join(KINDS)}, found {kind!r}")
    values: dict[str, Any] = dict(KIND_DEFAULTS.get(kind, {}))
    types = {f.name: str(f.type) for f in fields(TerrainSpec)}
    readers = {"float": float, "int": int, "str": str}
    values.update(
        parse_key_values(
            rest,
            f"terrain spec {text!r}",
            KIND_KEYS[kind] | COMMON_KEYS,
            lambda key, raw: readers[types[key]](raw),
            lambda key: f"a {types[key]}",
        )
    )
    return replace(TerrainSpec(kind=kind), **values)
