"""Config of the optimal-control teacher: gait timing, step QP weights, whole-body QP gains."""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

from biro_model.errors import ConfigError


@dataclass(frozen=True)
class MPCConfig:
    # Gait and footstep QP (DCM / LIP, reactive_planners-style)
    step_time: float = 0.158  # s, nominal step duration
    step_time_min: float = 0.092
    step_time_max: float = 0.40
    step_width: float = 0.06  # m between the feet, lateral
    max_step_length: float = 0.307  # m from the stance foot, sagittal
    max_step_lateral: float = 0.22  # m
    min_step_lateral: float = 0.05  # m: the swing foot stays on its own side (no leg-leg collision model)
    # Cost weights of the step QP: weight_offset / weight_step sets how hard the DCM offset is
    # corrected in one step. How each value here was found: docs/mpc_teacher_gains.md.
    weight_step: float = 1.0
    weight_time: float = 37.3
    weight_offset: float = 478.0
    # Swing foot and body
    swing_height: float = 0.033  # m apex above the higher of lift-off and touchdown ground
    # m above the terrain under the base: straighter stance legs than the default pose, so the
    # knee (2.7 N m limit) carries the body uphill at 1 m/s without saturating for long.
    base_height: float = 0.366
    # deg, desired base pitch (+ nose down)
    base_pitch_deg: float = -4.46
    # Whole-body QP tasks: PD gains (1/s^2, 1/s) and weights
    kp_base_height: float = 56.2
    kd_base_height: float = 15.0
    kp_orientation: float = 377.0
    kd_orientation: float = 20.0
    kp_swing: float = 277.0
    kd_swing: float = 28.4
    kp_posture: float = 20.0
    kd_posture: float = 3.0
    weight_base: float = 15.0
    weight_orientation: float = 11.2
    weight_swing: float = 30.0
    weight_posture: float = 0.05
    weight_force: float = 1e-4
    friction: float = 0.6  # friction coefficient assumed by the QP (below the terrain's 1.0)
    min_normal_force: float = 0.5  # N under the stance foot
    touchdown_fraction: float = 0.4  # contact after this share of the step ends the swing early
    ik_iterations: int = 3
    # Kd qd_ref feed-forward share on the swing leg: the PD then tracks the swing's rate instead of
    # damping it to a lag.
    damping_compensation: float = 1.0
    swing_lead: float = 1.0  # the swing reference lands at this share of the step
    # m/s^2: the command is ramped (a step to 1 m/s from rest falls), as the operator ramps it
    # (biro_model.operator.ACCELERATION), so demos do not lag their command.
    max_acceleration: float = 1.0
    # 1/s, outer-loop integral gain on the forward-speed error (a high gain winds up on the ramp's lag).
    speed_integral: float = 0.3
    speed_filter_s: float = 0.4  # s, time constant of the measured-speed filter (a stride)
    speed_bias_max: float = 0.6  # m/s
    dcm_from_base: bool = True  # DCM from the base's motion (True) or the whole-body CoM (False)
    # The foot that swings first from rest. Demos of two teachers that start with different feet hold
    # two modes for one observation at rest (`merge` warns); `mpc-demos --config` with
    # {"first_swing": "right"} records the other foot.
    first_swing: str = "left"

    def __post_init__(self) -> None:
        if not 0 < self.step_time_min <= self.step_time <= self.step_time_max:
            raise ConfigError(
                f"MPCConfig.step_time: expected step_time_min <= step_time <= step_time_max, found "
                f"{self.step_time_min}, {self.step_time}, {self.step_time_max}"
            )
        if self.friction <= 0 or self.base_height <= 0:
            raise ConfigError("MPCConfig.friction/base_height: expected > 0")
        if self.first_swing not in ("left", "right"):
            raise ConfigError(f"MPCConfig.first_swing: expected 'left' or 'right', found {self.first_swing!r}")


def load_config(path: str | Path) -> MPCConfig:
    """An MPCConfig from a JSON file: either the fields themselves or a ``{"config": {...}}`` record
    (what ``birodiff mpc-tune`` writes to best.json). Missing fields keep their defaults."""
    path = Path(path)
    try:
        payload = json.loads(path.read_text())
    except FileNotFoundError as error:
        raise ConfigError(f"{path}: no such MPC config file") from error
    except json.JSONDecodeError as error:
        raise ConfigError(f"{path}: not JSON ({error})") from error
    values = payload.get("config", payload) if isinstance(payload, dict) else None
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: expected a JSON object of MPCConfig fields, found {type(values).__name__}")
    known = {f.name: f for f in fields(MPCConfig)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(f"{path}: unknown MPCConfig field(s) {', '.join(unknown)}")
    accepted = {"bool": (bool,), "int": (int,), "float": (int, float), "str": (str,)}
    for name, value in values.items():
        kind = str(known[name].type)
        if isinstance(value, bool) != (kind == "bool") or not isinstance(value, accepted[kind]):
            raise ConfigError(f"{path}: field {name!r} expected {kind}, found {value!r}")
    return MPCConfig(**values)
