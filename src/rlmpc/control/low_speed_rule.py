"""When a followed path drops below the envelope, and how slowly it is then followed.

The time-scaling law (:mod:`rlmpc.control.time_scaling`) slows a path down to its floor
sigma_min; below the envelope's lowest speed v_low no tube exists. The **low-speed mode**
begins on a trigger that finds the scale already at its floor and the measured speed v_m
still below v_low (:func:`enters_low_speed`), and it follows the rest of the path at

.. math:: v_{ls} = \\mathrm{clip}(\\rho\\, v_m,\\ v_{floor},\\ v_{low})

(:func:`low_speed_reference`), its reference progress never more than ``ahead`` beyond the
robot's, steered by the point-ahead law (:mod:`rlmpc.control.point_ahead`). The host's
tracker (:mod:`rlmpc.ros.low_speed`) and the per-step machine
(:mod:`rlmpc.control.following_step`) both enter the mode by this rule.
"""

from __future__ import annotations

__all__ = ["AHEAD", "DONE", "FLOOR_SPEED", "GAIN", "LEAD", "MARGIN", "enters_low_speed",
           "low_speed_reference"]

LEAD = 0.05  # m: b, the steered point ahead of the axle
GAIN = 1.0  # 1/s: k, the point's error decay rate
AHEAD = 0.05  # m: the reference's progress at most this far beyond the robot's
MARGIN = 0.85  # rho: the share of the delivered speed the mode runs at
FLOOR_SPEED = 0.02  # m/s: v_floor, the slowest reference speed
DONE = 0.01  # m: with the reference at L, a robot this close along the path has arrived


def enters_low_speed(triggered: bool, sigma: float, sigma_min: float, measured: float,
                     low: float) -> bool:
    """A trigger (``triggered``) while the scale ``sigma`` is at its floor ``sigma_min`` and
    the measured speed ``measured`` (m/s) is below the envelope's ``low`` (m/s)."""
    return bool(triggered) and sigma <= sigma_min and measured < low


def low_speed_reference(measured: float, margin: float, floor: float, low: float) -> float:
    """v_ls = clip(rho max(v_m, 0), v_floor, v_low) (m/s; module docstring)."""
    return min(max(margin * max(float(measured), 0.0), floor), low)
