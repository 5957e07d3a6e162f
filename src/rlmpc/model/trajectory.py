"""The sampled reference trajectory: constant velocities per sample and their exact arcs.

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

The checks of a path's sizes against :mod:`rlmpc.limits` (sample time, sample count,
lengths, positions) live here too, for every module that builds a trajectory: the path
builders (:mod:`rlmpc.model.paths`), the speed profile that times untimed paths
(:mod:`rlmpc.model.profile`) and the path files (:mod:`rlmpc.model.path_files`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .. import limits as _limits
from .._checks import FloatArray, as_matrix, as_vector, check_positive, show
from ..errors import ParameterError

__all__ = ["Trajectory"]

_SAMPLE_TOLERANCE = 1e-9  # relative: t within this of k Ts is the sample k itself
_CONSTANT_TOLERANCE = 1e-12  # relative: samples this close are "equal"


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
