"""do-mpc's nonlinear MPC (CasADi + IPOPT) of the slipping robot on its pose."""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..control.laguerre import LaguerreBasis
from ..control.lqr import LinearQuadraticRegulator
from ..control.qp import QPStatus
from ..control.step import ControlStep, PlanSource, measured_error
from ..model.error_model import pose_from_error
from ..model.problem import TrackingProblem
from .robust_peer import require_optional

__all__ = ["DoMpcTracker"]

_IPOPT_STATUS = {
    "Infeasible_Problem_Detected": QPStatus.INFEASIBLE,
    "Maximum_Iterations_Exceeded": QPStatus.ITERATION_LIMIT,
    "Maximum_CpuTime_Exceeded": QPStatus.ITERATION_LIMIT,
    "Maximum_WallTime_Exceeded": QPStatus.ITERATION_LIMIT,
}


class DoMpcTracker:
    """Nonlinear MPC of the slipping robot with do-mpc (CasADi + IPOPT).

    The model is do-mpc's ``"discrete"`` type on the pose ``q = [x, y, theta]`` with the
    total wheel speeds ``w`` as input and the reference pose ``q_r(t)`` as time-varying
    parameter. Its step is the exact arc of :func:`rlmpc.model.robot.arc_step` (the robot the
    nonlinear plant runs), whatever the problem's discretisation: the ZOH error model is the
    Jacobian of this map, so near e = 0 this NLP and our QP of Eq. (12) on the ZOH model
    agree to first order. (A forward-Euler pose step does not keep e = 0 under the
    feedforward: on the paper's circle it biases the input by about 0.15 rad/s and leaves
    a steady e_y of about 8 mm on the exact robot.)
    with (v, omega) from the wheel speeds under the nominal slip (Eq. 3). With
    ``e = R(theta)(q_r - q)``, ``e_theta = theta_r - theta`` (an expression of the model)
    and ``u = w - w_ff``:

    .. math::

        \\min \\sum_{k=0}^{N_p-1} \\|e_k\\|_Q^2 + \\|u_k\\|_R^2 + \\|e_{N_p}\\|_P^2
        \\quad\\text{s.t.}\\quad w_{min} \\le w_k \\le w_{max},\\;
        |e_k| \\le e_{max} \\;(0 \\le k < N_p),

    P being the DARE solution of the problem's linear model. do-mpc places nonlinear
    constraints on x_0..x_{Np-1} (ours on e_1..e_Np): a measured error outside the box
    makes the NLP infeasible. It warm-starts from its previous solution.

    ``step`` maps the measured error to a pose with :func:`~rlmpc.model.error_model.pose_from_error`
    at the controller's own time ``t = k Ts`` (``reset`` sets k = 0). When IPOPT does not
    succeed, the applied input is the emergency law ``u = sat(K e)`` in U (the last resort
    of :class:`~rlmpc.control.controller.LMPC`), reported as ``PlanSource.EMERGENCY``.
    ``iterations`` and ``solve_time`` are IPOPT's ``iter_count`` and CasADi's
    ``t_wall_total``. ``decision_variables`` counts every NLP variable (states and inputs).

    Args:
        problem: the tracking problem.
        horizon: Np (the paper's 15 when None).
    """

    robust = False

    def __init__(self, problem: TrackingProblem, horizon: int | None = None) -> None:
        ca = require_optional("casadi", "DoMpcTracker")
        with warnings.catch_warnings():
            # do-mpc announces every optional feature it cannot load (ONNX, OPC UA, torch)
            warnings.simplefilter("ignore", UserWarning)
            do_mpc = require_optional("do_mpc", "DoMpcTracker")
        self.problem = problem
        model_data = problem.model
        self.horizon = LaguerreBasis().horizon if horizon is None else int(horizon)
        if self.horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        self.ts = model_data.ts
        self._reference = model_data.reference
        robot = model_data.robot
        a, b = model_data.matrices
        self.lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
        self._feedforward = model_data.feedforward
        self._feedback_bounds = problem.feedback_bounds

        model = do_mpc.model.Model("discrete")
        pose = model.set_variable("_x", "pose", shape=(3, 1))
        wheels = model.set_variable("_u", "w", shape=(2, 1))
        reference = model.set_variable("_tvp", "reference", shape=(3, 1))
        gain_l = (1.0 - robot.slip_left) * robot.wheel_radius
        gain_r = (1.0 - robot.slip_right) * robot.wheel_radius
        v = 0.5 * (gain_l * wheels[0] + gain_r * wheels[1])
        omega = (gain_r * wheels[1] - gain_l * wheels[0]) / robot.track_width
        theta = pose[2]
        half = 0.5 * omega * self.ts  # half the turn of one sample
        # sin(x)/x, with its Taylor series where the quotient loses precision
        sinc = ca.if_else(ca.fabs(half) < 1e-6, 1.0 - half**2 / 6.0, ca.sin(half) / half)
        chord = v * self.ts * sinc
        successor = pose + ca.vertcat(chord * ca.cos(theta + half),
                                      chord * ca.sin(theta + half), 2.0 * half)
        model.set_rhs("pose", successor)
        dx, dy = reference[0] - pose[0], reference[1] - pose[1]
        c, s = ca.cos(theta), ca.sin(theta)
        model.set_expression(
            "error", ca.vertcat(c * dx + s * dy, -s * dx + c * dy, reference[2] - theta))
        model.setup()
        # The objective and constraints must use the symbols of the set-up model.
        error, wheels = model.aux["error"], model.u["w"]

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = self.horizon
        mpc.settings.t_step = self.ts
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts.update(
            # record_time makes CasADi report t_wall_total, IPOPT's own solve time
            {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0, "record_time": True})
        feedback = wheels - ca.DM(self._feedforward)
        mpc.set_objective(
            lterm=ca.bilin(ca.DM(problem.q), error, error)
            + ca.bilin(ca.DM(problem.r), feedback, feedback),
            mterm=ca.bilin(ca.DM(self.lqr.p), error, error),
        )
        mpc.set_rterm(w=0.0)  # no penalty on input changes, as in Eq. (12)
        low, high = problem.wheel_speed_bounds
        mpc.bounds["lower", "_u", "w"] = np.full(2, low)
        mpc.bounds["upper", "_u", "w"] = np.full(2, high)
        limit = ca.DM(problem.error_limit)
        mpc.set_nl_cons("error_upper", error - limit, ub=0.0)
        mpc.set_nl_cons("error_lower", -error - limit, ub=0.0)
        template = mpc.get_tvp_template()
        self._time = 0.0  # the reference time of the current step, t = k Ts

        def reference_over_horizon(_: Any) -> Any:
            # do-mpc's own clock is ignored: the controller's counter sets t.
            for k in range(self.horizon + 1):
                template["_tvp", k, "reference"] = self._reference.pose(self._time + k * self.ts)
            return template

        mpc.set_tvp_fun(reference_over_horizon)
        with warnings.catch_warnings():
            # do-mpc's own checks call numpy on CasADi values, which CasADi >= 3.8 flags
            warnings.simplefilter("ignore", FutureWarning)
            mpc.setup()
        self.mpc = mpc
        self.decision_variables = int(mpc.opt_x.shape[0])
        self._step_index = 0

    def reset(self, error: ArrayLike) -> None:
        """Start a run at t = 0: initial guess = the measured pose and the feedforward."""
        e = measured_error(error)
        self._step_index = 0
        self._time = 0.0
        self.mpc.reset_history()
        self.mpc.x0 = pose_from_error(self._reference.pose(0.0), e)
        self.mpc.u0 = self._feedforward
        self.mpc.set_initial_guess()

    def step(self, error: ArrayLike) -> ControlStep:
        """Wheel speeds for the measured error e at t = k Ts; advances k."""
        e = measured_error(error)
        self._time = self._step_index * self.ts
        pose = pose_from_error(self._reference.pose(self._time), e)
        wheels = np.asarray(self.mpc.make_step(pose.reshape(3, 1)), dtype=np.float64).reshape(2)
        self._step_index += 1
        stats = self.mpc.solver_stats
        if stats.get("success", False):
            status, source = QPStatus.OPTIMAL, PlanSource.OPTIMAL
        else:
            status = _IPOPT_STATUS.get(str(stats.get("return_status")),
                                       QPStatus.NUMERICAL_FAILURE)
            source = PlanSource.EMERGENCY
            lower, upper = self._feedback_bounds
            wheels = self._feedforward + np.minimum(np.maximum(self.lqr.k @ e, lower), upper)
        u = wheels - self._feedforward
        iterations = int(stats.get("iter_count", -1))
        solve_time = float(stats.get("t_wall_total", math.nan))
        return ControlStep(wheels, u, u, status, source, iterations, solve_time)
