"""The per-step mode machine of a followed path: what the device runs every sample.

The host parses a path and splits it into drives and turns on the spot
(:mod:`rlmpc.ros.maneuvers`); each drive reaches the device as its **path table**, one row
per point of its arc-length grid s_i = i ds (``points`` rows, L = (points - 1) ds),

    [x_i, y_i, theta_i, kappa_i, v_i]    (m, m, rad unwrapped, 1/m, m/s),

v_i the nominal profile from rest to rest (:func:`~rlmpc.model.profile.speed_profile`:
inside the wheel band, the envelope and the path acceleration). A value at s between grid
points is linear between its neighbours (:func:`table_value`). The caller may hand the
table over in windows (rows ``first .. first + count - 1``); a step that needs a row outside
its window returns :attr:`FollowingCode.ERROR_TABLE` and changes nothing.

**Re-timing** (:func:`retime`), every step, over the controller's preview of Np samples from
the sample's progress s_0 and speed v_0 at the speed scale sigma: with the cap
``c = max(sigma v_hat, v_min)`` (:mod:`rlmpc.control.time_scaling`) and a = a_path,

.. math::

    r_j = \\min(s_j + T_s v_j + a T_s^2 / 2,\\ L), \\qquad
    v_{j+1} = \\max\\big(0, \\min(v(r_j),\\ \\max(c, \\sqrt{\\max(v_0^2 - 2 a (s_j - s_0), 0)}
              - a T_s),\\ v_j + a T_s)\\big),

    s_{j+1} = \\min(s_j + T_s (v_j + v_{j+1}) / 2,\\ L),

the speed held below the nominal profile at the farthest point the sample can reach, below
the slowed cap unless braking to it from v_0 at a (the braking curve's speed at s_j less
a Ts: exactly a Ts a sample on that curve, as the trapezoid's distance at constant
deceleration is the curve's), and raised by at most a Ts a sample; the progress advances by
the trapezoid. Within a T_s^2 / 2 of the end at a ramp speed the
reference stops at L. Sample j's reference is [v_j, kappa(s_j) v_j, w_ff(v_j, omega_j)]
with the feedforward of the nominal slip (Eq. 1 inverted). Since ``v_low <= v_min <= c``
and the nominal profile lies inside the envelope, every sample at or above v_low is inside
the envelope the tube is designed for: the tube and its certificate are the same as at
sigma = 1.

**Modes** (:class:`FollowingMode`), one per step, each command through the command guard
(:func:`~rlmpc.control.command_guard.guarded`: the wheel bounds and Ts a_max hold in every
mode and at every switch):

- *ramp* (v_0 < v_low, the start and end ramps): the guarded feedforward; no certificate.
- *tube* (v_0 >= v_low): the error e = R(theta_r)(q_r - q) at s_0 and the preview (rows
  after the first ramp row repeat the last tube row) go to the controller, reset from e and
  the command sent last where the mode starts or the reference was re-timed (e - e_bar = 0
  in Z); its command is guarded again and the speed scale updated from the step's own flags
  (:class:`~rlmpc.control.time_scaling.SpeedScale`: re-anchored, saturated, the lag e_x
  and, with a slip bound, the delivered slip ``1 - v_m / (r (w_l + w_r) / 2)`` of the
  command sent over the last sample, v_m the odometry's distance over Ts). When sigma
  changes the rest is re-timed from where the robot is, ``s = s_0 - e_x + Ts v_m`` at
  ``min(v_m, v_1)``, and the controller reset at the next step.
- *reverse*: a drive followed backwards is the flipped robot's drive forwards: pose
  (x, y, theta + pi) in, wheels (-w_r, -w_l) out (:mod:`rlmpc.ros.maneuvers`).
- *turn*: the turn law (:func:`~rlmpc.control.turn_law.turn_command`) on the sample clock
  t = k Ts; over once past its profile and at rest.
- *stop*: at the end of a drive (at L at rest) or on request (stale odometry): the stop
  ramp (:func:`~rlmpc.control.command_guard.stop_command`), then *done*.
- *low speed*: entered at a tube step whose trigger finds sigma at its floor and the
  measured speed below v_low (:func:`~rlmpc.control.low_speed_rule.enters_low_speed`, the
  host's rule), from the robot's progress ``s_0 - e_x`` at
  ``v_ls = clip(rho v_m, v_floor, v_low)``; each step the point-ahead law
  (:func:`~rlmpc.control.point_ahead.point_ahead_twist`) steers onto the reference at s_r,
  its feedforward guarded, and ``s_r <- max(s_r, min(s_r + Ts v_ls, s_r - e_x + ahead,
  L))`` (the robot's progress ``s_r - e_x``, e_x the along-track error at s_r); at L, once
  ``e_x <= low_done``, the stop ramp. Nothing robust is certified in it: the guard's limits.
- *emergency*: zero at once, until the next segment begins.

The C machine (``following.c``) is this module operation for operation; the tests hold
the two to 1e-12 in every mode.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._checks import FloatArray
from ..model.error_model import tracking_error
from .command_guard import guarded, stop_command
from .following_design import FollowingDesign
from .low_speed_rule import enters_low_speed, low_speed_reference
from .path_table import KAPPA, SPEED, THETA, PathTable, X, Y, table_value
from .point_ahead import point_ahead_twist
from .time_scaling import SpeedScale, rejoin_point, slip_delivered
from .turn_law import turn_command

__all__ = ["FollowingCode", "FollowingMachine", "FollowingMode", "FollowingPlan",
           "FollowingRequest", "FollowingResult", "feedforward", "retime"]

AT_REST = 1e-12  # rad/s: a command this small is at rest


class FollowingMode(enum.IntEnum):
    """What one step did (C ``enum rlmpc_following_mode``)."""

    IDLE = 0  # no segment yet
    RAMP = 1
    TUBE = 2
    TURN = 3
    STOP = 4
    EMERGENCY = 5
    DONE = 6  # the segment is over, at rest
    LOW_SPEED = 7  # below the envelope: the point-ahead law to the drive's end


class FollowingRequest(enum.IntEnum):
    """What the caller asks of a step (C ``enum rlmpc_following_request``)."""

    RUN = 0
    STOP = 1  # the stop ramp (stale odometry, an abort)
    EMERGENCY = 2  # zero now


class FollowingCode(enum.IntEnum):
    """Return codes of the machine's entry points (C ``enum rlmpc_following_code``)."""

    OK = 0
    ERROR_ARGUMENT = -1  # a NULL pointer, a count out of range or a value not finite
    ERROR_TABLE = -2  # the table window does not hold the rows the step needs
    ERROR_STATE = -3  # finish without a tube plan, or a step before begin


def feedforward(d: FollowingDesign, v: float, omega: float) -> tuple[float, float]:
    """[w_l, w_r] (rad/s) giving (v, omega) under the nominal slip (Eq. 1 inverted)."""
    half = 0.5 * omega * d.track_width
    return ((v - half) / (d.wheel_radius * (1.0 - d.slip_left)),
            (v + half) / (d.wheel_radius * (1.0 - d.slip_right)))


def retime(d: FollowingDesign, table: PathTable, s0: float, v0: float, sigma: float,
           count: int) -> tuple[FloatArray, FloatArray] | None:
    """(count x 4 reference rows [v_r, omega_r, w_ff_l, w_ff_r], their progress s_j) from
    (s_0, v_0) at scale sigma (module docstring); None: the table window is too short."""
    ts, a, end = d.ts, d.acceleration, table.length
    cap = max(sigma * d.top_speed, d.min_speed)
    rows, progress = np.empty((count, 4)), np.empty(count)
    s, v = s0, v0
    for j in range(count):
        kappa = table_value(table, s, KAPPA)
        if kappa is None:
            return None
        omega = kappa * v
        rows[j] = (v, omega, *feedforward(d, v, omega))
        progress[j] = s
        reach = min(s + ts * v + 0.5 * a * ts * ts, end)
        nominal = table_value(table, reach, SPEED)
        if nominal is None:
            return None
        brake = math.sqrt(max(v0 * v0 - 2.0 * a * (s - s0), 0.0)) - a * ts
        after = max(0.0, min(nominal, max(cap, brake), v + a * ts))
        if after < d.low_speed and end - s <= 0.5 * a * ts * ts:
            s, v = end, 0.0  # the end ramp reaches L within a sample: at rest there
        else:
            s, v = min(s + 0.5 * ts * (v + after), end), after
    return rows, progress


@dataclass(frozen=True)
class FollowingPlan:
    """What :meth:`FollowingMachine.prepare` asks of the controller in the tube mode: step
    from ``error`` with ``preview`` (Np x 4), reset first from ``error`` and ``previous``
    (the command sent last, in the drive's frame) where ``reset``."""

    error: FloatArray
    preview: FloatArray
    reset: bool
    previous: FloatArray


@dataclass(frozen=True)
class FollowingResult:
    """One step's outcome: the command [w_l, w_r] (rad/s, guarded), the mode, whether the
    machine's guard clipped it, sigma after the step and whether it changed, the sample's
    progress s_0 (m) and reference speed v_0 (m/s)."""

    wheel_speeds: FloatArray
    mode: FollowingMode
    clipped: bool
    sigma: float
    sigma_changed: bool
    progress: float
    speed: float


ControllerStep = Callable[[FollowingPlan], tuple[FloatArray, bool, bool]]


class FollowingMachine:
    """The mode machine (module docstring) over one :class:`FollowingDesign`: a segment is
    begun (:meth:`begin_drive`, :meth:`begin_turn`) and stepped (:meth:`prepare`, then in the
    tube mode :meth:`finish` with the controller's command; :meth:`step` does both)."""

    def __init__(self, design: FollowingDesign, horizon: int) -> None:
        self.design, self.horizon = design, int(horizon)
        self.mode = FollowingMode.IDLE
        self.reverse = False
        self.progress = self.speed = 0.0
        self.scale = SpeedScale(design.speed_law())
        self.last = np.zeros(2)  # the command sent last, robot frame
        self._pose: FloatArray | None = None  # the last step's odometry
        self._reset = True
        self._turn = (np.zeros(2), 0.0, 0.0)  # point, start heading, angle to turn
        self._turn_samples = 0
        # a tube step between prepare and finish: (s_1, v_1, e, v_m, L)
        self._pending: tuple[float, float, FloatArray, float, float] | None = None

    def begin_drive(self, reverse: bool) -> None:
        """Start a drive from its table's start at rest (sigma back to 1)."""
        self.mode, self.reverse = FollowingMode.RAMP, bool(reverse)
        self.progress = self.speed = 0.0
        self.scale = SpeedScale(self.design.speed_law())
        self._reset, self._pending = True, None

    def begin_turn(self, point: FloatArray, heading: float, target: float) -> None:
        """Start a turn on the spot about ``point`` from ``heading`` by ``target`` -
        ``heading`` wrapped (the shorter way)."""
        turn = float((target - heading + math.pi) % (2.0 * math.pi) - math.pi)
        self.mode, self.reverse, self._pending = FollowingMode.TURN, False, None
        self._turn = (np.array(point, dtype=np.float64), float(heading), turn)
        self._turn_samples = 0

    def _flip(self, w: FloatArray) -> FloatArray:
        return np.array([-w[1], -w[0]]) if self.reverse else np.array(w, dtype=np.float64)

    def _send(self, w: FloatArray, mode: FollowingMode, changed: bool = False,
              clipped: bool = False) -> FollowingResult:
        d = self.design
        out, moved = guarded(w, self.last, (d.wheel_lower, d.wheel_upper),
                             None if d.wheel_step <= 0.0 else np.full(2, d.wheel_step))
        self.last = out
        return FollowingResult(out.copy(), mode, moved or clipped, self.scale.sigma, changed,
                               self.progress, self.speed)

    def prepare(self, pose: FloatArray, request: FollowingRequest, table: PathTable | None
                ) -> FollowingResult | FollowingPlan:
        """The step for odometry ``pose`` [x, y, theta]: the command (every mode but the
        tube), or the controller's plan (tube: then :meth:`finish`). Raises LookupError where
        the table window misses a row the step needs (nothing changed)."""
        pose = np.asarray(pose, dtype=np.float64)
        previous = self._pose
        measured = 0.0 if previous is None else math.hypot(
            pose[0] - previous[0], pose[1] - previous[1]) / self.design.ts
        outcome = self._prepare(pose, FollowingRequest(request), table, measured)
        self._pose = pose.copy()  # kept once the step has succeeded
        return outcome

    def _prepare(self, pose: FloatArray, request: FollowingRequest, table: PathTable | None,
                 measured: float) -> FollowingResult | FollowingPlan:
        d = self.design
        if request == FollowingRequest.EMERGENCY or self.mode == FollowingMode.EMERGENCY:
            self.mode, self.last, self._pending = FollowingMode.EMERGENCY, np.zeros(2), None
            return FollowingResult(np.zeros(2), self.mode, False, self.scale.sigma, False,
                                   self.progress, self.speed)
        if request == FollowingRequest.STOP:
            self.mode = FollowingMode.STOP
        if self.mode == FollowingMode.TURN:
            point, heading, turn = self._turn
            v, omega, done = turn_command(d.turn_law(), point, heading, turn, pose,
                                          self._turn_samples * d.ts)
            self._turn_samples += 1
            if done and max(abs(self.last[0]), abs(self.last[1])) <= AT_REST:
                self.mode = FollowingMode.DONE
                return self._send(np.zeros(2), self.mode)
            return self._send(np.zeros(2) if done else np.array(feedforward(d, v, omega)),
                              FollowingMode.TURN)
        if self.mode == FollowingMode.LOW_SPEED:
            low = self._low_speed(pose, table)
            if low is not None:
                return low
        if self.mode in (FollowingMode.RAMP, FollowingMode.TUBE) and table is not None \
                and self.speed == 0.0 and self.progress >= table.length:
            self.mode = FollowingMode.STOP  # the drive's end, at rest
        if self.mode in (FollowingMode.STOP, FollowingMode.IDLE, FollowingMode.DONE):
            w = stop_command(self.last, d.stop_rate, d.ts, d.ts)
            if self.mode == FollowingMode.STOP and max(abs(w[0]), abs(w[1])) <= AT_REST:
                self.mode = FollowingMode.DONE
            return self._send(w, self.mode)
        if table is None:
            raise LookupError("a drive needs its path table")
        timed = retime(d, table, self.progress, self.speed, self.scale.sigma, self.horizon)
        if timed is None:
            raise LookupError("the path table window misses rows this step needs")
        rows, progress = timed
        q = np.array([pose[0], pose[1], pose[2] + math.pi]) if self.reverse else pose
        if self.speed < d.low_speed:  # a ramp sample: its feedforward, guarded
            self.mode, self._reset = FollowingMode.RAMP, True
            result = self._send(self._flip(rows[0, 2:]), self.mode)
            self.progress, self.speed = float(progress[1]), float(rows[1, 0])
            return result
        reference = [table_value(table, self.progress, c) for c in (X, Y, THETA)]
        error = tracking_error(q, reference)
        preview = rows.copy()
        ramp = np.flatnonzero(rows[:, 0] < d.low_speed)
        if ramp.size:  # past the tube samples the preview repeats the last of them
            preview[ramp[0]:] = rows[ramp[0] - 1]
        reset = self._reset or self.mode != FollowingMode.TUBE
        self.mode, self._reset = FollowingMode.TUBE, False
        self._pending = (float(progress[1]), float(rows[1, 0]), error, measured, table.length)
        return FollowingPlan(error, preview, reset, self._flip(self.last))

    def _low_speed(self, pose: FloatArray, table: PathTable | None) -> FollowingResult | None:
        """A low-speed step (module docstring); None: arrived, the mode is now the stop."""
        d = self.design
        if table is None:
            raise LookupError("a drive needs its path table")
        s, end = self.progress, table.length
        reference = [table_value(table, s, c) for c in (X, Y, THETA, KAPPA)]
        if any(r is None for r in reference):
            raise LookupError("the path table window misses rows this step needs")
        x, y, heading, kappa = (float(r) for r in reference)  # type: ignore[arg-type]
        q = np.array([pose[0], pose[1], pose[2] + math.pi]) if self.reverse else pose
        lag = float(tracking_error(q, [x, y, heading])[0])
        if s >= end and lag <= d.low_done:
            self.mode = FollowingMode.STOP
            return None
        v, omega = point_ahead_twist(d.point_ahead_law(), q, np.array([x, y]), heading,
                                     kappa, self.speed)
        result = self._send(self._flip(np.array(feedforward(d, v, omega))),
                            FollowingMode.LOW_SPEED)
        # invariant: s_r never decreases and stays in [0, L]; at L the reference rests
        self.progress = max(s, min(s + d.ts * self.speed, s - lag + d.low_ahead, end))
        if end - self.progress <= 1e-9:
            self.progress, self.speed = end, 0.0
        return result

    def finish(self, command: FloatArray, recovered: bool, saturated: bool
               ) -> FollowingResult:
        """The tube step's end from the controller's ``command`` (the drive's frame) and its
        flags: the guard, the speed scale and the progress (module docstring)."""
        if self._pending is None:
            raise RuntimeError("finish follows a prepare that returned a plan")
        d = self.design
        after, speed, error, measured, length = self._pending
        self._pending = None
        sent = self._flip(self.last)  # the command sent over the last sample
        slip = slip_delivered(measured, (float(sent[0]), float(sent[1])), d.wheel_radius,
                              d.slip_speed)
        w = self._flip(np.asarray(command, dtype=np.float64))
        out, moved = guarded(w, self.last, (d.wheel_lower, d.wheel_upper),
                             None if d.wheel_step <= 0.0 else np.full(2, d.wheel_step))
        triggers = self.scale.triggers
        changed = self.scale.update(bool(recovered), bool(saturated) or moved,
                                    float(error[0]), measured, d.top_speed, slip)
        result = FollowingResult(out.copy(), FollowingMode.TUBE, moved, self.scale.sigma,
                                 changed, self.progress, self.speed)
        self.last = out
        if changed:  # re-timed from where the robot is, the controller reset next
            start, self.speed = rejoin_point(self.progress - float(error[0]), measured,
                                             speed, d.ts)
            self.progress = min(max(start, 0.0), length)
            self._reset = True
        elif enters_low_speed(self.scale.triggers > triggers, self.scale.sigma, d.sigma_min,
                              measured, d.low_speed):  # below the envelope, to the end
            self.mode = FollowingMode.LOW_SPEED
            self.progress = min(max(self.progress - float(error[0]), 0.0), length)
            self.speed = low_speed_reference(measured, d.low_margin, d.low_floor,
                                             d.low_speed)
            if length - self.progress <= 1e-9:
                self.progress, self.speed = length, 0.0
        else:
            self.progress, self.speed = after, speed
        return result

    def step(self, pose: FloatArray, request: FollowingRequest, table: PathTable | None,
             controller: ControllerStep) -> FollowingResult:
        """:meth:`prepare`, the ``controller`` on a tube plan, :meth:`finish`."""
        planned = self.prepare(pose, request, table)
        if isinstance(planned, FollowingResult):
            return planned
        command, recovered, saturated = controller(planned)
        return self.finish(command, recovered, saturated)
