"""The ROS 2 controller node, ``rlmpc ros``: a :class:`~rlmpc.ros.tracker.PathTracker` on topics.

Subscribes ``nav_msgs/Odometry`` on ``odom`` and ``nav_msgs/Path`` on ``plan`` (transient
local, so a path published before the node started still arrives); publishes
``geometry_msgs/Twist`` on ``cmd_vel``, the wheel speeds ``[w_l, w_r]`` in rad/s as
``std_msgs/Float64MultiArray`` on ``wheel_speeds``, and one ``std_msgs/String`` of JSON per
command on ``status`` (:meth:`TrackerCommand.status` plus ``latency``, the seconds from
the odometry's arrival to the command's publication). The status says what the path's run
has done so far (:class:`~rlmpc.ros.scaling.RunReport`): ``completed`` (its end reached by
the robot, not by the clock), ``progress``, ``time_ratio``, ``speed_scale`` (with its min
and mean), ``contour_error`` (with its max and RMS), and the ``mode`` of the step ("tube"
or "ramp", :mod:`rlmpc.ros.rest`); null while no path is tracked.

The control step runs in the odometry callback, once per sample of the scenario's Ts
(:meth:`PathTracker.control`): odometry-in to command-out is one controller step. A
received path is prepared on a worker thread (its QP windows and tube take tens of
milliseconds) while the robot keeps following the previous one; the newest path wins. An
untimed path that turns on the spot or reverses (:func:`~rlmpc.ros.maneuvers.needs_maneuver`)
is followed segment by segment by a :class:`~rlmpc.ros.maneuvers.ManeuverTracker` (every
drive prepared on the worker thread), in modes "turn", "tube", "ramp", "reverse tube",
"reverse ramp" and "stop"; a new path during it takes over from the command sent last
(a turn's or a reverse drive's, in the robot's frame), so Ts a_max holds at that switch. A
watchdog timer (``watchdog_period``, default Ts, on the node's clock, so it follows
``/clock`` with ``use_sim_time``) sends the stop ramp's commands when odometry is older
than two samples (to rest within ``Ts a_max`` a sample, :mod:`rlmpc.ros.rest`). Odometry or a path in a frame other than ``frame_id`` is refused with a status.

Odometry stamps are checked against the node's clock before anything else
(:meth:`PathTracker.check_stamp`): a stamp that is not finite, more than
``max_future_stamp`` ahead of the clock, or behind the newest odometry is refused with a
status of state ``bad_stamp`` and a message, and changes nothing (no path ends, a pending
path is kept, the watchdog goes on); so is a pose that is not finite. With ``use_sim_time``
the clock is the ``/clock`` topic: odometry that arrives before the first ``/clock`` message
is refused that way.

ROS parameters: ``odom_topic``, ``plan_topic``, ``cmd_vel_topic``, ``wheel_speeds_topic``,
``status_topic``, ``frame_id`` (default "odom"; empty accepts any), ``watchdog_period``
(s; 0: Ts), ``max_future_stamp`` (s, default 1, at most 3600), ``controller`` (robust_lmpc,
lmpc, tube_mpc or mpc). Everything else comes from the scenario. A parameter of the wrong
type or range stops the node before it starts (:func:`~rlmpc.ros.runtime.declare_parameters`).
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError, RlmpcError
from ..limits import MAX_FUTURE_STAMP, MAX_PATH_POINTS, MAX_TIME
from ..studies.scenario import Scenario
from .maneuvers import ManeuverTracker, needs_maneuver
from .messages import odometry_pose, path_poses, ros
from .runtime import declare_parameters, spin_until_shutdown
from .tracker import (
    DEFAULT_MAX_FUTURE_STAMP,
    STALE_SAMPLES,
    PathRejected,
    PathTracker,
    PreparedPath,
    StampRefused,
    TrackerCommand,
    TrackerState,
)

__all__ = ["make_controller_node", "run_controller_node"]


def make_controller_node(scenario: Scenario, name: str = "rlmpc_controller",
                         context: Any = None, controller: str = "robust_lmpc",
                         keep_record: bool = False) -> Any:
    """The controller node for ``scenario`` (rclpy must be initialised in ``context``);
    with ``keep_record`` it keeps every status and received path in memory (``record``,
    ``paths``), for a run's record file: a node that runs for days should not."""
    return _node_class(ros())(scenario, name, context, controller, keep_record)


def _node_class(r: Any) -> type:
    rclpy, qos = r.rclpy, r.rclpy.qos

    class ControllerNode(rclpy.node.Node):  # type: ignore[misc, name-defined]
        """The controller node (module docstring); ``record`` holds one row per command."""

        def __init__(self, scenario: Scenario, name: str, context: Any,
                     controller: str, keep_record: bool) -> None:
            super().__init__(name, context=context)
            p = declare_parameters(self, {
                "odom_topic": "odom", "plan_topic": "plan", "cmd_vel_topic": "cmd_vel",
                "wheel_speeds_topic": "wheel_speeds", "status_topic": "status",
                "frame_id": "odom", "watchdog_period": 0.0,
                "max_future_stamp": DEFAULT_MAX_FUTURE_STAMP, "controller": controller})
            period = float(p["watchdog_period"])
            if not (math.isfinite(period) and 0.0 <= period <= MAX_TIME):
                raise ParameterError(f"parameter watchdog_period must lie in [0, {MAX_TIME:g}] "
                                     f"s (0: the sample time), got {period}")
            future = float(p["max_future_stamp"])
            if not (math.isfinite(future) and 0.0 < future <= MAX_FUTURE_STAMP):
                raise ParameterError(f"parameter max_future_stamp must lie in (0, "
                                     f"{MAX_FUTURE_STAMP:g}] s, got {future}; e.g. --ros-args "
                                     "-p max_future_stamp:=1.0")
            self.tracker = PathTracker(scenario, str(p["controller"]), future)
            self.keep_record = keep_record
            self.frame = str(p["frame_id"])
            self.record: list[dict[str, Any]] = []
            self.paths: list[dict[str, Any]] = []  # every path received, as received
            self.events: list[str] = []
            self._lock = threading.Lock()
            self._ready: PreparedPath | ManeuverTracker | None = None  # not yet offered
            self._maneuver: ManeuverTracker | None = None  # the poses followed, if any
            self._building = 0  # the newest path's number
            self._pose: np.ndarray | None = None
            self._time: float | None = None
            latched = qos.QoSProfile(depth=1, durability=qos.DurabilityPolicy.TRANSIENT_LOCAL,
                                     reliability=qos.ReliabilityPolicy.RELIABLE)
            self.cmd_vel = self.create_publisher(r.geometry.Twist, p["cmd_vel_topic"], 10)
            self.wheel_speeds = self.create_publisher(r.std.Float64MultiArray,
                                                      p["wheel_speeds_topic"], 10)
            self.status = self.create_publisher(r.std.String, p["status_topic"], 10)
            self.create_subscription(r.nav.Odometry, p["odom_topic"], self.on_odometry, 10)
            self.create_subscription(r.nav.Path, p["plan_topic"], self.on_path, latched)
            self.create_timer(period or self.tracker.ts, self.on_watchdog)
            self._twist, self._array, self._string = r.geometry.Twist, r.std.Float64MultiArray, \
                r.std.String
            # the first line logged sets the logger up (tens of milliseconds): done here,
            # not in a control callback
            self.get_logger().info(
                f"tracking paths on {p['plan_topic']!r} with {self.tracker.controller_name}, "
                f"Ts = {self.tracker.ts} s, envelope {self.tracker.envelope.describe()}")

        # --- callbacks (all on the executor's thread) --------------------------------

        def now(self) -> float:
            return self.get_clock().now().nanoseconds * 1e-9

        def on_odometry(self, message: Any) -> None:
            arrived = time.perf_counter()
            if self.frame and message.header.frame_id not in ("", self.frame):
                self.say(f"odometry in frame {message.header.frame_id!r} refused: the node "
                         f"tracks in {self.frame!r} (parameter frame_id)")
                return
            pose, stamp = odometry_pose(message)
            now = self.now()
            # checked before anything uses them: a refused one changes nothing
            try:
                stamp = self.tracker.check_stamp(stamp, now)
            except StampRefused as error:
                self.say(str(error), TrackerState.BAD_STAMP, stamp)
                return
            try:
                pose = self.tracker.check_pose(pose)
            except RlmpcError as error:
                self.say(f"odometry refused: {error}; nothing changed", time=stamp)
                return
            self._pose, self._time = pose, stamp
            self._offer_ready(pose, stamp)
            follower = self._maneuver or self.tracker
            if now - stamp > STALE_SAMPLES * self.tracker.ts:  # late: do not act on it
                command = follower.stale(now, stamp)
                if command is not None:
                    self.publish(command, arrived, stamp)
                return
            try:
                command = (self.tracker.control(pose, stamp, now) if self._maneuver is None
                           else self._maneuver.control(pose, stamp))
            except StampRefused as error:
                self.say(str(error), TrackerState.BAD_STAMP, stamp)
                return
            except RlmpcError as error:
                self.say(f"odometry refused: {error}")
                return
            if command is not None:
                self.publish(command, arrived, stamp)
            if self._maneuver is not None and self._maneuver.done:
                self._maneuver = None  # at rest after the last segment

        def on_path(self, message: Any) -> None:
            if self.frame and message.header.frame_id not in ("", self.frame):
                self.say(f"path refused: it is in frame {message.header.frame_id!r}, the "
                         f"odometry in {self.frame!r} (parameter frame_id)")
                return
            if len(message.poses) > MAX_PATH_POINTS:
                self.say(f"path refused: it has {len(message.poses):,} poses, more than "
                         f"{MAX_PATH_POINTS:,} (rlmpc.limits.MAX_PATH_POINTS); send it in parts")
                return
            try:
                path = path_poses(message)
            except PathRejected as error:
                self.say(str(error))
                return
            if self.keep_record:
                self.paths.append({"times": None if path.times is None
                                   else path.times.tolist(), "poses": path.poses.tolist()})
            with self._lock:
                self._building += 1
                number = self._building
            wheels = self._sent_last()
            threading.Thread(target=self._prepare, args=(path, wheels, number),
                             daemon=True, name=f"rlmpc-path-{number}").start()

        def _prepare(self, path: Any, wheels: np.ndarray, number: int) -> None:
            """On a worker thread: build the path's controller (every drive's, for an
            untimed path that turns on the spot or reverses), keep it if still newest."""
            try:
                prepared: PreparedPath | ManeuverTracker = (
                    ManeuverTracker(self.tracker, path.poses)
                    if path.times is None and needs_maneuver(path.poses)
                    else self.tracker.prepare(path, wheels))
            except (PathRejected, ParameterError) as error:
                with self._lock:
                    self.events.append(str(error))
                return
            with self._lock:
                if number == self._building:
                    self._ready = prepared

        def _offer_ready(self, pose: np.ndarray | None, stamp: float) -> None:
            with self._lock:
                prepared, self._ready = self._ready, None
                events, self.events = self.events, []
            for line in events:
                self.say(line)
            if prepared is not None:  # it takes over from the command sent last, whatever
                sent = self._sent_last()  # mode sent it (a turn sets no tracker command)
                (prepared if isinstance(prepared, ManeuverTracker) else self.tracker
                 ).take_over(sent)
            if isinstance(prepared, ManeuverTracker):  # followed from the next odometry on
                self._maneuver = prepared
                self.say(f"path with turns on the spot or reversing adopted: "
                         f"{len(prepared.segments)} segments")
            elif prepared is not None:
                self._maneuver = None
                self.say(self.tracker.offer(prepared, pose, stamp))

        def _sent_last(self) -> np.ndarray:
            """The wheel speeds sent last, in the robot's frame, by whichever follower."""
            return (self.tracker if self._maneuver is None else self._maneuver).last_command

        def on_watchdog(self) -> None:
            now = self.now()
            # a path prepared since the last odometry is adopted at the next one
            self._offer_ready(None, now)
            command = (self._maneuver or self.tracker).stale(now)
            if command is not None:
                self.publish(command, None, now)

        # --- output ------------------------------------------------------------------

        def publish(self, command: TrackerCommand, arrived: float | None,
                    stamp: float) -> None:
            twist = self._twist()
            twist.linear.x, twist.angular.z = command.speed, command.turn_rate
            self.wheel_speeds.publish(self._array(data=[float(v) for v in
                                                        command.wheel_speeds]))
            self.cmd_vel.publish(twist)
            latency = None if arrived is None else time.perf_counter() - arrived
            status = command.status()
            status.update(time=stamp, latency=latency)
            self.status.publish(self._string(data=json.dumps(status)))
            if self.keep_record:
                self.record.append(status)

        def say(self, line: str, state: TrackerState | None = None,
                time: float | None = None) -> None:
            """A status with no command (a refused path or message, an adopted path):
            ``state`` (default: the tracker's) at ``time`` (default: the newest odometry's;
            a non-finite one is written null, the JSON of the status has no NaN)."""
            self.get_logger().info(line)
            name = (self.tracker.state if state is None else state).value
            when = self._time if time is None else time
            if when is not None and not math.isfinite(when):
                when = None
            self.status.publish(self._string(data=json.dumps(
                {"state": name, "message": line, "time": when})))
            if self.keep_record:
                self.record.append({"state": name, "message": line, "time": when,
                                    "event": True})

    return ControllerNode


def run_controller_node(scenario: Scenario, ros_arguments: Sequence[str] = (),
                        record: Path | None = None, controller: str = "robust_lmpc") -> int:
    """Spin the controller node until shutdown (Ctrl-C); write its record (JSON) if asked.
    ``controller`` is the default of the node's ``controller`` parameter."""
    # While a path is prepared on its worker thread, the control callback waits at most
    # this long for the interpreter (Python's default is 5 ms).
    sys.setswitchinterval(5e-4)
    return spin_until_shutdown(
        "rlmpc_controller", ros_arguments,
        lambda: make_controller_node(scenario, controller=controller,
                                     keep_record=record is not None), record,
        lambda node: {"ts": node.tracker.ts, "origin": node.tracker.origin,
                      "steps": node.record, "paths": node.paths})
