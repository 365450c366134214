"""The optimal-control teacher as a controller (the project's Controller interface).

Why it walks: Bolt has point feet, so foot placement and step timing are its only control
authority over the centre of mass. Every control step, the CasADi step QP (step_planner.py)
re-plans the next footstep and the step duration from the measured DCM so that the pendulum
converges to steady walking at the commanded speed; the whole-body QP (whole_body.py) holds the
base at its pitch and height over the terrain and drives the swing foot along a smooth arc to the
planned footstep; the resulting torques ride on Pinocchio IK joint angles into the joint targets.

Why it walks uphill at 1 m/s: the gains in config.py were found by a closed-loop search (the
algorithm of ``birodiff mpc-tune``, tuning.py) on the 10.2 deg, 5.7 deg and flat cells at 1 m/s.
With the hand-tuned gains the stance knee sat at its 2.7 N m limit and the base pitched forward
onto a swing foot still in the air. What changed: straighter stance legs (base 0.366 m over the
terrain), narrow steps (6 cm), softer DCM feedback in the step QP (the near dead-beat weights
alternated long and short steps uphill), and the swing leg's rate fed forward through the PD.
The search also leant the base back 4.5 deg; with the other gains, 0 and -2 deg walk the 1 m/s
slopes as well (4 x 25 s).

Privileged state it reads from ``info`` (documented, as a teacher may): ``qpos``/``qvel`` (the
full simulator state: base pose and velocity, joints), ``foot_contact`` (touchdown detection),
the command, and the terrain height map (``scene.terrain.height_at``) under the base and at the
footstep targets. It never reads the observation history.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from biro_model.conventions import mujoco_to_pinocchio
from biro_model.operator import heading
from biro_model.pinocchio_model import build_pinocchio
from biro_model.robot_config import RobotConfig
from biro_model.terrain import Terrain
from mpc_teacher.config import MPCConfig
from mpc_teacher.step_planner import StepPlanner
from mpc_teacher.whole_body import WholeBody

LEFT, RIGHT = 0, 1


@dataclass
class GaitState:
    swing: int = LEFT
    t: float = 0.0  # s into the current step
    lift_off: np.ndarray = field(default_factory=lambda: np.zeros(3))
    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    duration: float = 0.22
    steps: int = 0
    speed_bias: float = 0.0  # m/s, integral of the speed error (outer loop on the step planner)
    speed_filtered: float = 0.0
    speed_ref: float = 0.0  # m/s, the command behind an acceleration limit


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def swing_reference(state: GaitState, lead: float = 1.0):
    """Swing foot (position, velocity, acceleration, phase): a smoothstep from lift-off to the target
    in all three coordinates, timed to arrive at ``lead`` of the step (the soft joint PD lags its
    reference); the caller adds the height arc over it."""
    T = max(state.duration * lead, 1e-3)
    phase = min(state.t / T, 1.0)
    s = 3 * phase**2 - 2 * phase**3
    ds = (6 * phase - 6 * phase**2) / T
    dds = (6 - 12 * phase) / T**2
    delta = state.target - state.lift_off
    pos = state.lift_off + delta * s
    vel = delta * ds
    acc = delta * dds
    return pos, vel, acc, phase


class MPCController:
    name = "mpc"

    def __init__(
        self,
        num: int = 1,
        config: MPCConfig | None = None,
        robot: RobotConfig | None = None,
        terrain: Terrain | None = None,
        control_dt: float = 0.02,
    ):
        self.config = config or MPCConfig()
        self._pitch = pin.utils.rotate("y", math.radians(self.config.base_pitch_deg))  # desired base pitch
        self.robot_config = robot or RobotConfig()
        self.pin = build_pinocchio(self.robot_config)
        q = self.pin.neutral()
        com_height = float(self.pin.center_of_mass(q)[2] - self.pin.foot_positions(q)[:, 2].min())
        self.com_height = com_height
        self.planner = StepPlanner(self.config, com_height)
        self.body = WholeBody(self.pin, self.config)
        self.terrain = terrain
        self.control_dt = control_dt
        self.kp = np.asarray(self.robot_config.kp)
        self.kd = np.asarray(self.robot_config.kd)
        self.lower = np.asarray(self.robot_config.joint_lower)
        self.upper = np.asarray(self.robot_config.joint_upper)
        self.states = [GaitState() for _ in range(num)]
        self.stats: dict = {
            "step_solves": 0,
            "step_failures": 0,
            "wbc_solves": 0,
            "wbc_failures": 0,
            "step_ms": [],
            "solve_ms": [],
        }
        self._fresh = np.ones(num, dtype=bool)

    def bind(self, env) -> None:
        """Read the env's terrain height map, control period and robot count (privileged, documented)."""
        self.terrain = env.scene.terrain
        self.control_dt = env.control_dt
        if len(self.states) != env.num_envs:
            self.states = [GaitState() for _ in range(env.num_envs)]
            self._fresh = np.ones(env.num_envs, dtype=bool)

    def reset(self, ids: np.ndarray) -> None:
        for i in np.atleast_1d(ids):
            self.states[int(i)] = GaitState(duration=self.config.step_time)
            self._fresh[int(i)] = True

    def statistics(self) -> dict:
        """Solver statistics: solves, failures (each fell back safely), compute times (ms)."""
        step_ms, solve_ms = np.array(self.stats["step_ms"] or [0.0]), np.array(self.stats["solve_ms"] or [0.0])
        return {
            "step_qp_solves": self.stats["step_solves"],
            "step_qp_failures": self.stats["step_failures"],
            "wbc_qp_solves": self.stats["wbc_solves"],
            "wbc_qp_failures": self.stats["wbc_failures"],
            "step_ms_median": float(np.median(step_ms)),
            "step_ms_p99": float(np.percentile(step_ms, 99)),
            "solve_ms_median": float(np.median(solve_ms)),
        }

    def _height(self, x: float, y: float) -> float:
        return float(self.terrain.height_at(np.array([x]), np.array([y]))[0]) if self.terrain else 0.0

    def act(self, observations: np.ndarray, info: dict) -> np.ndarray:
        out = np.zeros((len(observations), 6))
        for i in range(len(observations)):
            start = time.perf_counter()
            out[i] = self._act_one(i, info["qpos"][i], info["qvel"][i], info["foot_contact"][i], info["command"][i])
            self.stats["step_ms"].append((time.perf_counter() - start) * 1e3)
        return out

    def _act_one(self, i, qpos, qvel, contact, command) -> np.ndarray:
        c, st = self.config, self.states[i]
        q, v = mujoco_to_pinocchio(qpos, qvel)
        feet, _ = self.body.foot_state(q, v)
        if self._fresh[i]:
            st.swing = LEFT if c.first_swing == "left" else RIGHT
            st.lift_off = feet[st.swing].copy()
            st.target = feet[st.swing].copy()
            self._fresh[i] = False
        stance = 1 - st.swing
        yaw = float(heading(qpos[3:7]))
        rot_heading = _rot_z(yaw)
        # DCM in the heading frame, relative to the stance foot.
        com = pin.centerOfMass(self.pin.model, self.pin.data, q, v)
        # The CoM velocity is shaken by the swing leg (a quarter of the mass); the base's is not.
        vcom = qvel[0:3] if c.dcm_from_base else self.pin.data.vcom[0].copy()
        xi = com[:2] + vcom[:2] / self.planner.omega
        xi_rel = rot_heading[:2, :2].T @ (xi - feet[stance, :2])
        # Outer loop: the LIP's steady speed is only approximately the robot's; integrate the error.
        step = c.max_acceleration * self.control_dt
        st.speed_ref += float(np.clip(float(command[0]) - st.speed_ref, -step, step))
        speed_cmd = st.speed_ref
        forward = float((rot_heading[:2, :2].T @ qvel[0:2])[0])
        alpha = self.control_dt / c.speed_filter_s
        st.speed_filtered += alpha * (forward - st.speed_filtered)
        st.speed_bias = float(
            np.clip(
                st.speed_bias + c.speed_integral * (speed_cmd - st.speed_filtered) * self.control_dt,
                -c.speed_bias_max,
                c.speed_bias_max,
            )
        )
        speed = speed_cmd + st.speed_bias
        plan = self.planner.plan(xi_rel, st.t, speed, +1.0 if st.swing == LEFT else -1.0)
        self.stats["step_solves"] += 1
        self.stats["step_failures"] += int(not plan.success)
        self.stats["solve_ms"].append(plan.solve_ms)
        target_xy = feet[stance, :2] + rot_heading[:2, :2] @ plan.foot
        ground_target = self._height(*target_xy)
        st.target = np.array([target_xy[0], target_xy[1], ground_target])
        st.duration = max(plan.duration, st.t + self.control_dt)
        pos, vel, acc, phase = swing_reference(st, c.swing_lead)
        lift_ground = st.lift_off[2]
        apex = c.swing_height + max(lift_ground, ground_target) - (lift_ground + (ground_target - lift_ground) * phase)
        pos = pos.copy()
        swing_t = st.duration * c.swing_lead
        pos[2] += apex * math.sin(math.pi * phase)
        vel = vel.copy()
        vel[2] += apex * math.pi / swing_t * math.cos(math.pi * phase) * (phase < 1)
        acc = acc.copy()
        acc[2] -= apex * (math.pi / swing_t) ** 2 * math.sin(math.pi * phase)
        # Body: at its pitch, yaw turning with the command, at its height over the terrain.
        rot_des = _rot_z(yaw + float(command[2]) * 0.1) @ self._pitch
        base_z = self._height(qpos[0], qpos[1]) + c.base_height
        result = self.body.solve(q, v, [stance], st.swing, (pos, vel, acc), base_z, rot_des)
        self.stats["wbc_solves"] += 1
        self.stats["wbc_failures"] += int(not result.success)
        # Kinematic plan: base at its desired pose, stance foot where it is, swing foot on its reference.
        plan_feet = feet.copy()
        plan_feet[st.swing] = pos
        base_des = np.array([qpos[0], qpos[1], base_z])
        q_plan = self.body.inverse_kinematics(q, base_des, rot_des, plan_feet)
        # The joint PD applies Kp (target - q) - Kd qd. With target = q_plan + (tau + k Kd qd_ref) / Kp
        # (k = damping_compensation) it applies Kp (q_plan - q) + tau + Kd (k qd_ref - qd): the QP
        # torque rides on the plan, and the swing leg tracks its joint-rate reference qd_ref (from the
        # foot's) instead of being damped into a lag.
        qd_ref = np.zeros(6)
        if result.foot_jacobians is not None:
            legs = slice(3 * st.swing, 3 * st.swing + 3)
            qd_ref[legs] = self.body.leg_joint_velocity(result.foot_jacobians[st.swing], st.swing, v, vel)
        target = q_plan + (result.tau + c.damping_compensation * self.kd * qd_ref) / self.kp
        # Gait clock: touchdown ends the step (early if the foot lands after touchdown_fraction).
        st.t += self.control_dt
        landed = contact[st.swing] and st.t > c.touchdown_fraction * st.duration
        if st.t >= st.duration or landed:
            st.steps += 1
            st.swing = stance
            st.t = 0.0
            st.lift_off = feet[st.swing].copy()
            st.target = st.lift_off.copy()
            self.planner.x0 = np.zeros(5)
        return np.clip(target, self.lower, self.upper)


def demo_source(config: MPCConfig) -> dict:
    """The ``source`` metadata of MPC demos: the gains (and their hash) and the code revision."""
    from biro_model.provenance import code_revision

    values = vars(config)
    digest = hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()[:16]
    return {"kind": "mpc", "config_hash": digest, "config": values, "code": code_revision()}


def make_mpc(num: int, rate, config: MPCConfig | None = None) -> MPCController:
    """A picklable factory for demo recording (the env binds terrain and rate)."""
    return MPCController(num, config, control_dt=rate.control_dt)
