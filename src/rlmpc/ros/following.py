"""An untimed path followed through :class:`~rlmpc.ros.tracker.PathTracker` on a simulated
plant, and what the run reports: the closed loop a ROS 2 node closes, without a network.

:func:`follow` sends the scenario's reference as an untimed path (its poses only, as a
planner sends them) to a tracker, starts the plant **at rest** at the path's first pose
offset by ``initial_error`` (e = R(theta_r)(q_r - q), as the plants' own resets), and
steps plant and tracker sample by sample until the stop ramp has brought the robot to rest
or :data:`TIME_LIMIT` times the path's nominal duration has passed. :class:`FollowResult`
holds, per run:

- ``completed``, ``progress``, ``time_ratio``, ``contour_error_max``/``_rms``,
  ``speed_scale_min``/``_mean``: the tracker's report (:class:`~rlmpc.ros.scaling.RunReport`)
  at the last command;
- ``wheel_limit_violations``: commands with a wheel beyond the wheel-speed bounds,
  ``acceleration_violations``: commands whose wheel step from the one before (the first
  from rest) exceeds ``Ts a_max`` (None without a declared ``wheel_acceleration``), both by
  more than :data:`TOLERANCE`; ``max_wheel_step``;
- ``tube_exits``: tube-mode steps that left the tube (the robust controller re-anchored),
  ``e_violations``: tube-mode samples with the error e(k) outside E;
- ``samples``: per mode ("ramp", "tube", "stop": the stop ramp and rest after the path)
  the samples spent in it; ``final_position_error`` (m) and ``final_heading_error`` (rad)
  to the path's last pose.

``python -m rlmpc.ros.following`` prints these for the MuJoCo floors where slip is serious
(friction 0.3 with ground drag 20 and 25, friction 0.6 with drag 25) and a grippy one, on
the circle and ``examples/figure_eight.toml`` as untimed paths (``--slip`` adds the
delivered-slip trigger, ``--no-time-scaling`` follows at the nominal timing);
``--step-times`` times the tracker's step with and without time scaling
(:func:`step_times`). Measurements that print, not tests.
"""

from __future__ import annotations

import argparse
import math
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, as_vector, show
from ..errors import ParameterError
from ..model.error_model import pose_from_error, tracking_error, wrap_angle
from ..model.plant import LinearPlant, NonlinearPlant
from ..model.trajectory import Trajectory
from ..robots.mujoco_robot import MujocoPlant
from ..studies import build
from ..studies.experiment import draw_realisation, make_plant
from ..studies.scenario import Scenario, load_scenario
from .commands import TrackerCommand
from .maneuvers import ManeuverTracker, flip_pose, segment_points
from .tracker import PathPoses, PathTracker, TrackerState

__all__ = ["TIME_LIMIT", "TOLERANCE", "FollowResult", "follow", "follow_poses", "scenario_path",
           "step_times"]

TIME_LIMIT = 16.0  # a run ends at this many times the path's nominal duration
TOLERANCE = 1e-9  # rad/s: a wheel or a wheel step beyond its limit by more is a violation
_PATH_POINTS = 200  # at most this many poses of the reference make the untimed path


def scenario_path(scenario: Scenario) -> FloatArray:
    """The scenario's reference as an untimed path: (n, 3) poses [x, y, theta] at its
    samples over the run (at most :data:`_PATH_POINTS`, evenly spread, the last kept)."""
    reference = build.problem(scenario).model.reference
    steps = build.run_steps(scenario, reference)
    ts = scenario.ts
    stride = max(1, math.ceil((steps + 1) / _PATH_POINTS))
    samples = np.unique(np.append(np.arange(0, steps + 1, stride), steps))
    return np.array([reference.pose(float(k) * ts) for k in samples], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class FollowResult:
    """One run of :func:`follow` (module docstring)."""

    completed: bool
    progress: float
    time_ratio: float
    contour_error_max: float
    contour_error_rms: float
    speed_scale_min: float
    speed_scale_mean: float
    wheel_limit_violations: int
    acceleration_violations: int | None
    max_wheel_step: float
    tube_exits: int
    e_violations: int
    samples: dict[str, int] = field(default_factory=dict)
    final_position_error: float = math.nan
    final_heading_error: float = math.nan
    nominal_samples: int = 0
    # per command with a report: progress (fraction), contour error (m), speed scale
    trace: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))

    def as_dict(self) -> dict[str, object]:
        """JSON-ready fields, as ``summary.json`` writes them."""
        return {
            "completed": self.completed, "progress": self.progress,
            "time_ratio": None if math.isnan(self.time_ratio) else self.time_ratio,
            "contour_error": {"max": self.contour_error_max, "rms": self.contour_error_rms},
            "speed_scale": {"min": self.speed_scale_min, "mean": self.speed_scale_mean},
            "wheel_limit_violations": self.wheel_limit_violations,
            "acceleration_violations": self.acceleration_violations,
            "max_wheel_step": self.max_wheel_step, "tube_exits": self.tube_exits,
            "e_violations": self.e_violations, "samples": dict(self.samples),
            "final_position_error": self.final_position_error,
            "final_heading_error": self.final_heading_error,
            "nominal_samples": self.nominal_samples,
        }


def follow(scenario: Scenario, path: ArrayLike | None = None, controller: str = "robust_lmpc",
           initial_error: ArrayLike = (0.0, 0.0, 0.0), tracker: PathTracker | None = None
           ) -> FollowResult:
    """Follow ``path`` ((n, 3) poses; default :func:`scenario_path`) as an untimed path on
    the scenario's plant from rest (module docstring). On the linear plant, the error model
    of the path's nominal timing with d in D, the tube's certificate rules every trigger
    out but the lag and slip bounds, which are refused there.

    Raises:
        ParameterError: not a scenario, a path that is not (n >= 2, 3) finite poses, or an
            initial error that is not 3 finite numbers.
        PathRejected: the tracker refuses the path (it leaves the envelope, or cannot be
            timed).
    """
    if not isinstance(scenario, Scenario):
        raise ParameterError(f"scenario must be a Scenario, got {show(scenario)}")
    poses = scenario_path(scenario) if path is None else np.asarray(path, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] < 2:
        raise ParameterError(f"path must be (n >= 2, 3) poses [x, y, theta], got shape "
                             f"{poses.shape}")
    e0 = as_vector(initial_error, "initial_error", 3)
    if scenario.plant == "linear" and (scenario.scaling_slip is not None
                                       or scenario.scaling_lag is not None):
        raise ParameterError(
            "the linear plant is the error model of the path's nominal timing, and the "
            "[following] lag and slip triggers (which its certificate does not rule out) "
            "would re-time the path under it; leave them out, or set [run] plant")
    tracker = tracker or PathTracker(scenario, controller)
    prepared = tracker.prepare(PathPoses(poses), np.zeros(2))
    nominal = prepared.trajectory
    problem, config, ts = tracker.problem, tracker.config, tracker.ts
    limit = math.ceil(TIME_LIMIT * nominal.steps) + 1
    if config.plant == "linear":  # the error model of the path's own timing, d in D
        model = build.problem_on(scenario, nominal, tracker.envelope).model
        plant = LinearPlant(model, draw_realisation(config, problem, config.seed, limit))
        plant.reset(e0)
    else:
        plant = make_plant(config, replace(problem, model=replace(
            problem.model, reference=nominal)), draw_realisation(
                config, problem, config.seed, limit), config.seed)
        if isinstance(plant, (NonlinearPlant, MujocoPlant)):
            plant.reset(e0, rolling=False)
        else:  # measurement noise wraps the robot: it starts rolling
            plant.reset(e0)
    start = pose_from_error(nominal.poses[0], e0)
    if np.max(np.abs(plant.pose - start)) > 1e-9:
        raise ParameterError("the plant did not start at the path's first pose")  # invariant
    tracker.offer(prepared, plant.pose, 0.0)
    tally = _Tally(tracker, scenario)
    for k in range(limit):
        pose, reference = plant.pose, tracker.trajectory  # the one this step tracks
        command = tracker.control(pose, k * ts)
        assert command is not None  # each sample is new: every odometry is answered
        tally.count(command, pose, reference)
        plant.step(k, command.wheel_speeds)
        if command.state is TrackerState.PATH_COMPLETE and not np.any(command.wheel_speeds):
            break  # at rest after the path
    return tally.result(plant.pose, nominal.poses[-1], nominal.steps)


def follow_poses(scenario: Scenario, poses: ArrayLike | None = None,
                 controller: str = "robust_lmpc", initial_error: ArrayLike = (0.0, 0.0, 0.0),
                 time_limit: float = 120.0) -> FollowResult:
    """Follow ``poses`` (default the scenario's ``[following] poses``) with turns on the spot
    and reverse segments (:class:`~rlmpc.ros.maneuvers.ManeuverTracker`) on the scenario's
    nonlinear or MuJoCo plant, from rest at the first pose (offset by ``initial_error``)
    until the last segment is over at rest, or ``time_limit`` s. ``completed`` is that,
    ``progress`` the share of segments done, ``time_ratio`` NaN (no one nominal timing), the
    contour error the distance to the poses' polyline, the final errors to the last pose.

    Raises:
        ParameterError: no poses, a linear plant (the error model of one timed reference
            has no pose of its own to turn or reverse), or bad poses (ManeuverTracker).
    """
    if not isinstance(scenario, Scenario):
        raise ParameterError(f"scenario must be a Scenario, got {show(scenario)}")
    given = scenario.poses if poses is None else poses
    if given is None:
        raise ParameterError("poses are needed: give them, or [following] poses in the "
                             "scenario")
    if scenario.plant == "linear":
        raise ParameterError("poses that turn on the spot or reverse are followed on the "
                             "nonlinear or the MuJoCo plant, not the linear one (the error "
                             "model of one timed reference); set [run] plant")
    e0 = as_vector(initial_error, "initial_error", 3)
    tracker = PathTracker(scenario, controller)
    maneuver = ManeuverTracker(tracker, given)
    target = np.asarray(given, dtype=np.float64)
    problem, config, ts = tracker.problem, tracker.config, tracker.ts
    limit = math.ceil(time_limit / ts)
    plant = make_plant(config, problem, draw_realisation(config, problem, config.seed, limit),
                       config.seed)
    start = pose_from_error(target[0], e0)
    placed = tracking_error(start, problem.model.reference.pose(0.0))
    if isinstance(plant, (NonlinearPlant, MujocoPlant)):
        plant.reset(placed, rolling=False)
    else:
        plant.reset(placed)
    tally = _Tally(tracker, scenario, segment_points(maneuver.segments))
    for k in range(limit):
        pose, reference = plant.pose, tracker.trajectory
        flipped = maneuver.reversed
        command = maneuver.control(pose, k * ts)
        assert command is not None  # each sample is new: every odometry is answered
        tally.count(command, flip_pose(pose) if flipped else pose, reference)
        plant.step(k, command.wheel_speeds)
        if maneuver.done and not np.any(command.wheel_speeds):
            break
    done = len(maneuver.segments) if maneuver.done else max(maneuver.index, 0)
    return replace(tally.result(plant.pose, target[-1], 0), completed=maneuver.done,
                   progress=min(done / len(maneuver.segments), 1.0), time_ratio=math.nan)


class _Tally:
    """What a run counts, command by command (module docstring)."""

    def __init__(self, tracker: PathTracker, scenario: Scenario,
                 polyline: FloatArray | None = None) -> None:
        self.bounds, self.step_limit = (tracker.problem.wheel_speed_bounds,
                                        tracker.problem.wheel_step_limit)
        self.e_limit = np.asarray(scenario.error_limit, dtype=np.float64)
        self.polyline = polyline
        self.last, self.largest = np.zeros(2), 0.0
        self.counts = {"ramp": 0, "tube": 0, "stop": 0}
        self.wheel = self.steps = self.exits = self.outside = 0
        self.status: dict[str, object] = {}
        self.rows: list[tuple[float, float, float]] = []
        self.contours: list[float] = []

    def count(self, command: TrackerCommand, pose: FloatArray,
              reference: Trajectory | None) -> None:
        """One command answering odometry ``pose`` (in the controller's frame) on
        ``reference`` (the trajectory the step tracked)."""
        w = command.wheel_speeds
        low, high = self.bounds
        step = np.abs(w - self.last)
        self.largest = max(self.largest, float(np.max(step)))
        self.wheel += int(np.any(w < low - TOLERANCE) or np.any(w > high + TOLERANCE))
        if self.step_limit is not None:
            self.steps += int(np.any(step > self.step_limit + TOLERANCE))
        mode = command.mode or "stop"
        self.counts[mode] = self.counts.get(mode, 0) + 1
        if mode.endswith("tube") and command.step is not None:
            self.exits += int(bool(command.step.recovered))
            if reference is not None and command.sample is not None:
                error = tracking_error(pose, reference.poses[command.sample])
                self.outside += int(np.any(np.abs(error) > self.e_limit + 1e-12))
        if self.polyline is not None:
            contour = _distance(self.polyline, pose[:2])
            self.contours.append(contour)
            self.rows.append((math.nan, contour, 1.0 if command.report is None else float(
                command.status()["speed_scale"])))  # type: ignore[arg-type]
        elif command.report is not None:
            self.status = command.status()
            self.rows.append(tuple(float(self.status[key])  # type: ignore[arg-type,misc]
                                   for key in ("progress", "contour_error", "speed_scale")))
        self.last = w

    def result(self, pose: FloatArray, end: FloatArray, nominal: int) -> FollowResult:
        status, rows = self.status, np.array(self.rows, dtype=np.float64).reshape(-1, 3)
        if self.polyline is not None and self.contours:
            contours = np.array(self.contours)
            status = {"contour_error_max": float(contours.max()),
                      "contour_error_rms": float(np.sqrt(np.mean(contours ** 2))),
                      "speed_scale_min": float(rows[:, 2].min()),
                      "speed_scale_mean": float(rows[:, 2].mean())}

        def number(key: str, default: float) -> float:
            value = status.get(key)
            return default if value is None else float(value)  # type: ignore[arg-type]

        return FollowResult(
            completed=bool(status.get("completed", False)), progress=number("progress", 0.0),
            time_ratio=number("time_ratio", math.nan),
            contour_error_max=number("contour_error_max", math.nan),
            contour_error_rms=number("contour_error_rms", math.nan),
            speed_scale_min=number("speed_scale_min", 1.0),
            speed_scale_mean=number("speed_scale_mean", 1.0),
            wheel_limit_violations=self.wheel,
            acceleration_violations=None if self.step_limit is None else self.steps,
            max_wheel_step=self.largest, tube_exits=self.exits, e_violations=self.outside,
            samples=dict(self.counts),
            final_position_error=float(np.hypot(*(pose[:2] - end[:2]))),
            final_heading_error=abs(float(wrap_angle(pose[2] - end[2]))),
            nominal_samples=nominal, trace=rows)


def _distance(polyline: FloatArray, point: FloatArray) -> float:
    """The distance from ``point`` to the polyline through ``polyline``'s points, m."""
    if polyline.shape[0] == 1:
        return float(np.hypot(*(point - polyline[0])))
    a, b = polyline[:-1], polyline[1:]
    d = b - a
    squared = np.einsum("ij,ij->i", d, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip(np.where(squared > 0.0, np.einsum("ij,ij->i", point - a, d) / squared,
                             0.0), 0.0, 1.0)
    return float(np.min(np.hypot(*(point - (a + t[:, None] * d)).T)))


# --- the measurement ------------------------------------------------------------------------

FLOORS = ((0.3, 20.0), (0.3, 25.0), (0.6, 25.0), (1.0, 0.5))  # (friction, ground drag N s/m)
# the scenarios shipped with the package (figure_eight.toml is examples/figure_eight.toml)
_EXAMPLES = Path(__file__).resolve().parent.parent / "scenarios"


def _paths(examples: Path) -> list[tuple[str, Scenario]]:
    from ..studies.scenario import paper_scenario

    circle = replace(paper_scenario(), envelope_speed=(0.2, 0.6),
                     envelope_turn_rate=(-0.4, 0.4))
    return [("circle", circle), ("figure_eight", load_scenario(examples / "figure_eight.toml"))]


def step_times(scenario: Scenario, time_scaling: bool, repeats: int = 5) -> FloatArray:
    """Seconds per :meth:`PathTracker.control` call, one per tube-mode sample of the
    scenario's path followed from rest on its own model (the nonlinear robot at the nominal
    slip: nothing triggers), the fastest of ``repeats`` runs per sample; with the
    scenario's time-scaling law or without one."""
    model = replace(scenario, plant="nonlinear", slip_spread=0.0, plant_slip=None,
                    slip_events=(), measurement_noise=None)
    runs = []
    for _ in range(repeats):
        tracker = PathTracker(model, time_scaling="scenario" if time_scaling else None)
        prepared = tracker.prepare(PathPoses(scenario_path(model)), np.zeros(2))
        nominal = prepared.trajectory
        problem = replace(tracker.problem, model=replace(tracker.problem.model,
                                                         reference=nominal))
        plant = NonlinearPlant(problem.model, np.tile(problem.model.robot.nominal_slip,
                                                      (nominal.steps + 10, 1)))
        plant.reset(np.zeros(3), rolling=False)
        tracker.offer(prepared, plant.pose, 0.0)
        times = []
        for k in range(nominal.steps):
            began = _time.perf_counter()
            command = tracker.control(plant.pose, k * tracker.ts)
            elapsed = _time.perf_counter() - began
            assert command is not None
            if command.mode == "tube":
                times.append(elapsed)
            plant.step(k, command.wheel_speeds)
        runs.append(times)
    count = min(len(times) for times in runs)
    return np.min(np.array([times[:count] for times in runs]), axis=0)


def main(argv: Sequence[str] | None = None) -> None:
    """Print the measurement table (module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m rlmpc.ros.following", description=(
        "Follow the circle and examples/figure_eight.toml as untimed paths through "
        "PathTracker on MuJoCo floors and print what each run reports."))
    parser.add_argument("--examples", type=Path, default=_EXAMPLES,
                        help="the folder holding figure_eight.toml (default: %(default)s)")
    parser.add_argument("--chassis-mass", type=float, default=3.5,
                        help="kg: the robot's chassis (default: %(default)s, 3.7 kg in all)")
    parser.add_argument("--wheel-acceleration", type=float, default=25.0,
                        help="rad/s^2, a_max of the commands (default: %(default)s)")
    parser.add_argument("--no-time-scaling", action="store_true",
                        help="follow at the nominal timing (sigma = 1)")
    parser.add_argument("--slip", type=float, default=None,
                        help="[following] slip: a delivered slip that slows down (default: the "
                        "robot's slip interval's, rlmpc.ros.scaling.robot_slip_bound)")
    parser.add_argument("--step-times", action="store_true",
                        help="time the tracker's step with and without time scaling instead")
    args = parser.parse_args(argv)
    if args.step_times:
        for name, scenario in _paths(args.examples):
            with_, without = step_times(scenario, True), step_times(scenario, False)
            count = min(with_.size, without.size)
            print(f"{name:<13} tracker step, median of {count} tube samples: "
                  f"{1e6 * np.median(without):.0f} us without time scaling, "
                  f"{1e6 * np.median(with_):.0f} us with it "
                  f"({np.median(with_) / np.median(without):.3f}x)")
        return
    print(f"{'path':<13}{'mu':>5}{'drag':>6}{'done':>6}{'prog':>7}{'ratio':>7}"
          f"{'c_max m':>9}{'c_rms m':>9}{'s_min':>7}{'exits':>6}{'e_out':>6}{'w_lim':>6}"
          f"{'acc':>5}{'step':>7}{'s':>6}")
    for name, scenario in _paths(args.examples):
        for friction, drag in FLOORS:
            floor = replace(scenario, plant="mujoco", floor_friction=friction,
                            ground_drag=drag, chassis_mass=args.chassis_mass,
                            wheel_acceleration=args.wheel_acceleration,
                            scaling_slip=args.slip)
            began = _time.perf_counter()
            tracker = PathTracker(floor, time_scaling=None) if args.no_time_scaling else None
            r = follow(floor, tracker=tracker)
            print(f"{name:<13}{friction:>5.2f}{drag:>6.1f}{r.completed!s:>6}"
                  f"{r.progress:>7.3f}{r.time_ratio:>7.3f}{r.contour_error_max:>9.4f}"
                  f"{r.contour_error_rms:>9.4f}{r.speed_scale_min:>7.2f}{r.tube_exits:>6}"
                  f"{r.e_violations:>6}{r.wheel_limit_violations:>6}"
                  f"{r.acceleration_violations!s:>5}{r.max_wheel_step:>7.2f}"
                  f"{_time.perf_counter() - began:>6.1f}", flush=True)


if __name__ == "__main__":  # pragma: no cover - the measurement command
    main()
