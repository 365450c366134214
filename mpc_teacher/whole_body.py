"""The whole-body layer: an inverse-dynamics QP (qpsolvers, daqp backend) on Pinocchio's
dynamics and Jacobians, and a kinematic plan by Pinocchio IK, turned into joint-angle targets.

QP variables x = [qdd (12), f (3 per stance foot)], free-flyer velocity in the base frame:
    min  sum_k w_k |A_k x - b_k|^2 + w_f |f|^2
    s.t. M_b qdd + h_b = J_b^T f                      (floating-base rows: no actuation)
         J_c qdd = -Jdot_c v                          (stance foot does not move)
         |f_x|, |f_y| <= mu f_z,  f_z >= f_min         (friction pyramid)
         |M_a qdd + h_a - J_a^T f| <= tau_max         (actuated rows: torque limits)
Tasks: base orientation (PD on log3(R^T R_des)), base height (PD, world z), swing-foot
trajectory (feed-forward + PD), joint posture (small weight).
Joint targets for the position-controlled robot (low Kp): q_target = q_plan + tau / Kp, so that
the PD's torque Kp (q_target - q) - Kd qd equals the QP torque where the joints follow the plan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import qpsolvers

from biro_model.pinocchio_model import PinocchioRobot
from mpc_teacher.config import MPCConfig

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class WholeBodyResult:
    tau: np.ndarray  # (6,) joint torques, N m
    qdd: np.ndarray  # (12,)
    forces: np.ndarray  # (3 * contacts,)
    success: bool
    foot_jacobians: list[np.ndarray] | None = None  # (3, 12) per foot, world-aligned


class WholeBody:
    def __init__(self, robot: PinocchioRobot, config: MPCConfig, solver: str = "daqp"):
        self.robot, self.config, self.solver = robot, config, solver
        self.model, self.data = robot.model, robot.data
        self.kp = np.asarray(robot.config.kp)
        self.kd = np.asarray(robot.config.kd)
        self.tau_max = np.asarray(robot.config.torque_limit)
        self.q0 = np.asarray(robot.config.default_joint_pos)
        self.ik_data = self.model.createData()
        self.failures = 0
        self.last_tau = np.zeros(6)

    def foot_state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (2, 3) and velocities (2, 3) of the feet."""
        pin.forwardKinematics(self.model, self.data, q, v)
        pin.updateFramePlacements(self.model, self.data)
        pos = np.stack([self.data.oMf[f].translation.copy() for f in self.robot.foot_frame_ids])
        vel = np.stack(
            [pin.getFrameVelocity(self.model, self.data, f, LWA).linear.copy() for f in self.robot.foot_frame_ids]
        )
        return pos, vel

    def solve(
        self, q, v, stance: list[int], swing: int | None, swing_ref, base_z_des: float, rot_des: np.ndarray
    ) -> WholeBodyResult:
        """swing_ref = (position, velocity, acceleration) of the swing foot, world frame."""
        c, model, data = self.config, self.model, self.data
        pin.computeAllTerms(model, data, q, v)
        mass = data.M.copy()
        mass = np.triu(mass) + np.triu(mass, 1).T
        nle = data.nle.copy()
        pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
        pin.updateFramePlacements(model, data)
        feet = self.robot.foot_frame_ids
        jac = [pin.getFrameJacobian(model, data, f, LWA)[:3] for f in feet]
        drift = [pin.getFrameClassicalAcceleration(model, data, f, LWA).linear for f in feet]
        nc = 3 * len(stance)
        n = model.nv + nc
        jc = np.vstack([jac[i] for i in stance]) if stance else np.zeros((0, model.nv))
        # Equalities: floating-base dynamics and stance contacts.
        a_eq = [np.hstack([mass[:6], -jc[:, :6].T])]
        b_eq = [-nle[:6]]
        if stance:
            a_eq.append(np.hstack([jc, np.zeros((nc, nc))]))
            b_eq.append(-np.concatenate([drift[i] for i in stance]))
        # Inequalities: friction pyramid, minimum normal force, torque limits.
        g_rows, h_rows = [], []
        mu = c.friction
        for k in range(len(stance)):
            block = np.zeros((5, n))
            o = model.nv + 3 * k
            block[0, [o, o + 2]] = [1, -mu]
            block[1, [o, o + 2]] = [-1, -mu]
            block[2, [o + 1, o + 2]] = [1, -mu]
            block[3, [o + 1, o + 2]] = [-1, -mu]
            block[4, o + 2] = -1
            g_rows.append(block)
            h_rows.append(np.array([0, 0, 0, 0, -c.min_normal_force]))
        torque = np.hstack([mass[6:], -jc[:, 6:].T])
        g_rows += [torque, -torque]
        h_rows += [self.tau_max - nle[6:], self.tau_max + nle[6:]]
        # Tasks.
        rot = data.oMi[1].rotation
        omega = v[3:6]
        tasks = []
        err = pin.log3(rot.T @ rot_des)
        a = np.zeros((3, n))
        a[:, 3:6] = np.eye(3)
        tasks.append((c.weight_orientation, a, c.kp_orientation * err - c.kd_orientation * omega))
        z, zdot = data.oMi[1].translation[2], (rot @ v[0:3])[2]
        a = np.zeros((1, n))
        a[0, 0:3] = rot[2]
        b = c.kp_base_height * (base_z_des - z) - c.kd_base_height * zdot - rot[2] @ np.cross(omega, v[0:3])
        tasks.append((c.weight_base, a, np.array([b])))
        if swing is not None:
            pos = data.oMf[feet[swing]].translation
            vel = pin.getFrameVelocity(model, data, feet[swing], LWA).linear
            ref_p, ref_v, ref_a = swing_ref
            a = np.zeros((3, n))
            a[:, : model.nv] = jac[swing]
            b = ref_a + c.kp_swing * (ref_p - pos) + c.kd_swing * (ref_v - vel) - drift[swing]
            tasks.append((c.weight_swing, a, b))
        a = np.zeros((6, n))
        a[:, 6:12] = np.eye(6)
        tasks.append((c.weight_posture, a, c.kp_posture * (self.q0 - q[7:]) - c.kd_posture * v[6:]))
        cost_p = c.weight_force * np.eye(n)
        cost_q = np.zeros(n)
        for w, a, b in tasks:
            cost_p += w * a.T @ a
            cost_q -= w * a.T @ b
        cost_p[: model.nv, : model.nv] += 1e-6 * np.eye(model.nv)
        x = qpsolvers.solve_qp(
            cost_p,
            cost_q,
            np.vstack(g_rows),
            np.concatenate(h_rows),
            np.vstack(a_eq),
            np.concatenate(b_eq),
            solver=self.solver,
        )
        if x is None or not np.all(np.isfinite(x)):
            self.failures += 1
            return WholeBodyResult(self.last_tau.copy(), np.zeros(model.nv), np.zeros(nc), False, jac)
        qdd, forces = x[: model.nv], x[model.nv :]
        tau = mass[6:] @ qdd + nle[6:] - jc[:, 6:].T @ forces
        self.last_tau = tau
        return WholeBodyResult(tau, qdd, forces, True, jac)

    @staticmethod
    def leg_joint_velocity(jacobian: np.ndarray, leg: int, v: np.ndarray, foot_velocity: np.ndarray) -> np.ndarray:
        """Joint rates (3,) of ``leg`` that give the foot ``foot_velocity`` (world) with the base moving at v[:6]."""
        cols = 6 + 3 * leg + np.arange(3)
        j_leg = jacobian[:, cols]
        rest = foot_velocity - jacobian[:, :6] @ v[:6]
        return np.linalg.solve(j_leg.T @ j_leg + 1e-4 * np.eye(3), j_leg.T @ rest)

    def inverse_kinematics(
        self, q: np.ndarray, base_pos: np.ndarray, rot_des: np.ndarray, feet_world: np.ndarray
    ) -> np.ndarray:
        """Joint angles (6,) that put the feet at ``feet_world`` (2, 3) with the base at (base_pos, rot_des)."""
        model, data = self.model, self.ik_data
        qk = q.copy()
        qk[0:3] = base_pos
        qk[3:7] = pin.Quaternion(rot_des).coeffs()
        lower, upper = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
        for _ in range(self.config.ik_iterations):
            pin.framesForwardKinematics(model, data, qk)
            pin.computeJointJacobians(model, data, qk)
            for k, frame in enumerate(self.robot.foot_frame_ids):
                err = feet_world[k] - data.oMf[frame].translation
                jac = pin.getFrameJacobian(model, data, frame, LWA)[:3]
                cols = 6 + 3 * k + np.arange(3)
                j = jac[:, cols]
                step = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), err)
                qk[7 + 3 * k : 10 + 3 * k] = np.clip(
                    qk[7 + 3 * k : 10 + 3 * k] + step, lower[3 * k : 3 * k + 3], upper[3 * k : 3 * k + 3]
                )
        return qk[7:]
