"""Online estimation of the wheel slips from measured poses and applied wheel speeds.

Over one sample the robot moves on an arc (:func:`rlmpc.model.robot.arc_step`), so two
consecutive poses give its body velocity exactly: ``omega = wrap(theta_1 - theta_0) / Ts``
and ``v = c / (Ts sinc(omega Ts / 2))``, c the displacement along the mid heading
``theta_0 + omega Ts / 2``. The contact point of each wheel then moved at
``v_l = v - omega h / 2`` and ``v_r = v + omega h / 2``, and by Eq. (2) ``v_j = r w_j g_j``
with the traction ``g_j = 1 - i_j``. So each wheel is a scalar regression of ``v_j`` on
``phi_j = r w_j``, solved by exponentially weighted recursive least squares (Ljung 1999,
Sec. 11.2): with forgetting factor lambda,

.. math::

    S_j \\leftarrow \\lambda S_j + \\phi_j^2, \\qquad P_j \\leftarrow \\lambda P_j + \\phi_j v_j,
    \\qquad \\hat g_j = P_j / S_j,

started from the prior slip with the weight of ``prior_samples`` samples at the prior's
feedforward speed. The memory is about ``Ts / (1 - lambda)`` seconds, so a slip that jumps
is followed within a few multiples of that. The estimate is kept in the physical range
``0 <= i <= max_slip``, and the step reports when it had to be (``bounded``): a
measurement that implies negative slip or a wheel that does not grip at all is noise or
another fault, not slip.

Two scalar recursions are all the method needs; a filter library's per-update overhead
(tens of microseconds for a general Kalman filter object) would cost more than the
controller step itself, so the recursion is written out here on Python floats. Where the
C extension ``rlmpc._native.slip`` was built, :meth:`SlipEstimator.update_scalars` runs the
same recursion in C (``native=None`` or ``True``), operation for operation as the Python one
(``native=False``, the reference), which gives the same estimates to the last bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, as_vector, check_finite_scalar, check_positive
from ..errors import ParameterError
from .robot import DifferentialDriveRobot

__all__ = ["NATIVE_RECURSION", "SlipEstimate", "SlipEstimator", "body_velocity_from_poses"]

try:
    from .._native.slip import Recursion as _Recursion
except ImportError:  # built without a compiler: the Python recursion
    _Recursion = None
NATIVE_RECURSION = _Recursion is not None
"""Whether the recursion's C version was built."""

_TWO_PI = 2.0 * math.pi


def body_velocity_from_poses(pose0: ArrayLike, pose1: ArrayLike, ts: float) -> tuple[float, float]:
    """(v, omega) of the arc that takes ``pose0`` to ``pose1`` in ``ts`` seconds (module
    docstring); the heading change is wrapped to [-pi, pi)."""
    x0, y0, t0 = (float(v) for v in np.asarray(pose0, dtype=np.float64))
    x1, y1, t1 = (float(v) for v in np.asarray(pose1, dtype=np.float64))
    return _arc_velocity(x0, y0, t0, x1, y1, t1, ts)


def _arc_velocity(x0: float, y0: float, t0: float, x1: float, y1: float, t1: float,
                  ts: float) -> tuple[float, float]:
    turn = (t1 - t0 + math.pi) % _TWO_PI - math.pi
    mid = t0 + 0.5 * turn
    chord = (x1 - x0) * math.cos(mid) + (y1 - y0) * math.sin(mid)
    half = 0.5 * turn
    sinc = math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0
    return chord / (ts * sinc), turn / ts


@dataclass(frozen=True)
class SlipEstimate:
    """The estimator's state after an update.

    Attributes:
        slip: estimated [i_l, i_r].
        bounded: the least-squares value left [0, max_slip] and was held at the bound.
    """

    slip: FloatArray
    bounded: bool


class SlipEstimator:
    """Recursive least squares of each wheel's slip (module docstring).

    Args:
        robot: geometry (r, h) and the prior slip (its nominal slip).
        ts: sampling time, s.
        forgetting: lambda in (0, 1]; 1 never forgets.
        prior_samples: weight of the prior, in samples at the prior's feedforward speed
            ``prior_speed`` (rad/s).
        max_slip: the largest slip the estimate may take, in (0, 1).
        native: the recursion in C (True; None: where it was built) or in Python (False).
    """

    def __init__(self, robot: DifferentialDriveRobot, ts: float, forgetting: float = 0.9,
                 prior_samples: float = 1.0, prior_speed: float = 10.0,
                 max_slip: float = 0.9, native: bool | None = None) -> None:
        self.robot = robot
        self.ts = check_positive(ts, "ts", "s")
        self.forgetting = check_finite_scalar(forgetting, "forgetting")
        if not 0.0 < self.forgetting <= 1.0:
            raise ParameterError(f"forgetting must lie in (0, 1], got {self.forgetting}")
        self.prior_samples = check_positive(prior_samples, "prior_samples")
        self.prior_speed = check_positive(prior_speed, "prior_speed", "rad/s")
        self.max_slip = check_finite_scalar(max_slip, "max_slip")
        if not 0.0 < self.max_slip < 1.0:
            raise ParameterError(f"max_slip must lie in (0, 1), got {self.max_slip}")
        if native not in (None, True, False):
            raise ParameterError(f"native must be None, True or False, got {native!r}")
        if native and not NATIVE_RECURSION:
            raise ParameterError(
                "native=True, but the C recursion (rlmpc._native.slip) was not built: "
                "reinstall rlmpc with a C compiler, or pass native=None")
        self._radius, self._half_track = robot.wheel_radius, 0.5 * robot.track_width
        self._native = (None if native is False or _Recursion is None else _Recursion(
            self._radius, self._half_track, self.ts, self.forgetting, self.max_slip))
        self.reset(robot.nominal_slip)

    @property
    def native(self) -> bool:
        """Whether the recursion runs in C."""
        return self._native is not None

    @property
    def recursion(self) -> object | None:
        """The C recursion (``rlmpc._native.slip.Recursion``) that holds this estimator's
        state, or None when the recursion runs in Python: a C step that observes before it
        steps (``rlmpc._native.step``'s ``step_estimating``) runs :meth:`observe` through it,
        and :attr:`slip` reads what it left."""
        return self._native

    def reset(self, slip: ArrayLike) -> None:
        """Start from the prior ``slip`` [i_l, i_r]."""
        prior = as_vector(slip, "prior slip", 2)
        if np.any(prior < 0.0) or np.any(prior > self.max_slip):
            raise ParameterError(
                f"prior slip {prior.tolist()} must lie in [0, {self.max_slip}]")
        weight = self.prior_samples * (self._radius * self.prior_speed) ** 2
        # the Python recursion's state (with the C recursion, its state is the C object's)
        self._s = [weight, weight]
        self._p = [weight * (1.0 - prior[0]), weight * (1.0 - prior[1])]
        self._slip = (float(prior[0]), float(prior[1]))
        self._bounded = False
        self._pose: tuple[float, float, float] | None = None  # observed last (observe)
        if self._native is not None:
            self._native.reset(*self._s, *self._p, *self._slip)

    @property
    def bounded(self) -> bool:
        """Whether the last update held an estimate at a bound of [0, max_slip]."""
        return self._native.bounded() if self._native is not None else self._bounded

    def update(self, pose0: ArrayLike, pose1: ArrayLike, wheel_speeds: ArrayLike) -> SlipEstimate:
        """Take the sample from ``pose0`` to ``pose1`` under ``wheel_speeds`` [w_l, w_r]."""
        x0, y0, t0 = (float(v) for v in np.asarray(pose0, dtype=np.float64))
        x1, y1, t1 = (float(v) for v in np.asarray(pose1, dtype=np.float64))
        w_l, w_r = (float(v) for v in np.asarray(wheel_speeds, dtype=np.float64))
        self.update_scalars(x0, y0, t0, x1, y1, t1, w_l, w_r)
        return SlipEstimate(self.slip.copy(), self.bounded)

    def update_scalars(self, x0: float, y0: float, t0: float, x1: float, y1: float, t1: float,
                       w_l: float, w_r: float) -> None:
        """:meth:`update` on Python floats (the controller's per-step path)."""
        recursion = self._native
        if recursion is not None:  # the same arithmetic in C (module docstring)
            recursion.update(x0, y0, t0, x1, y1, t1, w_l, w_r)
            return
        v, omega = _arc_velocity(x0, y0, t0, x1, y1, t1, self.ts)
        turn = omega * self._half_track
        lam, r, s, p, high = self.forgetting, self._radius, self._s, self._p, self.max_slip
        # one scalar recursion per wheel (module docstring), written out for speed
        phi = r * w_l
        s[0] = lam * s[0] + phi * phi
        p[0] = lam * p[0] + phi * (v - turn)
        left = 1.0 - p[0] / s[0]
        phi = r * w_r
        s[1] = lam * s[1] + phi * phi
        p[1] = lam * p[1] + phi * (v + turn)
        right = 1.0 - p[1] / s[1]
        bounded = False
        if not 0.0 <= left <= high:  # also True for NaN: held at a bound
            left = 0.0 if left < 0.0 else high
            p[0] = s[0] * (1.0 - left)  # the held value is the state, not the LS one
            bounded = True
        if not 0.0 <= right <= high:
            right = 0.0 if right < 0.0 else high
            p[1] = s[1] * (1.0 - right)
            bounded = True
        self._slip = (left, right)
        self._bounded = bounded

    def observe(self, e_x: float, e_y: float, e_theta: float, x_r: float, y_r: float,
                theta_r: float, w_l: float, w_r: float) -> tuple[float, float]:
        """The estimate after observing the pose of a measured error: the robot's pose
        ``q = q_r - R(theta)^T e`` with ``theta = theta_r - e_theta`` (the pose whose error
        against the reference pose q_r is e), then :meth:`update_scalars` from the pose
        observed last (none since :meth:`reset`) under the wheel speeds applied since."""
        recursion = self._native
        if recursion is not None:  # the same arithmetic in C (module docstring)
            slip: tuple[float, float] = recursion.observe(e_x, e_y, e_theta, x_r, y_r, theta_r,
                                                           w_l, w_r)
            return slip
        theta = theta_r - e_theta
        c, s = math.cos(theta), math.sin(theta)
        x, y = x_r - (c * e_x - s * e_y), y_r - (s * e_x + c * e_y)
        if self._pose is not None:
            self.update_scalars(*self._pose, x, y, theta, w_l, w_r)
        self._pose = (x, y, theta)
        return self._slip

    @property
    def slip(self) -> FloatArray:
        """The estimate [i_l, i_r]."""
        return np.array(self.slip_pair)

    @property
    def slip_pair(self) -> tuple[float, float]:
        """The estimate as two floats (no array is made)."""
        if self._native is not None:  # the C recursion's state, however it was updated
            return self._native.slip()  # type: ignore[no-any-return]
        return self._slip
