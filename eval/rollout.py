"""A short closed-loop rollout of a simple controller, with an optional video.

``birodiff rollout`` runs ``stand``: hold the default pose under the joint PD. Bolt has point feet,
so the support is a line and it cannot stand without a controller that steps: this rollout shows
that (it falls within about a second), the baseline every walking controller must beat.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from biro_model.walk_batch import FALL_CAUSES, BatchWalkEnv, WalkConfig


@dataclass
class RolloutResult:
    survival_s: float
    fall_cause: str
    distance_m: float
    frames: int


def rollout_stand(terrain: str, seconds: float, seed: int, video: str | Path | None = None) -> RolloutResult:
    config = replace(WalkConfig(terrain=terrain), episode_s=seconds)
    env = BatchWalkEnv(config, num_envs=1, seed=seed, backend="serial")
    env.reset()
    frames, renderer = [], None
    if video:
        from biro_model.render import Renderer

        renderer = Renderer(env.scene)
        frames.append(renderer.frame(env.physics.qpos[0]))
    start_x = env.physics.qpos[0, 0]
    cause, survival, distance = "", seconds, 0.0
    for _ in range(env.max_episode_steps):
        x_before = env.physics.qpos[0, 0]
        _, terminated, truncated, info = env.step(env.default_joint_pos[None])
        if renderer and not (terminated[0] or truncated[0]):
            frames.append(renderer.frame(env.physics.qpos[0]))
        if terminated[0] or truncated[0]:
            cause = FALL_CAUSES[int(info["fall_cause"][0])]
            survival = float(info["time"][0]) if terminated[0] else seconds
            distance = float(x_before - start_x)
            break
    if renderer and video:
        from biro_model.render import write_video

        frames += [frames[-1]] * int(config.rate.control_hz // 2)  # hold the last frame half a second
        write_video(frames, video, fps=config.rate.control_hz)
        renderer.close()
    return RolloutResult(survival, cause or "none", distance, len(frames))


def as_dict(result: RolloutResult) -> dict:
    return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in vars(result).items()}
