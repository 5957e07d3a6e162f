"""Sampled reference trajectories: circles, lines, figure-eights, waypoints and CSV files.

A :class:`Trajectory` holds a sample time Ts, a start pose and, for each sample
k = 0..N-1, the body velocities (v_r(k), omega_r(k)) held constant over [k Ts, (k+1) Ts].
Its poses are the EXACT arcs of those velocities (:func:`rlmpc.model.robot.arc_step`):

.. math::

    \\theta_{k+1} = \\theta_k + \\omega_k T_s, \\qquad
    p_{k+1} = p_k + v_k T_s \\,\\mathrm{sinc}\\!\\left(\\tfrac{\\omega_k T_s}{2}\\right)
    \\begin{bmatrix} \\cos(\\theta_k + \\omega_k T_s / 2) \\\\
                     \\sin(\\theta_k + \\omega_k T_s / 2) \\end{bmatrix},

so a robot under the nominal slip driven by the feedforward
``robot.wheel_speeds(v_r(k), omega_r(k))`` reproduces them exactly, and the linearised
error model is exact at e = 0. theta is cumulative (not wrapped).

The builders sample a path and recover the velocities by the ARC RULE: between two sampled
poses, ``omega_k = (theta_{k+1} - theta_k) / Ts`` and
``v_k = |p_{k+1} - p_k| / (Ts sinc(omega_k Ts / 2))``, the arc leaving p_k that turns by
the heading difference and whose chord is as long as the one between the samples.

Untimed paths (waypoints, x-y files) are timed by :func:`speed_profile`, the fastest speed
along the path that keeps both wheels within their bounds (less a margin for the tube's
feedback) and their accelerations within a share of the acceleration limit.
"""

from __future__ import annotations

import csv
import errno
import math
import os
import stat
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from .. import limits as _limits
from .._checks import (
    FloatArray,
    as_matrix,
    as_vector,
    check_finite_scalar,
    check_positive,
    check_positive_int,
    show,
)
from ..errors import ParameterError, PathError
from .reference import CircleReference
from .robot import DifferentialDriveRobot

__all__ = [
    "SpeedLimits",
    "Trajectory",
    "circle_trajectory",
    "figure_eight_trajectory",
    "line_trajectory",
    "random_smooth_path",
    "read_regular_file",
    "speed_profile",
    "timed_trajectory",
    "trajectory_from_csv",
    "waypoint_trajectory",
]

_SAMPLE_TOLERANCE = 1e-9  # relative: t within this of k Ts is the sample k itself
_CONSTANT_TOLERANCE = 1e-12  # relative: samples this close are "equal"
_DUPLICATE_DISTANCE = 1e-6  # m: consecutive waypoints closer than this are one point
_MAX_CORNER = 150.0  # degrees: a sharper turn between two segments is a cusp
_DENSE_PER_METRE = 20  # resampling density of a waypoint spline
_DENSE_MIN = 2000
_DENSE_PER_SEGMENT = 8
_DENSE_MAX = 1_000_000
_RETRIES = 5  # times a waypoint profile is lowered by _RETRY_SCALE before giving up
_RETRY_SCALE = 0.9
SAMPLED_ACCELERATION_SLACK = 1.2  # a sampled wheel-speed step may exceed Ts a share by 20 %


def _arc_poses(start: FloatArray, speeds: FloatArray, turn_rates: FloatArray,
               ts: float) -> FloatArray:
    """Poses (N+1, 3) of the arcs from ``start``: :func:`arc_step` applied N times, by cumsum.

    The running sums add in the same order as a loop of arc_step, so the results agree to
    rounding (they are bit-identical on NumPy's sequential accumulate).
    """
    turn = turn_rates * ts
    chord = speeds * ts * np.sinc(turn / (2.0 * np.pi))  # np.sinc(x) = sin(pi x) / (pi x)
    theta = np.cumsum(np.concatenate(([start[2]], turn)))
    mid = theta[:-1] + 0.5 * turn
    x = np.cumsum(np.concatenate(([start[0]], chord * np.cos(mid))))
    y = np.cumsum(np.concatenate(([start[1]], chord * np.sin(mid))))
    return np.stack([x, y, theta], axis=-1)


def _arc_velocities(poses: FloatArray, ts: float, where: str,
                    near: Callable[[int], str] = lambda k: "") -> tuple[FloatArray, FloatArray]:
    """(v_k, omega_k) of the arc rule between consecutive poses (N+1, 3), N samples.

    ``near(k)`` adds to a refusal where sample k comes from (e.g. a file's row).

    Refuses (PathError) a step that turns by pi or more (the arc is ambiguous) and a chord
    that does not point forwards along the arc (v <= 0: reversing is not supported).
    """
    turn = np.diff(poses[:, 2])
    delta = np.diff(poses[:, :2], axis=0)
    big = np.flatnonzero(np.abs(turn) >= np.pi)
    if big.size:
        k = int(big[0])
        raise PathError(f"{where}the heading turns {turn[k]:.3g} rad between samples {k} and "
                        f"{k + 1}{near(k)} (pi or more); sample faster (smaller ts)")
    mid = poses[:-1, 2] + 0.5 * turn
    along = delta[:, 0] * np.cos(mid) + delta[:, 1] * np.sin(mid)
    chord = np.hypot(delta[:, 0], delta[:, 1])
    backward = np.flatnonzero(~(along > 1e-12 * np.maximum(chord, 1.0)))
    if backward.size:
        k = int(backward[0])
        raise PathError(
            f"{where}sample {k} (t = {k * ts:.6g} s{near(k)}) moves {along[k]:.3g} m along its "
            "heading, not forwards: reversing and standing still are not supported; keep "
            "the path moving forwards")
    speeds = chord / (ts * np.sinc(turn / (2.0 * np.pi)))
    return speeds, turn / ts


def _chord_headings(positions: FloatArray, tangent: FloatArray) -> FloatArray:
    """Headings near the tangent ones whose arcs join the sampled positions exactly.

    An arc from p_k with headings theta_k -> theta_{k+1} has its chord along their mean, so
    the positions are kept iff ``theta_k + theta_{k+1} = 2 c_k`` with c_k the chord
    directions. The tangent headings of a smooth curve break this by O(ds^2 kappa') per
    step, which would add up along the path (about 1.5 mm a lap on a 4 m figure-eight at
    Ts = 0.2 s). The solutions are ``theta_k = p_k + (-1)^k lambda``; lambda is chosen by
    least squares against the tangent headings, so theta stays within O(ds^2 kappa') of
    them with no alternation beyond the change of that error between samples.
    """
    delta = np.diff(positions, axis=0)
    mean = 0.5 * (tangent[1:] + tangent[:-1])
    chord = mean + (np.arctan2(delta[:, 1], delta[:, 0]) - mean + np.pi) % (2.0 * np.pi) - np.pi
    sign = np.where(np.arange(tangent.size) % 2 == 0, 1.0, -1.0)
    # q_k = (-1)^k p_k obeys q_{k+1} = q_k + 2 (-1)^{k+1} c_k with q_0 = 0
    particular = sign * np.concatenate(([0.0], np.cumsum(2.0 * sign[1:] * chord)))
    offset = float(np.mean(sign * (tangent - particular)))
    return particular + sign * offset


def _check_ts(ts: float) -> float:
    ts = check_positive(ts, "ts", "s")
    if ts > _limits.MAX_TIME:
        raise ParameterError(f"ts must be at most {_limits.MAX_TIME:g} s (rlmpc.limits), got "
                             f"{ts}")
    return ts


def _check_steps(steps: float, what: str) -> int:
    """N as an int in [1, MAX_STEPS], from a count that may be a float (time / ts)."""
    if not steps >= 1 or not math.isfinite(steps):
        raise ParameterError(f"{what} gives {show(steps)} samples; it needs at least 1: "
                             "lengthen it or shorten ts")
    if steps > _limits.MAX_STEPS:
        raise ParameterError(f"{what} gives {steps:.4g} samples, more than "
                             f"{_limits.MAX_STEPS:,} (rlmpc.limits.MAX_STEPS); use a larger ts "
                             "or a shorter path")
    return int(steps)


def _check_length(value: float, name: str) -> float:
    number = check_positive(value, name, "m")
    if number > _limits.MAX_LENGTH:
        raise ParameterError(f"{name} must be at most {_limits.MAX_LENGTH:g} m (rlmpc.limits), "
                             f"got {number}")
    return number


def _check_position(value: ArrayLike, name: str, size: int) -> FloatArray:
    vector = as_vector(value, name, size)
    if np.any(np.abs(vector[:2]) > _limits.MAX_LENGTH):
        raise ParameterError(f"{name} must lie within +-{_limits.MAX_LENGTH:g} m "
                             f"(rlmpc.limits), got {show(vector)}")
    return vector


def _check_index(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer >= 0, got {show(value)}")
    if not 0 <= value <= _limits.MAX_STEPS * 1_000:
        raise ParameterError(f"{name} must be an integer in [0, {_limits.MAX_STEPS * 1_000:,}]"
                             f", got {show(value)}")
    return int(value)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sampled reference: constant (v_r(k), omega_r(k)) over [k Ts, (k+1) Ts].

    Attributes:
        ts: the sample time Ts, in s.
        start: the pose q_r(0) = [x, y, theta] (m, m, rad).
        speeds: v_r(k), k = 0..N-1, in m/s; every one > 0.
        turn_rates: omega_r(k), in rad/s.
        closed: whether the path is a closed loop (a figure-eight lap, closed waypoints).
        name: a label for reports, e.g. "figure_eight".
        poses: q_r(k), k = 0..N (N+1 x 3), the exact arcs of the velocities (computed).

    Past the last sample the reference continues the last arc (v_r(N-1), omega_r(N-1)):
    :meth:`pose` and :meth:`velocities` give that extension, so a horizon may look past N.
    """

    ts: float  # s
    start: FloatArray  # (3,)
    speeds: FloatArray  # (N,) m/s
    turn_rates: FloatArray  # (N,) rad/s
    closed: bool = False
    name: str = ""
    poses: FloatArray = field(init=False, repr=False)  # (N+1, 3)

    def __post_init__(self) -> None:
        ts = _check_ts(self.ts)
        start = _check_position(self.start, "start", 3)
        speeds = as_matrix(self.speeds, "speeds", (-1,))
        turn_rates = as_matrix(self.turn_rates, "turn_rates", (-1,))
        if speeds.size != turn_rates.size:
            raise ParameterError(f"speeds and turn_rates must have one entry per sample, got "
                                 f"{speeds.size} and {turn_rates.size}; pass equal lengths")
        _check_steps(speeds.size, "speeds")
        slow = np.flatnonzero(~(speeds > 0.0))
        if slow.size:
            k = int(slow[0])
            raise ParameterError(
                f"speeds[{k}] must be > 0 m/s, got {speeds[k]}: at v = omega = 0 the error "
                "e_y is uncontrollable (and reversing is not supported); keep every speed "
                "above a small v_min")
        fast = np.flatnonzero(speeds * ts > _limits.MAX_LENGTH)
        if fast.size:
            k = int(fast[0])
            raise ParameterError(f"speeds[{k}] = {speeds[k]} m/s covers more than "
                                 f"{_limits.MAX_LENGTH:g} m (rlmpc.limits) in one sample")
        spin = np.flatnonzero(np.abs(turn_rates) > _limits.MAX_WHEEL_SPEED)
        if spin.size:
            k = int(spin[0])
            raise ParameterError(f"turn_rates[{k}] must lie within +-"
                                 f"{_limits.MAX_WHEEL_SPEED:g} rad/s (rlmpc.limits), got "
                                 f"{turn_rates[k]}")
        if not isinstance(self.closed, (bool, np.bool_)):
            raise ParameterError(f"closed must be True or False, got {show(self.closed)}")
        if not isinstance(self.name, str):
            raise ParameterError(f"name must be a string, got {show(self.name)}")
        for attribute, value in (("ts", ts), ("start", start), ("speeds", speeds),
                                 ("turn_rates", turn_rates), ("closed", bool(self.closed))):
            object.__setattr__(self, attribute, value)
        poses = _arc_poses(start, speeds, turn_rates, ts)
        if not np.all(np.isfinite(poses)):
            raise ParameterError("the poses of these speeds and turn rates overflow float64; "
                                 "use smaller values")
        for array in (start, speeds, turn_rates, poses):
            array.setflags(write=False)  # frozen: the poses stay the arcs of the velocities
        object.__setattr__(self, "poses", poses)

    @property
    def steps(self) -> int:
        """N, the number of samples."""
        return int(self.speeds.size)

    @property
    def duration(self) -> float:
        """N Ts, in s."""
        return self.steps * self.ts

    def pose(self, t: float | FloatArray) -> FloatArray:
        """[x_r, y_r, theta_r] at time t (s): shape (3,), or (k, 3) for k times.

        At t = k Ts (to 1e-9 relative) this is ``poses[k]`` exactly; between samples the
        partial arc of sample k; past N Ts the extension of the last arc.
        """
        try:
            times = np.asarray(t, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(f"t must be a time or an array of times in s, got {show(t)}"
                                 ) from None
        bad = ~(times >= 0.0) | ~np.isfinite(times)
        if np.any(bad):
            value = times[bad].flat[0] if times.ndim else times.item()
            raise ParameterError(f"t must be finite and >= 0 s, got {value}; the reference "
                                 "starts at t = 0")
        n = self.steps
        ratio = times / self.ts
        nearest = np.rint(ratio)
        on_sample = (np.abs(ratio - nearest) <= _SAMPLE_TOLERANCE * np.maximum(1.0, nearest)) \
            & (nearest <= n)
        # invariant: 0 <= index <= N-1 (clipped before the cast, so a huge t cannot overflow)
        index = np.minimum(np.floor(ratio), n - 1).astype(np.intp)
        sample = np.minimum(nearest, n).astype(np.intp)
        tau = times - index * self.ts  # in [0, Ts) inside, >= Ts on the extension
        base = self.poses[index]
        v, omega = self.speeds[index], self.turn_rates[index]
        turn = omega * tau
        chord = v * tau * np.sinc(turn / (2.0 * np.pi))
        mid = base[..., 2] + 0.5 * turn
        arc = np.stack([base[..., 0] + chord * np.cos(mid), base[..., 1] + chord * np.sin(mid),
                        base[..., 2] + turn], axis=-1)
        return np.where(on_sample[..., None], self.poses[sample], arc)

    def velocities(self, start: int, count: int) -> tuple[FloatArray, FloatArray]:
        """(v_r, omega_r) of samples start..start+count-1; samples >= N repeat the last one."""
        start = _check_index(start, "start")
        count = _check_index(count, "count")
        if count > _limits.MAX_STEPS:
            raise ParameterError(f"count must be at most {_limits.MAX_STEPS:,} "
                                 f"(rlmpc.limits.MAX_STEPS), got {count}")
        index = np.minimum(np.arange(start, start + count), self.steps - 1)
        return self.speeds[index].copy(), self.turn_rates[index].copy()

    @property
    def speed_range(self) -> tuple[float, float]:
        """(min v_r, max v_r) over the N samples, in m/s."""
        return float(np.min(self.speeds)), float(np.max(self.speeds))

    @property
    def turn_rate_range(self) -> tuple[float, float]:
        """(min omega_r, max omega_r) over the N samples, in rad/s."""
        return float(np.min(self.turn_rates)), float(np.max(self.turn_rates))

    @staticmethod
    def _equal(values: FloatArray) -> bool:
        scale = float(np.max(np.abs(values)))
        return float(np.max(values) - np.min(values)) <= _CONSTANT_TOLERANCE * scale

    @property
    def is_constant(self) -> bool:
        """Whether every v_r and every omega_r are equal (to 1e-12 relative)."""
        return self._equal(self.speeds) and self._equal(self.turn_rates)

    @property
    def speed(self) -> float:
        """v_r of a constant reference, in m/s; ParameterError if the reference varies."""
        if not self.is_constant:
            low, high = self.speed_range
            raise ParameterError(f"the reference {self.name or 'trajectory'} varies (v_r in "
                                 f"[{low:.4g}, {high:.4g}] m/s); use velocities() or "
                                 "speed_range")
        return float(self.speeds[0])

    @property
    def turn_rate(self) -> float:
        """omega_r of a constant reference, in rad/s; ParameterError if the reference varies."""
        if not self.is_constant:
            low, high = self.turn_rate_range
            raise ParameterError(f"the reference {self.name or 'trajectory'} varies (omega_r "
                                 f"in [{low:.4g}, {high:.4g}] rad/s); use velocities() or "
                                 "turn_rate_range")
        return float(self.turn_rates[0])


def circle_trajectory(circle: CircleReference, ts: float, steps: int) -> Trajectory:
    """The circle sampled every ``ts`` for ``steps`` samples; poses equal ``circle.pose(k ts)``.

    A circle at constant speed is one arc, so the velocities are constant and the partial
    arcs between samples lie on the circle too.
    """
    if not isinstance(circle, CircleReference):
        raise ParameterError(f"circle must be a CircleReference, got {show(circle)}")
    ts = _check_ts(ts)
    steps = check_positive_int(steps, "steps", _limits.MAX_STEPS)
    return Trajectory(ts=ts, start=circle.pose(0.0), speeds=np.full(steps, circle.speed),
                      turn_rates=np.full(steps, circle.turn_rate), name="circle")


def line_trajectory(length: float, speed: float, ts: float,
                    start: ArrayLike = (0.0, 0.0, 0.0)) -> Trajectory:
    """A straight line from ``start`` along its heading at constant ``speed`` (m/s).

    N = round(length / (speed ts)) >= 1 samples, all at ``speed``: the line is as long as
    asked to within half a sample.
    """
    length = _check_length(length, "length")
    speed = check_positive(speed, "speed", "m/s")
    ts = _check_ts(ts)
    pose = _check_position(start, "start", 3)
    steps = _check_steps(max(1.0, round(length / (speed * ts))), f"length {length} m at "
                         f"{speed} m/s")
    return Trajectory(ts=ts, start=pose, speeds=np.full(steps, speed),
                      turn_rates=np.zeros(steps), name="line")


def figure_eight_trajectory(size: float, period: float, ts: float, laps: int = 1,
                            center: ArrayLike = (0.0, 0.0)) -> Trajectory:
    """A lemniscate of Gerono run ``laps`` times, one lap per ``period`` seconds.

    With phi = 2 pi t / T and a = size / 2 (``size`` is the total width, m):

    .. math::

        x = c_x + a \\sin\\phi, \\qquad y = c_y + \\tfrac{a}{2} \\sin 2\\phi, \\qquad
        v = a \\dot\\phi \\sqrt{\\cos^2\\phi + \\cos^2 2\\phi}
          \\in [\\tfrac{\\sqrt 7}{4}, \\sqrt 2]\\, a \\dot\\phi,

    so the speed never vanishes. The analytic poses (heading atan2(y', x'), unwrapped) are
    sampled at t_k = k Ts, N = round(laps T / Ts), and the velocities follow by the arc rule.
    The heading turns back over a lap (one lobe left, one right): theta_N = theta_0.
    """
    size = _check_length(size, "size")
    period = check_positive(period, "period", "s")
    ts = _check_ts(ts)
    laps = check_positive_int(laps, "laps", _limits.MAX_STEPS)
    middle = _check_position(center, "center", 2)
    if period < 8.0 * ts:
        raise ParameterError(f"period must be at least 8 ts = {8 * ts:.4g} s to sample the "
                             f"figure-eight's turns, got {period}; lengthen it or shorten ts")
    steps = _check_steps(round(laps * period / ts), f"{laps} laps of {period} s")
    a = 0.5 * size
    phi = 2.0 * np.pi * np.arange(steps + 1) * (ts / period)
    heading = np.unwrap(np.arctan2(np.cos(2.0 * phi), np.cos(phi)))  # atan2(y', x'), phi' > 0
    positions = np.stack([middle[0] + a * np.sin(phi), middle[1] + 0.5 * a * np.sin(2.0 * phi)],
                         axis=-1)
    poses = np.column_stack([positions, _chord_headings(positions, heading)])
    speeds, turn_rates = _arc_velocities(poses, ts, "figure-eight: ")
    return Trajectory(ts=ts, start=poses[0], speeds=speeds, turn_rates=turn_rates, closed=True,
                      name="figure_eight")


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
        start_speed: m/s at the first point; None = min_speed.
        end_speed: m/s at the last point of an open path; None = min_speed.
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
            speed = check_positive(value, name, "m/s")
            if speed < minimum or (self.max_speed is not None and speed > self.max_speed):
                raise ParameterError(f"{name} must lie in [min_speed, max_speed] = [{minimum}, "
                                     f"{self.max_speed}] m/s, got {speed}")
            object.__setattr__(self, name, speed)
        gains = self._gains
        straight = minimum * gains
        if np.any(straight > high) or np.any(straight < low):
            raise ParameterError(
                f"min_speed {minimum} m/s needs wheel speeds {show(straight.round(4))} rad/s "
                f"even straight ahead, outside [{low:.4g}, {high:.4g}] (bounds less margin); "
                "lower min_speed or widen the bounds")

    @property
    def _gains(self) -> FloatArray:
        """[1 / (r (1 - i_l)), 1 / (r (1 - i_r))]: w = gain (v -+ omega h/2)."""
        return 1.0 / (self.robot.wheel_radius * (1.0 - self.robot.nominal_slip))

    @property
    def _band(self) -> tuple[float, float]:
        """The wheel speeds a profile may use: the bounds less the margin at both ends."""
        return (self.wheel_speed_bounds[0] + self.wheel_margin,
                self.wheel_speed_bounds[1] - self.wheel_margin)

    @property
    def _profile_acceleration(self) -> float | None:
        """The share of the wheel acceleration limit the profile may use, rad/s^2."""
        if self.wheel_acceleration_limit is None:
            return None
        return self.acceleration_share * self.wheel_acceleration_limit

    def _smallest_radius(self, turn_sign: float) -> float:
        """The tightest turn radius (m) to the side ``turn_sign`` within the band at min_speed.

        Turning left (kappa > 0) the right wheel is outer and must stay <= the high bound,
        the left is inner and must stay >= the low bound; mirrored to the right.
        """
        low, high = self._band
        g_l, g_r = self._gains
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
    gains = limits._gains
    factor = (1.0 + np.outer(kappa, sides) * half) * gains
    rate = np.outer(slope, sides) * half * gains
    return factor, rate


def speed_profile(curvature: FloatArray, ds: float, limits: SpeedLimits,
                  closed: bool = False) -> FloatArray:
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
    at ``start_speed`` and ends at ``end_speed``; a closed one (its last grid point is its
    first again) is periodic.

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
    low, high = limits._band
    with np.errstate(divide="ignore", invalid="ignore"):
        # per wheel, v f in [low, high]: v <= high/f if f > 0, v <= low/f if f < 0
        upper = np.where(factor > 0, high / factor, np.where(factor < 0, low / factor, np.inf))
        lower = np.where(factor > 0, low / factor, np.where(factor < 0, high / factor, -np.inf))
    cap = np.min(upper, axis=1)
    floor = np.maximum(np.max(lower, axis=1), limits.min_speed)
    if limits.max_speed is not None:
        cap = np.minimum(cap, limits.max_speed)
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
    share = limits._profile_acceleration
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
        smallest = limits._smallest_radius(sign)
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
    below = np.flatnonzero(speeds < floor * (1.0 - 1e-9))
    if below.size:
        i = int(below[0])
        raise PathError(
            f"at s = {i * ds:.4g} m (grid point {i}) the profile must slow to "
            f"{speeds[i]:.4g} m/s, below the {floor[i]:.4g} m/s its wheel band needs "
            f"([{low:.4g}, {high:.4g}] rad/s); widen the bounds or raise the accelerations")
    return speeds


def _passes(cap: FloatArray, factor: FloatArray, rate: FloatArray, ds: float,
            limits: SpeedLimits, closed: bool) -> FloatArray:
    """Forward (acceleration) and backward (deceleration) passes below ``cap``.

    Invariant after the passes: v <= cap, and each step keeps v_{i+1}^2 <= v_i^2 + 2 a ds
    forwards and v_i^2 <= v_{i+1}^2 + 2 d ds backwards with the allowed a, d at both ends.
    """
    n = cap.size
    path_limit = limits.max_acceleration
    share = limits._profile_acceleration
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


def _check_points(points: ArrayLike, closed: bool, where: str = "",
                  rows: list[int] | None = None) -> FloatArray:
    """Waypoints as a finite (n, 2) array with no duplicate and no cusp (PathError if not).

    A closed path given with its first point repeated at the end loses the repeat.
    """
    def name(j: int) -> str:
        return f"point {j}" + (f" (row {rows[j]})" if rows is not None else "")

    if isinstance(points, (str, bytes, bytearray)):
        raise PathError(f"{where}points must be numbers, got the text {show(points)}")
    try:
        array = np.array(points, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise PathError(f"{where}points must be an (n, 2) array of numbers, got "
                        f"{show(points)}") from None
    if array.ndim != 2 or array.shape[1] != 2:
        raise PathError(f"{where}points must have shape (n, 2) (x, y in m), got shape "
                        f"{array.shape}")
    if array.shape[0] > _limits.MAX_PATH_POINTS:
        raise PathError(f"{where}a path has at most {_limits.MAX_PATH_POINTS:,} points "
                        f"(rlmpc.limits.MAX_PATH_POINTS), got {array.shape[0]:,}; thin it out")
    if array.shape[0] < 2:
        raise PathError(f"{where}a path needs at least 2 points, got {array.shape[0]}")
    bad = np.flatnonzero(~np.all(np.isfinite(array), axis=1))
    if bad.size:
        j = int(bad[0])
        raise PathError(f"{where}{name(j)} is not finite: {show(array[j])}; give finite x, y")
    far = np.flatnonzero(np.any(np.abs(array) > _limits.MAX_LENGTH, axis=1))
    if far.size:
        j = int(far[0])
        raise PathError(f"{where}{name(j)} at {show(array[j])} lies beyond +-"
                        f"{_limits.MAX_LENGTH:g} m (rlmpc.limits.MAX_LENGTH)")
    if closed and array.shape[0] > 2 and np.hypot(*(array[-1] - array[0])) < _DUPLICATE_DISTANCE:
        array = array[:-1]  # the loop's closing repeat of point 0
    segments = np.diff(array, axis=0)
    lengths = np.hypot(segments[:, 0], segments[:, 1])
    same = np.flatnonzero(lengths < _DUPLICATE_DISTANCE)
    if same.size:
        j = int(same[0])
        raise PathError(f"{where}{name(j)} and {name(j + 1)} are the same point "
                        f"{show(array[j].round(6))} (closer than {_DUPLICATE_DISTANCE:g} m); "
                        "remove one")
    if closed:
        if array.shape[0] < 3:
            raise PathError(f"{where}a closed path needs at least 3 distinct points, got "
                            f"{array.shape[0]}")
        segments = np.vstack([segments, array[0] - array[-1]])
        if np.hypot(*segments[-1]) < _DUPLICATE_DISTANCE:
            raise PathError(f"{where}the closing segment from {name(len(array) - 1)} back to "
                            "point 0 is shorter than 1e-06 m; remove the duplicate")
        before, after = np.roll(segments, 1, axis=0), segments  # corner j: segment j-1 -> j
        corners = np.arange(array.shape[0])
    else:
        before, after = segments[:-1], segments[1:]
        corners = np.arange(1, array.shape[0] - 1)
    turn = np.degrees(np.abs(np.arctan2(before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0],
                                        np.sum(before * after, axis=1))))
    sharp = np.flatnonzero(turn > _MAX_CORNER)
    if sharp.size:
        c = int(sharp[0])
        j = int(corners[c])
        raise PathError(
            f"{where}at {name(j)} {show(array[j].round(6))} the path turns {turn[c]:.1f} "
            f"degrees (more than {_MAX_CORNER:g}: a reversal or cusp a forward-only robot "
            "cannot follow); add intermediate points to round the corner")
    return array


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
    share = limits._profile_acceleration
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


def _spline_trajectory(array: FloatArray, ts: float, limits: SpeedLimits, closed: bool,
                       where: str, name: str) -> Trajectory:
    """The timed, sampled trajectory along the cubic spline through checked waypoints."""
    segments = np.diff(np.vstack([array, array[:1]]) if closed else array, axis=0)
    knots = np.concatenate(([0.0], np.cumsum(np.hypot(segments[:, 0], segments[:, 1]))))
    if closed:
        spline = CubicSpline(knots, np.vstack([array, array[:1]]), bc_type="periodic", axis=0)
    else:  # two points: the natural spline is the straight segment
        spline = CubicSpline(knots, array, bc_type="natural", axis=0)
    total = float(knots[-1])
    count = int(min(max(_DENSE_MIN, math.ceil(_DENSE_PER_METRE * total),
                        _DENSE_PER_SEGMENT * segments.shape[0]), _DENSE_MAX))
    u_dense = np.linspace(0.0, total, count)
    d1 = spline(u_dense, 1)
    rate = np.hypot(d1[:, 0], d1[:, 1])  # ds/du
    if not np.all(rate > 1e-9):
        j = int(np.searchsorted(knots, u_dense[np.argmin(rate)]))
        raise PathError(f"{where}the spline stalls near point {j}; spread the points there")
    s_dense = np.concatenate(([0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(u_dense))))
    length = float(s_dense[-1])
    s_grid = np.linspace(0.0, length, count)
    ds = length / (count - 1)
    u_grid = np.interp(s_grid, s_dense, u_dense)
    d1, d2 = spline(u_grid, 1), spline(u_grid, 2)
    speed2 = d1[:, 0] ** 2 + d1[:, 1] ** 2
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed2 ** 1.5
    heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
    profile = speed_profile(kappa, ds, limits, closed)
    reason = ""
    for attempt in range(_RETRIES + 1):
        # invariant: profile >= min_speed > 0, so the time t(s) is finite and increasing
        times = np.concatenate(([0.0], np.cumsum(0.5 * ds * (1.0 / profile[1:]
                                                             + 1.0 / profile[:-1]))))
        duration = float(times[-1])
        steps = _check_steps(math.floor(duration / ts + 1e-9), f"{where}the path "
                             f"({length:.4g} m in {duration:.4g} s)")
        # a closed lap ends where it starts: its last sample is stretched onto s = L
        scale = duration / (steps * ts) if closed else 1.0
        s_k = np.interp(np.arange(steps + 1) * (ts * scale), times, s_grid)
        u_k = np.interp(s_k, s_grid, u_grid)
        tangent = spline(u_k, 1)
        rough = np.interp(s_k, s_grid, heading)
        exact = np.arctan2(tangent[:, 1], tangent[:, 0])
        theta = rough + (exact - rough + np.pi) % (2.0 * np.pi) - np.pi  # nearest branch
        positions = spline(u_k)
        poses = np.column_stack([positions, _chord_headings(positions, theta)])
        speeds, turn_rates = _arc_velocities(poses, ts, where)
        reason = _sampled_violation(speeds, turn_rates, ts, limits, closed)
        if not reason:
            return Trajectory(ts=ts, start=poses[0], speeds=speeds, turn_rates=turn_rates,
                              closed=closed, name=name)
        profile = np.maximum(profile * _RETRY_SCALE, limits.min_speed)
    raise PathError(f"{where}even {_RETRY_SCALE ** _RETRIES:.2f} of the speed profile breaks "
                    f"the limits when sampled every {ts} s: {reason}; shorten ts or smooth "
                    "the path")


def waypoint_trajectory(points: ArrayLike, ts: float, limits: SpeedLimits,
                        closed: bool = False) -> Trajectory:
    """A trajectory along a smooth curve through ``points`` (n x 2, m), timed by the limits.

    The curve is a cubic spline on the cumulative chord length ("natural" ends when open,
    "periodic" when closed; two points give the straight segment), resampled densely
    (20 points per metre, at least 2000) for its arc length s, heading theta(s) (unwrapped)
    and curvature kappa(s). :func:`speed_profile` gives v(s), the time is
    ``t(s) = int ds / v`` (trapezoid), and the poses at t_k = k Ts give the velocities by
    the arc rule. The sampled feedforward is checked against the limits (wheel speeds
    within the bounds less half the margin, wheel-speed steps within 1.2 Ts share a_max);
    a profile that breaks them when sampled is lowered by 0.9 and retried, up to 5 times.
    An open path ends at its last point (N = floor(total time / Ts)); a closed lap ends
    exactly at its start.

    Raises:
        PathError: fewer than 2 points, non-finite or duplicate points, a cusp (a turn of
            more than 150 degrees between segments), a turn too tight for the robot, or a
            path whose sampled feedforward breaks the limits.
    """
    if not isinstance(limits, SpeedLimits):
        raise ParameterError(f"limits must be a SpeedLimits, got {show(limits)}")
    ts = _check_ts(ts)
    array = _check_points(points, bool(closed))
    return _spline_trajectory(array, ts, limits, bool(closed), "", "waypoints")


_FILE_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
               (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
               (stat.S_ISSOCK, "a socket"))


def _not_regular(mode: int) -> str:
    """"" for a regular file, else what the file is (e.g. "a FIFO (named pipe)")."""
    if stat.S_ISREG(mode):
        return ""
    return next((kind for test, kind in _FILE_KINDS if test(mode)), "not a regular file")


def read_regular_file(path: str | os.PathLike[str], limit: int) -> bytes:
    """At most ``limit + 1`` bytes of the regular file ``path``, read without blocking.

    Only a regular file is read: a FIFO, a device (``/dev/zero``), a directory or a socket
    is refused before anything is read, by ``os.stat`` and again by ``fstat`` on the open
    descriptor (opened with ``O_NONBLOCK``, so that a FIFO swapped in between cannot make
    ``open`` wait for a writer). The caller compares the length with ``limit``.

    Raises:
        OSError: the file cannot be opened or read (a symlink loop is ``ELOOP``), or is not
            a regular file (``strerror`` says what it is).
    """
    kind = _not_regular(os.stat(path).st_mode)
    if kind:
        raise OSError(0, f"it is {kind}, not a regular file")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) \
        | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    descriptor = os.open(path, flags)
    try:
        kind = _not_regular(os.fstat(descriptor).st_mode)
        if kind:
            raise OSError(0, f"it is {kind}, not a regular file")
        chunks: list[bytes] = []
        left = limit + 1  # never more, even if the file grows while it is read
        while left > 0:
            chunk = os.read(descriptor, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        return b"".join(chunks)
    finally:
        os.close(descriptor)


def _os_reason(error: OSError) -> str:
    """Why a file cannot be read, in words (a symlink loop named as such)."""
    if error.errno == errno.ELOOP:
        return "a symlink loop (too many levels of symbolic links)"
    return error.strerror or type(error).__name__


def _read_rows(path: str | os.PathLike[str]) -> tuple[str, list[list[float]], list[int]]:
    """(the file's name, its numeric rows, their 1-based line numbers); header optional.

    Invariant: the work is bounded before anything is parsed: only a regular file is read
    (:func:`read_regular_file`), at most ``MAX_PATH_FILE_BYTES`` bytes, with no NUL byte,
    at most ``MAX_PATH_FILE_ROWS`` lines of at most ``MAX_PATH_LINE_CHARACTERS`` characters
    each, and the CSV reader sees one line at a time (a quote cannot join lines into one
    field). Every refusal is a one-line PathError naming the file and, past the open, the row.
    """
    try:
        text_name = os.fspath(path)
    except TypeError:
        raise PathError(f"path must be a file name, got {show(path)}") from None
    if isinstance(text_name, bytes):
        text_name = os.fsdecode(text_name)
    # a long name is cut so that the message stays one short line
    plain = len(text_name) <= 200 and text_name.isprintable()
    where = f"{text_name if plain else show(text_name, 200)}: "
    try:
        raw = read_regular_file(path, _limits.MAX_PATH_FILE_BYTES)
    except (OSError, ValueError) as e:
        reason = _os_reason(e) if isinstance(e, OSError) else "the name holds a NUL character"
        raise PathError(f"{where}cannot read the path file: {reason}; give a regular CSV file "
                        "of x, y or t, x, y, theta rows") from None
    if len(raw) > _limits.MAX_PATH_FILE_BYTES:
        raise PathError(f"{where}the file has more than "
                        f"{_limits.format_bytes(_limits.MAX_PATH_FILE_BYTES)} "
                        "(rlmpc.limits.MAX_PATH_FILE_BYTES); thin the path out")
    nul = raw.find(b"\0")
    if nul >= 0:
        row = raw.count(b"\n", 0, nul) + 1
        raise PathError(f"{where}row {row} holds a NUL byte (at byte "
                        f"{nul:,}): not a text file; give a UTF-8 CSV of x, y or t, x, y, theta")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        row = raw.count(b"\n", 0, e.start) + 1
        raise PathError(f"{where}row {row} is not UTF-8 (byte "
                        f"{e.start:,}); give a UTF-8 CSV of x, y or t, x, y, theta") from None
    del raw
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    breaks = text.count("\n", 0, len(text) - 1)  # a last line break ends the last line
    if breaks >= _limits.MAX_PATH_FILE_ROWS:
        raise PathError(f"{where}row {_limits.MAX_PATH_FILE_ROWS + 1:,}: the file has "
                        f"{breaks + 1:,} lines, more than {_limits.MAX_PATH_FILE_ROWS:,} "
                        "(rlmpc.limits.MAX_PATH_FILE_ROWS); thin the path out")
    rows: list[list[float]] = []
    lines: list[int] = []
    width = 0
    for line, content in enumerate(text.split("\n"), start=1):
        if len(content) > _limits.MAX_PATH_LINE_CHARACTERS:
            raise PathError(f"{where}row {line} has {len(content):,} characters, more than "
                            f"{_limits.MAX_PATH_LINE_CHARACTERS:,} "
                            "(rlmpc.limits.MAX_PATH_LINE_CHARACTERS); a row holds 2 or 4 "
                            "numbers")
        try:
            cells = [cell.strip() for cell in next(csv.reader([content]), [])]
        except csv.Error as e:
            raise PathError(f"{where}row {line} is not CSV ({show(str(e))}); give numbers "
                            "separated by commas") from None
        if not any(cells) or cells[0].startswith("#"):
            continue
        try:
            numbers = [float(cell) for cell in cells]
        except ValueError:
            if not rows and not lines and width == 0:
                width = -len(cells)  # the header: it sets the column count, once
                continue
            bad = next(c for c in cells if not _is_number(c))
            raise PathError(f"{where}row {line} has the non-numeric cell {show(bad)}; give "
                            "numbers (only the first row may be a header)") from None
        expected = abs(width) if width else len(cells)
        if len(cells) != expected or expected not in (2, 4):
            raise PathError(f"{where}row {line} has {len(cells)} columns; a path file has 2 "
                            "(x, y) or 4 (t, x, y, theta) in every row")
        width = expected
        if not all(math.isfinite(x) for x in numbers):
            raise PathError(f"{where}row {line} is not finite: {show(cells)}; give finite "
                            "numbers")
        rows.append(numbers)
        lines.append(line)
    if len(rows) < 2:
        raise PathError(f"{where}a path file needs at least 2 rows of numbers, got {len(rows)}")
    return where, rows, lines


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def trajectory_from_csv(path: str | os.PathLike[str], ts: float, limits: SpeedLimits,
                        closed: bool = False) -> Trajectory:
    """A trajectory from a CSV file: timed (t, x, y, theta) or untimed (x, y) rows.

    An optional header row comes first. A timed file is resampled at t_0 + k Ts by cubic
    splines of x, y and theta (unwrapped) in t, and the velocities follow by the arc rule;
    its samples must move forwards and respect the limits (a timed file is not re-timed).
    An untimed file is a list of waypoints for :func:`waypoint_trajectory`. Only a regular
    file is read (never a FIFO or a device, and without blocking), of at most
    ``rlmpc.limits.MAX_PATH_FILE_BYTES`` bytes and ``MAX_PATH_FILE_ROWS`` lines of at most
    ``MAX_PATH_LINE_CHARACTERS`` characters, with no NUL byte; all checked before parsing.

    Raises:
        PathError: a missing, unreadable or non-regular file, a symlink loop, a file past a
            size limit, a non-numeric cell, a wrong column count, non-increasing times, a
            sample that reverses, or a path that cannot be tracked; one line naming the file
            and the row.
    """
    if not isinstance(limits, SpeedLimits):
        raise ParameterError(f"limits must be a SpeedLimits, got {show(limits)}")
    ts = _check_ts(ts)
    where, rows, lines = _read_rows(path)
    data = np.array(rows)
    label = os.path.splitext(os.path.basename(where[:-2]))[0]

    def row(j: int) -> str:
        return f"row {lines[j]}"

    try:
        if data.shape[1] == 2:
            array = _check_points(data, bool(closed), where, lines)
            return _spline_trajectory(array, ts, limits, bool(closed), where, label)
        return _timed(data[:, 0], data[:, 1:], ts, limits, bool(closed), where, row, label,
                      "slow the file's timing down or give x, y rows to be timed")
    except ParameterError as e:  # e.g. from the speed profile: every refusal names the file
        if str(e).startswith(where):
            raise
        raise PathError(f"{where}{e}") from None


def timed_trajectory(times: ArrayLike, poses: ArrayLike, ts: float, limits: SpeedLimits,
                     closed: bool = False, name: str = "timed") -> Trajectory:
    """A trajectory through timed poses (t_j; x_j, y_j, theta_j), e.g. a stamped path.

    The poses are resampled at t_0 + k Ts by cubic splines of x, y and theta (unwrapped) in
    t, and the velocities follow by the arc rule, so poses given exactly at t_0 + k Ts are
    reproduced to rounding. The samples must move forwards and respect ``limits`` (a timed
    path is not re-timed).

    Raises:
        PathError: times that do not increase, poses that are not finite or lie beyond
            ``rlmpc.limits.MAX_LENGTH``, a sample that reverses, or a timing that breaks the
            limits; one line naming the pose.
    """
    if not isinstance(limits, SpeedLimits):
        raise ParameterError(f"limits must be a SpeedLimits, got {show(limits)}")
    ts = _check_ts(ts)
    t = as_matrix(times, "times", (-1,))
    states = as_matrix(poses, "poses", (-1, 3))
    if t.size != states.shape[0] or t.size < 2:
        raise PathError(f"a timed path needs one time per pose and at least 2 poses, got "
                        f"{t.size} times and {states.shape[0]} poses")

    def pose(j: int) -> str:
        return f"pose {j}"

    return _timed(t, states, ts, limits, bool(closed), "", pose, name,
                  "slow the path's timing down or send it without times to be timed")


def _timed(t: FloatArray, states: FloatArray, ts: float, limits: SpeedLimits, closed: bool,
           where: str, label: Callable[[int], str], name: str, remedy: str) -> Trajectory:
    """:func:`timed_trajectory` with refusals that name ``where`` and ``label(j)``."""
    bad = np.flatnonzero(~np.isfinite(t) | ~np.all(np.isfinite(states), axis=1))
    if bad.size:
        raise PathError(f"{where}{label(int(bad[0]))} is not finite")
    back = np.flatnonzero(np.diff(t) <= 0.0)
    if back.size:
        j = int(back[0]) + 1
        raise PathError(f"{where}{label(j)} has time {t[j]!r} s, not after the previous "
                        f"{t[j - 1]!r} s; times must increase")
    far = np.flatnonzero(np.any(np.abs(states[:, :2]) > _limits.MAX_LENGTH, axis=1))
    if far.size:
        raise PathError(f"{where}{label(int(far[0]))} lies beyond +-{_limits.MAX_LENGTH:g} m "
                        "(rlmpc.limits.MAX_LENGTH)")
    steps = _check_steps(math.floor((t[-1] - t[0]) / ts + 1e-9),
                         f"{where}the path's {t[-1] - t[0]:.4g} s at ts = {ts} s")
    unwrapped = np.column_stack([states[:, :2], np.unwrap(states[:, 2])])
    spline = CubicSpline(t, unwrapped, axis=0)
    sample_times = t[0] + np.arange(steps + 1) * ts
    poses = spline(sample_times)

    def near(k: int) -> str:  # the pose where sample k starts
        j = int(np.clip(np.searchsorted(t, sample_times[k], side="right") - 1, 0, t.size - 1))
        return f", {label(j)}"

    speeds, turn_rates = _arc_velocities(poses, ts, where, near)
    reason = _sampled_violation(speeds, turn_rates, ts, limits, closed)
    if reason:
        raise PathError(f"{where}the timing breaks the limits: {reason}; {remedy}")
    return Trajectory(ts=ts, start=poses[0], speeds=speeds, turn_rates=turn_rates,
                      closed=closed, name=name)


def random_smooth_path(seed: int, points: int = 8, step: float = 2.0,
                       max_turn: float = 1.0) -> FloatArray:
    """Seeded random waypoints (points x 2, m) for tests and campaigns.

    From p_0 = (0, 0) and psi_0 = 0: ``p_{j+1} = p_j + step (cos psi_j, sin psi_j)``,
    ``psi_{j+1} = psi_j + U(-max_turn, max_turn)``, drawn with
    ``np.random.default_rng(seed)``: the same seed gives the same path.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) \
            or not 0 <= seed <= _limits.MAX_SEED:
        raise ParameterError(f"seed must be an integer in [0, 2**64 - 1], got {show(seed)}")
    points = check_positive_int(points, "points", _limits.MAX_PATH_POINTS)
    if points < 2:
        raise ParameterError(f"points must be >= 2 for a path, got {points}")
    step = _check_length(step, "step")
    max_turn = check_finite_scalar(max_turn, "max_turn")
    if not 0.0 <= max_turn <= np.pi:
        raise ParameterError(f"max_turn must lie in [0, pi] rad, got {max_turn}")
    rng = np.random.default_rng(int(seed))
    turns = rng.uniform(-max_turn, max_turn, size=points - 2)
    psi = np.concatenate(([0.0], np.cumsum(turns)))
    moves = step * np.column_stack([np.cos(psi), np.sin(psi)])
    return np.vstack([np.zeros((1, 2)), np.cumsum(moves, axis=0)])
