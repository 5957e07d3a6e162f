"""The scenario file as data: its tables as pydantic models, and the JSON Schema they publish.

A scenario file (TOML or YAML) is a mapping of the tables below; every table and every key
is optional, and a key left out takes the paper's value (Sec. V of the paper). The models
nest as the file does::

    ScenarioFile
      robot, reference, profile, envelope, model, limits, weights, disturbance, laguerre,
      tube (tube.region), run, plant (plant.slip_events[i]), estimation, following,
      mujoco, campaign (campaign.grid)

Each model is frozen and refuses unknown keys (``extra="forbid"``); values are strict (an
integer key refuses 1.0, a number key refuses ``"1e-5"`` and ``true``; a number may be
written as an integer). Each field's description gives its meaning and unit, its range
comes from :mod:`rlmpc.limits`, and ``x-unit`` (a JSON Schema annotation of this schema)
repeats the unit, or for a list the meaning of its entries, as refusals print it. A field's
name is the :class:`~rlmpc.studies.scenario.Scenario` attribute it fills; its alias is the
key of the file.

:func:`scenario_json_schema` is the JSON Schema (draft 2020-12) the models emit: editors
complete and check keys with it (``#:schema`` in TOML, ``# yaml-language-server: $schema=``
in YAML; ``rlmpc schema`` writes it). What the schema cannot say, the loader still refuses:
:data:`LOADER_ONLY_RULES` lists those rules, each with the reason.

Invariant: this module imports nothing of rlmpc but :mod:`rlmpc.limits` (and the rules'
table, :mod:`rlmpc.studies.schema_rules`); it validates and
describes, and builds nothing.
"""

from __future__ import annotations

import copy
import functools
import itertools
import math
from typing import Annotated, Any, Literal, TypeVar

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic.functional_validators import AfterValidator, ModelWrapValidatorHandler
from pydantic_core import PydanticCustomError

from .. import limits
from .schema_rules import LOADER_ONLY_RULES, LoaderOnlyRule

__all__ = [
    "GRID_KEYS", "LOADER_ONLY_RULES", "SCHEMA_ID", "TABLES", "LoaderOnlyRule", "ScenarioFile",
    "scenario_json_schema",
]

SCHEMA_ID = "urn:rlmpc:scenario"
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


def _refuse(rule: str, problem: str, allowed: str = "") -> PydanticCustomError:
    """A refusal by ``rule`` of :data:`LOADER_ONLY_RULES`, read by rlmpc.studies.messages
    (``allowed``: what to write instead; by default, what the key's schema allows)."""
    assert rule in LOADER_ONLY_RULES
    return PydanticCustomError(rule, "{problem}", {"problem": problem, "allowed": allowed})


# --- kinds of value ---------------------------------------------------------------------------

_L = limits.MAX_LENGTH
_W = limits.MAX_WHEEL_SPEED
# A finite float64; an integer of the file is read as one (strict: not true, not "1").
Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[Finite, Field(gt=0.0, le=_L)]  # a length (m) or angle (rad) > 0
Signed = Annotated[Finite, Field(ge=-_L, le=_L)]  # a coordinate (m) or angle (rad)
NonNegative = Annotated[Finite, Field(ge=0.0, le=_L)]  # a half-width or deviation
Slip = Annotated[Finite, Field(ge=0.0, lt=1.0)]  # also the Laguerre pole a
Speed = Annotated[Finite, Field(gt=0.0, le=100.0)]  # m/s
Rate = Annotated[Finite, Field(gt=0.0, le=_W)]  # rad/s
SignedRate = Annotated[Finite, Field(ge=-_W, le=_W)]  # rad/s
Duration = Annotated[Finite, Field(gt=0.0, le=limits.MAX_TIME)]  # s
Lag = Annotated[Finite, Field(ge=0.0, le=limits.MAX_TIME)]  # s
Fraction = Annotated[Finite, Field(gt=0.0, le=1.0)]
Margin = Annotated[Finite, Field(ge=0.0, le=10.0)]  # a fraction of an extent
Epsilon = Annotated[Finite, Field(ge=limits.MIN_EPSILON)]  # m or rad
Friction = Annotated[Finite, Field(gt=0.0, le=limits.MAX_FRICTION)]
Mass = Annotated[Finite, Field(ge=limits.MIN_MASS, le=limits.MAX_MASS)]  # kg
EventTime = Annotated[Finite, Field(ge=0.0, le=limits.MAX_PHYSICAL)]  # s
Seed = Annotated[int, Field(ge=0, le=limits.MAX_SEED)]
# Np of a scenario: every run builds standard MPC too, whose pulse basis has 2 Np variables.
Horizon = Annotated[int, Field(ge=1, le=limits.MAX_DECISION_VARIABLES // 2)]
Order = Annotated[int, Field(ge=1, le=limits.MAX_LAGUERRE_ORDER)]
# A run's traces within MAX_RUN_BYTES (rlmpc.limits.run_bytes): at most MAX_RUN_STEPS.
Steps = Annotated[int, Field(ge=1, le=limits.MAX_RUN_STEPS)]
Point = Annotated[list[Signed], Field(min_length=2, max_length=2)]  # [x, y] m
SlipPair = Annotated[list[Slip], Field(min_length=2, max_length=2)]  # [left, right]
SpeedPair = Annotated[list[Speed], Field(min_length=2, max_length=2)]
RatePair = Annotated[list[SignedRate], Field(min_length=2, max_length=2)]
OrderPair = Annotated[list[Order], Field(min_length=2, max_length=2)]
ErrorVector = Annotated[list[Signed], Field(min_length=3, max_length=3)]  # [m, m, rad]
ErrorBounds = Annotated[list[Positive], Field(min_length=3, max_length=3)]  # half-widths
HalfWidths = Annotated[list[NonNegative], Field(min_length=3, max_length=3)]
Points = Annotated[list[Point], Field(min_length=1, max_length=limits.MAX_PATH_POINTS)]


def _printable(text: str) -> str:
    if not text.isprintable():
        raise _refuse("printable", "is empty, too long or not printable")
    return text


# The pattern is what JSON Schema can say; the AfterValidator is Python's isprintable.
PathText = Annotated[str, Field(min_length=1, max_length=4096, pattern=r"^[^\x00-\x1f\x7f]*$"),
                     AfterValidator(_printable)]


def _increasing(values: list[float]) -> list[float]:
    if any(b <= a for a, b in itertools.pairwise(values)):
        raise _refuse("wheel_speed_order", "is not increasing")
    return values


WheelBounds = Annotated[list[SignedRate], Field(min_length=2, max_length=2),
                        AfterValidator(_increasing)]


def _weight_form(value: Any) -> str | None:
    """A weight is a diagonal (a list of numbers) or a matrix (a list holding a list)."""
    if not isinstance(value, list):
        return None
    return "matrix" if any(isinstance(entry, list) for entry in value) else "diagonal"


# A weight matrix by its diagonal (Q: entries >= 0, R: > 0) or in full (entries at most
# MAX_WEIGHT in magnitude; symmetry and definiteness are the problem's checks).
_Entry = Annotated[Finite, Field(ge=-limits.MAX_WEIGHT, le=limits.MAX_WEIGHT)]
_DIAGONAL = Field(json_schema_extra={"title": "diagonal", "x-unit": "the diagonal"})
_MATRIX = Field(json_schema_extra={"title": "matrix", "x-unit": "a symmetric matrix, by rows"})
QWeight = Annotated[
    Annotated[list[Annotated[Finite, Field(ge=0.0, le=limits.MAX_WEIGHT)]],
              Field(min_length=3, max_length=3), Tag("diagonal"), _DIAGONAL]
    | Annotated[list[Annotated[list[_Entry], Field(min_length=3, max_length=3)]],
                Field(min_length=3, max_length=3), Tag("matrix"), _MATRIX],
    Discriminator(_weight_form)]
RWeight = Annotated[
    Annotated[list[Annotated[Finite, Field(gt=0.0, le=limits.MAX_WEIGHT)]],
              Field(min_length=2, max_length=2), Tag("diagonal"), _DIAGONAL]
    | Annotated[list[Annotated[list[_Entry], Field(min_length=2, max_length=2)]],
                Field(min_length=2, max_length=2), Tag("matrix"), _MATRIX],
    Discriminator(_weight_form)]


def _key(default: Any, description: str, unit: str = "", alias: str | None = None) -> Any:
    """A key of a table: its default (the paper's), meaning and unit."""
    text = f"{description} ({unit})." if unit else f"{description}."
    extra: dict[str, Any] | None = {"x-unit": unit} if unit else None
    return Field(default, alias=alias, description=text, json_schema_extra=extra)


def _axis(key: str, unit: str = "") -> Any:
    """A list of campaign.grid: 1 to MAX_GRID_POINTS values of ``key`` (their unit is the
    items')."""
    return Field(None, description=f"Values of {key}" + (f" ({unit})." if unit else "."))


def _unit(unit: str) -> Any:
    """The unit of a list's items."""
    return Field(json_schema_extra={"x-unit": unit})


T = TypeVar("T")
Axis = Annotated[list[T], Field(min_length=1, max_length=limits.MAX_GRID_POINTS)]
Laps = Annotated[int, Field(ge=1, le=1000)]
PathCount = Annotated[int, Field(ge=2, le=1000)]
Turn = Annotated[Finite, Field(ge=0.0, le=2.6)]  # rad: short of a reversal
Acceleration = Annotated[Finite, Field(gt=0.0, le=1000.0)]  # m/s^2
WheelMargin = Annotated[Finite, Field(ge=0.0, le=_W)]  # rad/s
WheelAcceleration = Annotated[Finite, Field(gt=0.0, le=limits.MAX_WHEEL_ACCELERATION)]
RedesignStep = Annotated[Finite, Field(ge=limits.MIN_REDESIGN_STEP, le=0.5)]
# A half-width of the nonlinear tube's region: at least a micrometre (m), a microradian (rad)
# or a microradian per second (rad/s), limits.MIN_TUBE_REGION.
RegionWidth = Annotated[Finite, Field(ge=limits.MIN_TUBE_REGION, le=_L)]
RegionRate = Annotated[Finite, Field(ge=limits.MIN_TUBE_REGION, le=_W)]
Drag = Annotated[Finite, Field(ge=0.0, le=limits.MAX_GROUND_DRAG)]  # N s/m
Torque = Annotated[Finite, Field(gt=0.0, le=limits.MAX_TORQUE)]  # N m
ServoGain = Annotated[Finite, Field(gt=0.0, le=limits.MAX_SERVO_GAIN)]  # N m s/rad
PhysicsTimestep = Annotated[Finite, Field(ge=limits.MIN_PHYSICS_TIMESTEP,
                                          le=limits.MAX_PHYSICS_TIMESTEP)]  # s
Impratio = Annotated[Finite, Field(ge=1.0, le=limits.MAX_PHYSICAL)]
AnyDrag = Annotated[Finite, Field(ge=0.0, le=limits.MAX_PHYSICAL)]  # N s/m


class _Table(BaseModel):
    """A table of the file: frozen, strict, and no key but its own."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, defer_build=True)


# --- the tables ------------------------------------------------------------------------------
# The order of the fields is the order of a written file (rlmpc.studies.scenario.to_toml).


class RobotTable(_Table):
    """[robot]: the differential-drive robot of Eq. (1)."""

    model_config = ConfigDict(title="robot")

    wheel_radius: Positive = _key(0.05, "Wheel radius r", "m")
    track_width: Positive = _key(0.15, "Track width h, between the wheel contact points", "m")
    nominal_slip: SlipPair = _key([0.15, 0.15], "Nominal slip [i_l, i_r] of the model",
                                  "[left, right]")


class ReferenceTable(_Table):
    """[reference]: the path to track; kind says which of the other keys apply."""

    model_config = ConfigDict(title="reference")

    radius: Positive = _key(3.0, "circle: radius R", "m")
    angular_rate: Rate = _key(math.pi / 16.0, "circle: angular rate", "rad/s")
    clockwise: bool = _key(True, "circle: clockwise (the paper's) or counter-clockwise")
    center: Point = _key([0.0, 0.0], "circle and figure_eight: centre", "[x, y] in m")
    phase: Signed = _key(0.0, "circle: polar angle at t = 0", "rad")
    reference_kind: Literal["circle", "line", "figure_eight", "waypoints", "file",
                            "random"] = _key(
        "circle", "The reference: a circle (the paper's), a line, a figure-eight (lemniscate "
        "of Gerono), waypoints, a path file or a seeded random path", alias="kind")
    line_length: Positive = _key(10.0, "line: length", "m", alias="length")
    line_speed: Speed = _key(0.4, "line: speed", "m/s", alias="speed")
    line_heading: Signed = _key(0.0, "line: heading", "rad", alias="heading")
    line_start: Point = _key([0.0, 0.0], "line: start", "[x, y] in m", alias="start")
    figure_eight_size: Positive = _key(6.0, "figure_eight: total width", "m", alias="size")
    figure_eight_period: Duration = _key(60.0, "figure_eight: time per lap", "s",
                                         alias="period")
    laps: Laps = _key(1, "figure_eight: laps")
    waypoints: Points = _key(None, "waypoints: the points, timed by [profile]",
                             "[[x, y], ...] in m", alias="points")
    closed: bool = _key(False, "waypoints, file and random: the path closes on its start")
    path_file: PathText = _key(
        None, "file: a CSV of t, x, y, theta or of x, y (untimed: timed by [profile]), "
        "relative to the scenario file", alias="path")
    path_seed: Seed = _key(0, "random: seed of the path", alias="seed")
    path_count: PathCount = _key(8, "random: waypoints", alias="count")
    path_step: Positive = _key(2.0, "random: distance between waypoints", "m", alias="step")
    path_max_turn: Turn = _key(1.0, "random: largest turn between segments", "rad",
                               alias="max_turn")


class ProfileTable(_Table):
    """[profile]: the speed profile that times untimed paths (waypoints, x-y files, random)."""

    model_config = ConfigDict(title="profile")

    min_speed: Speed = _key(0.2, "Slowest speed v_min > 0 (at v_r = 0 e_y is uncontrollable)",
                            "m/s")
    max_speed: Speed = _key(0.6, "Fastest speed", "m/s")
    max_acceleration: Acceleration = _key(0.5, "Acceleration along the path", "m/s^2")
    max_turn_rate: Rate = _key(0.4, "Fastest turn: keeps the envelope narrow enough for one "
                                    "tube", "rad/s")
    wheel_margin: WheelMargin = _key(
        3.0, "Wheel speed kept free at both wheel limits (raised, and the path re-timed, when "
             "the tube's K Z needs more)", "rad/s")
    acceleration_share: Fraction = _key(0.5, "Share of limits.wheel_acceleration the profile "
                                             "may use")


class EnvelopeTable(_Table):
    """[envelope]: the reference velocities the tube of a trajectory is certified for."""

    model_config = ConfigDict(title="envelope")

    envelope_speed: SpeedPair = _key(None, "Speed range (default: the reference's own)",
                                     "[v_min, v_max] in m/s", alias="speed")
    envelope_turn_rate: RatePair = _key(None, "Turn-rate range (default: the reference's own)",
                                        "[min, max] in rad/s", alias="turn_rate")
    envelope_margin: Margin = _key(0.0, "Widens the default envelope by this fraction of its "
                                        "extent", alias="margin")


class ModelTable(_Table):
    """[model]: the error model of Eq. (5)-(6)."""

    model_config = ConfigDict(title="model")

    ts: Duration = _key(0.2, "Sampling time Ts", "s")
    discretisation: Literal["euler", "zoh"] = _key(
        "euler", "euler: Eq. (6) of the paper; zoh: exact")


class LimitsTable(_Table):
    """[limits]: the constraint sets E and U."""

    model_config = ConfigDict(title="limits")

    error_limit: ErrorBounds = _key([0.5, 0.5, 0.5], "Half-widths of the error set E",
                                    "[m, m, rad]", alias="error")
    wheel_speed_bounds: WheelBounds = _key(
        [-20.0, 20.0], "Bounds on the total wheel speed (feedforward + feedback)",
        "[min, max] in rad/s, min < max", alias="wheel_speed")
    wheel_acceleration: WheelAcceleration = _key(
        None, "|w(k) - w(k-1)| <= Ts x this (default: no limit)", "rad/s^2")


class WeightsTable(_Table):
    """[weights]: the cost weights of Eq. (12); the terminal weight is the DARE's."""

    model_config = ConfigDict(title="weights")

    q: QWeight = _key([3000.0, 400.0, 1.0], "State weight Q: its diagonal (>= 0), or in full")
    r: RWeight = _key([0.25, 0.25], "Input weight R: its diagonal (> 0), or in full")


class DisturbanceTable(_Table):
    """[disturbance]: the bounded disturbance set D and how the linear plant draws from it."""

    model_config = ConfigDict(title="disturbance")

    disturbance_set: Literal["box", "slip"] = _key(
        "box", "box: D is the box below; slip: D from slip_spread and the wheel limits",
        alias="set")
    disturbance_box: HalfWidths = _key([0.015, 0.0, 0.015], "Half-widths of D (d_2 = 0: the "
                                       "paper's flat D)", "half-widths of D, m, m, rad",
                                       alias="box")
    slip_spread: Slip = _key(0.01, "Slip deviation |i - i_nominal| per wheel on the slipping "
                                   "robot (and of D from slip)")
    disturbance: Literal["uniform", "vertex"] = _key(
        "uniform", "Linear plant: d uniform in D, or at its vertices", alias="kind")


class LaguerreTable(_Table):
    """[laguerre]: the Laguerre network of Eq. (10)."""

    model_config = ConfigDict(title="laguerre")

    pole: Slip = _key(0.9, "Laguerre pole a")
    orders: OrderPair = _key([2, 2], "Orders [N_l, N_r]", "[left, right]")
    horizon: Horizon = _key(15, "Prediction horizon Np, in samples")


class RegionTable(_Table):
    """tube.region: half-widths of the nominal boxes of e_bar and u_bar that the nonlinear
    tube is certified over."""

    model_config = ConfigDict(title="tube.region")

    error: Annotated[list[RegionWidth], Field(min_length=3, max_length=3)] = _key(
        [0.01, 0.01, 0.05], "Half-widths of the box of e_bar, each at least 1e-6 (a "
        "micrometre or microradian: finer than odometry resolves, and the remainder bound "
        "degenerates in float64)", "[e_x m, e_y m, e_theta rad]")
    input: RegionRate = _key(0.2, "Half-width of the box of u_bar, at least 1e-6", "rad/s")


class TubeTable(_Table):
    """[tube]: the tube set Z and what it is certified for."""

    model_config = ConfigDict(title="tube")

    epsilon: Epsilon = _key(1e-5, "Accuracy of the minimal-RPI approximation", "m or rad")
    tube_model: Literal["linear", "nonlinear", "funnel"] = _key(
        "linear", "linear: the tube of the error model with d in D; nonlinear: certified on "
        "the slipping robot, slip in nominal_slip +- disturbance.slip_spread (a circle, or a trajectory over its "
        "speed envelope); funnel: the four controllers with the linear tube, and besides "
        "them the certified funnel law, certified on the slipping robot for that slip "
        "interval from run.initial_error (a circle) or from tube.start_box (a trajectory)",
        alias="model")
    tube_region: RegionTable = Field(
        default_factory=RegionTable, alias="region",
        description="The region R of tube.model = \"nonlinear\" (unused by the other tubes: "
                    "refused with them).")
    tube_start_box: HalfWidths = Field(  # no default in the schema: only the funnel reads it
        default_factory=lambda: [0.0, 0.0, 0.0], alias="start_box",
        description="tube.model = \"funnel\": half-widths of the starts certified, around "
                    "run.initial_error on a circle, around 0 at sample 0 along a trajectory "
                    "(which must hold run.initial_error); 0 by default; refused with the "
                    "other tubes ([e_x m, e_y m, e_theta rad]).",
        json_schema_extra={"x-unit": "[e_x m, e_y m, e_theta rad]"})

    @field_validator("tube_region")
    @classmethod
    def _read_by_the_model(cls, region: RegionTable, info: ValidationInfo) -> RegionTable:
        model = info.data.get("tube_model")
        if model in ("linear", "funnel"):  # absent: tube.model's own refusal
            raise _refuse("tube_region", f'is read by the nonlinear tube only, and tube.model '
                          f'is "{model}"', 'tube.model = "nonlinear", or leave tube.region out')
        return region

    @field_validator("tube_start_box")
    @classmethod
    def _read_by_the_funnel(cls, box: list[float], info: ValidationInfo) -> list[float]:
        model = info.data.get("tube_model")
        if model in ("linear", "nonlinear"):  # absent: tube.model's own refusal
            raise _refuse("tube_region", f'tube.start_box is read by the funnel certificate '
                          f'only, and tube.model is "{model}"',
                          'tube.model = "funnel", or leave tube.start_box out')
        return box


class RunTable(_Table):
    """[run]: one closed-loop run of the four controllers."""

    model_config = ConfigDict(title="run")

    plant: Literal["linear", "nonlinear", "mujoco"] = _key(
        "linear", "linear: Eq. (8) with d in D; nonlinear: the slipping robot; mujoco: the "
        "MuJoCo robot (pip install \"rlmpc[mujoco]\")")
    steps: Steps = _key(None, "Samples (default: one lap of the circle, or the whole "
                              "trajectory); at most 250,000, whose traces take about 0.9 GB")
    seed: Seed = _key(0, "Seed of the disturbance or slip sequence")
    initial_error: ErrorVector = _key([-0.10, -0.20, -0.20], "Initial error e(0)",
                                      "[m, m, rad]")


class SlipEventTable(_Table):
    """plant.slip_events[i]: the robot's slip on the window [start, end) seconds."""

    model_config = ConfigDict(title="plant.slip_events")

    start: EventTime = Field(description="Start of the window (s).",
                             json_schema_extra={"x-unit": "s"})
    end: EventTime = Field(description="End of the window, after start (s).",
                           json_schema_extra={"x-unit": "s"})
    slip: SlipPair = Field(description="Slip on the window ([left, right]).",
                           json_schema_extra={"x-unit": "[left, right]"})

    @field_validator("end")
    @classmethod
    def _after_start(cls, end: float, info: ValidationInfo) -> float:
        start = info.data.get("start")
        if start is not None and end <= start:
            raise _refuse("slip_event_order", f"is not after start = {start:g}",
                          "an end after start, in s")
        return end


class PlantTable(_Table):
    """[plant]: how the simulated robot differs from the controllers' model."""

    model_config = ConfigDict(title="plant")

    plant_slip: SlipPair = _key(None, "The robot's actual slip (default: robot.nominal_slip)",
                                "[left, right]", alias="slip")
    slip_events: list[SlipEventTable] = _key(
        [], "Windows of another slip: an array of tables start, end, slip")
    actuator_lag: Lag = _key(0.0, "First-order lag of the wheels behind the command", "s")
    measurement_noise: HalfWidths = _key(None, "Standard deviations of the measured error "
                                         "(seeded)", "standard deviations, m, m, rad")


class EstimationTable(_Table):
    """[estimation]: online slip estimation and re-design."""

    model_config = ConfigDict(title="estimation")

    estimate_slip: bool = _key(False, "Estimate the slip online and re-design around it",
                               alias="slip")
    forgetting: Fraction = _key(0.9, "Forgetting factor of the recursive least squares (a "
                                     "memory of about Ts / (1 - this))")
    redesign_step: RedesignStep = _key(0.01, "Slip resolution of the re-designs (at least "
                                             "1e-4: an estimate from odometry resolves no "
                                             "finer)")


class FollowingTable(_Table):
    """[following]: the reference as an untimed path through the path tracker (rlmpc.ros)."""
    model_config = ConfigDict(title="following")

    untimed: bool = _key(False, "rlmpc run follows the reference's poses, from rest to rest")
    poses: Annotated[list[ErrorVector], Field(min_length=2, max_length=limits.MAX_PATH_POINTS)] \
        = _key(None, "Poses to follow instead: a point repeated turns on the spot, a heading "
               "against the travel reverses", "[[x, y, theta], ...] in m, m, rad")
    sigma_min: Fraction = _key(0.3, "Lowest speed scale, where the floor cannot deliver")
    scaling_lag: Positive = _key(None, "Along-track lag that slows down", "m", "lag")
    scaling_slip: Annotated[Slip, Field(gt=0.0)] = _key(None, "Slip that slows down", alias="slip")


class MujocoTable(_Table):
    """[mujoco]: the MuJoCo robot (its r and h come from [robot]); the bounds on
    combinations (drag rate, physics steps per sample, wheel kick) are checked by building
    it."""

    model_config = ConfigDict(title="mujoco")

    chassis_mass: Mass = _key(1.0, "Mass of the chassis", "kg")
    wheel_mass: Mass = _key(0.1, "Mass of each wheel", "kg")
    floor_friction: Friction = _key(1.0, "Sliding friction coefficient of the floor")
    ground_drag: Drag = _key(0.5, "Horizontal resistance F = -c v on the chassis", "N s/m")
    torque_limit: Torque = _key(0.3, "The wheel servos' torque limit", "N m")
    servo_gain: ServoGain = _key(0.5, "Velocity servo gain kv", "N m s/rad")
    physics_timestep: PhysicsTimestep = _key(0.002, "Physics timestep; must divide model.ts",
                                             "s", alias="timestep")
    impratio: Impratio = _key(100.0, "Stiffness of friction against contact (MuJoCo's "
                                     "impratio)")


class GridTable(_Table):
    """campaign.grid: lists of values; the campaign runs every point of their product (the
    first key varies slowest)."""

    model_config = ConfigDict(title="campaign.grid")

    slip_spread: Axis[Slip] = _axis("disturbance.slip_spread")
    pole: Axis[Slip] = _axis("laguerre.pole")
    horizon: Axis[Horizon] = _axis("laguerre.horizon")
    epsilon: Axis[Annotated[Epsilon, _unit("m or rad")]] = _axis("tube.epsilon", "m or rad")
    floor_friction: Axis[Friction] = _axis("mujoco.floor_friction")
    ground_drag: Axis[Annotated[AnyDrag, _unit("N s/m")]] = _axis("mujoco.ground_drag",
                                                                   "N s/m")
    actuator_lag: Axis[Annotated[Lag, _unit("s")]] = _axis("plant.actuator_lag", "s")
    path_seed: Axis[Seed] = _axis("reference.seed")
    max_speed: Axis[Annotated[Speed, _unit("m/s")]] = _axis("profile.max_speed", "m/s")
    envelope_margin: Axis[Margin] = _axis("envelope.margin")
    figure_eight_period: Axis[Annotated[Duration, _unit("s")]] = _axis(
        "reference.period (figure_eight)", "s")

    @model_validator(mode="wrap")
    @classmethod
    def _points(cls, data: Any, handler: ModelWrapValidatorHandler[GridTable]) -> GridTable:
        grid = handler(data)
        # The product's size from the lengths alone (in the file's order): never listed here.
        lengths = [(key, len(values)) for key, values in data.items()]
        points = math.prod(length for _, length in lengths)
        if points > limits.MAX_GRID_POINTS:
            sizes = " x ".join(f"{length} {key}" for key, length in lengths)
            raise _refuse("grid_points", f"has {sizes} = {points:,} points, more than "
                          f"{limits.MAX_GRID_POINTS:,} (rlmpc.limits)",
                          f"lists whose lengths multiply to at most {limits.MAX_GRID_POINTS:,}")
        return grid


GRID_KEYS = tuple(GridTable.model_fields)  # also the Scenario attributes they vary


class CampaignTable(_Table):
    """[campaign]: a Monte Carlo campaign over runs and a grid (rlmpc montecarlo)."""

    model_config = ConfigDict(title="campaign")

    campaign_seed: Seed = _key(0, "Seed of the campaign's runs", alias="seed")
    initial_error_low: ErrorVector = _key(None, "With initial_error_high: e(0) is drawn per "
                                          "run in this box", "[m, m, rad]")
    initial_error_high: ErrorVector = _key(None, "With initial_error_low: e(0) is drawn per "
                                           "run in this box", "[m, m, rad]")
    grid: GridTable = Field(default_factory=GridTable)


class ScenarioFile(_Table):
    """An rlmpc scenario: one robot, slip, disturbance, constraint set, controller and run.
    Every table and key is optional; one left out takes the paper's value (Sec. V)."""

    model_config = ConfigDict(title="rlmpc scenario")

    robot: RobotTable = Field(default_factory=RobotTable)
    reference: ReferenceTable = Field(default_factory=ReferenceTable)
    profile: ProfileTable = Field(default_factory=ProfileTable)
    envelope: EnvelopeTable = Field(default_factory=EnvelopeTable)
    model: ModelTable = Field(default_factory=ModelTable)
    limits: LimitsTable = Field(default_factory=LimitsTable)
    weights: WeightsTable = Field(default_factory=WeightsTable)
    disturbance: DisturbanceTable = Field(default_factory=DisturbanceTable)
    laguerre: LaguerreTable = Field(default_factory=LaguerreTable)
    tube: TubeTable = Field(default_factory=TubeTable)
    run: RunTable = Field(default_factory=RunTable)
    plant: PlantTable = Field(default_factory=PlantTable)
    estimation: EstimationTable = Field(default_factory=EstimationTable)
    following: FollowingTable = Field(default_factory=FollowingTable)
    mujoco: MujocoTable = Field(default_factory=MujocoTable)
    campaign: CampaignTable = Field(default_factory=CampaignTable)


TABLES = tuple(ScenarioFile.model_fields)  # in the order of a written file


def _tidy(node: Any) -> Any:
    """The emitted schema without what is noise to an editor: pydantic's titles of fields
    (their keys already name them), ``default: null`` (a key left out, never null) and the
    line breaks of docstrings."""
    if isinstance(node, list):
        return [_tidy(item) for item in node]
    if not isinstance(node, dict):
        return node
    out = {key: " ".join(value.split()) if key == "description" else _tidy(value)
           for key, value in node.items() if not (key == "default" and value is None)}
    if isinstance(out.get("properties"), dict):
        for prop in out["properties"].values():
            if isinstance(prop, dict) and "$ref" not in prop:
                prop.pop("title", None)
    return out


@functools.cache
def _schema() -> dict[str, Any]:
    schema = _tidy(ScenarioFile.model_json_schema(by_alias=True, mode="validation"))
    head = {"$schema": JSON_SCHEMA_DIALECT, "$id": SCHEMA_ID, "title": schema.pop("title"),
            "description": schema.pop("description")}
    definitions = schema.pop("$defs")
    return {**head, **schema, "$defs": definitions}  # the tables of the file, then their kinds


def scenario_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a scenario file, as pydantic emits it from
    :class:`ScenarioFile`, with ``$schema``, ``$id`` and ``title``.

    Every table and key with its description (meaning, unit), default (the paper's) and
    range; a fresh copy on each call.
    """
    return copy.deepcopy(_schema())
