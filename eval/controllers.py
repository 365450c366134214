"""Controller specs for the command line: ``rl[:CKPT]``, ``diffusion[:CKPT][?sampler=ddim&steps=10]``,
``bc[:CKPT]``, ``mpc[:CONFIG.json]``, ``stand``. Checkpoints default to the shipped ones under checkpoints/."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from urllib.parse import parse_qs

import numpy as np

from biro_model.controller import Controller
from biro_model.errors import ConfigError
from biro_model.robot_config import RobotConfig
from biro_model.shipped import shipped_checkpoint

DEFAULTS = {
    "rl": shipped_checkpoint("rl"),
    "diffusion": shipped_checkpoint("diffusion_merged"),
    "bc": shipped_checkpoint("bc_merged"),
}
ALIASES = {  # shipped variants by name
    "diffusion_mpc": shipped_checkpoint("diffusion_mpc"),
    "diffusion_rl": shipped_checkpoint("diffusion_rl"),
}


class StandController:
    """Holds the default pose: the no-controller baseline (a point-foot biped falls)."""

    name = "stand"

    def __init__(self, robot: RobotConfig | None = None):
        self.q0 = np.asarray((robot or RobotConfig()).default_joint_pos)

    def reset(self, ids: np.ndarray) -> None:
        pass

    def act(self, observations: np.ndarray, info: dict | None = None) -> np.ndarray:
        return np.tile(self.q0, (len(observations), 1))


def parse_controller(spec: str, seed: int = 0) -> tuple[str, Callable[[], Controller]]:
    """-> (label, factory)."""
    head, _, query = spec.partition("?")
    kind, _, path = head.partition(":")
    options = {k: v[-1] for k, v in parse_qs(query).items()}
    if kind in ALIASES and not path:
        kind, path = "diffusion", str(ALIASES[kind])
    if kind == "stand":
        return "stand", StandController
    if kind == "rl":
        from rl_teacher.policy import RLController

        ckpt = path or str(DEFAULTS["rl"])
        return spec, partial(RLController, ckpt)
    if kind in ("diffusion", "bc"):
        from diffusion.policy import DiffusionController

        ckpt = path or str(DEFAULTS[kind])
        sampler = options.get("sampler", "ddpm")
        if sampler not in ("ddpm", "ddim"):
            raise ConfigError(f"controller {spec!r}: sampler expected ddpm or ddim, found {sampler!r}")
        steps = int(options.get("steps", 10))
        deterministic = options.get("deterministic", "0") in ("1", "true")
        fixed_noise = options.get("fixed_noise", "0") in ("1", "true")
        robot = RobotConfig()
        return spec, partial(
            DiffusionController,
            ckpt,
            sampler=sampler,
            steps=steps,
            deterministic=deterministic,
            seed=seed,
            fixed_noise=fixed_noise,
            joint_lower=np.asarray(robot.joint_lower),
            joint_upper=np.asarray(robot.joint_upper),
        )
    if kind == "mpc":
        from mpc_teacher.config import load_config
        from mpc_teacher.controller import MPCController

        if path:  # mpc:CONFIG.json, e.g. the best.json of `birodiff mpc-tune`
            return spec, partial(MPCController, config=load_config(path))
        return "mpc", MPCController
    raise ConfigError(f"controller {spec!r}: expected rl, diffusion, bc, mpc or stand (with :CKPT and ?options)")
