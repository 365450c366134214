import csv

import numpy as np
import pytest
import torch

from biro_model.contract import STATE_SLICES
from rl_teacher import rewards
from rl_teacher.config import RewardParams, RLEnvConfig
from rl_teacher.vec_env import BoltVecEnv

SMALL = RLEnvConfig(num_envs=8, episode_s=0.3)


def test_vec_env_honours_the_rsl_rl_contract():
    env = BoltVecEnv(SMALL, seed=0)
    obs = env.get_observations()
    assert obs["policy"].shape == (8, 150) and obs["privileged"].shape[0] == 8
    assert env.num_actions == 6 and env.max_episode_length == 15
    saw_timeout = False
    for _ in range(20):
        obs, reward, dones, extras = env.step(torch.zeros(8, 6))
        assert reward.shape == (8,) and dones.shape == (8,) and "time_outs" in extras
        time_outs = extras["time_outs"].bool()
        assert torch.all(dones[time_outs] == 1)  # a time-out is a done, flagged for bootstrapping
        if time_outs.any():
            saw_timeout = True
            done = time_outs.numpy()
            assert np.all(env.episode_length_buf.numpy()[done] == 0)  # reset in the same step
            history = obs["policy"].numpy()[done].reshape(-1, 5, 30)
            np.testing.assert_array_equal(history[:, 0], history[:, -1])
            assert any(k.startswith("/reward/") for k in extras["log"])
    assert saw_timeout


def _inputs(**overrides):
    n = 2
    states = np.zeros((n, 30))
    states[:, STATE_SLICES["projected_grav"]] = [0, 0, -1]
    info = {
        "base_lin_vel_world": np.zeros((n, 3)),
        "base_pos": np.tile([0, 0, 0.31], (n, 1)),
        "terrain_height": np.zeros(n),
        "joint_torque": np.zeros((n, 6)),
        "foot_contact": np.ones((n, 2), bool),
        "foot_pos": np.array([[[0, 0.05, 0], [0, -0.05, 0]]] * n),
        "base_quat": np.tile([1.0, 0, 0, 0], (n, 1)),
    }
    base = dict(
        states=states,
        raw_action=np.zeros((n, 6)),
        prev_raw_action=np.zeros((n, 6)),
        info=info,
        first_contact=np.zeros((n, 2), bool),
        air_time=np.zeros((n, 2)),
        foot_vel=np.zeros((n, 2, 3)),
        foot_clearance=np.zeros((n, 2)),
        joint_pos=np.zeros((n, 6)),
        joint_lower=-np.ones(6),
        joint_upper=np.ones(6),
        default_joint_pos=np.zeros(6),
        terrain_rate=np.zeros(n),
        terminated=np.zeros(n, bool),
        params=RewardParams(),
    )
    base.update(overrides)
    return rewards.RewardInputs(**base)


def test_reward_terms_on_hand_made_states():
    x = _inputs()
    x.states[0, STATE_SLICES["base_lin_vel"]] = [1.0, 0, 0]
    x.states[:, STATE_SLICES["command"]] = [1.0, 0, 0]
    tracking = rewards.tracking_lin_vel(x)
    assert tracking[0] == pytest.approx(1.0) and tracking[1] == pytest.approx(np.exp(-1 / 0.15))
    assert np.all(rewards.orientation(x) == 0)
    x.states[1, STATE_SLICES["projected_grav"]] = [0.6, 0, -0.8]
    assert rewards.orientation(x)[1] == pytest.approx(0.36)
    # Touchdown after 0.35 s in the air: reward 0.35 - 0.25 on that foot when commanded to move.
    x = _inputs(first_contact=np.array([[True, False], [False, False]]), air_time=np.full((2, 2), 0.35))
    x.states[:, STATE_SLICES["command"]] = [0.5, 0, 0]
    np.testing.assert_allclose(rewards.feet_air_time(x), [0.1, 0.0])
    # Single stance: exactly one foot on the ground.
    x.info["foot_contact"] = np.array([[True, False], [True, True]])
    np.testing.assert_array_equal(rewards.single_stance(x), [1.0, 0.0])
    # Crossed feet (left foot right of the right foot) are penalised by the overlap.
    x.info["foot_pos"] = np.array([[[0, -0.02, 0], [0, 0.02, 0]], [[0, 0.05, 0], [0, -0.05, 0]]])
    np.testing.assert_allclose(rewards.feet_crossing(x), [0.06 + 0.04, 0.0])
    # Joint limits: beyond 90 % of the half range.
    x = _inputs(joint_pos=np.array([[0.95, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0]]))
    np.testing.assert_allclose(rewards.joint_limits(x), [0.05, 0.0])
    # Walking up a slope is not vertical bouncing.
    x = _inputs(terrain_rate=np.array([0.2, 0.0]))
    x.info["base_lin_vel_world"][:, 2] = 0.2
    np.testing.assert_allclose(rewards.lin_vel_z(x), [0.0, 0.04])
    # Clearance: a foot moving forward at 2 m/s 3 cm up (target 8 cm) costs 2 x 0.05; a foot as
    # high as the target, or one not moving horizontally (lifting straight up), costs nothing.
    vel = np.array([[[2.0, 0, 0], [0, 0, 1.0]], [[2.0, 0, 0], [0, 0, 0]]])
    x = _inputs(foot_vel=vel, foot_clearance=np.array([[0.03, 0.01], [0.09, 0.0]]))
    np.testing.assert_allclose(rewards.feet_clearance(x), [0.1, 0.0])


def test_foot_clearance_is_measured_over_the_ground_under_each_foot():
    # On a 10.2 deg slope the ground under a foot is not the ground under the base.
    env = BoltVecEnv(RLEnvConfig(num_envs=2, terrains=(("slope:deg=10.2", 1.0),)), seed=0)
    env.step(torch.zeros(2, 6))
    info, terrain = env._info, env.groups[0].scene.terrain
    feet = info["foot_pos"]
    under = terrain.height_at(feet[..., 0].ravel(), feet[..., 1].ravel()).reshape(2, 2)
    np.testing.assert_allclose(info["foot_clearance"], feet[..., 2] - under)
    assert np.all(np.abs(info["foot_clearance"]) < 0.03)  # standing: the foot spheres are on the ground


def test_reward_overrides_name_the_bad_entry():
    from biro_model.errors import ConfigError
    from rl_teacher.config import RewardScales, with_floats

    scales = with_floats(RewardScales(), "feet_clearance=-4, feet_slip=-0.1", "--reward")
    assert scales.feet_clearance == -4.0 and scales.feet_slip == -0.1 and scales.termination == -20.0
    with pytest.raises(ConfigError, match=r"--reward: unknown key 'feet_clerance'.*feet_clearance"):
        with_floats(RewardScales(), "feet_clerance=-4", "--reward")
    with pytest.raises(ConfigError, match="expected a number, found 'x'"):
        with_floats(RewardScales(), "feet_slip=x", "--reward")


def test_total_reward_clips_at_zero_before_the_termination_penalty():
    x = _inputs(terminated=np.array([True, False]))
    x.info["joint_torque"][:] = 2.0
    total, parts = rewards.total_reward(x, {"torques": -1.0, "termination": -10.0}, dt=0.02)
    np.testing.assert_allclose(total, [-0.2, 0.0])
    np.testing.assert_allclose(parts["torques"], [-0.48, -0.48])


def test_two_iteration_training_smoke(tmp_path):
    from dataclasses import replace

    from tensorboard_events import tensorboard_scalars

    from rl_teacher.config import PPOConfig
    from rl_teacher.train import TrainConfig, train

    ppo = replace(PPOConfig(), num_steps_per_env=8, actor_hidden=(32, 32), critic_hidden=(32, 32))
    env = replace(SMALL, num_envs=16, randomisation_ramp=1)  # iteration 0 without, 1 with the randomisation
    board = tmp_path / "tensorboard"
    config = TrainConfig(iterations=2, out_dir=str(tmp_path), save_every=1, env=env, ppo=ppo, tensorboard=str(board))
    summary = train(config, progress=False)
    assert summary["iterations"] == 2 and (tmp_path / "latest.pt").exists() and (tmp_path / "curve.png").exists()
    state = torch.load(tmp_path / "latest.pt", weights_only=True)
    assert state["iteration"] == 1
    assert summary["final"]["load_avg"] >= 0.0  # each row says whether another job shared the cores
    resumed = train(replace(config, iterations=3, resume=str(tmp_path / "latest.pt")), progress=False)
    assert resumed["final"]["iteration"] == 2
    # TensorBoard has the losses and every reward term per iteration, the resumed run's after the first's.
    scalars = tensorboard_scalars(board)
    assert {"loss/value", "loss/surrogate", "reward/tracking_lin_vel", "reward/per_step"} <= set(scalars)
    assert [step for step, _ in scalars["loss/value"]] == [0, 1, 2]
    tracking = dict(scalars["reward/tracking_lin_vel"])  # logged once episodes end (iteration 1 here)
    assert tracking[1] == pytest.approx(summary["final"]["reward_tracking_lin_vel"], rel=1e-6)
    # Resumed into another folder, the curve goes on from the first run's.
    elsewhere = tmp_path / "fine_tune"
    train(replace(config, iterations=4, resume=str(tmp_path / "latest.pt"), out_dir=str(elsewhere)), progress=False)
    with (elsewhere / "curve.csv").open() as f:
        assert [int(r["iteration"]) for r in csv.DictReader(f)] == [0, 1, 2, 3]
    # Shipped, it names no machine's path (rl-train recorded its absolute --out) and still resumes.
    from eval.ship import ship_rl

    shipped = ship_rl(tmp_path / "latest.pt", tmp_path / "shipped", "birodiff rl-train ...")
    recorded = (shipped / "manifest.json").read_text() + torch.load(shipped / "policy.pt", weights_only=True)[
        "config_json"
    ]
    assert str(tmp_path) not in recorded
    again = train(
        replace(config, iterations=4, resume=str(shipped / "policy.pt"), out_dir=str(tmp_path / "again")),
        progress=False,
    )
    assert again["final"]["iteration"] == 3


@pytest.mark.closed_loop
def test_shipped_checkpoint_walks_5_s_on_flat():
    from eval.evaluate import EvalConfig, run_cell
    from rl_teacher.policy import RLController

    episodes = run_cell(RLController(), "flat", 0.3, EvalConfig(episodes=2, duration=5.0))
    assert all(e["survived"] for e in episodes)
    assert all(e["distance_m"] > 0.5 for e in episodes)  # it walks (ramping up to 0.3 m/s), not stands


@pytest.mark.closed_loop
def test_shipped_checkpoint_walks_on_a_flat_heightfield_as_on_the_plane():
    # A heightfield makes several contacts per foot where the plane makes one; with soft contacts
    # this made the ground several times stiffer and the plane-trained teacher fell within 1.4 s.
    from eval.evaluate import EvalConfig, run_cell
    from rl_teacher.policy import RLController

    episodes = run_cell(RLController(), "rough:amp=0", 0.3, EvalConfig(episodes=2, duration=5.0))
    assert all(e["survived"] for e in episodes)
    assert all(e["distance_m"] > 0.5 for e in episodes)


@pytest.mark.closed_loop
def test_shipped_checkpoint_climbs_steps_at_1_m_s():
    # Steps are unseen in its training (flat and slopes); its swing-clearance term lets it clear the
    # 3 cm risers at 1 m/s, where the teacher without it fell within 3-5 s (README).
    from eval.evaluate import EvalConfig, run_cell
    from rl_teacher.policy import RLController

    episodes = run_cell(RLController(), "steps", 1.0, EvalConfig(episodes=2, duration=12.0))
    assert all(e["survived"] for e in episodes)
    assert all(e["distance_m"] > 8.0 for e in episodes)  # it climbs ~27 stairs, not stands at the first


def test_reward_kinematics_come_from_pinocchio_and_match_the_physics():
    """Every robot's feet, the robots reset in the last step included (their kinematics run again)."""
    env = BoltVecEnv(SMALL, seed=0)
    for _ in range(15):  # episodes of 0.3 s: every robot is reset at step 15
        _, _, done, _ = env.step(torch.randn(8, 6) * 0.3)
    assert done.all()
    import mujoco

    scene = env.groups[0].scene
    data = mujoco.MjData(scene.model)
    for i in range(env.groups[0].num_envs):  # MuJoCo's own kinematics at the same states
        data.qpos[:] = env._info["qpos"][i]
        mujoco.mj_kinematics(scene.model, data)
        sites = [data.site_xpos[scene.model.site(f"{f}_site").id] for f in scene.robot.foot_frames]
        np.testing.assert_allclose(env._info["foot_pos"][i], sites, atol=1e-9)


def test_same_seed_gives_the_same_teacher(tmp_path):
    """The teacher recipe is reproducible: two short trainings with one seed give equal weights."""
    from dataclasses import replace

    from rl_teacher.config import PPOConfig
    from rl_teacher.train import TrainConfig, train

    ppo = replace(PPOConfig(), num_steps_per_env=8, actor_hidden=(32, 32), critic_hidden=(32, 32))
    env = replace(SMALL, num_envs=16, randomisation_ramp=1)  # iteration 0 without, 1 with the randomisation
    states = []
    for name in ("a", "b"):
        train(TrainConfig(iterations=2, out_dir=str(tmp_path / name), save_every=1, env=env, ppo=ppo), progress=False)
        states.append(torch.load(tmp_path / name / "latest.pt", weights_only=True)["actor"])
    for key in states[0]:
        torch.testing.assert_close(states[0][key], states[1][key], rtol=0, atol=0)


def test_teacher_randomisation_is_bolts_field_recipe():
    from rl_teacher.config import RLEnvConfig

    perturb = RLEnvConfig().perturb
    assert perturb.friction == (0.4, 1.5) and perturb.delay_bounds() == (0, 2) and perturb.obs_noise == 1.0
    assert perturb.mass == pytest.approx((-0.123, 0.123))  # +-20% of the 0.614 kg base
    terrains = {spec.split(":")[0] for spec, _ in RLEnvConfig().terrains}
    assert terrains == {"flat", "slope"}  # rough, steps and discrete terrain stay unseen


def test_randomisation_ramps_in_over_the_configured_iterations(tmp_path):
    from biro_model.errors import ConfigError
    from rl_teacher.config import PPOConfig
    from rl_teacher.train import TrainConfig, train

    assert RLEnvConfig(randomisation_ramp=0).randomisation_strength(0) == 1.0
    ramp = RLEnvConfig(randomisation_ramp=4)
    assert [ramp.randomisation_strength(i) for i in (0, 1, 4, 9)] == [0.0, 0.25, 1.0, 1.0]
    with pytest.raises(ConfigError, match="randomisation_ramp"):
        RLEnvConfig(randomisation_ramp=-1)
    env = RLEnvConfig(num_envs=8, randomisation_ramp=2)
    ppo = PPOConfig(actor_hidden=(16,), critic_hidden=(16,), num_steps_per_env=4)
    train(TrainConfig(iterations=3, out_dir=str(tmp_path), save_every=1, env=env, ppo=ppo), progress=False)
    with (tmp_path / "curve.csv").open() as f:
        assert [float(r["randomisation_strength"]) for r in csv.DictReader(f)] == [0.0, 0.5, 1.0]
