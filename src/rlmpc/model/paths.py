"""The path builders: circles, lines, figure-eights, waypoints, timed poses, random paths.

Each returns a sampled :class:`~rlmpc.model.trajectory.Trajectory`. The builders sample a
path and recover the velocities by the ARC RULE: between two sampled poses,
``omega_k = (theta_{k+1} - theta_k) / Ts`` and
``v_k = |p_{k+1} - p_k| / (Ts sinc(omega_k Ts / 2))``, the arc leaving p_k that turns by
the heading difference and whose chord is as long as the one between the samples.

Untimed paths (waypoints) are timed by :func:`rlmpc.model.profile.speed_profile`; timed
poses are resampled and must respect the limits as they are.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from .. import limits as _limits
from .._checks import (
    FloatArray,
    as_matrix,
    check_finite_scalar,
    check_positive,
    check_positive_int,
    show,
)
from ..errors import ParameterError, PathError
from .profile import SpeedLimits, _sampled_violation, speed_profile
from .reference import CircleReference
from .trajectory import Trajectory, _check_length, _check_position, _check_steps, _check_ts

__all__ = [
    "PathGeometry",
    "circle_trajectory",
    "figure_eight_trajectory",
    "line_trajectory",
    "random_smooth_path",
    "time_geometry",
    "timed_trajectory",
    "waypoint_geometry",
    "waypoint_trajectory",
]

_DUPLICATE_DISTANCE = 1e-6  # m: consecutive waypoints closer than this are one point
_MAX_CORNER = 150.0  # degrees: a sharper turn between two segments is a cusp
_DENSE_PER_METRE = 20  # resampling density of a waypoint spline
_DENSE_MIN = 2000
_DENSE_PER_SEGMENT = 8
_DENSE_MAX = 1_000_000
_RETRIES = 5  # times a waypoint profile is lowered by _RETRY_SCALE before giving up
_RETRY_SCALE = 0.9
_REST_FRACTION = 0.05  # of a sample: a path ending at rest drops a last part this short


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


def _profile_times(profile: FloatArray, ds: float, min_speed: float) -> FloatArray:
    """t(s_i) of a profile on the grid s_i = i ds, from t(0) = 0: each step takes
    ``ds (1/v_i + 1/v_{i+1}) / 2`` (trapezoid in 1/v) where both speeds are at least
    min_speed, and ``2 ds / (v_i + v_{i+1})`` (exact at constant acceleration, finite from
    or to rest) on a ramp.

    Invariant: every step has v_i + v_{i+1} > 0 (a profile rests at most at its ends and
    moves in between), so t is finite and increasing.
    """
    left, right = profile[:-1], profile[1:]
    fast = np.minimum(left, right) >= min_speed
    with np.errstate(divide="ignore"):
        step = np.where(fast, 0.5 * ds * (1.0 / left + 1.0 / right),
                        2.0 * ds / (left + right))
    return np.concatenate(([0.0], np.cumsum(step)))


@dataclass(frozen=True, eq=False)
class PathGeometry:
    """A waypoint spline on its dense arc-length grid s_i = i ds, i = 0..n-1 (the untimed
    path a profile times): the spline's parameter u(s_i), curvature kappa(s_i) and heading
    theta(s_i) (unwrapped). From :func:`waypoint_geometry`."""

    spline: CubicSpline
    s_grid: FloatArray
    u_grid: FloatArray
    kappa: FloatArray
    heading: FloatArray
    ds: float
    closed: bool

    @property
    def length(self) -> float:
        """The arc length L, m."""
        return float(self.s_grid[-1])


def _geometry(array: FloatArray, closed: bool, where: str) -> PathGeometry:
    """The dense grid of the cubic spline through checked waypoints."""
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
    return PathGeometry(spline, s_grid, u_grid, kappa, heading, ds, closed)


def _time_grid(geometry: PathGeometry, first: int, ts: float, limits: SpeedLimits,
               where: str, name: str, caps: FloatArray | None = None
               ) -> tuple[Trajectory, FloatArray]:
    """(the trajectory timed by ``limits`` along the grid from point ``first`` on, the arc
    length s_k of each of its samples from s = 0 of the path); ``caps`` (one per point from
    ``first``) further cap the profile (:func:`~rlmpc.model.profile.speed_profile`)."""
    closed = geometry.closed and first == 0
    s_grid = geometry.s_grid[first:] - geometry.s_grid[first]
    u_grid, heading, ds = geometry.u_grid[first:], geometry.heading[first:], geometry.ds
    spline = geometry.spline
    length = float(s_grid[-1])
    profile = speed_profile(geometry.kappa[first:], ds, limits, closed, caps)
    to_rest = not closed and limits.end_speed is not None and limits.end_speed < limits.min_speed
    reason = ""
    for attempt in range(_RETRIES + 1):
        times = _profile_times(profile, ds, limits.min_speed)
        duration = float(times[-1])
        # to rest: the last sample reaches the end (a final part under _REST_FRACTION of a
        # sample is dropped) and the samples after it hold the last point
        samples = (math.ceil(duration / ts - _REST_FRACTION) if to_rest
                   else math.floor(duration / ts + 1e-9))
        steps = _check_steps(samples, f"{where}the path ({length:.4g} m in {duration:.4g} s)")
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
            return (Trajectory(ts=ts, start=poses[0], speeds=speeds, turn_rates=turn_rates,
                               closed=closed, name=name), s_k + geometry.s_grid[first])
        # lowered, but never below min_speed where it was above (the ramps scale down too)
        profile = np.maximum(profile * _RETRY_SCALE, np.minimum(profile, limits.min_speed))
    raise PathError(f"{where}even {_RETRY_SCALE ** _RETRIES:.2f} of the speed profile breaks "
                    f"the limits when sampled every {ts} s: {reason}; shorten ts or smooth "
                    "the path")


def _spline_trajectory(array: FloatArray, ts: float, limits: SpeedLimits, closed: bool,
                       where: str, name: str) -> Trajectory:
    """The timed, sampled trajectory along the cubic spline through checked waypoints."""
    return _time_grid(_geometry(array, closed, where), 0, ts, limits, where, name)[0]


def waypoint_geometry(points: ArrayLike, closed: bool = False) -> PathGeometry:
    """The spline through ``points`` on its dense arc-length grid, untimed (the first half
    of :func:`waypoint_trajectory`; the same refusals)."""
    return _geometry(_check_points(points, bool(closed)), bool(closed), "")


def time_geometry(geometry: PathGeometry, ts: float, limits: SpeedLimits, start: float = 0.0,
                  caps: ArrayLike | None = None, name: str = "waypoints"
                  ) -> tuple[Trajectory, FloatArray]:
    """(the trajectory along ``geometry`` from arc length ``start`` (m, rounded to the grid
    point at or before it) to its end, timed by ``limits``, the arc length s_k of each of
    its samples along the whole path). ``caps`` (m/s, one per grid point from there on, at
    least min_speed) lower the profile's speed cap point by point. From ``start = 0``
    without caps this is :func:`waypoint_trajectory` of the same points.

    Raises:
        ParameterError: not a PathGeometry, a start outside [0, L), caps of the wrong size
            or below min_speed.
        PathError: as :func:`waypoint_trajectory`.
    """
    if not isinstance(geometry, PathGeometry):
        raise ParameterError(f"geometry must be a PathGeometry, got {show(geometry)}")
    if not isinstance(limits, SpeedLimits):
        raise ParameterError(f"limits must be a SpeedLimits, got {show(limits)}")
    ts = _check_ts(ts)
    start = check_finite_scalar(start, "start")
    if not 0.0 <= start < geometry.length:
        raise ParameterError(f"start must lie in [0, {geometry.length:.6g}) m (the path's "
                             f"length), got {start}")
    first = min(int(start / geometry.ds + 1e-9), geometry.s_grid.size - 2)
    grid = None
    if caps is not None:
        grid = as_matrix(caps, "caps", (geometry.s_grid.size - first,))
        if not np.all(grid >= limits.min_speed * (1.0 - 1e-12)):
            raise ParameterError(f"caps must be at least min_speed {limits.min_speed} m/s, "
                                 f"got a smallest of {np.min(grid):.6g}")
    return _time_grid(geometry, first, ts, limits, "", name, grid)


def waypoint_trajectory(points: ArrayLike, ts: float, limits: SpeedLimits,
                        closed: bool = False) -> Trajectory:
    """A trajectory along a smooth curve through ``points`` (n x 2, m), timed by the limits.

    The curve is a cubic spline on the cumulative chord length ("natural" ends when open,
    "periodic" when closed; two points give the straight segment), resampled densely
    (20 points per metre, at least 2000) for its arc length s, heading theta(s) (unwrapped)
    and curvature kappa(s). :func:`~rlmpc.model.profile.speed_profile` gives v(s), the time
    is ``t(s) = int ds / v`` (trapezoid), and the poses at t_k = k Ts give the velocities by
    the arc rule. The sampled feedforward is checked against the limits (wheel speeds
    within the bounds less half the margin, wheel-speed steps within 1.2 Ts share a_max);
    a profile that breaks them when sampled is lowered by 0.9 and retried, up to 5 times.
    An open path ends at its last point (N = floor(total time / Ts)); one ending at rest
    (``end_speed`` below min_speed) reaches it: N = ceil(total time / Ts - 0.05), the last
    sample's arc ends on the last point. A closed lap ends exactly at its start. A path
    from or to rest starts or ends with ramps below min_speed
    (:func:`~rlmpc.model.profile.ramp_points`), timed exactly at constant acceleration.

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
