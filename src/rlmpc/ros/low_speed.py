"""The low-speed mode of an untimed path: below the envelope, where no tube exists.

When the time-scaling law has brought the speed scale to its floor sigma_min and the floor
still does not deliver the envelope's lowest speed v_low (a trigger at sigma_min with the
measured speed below v_low), the tube cannot be slowed further: the rest of the path is
followed in the **low-speed mode** by :class:`LowSpeedFollower`, to its end.

Its reference runs along the path's geometry at a speed v_ls below the envelope, chosen
from what the floor delivered when the mode began,

.. math:: v_{ls} = \\mathrm{clip}(\\rho\\, v_m,\\ v_{floor},\\ v_{low}),

and its progress never runs more than ``ahead`` beyond the robot's own (the projection of
the robot onto the path): ``s_r(k+1) = min(s_r(k) + T_s v_ls, s_robot + ahead, L)``, so a
robot that cannot keep up is not left behind; at L the reference holds the path's end.
The twist is :func:`~rlmpc.control.point_ahead.point_ahead_twist` (the point ahead of the
axle, exactly linear on the kinematic robot), its wheels the feedforward under the nominal
slip, and every command leaves through the command guard.

**What it certifies:** nothing robust; the wheel bounds and Ts a_max, by the guard, in the
mode and at its switches (entered from the tube mode, left by the stop ramp). The entry
rule and v_ls are :mod:`rlmpc.control.low_speed_rule`'s, shared with the per-step machine
(:mod:`rlmpc.control.following_step`), which has the same mode.
"""

from __future__ import annotations

import numpy as np

from .._checks import FloatArray
from ..control.low_speed_rule import AHEAD, FLOOR_SPEED, GAIN, LEAD, MARGIN, low_speed_reference
from ..control.point_ahead import PointAheadLaw, point_ahead_twist
from ..model.paths import PathGeometry

__all__ = ["AHEAD", "FLOOR_SPEED", "GAIN", "LEAD", "MARGIN", "LowSpeedFollower"]


class LowSpeedFollower:
    """The rest of a path from arc length ``start`` in the low-speed mode (module
    docstring): ``measured`` the speed the floor delivered (m/s), ``low`` the envelope's
    v_low, ``turn_rate`` the cap on |omega| (rad/s), ``ts`` the sample time (s)."""

    def __init__(self, geometry: PathGeometry, start: float, measured: float, low: float,
                 turn_rate: float, ts: float) -> None:
        self.geometry, self.ts = geometry, float(ts)
        self.speed = low_speed_reference(measured, MARGIN, FLOOR_SPEED, float(low))
        self.progress = min(max(float(start), 0.0), geometry.length)
        self.law = PointAheadLaw(LEAD, GAIN, float(low), float(turn_rate))

    @property
    def ended(self) -> bool:
        """The reference has reached the path's end."""
        return self.progress >= self.geometry.length

    def _at(self, s: float) -> tuple[FloatArray, float, float]:
        g = self.geometry
        u = float(np.interp(s, g.s_grid, g.u_grid))
        point = np.asarray(g.spline(u), dtype=np.float64)[:2]
        return point, float(np.interp(s, g.s_grid, g.heading)), float(
            np.interp(s, g.s_grid, g.kappa))

    def twist(self, pose: FloatArray, robot_progress: float) -> tuple[float, float]:
        """(v, omega) for odometry ``pose`` with the robot ``robot_progress`` m along the
        path; then the reference advances one sample (module docstring)."""
        point, heading, kappa = self._at(self.progress)
        speed = 0.0 if self.ended else self.speed
        v, omega = point_ahead_twist(self.law, pose, point, heading, kappa, speed)
        # invariant: s_r never decreases and stays in [0, L]
        self.progress = max(self.progress, min(self.progress + self.ts * self.speed,
                                               float(robot_progress) + AHEAD,
                                               self.geometry.length))
        if self.geometry.length - self.progress <= 1e-9:
            self.progress = self.geometry.length
        return v, omega

    def describe(self) -> str:
        """A line for the status."""
        return (f"low-speed mode at {self.speed:.3f} m/s from s = {self.progress:.2f} m of "
                f"{self.geometry.length:.2f} m (below the envelope: no tube)")

