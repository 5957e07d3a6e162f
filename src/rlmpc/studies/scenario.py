"""Scenario files: one robot, slip, disturbance, constraint set, controller and run, as data.

A scenario is a TOML file (read with the standard library's ``tomllib``) or a YAML file
(``.yaml``/``.yml``, PyYAML's safe rules) whose tables are described, key by key, by the
schema of :mod:`rlmpc.studies.schema` (``rlmpc schema`` writes it as a JSON Schema for
editors). Every key is optional; a key left out takes the paper's value (Sec. V), so the
paper's scenario, ``rlmpc/scenarios/paper.toml``, spells out exactly the defaults of
:class:`Scenario`.

:func:`load_scenario` reads a file in four steps, each refusing with one
:class:`~rlmpc.errors.ScenarioError` line that names the file and the key path (e.g.
``plant.slip_events[2].end``), the value and what is allowed:

1. :func:`~rlmpc.studies.scenario_file.read_scenario_data`: the text into plain data, the
   work bounded by the file's size (size, nesting, huge integers, YAML merges);
2. :func:`~rlmpc.studies.messages.validate_data`: the data through the schema's models
   (unknown keys, types, ranges), their errors translated;
3. the models into a :class:`Scenario` (a path file resolved against the scenario's folder);
4. :func:`~rlmpc.studies.consistency.check_consistent`: the rules that span keys, by
   building what a run builds (:mod:`rlmpc.studies.build`).

:func:`to_toml` writes a scenario back: ``load_scenario`` of it is an equal Scenario.
"""

from __future__ import annotations

import errno
import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..control.laguerre import LaguerreBasis
from ..model.plant import PlantSpec
from ..model.problem import TrackingProblem
from ..model.profile import SpeedLimits
from ..model.reference import Reference, SpeedEnvelope
from ..model.robot import DifferentialDriveRobot
from ..robots.mujoco_robot import MujocoRobot
from . import build
from .consistency import check_consistent
from .experiment import CONTROLLERS, DEFAULT_TUBE_REGION, ExperimentConfig
from .messages import ScenarioRuleError, show_value, validate_data
from .progress import wants_progress
from .scenario_file import abbreviated, read_scenario_data
from .schema import GRID_KEYS, ScenarioFile, scenario_json_schema

__all__ = ["GRID_KEYS", "Scenario", "ScenarioRuleError", "load_scenario", "paper_scenario",
           "scenario_json_schema", "to_toml"]

Vector = tuple[float, ...]
Matrix = tuple[tuple[float, ...], ...]


def _diagonal(values: Sequence[float]) -> Matrix:
    n = len(values)
    return tuple(tuple(float(values[i]) if i == j else 0.0 for j in range(n)) for i in range(n))


_PAPER_Q = _diagonal((3000.0, 400.0, 1.0))  # 100 diag(30, 4, 0.01)
_PAPER_R = _diagonal((0.25, 0.25))


@dataclass(frozen=True)
class Scenario:
    """Everything one run or one campaign needs; the defaults are the paper's (Sec. V).

    Frozen and made of tuples, so a scenario is hashable: campaigns key their per-process
    controller caches by it. Each attribute is a key of the file
    (:class:`~rlmpc.studies.schema.ScenarioFile` names which); the methods build from it
    (:mod:`rlmpc.studies.build`).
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

    # --- what it builds (rlmpc.studies.build) ---------------------------------------------

    def robot(self) -> DifferentialDriveRobot:
        return build.robot(self)

    def speed_limits(self) -> SpeedLimits:
        """What the speed profile of an untimed path respects (the ``[profile]`` table)."""
        return build.speed_limits(self)

    def reference(self, limits: SpeedLimits | None = None) -> Reference:
        """The reference of the ``[reference]`` table: the circle, or a sampled trajectory
        (untimed paths timed within ``limits``, by default :meth:`speed_limits`)."""
        return build.reference(self, limits)

    def run_steps(self, reference: Reference | None = None) -> int:
        """``steps``, or by default one lap of the circle (160 on the paper's) or the whole
        trajectory (a run on a trajectory ends where it ends)."""
        return build.run_steps(self, reference)

    def envelope(self, reference: Reference) -> SpeedEnvelope | None:
        """The ``[envelope]`` table for a trajectory: given bounds, or the reference's own
        widened by ``margin``; None for the circle (its tube is the paper's)."""
        return build.envelope(self, reference)

    def problem(self) -> TrackingProblem:
        """The tracking problem: model, weights, E, wheel limits and D (box or from slip),
        and for a trajectory its envelope."""
        return build.problem(self)

    def problem_on(self, reference: Reference,
                   envelope: SpeedEnvelope | None = None) -> TrackingProblem:
        """The scenario's problem on ``reference`` (e.g. a path received at run time), its
        tube designed over ``envelope`` (None: the reference's own), not re-timed."""
        return build.problem_on(self, reference, envelope)

    def check_sizes(self, controllers: Sequence[str] = CONTROLLERS) -> None:
        """Refuse a reference whose QP windows would take more than
        :data:`~rlmpc.limits.MAX_MATRIX_BYTES` for one of ``controllers``
        (:func:`rlmpc.studies.build.check_sizes`)."""
        build.check_sizes(self, controllers)

    def basis(self) -> LaguerreBasis:
        """The Laguerre network of the Laguerre controllers."""
        return build.basis(self)

    def experiment_config(self) -> ExperimentConfig:
        """The settings :func:`rlmpc.run_experiment` takes, beside :meth:`problem`."""
        return build.experiment_config(self)

    def plant_spec(self) -> PlantSpec:
        """How the simulated robot differs from the model (the ``[plant]`` table)."""
        return build.plant_spec(self)

    def mujoco_robot(self) -> MujocoRobot:
        """The MuJoCo robot's physical parameters (the ``[mujoco]`` table)."""
        return build.mujoco_robot(self)

    # --- the value -------------------------------------------------------------------------

    def grid_points(self) -> list[dict[str, Any]]:
        """The parameter grid as a list of {key: value}, first key varying slowest; [{}] if none."""
        names = [name for name, _ in self.grid]
        return [dict(zip(names, values))
                for values in itertools.product(*(values for _, values in self.grid))]

    def at(self, point: Mapping[str, Any]) -> Scenario:
        """This scenario at one grid point (and without the grid)."""
        return replace(self, grid=(), **dict(point))

    def as_dict(self) -> dict[str, Any]:
        """The file's nested tables as plain JSON-ready data (lists for tuples), in the
        schema's order; keys left at None are left out, and so is the default tube.region
        of the linear tube (which reads none)."""
        out: dict[str, Any] = {}
        for section, info in ScenarioFile.model_fields.items():
            table = {}
            for name, key in info.annotation.model_fields.items():  # type: ignore[union-attr]
                value = getattr(self, name, None) if name != "grid" else None
                if name == "tube_region" and self.tube_model == "linear" and \
                        value == DEFAULT_TUBE_REGION:
                    value = None  # read by the nonlinear tube only (a file refuses it)
                if value is not None:
                    table[key.alias or name] = _written(name, value)
            if table:
                out[section] = table
        if self.grid:
            out.setdefault("campaign", {})["grid"] = {
                name: _written(name, values) for name, values in self.grid}
        return out


def _written(name: str, value: Any) -> Any:
    """A Scenario attribute as the file writes it."""
    if name in ("q", "r"):
        matrix = np.array(value)
        if np.array_equal(matrix, np.diag(np.diag(matrix))):
            return np.diag(matrix).tolist()
        return [list(row) for row in value]
    if name == "tube_region":
        return {"error": list(value[:3]), "input": value[3]}
    if name == "slip_events":
        return [{"start": start, "end": end, "slip": list(slip)} for start, end, slip in value]
    if isinstance(value, tuple):
        return [_written("", entry) for entry in value]
    return value


def _frozen(value: Any) -> Any:
    """Lists of the models as the Scenario's tuples."""
    return tuple(_frozen(entry) for entry in value) if isinstance(value, list) else value


def _read(name: str, value: Any) -> Any:
    """A validated key of the file as its Scenario attribute."""
    if name in ("q", "r"):
        return _frozen(value) if isinstance(value[0], list) else _diagonal(value)
    if name == "tube_region":
        given = value.model_fields_set
        error = tuple(value.error) if "error" in given else DEFAULT_TUBE_REGION[:3]
        return (*error, value.input if "input" in given else DEFAULT_TUBE_REGION[3])
    if name == "slip_events":
        return tuple((event.start, event.end, tuple(event.slip)) for event in value)
    return _frozen(value)


def _scenario(model: ScenarioFile, data: dict[str, Any], source: str,
              base: Path | None) -> Scenario:
    """The Scenario of a validated file: its keys given, the paper's values for the rest."""
    values: dict[str, Any] = {}
    for section in model.model_fields_set:
        table = getattr(model, section)
        for name in table.model_fields_set - {"grid"}:
            values[name] = _read(name, getattr(table, name))
    if "grid" in model.campaign.model_fields_set:
        grid = model.campaign.grid
        values["grid"] = tuple((key, _frozen(getattr(grid, key)))
                               for key in data["campaign"]["grid"])  # in the file's order
    path_file = values.get("path_file")
    if path_file is not None and base is not None and not Path(path_file).is_absolute():
        try:
            values["path_file"] = str((base / path_file).resolve())  # relative to the scenario
        except (OSError, RuntimeError, ValueError) as e:  # RuntimeError: a symlink loop (3.11)
            reason = ("a symlink loop" if isinstance(e, RuntimeError)
                      or getattr(e, "errno", None) == errno.ELOOP else abbreviated(str(e), 120))
            raise ScenarioRuleError(f"{source}: reference.path = {show_value(path_file)} cannot "
                                    f"be resolved: {reason}; allowed: a regular CSV file",
                                    "path_file") from None
    return Scenario(**values, source=source)


def load_scenario(path: str | os.PathLike[str], progress: bool | None = None) -> Scenario:
    """Read and validate a TOML (``.toml``) or YAML (``.yaml``, ``.yml``) scenario file.

    Raises :class:`~rlmpc.errors.ScenarioError` (one line) for anything wrong with the path,
    the file or its content; the work is bounded by the file's size (at most
    :data:`~rlmpc.limits.MAX_FILE_BYTES`). A file of many trajectories (a grid of random
    paths) designs a tube for each while it is checked: ``progress`` shows a bar over them
    on stderr, by default (None) only when stderr is a terminal; False prints nothing.
    """
    wants_progress(progress)  # a bad argument is refused before the file is read
    data, source, file = read_scenario_data(path)
    model = validate_data(data, source)
    scenario = _scenario(model, data, source, file.parent)
    check_consistent(scenario, source, progress)
    return scenario


def paper_scenario() -> Scenario:
    """The paper's scenario, read from the file shipped with the package."""
    with resources.as_file(resources.files("rlmpc") / "scenarios" / "paper.toml") as path:
        return load_scenario(path)


def _toml_string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped, every other
    character as itself (JSON's escapes write U+10000 and above as a surrogate pair, which
    TOML refuses)."""
    escaped = "".join(
        "\\" + char if char in '"\\' else
        f"\\u{ord(char):04x}" if ord(char) < 0x20 or ord(char) == 0x7F else char
        for char in text)
    return f'"{escaped}"'


def _toml_value(value: Any) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return _toml_string(value)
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
