from dataclasses import replace

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import biro_model  # noqa: F401 (registers BiRoWalk-v0)
from biro_model.errors import ConfigError
from biro_model.perturbations import parse_perturbations
from biro_model.walk_batch import FALL_CAUSES, BatchWalkEnv, WalkConfig


def test_gymnasium_checker_passes():
    env = gymnasium.make("BiRoWalk-v0", terrain="slope:deg=10.2", command=(1.0, 0.0, 0.0), seed=0)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.shape == (150,) and obs.dtype == np.float32
    for key in ("base_pos", "base_quat", "base_lin_vel", "foot_contact", "joint_torque", "terrain_height"):
        assert key in info
    np.testing.assert_allclose(obs[9:12], [1.0, 0.0, 0.0])  # the command


@pytest.mark.parametrize("terrain", ["flat", "rough"])
def test_batch_equals_single_envs(terrain):
    perturb = parse_perturbations("friction=0.5:1.25,mass=-0.1:0.2,push=0.5,push_every=0.3,obs_noise=1,delay=1")
    config = WalkConfig(terrain=terrain, perturb=perturb)
    batch = BatchWalkEnv(config, num_envs=3, seed=7)
    singles = [BatchWalkEnv(config, num_envs=1, seed=7 + i, backend="serial") for i in range(3)]
    np.testing.assert_array_equal(batch.reset(), np.concatenate([s.reset() for s in singles]))
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(120):
        actions = batch.default_joint_pos + rng.normal(0, 0.3, (3, 6))
        obs, terminated, _truncated, _info = batch.step(actions)
        results = [s.step(actions[i : i + 1]) for i, s in enumerate(singles)]
        np.testing.assert_array_equal(obs, np.concatenate([r[0] for r in results]))
        np.testing.assert_array_equal(terminated, np.concatenate([r[1] for r in results]))
        resets += terminated.sum()
    assert resets > 0  # the comparison crossed same-step resets


def test_fall_is_terminated_with_its_cause_and_reset_in_the_same_step():
    env = BatchWalkEnv(WalkConfig(), num_envs=2, seed=0)
    env.reset()
    fell_at = {}
    for step in range(100):
        obs, terminated, _truncated, info = env.step(np.tile(env.default_joint_pos, (2, 1)))
        for k, i in enumerate(info["done_ids"]):
            if i in fell_at:
                continue
            fell_at[i] = step * env.control_dt
            assert terminated[i] and FALL_CAUSES[info["fall_cause"][i]] in ("base_low", "tilt", "body_contact")
            assert env.episode_step[i] == 0  # reset in the same step
            history = obs[i].reshape(5, 30)
            np.testing.assert_array_equal(history[0], history[-1])  # a fresh, padded history
            assert not np.array_equal(info["final_observation"][k], obs[i])
    assert sorted(fell_at) == [0, 1] and max(fell_at.values()) < 2.0  # point feet: no standing without control


def test_truncation_at_the_time_limit():
    env = BatchWalkEnv(replace(WalkConfig(), episode_s=0.2), num_envs=1, seed=0)
    env.reset()
    flags = [env.step(env.default_joint_pos[None])[2][0] for _ in range(10)]
    assert flags == [False] * 9 + [True]


def test_bad_actions_are_refused():
    env = BatchWalkEnv(WalkConfig(), num_envs=2)
    env.reset()
    with pytest.raises(ConfigError, match="shape"):
        env.step(np.zeros((3, 6)))
    with pytest.raises(ConfigError, match="NaN"):
        env.step(np.full((2, 6), np.nan))


def test_bad_perturbation_names_the_key():
    with pytest.raises(ConfigError, match="wind"):
        parse_perturbations("wind=3")
    with pytest.raises(ConfigError, match="friction"):
        parse_perturbations("friction=1.2:0.5")


def test_action_delay_executes_the_previous_action():
    env = BatchWalkEnv(WalkConfig(perturb=parse_perturbations("delay=1")), num_envs=1)
    env.reset()
    first = env.default_joint_pos + 0.1
    env.step(first[None])
    np.testing.assert_allclose(env.physics.ctrl[0], env.default_joint_pos)
    env.step((first + 0.1)[None])
    np.testing.assert_allclose(env.physics.ctrl[0], first)


def test_action_delay_range_draws_each_robots_delay_per_episode():
    perturb = parse_perturbations("delay=0:2")
    assert perturb.delay_bounds() == (0, 2)
    env = BatchWalkEnv(WalkConfig(perturb=perturb), num_envs=12, seed=3)
    env.reset()
    assert set(env.delay.tolist()) <= {0, 1, 2} and len(set(env.delay.tolist())) > 1
    targets = [env.default_joint_pos + 0.05 * (k + 1) for k in range(3)]
    for target in targets:
        env.step(np.tile(target, (12, 1)))
    executed = env.physics.ctrl[:, env.index.actuators]
    for i, delay in enumerate(env.delay):
        np.testing.assert_allclose(executed[i], targets[2 - delay])  # the action `delay` steps old
    with pytest.raises(ConfigError, match="delay"):
        parse_perturbations("delay=2:1")


def test_info_reports_the_robot_each_episode_drew_and_a_reset_draws_anew():
    perturb = parse_perturbations("friction=0.4:1.5,mass=-0.1:0.2,delay=0:2")
    env = BatchWalkEnv(WalkConfig(perturb=perturb), num_envs=3, seed=5)
    env.reset()
    info = env.info()
    assert np.all((info["friction"] >= 0.4) & (info["friction"] <= 1.5))
    assert np.all((info["mass_offset_kg"] >= -0.1) & (info["mass_offset_kg"] <= 0.2))
    np.testing.assert_array_equal(info["delay_steps"], env.delay)
    # What the physics simulates: the base mass and the terrain's friction of each robot.
    np.testing.assert_allclose(env.physics._mass[:, env.index.base_body] - env.base_mass, info["mass_offset_kg"])
    np.testing.assert_allclose(env.physics._friction[:, env.terrain_geoms[0], 0], info["friction"])
    env.reset(np.array([1]))
    again = env.info()
    assert again["friction"][0] == info["friction"][0] and again["friction"][1] != info["friction"][1]
    clean = BatchWalkEnv(WalkConfig(), num_envs=2)
    info = clean.info()  # not randomised: the model's friction, no mass offset, no delay
    np.testing.assert_array_equal(info["friction"], clean.scene.model.geom_friction[clean.terrain_geoms[0], 0])
    assert not info["mass_offset_kg"].any() and not info["delay_steps"].any()


def test_the_last_push_is_reported_and_an_episode_that_falls_after_it_records_it():
    from biro_model.episodes import EpisodeMetrics, run_episodes
    from eval.controllers import StandController

    walk = WalkConfig(episode_s=3.0, perturb=parse_perturbations("push=0.5,push_every=0.2"))
    env = BatchWalkEnv(walk, num_envs=2, seed=1)
    metrics = EpisodeMetrics(env, walk.episode_s, speed=0.3, warmup_s=0.0)
    run_episodes(env, StandController(), 0.3, metrics)
    for e in metrics.episodes():  # standing still, the robot falls within 2 s, pushed every 0.2 s
        assert not e["survived"]
        push = e["push_before_fall"]
        assert 0 <= push["s_before_fall"] <= 0.2 + 1e-9 and max(map(abs, push["kick_mps"])) <= 0.5
        assert any(push["kick_mps"])


def test_perturbations_scale_toward_none():
    perturb = parse_perturbations("friction=0.4:1.5,mass=-0.1:0.2,push=0.5,push_every=7,obs_noise=1,delay=0:2")
    assert perturb.scaled(1.0, nominal_friction=1.0) == perturb
    half = perturb.scaled(0.5, nominal_friction=1.0)
    assert half.friction == pytest.approx((0.7, 1.25)) and half.mass == pytest.approx((-0.05, 0.1))
    assert (half.push, half.push_every, half.obs_noise, half.delay_bounds()) == (0.25, 7.0, 0.5, (0, 1))
    none = perturb.scaled(0.0, nominal_friction=1.0)
    assert none.friction == (1.0, 1.0) and none.mass == (0.0, 0.0) and none.delay_bounds() == (0, 0)
    with pytest.raises(ConfigError, match="strength"):
        perturb.scaled(1.5, nominal_friction=1.0)


def test_perturbation_strength_zero_walks_as_the_clean_env_and_one_restores_them():
    from rl_teacher.config import TEACHER_RANDOMISATION

    clean = BatchWalkEnv(WalkConfig(terrain="slope:deg=5.7"), num_envs=3, seed=4)
    ramped = BatchWalkEnv(WalkConfig(terrain="slope:deg=5.7", perturb=TEACHER_RANDOMISATION), num_envs=3, seed=4)
    ramped.set_perturbation_strength(0.0)
    obs_clean, obs_ramped = clean.reset(), ramped.reset()
    np.testing.assert_array_equal(obs_clean, obs_ramped)
    assert ramped.delay.tolist() == [0, 0, 0]
    targets = np.tile(clean.default_joint_pos, (3, 1))
    for _ in range(20):  # 0.4 s standing, before the robots sag and fall (no reset in between)
        obs_clean, fell, *_ = clean.step(targets)
        obs_ramped, *_ = ramped.step(targets)
        assert not fell.any()
    np.testing.assert_array_equal(obs_clean, obs_ramped)
    ramped.set_perturbation_strength(1.0)
    obs_noisy, *_ = ramped.step(targets)
    assert not np.allclose(obs_noisy, ramped.clean_observations())  # the noise is back at once
    ramped.reset()
    assert set(ramped.delay.tolist()) <= {0, 1, 2}
