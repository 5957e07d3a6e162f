"""The scenario as a value: one robot, slip, disturbance, constraint set, controller and run.

A :class:`Scenario` holds the keys of a scenario file (:mod:`rlmpc.studies.scenario` reads
and writes the files) as frozen data, nothing else: what it builds (its robot, reference,
problem, Laguerre basis, run settings, plant) the functions of :mod:`rlmpc.studies.build`
build from it, and the rules that span its keys are :mod:`rlmpc.studies.consistency`'s.
The defaults are the paper's (Sec. V).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from ..robots.mujoco_robot import MujocoRobot
from .experiment import DEFAULT_TUBE_REGION
from .schema import ScenarioFile

__all__ = ["Matrix", "Scenario", "Vector", "diagonal"]

Vector = tuple[float, ...]
Matrix = tuple[tuple[float, ...], ...]


def diagonal(values: Sequence[float]) -> Matrix:
    """The square matrix with ``values`` on its diagonal, as the scenario's tuples."""
    n = len(values)
    return tuple(tuple(float(values[i]) if i == j else 0.0 for j in range(n)) for i in range(n))


_PAPER_Q = diagonal((3000.0, 400.0, 1.0))  # 100 diag(30, 4, 0.01)
_PAPER_R = diagonal((0.25, 0.25))


@dataclass(frozen=True)
class Scenario:
    """Everything one run or one campaign needs; the defaults are the paper's (Sec. V).

    Frozen and made of tuples, so a scenario is hashable: campaigns key their per-process
    controller caches by it. Each attribute is a key of the file
    (:class:`~rlmpc.studies.schema.ScenarioFile` names which). It builds nothing: the
    functions of :mod:`rlmpc.studies.build` take it (``build.problem(scenario)``, ...).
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
    tube_model: Literal["linear", "nonlinear", "funnel"] = "linear"
    tube_region: Vector = DEFAULT_TUBE_REGION  # [e_x m, e_y m, e_theta rad, u rad/s]
    tube_start_box: Vector = (0.0, 0.0, 0.0)  # [e_x m, e_y m, e_theta rad], the funnel's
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
    untimed: bool = False  # rlmpc run follows the reference as an untimed path
    poses: tuple[Vector, ...] | None = None  # [[x, y, theta], ...]: followed instead
    sigma_min: float = 0.3
    scaling_lag: float | None = None  # m
    scaling_slip: float | None = None
    chassis_mass: float = MujocoRobot.chassis_mass  # kg
    wheel_mass: float = MujocoRobot.wheel_mass  # kg
    floor_friction: float = MujocoRobot.friction
    ground_drag: float = MujocoRobot.ground_drag  # N s/m
    torque_limit: float = MujocoRobot.torque_limit  # N m
    servo_gain: float = MujocoRobot.servo_gain  # N m s/rad
    physics_timestep: float = MujocoRobot.timestep  # s
    impratio: float = MujocoRobot.impratio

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
                if name == "tube_region" and self.tube_model != "nonlinear" and \
                        value == DEFAULT_TUBE_REGION:
                    value = None  # read by the nonlinear tube only (a file refuses it)
                if name == "tube_start_box" and self.tube_model != "funnel" and \
                        value == (0.0, 0.0, 0.0):
                    value = None  # read by the funnel certificate only (a file refuses it)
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
