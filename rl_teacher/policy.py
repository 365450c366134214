"""The trained PPO actor as a controller (the RL teacher): contract observations -> joint targets.

It reads only the observation (150), like the diffusion policy; the command inside it comes from
the operator. The checkpoint is read with torch.load(weights_only=True).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from biro_model.contract import ACTION_DIM, OBS_DIM
from biro_model.errors import ConfigError
from biro_model.shipped import shipped_checkpoint

DEFAULT_CHECKPOINT = shipped_checkpoint("rl")


class RLController:
    def __init__(self, path: str | Path | None = None):
        path = Path(path or DEFAULT_CHECKPOINT)
        if not path.exists():
            raise ConfigError(f"RL checkpoint {path}: no such file (train one with `birodiff rl-train`)")
        state = torch.load(path, weights_only=True, map_location="cpu")
        config = json.loads(state["config_json"])
        ppo, env = config["ppo"], config["env"]
        dummy = TensorDict({"policy": torch.zeros(1, OBS_DIM)}, batch_size=[1])
        self.actor = MLPModel(
            dummy,
            {"actor": ["policy"]},
            "actor",
            ACTION_DIM,
            hidden_dims=ppo["actor_hidden"],
            activation=ppo["activation"],
            obs_normalization=True,
            distribution_cfg={"class_name": "GaussianDistribution", "init_std": 1.0},
        )
        self.actor.load_state_dict(state["actor"])
        self.actor.eval()
        self.action_scale = env["action_scale"]
        self.action_clip = env["action_clip"]
        self.default_joint_pos: np.ndarray | None = None
        self.name = f"rl:{path}"
        self.path = path
        self.iteration = int(state["iteration"])

    def reset(self, ids: np.ndarray) -> None:  # the MLP is stateless
        pass

    def act(self, observations: np.ndarray, info: dict | None = None) -> np.ndarray:
        if self.default_joint_pos is None:
            from biro_model.robot_config import RobotConfig

            self.default_joint_pos = np.asarray(RobotConfig().default_joint_pos)
        with torch.no_grad():
            obs = TensorDict(
                {"policy": torch.as_tensor(observations, dtype=torch.float32)}, batch_size=[len(observations)]
            )
            raw = self.actor(obs).numpy().astype(float)
        return self.default_joint_pos + self.action_scale * np.clip(raw, -self.action_clip, self.action_clip)
