"""What a validated scenario builds: its robot, reference, tracking problem, Laguerre basis,
run settings, plant and MuJoCo robot, and the memory its controllers' QPs would take.

Every function takes a :class:`~rlmpc.studies.scenario_value.Scenario` (the value a file
loads to) and is called as ``build.problem(scenario)``: the value builds nothing itself. The
scenario is read, never changed, and nothing here reads a file but the reference's path file.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from .. import limits
from .._checks import show
from ..control.envelope import centre_regulator, design_envelope_tube, profile_limits
from ..control.laguerre import LaguerreBasis
from ..errors import ParameterError, PathError, RlmpcError, ScenarioError
from ..model.error_model import ErrorModel
from ..model.path_files import trajectory_from_csv
from ..model.paths import (
    figure_eight_trajectory,
    line_trajectory,
    random_smooth_path,
    waypoint_trajectory,
)
from ..model.plant import PlantSpec, SlipEvent
from ..model.problem import TrackingProblem, slip_disturbance_set
from ..model.profile import SpeedLimits
from ..model.reference import CircleReference, Reference, SpeedEnvelope
from ..model.robot import DifferentialDriveRobot
from ..model.trajectory import Trajectory
from ..robots.mujoco_robot import MujocoRobot
from ..sets.zonotope import Zonotope
from .experiment import CONTROLLERS, ExperimentConfig
from .scenario_value import Scenario

__all__ = [
    "PROFILED_KINDS", "basis", "check_sizes", "envelope", "experiment_config", "mujoco_robot",
    "plant_spec", "problem", "problem_on", "reference", "reference_samples", "robot",
    "run_refusal", "run_steps", "sizing_points", "speed_limits", "window_refusal",
]

PROFILED_KINDS = ("waypoints", "file", "random")  # paths a speed profile times
_PROFILE_FITS = 4  # re-timings of a path for its tube's margin
_LAGUERRE_CONTROLLERS = ("lmpc", "robust_lmpc")  # the others use the pulse basis (m Np)
_SAMPLE_KEYS = ("path_seed", "max_speed", "figure_eight_period")  # grid keys that change N


def robot(scenario: Scenario) -> DifferentialDriveRobot:
    """The model's robot (the ``[robot]`` table)."""
    return DifferentialDriveRobot(scenario.wheel_radius, scenario.track_width,
                                  *scenario.nominal_slip)


def speed_limits(scenario: Scenario) -> SpeedLimits:
    """What the speed profile of an untimed path respects (the ``[profile]`` table)."""
    return SpeedLimits(
        robot(scenario), (scenario.wheel_speed_bounds[0], scenario.wheel_speed_bounds[1]),
        scenario.wheel_acceleration, scenario.wheel_margin, scenario.acceleration_share,
        scenario.max_acceleration, scenario.min_speed, scenario.max_speed,
        max_turn_rate=scenario.max_turn_rate)


def reference(scenario: Scenario, within: SpeedLimits | None = None) -> Reference:
    """The reference of the ``[reference]`` table: the circle, or a sampled trajectory
    (untimed paths timed within ``within``, by default :func:`speed_limits`)."""
    s = scenario
    kind = s.reference_kind
    within = speed_limits(s) if within is None else within
    if kind == "circle":
        return CircleReference(s.radius, s.angular_rate, s.clockwise, s.center[0], s.center[1],
                               s.phase)
    if kind == "line":
        return line_trajectory(s.line_length, s.line_speed, s.ts,
                               (s.line_start[0], s.line_start[1], s.line_heading))
    if kind == "figure_eight":
        return figure_eight_trajectory(s.figure_eight_size, s.figure_eight_period, s.ts,
                                       s.laps, s.center)
    if kind == "waypoints":
        if s.waypoints is None:
            raise PathError("reference.kind = \"waypoints\" needs reference.points = "
                            "[[x, y], ...] (at least 2 points, in m)")
        return waypoint_trajectory(np.array(s.waypoints), s.ts, within, s.closed)
    if kind == "file":
        if s.path_file is None:
            raise PathError("reference.kind = \"file\" needs reference.path = \"...\" (a "
                            "CSV of t, x, y, theta or of x, y, relative to the scenario)")
        return trajectory_from_csv(s.path_file, s.ts, within, s.closed)
    points = random_smooth_path(s.path_seed, s.path_count, s.path_step, s.path_max_turn)
    return waypoint_trajectory(points, s.ts, within, s.closed)


def _timed_for_the_tube(scenario: Scenario, path: Reference,
                        problem: TrackingProblem) -> Reference:
    """An untimed path re-timed until its feedforward leaves the room its tube needs:
    the profile keeps ``wheel_margin`` free at the wheel limits and uses
    ``acceleration_share`` of the acceleration limit, and when the tube of the path's
    envelope needs more (h_KZ, or a smaller step than the share allows), they are
    fitted to it (:func:`~rlmpc.control.envelope.profile_limits`) and the path timed
    again, a few times at most (a slower profile changes the envelope and so the tube).
    A path the design cannot serve is returned as it is: the controller says why."""
    if scenario.reference_kind not in PROFILED_KINDS or not isinstance(path, Trajectory):
        return path
    within = speed_limits(scenario)
    timed: Trajectory = path
    for _ in range(_PROFILE_FITS):
        at = replace(problem, model=replace(problem.model, reference=timed))
        hull = at.envelope or SpeedEnvelope.of(timed, timed.steps + scenario.horizon)
        try:
            tube = design_envelope_tube(at, hull, centre_regulator(at, hull), scenario.horizon,
                                        scenario.epsilon, check_feedforward=False)
        except RlmpcError:
            return timed
        fitted = profile_limits(within, tube, scenario.ts)
        if fitted is None:
            return timed
        within = fitted
        try:
            retimed = reference(scenario, within)
        except RlmpcError:  # no profile leaves that margin: the design will say so
            return timed
        if not isinstance(retimed, Trajectory) or np.array_equal(retimed.poses, timed.poses):
            return timed  # a timed file: its timing is its own
        timed = retimed
    return timed


def run_steps(scenario: Scenario, on: Reference | None = None) -> int:
    """``steps``, or by default one lap of the circle (160 on the paper's) or the whole
    trajectory (a run on a trajectory ends where it ends)."""
    if scenario.steps is not None:
        return scenario.steps
    on = reference(scenario) if on is None else on
    if isinstance(on, CircleReference):
        return max(1, round(2.0 * math.pi / (on.angular_rate * scenario.ts)))
    return int(on.steps)  # type: ignore[attr-defined]


def run_refusal(scenario: Scenario) -> str:
    """Why one run of the scenario would record more than
    :data:`~rlmpc.limits.MAX_RUN_BYTES` (:func:`~rlmpc.limits.run_bytes` of its steps and its
    reference's samples), or "" if it fits. Computed from the sizes alone: no run is built."""
    samples = reference_samples(scenario)
    steps = scenario.steps if scenario.steps is not None else run_steps(scenario) \
        if samples is None else samples
    need = limits.run_bytes(steps, samples or 0)
    if need <= limits.MAX_RUN_BYTES:
        return ""
    given = "run.steps" if scenario.steps is not None else (
        "run.steps (left out: one lap of the circle)" if samples is None
        else "run.steps (left out: the whole trajectory)")
    most = min(limits.MAX_RUN_STEPS, (limits.MAX_RUN_BYTES - limits.run_bytes(0, samples or 0))
               // limits.RUN_BYTES_PER_STEP)
    fewer = f"set run.steps to at most {most:,}, or " if most > 0 else ""
    return (f"{given} = {steps:,}: the run would record about {limits.format_bytes(need)} "
            f"(its four controllers' traces{'' if samples is None else ' and the reference'}"
            f"), more than {limits.format_bytes(limits.MAX_RUN_BYTES)} "
            f"(rlmpc.limits.MAX_RUN_BYTES); {fewer}use a shorter path, fewer laps, a faster "
            "circle or a longer model.ts")


def envelope(scenario: Scenario, on: Reference) -> SpeedEnvelope | None:
    """The ``[envelope]`` table for a trajectory: given bounds, or the reference's own
    widened by ``margin``; None for the circle (its tube is the paper's)."""
    s = scenario
    declared = s.envelope_speed is not None or s.envelope_turn_rate is not None
    if not isinstance(on, Trajectory) or not (declared or s.envelope_margin):
        return None  # the controllers derive the reference's own envelope
    derived = SpeedEnvelope.of(on, on.steps + s.horizon, s.envelope_margin)
    speed = derived.speed if s.envelope_speed is None else tuple(s.envelope_speed)
    turn = derived.turn_rate if s.envelope_turn_rate is None else tuple(s.envelope_turn_rate)
    return SpeedEnvelope(speed, turn)  # type: ignore[arg-type]


def problem(scenario: Scenario) -> TrackingProblem:
    """The tracking problem: model, weights, E, wheel limits and D (box or from slip),
    and for a trajectory its envelope (an untimed path re-timed for its tube)."""
    path = reference(scenario)
    built = problem_on(scenario, path, envelope(scenario, path))
    timed = _timed_for_the_tube(scenario, path, built)
    if timed is not path:
        built = replace(built, model=replace(built.model, reference=timed),
                        envelope=envelope(scenario, timed))
    return built


def problem_on(scenario: Scenario, on: Reference,
               hull: SpeedEnvelope | None = None) -> TrackingProblem:
    """The scenario's problem on ``on`` (e.g. a path received at run time), its tube
    designed over ``hull`` (None: the reference's own), not re-timed."""
    s = scenario
    model = ErrorModel(robot(s), on, s.ts, s.discretisation)
    bounds = (s.wheel_speed_bounds[0], s.wheel_speed_bounds[1])
    half = np.asarray(s.disturbance_box)
    disturbance = (slip_disturbance_set(model, [s.slip_spread] * 2, bounds)
                   if s.disturbance_set == "slip" else Zonotope.box(-half, half))
    return TrackingProblem(model, np.array(s.q), np.array(s.r), np.array(s.error_limit), bounds,
                           disturbance, s.wheel_acceleration, hull)


def basis(scenario: Scenario) -> LaguerreBasis:
    """The Laguerre network of the Laguerre controllers."""
    return LaguerreBasis(scenario.pole, scenario.orders, scenario.horizon)


def plant_spec(scenario: Scenario) -> PlantSpec:
    """How the simulated robot differs from the model (the ``[plant]`` table)."""
    s = scenario
    slip = None if s.plant_slip is None else (s.plant_slip[0], s.plant_slip[1])
    noise = None if s.measurement_noise is None else (
        s.measurement_noise[0], s.measurement_noise[1], s.measurement_noise[2])
    events = tuple(SlipEvent(start, end, (slip_[0], slip_[1]))
                   for start, end, slip_ in s.slip_events)
    return PlantSpec(slip, events, s.actuator_lag, noise)


def mujoco_robot(scenario: Scenario) -> MujocoRobot:
    """The MuJoCo robot's physical parameters (the ``[mujoco]`` table)."""
    s = scenario
    return MujocoRobot(s.chassis_mass, s.wheel_mass, s.floor_friction, s.ground_drag,
                       s.torque_limit, s.servo_gain, s.physics_timestep, s.impratio)


def experiment_config(scenario: Scenario) -> ExperimentConfig:
    """The settings :func:`rlmpc.run_experiment` takes, beside :func:`problem`."""
    s = scenario
    return ExperimentConfig(
        plant=s.plant, steps=run_steps(s), seed=s.seed, disturbance=s.disturbance,
        slip_spread=s.slip_spread, disturbance_set=s.disturbance_set,
        initial_error=(s.initial_error[0], s.initial_error[1], s.initial_error[2]),
        epsilon=s.epsilon, discretisation=s.discretisation, pole=s.pole, orders=s.orders,
        horizon=s.horizon, plant_spec=plant_spec(s), mujoco=mujoco_robot(s),
        estimate_slip=s.estimate_slip, forgetting=s.forgetting, redesign_step=s.redesign_step,
        tube_model=s.tube_model, tube_region=(s.tube_region[0], s.tube_region[1],
                                              s.tube_region[2], s.tube_region[3]),
        tube_start_box=(s.tube_start_box[0], s.tube_start_box[1], s.tube_start_box[2]))


# --- memory of the controllers' QPs ---------------------------------------------------------


@functools.lru_cache(maxsize=256)
def reference_samples(scenario: Scenario) -> int | None:
    """N of the scenario's reference (None for the circle, whose model is constant)."""
    samples = getattr(reference(scenario), "steps", None)
    return None if samples is None else int(samples)


def decision_variables(scenario: Scenario, name: str) -> tuple[int, str]:
    """The decision variables of controller ``name``'s QP, and how they are counted."""
    if name in _LAGUERRE_CONTROLLERS:
        return sum(scenario.orders), (f"laguerre.orders {list(scenario.orders)}, horizon "
                                      f"{scenario.horizon}")
    inputs = len(scenario.orders)
    return inputs * scenario.horizon, f"standard MPC, m Np = {inputs} x {scenario.horizon}"


def window_refusal(scenario: Scenario, name: str, where: str = "",
                   remedy: str = "or leave {name} out") -> str:
    """Why the QP windows of controller ``name`` on the scenario's reference do not fit
    MAX_MATRIX_BYTES, or "" if they do (or the reference is the circle)."""
    samples = reference_samples(scenario)
    if samples is None:
        return ""
    variables, counted = decision_variables(scenario, name)
    need = limits.trajectory_bytes(samples, scenario.horizon, variables, len(scenario.orders))
    if need <= limits.MAX_MATRIX_BYTES:
        return ""
    # no apostrophe: the command line abbreviates the text between two as a quoted value
    return (f"the reference has {samples:,} samples{where}, whose model samples need about "
            f"{limits.format_bytes(need)} for {name} ({variables} decision variables: "
            f"{counted}), more than {limits.format_bytes(limits.MAX_MATRIX_BYTES)} "
            "(rlmpc.limits.MAX_MATRIX_BYTES); use a shorter path, fewer laps, a longer "
            f"model.ts or a shorter laguerre.horizon, {remedy.format(name=name)}")


def sizing_points(scenario: Scenario) -> list[tuple[str, Scenario]]:
    """(where, the scenario there): its first grid point and every other value of an axis
    that changes the samples or the horizon, the other axes at their first value."""
    first = {name: values[0] for name, values in scenario.grid}
    points = [("", scenario.at(first))]
    for name, values in scenario.grid:
        if name == "horizon" or name in _SAMPLE_KEYS:
            points += [(f" at campaign.grid.{name} = {show(value, style='json')}",
                        scenario.at({**first, name: value})) for value in values[1:]]
    if first:
        points[0] = (f" at the grid's first point {show(first, style='json')}", points[0][1])
    return points


def check_sizes(scenario: Scenario, controllers: Sequence[str] = CONTROLLERS) -> None:
    """Refuse, before anything is built, a reference whose QP windows would take more
    than :data:`~rlmpc.limits.MAX_MATRIX_BYTES` for one of ``controllers``.

    Along a trajectory of N samples a controller holds one condensed QP window per
    sample (:func:`~rlmpc.limits.trajectory_bytes` of N, Np and its decision variables:
    ``sum_j N_j`` for the Laguerre controllers, ``m Np`` for standard and tube MPC's
    pulse basis). Checked at every value of the grid axes that change N or Np (horizon,
    path_seed, max_speed, figure_eight_period), each against the others' first value.

    Raises:
        ScenarioError: (ParameterError for a scenario not read from a file) naming the
            file, the controller, its variables, the memory and the fix.
    """
    names = tuple(controllers)
    unknown = [name for name in names if name not in CONTROLLERS]
    if unknown:
        raise ParameterError(f"unknown controller {show(unknown[0], style='json')}; allowed: "
                             f"{', '.join(CONTROLLERS)}")
    for where, at in sizing_points(scenario):
        for name in names:
            message = window_refusal(at, name, where)
            if message:
                error = ScenarioError if scenario.source else ParameterError
                raise error(f"{scenario.source or 'the scenario'}: {message}")
