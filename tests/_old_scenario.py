# The loader as it was before the schema models (a copy kept only to compare the two).
"""Scenario files: one robot, slip, disturbance, constraint set, controller and run, as data.

A scenario is a TOML file (read with the standard library's ``tomllib``) or a YAML file
(``.yaml``/``.yml``, PyYAML's ``safe_load``) with the tables below. Every key is optional; a
key left out takes the paper's value (Sec. V), so the paper's scenario,
``rlmpc/scenarios/paper.toml``, spells out exactly the defaults of :class:`Scenario`.

============= =========================================================================
table         keys
============= =========================================================================
robot         wheel_radius (m), track_width h (m), nominal_slip [i_l, i_r]
reference     kind ("circle" | "line" | "figure_eight" | "waypoints" | "file" | "random");
              circle: radius (m), angular_rate (rad/s), clockwise, center [x, y] (m),
              phase (rad); line: length (m), speed (m/s), heading (rad), start [x, y];
              figure_eight: size (m), period (s), laps, center; waypoints: points
              [[x, y], ..] (m), closed; file: path (CSV of t, x, y, theta or of x, y,
              relative to the scenario file), closed; random: seed, count, step (m),
              max_turn (rad) (a seeded random smooth path)
profile       speed profile of untimed paths: min_speed, max_speed (m/s), max_acceleration
              (m/s^2), max_turn_rate (rad/s), wheel_margin (rad/s), acceleration_share
envelope      speed [v_min, v_max] (m/s), turn_rate [min, max] (rad/s): the velocities the
              tube holds for (default: those of the reference), margin (widens it)
model         ts (s), discretisation ("euler" = Eq. 6, "zoh")
limits        error [e_x m, e_y m, e_theta rad] (half-widths of E), wheel_speed [min, max],
              wheel_acceleration (rad/s^2, optional)
weights       q, r: diagonals [..] or full matrices [[..], ..]
disturbance   set ("box" | "slip"), box (half-widths of D), slip_spread, kind
              ("uniform" | "vertex")
laguerre      pole a, orders [N_l, N_r], horizon Np
tube          epsilon (accuracy of the minimal-RPI approximation), model ("linear": the
              tube of the error model with d in D | "nonlinear": certified on the slipping
              robot, slip in nominal_slip +- disturbance.slip_spread; a circle), region
              {error = [e_x m, e_y m, e_theta rad], input = rad/s} (half-widths of the
              nominal boxes of e_bar and u_bar the nonlinear tube is certified over)
run           plant ("linear" | "nonlinear" | "mujoco"), steps, seed, initial_error [m, m, rad]
plant         slip [i_l, i_r] (the robot's actual slip; default: robot.nominal_slip),
              slip_events (an array of tables start, end (s), slip), actuator_lag (s),
              measurement_noise (std [m, m, rad])
estimation    slip (estimate the slip online: true | false), forgetting, redesign_step
mujoco        chassis_mass, wheel_mass (kg), floor_friction, ground_drag (N s/m),
              torque_limit (N m), servo_gain (N m s/rad), timestep (s), impratio
campaign      seed, initial_error_low, initial_error_high (a box e(0) is drawn from)
campaign.grid lists of slip_spread, pole, horizon, epsilon, floor_friction, ground_drag,
              actuator_lag, path_seed, max_speed, envelope_margin, figure_eight_period
              (their product is the grid)
============= =========================================================================

Validation is by a schema written out below: an unknown key, a value of the wrong type or
out of its range, and a syntax error each raise :class:`~rlmpc.errors.ScenarioError` with one
line naming the file, the dotted key, the value and the allowed range.

Files are untrusted input. Invariant: the work done on a file is bounded by its size
(at most :data:`~rlmpc.limits.MAX_FILE_BYTES`), whatever it holds: nesting is bounded by
:data:`~rlmpc.limits.MAX_NESTING` while parsing, YAML is read by ``safe_load`` rules (no tag
runs code) with merge keys bounded, every size is checked against :mod:`rlmpc.limits` before
anything is built, the grid is checked one axis value at a time (not point by point), and a
value echoed in a message is abbreviated by :func:`~rlmpc._checks.show`, which never walks a
structure (e.g. a YAML alias bomb) past the characters it prints.
"""

from __future__ import annotations

import errno
import functools
import itertools
import json
import math
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np

from rlmpc import limits
from rlmpc._checks import show
from rlmpc.control.envelope import centre_regulator, design_envelope_tube, profile_limits
from rlmpc.control.laguerre import LaguerreBasis
from rlmpc.control.nonlinear_tube import region_refusal
from rlmpc.errors import ParameterError, PathError, RlmpcError, ScenarioError
from rlmpc.model.error_model import ErrorModel
from rlmpc.model.plant import PlantSpec, SlipEvent
from rlmpc.model.problem import TrackingProblem, slip_disturbance_set
from rlmpc.model.reference import CircleReference, Reference, SpeedEnvelope
from rlmpc.model.robot import DifferentialDriveRobot
from rlmpc.model.trajectory import (
    SpeedLimits,
    Trajectory,
    figure_eight_trajectory,
    line_trajectory,
    random_smooth_path,
    read_regular_file,
    trajectory_from_csv,
    waypoint_trajectory,
)
from rlmpc.robots.mujoco_robot import MujocoRobot
from rlmpc.sets.remainder import RemainderRegion
from rlmpc.sets.zonotope import Zonotope
from rlmpc.studies.experiment import CONTROLLERS, DEFAULT_TUBE_REGION, ExperimentConfig

__all__ = ["GRID_KEYS", "Scenario", "load_scenario", "paper_scenario", "to_toml"]

Vector = tuple[float, ...]
Matrix = tuple[tuple[float, ...], ...]


def _diagonal(values: Vector) -> Matrix:
    n = len(values)
    return tuple(tuple(float(values[i]) if i == j else 0.0 for j in range(n)) for i in range(n))


REFERENCE_KINDS = ("circle", "line", "figure_eight", "waypoints", "file", "random")
PROFILED_KINDS = ("waypoints", "file", "random")  # paths a speed profile times
_PROFILE_FITS = 4  # re-timings of a path for its tube's margin
_PAPER_Q = _diagonal((3000.0, 400.0, 1.0))  # 100 diag(30, 4, 0.01)
_PAPER_R = _diagonal((0.25, 0.25))


@dataclass(frozen=True)
class Scenario:
    """Everything one run or one campaign needs; the defaults are the paper's (Sec. V).

    Frozen and made of tuples, so a scenario is hashable: campaigns key their per-process
    controller caches by it.
    """

    wheel_radius: float = 0.05  # m
    track_width: float = 0.15  # m, h
    nominal_slip: Vector = (0.15, 0.15)
    radius: float = 3.0  # m
    angular_rate: float = math.pi / 16.0  # rad/s
    clockwise: bool = True
    center: Vector = (0.0, 0.0)  # m
    phase: float = 0.0  # rad
    reference_kind: Literal["circle", "line", "figure_eight", "waypoints", "file",
                            "random"] = "circle"
    line_length: float = 10.0  # m
    line_speed: float = 0.4  # m/s
    line_heading: float = 0.0  # rad
    line_start: Vector = (0.0, 0.0)  # m
    figure_eight_size: float = 6.0  # m, the lemniscate's total width
    figure_eight_period: float = 60.0  # s per lap
    laps: int = 1
    waypoints: tuple[Vector, ...] | None = None  # [[x, y], ...] m
    closed: bool = False
    path_file: str | None = None  # absolute, resolved against the scenario file
    path_seed: int = 0
    path_count: int = 8
    path_step: float = 2.0  # m
    path_max_turn: float = 1.0  # rad
    min_speed: float = 0.2  # m/s
    max_speed: float = 0.6  # m/s
    max_acceleration: float = 0.5  # m/s^2
    max_turn_rate: float | None = 0.4  # rad/s
    wheel_margin: float = 3.0  # rad/s
    acceleration_share: float = 0.5
    envelope_speed: Vector | None = None  # [v_min, v_max] m/s
    envelope_turn_rate: Vector | None = None  # [min, max] rad/s
    envelope_margin: float = 0.0
    ts: float = 0.2  # s
    discretisation: Literal["euler", "zoh"] = "euler"
    error_limit: Vector = (0.5, 0.5, 0.5)  # m, m, rad
    wheel_speed_bounds: Vector = (-20.0, 20.0)  # rad/s, on the total wheel speed
    q: Matrix = _PAPER_Q
    r: Matrix = _PAPER_R
    disturbance_set: Literal["box", "slip"] = "box"
    disturbance_box: Vector = (0.015, 0.0, 0.015)  # half-widths of D
    slip_spread: float = 0.01  # |i - i_nominal| per wheel
    disturbance: Literal["uniform", "vertex"] = "uniform"
    pole: float = 0.9
    orders: tuple[int, ...] = (2, 2)
    horizon: int = 15
    epsilon: float = 1e-5
    tube_model: Literal["linear", "nonlinear"] = "linear"
    tube_region: Vector = DEFAULT_TUBE_REGION  # [e_x m, e_y m, e_theta rad, u rad/s]
    plant: Literal["linear", "nonlinear", "mujoco"] = "linear"
    steps: int | None = None  # None: one lap of the circle, or the whole trajectory
    seed: int = 0
    initial_error: Vector = (-0.10, -0.20, -0.20)  # m, m, rad
    campaign_seed: int = 0
    initial_error_low: Vector | None = None
    initial_error_high: Vector | None = None
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    # the file it was read from, for messages; not a setting (not compared, not saved)
    source: str = field(default="", compare=False, repr=False)
    wheel_acceleration: float | None = None  # rad/s^2
    plant_slip: Vector | None = None  # the robot's actual slip; None: nominal_slip
    slip_events: tuple[tuple[float, float, Vector], ...] = ()  # (start s, end s, slip)
    actuator_lag: float = 0.0  # s
    measurement_noise: Vector | None = None  # std [m, m, rad]
    estimate_slip: bool = False
    forgetting: float = 0.9
    redesign_step: float = 0.01
    chassis_mass: float = MujocoRobot.chassis_mass  # kg
    wheel_mass: float = MujocoRobot.wheel_mass  # kg
    floor_friction: float = MujocoRobot.friction
    ground_drag: float = MujocoRobot.ground_drag  # N s/m
    torque_limit: float = MujocoRobot.torque_limit  # N m
    servo_gain: float = MujocoRobot.servo_gain  # N m s/rad
    physics_timestep: float = MujocoRobot.timestep  # s
    impratio: float = MujocoRobot.impratio

    def robot(self) -> DifferentialDriveRobot:
        return DifferentialDriveRobot(self.wheel_radius, self.track_width, *self.nominal_slip)

    def speed_limits(self) -> SpeedLimits:
        """What the speed profile of an untimed path respects (the ``[profile]`` table)."""
        return SpeedLimits(
            self.robot(), (self.wheel_speed_bounds[0], self.wheel_speed_bounds[1]),
            self.wheel_acceleration, self.wheel_margin, self.acceleration_share,
            self.max_acceleration, self.min_speed, self.max_speed,
            max_turn_rate=self.max_turn_rate)

    def reference(self, limits: SpeedLimits | None = None) -> Reference:
        """The reference of the ``[reference]`` table: the circle, or a sampled trajectory
        (untimed paths timed within ``limits``, by default :meth:`speed_limits`)."""
        kind = self.reference_kind
        limits = self.speed_limits() if limits is None else limits
        if kind == "circle":
            return CircleReference(self.radius, self.angular_rate, self.clockwise,
                                   self.center[0], self.center[1], self.phase)
        if kind == "line":
            return line_trajectory(self.line_length, self.line_speed, self.ts,
                                   (self.line_start[0], self.line_start[1], self.line_heading))
        if kind == "figure_eight":
            return figure_eight_trajectory(self.figure_eight_size, self.figure_eight_period,
                                           self.ts, self.laps, self.center)
        if kind == "waypoints":
            if self.waypoints is None:
                raise PathError("reference.kind = \"waypoints\" needs reference.points = "
                                "[[x, y], ...] (at least 2 points, in m)")
            return waypoint_trajectory(np.array(self.waypoints), self.ts, limits, self.closed)
        if kind == "file":
            if self.path_file is None:
                raise PathError("reference.kind = \"file\" needs reference.path = \"...\" (a "
                                "CSV of t, x, y, theta or of x, y, relative to the scenario)")
            return trajectory_from_csv(self.path_file, self.ts, limits, self.closed)
        points = random_smooth_path(self.path_seed, self.path_count, self.path_step,
                                    self.path_max_turn)
        return waypoint_trajectory(points, self.ts, limits, self.closed)

    def _timed_for_the_tube(self, reference: Reference, problem: TrackingProblem) -> Reference:
        """An untimed path re-timed until its feedforward leaves the room its tube needs:
        the profile keeps ``wheel_margin`` free at the wheel limits and uses
        ``acceleration_share`` of the acceleration limit, and when the tube of the path's
        envelope needs more (h_KZ, or a smaller step than the share allows), they are
        fitted to it (:func:`~rlmpc.control.envelope.profile_limits`) and the path timed
        again, a few times at most (a slower profile changes the envelope and so the tube).
        A path the design cannot serve is returned as it is: the controller says why."""
        if self.reference_kind not in PROFILED_KINDS or not isinstance(reference, Trajectory):
            return reference
        limits = self.speed_limits()
        path: Trajectory = reference
        for _ in range(_PROFILE_FITS):
            at = replace(problem, model=replace(problem.model, reference=path))
            envelope = at.envelope or SpeedEnvelope.of(path, path.steps + self.horizon)
            try:
                tube = design_envelope_tube(at, envelope, centre_regulator(at, envelope),
                                            self.horizon, self.epsilon, check_feedforward=False)
            except RlmpcError:
                return path
            fitted = profile_limits(limits, tube, self.ts)
            if fitted is None:
                return path
            limits = fitted
            try:
                retimed = self.reference(limits)
            except RlmpcError:  # no profile leaves that margin: the design will say so
                return path
            if not isinstance(retimed, Trajectory) or np.array_equal(retimed.poses, path.poses):
                return path  # a timed file: its timing is its own
            path = retimed
        return path

    def run_steps(self, reference: Reference | None = None) -> int:
        """``steps``, or by default one lap of the circle (160 on the paper's) or the whole
        trajectory (a run on a trajectory ends where it ends)."""
        if self.steps is not None:
            return self.steps
        reference = self.reference() if reference is None else reference
        if isinstance(reference, CircleReference):
            return max(1, round(2.0 * math.pi / (reference.angular_rate * self.ts)))
        return int(reference.steps)  # type: ignore[attr-defined]

    def envelope(self, reference: Reference) -> SpeedEnvelope | None:
        """The ``[envelope]`` table for a trajectory: given bounds, or the reference's own
        widened by ``margin``; None for the circle (its tube is the paper's)."""
        declared = self.envelope_speed is not None or self.envelope_turn_rate is not None
        if not isinstance(reference, Trajectory) or not (declared or self.envelope_margin):
            return None  # the controllers derive the reference's own envelope
        derived = SpeedEnvelope.of(reference, reference.steps + self.horizon,
                                   self.envelope_margin)
        speed = derived.speed if self.envelope_speed is None else tuple(self.envelope_speed)
        turn = (derived.turn_rate if self.envelope_turn_rate is None
                else tuple(self.envelope_turn_rate))
        return SpeedEnvelope(speed, turn)  # type: ignore[arg-type]

    def problem(self) -> TrackingProblem:
        """The tracking problem: model, weights, E, wheel limits and D (box or from slip),
        and for a trajectory its envelope."""
        reference = self.reference()
        problem = self.problem_on(reference, self.envelope(reference))
        model = problem.model
        timed = self._timed_for_the_tube(reference, problem)
        if timed is not reference:
            problem = replace(problem, model=replace(model, reference=timed),
                              envelope=self.envelope(timed))
        return problem

    def problem_on(self, reference: Reference,
                   envelope: SpeedEnvelope | None = None) -> TrackingProblem:
        """The scenario's problem on ``reference`` (e.g. a path received at run time), its
        tube designed over ``envelope`` (None: the reference's own), not re-timed."""
        model = ErrorModel(self.robot(), reference, self.ts, self.discretisation)
        bounds = (self.wheel_speed_bounds[0], self.wheel_speed_bounds[1])
        half = np.asarray(self.disturbance_box)
        disturbance = (slip_disturbance_set(model, [self.slip_spread] * 2, bounds)
                       if self.disturbance_set == "slip" else Zonotope.box(-half, half))
        return TrackingProblem(model, np.array(self.q), np.array(self.r),
                               np.array(self.error_limit), bounds, disturbance,
                               self.wheel_acceleration, envelope)

    def check_sizes(self, controllers: Sequence[str] = CONTROLLERS) -> None:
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
            raise ParameterError(f"unknown controller {_show(unknown[0])}; allowed: "
                                 f"{', '.join(CONTROLLERS)}")
        for where, at in _sizing_points(self):
            for name in names:
                message = _window_refusal(at, name, where)
                if message:
                    error = ScenarioError if self.source else ParameterError
                    raise error(f"{self.source or 'the scenario'}: {message}")

    def basis(self) -> LaguerreBasis:
        """The Laguerre network of the Laguerre controllers."""
        return LaguerreBasis(self.pole, self.orders, self.horizon)

    def experiment_config(self) -> ExperimentConfig:
        """The settings :func:`rlmpc.run_experiment` takes, beside :meth:`problem`."""
        return ExperimentConfig(
            plant=self.plant, steps=self.run_steps(), seed=self.seed, disturbance=self.disturbance,
            slip_spread=self.slip_spread, disturbance_set=self.disturbance_set,
            initial_error=(self.initial_error[0], self.initial_error[1], self.initial_error[2]),
            epsilon=self.epsilon, discretisation=self.discretisation, pole=self.pole,
            orders=self.orders, horizon=self.horizon, plant_spec=self.plant_spec(),
            mujoco=self.mujoco_robot(), estimate_slip=self.estimate_slip,
            forgetting=self.forgetting, redesign_step=self.redesign_step,
            tube_model=self.tube_model, tube_region=(
                self.tube_region[0], self.tube_region[1], self.tube_region[2],
                self.tube_region[3]))

    def plant_spec(self) -> PlantSpec:
        """How the simulated robot differs from the model (the ``[plant]`` table)."""
        slip = None if self.plant_slip is None else (self.plant_slip[0], self.plant_slip[1])
        noise = None if self.measurement_noise is None else (
            self.measurement_noise[0], self.measurement_noise[1], self.measurement_noise[2])
        events = tuple(SlipEvent(start, end, (slip_[0], slip_[1]))
                       for start, end, slip_ in self.slip_events)
        return PlantSpec(slip, events, self.actuator_lag, noise)

    def mujoco_robot(self) -> MujocoRobot:
        """The MuJoCo robot's physical parameters (the ``[mujoco]`` table)."""
        return MujocoRobot(self.chassis_mass, self.wheel_mass, self.floor_friction,
                           self.ground_drag, self.torque_limit, self.servo_gain,
                           self.physics_timestep, self.impratio)

    def grid_points(self) -> list[dict[str, Any]]:
        """The parameter grid as a list of {key: value}, first key varying slowest; [{}] if none."""
        names = [name for name, _ in self.grid]
        return [dict(zip(names, values))
                for values in itertools.product(*(values for _, values in self.grid))]

    def at(self, point: Mapping[str, Any]) -> Scenario:
        """This scenario at one grid point (and without the grid)."""
        return replace(self, grid=(), **dict(point))

    def as_dict(self) -> dict[str, Any]:
        """The file's nested tables as plain JSON-ready data (lists for tuples)."""
        out: dict[str, Any] = {}
        for section, keys in _SCHEMA.items():
            table = {}
            for key, (name, kind) in keys.items():
                value = getattr(self, name)
                if value is not None:
                    table[key] = kind.dump(value)
            if table:
                out[section] = table
        if self.grid:
            out.setdefault("campaign", {})["grid"] = {
                name: [_GRID_TYPES[name].dump(v) for v in values] for name, values in self.grid}
        return out


# --- the schema -------------------------------------------------------------------------


def _show(value: Any) -> str:
    """``value`` as it is written in a file (JSON-like), abbreviated: work bounded, one line."""
    return show(value, style="json")


def _key(key: Any) -> str:
    """A key of the file as text for a dotted name: itself if short text, else abbreviated."""
    if isinstance(key, str) and len(key) <= limits.SHOWN_CHARACTERS and key.isprintable():
        return key
    return show(key, style="json")


def _kind_of(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "list",
            dict: "table"}.get(type(value), type(value).__name__)


class _Type:
    """One kind of value: ``check`` returns the Python value or raises with ``allowed``."""

    allowed = ""

    def check(self, value: Any, key: str, source: str) -> Any:
        raise NotImplementedError

    def dump(self, value: Any) -> Any:
        return value

    def fail(self, value: Any, key: str, source: str, problem: str = "") -> ScenarioError:
        hint = ""
        if isinstance(value, str) and self.allowed.startswith(("a number", "a list")):
            try:
                float(value)
                hint = (" (YAML 1.1 reads 1e-5 as text: write 1.0e-5)"
                        if source.endswith((".yaml", ".yml")) else
                        " (write the number without quotes)")
            except ValueError:
                pass
        what = problem or f"has the wrong type ({_kind_of(value)})"
        return ScenarioError(f"{source}: {key} = {_show(value)} {what}; allowed: "
                             f"{self.allowed}{hint}")


class _Number(_Type):
    """A finite number in its range; ``limit`` bounds its magnitude (see rlmpc.limits)."""

    def __init__(self, low: float | None = None, high: float | None = None,
                 low_open: bool = False, high_open: bool = False, unit: str = "",
                 limit: float | None = None) -> None:
        self.low, self.high, self.low_open, self.high_open = low, high, low_open, high_open
        self.limit = limit
        if low is not None and high is not None:
            rng = f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        elif low is not None:
            rng = f"{'>' if low_open else '>='} {low:g}"
        else:
            rng = ""
        self.allowed = " ".join(part for part in ("a number", rng, f"({unit})" if unit else "")
                                if part)
        if limit is not None:
            signed = low is None or low < 0.0
            self.allowed += f", at most {limit:g}{' in magnitude' if signed else ''}"

    def check(self, value: Any, key: str, source: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(value, key, source)
        try:
            number = float(value)
        except OverflowError:  # an integer past 1.8e308: out of every range
            raise self.fail(value, key, source, "is out of range") from None
        ok = math.isfinite(number)
        if ok and self.low is not None:
            ok = number > self.low if self.low_open else number >= self.low
        if ok and self.high is not None:
            ok = number < self.high if self.high_open else number <= self.high
        if ok and self.limit is not None:
            ok = abs(number) <= self.limit
        if not ok:
            raise self.fail(value, key, source, "is out of range")
        return number


class _Integer(_Type):
    """An integer in [low, high]; ``cost(value)`` says what a value past ``high`` would take."""

    def __init__(self, low: int, high: int, cost: Any = None) -> None:
        self.low, self.high, self.cost = low, high, cost
        self.allowed = f"an integer >= {low}, at most {high:,}"

    def check(self, value: Any, key: str, source: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(value, key, source)
        if value < self.low:
            raise self.fail(value, key, source, "is out of range")
        if value > self.high:
            reason = f" ({self.cost(value)})" if self.cost is not None else ""
            raise self.fail(value, key, source, f"is out of range{reason}")
        return value


class _Boolean(_Type):
    allowed = "true or false"

    def check(self, value: Any, key: str, source: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(value, key, source)
        return value


class _Choice(_Type):
    def __init__(self, *options: str) -> None:
        self.options = options
        self.allowed = "one of " + ", ".join(_show(o) for o in options)

    def check(self, value: Any, key: str, source: str) -> str:
        if not isinstance(value, str):
            raise self.fail(value, key, source)
        if value not in self.options:
            raise self.fail(value, key, source, "is not a known choice")
        return value


class _Text(_Type):
    """A short printable string (a file name)."""

    allowed = "a string of at most 4096 printable characters"

    def check(self, value: Any, key: str, source: str) -> str:
        if not isinstance(value, str):
            raise self.fail(value, key, source)
        if not value or len(value) > 4096 or not value.isprintable():
            raise self.fail(value, key, source, "is empty, too long or not printable")
        return value


class _List(_Type):
    """A list of ``size`` elements of one type (any length >= 1 if size is None)."""

    def __init__(self, element: _Type, size: int | None, what: str = "",
                 increasing: bool = False, max_size: int | None = None) -> None:
        self.element, self.size, self.increasing = element, size, increasing
        self.max_size = max_size
        count = "a list of" if size is None else f"a list of {size}"
        if max_size is not None:
            count = f"a list of at most {max_size:,}"
        items = element.allowed.removeprefix("a ").removeprefix("an ")
        items = items.replace("number", "numbers", 1).replace("integer", "integers", 1)
        self.allowed = f"{count} {items}{' ' + what if what else ''}"

    def check(self, value: Any, key: str, source: str) -> tuple[Any, ...]:
        if not isinstance(value, list):
            raise self.fail(value, key, source)
        # Invariant: the length is checked before any element, so a huge list costs O(1).
        if (self.size is not None and len(value) != self.size) or not value:
            raise self.fail(value, key, source, f"has {len(value)} elements")
        if self.max_size is not None and len(value) > self.max_size:
            raise self.fail(value, key, source, f"has {len(value):,} elements, more than "
                                                f"{self.max_size:,} (rlmpc.limits)")
        out = tuple(self.element.check(v, f"{key}[{i}]", source) for i, v in enumerate(value))
        if self.increasing and any(b <= a for a, b in itertools.pairwise(out)):
            raise self.fail(value, key, source, "is not increasing")
        return out

    def dump(self, value: Any) -> Any:
        return [self.element.dump(v) for v in value]


class _Events(_Type):
    """An array of tables ``{start, end, slip}``: slip on the window [start, end) seconds."""

    allowed = ("an array of tables with start (s, >= 0), end (s, > start) and slip "
               "[left, right] in [0, 1)")

    def __init__(self) -> None:
        self.time = _Number(0.0, limits.MAX_PHYSICAL, unit="s")
        self.slip = _List(_SLIP, 2, "[left, right]")

    def check(self, value: Any, key: str, source: str) -> tuple[Any, ...]:
        if not isinstance(value, list):
            raise self.fail(value, key, source)
        events = []
        for i, table in enumerate(value):
            where = f"{key}[{i}]"
            if not isinstance(table, dict):
                raise self.fail(table, where, source)
            unknown = set(table) - {"start", "end", "slip"}
            missing = {"start", "end", "slip"} - set(table)
            if unknown or missing:
                raise self.fail(table, where, source,
                                f"has keys {sorted(map(str, table))}")
            start = self.time.check(table["start"], f"{where}.start", source)
            end = self.time.check(table["end"], f"{where}.end", source)
            if end <= start:
                raise self.fail(table["end"], f"{where}.end", source,
                                f"is not after start = {start:g}")
            events.append((start, end, self.slip.check(table["slip"], f"{where}.slip", source)))
        return tuple(events)

    def dump(self, value: Any) -> Any:
        return [{"start": start, "end": end, "slip": list(slip)} for start, end, slip in value]


class _Region(_Type):
    """The nonlinear tube's region: a table ``{error = [e_x, e_y, e_theta], input = u}`` of
    half-widths, stored as the 4-tuple (e_x, e_y, e_theta, u)."""

    def __init__(self) -> None:
        self.error = _List(_Number(0.0, low_open=True, limit=limits.MAX_LENGTH), 3,
                           "[e_x m, e_y m, e_theta rad]")
        self.input = _Number(0.0, low_open=True, unit="rad/s", limit=limits.MAX_WHEEL_SPEED)
        self.allowed = ("a table with error (half-widths [e_x m, e_y m, e_theta rad], each > 0) "
                        "and input (half-width in rad/s, > 0)")

    def check(self, value: Any, key: str, source: str) -> tuple[float, ...]:
        if not isinstance(value, dict):
            raise self.fail(value, key, source)
        unknown = set(value) - {"error", "input"}
        if unknown:
            name = sorted(map(str, unknown))[0]
            raise self.fail(value, key, source, f"has the unknown key {_key(name)}")
        default = DEFAULT_TUBE_REGION
        error = (self.error.check(value["error"], f"{key}.error", source) if "error" in value
                 else default[:3])
        bound = (self.input.check(value["input"], f"{key}.input", source) if "input" in value
                 else default[3])
        return (*error, bound)

    def dump(self, value: Any) -> Any:
        return {"error": list(value[:3]), "input": value[3]}


class _Weight(_Type):
    """A weight matrix given by its diagonal or in full; stored in full."""

    def __init__(self, size: int, definite: bool) -> None:
        self.size = size
        sign = "> 0" if definite else ">= 0"
        limit = limits.MAX_WEIGHT
        self.row = _List(_Number(limit=limit), size)
        self.diagonal = _List(_Number(0.0, low_open=definite, limit=limit), size)
        self.allowed = (f"a diagonal of {size} numbers {sign}, or a symmetric "
                        f"{size}x{size} matrix (a list of {size} lists), entries at most "
                        f"{limit:g} in magnitude")

    def check(self, value: Any, key: str, source: str) -> Matrix:
        if not isinstance(value, list):
            raise self.fail(value, key, source)
        if len(value) != self.size:
            raise self.fail(value, key, source, f"has {len(value)} elements")
        if all(not isinstance(v, list) for v in value):
            try:
                return _diagonal(self.diagonal.check(value, key, source))
            except ScenarioError as e:
                raise ScenarioError(str(e).split("; allowed: ")[0] + "; allowed: "
                                    + self.allowed) from None
        return tuple(self.row.check(v, f"{key}[{i}]", source) for i, v in enumerate(value))

    def dump(self, value: Matrix) -> Any:
        matrix = np.array(value)
        if np.array_equal(matrix, np.diag(np.diag(matrix))):
            return np.diag(matrix).tolist()
        return [list(row) for row in value]


def _steps_cost(steps: int) -> str:
    return f"a run would record about {limits.format_bytes(limits.experiment_bytes(steps))}"


def _horizon_cost(horizon: int) -> str:
    need = limits.basis_bytes([horizon, horizon], horizon)
    return (f"standard MPC would have 2 x {show(horizon)} decision variables and matrices of "
            f"about {limits.format_bytes(need)}")


def _order_cost(order: int) -> str:
    return f"its Laguerre network alone would take {limits.format_bytes(8 * order * order)}"


_LENGTH = limits.MAX_LENGTH
_SLIP = _Number(0.0, 1.0, high_open=True)
_POSITIVE = _Number(0.0, low_open=True)
_EPSILON = _Number(limits.MIN_EPSILON, unit="m or rad")
# Np of a scenario: every run builds standard MPC too, whose pulse basis has 2 Np variables.
_HORIZON = _Integer(1, limits.MAX_DECISION_VARIABLES // 2, _horizon_cost)
_SEED = _Integer(0, limits.MAX_SEED)
def _PHYSICAL_POSITIVE(unit: str) -> _Number:  # noqa: N802 - reads like the other types
    return _Number(0.0, limits.MAX_PHYSICAL, low_open=True, unit=unit)


_GRID_TYPES: dict[str, _Type] = {
    "slip_spread": _SLIP, "pole": _SLIP, "horizon": _HORIZON, "epsilon": _EPSILON,
    "floor_friction": _Number(0.0, limits.MAX_FRICTION, low_open=True),
    "ground_drag": _Number(0.0, limits.MAX_PHYSICAL), "actuator_lag": _Number(0.0, limits.MAX_TIME),
    "path_seed": _SEED, "max_speed": _Number(0.0, 100.0, low_open=True, unit="m/s"),
    "envelope_margin": _Number(0.0, 10.0), "figure_eight_period": _Number(
        0.0, limits.MAX_TIME, low_open=True, unit="s"),
}
GRID_KEYS = tuple(_GRID_TYPES)

# (table, key) -> (Scenario field, type). The order is the order of the written file.
# Every number has a finite range (rlmpc.limits), so nothing downstream overflows float64.
_SCHEMA: dict[str, dict[str, tuple[str, _Type]]] = {
    "robot": {
        "wheel_radius": ("wheel_radius", _Number(0.0, low_open=True, unit="m", limit=_LENGTH)),
        "track_width": ("track_width", _Number(0.0, low_open=True, unit="m", limit=_LENGTH)),
        "nominal_slip": ("nominal_slip", _List(_SLIP, 2, "[left, right]")),
    },
    "reference": {
        "radius": ("radius", _Number(0.0, low_open=True, unit="m", limit=_LENGTH)),
        "angular_rate": ("angular_rate", _Number(0.0, low_open=True, unit="rad/s",
                                                 limit=limits.MAX_WHEEL_SPEED)),
        "clockwise": ("clockwise", _Boolean()),
        "center": ("center", _List(_Number(limit=_LENGTH), 2, "[x, y] in m")),
        "phase": ("phase", _Number(unit="rad", limit=_LENGTH)),
        "kind": ("reference_kind", _Choice(*REFERENCE_KINDS)),
        "length": ("line_length", _Number(0.0, low_open=True, unit="m", limit=_LENGTH)),
        "speed": ("line_speed", _Number(0.0, 100.0, low_open=True, unit="m/s")),
        "heading": ("line_heading", _Number(unit="rad", limit=_LENGTH)),
        "start": ("line_start", _List(_Number(limit=_LENGTH), 2, "[x, y] in m")),
        "size": ("figure_eight_size", _Number(0.0, low_open=True, unit="m", limit=_LENGTH)),
        "period": ("figure_eight_period", _Number(0.0, limits.MAX_TIME, low_open=True,
                                                  unit="s")),
        "laps": ("laps", _Integer(1, 1000)),
        "points": ("waypoints", _List(_List(_Number(limit=_LENGTH), 2, "[x, y] in m"), None,
                                      "[[x, y], ...] in m", max_size=limits.MAX_PATH_POINTS)),
        "closed": ("closed", _Boolean()),
        "path": ("path_file", _Text()),
        "seed": ("path_seed", _SEED),
        "count": ("path_count", _Integer(2, 1000)),
        "step": ("path_step", _Number(0.0, low_open=True, unit="m", limit=_LENGTH)),
        "max_turn": ("path_max_turn", _Number(0.0, 2.6, unit="rad")),
    },
    "profile": {
        "min_speed": ("min_speed", _Number(0.0, 100.0, low_open=True, unit="m/s")),
        "max_speed": ("max_speed", _Number(0.0, 100.0, low_open=True, unit="m/s")),
        "max_acceleration": ("max_acceleration", _Number(0.0, 1000.0, low_open=True,
                                                         unit="m/s^2")),
        "max_turn_rate": ("max_turn_rate", _Number(0.0, limits.MAX_WHEEL_SPEED, low_open=True,
                                                   unit="rad/s")),
        "wheel_margin": ("wheel_margin", _Number(0.0, limits.MAX_WHEEL_SPEED, unit="rad/s")),
        "acceleration_share": ("acceleration_share", _Number(0.0, 1.0, low_open=True)),
    },
    "envelope": {
        "speed": ("envelope_speed", _List(_Number(0.0, 100.0, low_open=True), 2,
                                          "[v_min, v_max] in m/s")),
        "turn_rate": ("envelope_turn_rate", _List(_Number(limit=limits.MAX_WHEEL_SPEED), 2,
                                                  "[min, max] in rad/s")),
        "margin": ("envelope_margin", _Number(0.0, 10.0)),
    },
    "model": {
        "ts": ("ts", _Number(0.0, low_open=True, unit="s", limit=limits.MAX_TIME)),
        "discretisation": ("discretisation", _Choice("euler", "zoh")),
    },
    "limits": {
        "error": ("error_limit", _List(_Number(0.0, low_open=True, limit=_LENGTH), 3,
                                       "[m, m, rad]")),
        "wheel_speed": ("wheel_speed_bounds",
                        _List(_Number(limit=limits.MAX_WHEEL_SPEED), 2,
                              "[min, max] in rad/s, min < max", increasing=True)),
        "wheel_acceleration": ("wheel_acceleration",
                               _Number(0.0, limits.MAX_WHEEL_ACCELERATION, low_open=True,
                                       unit="rad/s^2")),
    },
    "weights": {
        "q": ("q", _Weight(3, definite=False)),
        "r": ("r", _Weight(2, definite=True)),
    },
    "disturbance": {
        "set": ("disturbance_set", _Choice("box", "slip")),
        "box": ("disturbance_box", _List(_Number(0.0, limit=_LENGTH), 3,
                                         "(half-widths of D, m, m, rad)")),
        "slip_spread": ("slip_spread", _SLIP),
        "kind": ("disturbance", _Choice("uniform", "vertex")),
    },
    "laguerre": {
        "pole": ("pole", _SLIP),
        "orders": ("orders", _List(_Integer(1, limits.MAX_LAGUERRE_ORDER, _order_cost), 2,
                                   "[left, right]")),
        "horizon": ("horizon", _HORIZON),
    },
    "tube": {"epsilon": ("epsilon", _EPSILON),
             "model": ("tube_model", _Choice("linear", "nonlinear")),
             "region": ("tube_region", _Region())},
    "run": {
        "plant": ("plant", _Choice("linear", "nonlinear", "mujoco")),
        "steps": ("steps", _Integer(1, limits.MAX_STEPS, _steps_cost)),
        "seed": ("seed", _SEED),
        "initial_error": ("initial_error", _List(_Number(limit=_LENGTH), 3, "[m, m, rad]")),
    },
    "plant": {
        "slip": ("plant_slip", _List(_SLIP, 2, "[left, right]")),
        "slip_events": ("slip_events", _Events()),
        "actuator_lag": ("actuator_lag", _Number(0.0, limits.MAX_TIME, unit="s")),
        "measurement_noise": ("measurement_noise", _List(
            _Number(0.0, limits.MAX_LENGTH), 3, "(standard deviations, m, m, rad)")),
    },
    "estimation": {
        "slip": ("estimate_slip", _Boolean()),
        "forgetting": ("forgetting", _Number(0.0, 1.0, low_open=True)),
        "redesign_step": ("redesign_step", _Number(0.0, 0.5, low_open=True)),
    },
    # The physical ranges of rlmpc.robots.mujoco_robot.MujocoRobot (rlmpc.limits); the bounds
    # on combinations (drag rate, physics steps per sample) are checked by building it.
    "mujoco": {
        "chassis_mass": ("chassis_mass", _Number(limits.MIN_MASS, limits.MAX_MASS, unit="kg")),
        "wheel_mass": ("wheel_mass", _Number(limits.MIN_MASS, limits.MAX_MASS, unit="kg")),
        "floor_friction": ("floor_friction",
                           _Number(0.0, limits.MAX_FRICTION, low_open=True)),
        "ground_drag": ("ground_drag", _Number(0.0, limits.MAX_GROUND_DRAG, unit="N s/m")),
        "torque_limit": ("torque_limit", _Number(0.0, limits.MAX_TORQUE, low_open=True,
                                                 unit="N m")),
        "servo_gain": ("servo_gain", _Number(0.0, limits.MAX_SERVO_GAIN, low_open=True,
                                             unit="N m s/rad")),
        "timestep": ("physics_timestep", _Number(limits.MIN_PHYSICS_TIMESTEP,
                                                 limits.MAX_PHYSICS_TIMESTEP, unit="s")),
        "impratio": ("impratio", _Number(1.0, limits.MAX_PHYSICAL)),
    },
    "campaign": {
        "seed": ("campaign_seed", _SEED),
        "initial_error_low": ("initial_error_low", _List(_Number(limit=_LENGTH), 3,
                                                         "[m, m, rad]")),
        "initial_error_high": ("initial_error_high", _List(_Number(limit=_LENGTH), 3,
                                                           "[m, m, rad]")),
    },
}
_FIELDS = {f.name for f in fields(Scenario)}
assert all(name in _FIELDS for keys in _SCHEMA.values() for name, _ in keys.values())

_LAGUERRE_CONTROLLERS = ("lmpc", "robust_lmpc")  # the others use the pulse basis (m Np)
_SAMPLE_KEYS = ("path_seed", "max_speed", "figure_eight_period")  # grid keys that change N


@functools.lru_cache(maxsize=256)
def _reference_samples(scenario: Scenario) -> int | None:
    """N of the scenario's reference (None for the circle, whose model is constant)."""
    samples = getattr(scenario.reference(), "steps", None)
    return None if samples is None else int(samples)


def _variables(scenario: Scenario, name: str) -> tuple[int, str]:
    """The decision variables of controller ``name``'s QP, and how they are counted."""
    if name in _LAGUERRE_CONTROLLERS:
        return sum(scenario.orders), (f"laguerre.orders {list(scenario.orders)}, horizon "
                                      f"{scenario.horizon}")
    inputs = len(scenario.orders)
    return inputs * scenario.horizon, f"standard MPC, m Np = {inputs} x {scenario.horizon}"


def _window_refusal(scenario: Scenario, name: str, where: str = "",
                    remedy: str = "or leave {name} out") -> str:
    """Why the QP windows of controller ``name`` on the scenario's reference do not fit
    MAX_MATRIX_BYTES, or "" if they do (or the reference is the circle)."""
    samples = _reference_samples(scenario)
    if samples is None:
        return ""
    variables, counted = _variables(scenario, name)
    need = limits.trajectory_bytes(samples, scenario.horizon, variables, len(scenario.orders))
    if need <= limits.MAX_MATRIX_BYTES:
        return ""
    # no apostrophe: the command line abbreviates the text between two as a quoted value
    return (f"the reference has {samples:,} samples{where}, whose model samples need about "
            f"{limits.format_bytes(need)} for {name} ({variables} decision variables: "
            f"{counted}), more than {limits.format_bytes(limits.MAX_MATRIX_BYTES)} "
            "(rlmpc.limits.MAX_MATRIX_BYTES); use a shorter path, fewer laps, a longer "
            f"model.ts or a shorter laguerre.horizon, {remedy.format(name=name)}")


def _sizing_points(scenario: Scenario) -> list[tuple[str, Scenario]]:
    """(where, the scenario there): its first grid point and every other value of an axis
    that changes the samples or the horizon, the other axes at their first value."""
    first = {name: values[0] for name, values in scenario.grid}
    points = [("", scenario.at(first))]
    for name, values in scenario.grid:
        if name == "horizon" or name in _SAMPLE_KEYS:
            points += [(f" at campaign.grid.{name} = {_show(value)}",
                        scenario.at({**first, name: value})) for value in values[1:]]
    if first:
        points[0] = (f" at the grid's first point {_show(first)}", points[0][1])
    return points



def _unknown(key: str, value: Any, known: list[str], source: str) -> ScenarioError:
    return ScenarioError(f"{source}: unknown key {key} = {_show(value)}; allowed: "
                         f"{', '.join(known)}")


def _parse(data: Any, source: str, base: Path | None = None) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: the file must hold tables (a mapping), got "
                            f"{_kind_of(data)} {_show(data)}; allowed: {', '.join(_SCHEMA)}")
    values: dict[str, Any] = {}
    for section, table in data.items():
        if section not in _SCHEMA:
            raise _unknown(_key(section), table, list(_SCHEMA), source)
        if not isinstance(table, dict):
            raise ScenarioError(f"{source}: {section} = {_show(table)} has the wrong type "
                                f"({_kind_of(table)}); allowed: a table of "
                                f"{', '.join(_SCHEMA[section])}")
        keys = _SCHEMA[section]
        for key, value in table.items():
            dotted = f"{section}.{_key(key)}"
            if section == "campaign" and key == "grid":
                values["grid"] = _parse_grid(value, source)
            elif key not in keys:
                allowed = list(keys) + (["grid"] if section == "campaign" else [])
                raise _unknown(dotted, value, allowed, source)
            else:
                name, kind = keys[key]
                values[name] = kind.check(value, dotted, source)
    values["source"] = source
    path_file = values.get("path_file")
    if path_file is not None and base is not None and not Path(path_file).is_absolute():
        try:
            values["path_file"] = str((base / path_file).resolve())  # relative to the scenario
        except (OSError, RuntimeError, ValueError) as e:  # RuntimeError: a symlink loop (3.11)
            reason = ("a symlink loop" if isinstance(e, RuntimeError)
                      or getattr(e, "errno", None) == errno.ELOOP else _abbreviated(str(e), 120))
            raise ScenarioError(f"{source}: reference.path = {_show(path_file)} cannot be "
                                f"resolved: {reason}; allowed: a regular CSV file") from None
    scenario = Scenario(**values)
    _check_consistent(scenario, source)
    return scenario


def _parse_grid(value: Any, source: str) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    if not isinstance(value, dict):
        raise ScenarioError(f"{source}: campaign.grid = {_show(value)} has the wrong type "
                            f"({_kind_of(value)}); allowed: a table of lists of "
                            f"{', '.join(GRID_KEYS)}")
    grid = []
    for key, values in value.items():
        dotted = f"campaign.grid.{_key(key)}"
        if key not in _GRID_TYPES:
            raise _unknown(dotted, values, list(GRID_KEYS), source)
        kind = _List(_GRID_TYPES[key], None, max_size=limits.MAX_GRID_POINTS)
        grid.append((key, kind.check(values, dotted, source)))
    # The product's size from the lengths alone: the points are never listed here.
    points = math.prod(len(values) for _, values in grid)
    if points > limits.MAX_GRID_POINTS:
        sizes = " x ".join(f"{len(values)} {key}" for key, values in grid)
        raise ScenarioError(f"{source}: campaign.grid has {sizes} = {points:,} points, more "
                            f"than {limits.MAX_GRID_POINTS:,} (rlmpc.limits); allowed: lists "
                            f"whose lengths multiply to at most {limits.MAX_GRID_POINTS:,}")
    return tuple(grid)


def _check_nonlinear_tube(scenario: Scenario, source: str) -> None:
    """What ``tube.model = "nonlinear"`` needs, before any tube is designed: a circle, no
    wheel-step limit, no slip estimation, and a region inside E and U's feedback range."""
    head = f'{source}: tube.model = "nonlinear"'
    if scenario.reference_kind != "circle":
        raise ScenarioError(f"{head} is certified on a circle, not on reference.kind = "
                            f"{_show(scenario.reference_kind)}; allowed: \"linear\" there")
    if scenario.wheel_acceleration is not None:
        raise ScenarioError(f"{head} does not bound wheel steps; allowed: leave "
                            "limits.wheel_acceleration out, or tube.model = \"linear\"")
    if scenario.estimate_slip:
        raise ScenarioError(f"{head} is certified for one slip interval; allowed: "
                            "estimation.slip = false, or tube.model = \"linear\"")
    region = RemainderRegion.symmetric(scenario.tube_region[:3], [scenario.tube_region[3]] * 2)
    try:
        with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
            refusal = region_refusal(scenario.at({}).problem(), region)
    except (ParameterError, FloatingPointError, OverflowError):
        return  # the problem's own error is raised, with its key, by the checks below
    if refusal:
        raise ScenarioError(f"{source}: tube.region = "
                            f"{_show(_SCHEMA['tube']['region'][1].dump(scenario.tube_region))}: "
                            f"{refusal}")


def _check_consistent(scenario: Scenario, source: str) -> None:
    """Cross-key checks, by building what a run builds (cheap: no tube is designed here).

    Invariant: each check below depends on at most one grid key (slip_spread: the slip range
    and D from slip; pole, horizon, epsilon: the experiment settings, each checked on its
    own), so checking every value of every grid axis once, with the other axes at their
    first value, covers every grid point: sum of the axis lengths builds, not their product.
    The exception is the reference, built from path_seed, max_speed, figure_eight_period and
    envelope_margin together: a combination of two of them that fails where each alone
    passes is found when its grid point runs, with the same typed error.
    """
    low, high = scenario.initial_error_low, scenario.initial_error_high
    if (low is None) != (high is None):
        raise ScenarioError(f"{source}: campaign.initial_error_low and initial_error_high "
                            f"must be given together, got {_show(low)} and {_show(high)}")
    if low is not None and high is not None and any(a > b for a, b in zip(low, high)):
        raise ScenarioError(f"{source}: campaign.initial_error_low = {_show(list(low))} exceeds "
                            f"initial_error_high = {_show(list(high))}; allowed: low <= high")
    if scenario.tube_model == "nonlinear":
        _check_nonlinear_tube(scenario, source)
    first = {name: values[0] for name, values in scenario.grid}
    checks: list[dict[str, Any]] = [first]
    for name, values in scenario.grid:
        checks += [{**first, name: value} for value in values[1:]]
    problem_built = set()
    reference_keys = ("path_seed", "max_speed", "figure_eight_period", "envelope_margin")
    for point in checks:
        at = scenario.at(point)
        nominal = np.asarray(at.nominal_slip)
        if np.any(nominal - at.slip_spread < 0.0) or np.any(nominal + at.slip_spread >= 1.0):
            key = "campaign.grid.slip_spread" if "slip_spread" in point else \
                "disturbance.slip_spread"
            raise ScenarioError(
                f"{source}: {key} = {at.slip_spread:g} takes the slip "
                f"{nominal.tolist()} +- {at.slip_spread:g} out of [0, 1); allowed: a spread "
                f"<= {float(min(nominal.min(), 1.0 - nominal.max())):g}")
        actual = nominal if at.plant_slip is None else np.asarray(at.plant_slip)
        for slip, key in [(actual, "plant.slip")] + [
                (np.asarray(event[2]), f"plant.slip_events[{i}].slip")
                for i, event in enumerate(at.slip_events)]:
            if at.plant != "linear" and (np.any(slip - at.slip_spread < 0.0)
                                         or np.any(slip + at.slip_spread >= 1.0)):
                raise ScenarioError(
                    f"{source}: {key} = {slip.tolist()} +- disturbance.slip_spread "
                    f"{at.slip_spread:g} leaves [0, 1); allowed: a slip within "
                    f"[{at.slip_spread:g}, {1.0 - at.slip_spread:g})")
        where = f" at grid point {_show(point)}" if point else ""
        try:
            # Floating-point trouble (values in range whose combination overflows) raises
            # here instead of printing RuntimeWarnings; underflow to 0 is harmless.
            with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
                # The problem depends on the grid through slip_spread (D from slip) and the
                # keys of the reference; each axis is built against the others' first value.
                spread = at.slip_spread if at.disturbance_set == "slip" else None
                built = (spread, *(getattr(at, key) for key in reference_keys))
                if built not in problem_built:
                    problem_built.add(built)
                    samples = _reference_samples(at)
                    if at.steps is not None and samples is not None and at.steps > samples:
                        raise ParameterError(
                            f"run.steps = {at.steps} is longer than the reference's {samples} "
                            "samples; a run on a trajectory ends where it ends: leave steps "
                            "out or lower it")
                    # the controllers are not known yet (a campaign checks its own with
                    # Scenario.check_sizes): refuse only what none of them can hold
                    refusals = [_window_refusal(at, name, remedy="whatever the "
                                                "controllers (this QP is their smallest)")
                                for name in CONTROLLERS]
                    if all(refusals):
                        smallest = min(CONTROLLERS, key=lambda name: _variables(at, name)[0])
                        raise ParameterError(refusals[CONTROLLERS.index(smallest)])
                    at.problem()
                at.experiment_config()
                if at.plant == "mujoco":
                    at.mujoco_robot().substeps(at.ts)
                    at.mujoco_robot().check_wheel(at.wheel_radius)
        except ParameterError as e:
            raise ScenarioError(f"{source}: inconsistent scenario{where}: {e}") from None
        except (FloatingPointError, OverflowError) as e:
            raise ScenarioError(f"{source}: inconsistent scenario{where}: building the model "
                                f"overflows float64 ({e}); allowed: values whose products "
                                "stay finite (a smaller ts, angular_rate or radius, a larger "
                                "wheel_radius)") from None


def _abbreviated(text: str, limit: int = limits.SHOWN_CHARACTERS) -> str:
    """A line of the file or a parser's message: one line of at most ``limit`` characters."""
    line = " ".join(text.split())
    return line if len(line) <= limit else line[:limit] + f"... ({len(line)} characters)"


def _syntax_error(source: str, text: str, kind: str, line: int | None, column: int | None,
                  problem: str) -> ScenarioError:
    where = ""
    if line is not None:
        start = 0
        for _ in range(line - 1):  # the line without splitting the whole file
            start = text.find("\n", start) + 1
            if start == 0:
                break
        end = text.find("\n", start)
        snippet = _abbreviated(text[start:end if end >= 0 else len(text)]) if start or \
            line == 1 else ""
        where = f" at line {line}" + (f", column {column}" if column else "") + (
            f" ({snippet})" if snippet else "")
    return ScenarioError(f"{source}: malformed {kind}{where}: {_abbreviated(problem, 200)}; "
                         f"allowed: valid {kind} with the tables {', '.join(_SCHEMA)}")


def _too_deep(source: str, text: str, kind: str) -> ScenarioError:
    """The nesting error, built from the text (never from the too-deep data)."""
    line = None
    for number, content in enumerate(text.split("\n"), 1):  # the first line that opens many
        if content.count("[") + content.count("{") > limits.MAX_NESTING:
            line = number
            break
    return _syntax_error(source, text, kind, line, None,
                         f"lists or tables nested deeper than {limits.MAX_NESTING} levels "
                         "(rlmpc.limits); a scenario nests 3 (weights.q = [[..], ..])")


def _depth_exceeds(data: Any, limit: int) -> bool:
    """Whether lists and tables nest deeper than ``limit`` in ``data`` (a tree from TOML).

    Iterative (an explicit stack), and stops at the first node past the limit.
    """
    stack = [(data, 1)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item
        for child in children:
            if isinstance(child, (dict, list)):
                if depth + 1 > limit:
                    return True
                stack.append((child, depth + 1))
    return False


def _integer_line(text: str) -> int | None:
    """The line of the first run of digits longer than Python converts (4300), if any."""
    for match in re.finditer(r"[0-9_]+", text):  # linear: each character is read once
        if match.end() - match.start() > 4300:
            return text.count("\n", 0, match.start()) + 1
    return None


_INTEGER_TOO_LONG = "an integer of more than 4300 digits (Python reads no longer ones)"


def _read_toml(text: str, source: str) -> Any:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        message = str(e)
        line = column = None
        if "(at line " in message:
            message, _, place = message.partition(" (at line ")
            numbers = place.rstrip(")").split(", column ")
            line, column = int(numbers[0]), int(numbers[1]) if len(numbers) > 1 else None
        raise _syntax_error(source, text, "TOML", line, column, message) from None
    except ValueError as e:  # int() of a digit string past sys.get_int_max_str_digits()
        problem = _INTEGER_TOO_LONG if "integer string conversion" in str(e) else str(e)
        raise _syntax_error(source, text, "TOML", _integer_line(text), None, problem) from None
    except RecursionError:
        # tomllib recurses once per nesting level: past Python's limit it stops here, fast.
        # The message is built from constants only (no recursion into the data).
        raise _too_deep(source, text, "TOML") from None
    if _depth_exceeds(data, limits.MAX_NESTING):
        raise _too_deep(source, text, "TOML")
    return data


@functools.cache
def _yaml_loader() -> type:
    """A SafeLoader (safe_load's rules: no tag constructs anything but plain data) that
    bounds the nesting while composing, bounds merge keys and reports bad scalars with a mark.
    """
    import yaml
    from yaml.constructor import ConstructorError
    from yaml.nodes import MappingNode, SequenceNode

    class Loader(yaml.SafeLoader):
        depth = 0
        merged = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            # Invariant: at most MAX_NESTING nested collections are being composed, so the
            # composer's recursion stays far from Python's limit.
            self.depth += 1
            try:
                if self.depth > limits.MAX_NESTING:
                    mark = self.peek_event().start_mark
                    raise yaml.composer.ComposerError(
                        None, None, f"lists or tables nested deeper than {limits.MAX_NESTING} "
                        "levels (rlmpc.limits)", mark)
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

        def flatten_mapping(self, node: Any) -> None:
            # A merge key (<<) copies entries: bound the copies over the whole file, so a
            # few lines cannot merge one big table into thousands of others.
            for key_node, value_node in node.value:
                if key_node.tag != "tag:yaml.org,2002:merge":
                    continue
                subnodes = [value_node] if isinstance(value_node, MappingNode) else (
                    value_node.value if isinstance(value_node, SequenceNode) else [])
                for subnode in subnodes:
                    if isinstance(subnode, MappingNode):
                        self.flatten_mapping(subnode)
                        self.merged += len(subnode.value)
                if self.merged > limits.MAX_YAML_MERGED:
                    raise ConstructorError(
                        None, None, f"merge keys (<<) copy more than "
                        f"{limits.MAX_YAML_MERGED:,} entries (rlmpc.limits)", node.start_mark)
            super().flatten_mapping(node)

        def construct_object(self, node: Any, deep: bool = False) -> Any:
            try:
                return super().construct_object(node, deep)
            except (ValueError, OverflowError) as e:  # e.g. int() past 4300 digits, 2001-13-01
                problem = (_INTEGER_TOO_LONG if "integer string conversion" in str(e)
                           else f"cannot read the value: {e}")
                raise ConstructorError(None, None, problem, node.start_mark) from None

    return Loader


def _read_yaml(text: str, source: str) -> Any:
    import yaml

    try:
        data = yaml.load(text, Loader=_yaml_loader())  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = " ".join(str(getattr(e, "problem", None) or e).split())
        raise _syntax_error(source, text, "YAML", mark.line + 1 if mark else None,
                            mark.column + 1 if mark else None, problem) from None
    except RecursionError:  # a backstop: the composer's depth is bounded above
        raise _too_deep(source, text, "YAML") from None
    return {} if data is None else data


def _source(path: Path) -> str:
    """The file's name for messages: the path, abbreviated to its end if very long."""
    text = str(path)
    if len(text) > 2 * limits.SHOWN_CHARACTERS or not text.isprintable():
        text = show(text)  # quoted and escaped, so it stays one line
        if len(text) > 2 * limits.SHOWN_CHARACTERS:
            text = "..." + text[-2 * limits.SHOWN_CHARACTERS:]
    return text


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a TOML (``.toml``) or YAML (``.yaml``, ``.yml``) scenario file.

    Raises :class:`~rlmpc.errors.ScenarioError` (one line) for anything wrong with the path,
    the file or its content; the work is bounded by the file's size (at most
    :data:`~rlmpc.limits.MAX_FILE_BYTES`).
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ScenarioError(f"a scenario file path must be a str or a path, got "
                            f"{type(path).__name__} {show(path)}; e.g. load_scenario(\"s.toml\")")
    try:
        path = Path(os.fsdecode(os.fspath(path)))
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"a scenario file path must be a str or a path, got {show(path)}: "
                            f"{e}") from None
    source = _source(path)
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".yaml", ".yml"):
        raise ScenarioError(f"{source}: unknown scenario file type {show(path.suffix)}; "
                            "allowed: .toml, .yaml, .yml")
    try:
        # never more than the limit, and only a regular file (a FIFO would block the open)
        raw = read_regular_file(path, limits.MAX_FILE_BYTES)
        if len(raw) > limits.MAX_FILE_BYTES:
            raise ScenarioError(f"{source}: the scenario file is larger than "
                                f"{limits.MAX_FILE_BYTES:,} bytes (rlmpc.limits); allowed: a "
                                "scenario of a few tables")
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError, ValueError) as e:
        if isinstance(e, ScenarioError):
            raise
        reason = (e.strerror if isinstance(e, OSError) and e.strerror and e.errno == 0
                  else str(e))  # errno 0: read_regular_file's own refusal, in words
        raise ScenarioError(f"{source}: cannot read the scenario file: "
                            f"{_abbreviated(reason, 200)}") from None
    data = _read_toml(text, source) if suffix == ".toml" else _read_yaml(text, source)
    return _parse(data, source, path.parent)


def paper_scenario() -> Scenario:
    """The paper's scenario, read from the file shipped with the package."""
    with resources.as_file(resources.files("rlmpc") / "scenarios" / "paper.toml") as path:
        return load_scenario(path)


def _toml_value(value: Any) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value)  # shortest repr: reads back to the same float
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def to_toml(scenario: Scenario) -> str:
    """The scenario as a TOML file that :func:`load_scenario` reads back to an equal Scenario."""
    lines: list[str] = []
    data = scenario.as_dict()
    for section, table in data.items():
        grid = table.pop("grid", None) if section == "campaign" else None
        if table:
            lines += [f"[{section}]", *(f"{k} = {_toml_value(v)}" for k, v in table.items()), ""]
        if grid:
            lines += ["[campaign.grid]", *(f"{k} = {_toml_value(v)}" for k, v in grid.items()),
                      ""]
    return "\n".join(lines)

