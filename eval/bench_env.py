"""``birodiff bench env``: the batched env's cost over bare MuJoCo physics, in one run.

raw_physics_steps_per_s: mujoco.batch.Batch stepping the same scene, N robots, all cores.
env_control_steps_per_s: BatchWalkEnv.step (contract states, history, falls, same-step resets).
ratio = env_control_steps_per_s * physics_steps_per_control_step / raw_physics_steps_per_s.
"""

from __future__ import annotations

import os
import time

import mujoco
import mujoco.batch
import numpy as np

from biro_model.walk_batch import BatchWalkEnv, WalkConfig


def _gait_actions(env: BatchWalkEnv, t: int, rng: np.random.Generator) -> np.ndarray:
    """Stepping-like joint targets, so robots move, fall and reset as in real use."""
    phase = 2 * np.pi * 1.5 * t * env.control_dt
    swing = 0.25 * np.array([0.0, np.sin(phase), -np.abs(np.sin(phase)), 0.0, -np.sin(phase), -np.abs(np.cos(phase))])
    return env.default_joint_pos + swing + rng.normal(0, 0.05, (env.num_envs, 6))


def bench_env(num_envs: int = 256, seconds: float = 3.0, seed: int = 0, terrain: str = "flat") -> dict:
    config = WalkConfig(terrain=terrain)
    env = BatchWalkEnv(config, num_envs=num_envs, seed=seed)
    env.reset()
    rng = np.random.default_rng(seed)
    decimation = env.decimation

    # Bare physics: the same model, the same batch API, nothing else.
    batch = mujoco.batch.Batch(env.scene.model, num_envs, persistent=True)
    batch.bind("qpos")[:] = env.scene.default_qpos
    batch.bind("ctrl")[:] = env.default_joint_pos
    batch.forward()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        batch.step(nstep=decimation)
        steps += 1
    raw = steps * decimation * num_envs / (time.perf_counter() - start)

    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.step(_gait_actions(env, steps, rng))
        steps += 1
    control = steps * num_envs / (time.perf_counter() - start)

    single = BatchWalkEnv(config, num_envs=1, seed=seed, backend="serial")
    single.reset()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds / 2:
        single.step(_gait_actions(single, steps, rng))
        steps += 1
    single_rate = steps / (time.perf_counter() - start)
    return {
        "num_envs": num_envs,
        "cores": os.cpu_count(),
        "terrain": terrain,
        "raw_physics_steps_per_s": raw,
        "env_control_steps_per_s": control,
        "physics_steps_per_control_step": decimation,
        "ratio": control * decimation / raw,
        "single_env_steps_per_s": single_rate,
        "target_ratio": 0.7,
        "target_met": bool(control * decimation / raw >= 0.7),
    }
