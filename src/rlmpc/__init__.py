"""rlmpc: robust Laguerre tube MPC for differential-drive robots whose wheels slip.

The method of "Robust Laguerre based model predictive control of nonholonomic mobile robots
under slip conditions": tube-based MPC whose input sequence is parametrised by discrete
Laguerre functions, solved as a small condensed QP with DAQP.

Quick use::

    import rlmpc
    problem = rlmpc.paper_problem()
    controller = rlmpc.RobustLMPC(problem)
    controller.reset(e0)
    command = controller.step(e)       # command.wheel_speeds, command.status, ...
"""

from __future__ import annotations

__version__ = "0.1.0"

from .campaign import CampaignResult, CampaignSpec, run_campaign
from .controller import LMPC, ControlStep, PlanSource, RobustLMPC, design_tube
from .error_model import ErrorModel, pose_from_error, tracking_error, wrap_angle
from .errors import (
    CampaignError,
    DependencyError,
    EmptyTightenedSetError,
    MeasurementError,
    NotStabilisableError,
    ParameterError,
    RlmpcError,
    ScenarioError,
    SetComputationError,
    ShapeError,
    SolverError,
)
from .experiment import CONTROLLERS, ExperimentConfig, ExperimentResult, run_experiment
from .laguerre import LaguerreBasis, laguerre_network
from .lqr import LinearQuadraticRegulator, check_stabilisable
from .mrpi import MinimalRPIApproximation, minimal_rpi_approximation
from .plant import LinearPlant, NonlinearPlant, draw_disturbances, draw_slips
from .problem import TrackingProblem, paper_problem, slip_disturbance_set
from .qp import CondensedQP, QPSolution, QPStatus
from .reference import CircleReference
from .robot import DifferentialDriveRobot
from .scenario import Scenario, load_scenario, paper_scenario
from .simulation import ClosedLoopResult, simulate
from .tube import InvarianceCheck, TubeTightening, certify_invariance, check_invariance
from .zonotope import Zonotope

__all__ = [
    "CONTROLLERS",
    "LMPC",
    "CampaignError",
    "CampaignResult",
    "CampaignSpec",
    "CircleReference",
    "ClosedLoopResult",
    "CondensedQP",
    "ControlStep",
    "DependencyError",
    "DifferentialDriveRobot",
    "EmptyTightenedSetError",
    "ErrorModel",
    "ExperimentConfig",
    "ExperimentResult",
    "InvarianceCheck",
    "LaguerreBasis",
    "LinearPlant",
    "LinearQuadraticRegulator",
    "MeasurementError",
    "MinimalRPIApproximation",
    "NonlinearPlant",
    "NotStabilisableError",
    "ParameterError",
    "PlanSource",
    "QPSolution",
    "QPStatus",
    "RlmpcError",
    "RobustLMPC",
    "Scenario",
    "ScenarioError",
    "SetComputationError",
    "ShapeError",
    "SolverError",
    "TrackingProblem",
    "TubeTightening",
    "Zonotope",
    "__version__",
    "certify_invariance",
    "check_invariance",
    "check_stabilisable",
    "design_tube",
    "draw_disturbances",
    "draw_slips",
    "laguerre_network",
    "load_scenario",
    "minimal_rpi_approximation",
    "paper_problem",
    "paper_scenario",
    "pose_from_error",
    "run_campaign",
    "run_experiment",
    "simulate",
    "slip_disturbance_set",
    "tracking_error",
    "wrap_angle",
]
