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

Any other path is a sampled :class:`Trajectory` (``figure_eight_trajectory``,
``waypoint_trajectory``, ``trajectory_from_csv``, ...) in the problem's model; the same
controllers then predict along it and their tube holds over its speed envelope.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .control.controller import LMPC
from .control.envelope import EnvelopeTube, design_envelope_tube
from .control.laguerre import LaguerreBasis, laguerre_network
from .control.lqr import LinearQuadraticRegulator, check_stabilisable
from .control.qp import CondensedQP, QPSolution, QPStatus, TimeVaryingQP
from .control.robust import RobustLMPC, design_tube
from .control.step import ControlStep, PlanSource
from .errors import (
    CampaignError,
    ControllerStateError,
    DependencyError,
    EmptyTightenedSetError,
    MeasurementError,
    NotStabilisableError,
    ParameterError,
    PathError,
    RlmpcError,
    ScenarioError,
    SetComputationError,
    ShapeError,
    SolverError,
)
from .model.error_model import ErrorModel, pose_from_error, tracking_error, wrap_angle
from .model.path_files import trajectory_from_csv
from .model.paths import (
    circle_trajectory,
    figure_eight_trajectory,
    line_trajectory,
    random_smooth_path,
    timed_trajectory,
    waypoint_trajectory,
)
from .model.plant import LinearPlant, NonlinearPlant, draw_disturbances, draw_slips
from .model.problem import TrackingProblem, paper_problem, slip_disturbance_set
from .model.profile import SpeedLimits
from .model.reference import CircleReference, SpeedEnvelope
from .model.robot import DifferentialDriveRobot
from .model.trajectory import Trajectory
from .sets.mrpi import MinimalRPIApproximation, minimal_rpi_approximation
from .sets.tube import InvarianceCheck, TubeTightening, certify_invariance, check_invariance
from .sets.zonotope import Zonotope
from .studies.campaign import CampaignResult, run_campaign
from .studies.campaign_spec import CampaignSpec
from .studies.experiment import CONTROLLERS, ExperimentConfig, ExperimentResult, run_experiment
from .studies.scenario import Scenario, load_scenario, paper_scenario
from .studies.schema import scenario_json_schema
from .studies.simulation import ClosedLoopResult, simulate

__all__ = [
    "CONTROLLERS",
    "CampaignError",
    "CampaignResult",
    "CampaignSpec",
    "CircleReference",
    "ClosedLoopResult",
    "CondensedQP",
    "ControlStep",
    "ControllerStateError",
    "DependencyError",
    "DifferentialDriveRobot",
    "EmptyTightenedSetError",
    "EnvelopeTube",
    "ErrorModel",
    "ExperimentConfig",
    "ExperimentResult",
    "InvarianceCheck",
    "LMPC",
    "LaguerreBasis",
    "LinearPlant",
    "LinearQuadraticRegulator",
    "MeasurementError",
    "MinimalRPIApproximation",
    "NonlinearPlant",
    "NotStabilisableError",
    "ParameterError",
    "PathError",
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
    "SpeedEnvelope",
    "SpeedLimits",
    "TimeVaryingQP",
    "TrackingProblem",
    "Trajectory",
    "TubeTightening",
    "Zonotope",
    "__version__",
    "certify_invariance",
    "check_invariance",
    "check_stabilisable",
    "circle_trajectory",
    "design_envelope_tube",
    "design_tube",
    "draw_disturbances",
    "draw_slips",
    "figure_eight_trajectory",
    "laguerre_network",
    "line_trajectory",
    "load_scenario",
    "minimal_rpi_approximation",
    "paper_problem",
    "paper_scenario",
    "pose_from_error",
    "random_smooth_path",
    "run_campaign",
    "run_experiment",
    "scenario_json_schema",
    "simulate",
    "slip_disturbance_set",
    "tracking_error",
    "timed_trajectory",
    "trajectory_from_csv",
    "waypoint_trajectory",
    "wrap_angle",
]
