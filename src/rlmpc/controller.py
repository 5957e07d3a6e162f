"""LMPC (paper Eq. 12) and robust tube LMPC (Eqs. 13-18), online.

Both controllers take the measured tracking error e and return total wheel speeds
``w = w_ff + u``. A step never returns NaN: when the QP is not solved to optimality the
controller falls back, in this order, to

1. the shifted previous plan ``eta <- A_l^T eta`` (exact for Laguerre plans),
   if it still satisfies every constraint of the current QP;
2. the emergency law: the unconstrained optimal gain, saturated to the input box
   (``u = sat(K e)`` for LMPC; ``u_bar = sat(K e_bar)`` inside the tightened box for the
   robust controller, which keeps the tube law ``u = u_bar + K (e - e_bar)`` inside U).

Each step records which was used. An iteration limit is never taken as success.
"""

from __future__ import annotations

import enum
import math
from typing import Literal, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike

from ._checks import FloatArray
from .affine import affine_into
from .errors import MeasurementError, ParameterError, SetComputationError, ShapeError
from .laguerre import LaguerreBasis
from .lqr import LinearQuadraticRegulator
from .mrpi import minimal_rpi_approximation
from .problem import TrackingProblem
from .qp import CondensedQP, QPSolution, QPStatus
from .tube import TubeTightening, certify_invariance, check_invariance, tighten_box

__all__ = ["LMPC", "ControlStep", "PlanSource", "RobustLMPC", "design_tube"]


class PlanSource(enum.IntEnum):
    """Where the applied (nominal) input came from."""

    OPTIMAL = 0
    SHIFTED = 1
    EMERGENCY = 2


_OPTIMAL, _FROM_PLAN, _EMERGENCY = QPStatus.OPTIMAL, PlanSource.OPTIMAL, PlanSource.EMERGENCY
_FLOAT64 = np.dtype(np.float64)


class ControlStep(NamedTuple):
    """One controller step.

    Attributes:
        wheel_speeds: total command w_ff + u, rad/s.
        feedback: u, rad/s.
        nominal_feedback: u_bar (equals u for LMPC).
        status: the QP outcome.
        source: optimal plan, shifted plan or emergency law.
        iterations: QP iterations.
        solve_time: time inside DAQP, s.
    """

    wheel_speeds: FloatArray
    feedback: FloatArray
    nominal_feedback: FloatArray
    status: QPStatus
    source: PlanSource
    iterations: int
    solve_time: float


def _measured(error: ArrayLike) -> FloatArray:
    if (type(error) is np.ndarray and error.dtype is _FLOAT64 and error.shape == (3,)
            and error.strides == (8,)):
        x, y, theta = error.tolist()
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(theta):
            return error
    try:
        e = np.asarray(error, dtype=np.float64)
    except (TypeError, ValueError):
        e = None
    if e is None or e.shape != (3,):
        got = f"{error!r}" if e is None else f"shape {e.shape}: {error!r}"
        raise ShapeError(
            f"measured error must be 3 numbers [e_x m, e_y m, e_theta rad], got {got}"
        )
    if not np.isfinite(e).all():
        raise MeasurementError(
            f"measured error {e.tolist()} is not finite; check the pose estimate before "
            "calling the controller"
        )
    return np.ascontiguousarray(e)


def _output_maps(input_map: FloatArray, first: FloatArray,
                 inputs: int) -> tuple[FloatArray, FloatArray]:
    """(map of [u(0); rest], the same map of [eta; rest]) with u(0) = L_0 eta, in Fortran
    order, the fast layout of :mod:`rlmpc.affine`."""
    on_plan = np.hstack([input_map[:, :inputs] @ first, input_map[:, inputs:]])
    return np.asfortranarray(input_map), np.asfortranarray(on_plan)


class PlanQP(Protocol):
    """What the fallback chain needs of a QP: its basis, a typed solve and a feasibility test.

    :class:`~rlmpc.qp.CondensedQP` is one; a QP solved by another solver can be another.
    """

    @property
    def basis(self) -> LaguerreBasis: ...

    def solve(self, e0: FloatArray) -> QPSolution: ...

    def is_feasible(self, eta: FloatArray, e0: FloatArray) -> bool: ...


class _PlanFollower:
    """Shared machinery: a condensed QP, the previous plan and the fallback chain."""

    def __init__(self, qp: PlanQP, gain: FloatArray, lower: FloatArray,
                 upper: FloatArray) -> None:
        self.qp = qp
        self.gain = gain
        self.first = qp.basis.first_input_map()
        self._shift = qp.basis.shift
        self._emergency_bounds = (lower, upper)  # first-step input box of the QP
        self._plan: FloatArray | None = None  # the plan applied last step, if any

    def reset(self) -> None:
        self._plan = None

    @property
    def current_plan(self) -> FloatArray | None:
        """The plan eta applied last step (None after reset or the emergency law)."""
        return self._plan

    def plan(self, e0: FloatArray) -> tuple[FloatArray, PlanSource, QPSolution]:
        """(v, source, solution) from initial state e0.

        v is the applied plan eta (source OPTIMAL or SHIFTED, u(0) = L_0 eta) or, for the
        emergency law, the input u(0) itself; ``solution`` is this step's QP outcome.
        """
        solution = self.qp.solve(e0)
        if solution.status is _OPTIMAL:
            self._plan = solution.eta
            return solution.eta, _FROM_PLAN, solution
        if self._plan is not None:
            shifted = self._shift @ self._plan
            if self.qp.is_feasible(shifted, e0):
                self._plan = shifted
                return shifted, PlanSource.SHIFTED, solution
        self._plan = None
        lower, upper = self._emergency_bounds
        return np.minimum(np.maximum(self.gain @ e0, lower), upper), PlanSource.EMERGENCY, \
            solution


class LMPC:
    """Laguerre MPC of Eq. (12) on the measured error, no tube.

    With ``LaguerreBasis.pulse(2, Np)`` this is standard MPC (2 Np decision variables).
    """

    robust = False

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 max_iterations: int = 1000) -> None:
        self.problem = problem
        self.basis = LaguerreBasis() if basis is None else basis
        a, b = problem.model.matrices
        self.lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
        lower, upper = problem.feedback_bounds
        steps = self.basis.horizon
        self.qp = CondensedQP(
            a, b, problem.q, problem.r, self.lqr.p, self.basis,
            (-problem.error_limit, problem.error_limit),
            (np.tile(lower, (steps, 1)), np.tile(upper, (steps, 1))),
            max_iterations=max_iterations,
        )
        self._planner = _PlanFollower(self.qp, self.lqr.k, lower, upper)
        # [w; u] = [w_ff; 0] + [I; I] u(0)
        m = lower.size
        self._input_map, self._plan_map = _output_maps(np.vstack([np.eye(m), np.eye(m)]),
                                                       self._planner.first, m)
        self._output_base = np.concatenate([problem.model.feedforward, np.zeros(m)])
        self._inputs = m

    @property
    def decision_variables(self) -> int:
        return self.basis.size

    @property
    def plan(self) -> FloatArray | None:
        """The Laguerre plan eta applied last step, or None (before the first step, or when
        the emergency law was applied)."""
        return self._planner.current_plan

    def reset(self, error: ArrayLike) -> None:
        """Forget the previous plan (call at the start of a run)."""
        _measured(error)
        self._planner.reset()

    def step(self, error: ArrayLike) -> ControlStep:
        """Wheel speeds for the measured error e."""
        e = _measured(error)
        v, source, solution = self._planner.plan(e)
        out = np.empty(self._output_base.size)
        affine_into(out, self._input_map if source is _EMERGENCY else self._plan_map,
                    self._output_base, v)
        m = self._inputs
        return ControlStep(out[:m], out[m:], out[m:], solution.status, source,
                           solution.iterations, solution.solve_time)


Verification = Literal["certificate", "facets"]


def design_tube(problem: TrackingProblem, lqr: LinearQuadraticRegulator, horizon: int,
                epsilon: float = 1e-5, flat_inflation: float = 1e-3,
                verification: Verification = "certificate") -> TubeTightening:
    """K, Z, the invariance check and E - Z, U - K Z for ``problem``.

    ``verification`` picks how ``A_K Z + D subseteq Z`` is checked (see
    :class:`~rlmpc.tube.InvarianceCheck`): "certificate" (default) checks Rakovic et al.'s
    sufficient condition on the facets of D' (a fraction of a millisecond); "facets" checks
    the containment itself on every facet of Z (thousands; tens of milliseconds).

    Raises SetComputationError if Z fails its invariance check and EmptyTightenedSetError
    if a tightened set is empty.
    """
    if verification not in ("certificate", "facets"):
        raise ParameterError(
            f"verification must be 'certificate' or 'facets', got {verification!r}"
        )
    a_k = lqr.closed_loop
    rpi = minimal_rpi_approximation(a_k, problem.disturbance, epsilon, flat_inflation)
    if verification == "facets":
        check = check_invariance(a_k, rpi.set, problem.disturbance)
    else:
        check = certify_invariance(a_k, rpi, problem.disturbance)
    if not check.invariant:
        raise SetComputationError(
            f"Z fails its invariance check by {check.max_violation:.3g} (> {check.tolerance:g}); "
            "lower epsilon or report this model"
        )
    disturbance_bound = problem.disturbance.halfwidths()
    error_lower, error_upper = tighten_box(
        -problem.error_limit, problem.error_limit, rpi.set, "E - Z",
        f"the tube for D with half-widths {disturbance_bound.tolist()}",
    )
    lower, upper = problem.feedback_bounds
    feedback_lower, feedback_upper = tighten_box(
        np.tile(lower, (horizon, 1)), np.tile(upper, (horizon, 1)), rpi.set.linear_map(lqr.k),
        "U - K Z", f"K Z for D with half-widths {disturbance_bound.tolist()}",
    )
    if np.any(feedback_lower > 0.0) or np.any(feedback_upper < 0.0):
        raise SetComputationError(
            f"U - K Z = [{feedback_lower[0].tolist()}, {feedback_upper[0].tolist()}] excludes "
            "u = 0, so the nominal robot cannot follow the reference; shrink D or widen the "
            "wheel-speed bounds"
        )
    return TubeTightening(lqr.k, a_k, rpi, check, error_lower, error_upper,
                          feedback_lower, feedback_upper)


class RobustLMPC:
    """Tube-based robust LMPC (Eqs. 13-18).

    The nominal error e_bar starts at the first measured error (``reset``) and is propagated
    as ``e_bar+ = A e_bar + B u_bar`` (Eq. 15); the nominal QP is Eq. (12) from e_bar with
    E - Z and U(k) - K Z, and the applied input is ``u = u_bar + K (e - e_bar)`` (Eq. 14).
    """

    robust = True

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 epsilon: float = 1e-5, flat_inflation: float = 1e-3,
                 max_iterations: int = 1000, verification: Verification = "certificate") -> None:
        self.problem = problem
        self.basis = LaguerreBasis() if basis is None else basis
        a, b = problem.model.matrices
        self.lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
        self.tube = design_tube(problem, self.lqr, self.basis.horizon, epsilon, flat_inflation,
                                verification)
        self.qp = CondensedQP(
            a, b, problem.q, problem.r, self.lqr.p, self.basis,
            (self.tube.error_lower, self.tube.error_upper),
            (self.tube.feedback_lower, self.tube.feedback_upper),
            max_iterations=max_iterations,
        )
        self._planner = _PlanFollower(self.qp, self.lqr.k, self.tube.feedback_lower[0],
                                      self.tube.feedback_upper[0])
        self.nominal = np.zeros(3)
        # One affine map of [u_bar; e; e_bar] gives, row blocks in this order, the command
        # w = w_ff + u, Eq. (14)'s u = u_bar + K (e - e_bar), u_bar itself and Eq. (15)'s
        # e_bar+ = A e_bar + B u_bar; with u_bar = L_0 eta it acts on the plan directly.
        n, m = b.shape
        k, eye, zero = self.lqr.k, np.eye(m), np.zeros
        on_input = np.block([[eye, k, -k], [eye, k, -k], [eye, zero((m, 2 * n))],
                             [b, zero((n, n)), a]])
        self._input_map, self._plan_map = _output_maps(on_input, self._planner.first, m)
        self._output_base = np.concatenate([problem.model.feedforward, zero(2 * m + n)])
        self._inputs = m

    @property
    def decision_variables(self) -> int:
        return self.basis.size

    @property
    def plan(self) -> FloatArray | None:
        """The Laguerre plan eta applied last step, or None (before the first step, or when
        the emergency law was applied)."""
        return self._planner.current_plan

    def reset(self, error: ArrayLike) -> None:
        """Start a run: e_bar = e(0), so e - e_bar = 0 lies in Z."""
        self.nominal = _measured(error).copy()
        self._planner.reset()

    def step(self, error: ArrayLike) -> ControlStep:
        """Wheel speeds for the measured error e; advances the nominal state."""
        e = _measured(error)
        nominal = self.nominal
        v, source, solution = self._planner.plan(nominal)
        out = np.empty(self._output_base.size)
        affine_into(out, self._input_map if source is _EMERGENCY else self._plan_map,
                    self._output_base, v, e, nominal)
        m = self._inputs
        self.nominal = out[3 * m:]
        return ControlStep(out[:m], out[m:2 * m], out[2 * m:3 * m], solution.status, source,
                           solution.iterations, solution.solve_time)
