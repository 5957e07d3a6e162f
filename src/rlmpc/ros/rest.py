"""From rest to rest: the ramp samples of a path, the ramp mode's command and the stop ramp.

**Modes of a tracked path.** The tube is designed over a speed envelope with
``v_r >= v_low > 0``: at ``v_r = 0`` the linearised error dynamics lose ``e_y``
controllability, so no tube can be certified there. A path timed from or to rest
(:func:`~rlmpc.model.profile.ramp_points`) therefore has

- **ramp samples** k < k_0 and k >= k_1 (its start and end ramps, ``v_r(k) < v_low``): the
  *ramp mode* sends the ramp's feedforward ``w_ff(k)`` through the command guard
  (:func:`guarded`): each wheel within ``[w_min, w_max]`` and within ``Ts a_max`` of the
  command sent last. It has no feedback and **no tube certificate**; the wheel and
  acceleration limits hold;
- **tube samples** k_0 <= k < k_1 (in the envelope): the *tube mode*, the scenario's
  controller on the sub-path k_0..k_1. Entering it the controller is reset from the
  measured error (``e_bar = e``, so ``e - e_bar = 0`` lies in Z) and from the command sent
  last, so on the error model with d in D its tube certificate holds from k_0 on, as for
  any run started at e(k_0), and the guard keeps the switch within ``Ts a_max``.
- where the floor cannot deliver even the envelope's v_low at the lowest speed scale, the
  rest of the path is followed in the *low-speed mode* (:mod:`rlmpc.ros.low_speed`):
  guarded, not certified.

**The stop ramp** (:func:`stop_command`). The stop at the end of a path and the watchdog's
stop on stale odometry bring the last command to rest by scaling both wheels together (the
robot slows along its arc instead of swerving), each wheel moving by at most
``a Delta t`` with ``Delta t = min(Ts, time since the command sent last)``: with a wheel
acceleration limit ``a = a_max`` (so at most ``Ts a_max`` a sample), without one the
profile's path acceleration as a wheel rate, ``a = max_acceleration / (r (1 - i))``
(:func:`stop_rate`). The emergency stop (``PathTracker.emergency_stop``) is the only
immediate zero.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .._checks import FloatArray
from ..control.command_guard import guarded, stop_command
from ..model.paths import PathGeometry, time_geometry
from ..model.profile import SpeedLimits, ramp_points
from ..model.reference import SpeedEnvelope
from ..model.trajectory import Trajectory

__all__ = ["guarded", "stop_command", "stop_rate", "sub_trajectory", "to_rest", "tube_samples"]

def stop_rate(limits: SpeedLimits, step_limit: FloatArray | None, ts: float) -> float:
    """The stop ramp's wheel deceleration, rad/s^2 (module docstring): ``a_max`` from the
    problem's per-sample step limit ``Ts a_max`` when there is one, else the profile's
    ``max_acceleration`` over the smallest rolling radius ``r (1 - max i)``."""
    if step_limit is not None:
        return float(np.min(step_limit)) / ts
    robot = limits.robot
    return limits.max_acceleration / (robot.wheel_radius * (1.0 - float(np.max(
        robot.nominal_slip))))


def to_rest(geometry: PathGeometry, ts: float, limits: SpeedLimits, speed: float,
            start: float = 0.0) -> tuple[Trajectory, FloatArray]:
    """(the path ``geometry`` from arc length ``start`` (m) timed from the robot's
    ``speed`` (m/s, within [0, max_speed]) to rest by ``limits``; the arc length of each
    sample). Raises PathError or ParameterError where the rest cannot be timed."""
    assert limits.max_speed is not None  # the tracker's limits for untimed paths
    begin = min(max(float(speed), 0.0), float(limits.max_speed))
    return time_geometry(geometry, ts, replace(limits, start_speed=begin, end_speed=0.0),
                         start, name="path")


def tube_samples(trajectory: Trajectory, envelope: SpeedEnvelope) -> tuple[int, int] | None:
    """(k_0, k_1): the trajectory's tube samples are k_0 <= k < k_1, the samples before and
    after are its start and end ramps (v_r below the envelope's v_low); None when every
    sample is a ramp sample (a path too short to reach v_low)."""
    ramp = ramp_points(trajectory.speeds, envelope.speed[0])
    inside = np.flatnonzero(~ramp)
    if not inside.size:
        return None
    return int(inside[0]), int(inside[-1]) + 1


def sub_trajectory(trajectory: Trajectory, first: int, last: int) -> Trajectory:
    """Samples first..last-1 of ``trajectory`` as a trajectory of their own (its poses are
    the same arcs: sample j of it is sample first + j)."""
    return Trajectory(ts=trajectory.ts, start=trajectory.poses[first],
                      speeds=trajectory.speeds[first:last],
                      turn_rates=trajectory.turn_rates[first:last],
                      closed=bool(trajectory.closed and first == 0
                                  and last == trajectory.steps),
                      name=trajectory.name)
