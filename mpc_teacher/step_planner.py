"""The optimal-control core: a CasADi QP for the next footstep and the step timing (DCM / LIP).

Linear inverted pendulum at CoM height z0 (from Pinocchio's CoM at the default pose):
omega = sqrt(g / z0); the divergent component of motion xi = c + cdot / omega evolves about the
stance foot p as xi(t) = p + (xi_0 - p) e^{omega t}. With tau = e^{omega T} (T: step duration)
and the current time t in the step, the DCM at touchdown is p + (xi - p) e^{-omega t} tau, which
is LINEAR in tau. Decision variables u = (p_next_x, p_next_y, tau, b_x, b_y), b the DCM offset
from the next foot at touchdown:
    min  w_p |p_next - p_nom|^2 + w_t (tau - tau_nom)^2 + w_b |b - b_nom|^2
    s.t. p_next + b = p + (xi - p) e^{-omega t} tau            (2 equalities)
         step length / width bounds around the stance foot, tau in [e^{omega T_min'}, e^{omega T_max}]
Steady walking at speed v with step width W: L = v T_nom, b_nom = (L / (tau_nom - 1),
-+ W / (tau_nom + 1)) (anchor: machines-in-motion/reactive_planners, dcm_vrp_planner). Solved
by CasADi's active-set QP solver (qrqp) through casadi.qpsol, warm-started from the last
solution; the status is checked.
All quantities are in the heading frame of the robot (x forward).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mpc_teacher.config import MPCConfig

GRAVITY = 9.81


@dataclass
class StepPlan:
    foot: np.ndarray  # (2,) next footstep, heading frame, relative to the stance foot
    duration: float  # s, the whole step's duration
    offset: np.ndarray  # (2,) DCM offset at touchdown
    success: bool
    solve_ms: float
    iterations: int


class StepPlanner:
    def __init__(self, config: MPCConfig, com_height: float):
        self.config = config
        self.omega = math.sqrt(GRAVITY / com_height)
        u = ca.SX.sym("u", 5)  # p_x, p_y, tau, b_x, b_y (relative to the stance foot)
        par = ca.SX.sym("par", 9)  # xi_rel (2), e^{-omega t}, p_nom (2), tau_nom, b_nom (2), unused
        xi, decay, p_nom, tau_nom, b_nom = par[0:2], par[2], par[3:5], par[5], par[6:8]
        c = config
        cost = c.weight_step * ca.sumsqr(u[0:2] - p_nom) + c.weight_time * (u[2] - tau_nom) ** 2
        cost += c.weight_offset * ca.sumsqr(u[3:5] - b_nom)
        g = ca.vertcat(u[0:2] + u[3:5] - xi * decay * u[2])
        options = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}
        self.solver = ca.qpsol("step_qp", "qrqp", {"x": u, "p": par, "f": cost, "g": g}, options)
        self.tau_bounds = (math.exp(self.omega * c.step_time_min), math.exp(self.omega * c.step_time_max))
        self.x0 = np.zeros(5)
        self.failures = 0

    def nominal(self, speed: float, lateral_sign: float) -> tuple[np.ndarray, float, np.ndarray]:
        """Nominal (p, tau, b) for steady walking; lateral_sign +1 when the left foot steps next."""
        c = self.config
        tau = math.exp(self.omega * c.step_time)
        length = speed * c.step_time
        b = np.array([length / (tau - 1.0), -lateral_sign * c.step_width / (tau + 1.0)])
        return np.array([length, lateral_sign * c.step_width]), tau, b

    def plan(self, xi_rel: np.ndarray, t: float, speed: float, lateral_sign: float) -> StepPlan:
        """xi_rel: DCM relative to the stance foot (heading frame); t: time into the step."""
        c = self.config
        p_nom, tau_nom, b_nom = self.nominal(speed, lateral_sign)
        tau_low = max(self.tau_bounds[0], math.exp(self.omega * (t + 0.02)))  # never in the past
        lateral = (
            (c.min_step_lateral, c.max_step_lateral) if lateral_sign > 0 else (-c.max_step_lateral, -c.min_step_lateral)
        )
        lbx = [-c.max_step_length, lateral[0], tau_low, -ca.inf, -ca.inf]
        ubx = [c.max_step_length, lateral[1], max(self.tau_bounds[1], tau_low), ca.inf, ca.inf]
        par = np.concatenate([xi_rel, [math.exp(-self.omega * t)], p_nom, [tau_nom], b_nom, [0.0]])
        x0 = self.x0 if np.all(np.isfinite(self.x0)) and self.x0[2] > 0 else np.concatenate([p_nom, [tau_nom], b_nom])
        t0 = time.perf_counter()
        sol = self.solver(x0=x0, p=par, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
        solve_ms = (time.perf_counter() - t0) * 1e3
        stats = self.solver.stats()
        u = np.asarray(sol["x"]).ravel()
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(u))
        if not ok:  # safe fallback: the nominal step, clamped; counted
            self.failures += 1
            u = np.concatenate([np.clip(p_nom, lbx[:2], ubx[:2]), [max(tau_nom, tau_low)], b_nom])
        self.x0 = u
        duration = math.log(u[2]) / self.omega
        return StepPlan(
            u[0:2].copy(), duration, u[3:5].copy(), bool(ok), solve_ms, int(stats.get("iter_count", 0) or 0)
        )
