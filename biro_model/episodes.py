"""The one rollout loop: N robots walk one episode each under the operator's command.

Evaluation, demo recording (teachers and DAgger rounds) and the start-up check all run their
episodes through ``run_episodes`` with their own per-step callback; none re-implements the loop.

Per episode: the command starts at rest (the operator ramps the forward speed up, steering back to
heading 0 and the lane's centre line), the env and the controller are reset, and every control step
the policy acts on the observations, the env steps, and the callback sees the ``Transition``. A robot
that falls is dead for the rest of the batch (the env resets it, its later steps are not the
episode's); the batch ends when every robot is dead or the time limit truncates the survivors.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from biro_model.contract import STATE_SLICES
from biro_model.controller import Controller
from biro_model.operator import steer_command
from biro_model.walk_batch import FALL_CAUSES, BatchWalkEnv, WalkConfig

Policy = Callable[[np.ndarray, dict], np.ndarray]


@dataclass
class Transition:
    """One control step of a batch. Arrays are (N, ...) over all robots; ``alive`` says which are
    still in their first episode before the step, ``live`` after it (``alive & ~terminated``)."""

    step: int  # control step index, 0-based
    observations: np.ndarray  # (N, 150) what the policy saw
    states: np.ndarray  # (N, 30) clean contract states before the step
    info: dict  # env.info() before the step
    actions: np.ndarray  # (N, 6) rad, the targets sent to the env (before its joint-limit clip)
    terminated: np.ndarray  # (N,) fell in this step
    truncated: np.ndarray  # (N,) reached the time limit in this step
    step_info: dict  # the env's step info (after the step, before any same-step reset)
    alive: np.ndarray  # (N,) bool
    live: np.ndarray  # (N,) bool


def bind_controller(controller: Controller, env: BatchWalkEnv) -> None:
    """The protocol's optional hook: a controller that reads the env itself defines ``bind(env)``."""
    bind = getattr(controller, "bind", None)
    if bind is not None:
        bind(env)


def controller_statistics(controller: Controller) -> dict:
    """The protocol's optional hook ``statistics()`` (solver counts, timings); {} when absent."""
    statistics = getattr(controller, "statistics", None)
    return statistics() if statistics is not None else {}


def run_episodes(
    env: BatchWalkEnv,
    controller: Controller,
    speed: float,
    on_step: Callable[[Transition], None] | None = None,
    policy: Policy | None = None,
    reset_finished: bool = False,
) -> np.ndarray:
    """Run one episode per robot at forward ``speed`` (m/s); returns the final alive mask (N,).

    ``policy(observations, info) -> actions`` replaces ``controller.act`` where the executed action
    is not the controller's own (DART noise, DAgger mixing); ``controller`` is still the one reset.
    ``reset_finished`` also resets the controller for robots the env restarted (their later steps
    are not used; a stateful teacher then keeps its statistics clean)."""
    n = env.num_envs
    act = policy or controller.act
    env.set_command(np.array([0.0, 0.0, 0.0]))  # the operator ramps the speed up from rest
    obs = env.reset()
    controller.reset(np.arange(n))
    info = env.info()
    alive = np.ones(n, dtype=bool)
    for step in range(env.max_episode_steps):
        actions = act(obs, info)
        states = env.states.copy()
        next_obs, terminated, truncated, step_info = env.step(actions)
        live = alive & ~terminated
        if on_step is not None:
            on_step(Transition(step, obs, states, info, actions, terminated, truncated, step_info, alive, live))
        if reset_finished and np.any(terminated | truncated):
            controller.reset(step_info["done_ids"])
        obs, alive = next_obs, live
        info = env.info()
        env.set_command(
            steer_command(speed, info["base_quat"], time=(step + 1) * env.control_dt, lane_y=info["base_pos"][:, 1])
        )
        if not alive.any() or truncated.any():
            break
    return alive


class EpisodeMetrics:
    """A ``run_episodes`` callback measuring each robot's first episode: survival time (to a fall or
    the duration), distance along +x, mean forward speed (base frame) and mean |speed - command|
    over the live steps after ``warmup_s`` (the start-up transient), and the fall cause."""

    def __init__(self, env: BatchWalkEnv, duration: float, speed: float, warmup_s: float = 2.0, record: bool = False):
        n = env.num_envs
        self.dt, self.duration, self.speed = env.control_dt, duration, speed
        self.warm_steps = int(warmup_s / env.control_dt)
        self.survival = np.full(n, duration)
        self.cause = np.zeros(n, dtype=int)
        self.start_x, self.last_x = np.zeros(n), np.zeros(n)
        self.speed_sum, self.error_sum, self.counted = np.zeros(n), np.zeros(n), np.zeros(n)
        self.trajectory: list[np.ndarray] | None = [] if record else None  # (T, N, nq) qpos, NaN once dead
        self.robots: list[dict] = [{} for _ in range(n)]  # what each first episode drew (friction, mass, delay)
        self.push_before_fall: list[dict | None] = [None] * n  # the last push before a fall

    def __call__(self, t: Transition) -> None:
        if t.step == 0:
            self.start_x[:] = self.last_x[:] = t.info["base_pos"][:, 0]
            self.robots = drawn_robots(t.info)
        fell = t.terminated & t.alive
        self.survival[fell] = (t.step + 1) * self.dt
        self.cause[fell] = t.step_info["fall_cause"][fell]
        for i in np.flatnonzero(fell & np.any(t.step_info["last_push"] != 0, axis=1)):
            kick, when = t.step_info["last_push"][i], t.step_info["last_push_s"][i]
            self.push_before_fall[i] = {
                "kick_mps": [round(float(v), 6) for v in kick],  # world x, y velocity change
                "s_before_fall": round(float(self.survival[i] - when), 6),
            }
        if t.step >= self.warm_steps:
            vx = t.step_info["state"][:, STATE_SLICES["base_lin_vel"]][:, 0]  # forward velocity, base frame
            self.speed_sum += vx * t.live
            self.error_sum += np.abs(vx - self.speed) * t.live
            self.counted += t.live
        self.last_x[:] = np.where(t.live, t.step_info["base_pos"][:, 0], self.last_x)  # before any same-step reset
        if self.trajectory is not None:
            self.trajectory.append(np.where(t.live[:, None], t.step_info["qpos"], np.nan))

    def episodes(self) -> list[dict]:
        """Per robot: survival_s, survived, distance_m, speed_mean, speed_error_mean, fall_cause,
        robot (its ground friction, base mass offset and control steps of action delay: drawn where
        randomised, else the model's) and push_before_fall (the last push before a fall: its kick
        and how long before the fall; None without a fall or a push). A robot with no live step after
        the warm-up has no speed: speed_mean and its error are None."""
        rows = []
        for i in range(len(self.survival)):
            counted = self.counted[i]
            rows.append(
                {
                    "survival_s": float(self.survival[i]),
                    "survived": bool(self.cause[i] == 0),
                    "distance_m": float(self.last_x[i] - self.start_x[i]),
                    "speed_mean": float(self.speed_sum[i] / counted) if counted else None,
                    "speed_error_mean": float(self.error_sum[i] / counted) if counted else None,
                    "fall_cause": FALL_CAUSES[self.cause[i]] or "none",
                    "robot": self.robots[i],
                    "push_before_fall": self.push_before_fall[i],
                }
            )
        return rows


def drawn_robots(info: dict) -> list[dict]:
    """Per robot, the robot its episode walked with, from ``env.info()`` of the episode's first step."""
    return [
        {"friction": round(float(f), 6), "mass_offset_kg": round(float(m), 6), "delay_steps": int(d)}
        for f, m, d in zip(info["friction"], info["mass_offset_kg"], info["delay_steps"], strict=True)
    ]


def walk_cell(
    controller: Controller,
    walk: WalkConfig,
    robots: int,
    speed: float,
    seed: int = 0,
    warmup_s: float = 2.0,
    nthread: int = 0,
    record: bool = False,
) -> tuple[EpisodeMetrics, BatchWalkEnv]:
    """``robots`` robots (episode seeds seed .. seed + robots - 1) walk one episode of
    ``walk.episode_s`` at ``speed``; -> (their metrics, the env)."""
    env = BatchWalkEnv(walk, num_envs=robots, seed=seed, nthread=nthread)
    bind_controller(controller, env)
    metrics = EpisodeMetrics(env, walk.episode_s, speed, warmup_s, record)
    run_episodes(env, controller, speed, metrics)
    return metrics, env
