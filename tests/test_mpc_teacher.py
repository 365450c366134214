import numpy as np
import pinocchio as pin
import pytest

from biro_model.pinocchio_model import build_pinocchio
from biro_model.robot_config import RobotConfig
from eval.evaluate import EvalConfig, run_cell
from mpc_teacher.config import MPCConfig
from mpc_teacher.controller import MPCController
from mpc_teacher.step_planner import GRAVITY, StepPlanner
from mpc_teacher.whole_body import WholeBody


def test_pendulum_parameter_comes_from_pinocchio():
    controller = MPCController()
    robot = build_pinocchio(RobotConfig())
    q = robot.neutral()
    height = robot.center_of_mass(q)[2] - robot.foot_positions(q)[:, 2].min()
    assert controller.planner.omega == pytest.approx(np.sqrt(GRAVITY / height), rel=1e-12)


def test_step_qp_from_standing_converges_with_sane_outputs():
    planner = StepPlanner(MPCConfig(), com_height=0.30)
    # Walking forward: the DCM is ahead of the stance foot (at rest it sits on it, and the LIP's
    # answer is a small step back that lets the robot fall forward into the gait).
    plan = planner.plan(np.array([0.08, 0.05]), t=0.0, speed=0.5, lateral_sign=1.0)
    assert plan.success and planner.failures == 0
    assert 0.0 < plan.foot[0] <= MPCConfig().max_step_length  # steps forward
    assert MPCConfig().min_step_lateral <= plan.foot[1] <= MPCConfig().max_step_lateral  # to its own side
    assert MPCConfig().step_time_min - 1e-9 <= plan.duration <= MPCConfig().step_time_max + 1e-9
    # The DCM equality holds: p + b = xi e^{-omega t} tau (t = 0).
    tau = np.exp(planner.omega * plan.duration)
    np.testing.assert_allclose(plan.foot + plan.offset, np.array([0.08, 0.05]) * tau, atol=1e-6)


def test_step_qp_failure_falls_back_safely_and_is_counted():
    planner = StepPlanner(MPCConfig(), com_height=0.30)
    plan = planner.plan(np.array([np.nan, 0.0]), t=0.0, speed=0.5, lateral_sign=1.0)
    assert not plan.success and planner.failures == 1
    assert np.all(np.isfinite(plan.foot)) and plan.duration > 0


def test_whole_body_qp_obeys_pinocchio_dynamics():
    robot = build_pinocchio(RobotConfig())
    body = WholeBody(robot, MPCConfig())
    rng = np.random.default_rng(0)
    q = robot.neutral()
    q[2] = 0.34
    v = rng.normal(0, 0.2, 12)
    swing_ref = (robot.foot_positions(q)[0] + [0.05, 0.0, 0.03], np.zeros(3), np.zeros(3))
    result = body.solve(q, v, [1], 0, swing_ref, 0.31, np.eye(3))
    assert result.success
    # RNEA(q, v, qdd) = S^T tau + J_c^T f, checked with Pinocchio's own functions.
    pin.computeJointJacobians(robot.model, robot.data, q)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    jac = pin.getFrameJacobian(robot.model, robot.data, robot.foot_frame_ids[1], pin.LOCAL_WORLD_ALIGNED)[:3]
    generalised = pin.rnea(robot.model, robot.data, q, v, result.qdd)
    actuation = np.concatenate([np.zeros(6), result.tau])
    np.testing.assert_allclose(generalised, actuation + jac.T @ result.forces, atol=1e-6)
    assert result.forces[2] >= MPCConfig().min_normal_force - 1e-9
    assert np.all(np.abs(result.tau) <= np.asarray(RobotConfig().torque_limit) + 1e-6)


def test_whole_body_failure_path_runs():
    robot = build_pinocchio(RobotConfig())
    body = WholeBody(robot, MPCConfig(min_normal_force=1e4))  # 10 kN through 2.7 N m joints: infeasible
    q = robot.neutral()
    result = body.solve(q, np.zeros(12), [1], 0, (np.zeros(3), np.zeros(3), np.zeros(3)), 0.31, np.eye(3))
    assert not result.success and body.failures == 1 and np.all(np.isfinite(result.tau))


@pytest.mark.closed_loop
def test_mpc_walks_5_s_on_flat_at_0_3():
    controller = MPCController()
    episodes = run_cell(controller, "flat", 0.3, EvalConfig(episodes=2, duration=5.0))
    assert all(e["survived"] for e in episodes)
    assert all(e["distance_m"] > 0.7 for e in episodes)
    stats = controller.statistics()
    assert stats["step_qp_failures"] == 0 and stats["wbc_qp_failures"] == 0 and stats["step_qp_solves"] >= 500


@pytest.mark.closed_loop
def test_controller_walks_up_the_steeper_training_slope_at_1_m_s():
    # The hardest training cell: the ramp starts 0.5 m ahead, reached after ~1.3 s; gains before
    # the search fell at 2.4 s here.
    episodes = run_cell(MPCController(2), "slope:deg=10.2", 1.0, EvalConfig(episodes=2, duration=8.0))
    assert all(e["survived"] for e in episodes)
    assert all(abs(e["speed_mean"] - 1.0) < 0.1 for e in episodes)


def test_ik_reaches_the_feet():
    robot = build_pinocchio(RobotConfig())
    body = WholeBody(robot, MPCConfig(ik_iterations=8))
    q = robot.neutral()
    q[2] = 0.34
    feet = robot.foot_positions(q) + np.array([[0.04, 0.01, 0.03], [-0.03, -0.01, 0.0]])
    joints = body.inverse_kinematics(q, q[:3], np.eye(3), feet)
    q2 = q.copy()
    q2[7:] = joints
    np.testing.assert_allclose(robot.foot_positions(q2), feet, atol=1e-4)


@pytest.mark.parametrize("foot", ["right", "left"])
def test_the_first_swing_foot_from_rest_is_the_configured_one(foot):
    from biro_model.data.io import Episode
    from biro_model.data.merge import first_swing
    from biro_model.walk_batch import BatchWalkEnv, WalkConfig

    env = BatchWalkEnv(WalkConfig(terrain="flat", episode_s=1.0), num_envs=2, seed=3)
    controller = MPCController(2, config=MPCConfig(first_swing=foot))
    controller.bind(env)
    env.set_command(np.array([0.3, 0.0, 0.0]))
    obs, info = env.reset(), env.info()
    controller.reset(np.arange(2))
    contact, time = [], []
    for _ in range(50):
        obs, *_ = env.step(controller.act(obs, info))
        info = env.info()
        contact.append(info["foot_contact"])
        time.append(np.full(2, info["time"][0]) - env.control_dt)  # time at the step's start
    contact, time = np.concatenate(np.stack(contact, axis=1)), np.concatenate(np.stack(time, axis=1))
    episodes = [Episode(i, 50 * i, 50, "mpc", "flat", 0.3, i) for i in range(2)]
    assert first_swing(contact, time, episodes)[foot] == 2


def test_first_swing_must_be_a_foot():
    from biro_model.errors import ConfigError

    with pytest.raises(ConfigError, match="first_swing"):
        MPCConfig(first_swing="both")


@pytest.mark.parametrize("given", ["foot", "dataset"])
def test_mpc_demos_first_swing_flag_sets_the_recorded_start_foot(given, tmp_path):
    from biro_model.data.io import DatasetReader
    from biro_model.data.merge import first_swing, first_swing_of
    from biro_model.data.synthetic import synthetic_dataset
    from eval.cli import main

    out = tmp_path / "mpc.h5"
    argv = ["mpc-demos", "--terrains", "flat", "--speeds", "0.3", "--steps", "100", "--episode-s", "1.5"]
    if given == "foot":
        start = ["--first-swing", "right"]
    else:  # the foot another dataset's episodes lift first (the RL demos', as make data does)
        rl = synthetic_dataset(tmp_path / "rl.h5", 900, "rl", 0, episode_steps=300)
        assert first_swing_of(rl) == "right" != MPCConfig().first_swing
        start = ["--first-swing-of", str(rl)]
    assert main([*argv, "--envs", "2", "--workers", "1", *start, "--out", str(out), "--json"]) == 0
    with DatasetReader(out) as data:
        counts = first_swing(data.read("foot_contact"), data.read("time"), data.episodes())
        assert counts["right"] == len(data.episodes()) > 0
        assert data.metadata["source"]["config"]["first_swing"] == "right"  # the recording says how it was made
