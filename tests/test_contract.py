import itertools

import numpy as np

from biro_model.contract import (
    HISTORY,
    OBS_DIM,
    STATE_DIM,
    STATE_SLICES,
    ControlRate,
    ObservationHistory,
    histories_from_episode,
    state_layout,
)
from biro_model.conventions import mujoco_to_pinocchio, pinocchio_to_mujoco
from biro_model.walk_batch import BatchWalkEnv, WalkConfig


def test_layout_is_contiguous_and_complete():
    assert STATE_DIM == 30 and OBS_DIM == 150 and HISTORY == 5
    layout = state_layout()
    assert layout[0]["start"] == 0 and layout[-1]["stop"] == 30
    assert all(a["stop"] == b["start"] for a, b in itertools.pairwise(layout))
    assert [f["name"] for f in layout][:3] == ["base_lin_vel", "base_ang_vel", "projected_grav"]


def test_standing_still_gravity_and_padding():
    env = BatchWalkEnv(WalkConfig(reset_joint_noise=0.0), num_envs=2, backend="serial")
    obs = env.reset()
    assert obs.shape == (2, OBS_DIM)
    first = obs.reshape(2, HISTORY, STATE_DIM)
    np.testing.assert_allclose(first[:, :, STATE_SLICES["projected_grav"]], [[[0, 0, -1]] * HISTORY] * 2, atol=1e-12)
    np.testing.assert_array_equal(first[:, 0], first[:, -1])  # padded with the first state
    np.testing.assert_allclose(first[:, 0, STATE_SLICES["command"]], [[0.3, 0, 0]] * 2)
    np.testing.assert_allclose(first[:, 0, STATE_SLICES["joint_pos"]], 0.0, atol=1e-12)


def test_base_velocity_is_the_finite_difference_of_the_base_pose():
    # One physics step per control step: the integrator's new position is p + dt * v_new exactly.
    rate = ControlRate(control_hz=200.0, physics_dt=0.005)
    env = BatchWalkEnv(WalkConfig(rate=rate), num_envs=1, backend="serial")
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(30):
        before = env.physics.qpos[0, :3].copy()
        _, terminated, _, info = env.step(env.default_joint_pos[None] + rng.normal(0, 0.2, (1, 6)))
        if terminated[0]:
            break
        velocity_world = (info["base_pos"][0] - before) / rate.physics_dt
        _, v = mujoco_to_pinocchio(env.physics.qpos[0], env.physics.qvel[0])
        np.testing.assert_allclose(info["base_lin_vel_world"][0], velocity_world, atol=1e-9)
        np.testing.assert_allclose(info["state"][0, STATE_SLICES["base_lin_vel"]], v[0:3], atol=1e-12)


def test_conventions_round_trip_against_pinocchio():
    import pinocchio as pin

    rng = np.random.default_rng(0)
    quat = rng.normal(size=4)
    qpos = np.concatenate([rng.normal(size=3), quat / np.linalg.norm(quat), rng.normal(size=6)])
    qvel = rng.normal(size=12)
    q, v = mujoco_to_pinocchio(qpos, qvel)
    rot = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()  # Eigen order (w, x, y, z)
    np.testing.assert_allclose(v[0:3], rot.T @ qvel[0:3], atol=1e-12)
    back = pinocchio_to_mujoco(q, v)
    np.testing.assert_allclose(back[0], qpos, atol=1e-12)
    np.testing.assert_allclose(back[1], qvel, atol=1e-12)


def test_history_never_crosses_an_episode_start():
    history = ObservationHistory(1)
    states = np.arange(7 * STATE_DIM, dtype=float).reshape(7, STATE_DIM)
    history.reset(np.array([0]), states[:1])
    seen = [history.observations()[0]]
    for s in states[1:]:
        history.push(s[None])
        seen.append(history.observations()[0])
    np.testing.assert_array_equal(np.array(seen), histories_from_episode(states))
    np.testing.assert_array_equal(seen[1].reshape(HISTORY, STATE_DIM)[:4], np.repeat(states[:1], 4, axis=0))
