"""The Python entry point: a controller from a name or a path, for one robot or a batch.

    from eval.api import load_controller
    policy = load_controller("diffusion")          # or "rl", "mpc", "bc", "stand", a .pt, a .json
    targets = policy.act(observation)               # (150,) -> (6,) rad, or (N, 150) -> (N, 6)

Names are those of the controller registry (eval/controllers.py): the shipped checkpoints by
name, any checkpoint by path (its kind is read from the file), ``NAME:PATH?options`` specs as on
the command line. Joint targets are clipped to the robot's joint ranges unless ``clip=False``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biro_model.contract import OBS_DIM
from biro_model.controller import Controller
from biro_model.episodes import bind_controller
from biro_model.errors import ConfigError
from biro_model.robot_config import RobotConfig
from eval.controllers import REGISTRY, checkpoint_kind, parse_controller


class Policy:
    """A registry controller behind a one-robot-or-batch ``act``."""

    def __init__(self, controller: Controller, robot: RobotConfig | None = None, clip: bool = True):
        robot = robot or RobotConfig()
        self.controller, self.clip = controller, clip
        self.name = getattr(controller, "name", type(controller).__name__)
        self.lower, self.upper = np.asarray(robot.joint_lower), np.asarray(robot.joint_upper)

    def bind(self, env) -> None:
        """For a teacher that reads the env (the MPC reads the terrain): call once per env."""
        bind_controller(self.controller, env)

    def reset(self, ids=None) -> None:
        self.controller.reset(np.atleast_1d(np.arange(1) if ids is None else ids))

    def act(self, observations: np.ndarray, info: dict | None = None) -> np.ndarray:
        """(150,) or (N, 150) contract observations -> (6,) or (N, 6) joint targets (rad)."""
        obs = np.asarray(observations, dtype=float)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if batch.ndim != 2 or batch.shape[1] != OBS_DIM:
            raise ConfigError(f"Policy.act: expected observations (150,) or (N, 150), found {obs.shape}")
        targets = np.asarray(self.controller.act(batch, info or {}))
        if self.clip:
            targets = np.clip(targets, self.lower, self.upper)
        return targets[0] if single else targets


def load_controller(name_or_path: str | Path, seed: int = 0, clip: bool = True) -> Policy:
    """A shipped name (diffusion, diffusion_rl, diffusion_mpc, diffusion_dagger, bc, rl, mpc,
    stand), a checkpoint or MPC config path, or a ``NAME:PATH?options`` spec -> a Policy. ``seed`` seeds a diffusion
    policy's sampling noise."""
    spec = str(name_or_path)
    head = spec.partition("?")[0].partition(":")[0]
    if head not in REGISTRY:
        path = Path(spec)
        if not path.is_file():
            choices = ", ".join(sorted(REGISTRY))
            raise ConfigError(f"load_controller({spec!r}): neither a controller name ({choices}) nor a file")
        spec = f"mpc:{path}" if path.suffix == ".json" else f"{checkpoint_kind(path)}:{path}"
    _, make = parse_controller(spec, seed)
    return Policy(make(), clip=clip)
