"""The low-speed law: a point ahead of the axle steered onto its reference, exactly linearly.

Below the speed envelope no tube exists, so the low-speed mode tracks the path with a law
that needs none. The point P = (x + b cos theta, y + b sin theta), b > 0 ahead of the axle
centre, moves with the unicycle's twist (v, omega) as

.. math:: \\dot P = J(\\theta) \\begin{bmatrix} v \\\\ \\omega \\end{bmatrix},\\qquad
          J(\\theta) = \\begin{bmatrix} \\cos\\theta & -b \\sin\\theta \\\\
                                         \\sin\\theta & b \\cos\\theta \\end{bmatrix},
          \\qquad \\det J = b \\ne 0,

so the twist that gives the point a velocity u is ``[v, omega] = J(theta)^{-1} u`` for
every heading. With the reference point P_r = p(s) + b t(s) of the path at progress s
(t the unit tangent, n the normal, kappa the curvature) moving at the path speed v_r,
``dP_r/dt = v_r (t + b kappa n)``, the law

.. math:: u = \\dot P_r + k (P_r - P)

gives, on the kinematic robot without saturation, ``d/dt (P_r - P) = -k (P_r - P)``: the
point's error decays exactly exponentially, whatever the heading (the heading itself is the
law's internal dynamics, stable when driving forwards). The twist is then scaled, both
components by one factor, into ``|v| <= v_max``, ``|omega| <= omega_max`` (the direction of
u kept), and the wheel speeds are its feedforward under the nominal slip; the command guard
keeps the wheel bounds and Ts a_max. **Certified: nothing robust** (no tube, no bound on the
slip's effect); only the wheel and acceleration limits, by the guard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import FloatArray, check_positive

__all__ = ["PointAheadLaw", "point_ahead_twist"]


@dataclass(frozen=True)
class PointAheadLaw:
    """The law's constants (module docstring).

    Attributes:
        lead: b, m, how far ahead of the axle the steered point lies (> 0).
        gain: k, 1/s, the point's error rate of decay (> 0).
        max_speed: v_max, m/s, the cap on |v|.
        max_turn_rate: omega_max, rad/s, the cap on |omega|.
    """

    lead: float
    gain: float
    max_speed: float
    max_turn_rate: float

    def __post_init__(self) -> None:
        for name, unit in (("lead", "m"), ("gain", "1/s"), ("max_speed", "m/s"),
                           ("max_turn_rate", "rad/s")):
            object.__setattr__(self, name, check_positive(getattr(self, name), name, unit))


def point_ahead_twist(law: PointAheadLaw, pose: FloatArray, point: FloatArray,
                      heading: float, curvature: float, speed: float) -> tuple[float, float]:
    """(v m/s, omega rad/s) steering the robot at ``pose`` [x, y, theta] onto the path point
    ``point`` [x, y] of heading ``heading`` and curvature ``curvature``, the reference moving
    at ``speed`` m/s (module docstring)."""
    b = law.lead
    tangent = np.array([math.cos(heading), math.sin(heading)])
    normal = np.array([-tangent[1], tangent[0]])
    target = np.asarray(point, dtype=np.float64) + b * tangent  # P_r
    theta = float(pose[2])
    ahead = np.array([pose[0] + b * math.cos(theta), pose[1] + b * math.sin(theta)])  # P
    u = speed * (tangent + b * curvature * normal) + law.gain * (target - ahead)
    v = math.cos(theta) * u[0] + math.sin(theta) * u[1]  # J(theta)^-1 u
    omega = (-math.sin(theta) * u[0] + math.cos(theta) * u[1]) / b
    excess = max(abs(v) / law.max_speed, abs(omega) / law.max_turn_rate, 1.0)
    return v / excess, omega / excess
