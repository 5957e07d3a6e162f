"""The speed profile that times an untimed path, and the limits it respects.

Untimed paths (waypoints, x-y files) are timed by :func:`speed_profile`, the fastest speed
along the path that keeps both wheels within their bounds (less a margin for the tube's
feedback) and their accelerations within a share of the acceleration limit
(:class:`SpeedLimits`). Once sampled, the feedforward of a timed path is checked against
the same limits (``_sampled_violation``), with a slack of
:data:`SAMPLED_ACCELERATION_SLACK` on the wheel-speed steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import limits as _limits
from .._checks import (
    FloatArray,
    as_matrix,
    as_vector,
    check_finite_scalar,
    check_positive,
    show,
)
from ..errors import ParameterError, PathError
from .robot import DifferentialDriveRobot
from .trajectory import _check_length

__all__ = ["SAMPLED_ACCELERATION_SLACK", "SpeedLimits", "ramp_points", "speed_profile"]

SAMPLED_ACCELERATION_SLACK = 1.2  # a sampled wheel-speed step may exceed Ts a share by 20 %


@dataclass(frozen=True)
class SpeedLimits:
    """What a speed profile must respect, from the robot and the problem's limits.

    The total wheel speeds ``w_l,r = v (1 -+ kappa h/2) / (r (1 - i_l,r))`` stay within
    ``[w_min + wheel_margin, w_max - wheel_margin]``: the margin is the tube's K Z reserve,
    left to the feedback. With a wheel acceleration limit the profile's own wheel
    accelerations use at most ``acceleration_share`` of it.

    Attributes:
        robot: geometry and nominal slip.
        wheel_speed_bounds: (w_min, w_max) on total wheel speeds, rad/s.
        wheel_acceleration_limit: rad/s^2 on each wheel, or None.
        wheel_margin: rad/s kept free at both wheel bounds.
        acceleration_share: fraction in (0, 1] of the wheel acceleration limit the profile
            may use (the rest is the feedback's).
        max_acceleration: m/s^2, the path acceleration cap (always applied).
        min_speed: m/s, v_min > 0 (the error model needs v_r > 0).
        max_speed: m/s cap, or None.
        max_turn_rate: rad/s cap on |omega_r| = |kappa| v, or None. The tube is designed for
            the envelope of the profile's (v_r, omega_r): capping the turn rate keeps that
            envelope narrow enough for one tube.
        start_speed: m/s at the first point of an open path, in [0, max_speed]; None =
            min_speed. Below min_speed (0: from rest) the profile starts with a **ramp**.
        end_speed: m/s at the last point of an open path, in [0, max_speed]; None =
            min_speed. Below min_speed (0: to rest) the profile ends with a ramp.

    **Ramps.** The error model needs v_r >= v_min > 0 (at v_r = 0, e_y is uncontrollable),
    so a tube is certified only at speeds of at least min_speed. A start or end speed below
    it is reached by a ramp: the points before the profile first reaches min_speed and
    after it last leaves it (:func:`ramp_points`) may be slower; nowhere else. On a ramp
    the wheel band, the turn-rate cap and both acceleration limits hold as everywhere, so
    a ramp needs 0 inside the wheel band (w_min + margin < 0 < w_max - margin).
    """

    robot: DifferentialDriveRobot = field(default_factory=DifferentialDriveRobot)
    wheel_speed_bounds: tuple[float, float] = (-20.0, 20.0)  # rad/s
    wheel_acceleration_limit: float | None = None  # rad/s^2
    wheel_margin: float = 3.0  # rad/s
    acceleration_share: float = 0.5
    max_acceleration: float = 0.5  # m/s^2
    min_speed: float = 0.05  # m/s
    max_speed: float | None = None  # m/s
    start_speed: float | None = None  # m/s
    end_speed: float | None = None  # m/s
    max_turn_rate: float | None = None  # rad/s

    def __post_init__(self) -> None:
        if not isinstance(self.robot, DifferentialDriveRobot):
            raise ParameterError(f"robot must be a DifferentialDriveRobot, got {show(self.robot)}")
        bounds = as_vector(self.wheel_speed_bounds, "wheel_speed_bounds", 2)
        if np.any(np.abs(bounds) > _limits.MAX_WHEEL_SPEED):
            raise ParameterError(f"wheel_speed_bounds must lie within +-"
                                 f"{_limits.MAX_WHEEL_SPEED:g} rad/s (rlmpc.limits), got "
                                 f"{show(bounds)}")
        margin = check_finite_scalar(self.wheel_margin, "wheel_margin")
        if margin < 0.0:
            raise ParameterError(f"wheel_margin must be >= 0 rad/s, got {margin}")
        low, high = float(bounds[0]) + margin, float(bounds[1]) - margin
        if not low < high:
            raise ParameterError(
                f"wheel_speed_bounds {show(bounds)} less wheel_margin {margin} rad/s at both "
                "ends leave no wheel speed; widen the bounds or lower the margin")
        object.__setattr__(self, "wheel_speed_bounds", (float(bounds[0]), float(bounds[1])))
        object.__setattr__(self, "wheel_margin", margin)
        if self.wheel_acceleration_limit is not None:
            limit = check_positive(self.wheel_acceleration_limit, "wheel_acceleration_limit",
                                   "rad/s^2")
            if limit > _limits.MAX_WHEEL_ACCELERATION:
                raise ParameterError(f"wheel_acceleration_limit must be at most "
                                     f"{_limits.MAX_WHEEL_ACCELERATION:g} rad/s^2 "
                                     f"(rlmpc.limits), got {limit}")
            object.__setattr__(self, "wheel_acceleration_limit", limit)
        share = check_positive(self.acceleration_share, "acceleration_share")
        if share > 1.0:
            raise ParameterError(f"acceleration_share must lie in (0, 1], got {share}; the "
                                 "profile cannot use more than the whole limit")
        object.__setattr__(self, "acceleration_share", share)
        object.__setattr__(self, "max_acceleration",
                           check_positive(self.max_acceleration, "max_acceleration", "m/s^2"))
        minimum = check_positive(self.min_speed, "min_speed", "m/s")
        object.__setattr__(self, "min_speed", minimum)
        if self.max_speed is not None:
            cap = check_positive(self.max_speed, "max_speed", "m/s")
            if cap < minimum:
                raise ParameterError(f"max_speed {cap} m/s must be >= min_speed {minimum} m/s")
            object.__setattr__(self, "max_speed", cap)
        if self.max_turn_rate is not None:
            object.__setattr__(self, "max_turn_rate",
                               check_positive(self.max_turn_rate, "max_turn_rate", "rad/s"))
        for name in ("start_speed", "end_speed"):
            value = getattr(self, name)
            if value is None:
                continue
            speed = check_finite_scalar(value, name)
            if speed < 0.0 or (self.max_speed is not None and speed > self.max_speed):
                raise ParameterError(f"{name} must lie in [0, max_speed] = [0, "
                                     f"{self.max_speed}] m/s (0: at rest), got {speed}")
            if speed < minimum and not low < 0.0 < high:
                raise ParameterError(
                    f"{name} {speed} m/s is below min_speed {minimum} m/s: a ramp from or to "
                    f"it passes wheel speeds near 0, outside [{low:.4g}, {high:.4g}] rad/s "
                    "(bounds less margin); raise it to min_speed or widen the bounds")
            object.__setattr__(self, name, speed)
        gains = self.wheel_gains
        straight = minimum * gains
        if np.any(straight > high) or np.any(straight < low):
            raise ParameterError(
                f"min_speed {minimum} m/s needs wheel speeds {show(straight.round(4))} rad/s "
                f"even straight ahead, outside [{low:.4g}, {high:.4g}] (bounds less margin); "
                "lower min_speed or widen the bounds")

    @property
    def wheel_gains(self) -> FloatArray:
        """[1 / (r (1 - i_l)), 1 / (r (1 - i_r))] in rad/m: w = gain (v -+ omega h/2)."""
        return 1.0 / (self.robot.wheel_radius * (1.0 - self.robot.nominal_slip))

    @property
    def wheel_band(self) -> tuple[float, float]:
        """(low, high) rad/s, the wheel speeds a profile may use: the bounds less the margin at
        both ends."""
        return (self.wheel_speed_bounds[0] + self.wheel_margin,
                self.wheel_speed_bounds[1] - self.wheel_margin)

    @property
    def profile_acceleration(self) -> float | None:
        """The share of the wheel acceleration limit the profile may use, rad/s^2 (None without
        a limit)."""
        if self.wheel_acceleration_limit is None:
            return None
        return self.acceleration_share * self.wheel_acceleration_limit

    def smallest_radius(self, turn_sign: float) -> float:
        """The tightest turn radius (m) to the side ``turn_sign`` within the band at min_speed.

        Turning left (kappa > 0) the right wheel is outer and must stay <= the high bound,
        the left is inner and must stay >= the low bound; mirrored to the right.
        """
        low, high = self.wheel_band
        g_l, g_r = self.wheel_gains
        outer, inner = (g_r, g_l) if turn_sign > 0 else (g_l, g_r)
        half = 0.5 * self.robot.track_width
        v = self.min_speed
        kappa = min((high / (outer * v) - 1.0) / half, (1.0 - low / (inner * v)) / half)
        return math.inf if kappa <= 0.0 else 1.0 / kappa


def _wheel_factors(kappa: FloatArray, slope: FloatArray, limits: SpeedLimits
                   ) -> tuple[FloatArray, FloatArray]:
    """(f, f') per grid point and wheel (n, 2): w = v f and dw/dt = a f + v^2 f'.

    ``f = (1 -+ kappa h/2) / (r (1 - i))``, ``f' = df/ds = -+ kappa' h/2 / (r (1 - i))``.
    """
    half = 0.5 * limits.robot.track_width
    sides = np.array([-1.0, 1.0])  # left, right
    gains = limits.wheel_gains
    factor = (1.0 + np.outer(kappa, sides) * half) * gains
    rate = np.outer(slope, sides) * half * gains
    return factor, rate


def speed_profile(curvature: FloatArray, ds: float, limits: SpeedLimits,
                  closed: bool = False, caps: FloatArray | None = None) -> FloatArray:
    """The speed v(s_i) at the arc-length grid s_i = i ds of a path of curvature kappa(s_i).

    The largest speed such that both total wheel speeds
    ``w = v (1 -+ kappa h/2) / (r (1 - i))`` stay in the band
    ``[w_min + margin, w_max - margin]`` (a turn tighter than h/2 drives the inner wheel
    backwards: its factor is negative and bounds v through the LOW end), ``v <= max_speed``
    and ``v >= min_speed``; then forward and backward passes keep
    ``v_{i+1}^2 <= v_i^2 + 2 a ds`` with a the path acceleration allowed by
    ``max_acceleration`` and, with a wheel acceleration limit A, by
    ``|dw/dt| = |a (1 -+ kappa h/2) -+ v^2 kappa' h/2| / (r (1 - i)) <= share A``
    (kappa' from the grid; v is also capped so that a = 0 keeps this). An open path starts
    at ``start_speed`` and ends at ``end_speed`` (0: from and to rest, by ramps below
    min_speed: :class:`SpeedLimits`); a closed one (its last grid point is its first
    again) is periodic. ``caps`` (m/s, one per grid point, each at least min_speed)
    lower the speed cap point by point (a slowed reference: :mod:`rlmpc.ros.scaling`).

    Raises:
        PathError: a point where even min_speed breaks the wheel band (the message names
            the arc length and the smallest radius the robot can follow) or the wheel
            acceleration share (curvature changing too fast).
    """
    if not isinstance(limits, SpeedLimits):
        raise ParameterError(f"limits must be a SpeedLimits, got {show(limits)}")
    kappa = as_matrix(curvature, "curvature", (-1,))
    n = kappa.size
    if not 2 <= n <= _limits.MAX_STEPS:
        raise ParameterError(f"curvature must have 2 to {_limits.MAX_STEPS:,} grid points "
                             f"(rlmpc.limits.MAX_STEPS), got {n}")
    ds = _check_length(ds, "ds")
    if closed:  # the grid's last point is its first: differentiate around the loop
        ring = kappa[:-1]
        slope = np.empty(n)
        slope[:-1] = (np.roll(ring, -1) - np.roll(ring, 1)) / (2.0 * ds)
        slope[-1] = slope[0]
    else:
        slope = np.gradient(kappa, ds)
    factor, rate = _wheel_factors(kappa, slope, limits)
    low, high = limits.wheel_band
    with np.errstate(divide="ignore", invalid="ignore"):
        # per wheel, v f in [low, high]: v <= high/f if f > 0, v <= low/f if f < 0
        upper = np.where(factor > 0, high / factor, np.where(factor < 0, low / factor, np.inf))
        lower = np.where(factor > 0, low / factor, np.where(factor < 0, high / factor, -np.inf))
    cap = np.min(upper, axis=1)
    floor = np.maximum(np.max(lower, axis=1), limits.min_speed)
    if limits.max_speed is not None:
        cap = np.minimum(cap, limits.max_speed)
    if caps is not None:
        cap = np.minimum(cap, as_matrix(caps, "caps", (n,)))
    if limits.max_turn_rate is not None:
        with np.errstate(divide="ignore"):
            turning = limits.max_turn_rate / np.abs(kappa)  # |omega| = |kappa| v <= cap
        tight = np.flatnonzero(turning < floor * (1.0 - 1e-12))
        if tight.size:
            i = int(tight[0])
            raise PathError(
                f"at s = {i * ds:.4g} m (grid point {i}) the path turns with radius "
                f"{1.0 / abs(kappa[i]):.3g} m, which at min_speed {limits.min_speed} m/s needs "
                f"a turn rate above max_turn_rate {limits.max_turn_rate} rad/s; widen the turn "
                "(the smallest radius is min_speed / max_turn_rate = "
                f"{limits.min_speed / limits.max_turn_rate:.3g} m) or raise max_turn_rate")
        cap = np.minimum(cap, turning)
    share = limits.profile_acceleration
    steep = np.max(np.abs(rate), axis=1)
    if share is not None:
        with np.errstate(divide="ignore"):
            cap = np.minimum(cap, np.sqrt(share / steep))  # v^2 |f'| <= share A
    short = np.flatnonzero(cap < floor * (1.0 - 1e-12))
    if short.size:
        i = int(short[0])
        sign = 1.0 if kappa[i] >= 0 else -1.0
        radius = 1.0 / abs(kappa[i]) if kappa[i] != 0 else math.inf
        side = "left" if sign > 0 else "right"
        smallest = limits.smallest_radius(sign)
        if share is not None and floor[i] ** 2 * steep[i] > share:
            raise PathError(
                f"at s = {i * ds:.4g} m (grid point {i}) the curvature changes by "
                f"{slope[i]:.3g} 1/m^2, too fast for {share:.3g} rad/s^2 of wheel acceleration "
                f"even at min_speed {limits.min_speed} m/s; smooth the path (spread the points)")
        raise PathError(
            f"at s = {i * ds:.4g} m (grid point {i}) the path turns {side} with radius "
            f"{radius:.3g} m, tighter than the robot can follow at min_speed "
            f"{limits.min_speed} m/s (smallest radius {smallest:.3g} m within wheel speeds "
            f"[{low:.4g}, {high:.4g}] rad/s); widen the turn or lower min_speed")
    speeds = _passes(cap, factor, rate, ds, limits, closed)
    ramp = ramp_points(speeds, limits.min_speed)
    below = np.flatnonzero((speeds < floor * (1.0 - 1e-9)) & ~ramp)
    if below.size:
        i = int(below[0])
        raise PathError(
            f"at s = {i * ds:.4g} m (grid point {i}) the profile must slow to "
            f"{speeds[i]:.4g} m/s, below the {floor[i]:.4g} m/s its wheel band needs "
            f"([{low:.4g}, {high:.4g}] rad/s); widen the bounds or raise the accelerations")
    return speeds


def ramp_points(speeds: FloatArray, min_speed: float) -> FloatArray:
    """Which points of a profile (bool, one per point) lie on its start or end ramp: those
    before the first point with ``v >= min_speed`` and after the last one (every point if
    none reaches it). A profile started and ended at min_speed or above has none."""
    speeds = np.asarray(speeds, dtype=np.float64)
    fast = np.flatnonzero(speeds >= min_speed * (1.0 - 1e-9))
    ramp = np.ones(speeds.size, dtype=bool)
    if fast.size:
        ramp[fast[0]:fast[-1] + 1] = False
    return ramp


def _passes(cap: FloatArray, factor: FloatArray, rate: FloatArray, ds: float,
            limits: SpeedLimits, closed: bool) -> FloatArray:
    """Forward (acceleration) and backward (deceleration) passes below ``cap``.

    Invariant after the passes: v <= cap, and each step keeps v_{i+1}^2 <= v_i^2 + 2 a ds
    forwards and v_i^2 <= v_{i+1}^2 + 2 d ds backwards with the allowed a, d at both ends.
    """
    n = cap.size
    path_limit = limits.max_acceleration
    share = limits.profile_acceleration
    f = factor.tolist()
    fp = rate.tolist()

    def allowed(j: int, v2: float, sign: float) -> float:
        """Largest |a| >= 0 of sign ``sign`` at grid point j and speed^2 v2."""
        best = path_limit
        if share is None:
            return best
        for w in (0, 1):
            c = sign * f[j][w]
            offset = v2 * fp[j][w]
            if c > 0.0:  # a c <= share - v2 f'
                best = min(best, (share - offset) / c)
            elif c < 0.0:  # a c >= -share - v2 f'
                best = min(best, (share + offset) / -c)
        return max(best, 0.0)

    v = cap.tolist()
    if closed:
        ring = n - 1  # the last grid point is the first
        first = int(np.argmin(cap[:ring]))
        order = [(first + j) % ring for j in range(2 * ring + 1)]
    else:
        start = limits.start_speed if limits.start_speed is not None else limits.min_speed
        end = limits.end_speed if limits.end_speed is not None else limits.min_speed
        v[0] = min(v[0], start)
        v[-1] = min(v[-1], end)
        order = list(range(n))
    for i, j in zip(order[:-1], order[1:]):  # forward: accelerate from i into j
        v2 = v[i] * v[i]
        a = min(allowed(i, v2, 1.0), allowed(j, v2, 1.0))
        v[j] = min(v[j], math.sqrt(v2 + 2.0 * a * ds))
    back = order[::-1]
    for j, i in zip(back[:-1], back[1:]):  # backward: decelerate from i into j
        v2 = v[j] * v[j]
        d = min(allowed(i, v2, -1.0), allowed(j, v2, -1.0))
        v[i] = min(v[i], math.sqrt(v2 + 2.0 * d * ds))
    speeds = np.array(v)
    if closed:
        speeds[-1] = speeds[0]
    return speeds


def _sampled_violation(speeds: FloatArray, turn_rates: FloatArray, ts: float,
                       limits: SpeedLimits, closed: bool) -> str:
    """"" if the sampled feedforward respects the limits, else what it breaks.

    Wheel speeds within [w_min + margin/2, w_max - margin/2]; with an acceleration limit,
    |w_ff(k+1) - w_ff(k)| <= 1.2 Ts share A (around the loop too when closed).
    """
    wheels = limits.robot.wheel_speeds(speeds, turn_rates)
    low = limits.wheel_speed_bounds[0] + 0.5 * limits.wheel_margin
    high = limits.wheel_speed_bounds[1] - 0.5 * limits.wheel_margin
    out = np.flatnonzero(np.any((wheels < low) | (wheels > high), axis=1))
    if out.size:
        k = int(out[0])
        return (f"sample {k} (t = {k * ts:.4g} s) needs wheel speeds "
                f"{show(wheels[k].round(3))} rad/s, outside [{low:.4g}, {high:.4g}]")
    share = limits.profile_acceleration
    if share is not None and wheels.shape[0] > 1:
        if closed:
            wheels = np.vstack([wheels, wheels[:1]])
        jumps = np.max(np.abs(np.diff(wheels, axis=0)), axis=1)
        allowed = SAMPLED_ACCELERATION_SLACK * ts * share
        fast = np.flatnonzero(jumps > allowed)
        if fast.size:
            k = int(fast[0])
            return (f"sample {k} (t = {k * ts:.4g} s) changes a wheel speed by "
                    f"{jumps[k]:.3g} rad/s, more than {allowed:.3g} (1.2 Ts share a_max)")
    return ""
