"""Differential-drive robot with longitudinal wheel slip (paper Eqs. 1-3).

The slip of a wheel is ``i = 1 - v_wheel / (r w)`` (Eq. 2), so a wheel turning at ``w``
moves its contact point at ``(1 - i) r w``. With the left/right labels of Eq. (1) (Eq. 3
prints ``w_t, i_t`` for ``w_l, i_l``):

.. math::

    v = r \\frac{(1 - i_l) w_l + (1 - i_r) w_r}{2}, \\qquad
    \\omega = r \\frac{(1 - i_r) w_r - (1 - i_l) w_l}{h}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, as_vector, check_in_unit_interval, check_positive

__all__ = ["DifferentialDriveRobot", "arc_step"]


@dataclass(frozen=True)
class DifferentialDriveRobot:
    """Geometry and nominal slip of a differential-drive robot.

    Attributes:
        wheel_radius: r, in m.
        track_width: h, distance between the wheel contact points, in m.
        slip_left: nominal longitudinal slip of the left wheel, in [0, 1).
        slip_right: nominal longitudinal slip of the right wheel, in [0, 1).
    """

    wheel_radius: float = 0.05  # m
    track_width: float = 0.15  # m
    slip_left: float = 0.15
    slip_right: float = 0.15

    def __post_init__(self) -> None:
        object.__setattr__(self, "wheel_radius", check_positive(self.wheel_radius, "wheel_radius", "m"))
        object.__setattr__(self, "track_width", check_positive(self.track_width, "track_width", "m"))
        object.__setattr__(self, "slip_left", check_in_unit_interval(self.slip_left, "slip_left"))
        object.__setattr__(self, "slip_right", check_in_unit_interval(self.slip_right, "slip_right"))

    @property
    def nominal_slip(self) -> FloatArray:
        """[i_l, i_r]."""
        return np.array([self.slip_left, self.slip_right])

    def body_velocity(
        self, wheel_speeds: ArrayLike, slip: ArrayLike | None = None
    ) -> tuple[float, float]:
        """(v in m/s, omega in rad/s) for wheel speeds [w_l, w_r] in rad/s (Eq. 3).

        ``slip`` is [i_l, i_r]; the nominal slip when None.
        """
        w_l, w_r = np.asarray(wheel_speeds, dtype=np.float64)
        i_l, i_r = self.nominal_slip if slip is None else np.asarray(slip, dtype=np.float64)
        left = (1.0 - i_l) * self.wheel_radius * w_l
        right = (1.0 - i_r) * self.wheel_radius * w_r
        return float(0.5 * (left + right)), float((right - left) / self.track_width)

    def wheel_speeds(self, v: float | FloatArray, omega: float | FloatArray) -> FloatArray:
        """Wheel speeds [w_l, w_r] (rad/s) that give (v, omega) under the nominal slip:
        shape (2,), or (k, 2) for k pairs (v, omega) given as arrays."""
        v, omega = np.asarray(v, dtype=np.float64), np.asarray(omega, dtype=np.float64)
        half_turn = 0.5 * omega * self.track_width
        return np.stack(
            [
                (v - half_turn) / (self.wheel_radius * (1.0 - self.slip_left)),
                (v + half_turn) / (self.wheel_radius * (1.0 - self.slip_right)),
            ],
            axis=-1,
        )

    def step(
        self, pose: ArrayLike, wheel_speeds: ArrayLike, ts: float, slip: ArrayLike | None = None
    ) -> FloatArray:
        """Pose [x, y, theta] after ``ts`` seconds at constant wheel speeds, exactly."""
        v, omega = self.body_velocity(wheel_speeds, slip)
        return arc_step(as_vector(pose, "pose", 3), v, omega, ts)


def arc_step(pose: FloatArray, v: float, omega: float, ts: float) -> FloatArray:
    """Exact unicycle flow over ``ts`` at constant (v, omega): a circular arc.

    With ``dtheta = omega ts`` the chord has length ``v ts sinc(dtheta / 2)`` and heading
    ``theta + dtheta / 2``; the sinc form is exact and has no singularity at omega = 0.
    """
    x, y, theta = pose
    turn = omega * ts
    chord = v * ts * np.sinc(turn / (2.0 * np.pi))  # np.sinc(x) = sin(pi x) / (pi x)
    mid = theta + 0.5 * turn
    return np.array([x + chord * np.cos(mid), y + chord * np.sin(mid), theta + turn])
