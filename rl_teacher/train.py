"""``birodiff rl-train``: PPO (rsl-rl-lib 5) on the batched MuJoCo env, on this machine's CPUs.

The loop is rsl-rl's OnPolicyRunner.learn (act -> env.step -> process_env_step, compute_returns,
update) with this project's own progress bar, CSV/PNG curve, checkpoints every K iterations and
resume. Checkpoints hold only tensors and plain values: ``torch.load(weights_only=True)`` reads
them without executing code.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from rsl_rl.algorithms import PPO
from tqdm import tqdm

from biro_model import curves
from biro_model.atomic import atomic_path
from biro_model.devices import resolve_device
from biro_model.provenance import code_revision
from rl_teacher.config import PPOConfig, RLEnvConfig
from rl_teacher.vec_env import BoltVecEnv


@dataclass
class TrainConfig:
    iterations: int = 700  # make teacher: 35 min on a 2-core AMD EPYC (docs/2026-12-18-teacher-40-minutes.md)
    seed: int = 0
    out_dir: str = "runs/rl"
    tensorboard: str | None = None  # a folder for TensorBoard scalars of every curve row (off: None)
    device: str = "auto"  # auto (CUDA when present), cpu, cuda: the networks and PPO's buffers (MuJoCo: CPU)
    save_every: int = 50
    resume: str | None = None
    env: RLEnvConfig = field(default_factory=RLEnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)


def save_checkpoint(path: Path, alg: PPO, iteration: int, config: TrainConfig, wall_s: float, extra: dict) -> None:
    payload = {
        "actor": alg.actor.state_dict(),
        "critic": alg.critic.state_dict(),
        "optimizer": alg.optimizer.state_dict(),
        "learning_rate": float(alg.learning_rate),
        "iteration": iteration,
        "wall_s": wall_s,
        "config_json": json.dumps(asdict(config)),
        "extra_json": json.dumps(extra),
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def build_algorithm(env: BoltVecEnv, ppo: PPOConfig, device: str = "cpu") -> PPO:
    cfg = ppo.runner_dict()
    cfg["multi_gpu"] = None
    # rsl-rl prints the networks to stdout; keep stdout for results (a --json consumer reads it).
    with contextlib.redirect_stdout(sys.stderr):
        return PPO.construct_algorithm(env.get_observations(), env, cfg, device)


def _restore(alg: PPO, config: TrainConfig, curve_path: Path) -> tuple[int, float, list[dict]]:
    """Continue ``config.resume``: weights, optimiser, learning rate -> (first iteration, wall
    seconds so far, the curve rows before it: out_dir's curve, else the resumed run's)."""
    if not config.resume:
        return 0, 0.0, []
    state = torch.load(config.resume, weights_only=True, map_location="cpu")
    alg.actor.load_state_dict(state["actor"])
    alg.critic.load_state_dict(state["critic"])
    alg.optimizer.load_state_dict(state["optimizer"])
    alg.learning_rate = state["learning_rate"]
    start_it, wall_before = int(state["iteration"]) + 1, float(state["wall_s"])
    earlier = curve_path if curve_path.exists() else Path(config.resume).parent / "curve.csv"
    rows: list[dict] = []
    if earlier.exists():
        with earlier.open() as f:
            rows = [r for r in csv.DictReader(f) if int(r["iteration"]) < start_it]
    return start_it, wall_before, rows


def collect_rollout(alg: PPO, env: BoltVecEnv, obs, steps: int):
    """One rollout of ``steps`` per robot into PPO's storage, and its returns -> (last observation,
    mean reward per step, the env's logged terms, each a list over steps)."""
    logs: dict[str, list[float]] = {}
    rewards = []
    with torch.inference_mode():
        for _ in range(steps):
            actions = alg.act(obs)
            obs, reward, dones, extras = env.step(actions)
            alg.process_env_step(obs, reward, dones, extras)
            rewards.append(float(reward.mean()))
            for key, value in extras["log"].items():
                logs.setdefault(key, []).append(value)
        alg.compute_returns(obs)
    return obs, float(np.mean(rewards)), logs


def train(config: TrainConfig, progress: bool = True) -> dict:
    torch.manual_seed(config.seed)
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    device = str(resolve_device(config.device))
    env = BoltVecEnv(config.env, seed=config.seed, device=device)
    alg = build_algorithm(env, config.ppo, device)
    curve_path = out / "curve.csv"
    start_it, wall_before, rows = _restore(alg, config, curve_path)
    code = code_revision()  # the code this run started with (a later commit does not change it)
    alg.train_mode()
    obs = env.get_observations()
    t_start = time.time()
    iterations = range(start_it, config.iterations)
    bar = tqdm(iterations, disable=not progress, desc="rl-train", unit="it", initial=start_it, total=config.iterations)
    board = curves.TensorBoardLog(config.tensorboard, "iteration") if config.tensorboard else None
    curves.pyplot()  # imported before the first iteration, not in the middle of the run (see there)
    steps = config.ppo.num_steps_per_env
    for it in bar:
        t0 = time.time()
        strength = config.env.randomisation_strength(it)
        env.set_randomisation_strength(strength)
        obs, reward, logs = collect_rollout(alg, env, obs, steps)
        t1 = time.time()
        losses = alg.update()
        t2 = time.time()
        row = {
            "iteration": it,
            "samples": (it + 1) * steps * env.num_envs,
            "wall_s": round(wall_before + time.time() - t_start, 2),
            "collect_s": round(t1 - t0, 3),
            "update_s": round(t2 - t1, 3),
            # the machine's 1-min load average: above its core count, another job shared the cores
            # and the timings of this iteration are not the training's own
            "load_avg": round(os.getloadavg()[0], 2),
            "reward_per_step": reward,
            "learning_rate": float(alg.learning_rate),
            "action_std": float(alg.actor.output_std.detach().mean()),
            "randomisation_strength": strength,
            **{f"loss_{k}": float(v) for k, v in losses.items()},
            **{k.strip("/").replace("/", "_"): float(np.mean(v)) for k, v in logs.items()},
        }
        rows.append(row)
        if board is not None:
            board.add(row)
        shown = {k: f"{row.get(f'metrics_{k}', 0):.2f}" for k in ("episode_s", "tracking_error")}
        bar.set_postfix(rew=f"{reward:.4f}", **shown)
        if (it + 1) % config.save_every == 0 or it == config.iterations - 1:
            _write_curve(curve_path, rows)
            for name in (f"model_{it + 1}.pt", "latest.pt"):
                save_checkpoint(out / name, alg, it, config, row["wall_s"], {"code": code})
            plot_curve(rows, out / "curve.png")
            if board is not None:
                board.flush()
    if board is not None:
        board.close()
    return {
        "iterations": config.iterations,
        "wall_s": rows[-1]["wall_s"] if rows else 0.0,
        "out_dir": str(out),
        "final": rows[-1] if rows else {},
    }


def _write_curve(path: Path, rows: list[dict]) -> None:
    """Columns: iteration first, then every logged key in name order."""
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k != "iteration", k))
    curves.write_csv(path, rows, keys)


def plot_curve(rows: list[dict], path: Path) -> None:
    """Reward per step, episode length and speed-tracking error against the iteration."""
    panels = [
        curves.Panel("reward per step", (("reward_per_step", ""),)),
        curves.Panel("episode length (s)", (("metrics_episode_s", ""),)),
        curves.Panel("speed tracking error (m/s)", (("metrics_tracking_error", ""),)),
    ]
    curves.plot(path, rows, "iteration", panels)
