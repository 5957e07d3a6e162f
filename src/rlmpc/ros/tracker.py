"""What the ROS 2 controller node does, without a network: paths and odometry in, commands out.

A :class:`PathTracker` is built once from a scenario: its robot, weights, limits, D, basis,
controller and the **speed envelope** its tube is designed over (the scenario's declared
``[envelope]``, else the envelope of the scenario's own reference widened by
:data:`ENVELOPE_MARGIN`). The tube is designed once, and the profile for untimed paths is
fitted to it (:func:`~rlmpc.control.envelope.profile_limits`: the wheel margin and the
acceleration share it needs). Then:

- :meth:`PathTracker.prepare` turns a received path into a controller: a timed path (poses
  with increasing stamps) becomes :func:`~rlmpc.model.paths.timed_trajectory`, an untimed
  one (every stamp zero, as a planner sends it) is timed by the scenario's ``[profile]``
  inside the envelope, from the robot's current speed (rest included) to rest: its start
  and end ramps below the envelope are ramp samples, tracked in the ramp mode, the others
  in the tube mode (:mod:`rlmpc.ros.rest`: what each certifies; below the envelope, where
  the floor cannot deliver v_low, the low-speed mode, :mod:`rlmpc.ros.low_speed`). A path
  whose tube samples
  leave the envelope, or that cannot be tracked, is refused with :class:`PathRejected`; it
  does not touch the path being tracked. Preparing is pure (tens of milliseconds: the QP
  windows and the tube), so the node runs it off the control loop.
- :meth:`PathTracker.adopt` makes a prepared path the one tracked. It is **re-anchored**: a
  timed path runs on its own clock (sample k at t_0 + k Ts); an untimed one starts at its
  sample nearest the robot within the first :data:`ANCHOR_WINDOW` seconds; where that
  sample is faster than its first by more than ``Ts a_path`` (a path timed from rest, the
  robot standing further along it) the path is re-timed from there at the robot's speed, to
  rest (:func:`~rlmpc.ros.rest.to_rest`). The controller is
  reset there from the measured error and from the command sent last, so the command guard
  keeps the new command within ``Ts a_max`` of the last one: no jump beyond the
  acceleration limit.
- :meth:`PathTracker.control` is one control step for an odometry pose at time t. The
  sample is ``k = round((t - t_0) / Ts)``. An odometry message whose time was answered
  already (a repeat, or one older than the newest) or whose sample was served gives no
  command (None); one that skips samples re-anchors the controller at k and counts them
  as dropped; at the end of the path the path is done and the commands are the **stop
  ramp** (:func:`~rlmpc.ros.rest.stop_command`: to rest within ``Ts a_max`` a sample).
- :meth:`PathTracker.stale` is the watchdog: odometry older than two samples gives the
  stop ramp's next command, on the time elapsed since the command sent last.
- :meth:`PathTracker.emergency_stop` is the only immediate zero; it drops the paths.

**Stamps.** An odometry stamp that is not a finite number within
:data:`~rlmpc.limits.MAX_STAMP`, or (given the caller's clock ``now``) more than
``max_future_stamp`` (default :data:`DEFAULT_MAX_FUTURE_STAMP`, 1 s) ahead of it, is refused
with :class:`StampRefused` and changes nothing: it ends no path, drops no pending path and
leaves the watchdog as it was. A stamp behind the newest one gives no command
(:meth:`PathTracker.check_stamp` says why, for a status). A stamp up to the tolerance ahead
is believed: the command it answers may be held that long before the watchdog can act.
Every malformed argument (text, a wrong shape, a non-finite or huge number) is a
:class:`~rlmpc.errors.ParameterError`.

Every command carries a :class:`TrackerState` and, when a controller stepped, its QP
status, plan source, saturation, re-anchoring and, for a robust controller, the tube gauge
of ``e - e_bar`` (<= 1 inside Z); with ``[estimation] slip = true``, the slip estimate.

The command is sent twice: the wheel speeds (rad/s), and the twist they give without slip,
``v = r (w_l + w_r) / 2``, ``omega = r (w_r - w_l) / h``, which a differential-drive base
controller turns back into the same wheel speeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from .. import limits as _limits
from .._checks import FloatArray, as_vector, check_finite_scalar, show
from ..control.adaptive import SlipAdaptiveController
from ..control.controller import LMPC
from ..control.envelope import centre_regulator, design_envelope_tube, profile_limits
from ..control.low_speed_rule import enters_low_speed
from ..control.robust import RobustLMPC
from ..control.step import ControlStep
from ..control.time_scaling import SpeedScale, SpeedScaleLaw
from ..errors import ParameterError, PathError, RlmpcError
from ..model.error_model import tracking_error
from ..model.paths import PathGeometry, timed_trajectory, waypoint_geometry
from ..model.reference import SpeedEnvelope
from ..model.trajectory import Trajectory
from ..studies import build
from ..studies.experiment import CONTROLLERS, build_controller
from ..studies.scenario import Scenario
from .commands import STOPPED, TrackerCommand, TrackerState
from .inputs import PathPoses, PathRejected, StampRefused, _pose, _stamp, odometry_stamp
from .low_speed import LowSpeedFollower
from .rest import guarded, stop_command, stop_rate, sub_trajectory, to_rest, tube_samples
from .scaling import (
    RunReport,
    delivered_slip,
    inside_envelope,
    measured_speed,
    rejoined,
    scenario_law,
    slowed,
)

__all__ = [
    "ANCHOR_WINDOW", "DEFAULT_MAX_FUTURE_STAMP", "ENVELOPE_MARGIN", "PathPoses", "PathRejected",
    "PathTracker", "PreparedPath", "StampRefused", "TrackerCommand", "TrackerState",
]

ANCHOR_WINDOW = 5.0  # s: an untimed path is joined at its nearest sample within this time
STALE_SAMPLES = 2  # odometry older than this many samples stops the robot
# s: an odometry stamp further ahead of the caller's clock is refused (module docstring);
# clocks kept by NTP or chrony agree to milliseconds, a simulator's /clock leads by a sample.
DEFAULT_MAX_FUTURE_STAMP = 1.0
# An envelope derived from the scenario's reference is widened by this share of its extent
# on each side: the same path sent again (its stamps rounded to the nanosecond) still fits.
ENVELOPE_MARGIN = 0.05
Controller = LMPC | RobustLMPC | SlipAdaptiveController


@dataclass(frozen=True, eq=False)
class PreparedPath:
    """A path made ready to track: its trajectory and a controller built for it; ``start``
    is the time of sample 0 for a timed path (None: untimed, anchored on adoption);
    ``tube`` = (k_0, k_1), its tube samples (:mod:`rlmpc.ros.rest`; the others are ramp
    samples, None: all are), the controller's sample j being the path's k_0 + j."""

    trajectory: Trajectory
    controller: Controller
    start: float | None
    tube: tuple[int, int] | None = None
    geometry: PathGeometry | None = None  # an untimed path's, for re-timing
    arc: FloatArray | None = None  # the arc length of each sample (untimed), m


class PathTracker:
    """The controller node's logic for one scenario (module docstring).

    Args:
        scenario: robot, weights, limits, D, basis, profile, envelope and whether slip is
            estimated.
        controller: one of ``rlmpc.studies.experiment.CONTROLLERS`` (default robust LMPC).
        max_future_stamp: s, in (0, MAX_FUTURE_STAMP]: odometry stamped further ahead of the
            ``now`` given to :meth:`control` is refused (module docstring: stamps).
        time_scaling: the law slowing untimed paths down (:mod:`rlmpc.control.time_scaling`),
            "scenario" (its ``[following]`` keys, :func:`~rlmpc.ros.scaling.scenario_law`)
            or None (off). Timed paths keep their clock.

    Raises:
        ParameterError: not a scenario, an unknown controller, or a bad max_future_stamp.
        SetComputationError: no tube fits the envelope (EmptyTightenedSetError: it does not
            fit E or U); the message names the envelope.
    """

    def __init__(self, scenario: Scenario, controller: str = "robust_lmpc",
                 max_future_stamp: float = DEFAULT_MAX_FUTURE_STAMP,
                 time_scaling: SpeedScaleLaw | None | str = "scenario") -> None:
        if not isinstance(scenario, Scenario):
            raise ParameterError(f"scenario must be a Scenario, got {show(scenario)}; load "
                                 "one with rlmpc.load_scenario(path)")
        if not isinstance(controller, str) or controller not in CONTROLLERS:
            raise ParameterError(f"controller must be one of {', '.join(CONTROLLERS)}, got "
                                 f"{show(controller)}")
        tolerance = check_finite_scalar(max_future_stamp, "max_future_stamp")
        if isinstance(max_future_stamp, bool) or not (
                0.0 < tolerance <= _limits.MAX_FUTURE_STAMP):
            raise ParameterError(f"max_future_stamp must lie in (0, "
                                 f"{_limits.MAX_FUTURE_STAMP:g}] s (rlmpc.limits."
                                 f"MAX_FUTURE_STAMP), got {show(max_future_stamp)}")
        if isinstance(time_scaling, str) and time_scaling == "scenario":
            time_scaling = scenario_law(scenario)
        if time_scaling is not None and not isinstance(time_scaling, SpeedScaleLaw):
            raise ParameterError(f"time_scaling must be a SpeedScaleLaw or None, got "
                                 f"{show(time_scaling)}")
        self.max_future_stamp, self.time_scaling = tolerance, time_scaling
        self._scale: SpeedScale | None = None  # sigma of the tracked untimed path
        self._report: RunReport | None = None
        self._low: LowSpeedFollower | None = None  # the low-speed mode's, when in it
        self._odometry: tuple[FloatArray, float] | None = None  # the last pose served
        self.scenario = scenario
        self.controller_name = controller
        problem = build.problem(scenario)
        self.problem = problem
        self.config = build.experiment_config(scenario)
        self.robot = problem.model.robot
        self.ts = problem.model.ts
        horizon = scenario.horizon
        reference = problem.model.reference
        if scenario.envelope_speed is not None and scenario.envelope_turn_rate is not None:
            (v_low, v_high), (w_low, w_high) = scenario.envelope_speed, scenario.envelope_turn_rate
            self.envelope = SpeedEnvelope((v_low, v_high), (w_low, w_high))  # declared
        else:
            self.envelope = problem.envelope or SpeedEnvelope.of(
                reference, int(getattr(reference, "steps", 1)) + horizon, ENVELOPE_MARGIN)
        # The tube is the same for every path (one envelope): the untimed paths' profile
        # leaves it the wheel margin and the acceleration room it needs.
        self.tube = design_envelope_tube(
            replace(problem, envelope=self.envelope), self.envelope,
            centre_regulator(problem, self.envelope), horizon, scenario.epsilon,
            check_feedforward=False)
        limits = build.speed_limits(scenario)
        self.limits = inside_envelope(profile_limits(limits, self.tube, self.ts) or limits,
                                      self.envelope)
        self._stop_rate = stop_rate(self.limits, problem.wheel_step_limit, self.ts)
        self._reach = self.limits.max_acceleration * self.ts * (1.0 + 1e-9)  # m/s a sample
        self._sent: float | None = None  # the time of the command sent last
        self._ramping = False  # the last command was a ramp sample's
        self._active: PreparedPath | None = None
        self._pending: PreparedPath | None = None  # a timed path that starts later
        self._origin = 0.0  # t_0 of the tracked path: sample k is at t_0 + k Ts
        self._last_command = np.zeros(2)
        self._last_odometry: float | None = None  # the newest odometry's time
        self._served: float | None = None  # the newest odometry time answered
        self._next = 0  # the tracked path's next sample to serve
        self._anchor = False  # reset the controller at the next odometry (a new path)
        self._state = TrackerState.NO_PATH
        self.paths_adopted = 0

    # --- the state a node reads ---------------------------------------------------------

    @property
    def state(self) -> TrackerState:
        return self._state

    @property
    def trajectory(self) -> Trajectory | None:
        """The path being tracked, if any."""
        return None if self._active is None else self._active.trajectory

    @property
    def controller(self) -> Controller | None:
        return None if self._active is None else self._active.controller

    @property
    def origin(self) -> float:
        """t_0 of the tracked (or last) path: its sample k is at t_0 + k Ts, in s."""
        return self._origin

    @property
    def last_command(self) -> FloatArray:
        """The wheel speeds sent last (zeros at start)."""
        return self._last_command.copy()

    def take_over(self, wheel_speeds: ArrayLike) -> None:
        """Make ``wheel_speeds`` [w_l, w_r] (rad/s, in the tracker's frame) the command sent
        last: what another mode sent (a turn on the spot, a flipped drive), so the guard of
        the next command keeps Ts a_max from it and a path is timed from its speed.

        Raises:
            ParameterError: not two finite wheel speeds.
        """
        self._last_command = as_vector(wheel_speeds, "wheel_speeds", 2)

    # --- paths ------------------------------------------------------------------------------

    def prepare(self, path: PathPoses, current_wheel_speeds: ArrayLike | None = None
                ) -> PreparedPath:
        """A controller for ``path`` (pure: the tracked path is not touched). An untimed
        path starts at the speed of ``current_wheel_speeds`` (default: the last command).

        Raises:
            PathRejected: the path cannot be timed or tracked, or leaves the envelope.
            ParameterError: not a PathPoses, or wheel speeds that are not 2 finite numbers
                within MAX_WHEEL_SPEED.
        """
        if not isinstance(path, PathPoses):
            raise ParameterError(f"path must be a PathPoses, got {show(path)}")
        if current_wheel_speeds is None:
            wheels = self._last_command
        else:
            wheels = as_vector(current_wheel_speeds, "current_wheel_speeds", 2)
            if np.max(np.abs(wheels)) > _limits.MAX_WHEEL_SPEED:
                raise ParameterError(f"current_wheel_speeds must lie within "
                                     f"+-{_limits.MAX_WHEEL_SPEED:g} rad/s (rlmpc.limits."
                                     f"MAX_WHEEL_SPEED), got {show(wheels)}")
        if path.times is not None:
            far = np.flatnonzero(np.abs(path.times) > _limits.MAX_STAMP)
            if far.size:
                j = int(far[0])
                raise PathRejected(f"path refused: pose {j} has time {show(path.times[j])} s, "
                                   f"beyond +-{_limits.MAX_STAMP:g} s (rlmpc.limits.MAX_STAMP: "
                                   "ROS time)")
        try:
            trajectory, geometry, arc = self._trajectory(path, wheels)
        except RlmpcError as error:
            raise PathRejected(f"path refused: {error}") from None
        tube = (0, trajectory.steps) if path.times is not None else tube_samples(
            trajectory, self.envelope)
        first, last = (0, 1) if tube is None else tube  # past k_1 the sub-path's preview
        v, w = trajectory.velocities(first, last - first + (  # repeats its last sample
            self.scenario.horizon if last == trajectory.steps else 0))
        if tube is None or not self.envelope.contains(v, w):
            raise PathRejected(
                f"path refused: its speeds span [{v.min():.4g}, {v.max():.4g}] m/s and its "
                f"turn rates [{w.min():.4g}, {w.max():.4g}] rad/s, outside the envelope "
                f"{self.envelope.describe()} the tube is designed for; slow the path or "
                "widen [envelope] in the scenario")
        try:
            controller = self._controller(trajectory, first, last)
        except RlmpcError as error:
            raise PathRejected(f"path refused: no controller for it: {error}") from None
        start = None if path.times is None else float(path.times[0])
        return PreparedPath(trajectory, controller, start, tube, geometry, arc)

    def _controller(self, trajectory: Trajectory, first: int, last: int) -> Controller:
        problem = build.problem_on(self.scenario, sub_trajectory(trajectory, first, last),
                                   self.envelope)
        return build_controller(self.controller_name, problem, self.config,
                                tube=self.tube)  # the envelope's, designed once

    def _trajectory(self, path: PathPoses, wheels: FloatArray
                    ) -> tuple[Trajectory, PathGeometry | None, FloatArray | None]:
        if path.times is not None:
            return timed_trajectory(path.times, path.poses, self.ts, self.limits,
                                    name="path"), None, None
        limits = self.limits
        if limits.max_turn_rate is None or limits.max_speed is None:
            raise PathError(f"an untimed path needs an envelope around moving forwards; the "
                            f"tube's envelope is {self.envelope.describe()}: declare "
                            "[envelope] speed and turn_rate in the scenario")
        geometry = waypoint_geometry(path.poses[:, :2])
        trajectory, arc = to_rest(geometry, self.ts, limits, self._speed(wheels))
        return trajectory, geometry, arc

    def _speed(self, wheels: FloatArray) -> float:
        """The robot's speed at wheel speeds ``wheels`` and the nominal slip, m/s."""
        return float(self.robot.body_velocity(wheels, self.robot.nominal_slip)[0])

    def _rejoined_path(self, prepared: PreparedPath, sample: int) -> PreparedPath:
        """``prepared`` re-timed from its sample ``sample`` at the robot's speed (the command
        sent last) to rest; ``prepared`` as it is where that cannot be (too short)."""
        assert prepared.geometry is not None and prepared.arc is not None
        try:
            trajectory, arc = to_rest(prepared.geometry, self.ts, self.limits,
                                      self._speed(self._last_command), float(prepared.arc[sample]))
            tube = tube_samples(trajectory, self.envelope)
            if tube is None:
                return prepared
            controller = self._controller(trajectory, *tube)
        except RlmpcError:
            return prepared
        return PreparedPath(trajectory, controller, None, tube, prepared.geometry, arc)

    def offer(self, prepared: PreparedPath, pose: ArrayLike | None, time: float) -> str:
        """Take a prepared path: adopted now if it is untimed or has started by ``time``
        (re-anchored at ``pose``, or at the next odometry when no pose is known yet), else
        held until its start. Returns a line for the status.

        Raises:
            ParameterError: not a PreparedPath, a pose that is not [x, y, theta] (finite,
                within MAX_LENGTH) or a time that is not finite within MAX_STAMP; nothing
                changes.
        """
        _check_prepared(prepared)
        time = _stamp(time, "time")
        if pose is not None:
            pose = _pose(pose, "pose")
        if prepared.start is not None and time < prepared.start - 0.5 * self.ts:
            self._pending = prepared
            return f"path of {prepared.trajectory.steps} samples starts at t = " \
                   f"{prepared.start:.3f} s"
        self._pending = None
        if pose is None:
            self._pending = prepared
            return "path accepted; waiting for odometry"
        return self.adopt(prepared, pose, time)

    def adopt(self, prepared: PreparedPath, pose: ArrayLike, time: float) -> str:
        """Track ``prepared`` from now (module docstring: re-anchoring); ParameterError for
        malformed arguments, as :meth:`offer`."""
        _check_prepared(prepared)
        time = _stamp(time, "time")
        position = _pose(pose, "pose")
        trajectory, ts = prepared.trajectory, self.ts
        if prepared.start is not None:
            origin = prepared.start
            sample = max(0, round((time - origin) / ts))
        else:
            window = min(trajectory.steps, max(1, math.ceil(ANCHOR_WINDOW / ts)))
            distance = np.hypot(*(trajectory.poses[:window, :2] - position[:2]).T)
            sample = int(np.argmin(distance))
            if trajectory.speeds[sample] > trajectory.speeds[0] + self._reach:
                prepared = self._rejoined_path(prepared, sample)  # at the robot's speed there
                if prepared.trajectory is not trajectory:
                    trajectory, sample = prepared.trajectory, 0
            origin = time - sample * ts
        if self._served is not None and time <= self._served:
            sample += 1  # the odometry of this time was answered on the previous path
        if sample >= trajectory.steps:
            return (f"path refused: it ended {time - origin - trajectory.steps * ts:.3f} s "
                    "ago; send a path that is not over")
        # the controller is reset at the first odometry on the new path (control)
        self._active, self._origin, self._next, self._anchor = prepared, origin, sample, True
        self._state = TrackerState.TRACKING
        self._report, self._low = RunReport(trajectory, time, sample), None
        self._scale = (SpeedScale(self.time_scaling) if self.time_scaling is not None
                       and prepared.geometry is not None else None)
        self.paths_adopted += 1
        return f"path {self.paths_adopted} adopted at sample {sample} of {trajectory.steps}"

    def _reset(self, controller: Controller, trajectory: Trajectory, pose: ArrayLike,
               sample: int, first: int) -> None:
        error = tracking_error(pose, trajectory.poses[sample])
        controller.reset(error, self._last_command, start=sample - first)

    # --- control ----------------------------------------------------------------------------

    def _zero(self, state: TrackerState, message: str = "", time: float | None = None
              ) -> TrackerCommand:
        """The stop ramp's next command at ``time`` (:func:`~rlmpc.ros.rest.stop_command`;
        zero once at rest), in ``state``."""
        elapsed = self.ts if time is None or self._sent is None else time - self._sent
        w = stop_command(self._last_command, self._stop_rate, elapsed, self.ts)
        self._state, self._last_command, self._ramping = state, w, False
        return self._command(w, state, message=message)

    def _command(self, w: FloatArray, state: TrackerState, *fields: object,
                 **named: object) -> TrackerCommand:
        r, h = self.robot.wheel_radius, self.robot.track_width
        return TrackerCommand(w, 0.5 * r * float(w[0] + w[1]), r * float(w[1] - w[0]) / h,
                              state, *fields, **named)  # type: ignore[arg-type]

    def emergency_stop(self, message: str = "emergency stop") -> TrackerCommand:
        """The immediate zero command, past the stop ramp and its acceleration limit: the
        tracked and the pending path are dropped (state EMERGENCY_STOP until a path is
        adopted). Every other stop is the ramp (:mod:`rlmpc.ros.rest`)."""
        self._active = self._pending = self._low = None
        self._state, self._last_command = TrackerState.EMERGENCY_STOP, np.zeros(2)
        return TrackerCommand(np.zeros(2), 0.0, 0.0, self._state, message=str(message))

    def check_stamp(self, time: object, now: float | None = None) -> float:
        """``time`` as an odometry stamp (s) the tracker would act on, given the clock
        ``now`` (s; None: no clock, the stamp is believed); changes nothing.

        Raises:
            StampRefused: not a finite number within MAX_STAMP, more than
                ``max_future_stamp`` ahead of ``now``, or before the newest odometry.
            ParameterError: ``now`` is not a finite time.
        """
        return self._check_stamp(time, now, behind=True)

    @staticmethod
    def check_pose(pose: object) -> FloatArray:
        """``pose`` as an odometry pose [x, y, theta] the tracker would act on (finite,
        within MAX_LENGTH m and rad), or ParameterError; changes nothing."""
        return _pose(pose, "odometry pose [x, y, theta]")

    def _check_stamp(self, time: object, now: float | None, behind: bool) -> float:
        return odometry_stamp(time, now, self.max_future_stamp,
                              self._last_odometry if behind else None)

    def control(self, pose: ArrayLike, time: float, now: float | None = None
                ) -> TrackerCommand | None:
        """The command for odometry ``pose`` [x, y, theta] at ``time`` (s), or None when
        that time or its sample was already served (module docstring). ``now`` is the
        caller's clock (s): a stamp more than ``max_future_stamp`` ahead of it is refused;
        without it the stamp is believed.

        Raises:
            StampRefused: a stamp refused (module docstring: stamps); nothing changed.
            ParameterError: a pose that is not [x, y, theta], finite within MAX_LENGTH.
        """
        q = self.check_pose(pose)
        time = self._check_stamp(time, now, behind=False)
        if self._served is not None and time <= self._served:
            return None  # a repeated or out-of-order message: its time has its command
        self._last_odometry = time if self._last_odometry is None else max(
            self._last_odometry, time)
        pending, adopted = self._pending, ""
        if pending is not None and (pending.start is None
                                    or time >= pending.start - 0.5 * self.ts):
            self._pending = None
            adopted = self.adopt(pending, q, time)
            if self._active is not pending and self._active is None:
                return self._answer(self._zero(TrackerState.NO_PATH, adopted, time), time)
        active = self._active
        if active is None:
            if pending is not None:
                return self._answer(self._zero(TrackerState.WAITING,
                                               "a timed path starts later", time), time)
            state = (self._state if self._state in STOPPED else TrackerState.NO_PATH)
            return self._answer(self._zero(state, "" if state in STOPPED
                                           else "no path yet", time), time)
        if self._low is not None:
            return self._answer(self._low_speed(q, time), time)
        controller, trajectory = active.controller, active.trajectory
        sample = round((time - self._origin) / self.ts)
        if sample < self._next:
            return None  # this sample has its command already
        if sample >= trajectory.steps:
            self._active = None
            command = self._zero(TrackerState.PATH_COMPLETE,
                                 f"path ended after {trajectory.steps} samples", time)
            return self._answer(replace(command, report=self._observe(q, time, True)), time)
        dropped = sample - self._next
        first, last = (0, trajectory.steps) if active.tube is None else active.tube
        if not first <= sample < last:  # a ramp sample: its feedforward, guarded
            w, clipped = guarded(self.robot.wheel_speeds(trajectory.speeds[sample],
                                                         trajectory.turn_rates[sample]),
                                 self._last_command, self.problem.wheel_speed_bounds,
                                 self.problem.wheel_step_limit)
            self._last_command, self._ramping, self._next = w, True, sample + 1
            self._state = TrackerState.TRACKING
            return self._answer(self._command(
                w, TrackerState.TRACKING, sample, dropped=dropped, message=adopted + (
                    " (clipped)" if clipped else ""), mode="ramp"), time)
        if (self._anchor or dropped or self._ramping
                or self._state is not TrackerState.TRACKING):
            self._reset(controller, trajectory, q, sample, first)  # re-anchor on the clock
            self._anchor = self._ramping = False
        error = tracking_error(q, trajectory.poses[sample])
        deviation = tube = None
        if controller.robust:
            deviation = error - controller.nominal  # type: ignore[union-attr]
            tube = controller.tube.z  # type: ignore[union-attr]
        step = controller.step(error)
        estimate = getattr(controller, "slip_estimate", None)
        w, sent = step.wheel_speeds, self._last_command  # sent: the command of the last sample
        self._last_command = w.copy()
        self._state = TrackerState.TRACKING
        self._next = sample + 1
        report = self._observe(q, time, False)
        if self._scale is not None and sample + 1 < last:
            self._rescale(active, sample, step, float(error[0]), q, time, sent)
        self._odometry = (q, time)
        return self._answer(self._command(
            w, TrackerState.TRACKING, sample, step, deviation, tube,
            None if estimate is None else np.array(estimate), dropped, adopted,
            mode="tube", report=report), time)

    def _low_speed(self, pose: FloatArray, time: float) -> TrackerCommand:
        """A low-speed mode step (:mod:`rlmpc.ros.low_speed`), its command guarded; the
        stop ramp once the robot has completed the path."""
        low, report = self._low, self._report
        assert low is not None and report is not None
        status = self._observe(pose, time, low.ended)
        if report.completed:
            self._active = self._low = None
            return replace(self._zero(TrackerState.PATH_COMPLETE, "path completed in the "
                                      "low-speed mode", time), report=status)
        w, clipped = guarded(self.robot.wheel_speeds(*low.twist(pose, report.distance)),
                             self._last_command, self.problem.wheel_speed_bounds,
                             self.problem.wheel_step_limit)
        self._last_command, self._state, self._odometry = w, TrackerState.TRACKING, (pose, time)
        return self._command(w, TrackerState.TRACKING, message=low.describe() + (
            " (clipped)" if clipped else ""), mode="low", report=status)

    def _observe(self, pose: FloatArray, time: float, ended: bool) -> dict[str, object] | None:
        if self._report is None:
            return None
        sigma = 1.0 if self._scale is None else self._scale.sigma
        return self._report.observe(pose, time, sigma, ended)

    def _rescale(self, active: PreparedPath, sample: int, step: ControlStep, lag: float,
                 pose: FloatArray, time: float, sent: FloatArray) -> None:
        """Time scaling after the step of ``sample`` (:mod:`rlmpc.control.time_scaling`):
        on a new sigma the rest of the path is re-timed from where the robot is
        (:func:`~rlmpc.ros.scaling.rejoined`) and tracked from the next odometry on (the
        controller reset there, as on a new path)."""
        scale = self._scale
        assert scale is not None and active.geometry is not None and self._report is not None
        measured = measured_speed(self._odometry, pose, time)
        top = float(self.limits.max_speed or active.trajectory.speed_range[1])
        slip = delivered_slip(self._odometry, pose, time, sent, self.robot.wheel_radius, self.ts)
        triggers = scale.triggers
        if not scale.update(bool(step.recovered), bool(step.saturated), lag, measured, top, slip):
            if enters_low_speed(scale.triggers > triggers, scale.sigma, scale.law.sigma_min,
                                measured, self.envelope.speed[0]):  # below the envelope
                self._low = LowSpeedFollower(active.geometry, self._report.distance, measured,
                                             self.envelope.speed[0],
                                             float(self.limits.max_turn_rate or 1.0), self.ts)
            return
        try:
            start, speed = rejoined(self._report, measured,
                                    float(active.trajectory.speeds[sample + 1]), self.ts)
            trajectory, arc = slowed(active.geometry, start, speed, self.ts, self.limits,
                                     scale.sigma)
            tube = tube_samples(trajectory, self.envelope)
            if tube is None:
                return
            controller = self._controller(trajectory, *tube)
        except RlmpcError:
            return  # the rest cannot be re-timed (too short): it keeps its timing
        self._active = PreparedPath(trajectory, controller, None, tube, active.geometry, arc)
        self._origin, self._next, self._anchor = time + self.ts, 0, True

    def _answer(self, command: TrackerCommand, time: float) -> TrackerCommand:
        self._served = self._sent = time
        return command

    def stale(self, now: float, odometry_time: float | None = None) -> TrackerCommand | None:
        """The watchdog at ``now`` (s): a zero command if the newest odometry (that of
        ``odometry_time``, if it arrived late) is more than two samples old, or there is
        none; None otherwise. The state says why: STALE_ODOMETRY while a path is tracked or
        waiting, else NO_PATH (or PATH_COMPLETE). The newest odometry stamped more than
        ``max_future_stamp`` ahead of ``now`` (believed by a :meth:`control` without a clock,
        or a clock that went back) counts as stale: the watchdog always answers.

        Raises:
            ParameterError: ``now`` is not a finite time within MAX_STAMP.
            StampRefused: ``odometry_time`` is not one, or is too far ahead of ``now``;
                nothing changed.
        """
        now = _stamp(now, "now (the clock)")
        if odometry_time is not None:
            odometry_time = self._check_stamp(odometry_time, now, behind=False)
            if self._last_odometry is None or odometry_time > self._last_odometry:
                self._last_odometry = odometry_time
        last = self._last_odometry
        if last is None:
            age = "no odometry yet"
        elif last - now > self.max_future_stamp:
            age = (f"the newest odometry is stamped {last - now:.3g} s ahead of the clock "
                   f"(more than max_future_stamp = {self.max_future_stamp:g} s)")
        elif now - last <= STALE_SAMPLES * self.ts:
            return None
        else:
            age = f"odometry is {now - last:.3f} s old"
        if self._active is None and self._pending is None:
            state = self._state if self._state in STOPPED else TrackerState.NO_PATH
            return self._sent_at(self._zero(state, f"{age}; no path to track", now), now)
        return self._sent_at(self._zero(TrackerState.STALE_ODOMETRY, f"{age} (more than "
                                        f"{STALE_SAMPLES} samples): stopping", now), now)

    def _sent_at(self, command: TrackerCommand, time: float) -> TrackerCommand:
        self._sent = time
        return command


def _check_prepared(prepared: object) -> None:
    if not isinstance(prepared, PreparedPath):
        raise ParameterError(f"prepared must be a PreparedPath (from PathTracker.prepare), got "
                             f"{show(prepared)}")
