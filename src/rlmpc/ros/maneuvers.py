"""Paths that turn on the spot and reverse: a planner's poses split into driving segments
and turns on the spot, each tracked in its own mode, from rest to rest.

**Segments** (:func:`split_poses`). Poses p_0..p_n = [x, y, theta]: two consecutive poses
at the same point (within :data:`SAME_POINT`) are a **turn on the spot** to the second's
heading; otherwise the motion from p_i to p_{i+1} goes along phi = atan2(dy, dx),
**forward** if cos(theta_i - phi) >= 0 and **reverse** if not. Consecutive moves of one
direction form one driving segment (its points are the positions, timed by the tracker's
profile); a change of direction is a **cusp**: the segment ends at rest there and the next
starts from rest. The path ends with a turn to the last pose's heading.

**Modes** (:class:`ManeuverTracker`), each with what it certifies:

- *forward*: the :class:`~rlmpc.ros.tracker.PathTracker`'s own modes on the segment, an
  untimed path from rest to rest: tube mode (certified on the error model with d in D) and
  ramp mode (guarded feedforward, not certified), :mod:`rlmpc.ros.rest`.
- *reverse*: the same on the **flipped robot**. A robot driving backwards with heading
  theta, speed v < 0 and wheels (w_l, w_r) is a robot driving forwards with heading
  theta + pi, speed -v and wheels (w_l', w_r') = (-w_r, -w_l): Eq. (1) gives the same v and
  omega for both (its left wheel is the right one, turning the other way). With symmetric
  nominal slip (i_l = i_r, also the flipped robot's) and symmetric wheel bounds
  (w_min = -w_max) the flipped robot has the very parameters of the robot: the same error
  model, D, E, U, envelope and tube, so the forward certificate holds for the flipped
  errors e' = (-e_x, -e_y, e_theta) word for word. The tracker gets the flipped odometry
  (x, y, theta + pi) and its command is flipped back. Asymmetric slip or bounds are refused
  (:class:`~rlmpc.errors.ParameterError`) for a path that reverses.
- *turn* (v_r = 0, where the error model loses e_y controllability): heading tracking
  with position hold, :class:`TurnLaw`: the heading follows a profile theta_r(t) from rest
  to rest (turn rate within ``turn_rate``, its change within ``turn_acceleration``), with

  .. math:: \\omega = \\dot\\theta_r + k_\\theta (\\theta_r - \\theta), \\qquad
            v = \\mathrm{clip}(k_x e_x, \\pm v_{hold}),

  e_x the hold point's offset along the heading. **No tube certificate**: on the kinematic
  robot with slip i and no saturation, e_theta(k+1) = (1 - Ts k_theta rho) e_theta(k) +
  Ts (1 - rho) omega_r with rho = (1 - i)/(1 - i_nom), a contraction for
  0 < Ts k_theta rho < 2; the lateral offset is not controllable at v = 0 and a turn about
  the axle midpoint leaves it as it was.

**At every switch** (segment to segment, mode to mode) the robot is at rest: a driving
segment ends with the tracker's end ramp and stop ramp, a turn with its profile at rest.
Every command leaves through one more guard (:func:`~rlmpc.ros.rest.guarded`): within the
wheel bounds and within Ts a_max of the command sent before, whatever the mode, so the
limits hold through every transition. The tube certificate of a driving segment holds from
its first tube sample on (the controller reset from the measured error there), as for any
path from rest.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from .. import limits as _limits
from .._checks import FloatArray, as_matrix, as_vector, show
from ..control.turn_law import TurnLaw, turn_command
from ..errors import ParameterError
from ..model.error_model import wrap_angle
from ..model.paths import waypoint_geometry
from .commands import TrackerCommand, TrackerState
from .inputs import PathPoses
from .rest import guarded, stop_command, stop_rate
from .tracker import STALE_SAMPLES, PathTracker

__all__ = [
    "HEADING_TOLERANCE",
    "SAME_POINT",
    "ManeuverTracker",
    "Segment",
    "TurnLaw",
    "flip_command",
    "flip_pose",
    "split_poses",
    "tracker_turn_law",
]

SAME_POINT = 1e-3  # m: consecutive poses closer than this are one point (a turn on the spot)
HEADING_TOLERANCE = 0.02  # rad: a driving segment starts with a turn where it is off more


@dataclass(frozen=True)
class Segment:
    """One part of a path: ``kind`` "forward", "reverse" or "turn"; ``points`` (n, 2) the
    positions of a drive, or (1, 2) the point of a turn; ``heading`` a turn's target."""

    kind: str
    points: FloatArray
    heading: float = math.nan


def split_poses(poses: ArrayLike) -> list[Segment]:
    """The segments of ``poses`` ((n >= 2, 3) [x, y, theta], m and rad; module docstring).

    Raises:
        ParameterError: not (n >= 2, 3) finite poses.
    """
    array = as_matrix(poses, "poses", (-1, 3))
    if not 2 <= array.shape[0] <= _limits.MAX_PATH_POINTS:
        raise ParameterError(f"poses must hold at least 2 poses [x, y, theta] and at most "
                             f"{_limits.MAX_PATH_POINTS:,} (rlmpc.limits.MAX_PATH_POINTS), "
                             f"got {array.shape[0]:,}")
    if np.max(np.abs(array)) > _limits.MAX_LENGTH:
        raise ParameterError(f"poses must lie within +-{_limits.MAX_LENGTH:g} m and rad "
                             f"(rlmpc.limits.MAX_LENGTH), got {show(array)}")
    segments: list[Segment] = []
    kind, points = "", []  # the drive being collected
    for a, b in itertools.pairwise(array):
        step = b[:2] - a[:2]
        if math.hypot(*step) <= SAME_POINT:
            if points:
                segments.append(Segment(kind, np.array(points)))
                kind, points = "", []
            segments.append(Segment("turn", a[None, :2].copy(), float(b[2])))
            continue
        direction = "forward" if math.cos(a[2] - math.atan2(step[1], step[0])) >= 0 \
            else "reverse"
        if direction != kind and points:
            segments.append(Segment(kind, np.array(points)))  # a cusp
            points = []
        kind = direction
        if not points:
            points.append(a[:2].copy())
        points.append(b[:2].copy())
    if points:
        segments.append(Segment(kind, np.array(points)))
    if segments[-1].kind != "turn":  # the last heading, on the spot
        segments.append(Segment("turn", array[-1:, :2].copy(), float(array[-1, 2])))
    return segments


def segment_points(segments: list[Segment], spacing: float = 0.01) -> FloatArray:
    """(m, 2) points along the segments' curves at most ``spacing`` m apart (the drives'
    splines, the turns' points): the path a contour error is measured to."""
    parts = []
    for segment in segments:
        if segment.kind == "turn":
            parts.append(segment.points)
            continue
        geometry = waypoint_geometry(segment.points)
        every = max(1, int(spacing / geometry.ds))
        parts.append(geometry.spline(np.append(geometry.u_grid[::every], geometry.u_grid[-1])))
    return np.vstack(parts)


def flip_pose(pose: FloatArray) -> FloatArray:
    """The flipped robot's pose: (x, y, theta + pi)."""
    return np.array([pose[0], pose[1], pose[2] + math.pi])


def flip_command(w: FloatArray) -> FloatArray:
    """Wheel speeds of the flipped robot as the robot's, and back: (-w_r, -w_l)."""
    return np.array([-w[1], -w[0]])


class _Turn:
    """One turn on the spot in progress: from ``heading`` to ``target`` about ``point``."""

    def __init__(self, law: TurnLaw, point: FloatArray, heading: float, target: float,
                 start: float) -> None:
        self.law, self.point, self.start = law, point, start
        self.heading = heading
        self.turn = float(wrap_angle(target - heading))

    def command(self, pose: FloatArray, time: float) -> tuple[float, float, bool]:
        """(v, omega, done) at odometry ``pose`` and ``time``
        (:func:`~rlmpc.control.turn_law.turn_command`)."""
        return turn_command(self.law, self.point, self.heading, self.turn, pose,
                            time - self.start)


def tracker_turn_law(tracker: PathTracker) -> TurnLaw:
    """The turn law of ``tracker``'s robot: the profile's turn-rate cap (0.4 rad/s without
    one) and the turn acceleration within the profile's share of the wheel acceleration."""
    robot, limits, step = tracker.robot, tracker.limits, tracker.problem.wheel_step_limit
    per_wheel = 0.5 * robot.track_width / (robot.wheel_radius * (1.0 - max(
        robot.slip_left, robot.slip_right)))  # rad/s of wheel per rad/s of turn
    wheel_rate = (limits.acceleration_share * float(np.min(step)) / tracker.ts
                  if step is not None else limits.max_acceleration / robot.wheel_radius)
    return TurnLaw(turn_rate=float(limits.max_turn_rate or 0.4),
                   turn_acceleration=wheel_rate / per_wheel)


class ManeuverTracker:
    """Follows poses that turn on the spot and reverse (module docstring) through one
    :class:`~rlmpc.ros.tracker.PathTracker` (its scenario, controller, envelope, tube and
    time scaling), one segment after the other.

    :meth:`control` answers each odometry (pose, time) with a :class:`TrackerCommand`;
    ``mode`` says which mode made it ("tube", "ramp", "reverse tube", "reverse ramp",
    "turn", "stop"), ``done`` says the last segment is over, at rest. It has no watchdog of
    its own: odometry that stops coming is the caller's to answer (the tracker's
    ``emergency_stop``, or its ``stale`` within a drive).

    Raises:
        ParameterError: poses that are not (n >= 2, 3) finite numbers within MAX_LENGTH, or
            a path that reverses on a robot with asymmetric nominal slip or wheel bounds.
        PathRejected: a drive the tracker cannot time or track (every drive is prepared
            at construction).
    """

    def __init__(self, tracker: PathTracker, poses: ArrayLike,
                 law: TurnLaw | None = None) -> None:
        if not isinstance(tracker, PathTracker):
            raise ParameterError(f"tracker must be a PathTracker, got {show(tracker)}")
        self.tracker = tracker
        self.segments = split_poses(poses)
        robot, problem = tracker.robot, tracker.problem
        low, high = problem.wheel_speed_bounds
        if any(s.kind == "reverse" for s in self.segments) and (
                robot.slip_left != robot.slip_right or low != -high):
            raise ParameterError(
                f"a path that reverses needs symmetric nominal slip and wheel bounds (the "
                f"flipped robot is then the robot), got slip [{robot.slip_left:g}, "
                f"{robot.slip_right:g}] and bounds [{low:g}, {high:g}] rad/s")
        self.law = law or tracker_turn_law(tracker)
        # every drive timed from rest to rest now (pure): a path one of them cannot follow is
        # refused here, and no controller is built while the robot moves
        self._prepared = {id(segment): tracker.prepare(PathPoses(np.column_stack(
            [segment.points, np.zeros(len(segment.points))])), np.zeros(2))
            for segment in self.segments if segment.kind != "turn"}
        self._index = -1
        self._served: float | None = None  # the newest odometry time answered
        self._restart = False  # the turn starts again at the next odometry
        self._turn: _Turn | None = None
        self._reverse = False
        self._last = np.zeros(2)
        self.done = False

    @property
    def segment(self) -> Segment | None:
        """The segment being followed (None before the first odometry and after the last)."""
        return self.segments[self._index] if 0 <= self._index < len(self.segments) else None

    @property
    def index(self) -> int:
        """The segment being followed: its index in :attr:`segments` (-1 before the first)."""
        return self._index

    @property
    def last_command(self) -> FloatArray:
        """The wheel speeds sent last, in the robot's own frame (zeros at start)."""
        return self._last.copy()

    def take_over(self, wheel_speeds: ArrayLike) -> None:
        """Start from ``wheel_speeds`` [w_l, w_r] (rad/s, the robot's frame), the command
        sent last by what was followed before: the first command keeps Ts a_max from it.

        Raises:
            ParameterError: not two finite wheel speeds.
        """
        self._last = as_vector(wheel_speeds, "wheel_speeds", 2)
        self.tracker.take_over(self._last)

    @property
    def reversed(self) -> bool:
        """Whether the tracker works on the flipped robot (a reverse segment)."""
        return self._reverse

    def _begin(self, pose: FloatArray, time: float) -> None:
        """Start the next segment at rest at ``pose``: a drive off its start heading by more
        than HEADING_TOLERANCE gets a turn to it first (inserted before it)."""
        self._index += 1
        self._turn, self._reverse = None, False
        if self._index >= len(self.segments):
            self.done = True
            return
        segment = self.segments[self._index]
        if segment.kind == "turn":  # about the path's point: the hold pulls back to it
            self._turn = _Turn(self.law, segment.points[0].copy(), float(pose[2]),
                               segment.heading, time)
            return
        start = float(waypoint_geometry(segment.points).heading[0])
        needed = start + (math.pi if segment.kind == "reverse" else 0.0)
        if abs(float(wrap_angle(needed - pose[2]))) > HEADING_TOLERANCE:
            self.segments.insert(self._index, Segment("turn", pose[None, :2].copy(),
                                                      float(wrap_angle(needed))))
            self._turn = _Turn(self.law, pose[:2].copy(), float(pose[2]), needed, time)
            return
        self._reverse = segment.kind == "reverse"
        self.tracker.offer(self._prepared[id(segment)],
                           flip_pose(pose) if self._reverse else pose, time)

    def control(self, pose: ArrayLike, time: float) -> TrackerCommand | None:
        """The command for odometry ``pose`` [x, y, theta] at ``time`` (s): the segment's,
        or, where a segment is over (at rest), zero for this sample while the next begins;
        None for a time already answered (a repeated or older message), or a sample the
        tracker has answered already."""
        q = self.tracker.check_pose(pose)
        if self._served is not None and time <= self._served:
            return None
        self._served = time
        if self._index < 0:
            self._begin(q, time)
        elif self._restart and self._turn is not None:  # after stale odometry: from here
            segment = self.segments[self._index]
            self._turn = _Turn(self.law, self._turn.point, float(q[2]), segment.heading, time)
        self._restart = False
        over, command = (True, None) if self.done else self._segment_command(q, time)
        if not over and command is None:
            return None
        if command is None:
            if not self.done:
                self._begin(q, time)  # the segment is over, at rest: the next from here
            state = TrackerState.PATH_COMPLETE if self.done else TrackerState.TRACKING
            command = TrackerCommand(np.zeros(2), 0.0, 0.0, state, mode="stop")
        return self._guard(command)

    def stale(self, now: float, odometry_time: float | None = None) -> TrackerCommand | None:
        """The watchdog at ``now`` (s), as :meth:`PathTracker.stale
        <rlmpc.ros.tracker.PathTracker.stale>`: within a drive the tracker's (flipped back
        on a reverse one); within a turn, with the newest odometry (or ``odometry_time``)
        more than STALE_SAMPLES samples old, the stop ramp from the command sent last, and
        the turn starts again from the robot's heading when odometry returns. None when
        the odometry is fresh."""
        if self._served is not None and odometry_time is not None:
            self._served = max(self._served, float(odometry_time))
        if self._turn is None or self.done:
            command = self.tracker.stale(now, odometry_time)
            if command is None:
                return None
            if self._reverse:
                command = replace(command, wheel_speeds=flip_command(command.wheel_speeds))
            return self._guard(command)
        newest = self._served
        if newest is not None and now - newest <= STALE_SAMPLES * self.tracker.ts:
            return None
        self._restart = True
        tracker = self.tracker
        rate = stop_rate(tracker.limits, tracker.problem.wheel_step_limit, tracker.ts)
        w = stop_command(self._last, rate, tracker.ts, tracker.ts)
        return self._guard(TrackerCommand(w, 0.0, 0.0, TrackerState.STALE_ODOMETRY,
                                          message="odometry is stale: stopping the turn",
                                          mode="stop"))

    def _segment_command(self, q: FloatArray, time: float
                         ) -> tuple[bool, TrackerCommand | None]:
        """(the segment is over at rest, its command; None: no command for this time)."""
        tracker, turn = self.tracker, self._turn
        if turn is not None:
            v, omega, done = turn.command(q, time)
            if done and np.max(np.abs(self._last)) <= 1e-12:
                return True, None
            w = np.zeros(2) if done else tracker.robot.wheel_speeds(v, omega)
            return False, TrackerCommand(w, 0.0, 0.0, TrackerState.TRACKING, mode="turn")
        command = tracker.control(flip_pose(q) if self._reverse else q, time)
        if command is None:
            return False, None
        if command.state is TrackerState.PATH_COMPLETE and not np.any(command.wheel_speeds):
            return True, None  # at rest after the segment's path
        if not self._reverse:
            return False, command
        mode = None if command.mode is None else f"reverse {command.mode}"
        return False, replace(command, wheel_speeds=flip_command(command.wheel_speeds),
                              speed=-command.speed, mode=mode)

    def _guard(self, command: TrackerCommand) -> TrackerCommand:
        """Every command within the wheel bounds and Ts a_max of the one sent before."""
        problem = self.tracker.problem
        w, _ = guarded(command.wheel_speeds, self._last, problem.wheel_speed_bounds,
                       problem.wheel_step_limit)
        self._last = w
        # invariant: the tracker's last command is the one sent, in its own frame (a turn
        # sets none of its own; a reverse drive's frame is the flipped robot's)
        self.tracker.take_over(flip_command(w) if self._reverse else w)
        r, h = self.tracker.robot.wheel_radius, self.tracker.robot.track_width
        return replace(command, wheel_speeds=w, speed=0.5 * r * float(w[0] + w[1]),
                       turn_rate=r * float(w[1] - w[0]) / h)


def needs_maneuver(poses: ArrayLike) -> bool:
    """Whether ``poses`` turn on the spot or reverse before their end (so a tracker alone,
    which times paths forwards, cannot follow them): :func:`split_poses` gives a reverse
    drive or a turn before the last segment."""
    segments = split_poses(poses)
    return any(s.kind == "reverse" for s in segments) or any(
        s.kind == "turn" for s in segments[:-1])
