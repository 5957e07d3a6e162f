"""Our condensed QP handed to ``qpsolvers`` (quadprog by default) inside the tube law."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._checks import FloatArray
from ..control.fallback import PlanFollower
from ..control.laguerre import LaguerreBasis
from ..control.qp import CondensedQP, QPSolution, QPStatus
from ..errors import DependencyError
from ..model.problem import TrackingProblem
from .robust_peer import RobustPeer, require_optional

__all__ = ["QpsolversRobustLMPC"]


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


class QpsolversRobustLMPC(RobustPeer):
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
        qpsolvers = require_optional("qpsolvers", "QpsolversRobustLMPC")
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
