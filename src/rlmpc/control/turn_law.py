"""The turn on the spot: heading tracking with position hold, from rest to rest.

At v_r = 0 the error model loses e_y controllability and no tube is certified; the turn
follows a heading profile theta_r(t) from rest to rest (turn rate within ``turn_rate``, its
change within ``turn_acceleration``: trapezoidal, triangular for short turns) with

.. math:: \\omega = \\dot\\theta_r + k_\\theta (\\theta_r - \\theta), \\qquad
          v = \\mathrm{clip}(k_x e_x, \\pm v_{hold}),

e_x the hold point's offset along the heading. On the kinematic robot with slip i and no
saturation, e_theta(k+1) = (1 - Ts k_theta rho) e_theta(k) + Ts (1 - rho) omega_r with
rho = (1 - i)/(1 - i_nom): a contraction for 0 < Ts k_theta rho < 2. The turn is over once
past its profile and within :data:`TURN_DONE` of the heading, or :data:`TURN_SETTLE` past
it. The same law runs on the host (:mod:`rlmpc.ros.maneuvers`) and per step on the device
(:mod:`rlmpc.control.following_step`, C ``following.c``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .._checks import FloatArray, check_positive
from ..model.error_model import wrap_angle

__all__ = ["TURN_DONE", "TURN_SETTLE", "TurnLaw", "turn_command"]

TURN_DONE = 0.002  # rad: a turn is over once past its profile and this close, ...
TURN_SETTLE = 3.0  # s: ... or this long past its profile


@dataclass(frozen=True)
class TurnLaw:
    """The turn on the spot (module docstring).

    Attributes:
        turn_rate: the profile's largest turn rate, rad/s.
        turn_acceleration: its largest change of turn rate, rad/s^2.
        heading_gain: k_theta, 1/s (Ts k_theta < 2 for a contraction).
        position_gain: k_x, 1/s.
        hold_speed: v_hold, the position hold's largest speed, m/s.
    """

    turn_rate: float
    turn_acceleration: float
    heading_gain: float = 2.5
    position_gain: float = 2.5
    hold_speed: float = 0.05

    def __post_init__(self) -> None:
        for name in ("turn_rate", "turn_acceleration", "heading_gain", "position_gain",
                     "hold_speed"):
            object.__setattr__(self, name, check_positive(getattr(self, name), name))

    def profile(self, turn: float, t: float) -> tuple[float, float, float]:
        """(angle turned, turn rate, duration) of the rest-to-rest profile over ``turn``
        rad at time t (s) from its start: trapezoidal, or triangular for short turns."""
        distance, sign = abs(turn), math.copysign(1.0, turn)
        if distance == 0.0:  # no turn: at rest at once (the formulas below divide by 0)
            return 0.0, 0.0, 0.0
        rate, accel = self.turn_rate, self.turn_acceleration
        ramp = rate / accel
        if distance < rate * ramp:  # never reaches the top rate
            ramp = math.sqrt(distance / accel)
            rate = accel * ramp
        cruise = (distance - rate * ramp) / rate
        duration = 2.0 * ramp + cruise
        t = min(max(t, 0.0), duration)
        if t < ramp:
            angle, speed = 0.5 * accel * t * t, accel * t
        elif t < ramp + cruise:
            angle, speed = 0.5 * rate * ramp + rate * (t - ramp), rate
        else:
            left = duration - t
            angle, speed = distance - 0.5 * accel * left * left, accel * left
        return sign * angle, sign * speed, duration


def turn_command(law: TurnLaw, point: FloatArray, heading: float, turn: float,
                 pose: FloatArray, elapsed: float) -> tuple[float, float, bool]:
    """(v m/s, omega rad/s, done) of the turn by ``turn`` rad from ``heading`` about
    ``point`` [x, y] at odometry ``pose`` [x, y, theta], ``elapsed`` s after it began
    (module docstring)."""
    angle, rate, duration = law.profile(turn, elapsed)
    error = float(wrap_angle(heading + angle - pose[2]))
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    along = math.cos(pose[2]) * dx + math.sin(pose[2]) * dy
    v = min(max(law.position_gain * along, -law.hold_speed), law.hold_speed)
    late = elapsed - duration
    done = late >= 0.0 and (abs(error) <= TURN_DONE or late >= TURN_SETTLE)
    return v, rate + law.heading_gain * error, done
