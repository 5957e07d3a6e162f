"""The controllers a user would pick instead of ours, behind the same interface.

Each takes a :class:`~rlmpc.model.problem.TrackingProblem` and offers ``robust``,
``decision_variables``, ``reset(error)`` and ``step(error) -> ControlStep``, so a benchmark
can time "measured error in, wheel command out" for all of them alike.

- :class:`CvxpyRobustLMPC`: the nominal QP of Eq. (12) from e_bar (Eq. 15) written as a
  parametrised CVXPY problem (DPP: compiled once, re-solved with new data), solved by the
  solver CVXPY picks, with our offline tube design and the tube law of Eq. (14).
- :class:`CvxpyTimeVaryingRobustLMPC`: the same on a sampled trajectory: our
  :class:`~rlmpc.control.robust.RobustLMPC` (envelope tube, per-sample maps and feedforward)
  whose planner solves each sample's QP window as a parametrised CVXPY problem.
- :class:`QpsolversRobustLMPC`: our condensed QP (:class:`~rlmpc.control.qp.CondensedQP`) handed
  densely to ``qpsolvers`` each step (quadprog by default), same tube law.
- :class:`DoMpcTracker`: do-mpc's nonlinear MPC (CasADi + IPOPT) of the slipping robot on
  its pose, tracking the time-varying reference; a different (nonlinear, non-robust) problem.

:class:`CvxpyRobustLMPC` and :class:`QpsolversRobustLMPC` predict with the constant model
of a circle; on a sampled trajectory they refuse the problem (use
:class:`CvxpyTimeVaryingRobustLMPC`).

The two robust peers solve the same QP as :class:`~rlmpc.control.robust.RobustLMPC` and keep its
fallback chain (shifted plan, then emergency law), so on every step where all solvers reach
the optimum their inputs agree to the solvers' tolerances (:func:`first_input_agreement`).

The optional packages are imported inside the constructors; ``pip install "rlmpc[bench]"``
installs them.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from .._checks import FloatArray
from ..control.fallback import PlanFollower
from ..control.laguerre import LaguerreBasis
from ..control.lqr import LinearQuadraticRegulator
from ..control.qp import CondensedQP, QPSolution, QPStatus, TimeVaryingQP, prediction_matrices
from ..control.robust import RobustLMPC
from ..control.step import ControlStep, PlanSource, measured_error
from ..errors import DependencyError, ParameterError
from ..model.error_model import pose_from_error
from ..model.problem import TrackingProblem
from ..sets.tube import TubeTightening

__all__ = [
    "CVXPY_TOLERANCES",
    "CvxpyRobustLMPC",
    "CvxpyTimeVaryingRobustLMPC",
    "DoMpcTracker",
    "QpsolversRobustLMPC",
    "first_input_agreement",
]


def _require(module: str, user: str) -> Any:
    """Import an optional package, or say how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise DependencyError(
            f"{user} needs the optional package {module!r}; install the benchmark extras "
            'with pip install "rlmpc[bench]", or run rlmpc bench --no-peers'
        ) from e


class _RobustPeer:
    """Our offline tube design and online tube law around a QP solved by another solver.

    Subclasses set ``self._planner`` to a :class:`~rlmpc.control.fallback.PlanFollower`
    over their QP. ``step`` computes what
    :meth:`RobustLMPC.step <rlmpc.control.robust.RobustLMPC.step>` does, in plain NumPy: ``u = u_bar + K (e - e_bar)`` (Eq. 14),
    ``e_bar+ = A e_bar + B u_bar`` (Eq. 15).
    """

    robust = True

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None,
                 epsilon: float) -> None:
        if problem.model.time_varying:
            raise ParameterError(
                f"{type(self).__name__} predicts with a constant model and the problem's "
                "reference is a sampled trajectory; use CvxpyTimeVaryingRobustLMPC")
        # The offline part (P, K, Z, E - Z, U - K Z) is ours: it is not what is compared.
        self.design = RobustLMPC(problem, basis, epsilon=epsilon, native=False)
        self.problem = problem
        self.basis = self.design.basis
        self.lqr = self.design.lqr
        tube = self.design.tube
        assert isinstance(tube, TubeTightening)  # a constant model's tube (checked above)
        self.tube: TubeTightening = tube
        self._a, self._b = problem.model.matrices
        self._gain = self.lqr.k
        self._feedforward = problem.model.feedforward
        self.nominal = np.zeros(3)
        self._planner: PlanFollower

    @property
    def decision_variables(self) -> int:
        return self.basis.size

    @property
    def plan(self) -> FloatArray | None:
        """The plan eta applied last step, or None."""
        return self._planner.current_plan

    def reset(self, error: ArrayLike) -> None:
        """Start a run: e_bar = e(0)."""
        self.nominal = measured_error(error).copy()
        self._planner.reset()

    def step(self, error: ArrayLike) -> ControlStep:
        """Wheel speeds for the measured error e; advances the nominal state."""
        e = measured_error(error)
        v, source, solution = self._planner.plan(self.nominal)
        status, iterations, solve_time = solution.status, solution.iterations, solution.solve_time
        u_bar = v if source is PlanSource.EMERGENCY else self._planner.first @ v
        u = u_bar + self._gain @ (e - self.nominal)
        self.nominal = self._a @ self.nominal + self._b @ u_bar
        return ControlStep(self._feedforward + u, u, u_bar, status, source, iterations, solve_time)


# --------------------------------------------------------------------------------- CVXPY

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
# Everything else, "optimal_inaccurate" included, is NUMERICAL_FAILURE: never success.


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


class CvxpyRobustLMPC(_RobustPeer):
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
        cp = _require("cvxpy", "CvxpyRobustLMPC")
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

    It is our :class:`~rlmpc.control.robust.RobustLMPC` for ``problem`` (envelope tube, one QP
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
        cp = _require("cvxpy", "CvxpyTimeVaryingRobustLMPC")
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
        planner = self.design._planner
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


# ------------------------------------------------------------------------------ qpsolvers


class _QpsolversNominalQP:
    """Our condensed QP, handed to ``qpsolvers`` densely each step.

    .. math::

        \\min_\\eta \\tfrac12 \\eta^T H \\eta + (F \\bar e)^T \\eta \\quad\\text{s.t.}\\quad
        \\begin{bmatrix} C \\\\ -C \\end{bmatrix} \\eta \\le
        \\begin{bmatrix} \\bar c - S \\bar e \\\\ -(\\underline c - S \\bar e) \\end{bmatrix}

    (:mod:`rlmpc.control.qp`). ``qpsolvers.solve_problem`` is what ``qpsolvers.solve_qp`` calls; it
    is used here because its ``Solution`` tells whether a solution was found and carries
    the solver's extras (quadprog's iteration count).
    """

    def __init__(self, qpsolvers: Any, qp: CondensedQP, solver: str) -> None:
        self.basis = qp.basis
        self._qp = qp
        self._qpsolvers = qpsolvers
        self.solver = solver
        self._g = np.vstack([qp.constraints, -qp.constraints])

    def solve(self, e0: FloatArray) -> QPSolution:
        f, lower, upper = self._qp.data(e0)
        problem = self._qpsolvers.Problem(self._qp.hessian, f, self._g,
                                          np.concatenate([upper, -lower]))
        try:
            solution = self._qpsolvers.solve_problem(problem, solver=self.solver)
        except (self._qpsolvers.SolverError, ValueError, ArithmeticError):
            solution = None  # a solver that raises instead of reporting: a status, not an error
        if solution is None or not solution.found or solution.x is None \
                or not np.all(np.isfinite(solution.x)):
            return QPSolution(QPStatus.NUMERICAL_FAILURE if solution is None
                              else QPStatus.INFEASIBLE, np.full(self.size, np.nan), -1,
                              math.nan, -1)
        iterations = solution.extras.get("iterations", -1)
        iterations = int(np.ravel(iterations)[0]) if np.size(iterations) else -1
        return QPSolution(QPStatus.OPTIMAL, np.asarray(solution.x, dtype=np.float64),
                          iterations, math.nan, int(QPStatus.OPTIMAL))

    @property
    def size(self) -> int:
        return self.basis.size

    def is_feasible(self, eta: FloatArray, e0: FloatArray) -> bool:
        return self._qp.is_feasible(eta, e0)


class QpsolversRobustLMPC(_RobustPeer):
    """Robust LMPC with our condensed nominal QP solved through ``qpsolvers``.

    Args:
        problem: the tracking problem.
        basis: Laguerre basis (the paper's when None).
        solver: a ``qpsolvers`` solver name (``qpsolvers.available_solvers``).
        epsilon: accuracy of the epsilon-mRPI tube Z.

    ``found = False`` is reported as INFEASIBLE (qpsolvers does not say why a solve
    failed). ``iterations`` is the solver's count when qpsolvers passes one on (quadprog
    does), else -1; ``solve_time`` is NaN: qpsolvers reports no solver time.
    """

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 solver: str = "quadprog", epsilon: float = 1e-5) -> None:
        qpsolvers = _require("qpsolvers", "QpsolversRobustLMPC")
        if solver not in qpsolvers.available_solvers:
            raise DependencyError(
                f"qpsolvers has no solver {solver!r} installed (it has "
                f"{sorted(qpsolvers.available_solvers)}); pip install \"rlmpc[bench]\" "
                "installs quadprog"
            )
        super().__init__(problem, basis, epsilon)
        self.solver = solver
        self.qp = _QpsolversNominalQP(qpsolvers, self.design.qp, solver)
        self._planner = PlanFollower(self.qp, self._gain, self.tube.feedback_lower[0],
                                      self.tube.feedback_upper[0])


# --------------------------------------------------------------------------------- do-mpc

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
        ca = _require("casadi", "DoMpcTracker")
        with warnings.catch_warnings():
            # do-mpc announces every optional feature it cannot load (ONNX, OPC UA, torch)
            warnings.simplefilter("ignore", UserWarning)
            do_mpc = _require("do_mpc", "DoMpcTracker")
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


# ------------------------------------------------------------------------------ agreement


def first_input_agreement(ours: Any, peer: Any, errors: Sequence[ArrayLike] | FloatArray
                          ) -> float:
    """max over the steps of |u_ours - u_peer| and |u_bar_ours - u_bar_peer|, in rad/s.

    Both controllers are reset with ``errors[0]`` and stepped on the same measured errors
    (``errors[0]``, ``errors[1]``, ...), so robust controllers propagate the same nominal
    state while their nominal inputs agree.
    """
    sequence = [np.asarray(e, dtype=np.float64) for e in errors]
    if not sequence:
        raise ValueError("first_input_agreement needs at least one measured error")
    ours.reset(sequence[0])
    peer.reset(sequence[0])
    worst = 0.0
    for e in sequence:
        a, b = ours.step(e), peer.step(e)
        worst = max(worst, float(np.max(np.abs(a.feedback - b.feedback))),
                    float(np.max(np.abs(a.nominal_feedback - b.nominal_feedback))))
    return worst
