"""The entries of ``rlmpc bench``: their names, descriptions and controllers (ours, the
peers', the floor's)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from ..control.controller import LMPC
from ..control.robust import RobustLMPC
from ..model.problem import TrackingProblem
from ..studies.experiment import ExperimentConfig, build_controller

__all__ = [
    "DESCRIPTIONS",
    "FLOOR",
    "OURS",
    "PEERS",
    "TRAJECTORY_PEERS",
    "our_controllers",
    "peer_controllers",
]

OURS = ("robust_lmpc", "lmpc", "mpc", "tube_mpc", "robust_lmpc_estimating",
        "robust_lmpc_python", "lmpc_python")


PEERS = ("cvxpy_robust_lmpc", "qpsolvers_quadprog_robust_lmpc", "do_mpc_nmpc")
TRAJECTORY_PEERS = ("cvxpy_robust_lmpc",)  # the peers that solve a time-varying problem
FLOOR = ("daqp_call", "daqp_inside")
DESCRIPTIONS = {
    "robust_lmpc": "ours: tube LMPC, Laguerre a = 0.9, N = [2, 2]",
    "lmpc": "ours: LMPC, no tube",
    "mpc": "ours: standard MPC (pulse basis), same solver",
    "tube_mpc": "ours: standard tube MPC (pulse basis), same solver",
    "robust_lmpc_estimating": "ours: robust LMPC with online slip estimation (no re-design "
                              "in the timed steps)",
    "robust_lmpc_python": "ours: robust LMPC, the Python step (native=False), the reference",
    "lmpc_python": "ours: LMPC, the Python step (native=False)",
    "cvxpy_robust_lmpc": "peer: the robust LMPC QP (on a trajectory: each sample's window) "
                         "as a parametrised CVXPY problem",
    "qpsolvers_quadprog_robust_lmpc": "peer: the same QP through qpsolvers + quadprog",
    "do_mpc_nmpc": "peer: do-mpc nonlinear MPC of the robot (CasADi + IPOPT)",
    "daqp_call": "floor: daqp.Model update + solve, the Python call alone",
    "daqp_inside": "floor: time inside DAQP as it reports it",
}


def our_controllers(problem: TrackingProblem) -> dict[str, Any]:
    config = ExperimentConfig()  # the paper's Laguerre network and horizon
    out = {name: build_controller(name, problem, config) for name in OURS
           if name not in ("robust_lmpc_estimating", "robust_lmpc_python", "lmpc_python")}
    out["robust_lmpc_python"] = RobustLMPC(problem, native=False)
    out["lmpc_python"] = LMPC(problem, native=False)
    # The estimator runs at every step; on the linear plant its "slip" only reflects d, so
    # re-designs (each the offline design, timed in "design") are kept out of the per-step
    # figure by a redesign step no estimate reaches.
    out["robust_lmpc_estimating"] = build_controller(
        "robust_lmpc", problem, replace(config, estimate_slip=True, redesign_step=0.5))
    return out


def peer_controllers(problem: TrackingProblem) -> dict[str, Any]:
    from .peers import (
        CvxpyRobustLMPC,
        CvxpyTimeVaryingRobustLMPC,
        DoMpcTracker,
        QpsolversRobustLMPC,
    )

    if problem.model.time_varying:  # TRAJECTORY_PEERS
        return {"cvxpy_robust_lmpc": CvxpyTimeVaryingRobustLMPC(problem)}
    return {"cvxpy_robust_lmpc": CvxpyRobustLMPC(problem),
            "qpsolvers_quadprog_robust_lmpc": QpsolversRobustLMPC(problem, solver="quadprog"),
            "do_mpc_nmpc": DoMpcTracker(problem)}
