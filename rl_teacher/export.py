"""The RL teacher's actor as an ONNX graph: rsl-rl-lib's exportable actor (its observation
normaliser and MLP, the distribution's mean) followed by the env's action map, so the graph's
output is joint targets like every exported policy:

    joint_targets = default_joint_pos + action_scale * clip(actor(obs), -action_clip, action_clip)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from biro_model.contract import OBS_DIM
from biro_model.onnx_file import export_module, file_digest
from biro_model.robot_config import RobotConfig
from biro_model.shipped import portable_path
from rl_teacher.policy import RLController


class ActorGraph(nn.Module):
    """observation (N, 150) -> joint targets (N, 1, 6)."""

    default: torch.Tensor  # (6,) the default pose

    def __init__(self, controller: RLController, robot: RobotConfig):
        super().__init__()
        self.actor = controller.actor.as_onnx()  # rsl-rl-lib's exporter: normaliser + MLP + mean
        self.register_buffer("default", torch.as_tensor(np.asarray(robot.default_joint_pos), dtype=torch.float32))
        self.scale, self.clip = float(controller.action_scale), float(controller.action_clip)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        raw = self.actor(observation).clamp(-self.clip, self.clip)
        return (self.default + self.scale * raw)[:, None, :]


def export_checkpoint(path: str | Path, out: str | Path, robot: RobotConfig | None = None) -> dict:
    """An RL checkpoint -> an ONNX file at ``out``; returns the metadata written."""
    robot = robot or RobotConfig()
    controller = RLController(path)
    policy = {
        "kind": "rl",
        "checkpoint": portable_path(path),
        "checkpoint_sha256": file_digest(path),
        "horizon": 1,
        "execute": 1,
        "iteration": controller.iteration,
    }
    return export_module(ActorGraph(controller, robot), (torch.zeros(1, OBS_DIM),), out, policy, robot)
