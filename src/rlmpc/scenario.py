"""Scenario files: one robot, slip, disturbance, constraint set, controller and run, as data.

A scenario is a TOML file (read with the standard library's ``tomllib``) or a YAML file
(``.yaml``/``.yml``, PyYAML's ``safe_load``) with the tables below. Every key is optional; a
key left out takes the paper's value (Sec. V), so the paper's scenario,
``rlmpc/scenarios/paper.toml``, spells out exactly the defaults of :class:`Scenario`.

============= =========================================================================
table         keys
============= =========================================================================
robot         wheel_radius (m), track_width h (m), nominal_slip [i_l, i_r]
reference     radius (m), angular_rate (rad/s), clockwise, center [x, y] (m), phase (rad)
model         ts (s), discretisation ("euler" = Eq. 6, "zoh")
limits        error [e_x m, e_y m, e_theta rad] (half-widths of E), wheel_speed [min, max],
              wheel_acceleration (rad/s^2, optional)
weights       q, r: diagonals [..] or full matrices [[..], ..]
disturbance   set ("box" | "slip"), box (half-widths of D), slip_spread, kind
              ("uniform" | "vertex")
laguerre      pole a, orders [N_l, N_r], horizon Np
tube          epsilon (accuracy of the minimal-RPI approximation)
run           plant ("linear" | "nonlinear" | "mujoco"), steps, seed, initial_error [m, m, rad]
plant         slip [i_l, i_r] (the robot's actual slip; default: robot.nominal_slip),
              slip_events (an array of tables start, end (s), slip), actuator_lag (s),
              measurement_noise (std [m, m, rad])
estimation    slip (estimate the slip online: true | false), forgetting, redesign_step
mujoco        chassis_mass, wheel_mass (kg), floor_friction, ground_drag (N s/m),
              torque_limit (N m), servo_gain (N m s/rad), timestep (s), impratio
campaign      seed, initial_error_low, initial_error_high (a box e(0) is drawn from)
campaign.grid lists of slip_spread, pole, horizon, epsilon, floor_friction, ground_drag,
              actuator_lag (their product is the grid)
============= =========================================================================

Validation is by a schema written out below: an unknown key, a value of the wrong type or
out of its range, and a syntax error each raise :class:`~rlmpc.errors.ScenarioError` with one
line naming the file, the dotted key, the value and the allowed range.
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .error_model import ErrorModel
from .errors import ParameterError, ScenarioError
from .experiment import ExperimentConfig
from .laguerre import LaguerreBasis
from .mujoco_robot import MujocoRobot
from .plant import PlantSpec, SlipEvent
from .problem import TrackingProblem, slip_disturbance_set
from .reference import CircleReference
from .robot import DifferentialDriveRobot
from .zonotope import Zonotope

__all__ = ["GRID_KEYS", "Scenario", "load_scenario", "paper_scenario", "to_toml"]

Vector = tuple[float, ...]
Matrix = tuple[tuple[float, ...], ...]


def _diagonal(values: Vector) -> Matrix:
    n = len(values)
    return tuple(tuple(float(values[i]) if i == j else 0.0 for j in range(n)) for i in range(n))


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
    plant: Literal["linear", "nonlinear", "mujoco"] = "linear"
    steps: int = 160
    seed: int = 0
    initial_error: Vector = (-0.10, -0.20, -0.20)  # m, m, rad
    campaign_seed: int = 0
    initial_error_low: Vector | None = None
    initial_error_high: Vector | None = None
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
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

    def problem(self) -> TrackingProblem:
        """The tracking problem: model, weights, E, wheel limits and D (box or from slip)."""
        robot = DifferentialDriveRobot(self.wheel_radius, self.track_width, *self.nominal_slip)
        reference = CircleReference(self.radius, self.angular_rate, self.clockwise,
                                    self.center[0], self.center[1], self.phase)
        model = ErrorModel(robot, reference, self.ts, self.discretisation)
        bounds = (self.wheel_speed_bounds[0], self.wheel_speed_bounds[1])
        half = np.asarray(self.disturbance_box)
        problem = TrackingProblem(model, np.array(self.q), np.array(self.r),
                                  np.array(self.error_limit), bounds, Zonotope.box(-half, half),
                                  self.wheel_acceleration)
        if self.disturbance_set == "slip":
            d = slip_disturbance_set(model, [self.slip_spread] * 2, bounds)
            problem = replace(problem, disturbance=d)
        return problem

    def basis(self) -> LaguerreBasis:
        """The Laguerre network of the Laguerre controllers."""
        return LaguerreBasis(self.pole, self.orders, self.horizon)

    def experiment_config(self) -> ExperimentConfig:
        """The settings :func:`rlmpc.run_experiment` takes, beside :meth:`problem`."""
        return ExperimentConfig(
            plant=self.plant, steps=self.steps, seed=self.seed, disturbance=self.disturbance,
            slip_spread=self.slip_spread, disturbance_set=self.disturbance_set,
            initial_error=(self.initial_error[0], self.initial_error[1], self.initial_error[2]),
            epsilon=self.epsilon, discretisation=self.discretisation, pole=self.pole,
            orders=self.orders, horizon=self.horizon, plant_spec=self.plant_spec(),
            mujoco=self.mujoco_robot(), estimate_slip=self.estimate_slip,
            forgetting=self.forgetting, redesign_step=self.redesign_step)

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
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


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
    def __init__(self, low: float | None = None, high: float | None = None,
                 low_open: bool = False, high_open: bool = False, unit: str = "") -> None:
        self.low, self.high, self.low_open, self.high_open = low, high, low_open, high_open
        if low is not None and high is not None:
            rng = f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        elif low is not None:
            rng = f"{'>' if low_open else '>='} {low:g}"
        else:
            rng = ""
        self.allowed = " ".join(part for part in ("a number", rng, f"({unit})" if unit else "")
                                if part)

    def check(self, value: Any, key: str, source: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(value, key, source)
        number = float(value)
        ok = math.isfinite(number)
        if ok and self.low is not None:
            ok = number > self.low if self.low_open else number >= self.low
        if ok and self.high is not None:
            ok = number < self.high if self.high_open else number <= self.high
        if not ok:
            raise self.fail(value, key, source, "is out of range")
        return number


class _Integer(_Type):
    def __init__(self, low: int) -> None:
        self.low = low
        self.allowed = f"an integer >= {low}"

    def check(self, value: Any, key: str, source: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(value, key, source)
        if value < self.low:
            raise self.fail(value, key, source, "is out of range")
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


class _List(_Type):
    """A list of ``size`` elements of one type (any length >= 1 if size is None)."""

    def __init__(self, element: _Type, size: int | None, what: str = "",
                 increasing: bool = False) -> None:
        self.element, self.size, self.increasing = element, size, increasing
        count = "a list of" if size is None else f"a list of {size}"
        items = element.allowed.removeprefix("a ").removeprefix("an ")
        items = items.replace("number", "numbers", 1).replace("integer", "integers", 1)
        self.allowed = f"{count} {items}{' ' + what if what else ''}"

    def check(self, value: Any, key: str, source: str) -> tuple[Any, ...]:
        if not isinstance(value, list):
            raise self.fail(value, key, source)
        if (self.size is not None and len(value) != self.size) or not value:
            raise self.fail(value, key, source, f"has {len(value)} elements")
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
        self.time = _Number(0.0, unit="s")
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


class _Weight(_Type):
    """A weight matrix given by its diagonal or in full; stored in full."""

    def __init__(self, size: int, definite: bool) -> None:
        self.size = size
        sign = "> 0" if definite else ">= 0"
        self.row = _List(_Number(), size)
        self.diagonal = _List(_Number(0.0, low_open=definite), size)
        self.allowed = (f"a diagonal of {size} numbers {sign}, or a symmetric "
                        f"{size}x{size} matrix (a list of {size} lists)")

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


_SLIP = _Number(0.0, 1.0, high_open=True)
_POSITIVE = _Number(0.0, low_open=True)
_GRID_TYPES: dict[str, _Type] = {
    "slip_spread": _SLIP, "pole": _SLIP, "horizon": _Integer(1), "epsilon": _POSITIVE,
    "floor_friction": _POSITIVE, "ground_drag": _Number(0.0), "actuator_lag": _Number(0.0),
}
GRID_KEYS = tuple(_GRID_TYPES)

# (table, key) -> (Scenario field, type). The order is the order of the written file.
_SCHEMA: dict[str, dict[str, tuple[str, _Type]]] = {
    "robot": {
        "wheel_radius": ("wheel_radius", _Number(0.0, low_open=True, unit="m")),
        "track_width": ("track_width", _Number(0.0, low_open=True, unit="m")),
        "nominal_slip": ("nominal_slip", _List(_SLIP, 2, "[left, right]")),
    },
    "reference": {
        "radius": ("radius", _Number(0.0, low_open=True, unit="m")),
        "angular_rate": ("angular_rate", _Number(0.0, low_open=True, unit="rad/s")),
        "clockwise": ("clockwise", _Boolean()),
        "center": ("center", _List(_Number(), 2, "[x, y] in m")),
        "phase": ("phase", _Number(unit="rad")),
    },
    "model": {
        "ts": ("ts", _Number(0.0, low_open=True, unit="s")),
        "discretisation": ("discretisation", _Choice("euler", "zoh")),
    },
    "limits": {
        "error": ("error_limit", _List(_Number(0.0, low_open=True), 3, "[m, m, rad]")),
        "wheel_speed": ("wheel_speed_bounds",
                        _List(_Number(), 2, "[min, max] in rad/s, min < max", increasing=True)),
        "wheel_acceleration": ("wheel_acceleration",
                               _Number(0.0, low_open=True, unit="rad/s^2")),
    },
    "weights": {
        "q": ("q", _Weight(3, definite=False)),
        "r": ("r", _Weight(2, definite=True)),
    },
    "disturbance": {
        "set": ("disturbance_set", _Choice("box", "slip")),
        "box": ("disturbance_box", _List(_Number(0.0), 3, "(half-widths of D, m, m, rad)")),
        "slip_spread": ("slip_spread", _SLIP),
        "kind": ("disturbance", _Choice("uniform", "vertex")),
    },
    "laguerre": {
        "pole": ("pole", _SLIP),
        "orders": ("orders", _List(_Integer(1), 2, "[left, right]")),
        "horizon": ("horizon", _Integer(1)),
    },
    "tube": {"epsilon": ("epsilon", _POSITIVE)},
    "run": {
        "plant": ("plant", _Choice("linear", "nonlinear", "mujoco")),
        "steps": ("steps", _Integer(1)),
        "seed": ("seed", _Integer(0)),
        "initial_error": ("initial_error", _List(_Number(), 3, "[m, m, rad]")),
    },
    "plant": {
        "slip": ("plant_slip", _List(_SLIP, 2, "[left, right]")),
        "slip_events": ("slip_events", _Events()),
        "actuator_lag": ("actuator_lag", _Number(0.0, unit="s")),
        "measurement_noise": ("measurement_noise",
                              _List(_Number(0.0), 3, "(standard deviations, m, m, rad)")),
    },
    "estimation": {
        "slip": ("estimate_slip", _Boolean()),
        "forgetting": ("forgetting", _Number(0.0, 1.0, low_open=True)),
        "redesign_step": ("redesign_step", _Number(0.0, 0.5, low_open=True)),
    },
    "mujoco": {
        "chassis_mass": ("chassis_mass", _Number(0.0, low_open=True, unit="kg")),
        "wheel_mass": ("wheel_mass", _Number(0.0, low_open=True, unit="kg")),
        "floor_friction": ("floor_friction", _Number(0.0, low_open=True)),
        "ground_drag": ("ground_drag", _Number(0.0, unit="N s/m")),
        "torque_limit": ("torque_limit", _Number(0.0, low_open=True, unit="N m")),
        "servo_gain": ("servo_gain", _Number(0.0, low_open=True, unit="N m s/rad")),
        "timestep": ("physics_timestep", _Number(0.0, low_open=True, unit="s")),
        "impratio": ("impratio", _Number(1.0)),
    },
    "campaign": {
        "seed": ("campaign_seed", _Integer(0)),
        "initial_error_low": ("initial_error_low", _List(_Number(), 3, "[m, m, rad]")),
        "initial_error_high": ("initial_error_high", _List(_Number(), 3, "[m, m, rad]")),
    },
}
_FIELDS = {f.name for f in fields(Scenario)}
assert all(name in _FIELDS for keys in _SCHEMA.values() for name, _ in keys.values())


def _unknown(key: str, value: Any, known: list[str], source: str) -> ScenarioError:
    return ScenarioError(f"{source}: unknown key {key} = {_show(value)}; allowed: "
                         f"{', '.join(known)}")


def _parse(data: Any, source: str) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: the file must hold tables (a mapping), got "
                            f"{_kind_of(data)} {_show(data)}; allowed: {', '.join(_SCHEMA)}")
    values: dict[str, Any] = {}
    for section, table in data.items():
        if section not in _SCHEMA:
            raise _unknown(str(section), table, list(_SCHEMA), source)
        if not isinstance(table, dict):
            raise ScenarioError(f"{source}: {section} = {_show(table)} has the wrong type "
                                f"({_kind_of(table)}); allowed: a table of "
                                f"{', '.join(_SCHEMA[section])}")
        keys = _SCHEMA[section]
        for key, value in table.items():
            dotted = f"{section}.{key}"
            if section == "campaign" and key == "grid":
                values["grid"] = _parse_grid(value, source)
            elif key not in keys:
                allowed = list(keys) + (["grid"] if section == "campaign" else [])
                raise _unknown(dotted, value, allowed, source)
            else:
                name, kind = keys[key]
                values[name] = kind.check(value, dotted, source)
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
        dotted = f"campaign.grid.{key}"
        if key not in _GRID_TYPES:
            raise _unknown(dotted, values, list(GRID_KEYS), source)
        kind = _List(_GRID_TYPES[key], None)
        grid.append((key, kind.check(values, dotted, source)))
    return tuple(grid)


def _check_consistent(scenario: Scenario, source: str) -> None:
    """Cross-key checks, by building what a run builds (cheap: no tube is designed here)."""
    low, high = scenario.initial_error_low, scenario.initial_error_high
    if (low is None) != (high is None):
        raise ScenarioError(f"{source}: campaign.initial_error_low and initial_error_high "
                            f"must be given together, got {_show(low)} and {_show(high)}")
    if low is not None and high is not None and any(a > b for a, b in zip(low, high)):
        raise ScenarioError(f"{source}: campaign.initial_error_low = {_show(list(low))} exceeds "
                            f"initial_error_high = {_show(list(high))}; allowed: low <= high")
    for point in scenario.grid_points():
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
        try:
            at.experiment_config()
            at.problem()
            if at.plant == "mujoco":
                at.mujoco_robot().substeps(at.ts)
        except ParameterError as e:
            where = f" at grid point {point}" if point else ""
            raise ScenarioError(f"{source}: inconsistent scenario{where}: {e}") from None


def _syntax_error(source: str, text: str, kind: str, line: int | None, column: int | None,
                  problem: str) -> ScenarioError:
    where = ""
    if line is not None:
        lines = text.splitlines()
        snippet = lines[line - 1].strip() if 0 < line <= len(lines) else ""
        where = f" at line {line}" + (f", column {column}" if column else "") + (
            f" ({snippet})" if snippet else "")
    return ScenarioError(f"{source}: malformed {kind}{where}: {problem}; allowed: valid "
                         f"{kind} with the tables {', '.join(_SCHEMA)}")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a TOML (``.toml``) or YAML (``.yaml``, ``.yml``) scenario file."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{source}: cannot read the scenario file: {e}") from None
    suffix = path.suffix.lower()
    if suffix == ".toml":
        try:
            data: Any = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            message = str(e)
            line = column = None
            if "(at line " in message:
                message, _, place = message.partition(" (at line ")
                numbers = place.rstrip(")").split(", column ")
                line, column = int(numbers[0]), int(numbers[1]) if len(numbers) > 1 else None
            raise _syntax_error(source, text, "TOML", line, column, message) from None
    elif suffix in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            problem = " ".join(str(getattr(e, "problem", None) or e).split())
            raise _syntax_error(source, text, "YAML", mark.line + 1 if mark else None,
                                mark.column + 1 if mark else None, problem) from None
        data = {} if data is None else data
    else:
        raise ScenarioError(f"{source}: unknown scenario file type {path.suffix!r}; allowed: "
                            ".toml, .yaml, .yml")
    return _parse(data, source)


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

