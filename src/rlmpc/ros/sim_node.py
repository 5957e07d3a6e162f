"""The simulated robot node, ``rlmpc ros-sim``: one of rlmpc's plants on ROS 2 topics.

Every sample Ts the node advances the scenario's plant (``[run] plant``: the slipping
kinematic robot with the scenario's slip sequence, lag and slip events, or the MuJoCo
robot) by one sample at the command received last, held over the sample, and publishes
``nav_msgs/Odometry`` on ``odom`` and the same exact pose on ``ground_truth`` (the odometry
is exact: no noise). The command comes from ``wheel_speeds`` (``std_msgs/Float64MultiArray``,
rad/s) or, with ``input = "cmd_vel"``, from ``geometry_msgs/Twist`` turned into wheel speeds
without slip, ``w = (v -+ omega h / 2) / r``. Before any command the wheels are at rest.

Time: sample k is at ``t_0 + k Ts``, t_0 the wall time at start. With ``speedup`` s > 1
the samples come every Ts / s of wall time and the node publishes that time on ``/clock``
(``publish_clock``, on by default when s != 1): the other nodes then run with
``use_sim_time``. A command that did not arrive between an odometry message and the next
sample is a **dropped sample** (the previous command is held); the record counts them and
the round-trip latency from each odometry's publication to the command answering it.

The slip sequence is drawn for ``duration`` seconds from the scenario's seed, exactly as
:func:`rlmpc.studies.experiment.draw_realisation` draws it for a run, so sample k sees the
slip of step k of ``rlmpc run``; at its end the node stops publishing (the MuJoCo robot too).
The duration is at least one sample and at most :data:`~rlmpc.limits.MAX_SIM_SAMPLES` of
them (the node keeps about :data:`~rlmpc.limits.SIM_BYTES_PER_SAMPLE` bytes a sample), checked
before the node starts (:func:`check_duration`).

ROS parameters: ``input``, ``odom_topic``, ``ground_truth_topic``, ``wheel_speeds_topic``,
``cmd_vel_topic``, ``frame_id`` ("odom"), ``child_frame_id`` ("base_link"), ``speedup``
(in [MIN_SPEEDUP, MAX_SPEEDUP] = [0.01, 100]), ``publish_clock``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import limits
from .._checks import FloatArray, check_finite_scalar, show
from ..errors import ParameterError
from ..studies import build
from ..studies.experiment import AnyPlant, draw_realisation, make_plant
from ..studies.scenario import Scenario
from .messages import odometry_message, ros, time_message
from .runtime import declare_parameters, spin_until_shutdown

__all__ = ["check_duration", "check_speedup", "make_sim_node", "run_sim_node", "sim_plant"]

DEFAULT_DURATION = 3600.0  # s of slip drawn for the simulated robot


def check_duration(duration: object, ts: float) -> int:
    """The samples of a simulated robot running ``duration`` seconds at ``ts``.

    Raises:
        ParameterError: not a finite number, shorter than one sample, or more than
            MAX_SIM_SAMPLES samples (the message says the memory it would take).
    """
    if isinstance(duration, bool):
        raise ParameterError(f"duration must be a number of seconds, got {show(duration)}")
    seconds = check_finite_scalar(duration, "duration")
    if not seconds >= ts:
        raise ParameterError(f"duration must be at least one sample, {ts:g} s, got "
                             f"{show(seconds)}")
    samples = math.ceil(seconds / ts)
    if samples > limits.MAX_SIM_SAMPLES:
        most = limits.MAX_SIM_SAMPLES * ts
        need = limits.format_bytes(samples * limits.SIM_BYTES_PER_SAMPLE)
        raise ParameterError(f"duration {show(seconds)} s is {samples:.4g} samples of "
                             f"{ts:g} s (about {need}), more than "
                             f"{limits.MAX_SIM_SAMPLES:,} (rlmpc.limits.MAX_SIM_SAMPLES); "
                             f"give at most {most:.6g} s, or restart the robot for longer")
    return samples


def check_speedup(speedup: object, name: str = "speedup") -> float:
    """``speedup`` (simulated seconds per wall second) within [MIN_SPEEDUP, MAX_SPEEDUP].

    Raises:
        ParameterError: not a number in that range, naming ``name``.
    """
    low, high = limits.MIN_SPEEDUP, limits.MAX_SPEEDUP
    if isinstance(speedup, bool) or not isinstance(speedup, (int, float)):
        raise ParameterError(f"{name} must be a number in [{low:g}, {high:g}], got "
                             f"{show(speedup)}")
    value = float(speedup)
    if not (math.isfinite(value) and low <= value <= high):
        raise ParameterError(f"{name} must lie in [{low:g}, {high:g}] simulated seconds per "
                             f"wall second (rlmpc.limits.MIN_SPEEDUP, MAX_SPEEDUP), got "
                             f"{show(speedup)}")
    return value


def sim_plant(scenario: Scenario, duration: float = DEFAULT_DURATION
              ) -> tuple[AnyPlant, FloatArray]:
    """The scenario's plant for ``duration`` seconds and the robot's start pose, at rest
    at the initial error's pose against the scenario's reference."""
    if scenario.plant == "linear":
        raise ParameterError("the simulated robot needs a robot plant: [run] plant = "
                             "\"nonlinear\" or \"mujoco\", not \"linear\" (the error model)")
    if scenario.measurement_noise is not None:
        raise ParameterError("the simulated robot publishes exact odometry; remove [plant] "
                             "measurement_noise from the scenario")
    steps = check_duration(duration, float(scenario.ts))
    problem = build.problem(scenario)
    config = build.experiment_config(scenario)
    realisation = draw_realisation(config, problem, config.seed, steps)
    plant = make_plant(config, problem, realisation, config.seed)
    plant.reset(np.array(config.initial_error), rolling=False)  # type: ignore[call-arg]
    return plant, plant.pose.copy()


def make_sim_node(scenario: Scenario, duration: float = DEFAULT_DURATION,
                  name: str = "rlmpc_sim", context: Any = None) -> Any:
    """The simulated robot node (rclpy must be initialised in ``context``)."""
    return _node_class(ros())(scenario, duration, name, context)


def _arc_velocity(before: FloatArray, after: FloatArray, ts: float) -> tuple[float, float]:
    """(v, omega) of the arc from ``before`` to ``after`` in ts (signed along the heading)."""
    turn = float(after[2] - before[2])
    mid = float(before[2]) + 0.5 * turn
    along = (after[0] - before[0]) * math.cos(mid) + (after[1] - before[1]) * math.sin(mid)
    return float(along / (ts * np.sinc(turn / (2.0 * math.pi)))), turn / ts


def _node_class(r: Any) -> type:
    rclpy = r.rclpy

    class SimNode(rclpy.node.Node):  # type: ignore[misc, name-defined]
        """The simulated robot (module docstring); ``record()`` is what it did."""

        def __init__(self, scenario: Scenario, duration: float, name: str,
                     context: Any) -> None:
            super().__init__(name, context=context)
            # the parameters first: a wrong one stops the node before the plant is built
            p = declare_parameters(self, {
                "input": "wheel_speeds", "speedup": 1.0, "frame_id": "odom",
                "child_frame_id": "base_link", "odom_topic": "odom",
                "ground_truth_topic": "ground_truth", "wheel_speeds_topic": "wheel_speeds",
                "cmd_vel_topic": "cmd_vel"})
            self.input = p["input"]
            if self.input not in ("wheel_speeds", "cmd_vel"):
                raise ParameterError(f"parameter input must be \"wheel_speeds\" or "
                                     f"\"cmd_vel\", got {show(self.input)}")
            speedup = check_speedup(p["speedup"], "parameter speedup")
            self.publish_clock = bool(declare_parameters(
                self, {"publish_clock": speedup != 1.0})["publish_clock"])
            self.frame, self.child_frame = p["frame_id"], p["child_frame_id"]
            odom, truth = p["odom_topic"], p["ground_truth_topic"]
            wheels, twist = p["wheel_speeds_topic"], p["cmd_vel_topic"]
            self.samples = check_duration(duration, float(scenario.ts))
            self.plant, pose = sim_plant(scenario, duration)
            self.ts = float(scenario.ts)
            robot = build.robot(scenario)
            self._r, self._h = robot.wheel_radius, robot.track_width
            self.odometry = self.create_publisher(r.nav.Odometry, odom, 10)
            self.truth = self.create_publisher(r.nav.Odometry, truth, 10)
            self.clock = self.create_publisher(r.rosgraph.Clock, "/clock", 10)
            if self.input == "wheel_speeds":
                self.create_subscription(r.std.Float64MultiArray, wheels, self.on_wheels, 10)
            else:
                self.create_subscription(r.geometry.Twist, twist, self.on_twist, 10)
            self._clock_message = r.rosgraph.Clock
            capacity = getattr(self.plant, "capacity", None)  # the MuJoCo robot has none
            # the duration bounds the history kept (the MuJoCo robot's as well)
            self.capacity = self.samples if capacity is None else min(int(capacity),
                                                                      self.samples)
            self.origin = time.time()
            self.k = 0
            self.command = np.zeros(2)
            self._answered = True  # the command for the last odometry has arrived
            self._sent = 0.0  # monotonic time of the last odometry's publication
            self.poses: list[FloatArray] = [pose]
            self.commands: list[FloatArray] = []
            self.dropped: list[bool] = []
            self.round_trips: list[float] = []
            self.commands_received = 0
            self._speed = (0.0, 0.0)
            self.finished = False
            self.publish_sample()
            self.timer = self.create_timer(self.ts / speedup, self.tick,
                                           clock=rclpy.clock.Clock(
                                               clock_type=rclpy.clock.ClockType.STEADY_TIME))

        def on_wheels(self, message: Any) -> None:
            data = np.asarray(message.data, dtype=np.float64)
            if data.shape != (2,) or not np.isfinite(data).all():
                self.get_logger().warning(f"wheel speeds {list(message.data)} refused: "
                                          "need 2 finite numbers [w_l, w_r] in rad/s")
                return
            self._take(data)

        def on_twist(self, message: Any) -> None:
            v, omega = message.linear.x, message.angular.z
            if not (math.isfinite(v) and math.isfinite(omega)):
                self.get_logger().warning(f"cmd_vel ({v}, {omega}) refused: not finite")
                return
            half = 0.5 * omega * self._h
            self._take(np.array([(v - half) / self._r, (v + half) / self._r]))

        def _take(self, wheels: FloatArray) -> None:
            self.commands_received += 1
            if not self._answered:
                self.round_trips.append(time.monotonic() - self._sent)
                self._answered = True
            self.command = wheels

        def publish_sample(self) -> None:
            stamp = self.origin + self.k * self.ts
            if self.publish_clock:
                self.clock.publish(self._clock_message(clock=time_message(stamp)))
            pose = self.poses[-1]
            message = odometry_message(pose, *self._speed, stamp, self.frame, self.child_frame)
            self._answered = False
            self._sent = time.monotonic()
            self.odometry.publish(message)
            self.truth.publish(message)

        def tick(self) -> None:
            if self.finished:
                return
            if self.k >= self.capacity:
                self.get_logger().warning(f"the plant's slip sequence ended after {self.k} "
                                          "samples; the simulation stops")
                self.finished = True
                return
            self.dropped.append(not self._answered)
            command = self.command.copy()
            before = self.poses[-1]
            self.plant.step(self.k, command)
            after = np.asarray(self.plant.pose, dtype=np.float64).copy()
            self._speed = _arc_velocity(before, after, self.ts)
            self.commands.append(command)
            self.poses.append(after)
            self.k += 1
            self.publish_sample()

        def record(self) -> dict[str, Any]:
            return {"ts": self.ts, "origin": self.origin,
                    "poses": np.array(self.poses).tolist(),
                    "commands": np.array(self.commands).reshape(-1, 2).tolist(),
                    "dropped": self.dropped, "round_trips": self.round_trips,
                    "commands_received": self.commands_received,
                    "slip": np.asarray(getattr(self.plant, "slip_record", []),
                                       dtype=np.float64).reshape(-1, 2).tolist()}

    return SimNode


def run_sim_node(scenario: Scenario, ros_arguments: Sequence[str] = (),
                 record: Path | None = None, duration: float = DEFAULT_DURATION) -> int:
    """Spin the simulated robot until shutdown; write its record (JSON) if asked. The
    duration is checked before rclpy starts (:func:`check_duration`)."""
    check_duration(duration, float(scenario.ts))
    return spin_until_shutdown("rlmpc_sim", ros_arguments,
                               lambda: make_sim_node(scenario, duration), record,
                               lambda node: node.record())
