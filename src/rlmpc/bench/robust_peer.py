"""What the peers share: importing an optional package or saying how to install it, and
our offline tube design with the online tube law around a QP another solver solves."""

from __future__ import annotations

import importlib
import importlib.metadata
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray
from ..control.fallback import PlanFollower
from ..control.laguerre import LaguerreBasis
from ..control.robust import RobustLMPC
from ..control.step import ControlStep, PlanSource, measured_error
from ..errors import DependencyError, ParameterError
from ..model.problem import TrackingProblem
from ..sets.tube import TubeTightening

__all__ = ["RobustPeer", "require_optional"]


def require_optional(module: str, user: str) -> Any:
    """Import an optional package, or say how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise DependencyError(
            f"{user} needs the optional package {module!r}; install the benchmark extras "
            'with pip install "rlmpc[bench]", or run rlmpc bench --no-peers'
        ) from e


class RobustPeer:
    """Our offline tube design and online tube law around a QP solved by another solver.

    Subclasses set ``self._planner`` to a :class:`~rlmpc.control.controller._PlanFollower`
    over their QP. ``step`` computes what
    :meth:`RobustLMPC.step <rlmpc.control.controller.RobustLMPC.step>` does, in plain NumPy: ``u = u_bar + K (e - e_bar)`` (Eq. 14),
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
