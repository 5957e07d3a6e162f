"""The plan of one step and its fallback chain (see :mod:`rlmpc.control.controller`).

:class:`PlanFollower` solves the condensed QP and, when it is not solved to optimality,
falls back in order to the shifted previous plan (if it passes the current QP's feasibility
check), the relaxed QP (no state rows) and the emergency law (the centre gain, saturated to
the input box), recording which one was applied.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .._checks import FloatArray
from ..errors import ParameterError
from ..model.problem import TrackingProblem
from .design import FollowerDesign
from .laguerre import LaguerreBasis
from .lqr import LinearQuadraticRegulator
from .qp import Condensation, CondensedQP, QPSolution, QPStatus, TimeVaryingQP, WindowSource
from .step import PlanSource, overflow_error

__all__ = ["PlanFollower", "PlanQP", "plan_follower"]

_OPTIMAL, _FROM_PLAN = QPStatus.OPTIMAL, PlanSource.OPTIMAL


class PlanQP(Protocol):
    """What the fallback chain needs of a QP: its basis, a typed solve and a feasibility test.

    :class:`~rlmpc.control.qp.CondensedQP` is one; a QP solved by another solver can be another.
    """

    @property
    def basis(self) -> LaguerreBasis: ...

    def solve(self, e0: FloatArray, ref: FloatArray | None = None) -> QPSolution: ...

    def is_feasible(self, eta: FloatArray, e0: FloatArray,
                    ref: FloatArray | None = None) -> bool: ...


class PlanFollower:
    """Shared machinery: a condensed QP, the previous plan and the fallback chain."""

    def __init__(self, qp: PlanQP, gain: FloatArray, lower: FloatArray | None,
                 upper: FloatArray | None, relaxed: PlanQP | None = None,
                 emergency: WindowSource | None = None) -> None:
        """``lower``, ``upper``: the emergency law's box, shape (m,) (the QP's first-step
        input box); or, along a trajectory, None and ``emergency`` the reference and rule
        whose input box at sample k is the box of that sample."""
        self.qp = qp
        self.relaxed = relaxed
        self.gain = gain
        self.first = qp.basis.first_input_map()
        self._shift = qp.basis.shift
        self._emergency = emergency
        if emergency is None:
            if lower is None or upper is None:
                raise ParameterError("the emergency box needs lower and upper bounds, or "
                                     "the per-sample rule of a trajectory")
            self._emergency_lower, self._emergency_upper = (
                np.asarray(lower, dtype=np.float64).reshape(-1),
                np.asarray(upper, dtype=np.float64).reshape(-1))
        self._plan: FloatArray | None = None  # the plan applied last step, if any
        self._windowed = False  # time-varying QPs, selected per sample
        self._sample = 0  # the sample planned for (0 on a constant model)

    @property
    def shift(self) -> FloatArray:
        """A_l^T (size x size): the shifted plan is ``shift @ eta``."""
        return self._shift

    def emergency_box(self, k: int = 0) -> tuple[FloatArray, FloatArray]:
        """(lower, upper), (m,) each: the emergency law's box at sample k (along a
        trajectory computed from the sample's feedforward; else the one box)."""
        if self._emergency is None:
            return self._emergency_lower, self._emergency_upper
        lower, upper = self._emergency.input_boxes(k, 1)
        return lower[0], upper[0]

    def without_relaxed(self) -> PlanFollower:
        """A new follower of the same QP, gain and emergency box with no relaxed plan: the
        chain of a QP whose state rows must never be dropped (a certified tube's), the
        optimal plan, the shifted plan, then the emergency law."""
        if self._emergency is not None:  # along a trajectory: the per-sample box rule
            return PlanFollower(self.qp, self.gain, None, None, emergency=self._emergency)
        return PlanFollower(self.qp, self.gain, self._emergency_lower, self._emergency_upper)

    def design(self) -> FollowerDesign:
        """This follower as part of the designed controller
        (:class:`~rlmpc.control.design.FollowerDesign`); its QPs must be
        :class:`~rlmpc.control.qp.CondensedQP` or :class:`~rlmpc.control.qp.TimeVaryingQP`
        (the C step's)."""
        qps = [q for q in (self.qp, self.relaxed) if q is not None]
        if not all(isinstance(q, (CondensedQP, TimeVaryingQP)) for q in qps):
            raise ParameterError("the designed controller holds CondensedQP (or TimeVaryingQP) "
                                 f"QPs, got {', '.join(type(q).__name__ for q in qps)}")
        return FollowerDesign(
            qp=self.qp.design(),  # type: ignore[attr-defined]
            relaxed=None if self.relaxed is None else self.relaxed.design(),  # type: ignore[attr-defined]
            gain=self.gain, first=self.first, shift=self._shift,
            emergency_box=None if self._emergency is None else self._emergency.inputs,
            emergency_lower=None if self._emergency is not None else self._emergency_lower,
            emergency_upper=None if self._emergency is not None else self._emergency_upper)

    def select(self, k: int) -> None:
        """Time-varying QPs: plan for sample k from now on (the relaxed QP and the
        emergency box follow only when the chain reaches them)."""
        self._windowed = True
        self._sample = k
        self.qp.select(k)  # type: ignore[attr-defined]

    def reset(self) -> None:
        self._plan = None

    @property
    def current_plan(self) -> FloatArray | None:
        """The plan eta applied last step (None after reset or the emergency law)."""
        return self._plan

    def adopt(self, plan: FloatArray | None) -> None:
        """Take a plan applied by another follower (or None) as the previous plan."""
        self._plan = plan

    def plan(self, e0: FloatArray,
             ref: FloatArray | None = None) -> tuple[FloatArray, PlanSource, QPSolution]:
        """(v, source, solution) from initial state e0 (and input-step reference ``ref``,
        for a QP with input-step rows).

        v is the applied plan eta (source OPTIMAL or SHIFTED, u(0) = L_0 eta) or, for the
        emergency law, the input u(0) itself; ``solution`` is this step's QP outcome.
        """
        solution = self.qp.solve(e0) if ref is None else self.qp.solve(e0, ref)
        if solution.status is _OPTIMAL:
            self._plan = solution.eta
            return solution.eta, _FROM_PLAN, solution
        if self._plan is not None:
            shifted = self._shift @ self._plan
            if (self.qp.is_feasible(shifted, e0) if ref is None
                    else self.qp.is_feasible(shifted, e0, ref)):
                self._plan = shifted
                return shifted, PlanSource.SHIFTED, solution
        if self.relaxed is not None:
            if self._windowed:
                self.relaxed.select(self._sample)  # type: ignore[attr-defined]
            relaxed = self.relaxed.solve(e0) if ref is None else self.relaxed.solve(e0, ref)
            if relaxed.status is _OPTIMAL:
                self._plan = relaxed.eta
                return relaxed.eta, PlanSource.RELAXED, solution
        lower, upper = self.emergency_box(self._sample)
        with np.errstate(over="ignore", invalid="ignore"):
            gain = self.gain @ e0
        if not np.isfinite(gain).all():
            raise overflow_error(e0)
        self._plan = None
        return np.minimum(np.maximum(gain, lower), upper), PlanSource.EMERGENCY, solution


def plan_follower(problem: TrackingProblem, basis: LaguerreBasis,
                   lqr: LinearQuadraticRegulator, error_bounds: tuple[FloatArray, FloatArray],
                   input_bounds: tuple[FloatArray, FloatArray],
                   step_bounds: tuple[FloatArray, FloatArray] | None,
                   max_iterations: int, condensation: Condensation,
                   terminal: tuple[FloatArray, FloatArray, FloatArray] | None = None,
                   first_state: tuple[FloatArray, FloatArray, FloatArray] | None = None,
                   relaxed: bool = True) -> PlanFollower:
    """The condensed QP of Eq. (12) for these bounds, its relaxed twin (no state rows; none
    with ``relaxed=False``) and the fallback chain over them; ``input_bounds`` are (Np, m)
    boxes; ``terminal`` adds terminal rows on e_Np, ``first_state`` rows on e_1, to the first
    QP only."""
    a, b = problem.model.matrices
    planned = CondensedQP(a, b, problem.q, problem.r, lqr.p, basis, error_bounds, input_bounds,
                          max_iterations=max_iterations, input_step_bounds=step_bounds,
                          condensation=condensation, terminal=terminal, first_state=first_state)
    twin = CondensedQP(a, b, problem.q, problem.r, lqr.p, basis, None, input_bounds,
                       max_iterations=max_iterations, input_step_bounds=step_bounds,
                       condensation=condensation) if relaxed else None
    return PlanFollower(planned, lqr.k, input_bounds[0][0], input_bounds[1][0], twin)


def untightened_steps(problem: TrackingProblem,
                       horizon: int) -> tuple[FloatArray, FloatArray] | None:
    limit = problem.wheel_step_limit
    if limit is None:
        return None
    return np.tile(-limit, (horizon, 1)), np.tile(limit, (horizon, 1))
