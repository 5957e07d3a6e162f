"""The controllers a user would pick instead of ours, behind the same interface.

Each takes a :class:`~rlmpc.model.problem.TrackingProblem` and offers ``robust``,
``decision_variables``, ``reset(error)`` and ``step(error) -> ControlStep``, so a benchmark
can time "measured error in, wheel command out" for all of them alike.

- :class:`CvxpyRobustLMPC`: the nominal QP of Eq. (12) from e_bar (Eq. 15) written as a
  parametrised CVXPY problem (DPP: compiled once, re-solved with new data), solved by the
  solver CVXPY picks, with our offline tube design and the tube law of Eq. (14).
- :class:`CvxpyTimeVaryingRobustLMPC`: the same on a sampled trajectory: our
  :class:`~rlmpc.control.controller.RobustLMPC` (envelope tube, per-sample maps and feedforward)
  whose planner solves each sample's QP window as a parametrised CVXPY problem.
- :class:`QpsolversRobustLMPC`: our condensed QP (:class:`~rlmpc.control.qp.CondensedQP`) handed
  densely to ``qpsolvers`` each step (quadprog by default), same tube law.
- :class:`DoMpcTracker`: do-mpc's nonlinear MPC (CasADi + IPOPT) of the slipping robot on
  its pose, tracking the time-varying reference; a different (nonlinear, non-robust) problem.

:class:`CvxpyRobustLMPC` and :class:`QpsolversRobustLMPC` predict with the constant model
of a circle; on a sampled trajectory they refuse the problem (use
:class:`CvxpyTimeVaryingRobustLMPC`).

The two robust peers solve the same QP as :class:`~rlmpc.control.controller.RobustLMPC` and keep its
fallback chain (shifted plan, then emergency law), so on every step where all solvers reach
the optimum their inputs agree to the solvers' tolerances (:func:`first_input_agreement`).

The optional packages are imported inside the constructors; ``pip install "rlmpc[bench]"``
installs them.

The peers live in one module each (:mod:`~rlmpc.bench.cvxpy_peers`,
:mod:`~rlmpc.bench.qpsolvers_peer`, :mod:`~rlmpc.bench.do_mpc_peer`, what they share in
:mod:`~rlmpc.bench.robust_peer`, :func:`first_input_agreement` in
:mod:`~rlmpc.bench.agreement`); this module gathers them.
"""

from __future__ import annotations

from .agreement import first_input_agreement
from .cvxpy_peers import CVXPY_TOLERANCES, CvxpyRobustLMPC, CvxpyTimeVaryingRobustLMPC
from .do_mpc_peer import DoMpcTracker
from .qpsolvers_peer import QpsolversRobustLMPC

__all__ = [
    "CVXPY_TOLERANCES",
    "CvxpyRobustLMPC",
    "CvxpyTimeVaryingRobustLMPC",
    "DoMpcTracker",
    "QpsolversRobustLMPC",
    "first_input_agreement",
]
