"""The robust LMPC QP written in CVXPY as a parametrised (DPP) problem: on the circle
(:class:`CvxpyRobustLMPC`) and on a sampled trajectory, one window per sample
(:class:`CvxpyTimeVaryingRobustLMPC`)."""

from __future__ import annotations

import importlib
import importlib.metadata
import math
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from .._checks import FloatArray
from ..control.fallback import PlanFollower
from ..control.laguerre import LaguerreBasis
from ..control.qp import QPSolution, QPStatus, TimeVaryingQP, prediction_matrices
from ..control.robust import RobustLMPC
from ..control.step import ControlStep
from ..errors import ParameterError
from ..model.problem import TrackingProblem
from ..sets.tube import TubeTightening
from .robust_peer import RobustPeer, require_optional

__all__ = ["CVXPY_TOLERANCES", "CvxpyRobustLMPC", "CvxpyTimeVaryingRobustLMPC"]

CVXPY_TOLERANCES: dict[str, dict[str, Any]] = {
    # Tight enough that the first input agrees with DAQP's (an exact active-set solution)
    # to 1e-6 rad/s on the paper's and the stress scenario.
    "CLARABEL": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10,
                 "tol_ktratio": 1e-8},
    # OSQP >= 1.0 calls the polishing switch "polishing" (earlier: "polish")
    "OSQP": {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 100_000},
    "PIQP": {"eps_abs": 1e-10, "eps_rel": 1e-10},
    "ECOS": {"abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10},
    "SCS": {"eps_abs": 1e-10, "eps_rel": 1e-10},
}
"""Solve keyword arguments per solver CVXPY may pick (others are solved with defaults)."""


_CVXPY_STATUS = {
    "optimal": QPStatus.OPTIMAL,
    "infeasible": QPStatus.INFEASIBLE,
    "infeasible_inaccurate": QPStatus.INFEASIBLE,
    "user_limit": QPStatus.ITERATION_LIMIT,
}


def _major_version(package: str) -> int:
    """The installed major version of a package (0 when unknown)."""
    try:
        return int(importlib.metadata.version(package).split(".")[0])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return 0


def _square_root(weight: ArrayLike) -> FloatArray:
    """W^1/2 with W^1/2 W^1/2 = W for a symmetric PSD W."""
    values, vectors = np.linalg.eigh(np.asarray(weight, dtype=np.float64))
    return np.asarray((vectors * np.sqrt(np.maximum(values, 0.0))) @ vectors.T, dtype=np.float64)


class _CvxpyQP:
    """What the CVXPY QPs share: compiling once (DPP), the solver CVXPY picks with its
    tolerances, and a typed, never-NaN-as-success outcome of each solve.

    Subclasses set ``basis`` and ``eta`` (the ``cp.Variable``) and call :meth:`_compile`.
    """

    basis: LaguerreBasis
    eta: Any
    problem: Any
    solver_name: str
    solve_options: dict[str, Any]

    def _compile(self, cp: Any, problem: Any, first_data: Any) -> None:
        """Take ``problem``; ``first_data()`` sets the parameters of a first solve, which
        compiles it and shows which solver CVXPY picks."""
        self.problem = problem
        self._solver_error = cp.error.SolverError
        first_data()
        self.problem.solve(enforce_dpp=True)  # raises DPPError rather than recompile per solve
        self.solver_name = self.problem.solver_stats.solver_name
        self.solve_options = dict(CVXPY_TOLERANCES.get(self.solver_name, {}))
        if self.solver_name == "OSQP" and _major_version("osqp") < 1:
            self.solve_options["polish"] = self.solve_options.pop("polishing")

    def _solved(self) -> QPSolution:
        """Solve with the parameters as they are; OPTIMAL only with a finite eta."""
        try:
            self.problem.solve(solver=self.solver_name, **self.solve_options)
        except self._solver_error:
            return QPSolution(QPStatus.NUMERICAL_FAILURE, np.full(self.basis.size, np.nan),
                              -1, math.nan, int(QPStatus.NUMERICAL_FAILURE))
        status = _CVXPY_STATUS.get(self.problem.status, QPStatus.NUMERICAL_FAILURE)
        value = self.eta.value
        if status is QPStatus.OPTIMAL and (value is None or not np.all(np.isfinite(value))):
            status = QPStatus.NUMERICAL_FAILURE
        eta = np.array(value, dtype=np.float64) if status is QPStatus.OPTIMAL else \
            np.full(self.basis.size, np.nan)
        stats = self.problem.solver_stats
        iterations = -1 if stats.num_iters is None else int(stats.num_iters)
        solve_time = math.nan if stats.solve_time is None else float(stats.solve_time)
        return QPSolution(status, eta, iterations, solve_time, int(status))


class _CvxpyNominalQP(_CvxpyQP):
    """Eq. (12) from e_bar as a parametrised ``cvxpy.Problem``, built the way a user would.

    .. math::

        \\min_\\eta \\sum_{j=0}^{N_p-1} \\|e_j\\|_Q^2 + \\|u_j\\|_R^2 + \\|e_{N_p}\\|_P^2
        \\quad\\text{s.t.}\\quad e_0 = \\bar e,\\; e_{j+1} = A e_j + B u_j,\\;
        [u_0; \\dots; u_{N_p-1}] = L \\eta,

        u_j \\in U(k) \\ominus K Z \\;(j < N_p), \\qquad e_j \\in E \\ominus Z \\;(1 \\le j \\le N_p).

    ``e_bar`` is a ``cp.Parameter(3)``, so the problem is DPP: CVXPY canonicalises it once
    and each solve only maps the new parameter value into the solver's data. The predictions
    are stacked (``Phi e_bar + Gamma L eta``, :func:`~rlmpc.control.qp.prediction_matrices`) rather
    than unrolled, which keeps CVXPY's expression tree, and its per-solve work, small. The
    constant ``||e_0||_Q^2`` is left out (same minimiser); the quadratic forms are written as
    ``sum_squares(W^1/2 x)``, which CVXPY accepts as DPP.
    """

    def __init__(self, cp: Any, design: RobustLMPC) -> None:
        a, b = design.problem.model.matrices
        q, r, p = design.problem.q, design.problem.r, design.lqr.p
        tube = design.tube
        assert isinstance(tube, TubeTightening)  # a constant model's tube
        self.basis = design.basis
        self._check = design.qp  # same rows and bounds: its feasibility test is ours
        steps = self.basis.horizon
        self.nominal = cp.Parameter(3, name="e_bar")
        self.eta = cp.Variable(self.basis.size, name="eta")
        # Stacked predictions [e_1; ...; e_Np] = Phi e_bar + Gamma [u_0; ...; u_Np-1], u = L eta.
        phi, gamma = prediction_matrices(a, b, steps)
        inputs = self.basis.input_map @ self.eta
        states = phi @ self.nominal + gamma @ inputs
        # quad_form(x, W) is DPP on CVXPY's QP path only for a parameter-free x, and the
        # predictions carry e_bar: write ||x||_W^2 as ||W^1/2 x||^2 instead. ||e_0||_Q^2
        # does not depend on eta and is left out.
        state_weight = _square_root(scipy.linalg.block_diag(*([q] * (steps - 1) + [p])))
        input_weight = _square_root(np.kron(np.eye(steps), r))
        cost = cp.sum_squares(state_weight @ states) + cp.sum_squares(input_weight @ inputs)
        constraints = [
            inputs >= tube.feedback_lower.reshape(-1), inputs <= tube.feedback_upper.reshape(-1),
            states >= np.tile(tube.error_lower, steps), states <= np.tile(tube.error_upper, steps),
        ]
        self._compile(cp, cp.Problem(cp.Minimize(cost), constraints),
                      lambda: setattr(self.nominal, "value", np.zeros(3)))

    def solve(self, e0: FloatArray) -> QPSolution:
        self.nominal.value = e0
        return self._solved()

    def is_feasible(self, eta: FloatArray, e0: FloatArray) -> bool:
        return self._check.is_feasible(eta, e0)


class CvxpyRobustLMPC(RobustPeer):
    """Robust LMPC (Eqs. 12-18) whose online nominal QP is a parametrised CVXPY problem.

    Args:
        problem: the tracking problem.
        basis: Laguerre basis (the paper's a = 0.9, N = [2, 2], Np = 15 when None).
        epsilon: accuracy of the epsilon-mRPI tube Z (as :class:`RobustLMPC`).

    Attributes:
        solver_name: the solver CVXPY chose for this QP (e.g. ``"CLARABEL"``).
        solve_options: the keyword arguments passed to every ``Problem.solve`` call: the
            tolerances of :data:`CVXPY_TOLERANCES` for that solver.

    ``ControlStep.iterations`` and ``solve_time`` are the solver's own counts as CVXPY
    reports them in ``solver_stats`` (-1 / NaN when it reports none).
    """

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 epsilon: float = 1e-5) -> None:
        cp = require_optional("cvxpy", "CvxpyRobustLMPC")
        super().__init__(problem, basis, epsilon)
        self.qp = _CvxpyNominalQP(cp, self.design)
        self.solver_name = self.qp.solver_name
        self.solve_options = self.qp.solve_options
        self._planner = PlanFollower(self.qp, self._gain, self.tube.feedback_lower[0],
                                      self.tube.feedback_upper[0])


class _CvxpyWindowQP(_CvxpyQP):
    """Window k of a :class:`~rlmpc.control.qp.TimeVaryingQP` as one parametrised ``cvxpy.Problem``.

    .. math::

        \\min_\\eta \\|\\bar Q^{1/2} (\\Gamma(k) L \\eta + \\Phi(k) \\bar e)\\|^2
        + \\|\\bar R^{1/2} L \\eta\\|^2 \\quad\\text{s.t.}\\quad
        \\underline u(k) \\le L \\eta \\le \\bar u(k), \\;
        \\underline x \\le \\Gamma(k) L \\eta + \\Phi(k) \\bar e \\le \\bar x,

    with ``Qbar = diag(Q, ..., Q, P)`` and ``Rbar = diag(R, ..., R)``: expanded, this is
    ``eta^T H(k) eta + 2 (F(k) e_bar)^T eta`` plus a constant, the window's condensed QP.
    Gamma(k) L, Phi(k) e_bar and the bounds are ``cp.Parameter`` s (Phi(k) e_bar is one
    vector: a parameter times a parameter is not DPP), so the problem is compiled once and
    every solve only maps new values into the solver's data. The values are read from the
    windows of ``qp`` (``C = [L; Gamma L]``, offset ``[0; Phi]``, bounds ``[u; x]`` per
    window), so both solve the same QP; ``qp`` also gives the feasibility test.
    """

    def __init__(self, cp: Any, qp: TimeVaryingQP, q: FloatArray, r: FloatArray,
                 p: FloatArray) -> None:
        if qp.steps_limited:
            raise ParameterError(
                "the CVXPY peer has no input-step rows; give the problem no wheel acceleration "
                "limit (wheel_step_limit=None)")
        self.basis = qp.basis
        self._check = qp
        steps, m, n, size = self.basis.horizon, self.basis.inputs, q.shape[0], self.basis.size
        inputs_rows = steps * m
        self._inputs_rows = inputs_rows
        # Invariant: rows are [L; Gamma(k) L] (input rows, then state rows), no step rows.
        rows = qp.constraints.shape[0]
        if rows != inputs_rows + steps * n:
            raise ParameterError(
                f"the QP has {rows} rows, not the {inputs_rows} input "
                f"and {steps * n} state rows the CVXPY peer writes; it needs state bounds")
        self.eta = cp.Variable(size, name="eta")
        self.gamma_l = cp.Parameter((steps * n, size), name="Gamma_L")
        self.free_response = cp.Parameter(steps * n, name="Phi_e_bar")
        self.lower = cp.Parameter(inputs_rows + steps * n, name="lower")
        self.upper = cp.Parameter(inputs_rows + steps * n, name="upper")
        inputs = self.basis.input_map @ self.eta
        states = self.gamma_l @ self.eta + self.free_response
        weights = np.kron(np.eye(steps), q)
        weights[-n:, -n:] = p
        cost = (cp.sum_squares(_square_root(weights) @ states)
                + cp.sum_squares(_square_root(np.kron(np.eye(steps), r)) @ inputs))
        rows = cp.hstack([inputs, states])
        self._window = -1  # the window the parameters hold (none yet)
        self._wanted = 0
        self._compile(cp, cp.Problem(cp.Minimize(cost), [rows >= self.lower,
                                                          rows <= self.upper]),
                      lambda: self._load(np.zeros(n)))

    def select(self, k: int) -> None:
        """Solve window k from the next solve on (the feasibility test follows)."""
        self._check.select(k)  # refuses a k outside the windows
        self._wanted = k

    def _load(self, e0: FloatArray) -> None:
        k = self._wanted
        if k != self._window:  # window k's Gamma L, Phi and bounds, condensed as ours
            layout = self._check.window_layout(k)
            rows = self._inputs_rows
            self.gamma_l.value = layout.constraints[0, rows:]
            self._phi = layout.offset[0, rows:]
            self.lower.value = layout.lower[0]
            self.upper.value = layout.upper[0]
            self._window = k
        self.free_response.value = self._phi @ e0

    def solve(self, e0: FloatArray, ref: FloatArray | None = None) -> QPSolution:
        self._load(e0)
        return self._solved()

    def is_feasible(self, eta: FloatArray, e0: FloatArray, ref: FloatArray | None = None) -> bool:
        return self._check.is_feasible(eta, e0)


class CvxpyTimeVaryingRobustLMPC:
    """Robust LMPC on a sampled trajectory whose nominal QP windows are solved by CVXPY.

    It is our :class:`~rlmpc.control.controller.RobustLMPC` for ``problem`` (envelope tube, one QP
    window per sample, the per-sample maps ``e_bar+ = A(k) e_bar + B(k) u_bar`` and
    feedforward w_ff(k), the command guard) with the plain tube law (no re-anchoring, as
    the other peers) and one change: its planner solves window k with
    :class:`_CvxpyWindowQP` instead of DAQP, and its fallback chain is the other peers'
    (shifted plan, then emergency law: no relaxed QP). Only the solver differs, so on every
    step where both reach the optimum the inputs agree to the solvers' tolerances.

    Args:
        problem: a tracking problem on a sampled trajectory, without a wheel acceleration
            limit.
        basis: Laguerre basis (the paper's when None).
        epsilon: accuracy of the epsilon-mRPI tube Z.

    Attributes:
        design: the robust controller the peer runs (its planner holds the CVXPY QP).
        solver_name, solve_options: as :class:`CvxpyRobustLMPC`.
    """

    robust = True

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 epsilon: float = 1e-5) -> None:
        cp = require_optional("cvxpy", "CvxpyTimeVaryingRobustLMPC")
        if not problem.model.time_varying:
            raise ParameterError(
                "CvxpyTimeVaryingRobustLMPC needs a sampled trajectory as reference; on a "
                "circle use CvxpyRobustLMPC")
        # the Python step: its planner is the one whose QP is swapped for CVXPY's below
        self.design = RobustLMPC(problem, basis, epsilon=epsilon, recovery=False, native=False)
        self.problem = problem
        self.basis = self.design.basis
        self.lqr = self.design.lqr
        self.tube = self.design.tube
        planner = self.design.planner
        tv_qp = planner.qp
        assert isinstance(tv_qp, TimeVaryingQP)  # a time-varying problem's planner
        self.qp = _CvxpyWindowQP(cp, tv_qp, problem.q, problem.r, self.lqr.p)
        # Invariant: from here on the design's planner plans with the CVXPY windows; the
        # design's own ``qp`` stays the DAQP windows (the feasibility test, the active set).
        planner.qp = self.qp
        planner.relaxed = None
        self.solver_name = self.qp.solver_name
        self.solve_options = self.qp.solve_options

    @property
    def decision_variables(self) -> int:
        return self.basis.size

    @property
    def nominal(self) -> FloatArray:
        """e_bar, the nominal state the next step plans from."""
        return self.design.nominal

    @property
    def plan(self) -> FloatArray | None:
        """The plan eta applied last step, or None."""
        return self.design.plan

    @property
    def sample(self) -> int:
        """The sample of the reference the next step is for."""
        return self.design.sample

    def reset(self, error: ArrayLike) -> None:
        """Start a run at sample 0: e_bar = e(0)."""
        self.design.reset(error)

    def step(self, error: ArrayLike) -> ControlStep:
        """Wheel speeds for the measured error e at the current sample; advances e_bar and
        the sample."""
        return self.design.step(error)
