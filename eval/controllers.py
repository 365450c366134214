"""The controller registry: one table from a controller's name to how it is built, what checkpoint it
reads and which shipped checkpoint it uses by default. The command line (``--controller``) and the
Python API (``load_controller``) both read it; adding a policy kind is one module and one
``register`` call.

Specs: ``NAME[:PATH][?key=value&...]``, e.g. ``rl``, ``diffusion:runs/train/best.pt?sampler=ddim&steps=10``,
``diffusion:runs/train/best.pt?sampler=ddim&steps=10&eta=1`` (DDIM with ancestral noise, eta in [0, 1]),
``diffusion:runs/chunks/best.pt?execute=1`` (a chunked policy resampling every step),
``diffusion:runs/chunks/best.pt?ensemble=0`` (sampling every step, the mean of its overlapping chunks),
``mpc:best.json``, ``stand``. Every spec is checked when parsed, before any work: the name, the
options, and that the checkpoint exists, is readable and holds the kind the name expects.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from urllib.parse import parse_qs

import numpy as np

from biro_model.controller import Controller
from biro_model.errors import ConfigError
from biro_model.robot_config import RobotConfig
from biro_model.shipped import shipped_checkpoint


class StandController:
    """Holds the default pose: the no-controller baseline (a point-foot biped falls)."""

    name = "stand"

    def __init__(self, robot: RobotConfig | None = None):
        self.q0 = np.asarray((robot or RobotConfig()).default_joint_pos)

    def reset(self, ids: np.ndarray) -> None:
        pass

    def act(self, observations: np.ndarray, info: dict | None = None) -> np.ndarray:
        return np.tile(self.q0, (len(observations), 1))


@dataclass(frozen=True)
class ControllerKind:
    """How to build one kind of controller: ``build(path or None, options, seed) -> Controller``."""

    build: Callable[[str | None, dict[str, str], int], Controller]
    checkpoint_kind: str | None = None  # what its checkpoint holds ("rl", "diffusion", "bc"); None: no checkpoint
    default: str | None = None  # the shipped checkpoint it uses without a path (checkpoints/<default>/)
    options: tuple[str, ...] = ()  # the ?key=value options it accepts
    help: str = ""
    check: Callable[[dict[str, str]], None] | None = None  # refuses bad option values before any work
    check_file: Callable[[str], None] | None = None  # refuses a file it cannot run (kinds without a checkpoint)
    # Its action is a function of the observation alone (False: it keeps a state of its own episode,
    # so it cannot label or be scored on steps it did not walk itself)
    observation_only: bool = True


REGISTRY: dict[str, ControllerKind] = {}

# Names once shipped, and what replaced them.
_WIDE_RECIPE = (
    "no longer shipped: diffusion_dagger is the one DAgger student now, after five rounds and a noisy "
    "consolidation (docs/2026-12-24-wide-recipe-shipped.md)"
)
RETIRED: dict[str, str] = {"diffusion_dagger_push": _WIDE_RECIPE, "diffusion_dagger_delay": _WIDE_RECIPE}


def register(name: str, kind: ControllerKind) -> None:
    """Add a controller kind under ``name`` (a later registration of the same name replaces it)."""
    REGISTRY[name] = kind


def checkpoint_kind(path: str | Path) -> str:
    """What a checkpoint file holds: "rl", "diffusion", "bc"; a clear error for anything else.
    Reads with ``weights_only=True`` (no code executes)."""
    from diffusion.checkpoint import read_payload

    payload = read_payload(path)
    if isinstance(payload, dict) and payload.get("kind") in ("diffusion", "bc"):
        return payload["kind"]
    if isinstance(payload, dict) and "actor" in payload and "config_json" in payload:
        return "rl"
    raise ConfigError(f"{path}: not a checkpoint of this project (no 'kind' or PPO 'actor' entry)")


def _options(spec: str, kind: ControllerKind, query: str) -> dict[str, str]:
    options = {k: v[-1] for k, v in parse_qs(query, keep_blank_values=True).items()}
    unknown = sorted(set(options) - set(kind.options))
    if unknown:
        allowed = ", ".join(kind.options) or "none"
        raise ConfigError(f"controller {spec!r}: unknown option(s) {', '.join(unknown)} (allowed: {allowed})")
    return options


def resolve(spec: str) -> tuple[str, ControllerKind, str | None, dict[str, str]]:
    """``spec`` -> (name, kind, checkpoint path or None, options), every part checked."""
    head, _, query = spec.partition("?")
    name, _, path = head.partition(":")
    if name in RETIRED:
        raise ConfigError(f"controller {spec!r}: {RETIRED[name]}")
    if name not in REGISTRY:
        choices = ", ".join(sorted(REGISTRY))
        raise ConfigError(f"controller {spec!r}: expected one of {choices} (with :PATH and ?options)")
    kind = REGISTRY[name]
    options = _options(spec, kind, query)
    if kind.check is not None:
        kind.check(options)
    if kind.checkpoint_kind is not None:
        path = path or str(shipped_checkpoint(kind.default or name))
        found = checkpoint_kind(path)
        if found != kind.checkpoint_kind:
            raise ConfigError(f"{path}: a {found} checkpoint, expected {kind.checkpoint_kind} (controller {spec!r})")
        if "execute" in options:
            _check_execute(spec, path, int(options["execute"]))
    elif path and not Path(path).is_file():
        raise ConfigError(f"controller {spec!r}: {path}: no such file")
    elif kind.check_file is not None:
        if not path:
            raise ConfigError(f"controller {spec!r}: expected {name}:FILE")
        kind.check_file(path)
    return name, kind, path or None, options


def parse_controller(spec: str, seed: int = 0) -> tuple[str, Callable[[], Controller]]:
    """-> (label, factory): the factory is picklable (for parallel evaluation)."""
    _, kind, path, options = resolve(spec)
    return spec, partial(kind.build, path, options, seed)


class ByValue:
    """A controller factory that carries its checkpoint (or config) file's bytes, for workers that do
    not share this machine's filesystem (Ray): called in a worker, it writes the bytes once per
    machine (``biro_model.parallel.materialise``) and builds from there."""

    def __init__(self, make: Callable[..., Controller]):
        self.make = make
        path = make.args[0] if isinstance(make, partial) and make.args else None
        self.file = (Path(path).name, Path(path).read_bytes()) if path else None

    def __call__(self, *args) -> Controller:
        if self.file is None or not isinstance(self.make, partial):
            return self.make(*args)
        from biro_model.parallel import materialise

        local = materialise(*self.file)
        return self.make.func(str(local), *self.make.args[1:], *args, **self.make.keywords)


def by_value(make: Callable[..., Controller]) -> Callable[..., Controller]:
    """``make`` with its file inside (see ByValue); a factory without a file is returned as it is."""
    return ByValue(make) if isinstance(make, partial) and make.args and make.args[0] else make


# ---- the shipped kinds --------------------------------------------------------------------------
def _flag(options: dict[str, str], key: str) -> bool:
    return options.get(key, "0") in ("1", "true")


def _check_diffusion(options: dict[str, str]) -> None:
    sampler = options.get("sampler", "ddpm")
    if sampler not in ("ddpm", "ddim"):
        raise ConfigError(f"controller option sampler: expected ddpm or ddim, found {sampler!r}")
    steps = options.get("steps", "10")
    if not steps.isdigit() or int(steps) < 1:
        raise ConfigError(f"controller option steps: expected an integer >= 1, found {steps!r}")
    if "eta" in options:
        try:
            eta = float(options["eta"])
        except ValueError:
            eta = float("nan")  # not a number: refused below with the range
        if not 0.0 <= eta <= 1.0:
            raise ConfigError(f"controller option eta: expected a number in [0, 1], found {options['eta']!r}")
        if sampler != "ddim":
            raise ConfigError("controller option eta: only the ddim sampler takes eta (add sampler=ddim)")
    execute = options.get("execute", "1")
    if not execute.isdigit() or int(execute) < 1:
        raise ConfigError(f"controller option execute: expected an integer >= 1, found {execute!r}")
    if "ensemble" in options:
        try:
            float(options["ensemble"])
        except ValueError:
            raise ConfigError(f"controller option ensemble: expected a number, found {options['ensemble']!r}") from None
        if "execute" in options:
            raise ConfigError("controller options: ensemble samples every step; give execute or ensemble, not both")
    for flag in ("deterministic", "fixed_noise", "zero_noise"):
        if options.get(flag, "0") not in ("0", "1", "true", "false"):
            raise ConfigError(f"controller option {flag}: expected 0 or 1, found {options[flag]!r}")


def _check_execute(spec: str, path: str, execute: int) -> None:
    """A run-time ``execute`` must fit the checkpoint's chunk: 1..horizon."""
    from diffusion.checkpoint import config_of, read_payload

    horizon = config_of(read_payload(path)).horizon
    if execute > horizon:
        raise ConfigError(f"controller {spec!r}: execute {execute} > the checkpoint's horizon {horizon} ({path})")


def _build_diffusion(path: str | None, options: dict[str, str], seed: int) -> Controller:
    from diffusion.policy import DiffusionController

    robot = RobotConfig()
    return DiffusionController(
        str(path),
        sampler=options.get("sampler", "ddpm"),
        steps=int(options.get("steps", 10)),
        eta=float(options.get("eta", 0.0)),
        deterministic=_flag(options, "deterministic"),
        seed=seed,
        fixed_noise=_flag(options, "fixed_noise"),
        zero_noise=_flag(options, "zero_noise"),
        execute=int(options["execute"]) if "execute" in options else None,
        ensemble=float(options["ensemble"]) if "ensemble" in options else None,
        joint_lower=np.asarray(robot.joint_lower),
        joint_upper=np.asarray(robot.joint_upper),
    )


def _build_rl(path: str | None, options: dict[str, str], seed: int) -> Controller:
    from rl_teacher.policy import RLController

    return RLController(path)


def _build_mpc(path: str | None, options: dict[str, str], seed: int) -> Controller:
    from mpc_teacher.config import load_config
    from mpc_teacher.controller import MPCController

    return MPCController(config=load_config(path)) if path else MPCController()


def _build_onnx(path: str | None, options: dict[str, str], seed: int) -> Controller:
    from eval.onnx_controller import ONNXController

    return ONNXController(str(path), seed=seed)


def _check_onnx_file(path: str) -> None:
    from biro_model.onnx_file import check_contract, read_metadata

    check_contract(path, read_metadata(path))


def _build_stand(path: str | None, options: dict[str, str], seed: int) -> Controller:
    return StandController()


DIFFUSION_OPTIONS = ("sampler", "steps", "eta", "deterministic", "fixed_noise", "zero_noise", "execute", "ensemble")
register("stand", ControllerKind(_build_stand, help="hold the default pose (the no-controller baseline)"))
register("rl", ControllerKind(_build_rl, "rl", "rl", help="the PPO teacher"))
_PUSH_HELP = "the PPO teacher trained pushed every 4 s: the labeller of make dagger's push rounds"
register("rl_push", ControllerKind(_build_rl, "rl", "rl_push", help=_PUSH_HELP))
register(
    "mpc",
    ControllerKind(
        _build_mpc, help="the optimal-control teacher; mpc:CONFIG.json for other gains", observation_only=False
    ),
)
_ONNX_HELP = "a policy exported by `birodiff export` (onnx:FILE), run by onnxruntime"
register("onnx", ControllerKind(_build_onnx, help=_ONNX_HELP, check_file=_check_onnx_file))
for _name, _default, _text in (
    ("diffusion", "diffusion_merged", "the student trained on both teachers' demos"),
    ("diffusion_rl", "diffusion_rl", "the student trained on RL demos only"),
    ("diffusion_mpc", "diffusion_mpc", "the student trained on MPC demos only"),
    (
        "diffusion_dagger",
        "diffusion_dagger",
        "the merged-data student after DAgger (five rounds, then a noisy consolidation; make dagger)",
    ),
):
    register(_name, ControllerKind(_build_diffusion, "diffusion", _default, DIFFUSION_OPTIONS, _text, _check_diffusion))
register("bc", ControllerKind(_build_diffusion, "bc", "bc_merged", help="the BC baseline (MSE MLP) on merged demos"))

DEFAULTS = {name: shipped_checkpoint(REGISTRY[name].default or name) for name in ("rl", "diffusion", "bc")}
