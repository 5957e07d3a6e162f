"""What the tracker accepts: odometry stamps and poses, and the poses of a path message.

Every malformed value is refused in one line naming it and its range: a stamp that is not a
finite time within :data:`~rlmpc.limits.MAX_STAMP`, a pose that is not [x, y, theta] finite
within :data:`~rlmpc.limits.MAX_LENGTH`, a path that is not 2 to
:data:`~rlmpc.limits.MAX_PATH_POINTS` poses with, when timed, one time per pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import limits as _limits
from .._checks import FloatArray, as_vector, check_finite_scalar, show
from ..errors import ParameterError

__all__ = ["PathPoses", "PathRejected", "StampRefused", "odometry_stamp"]


class PathRejected(ParameterError):
    """A received path that cannot be tracked, or a malformed one (the reason is the
    message); the previous path is kept."""


class StampRefused(ParameterError):
    """An odometry stamp that is not finite, too far ahead of the clock or behind the
    newest one (the reason is the message); the tracker is unchanged."""


def _stamp(value: object, name: str) -> float:
    """``value`` as a time in s: a finite number (not text) within +-MAX_STAMP."""
    if isinstance(value, bool):
        raise ParameterError(f"{name} must be a time in s, got {show(value)}")
    number = check_finite_scalar(value, name)
    if abs(number) > _limits.MAX_STAMP:
        raise ParameterError(f"{name} must be a time within +-{_limits.MAX_STAMP:g} s "
                             f"(rlmpc.limits.MAX_STAMP: ROS time), got {show(number)}")
    return number


def odometry_stamp(time: object, now: float | None, max_future: float,
                   newest: float | None) -> float:
    """``time`` as an odometry stamp (s) the tracker acts on, given the clock ``now`` (s;
    None: the stamp is believed), the tolerance ``max_future`` (s) and the newest odometry
    stamp (None: not checked).

    Raises:
        StampRefused: not a finite number within MAX_STAMP, more than ``max_future`` ahead
            of ``now``, or before ``newest``.
        ParameterError: ``now`` is not a finite time.
    """
    clock = None if now is None else _stamp(now, "now (the clock)")
    try:
        stamp = _stamp(time, "odometry stamp")
    except ParameterError as error:
        raise StampRefused(f"{error}; the odometry is refused, nothing changed") from None
    if clock is not None and stamp - clock > max_future:
        raise StampRefused(
            f"odometry stamp {stamp:.9g} s refused: {stamp - clock:.3g} s ahead of the "
            f"clock ({clock:.9g} s), more than max_future_stamp = "
            f"{max_future:g} s; nothing changed (synchronise the clocks, or "
            "raise max_future_stamp)")
    if newest is not None and stamp < newest:
        raise StampRefused(
            f"odometry stamp {stamp:.9g} s refused: {newest - stamp:.3g} s behind the newest "
            f"({newest:.9g} s); nothing changed (if the robot's clock went back, restart "
            "the controller)")
    return stamp


def _pose(value: object, name: str) -> FloatArray:
    """``value`` as a finite pose [x, y, theta] within +-MAX_LENGTH (m, rad)."""
    pose = as_vector(value, name, 3)  # type: ignore[arg-type]
    if np.max(np.abs(pose)) > _limits.MAX_LENGTH:
        raise ParameterError(f"{name} must lie within +-{_limits.MAX_LENGTH:g} m and rad "
                             f"(rlmpc.limits.MAX_LENGTH), got {show(pose)}")
    return pose


def _numbers(value: object, what: str) -> FloatArray:
    """``value`` as a float64 array (any shape, non-finite kept), or PathRejected."""
    if isinstance(value, (str, bytes, bytearray)):
        raise PathRejected(f"a path's {what} must be numbers, got the text {show(value)}")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise PathRejected(f"a path's {what} must be numbers, got {show(value)}") from None


@dataclass(frozen=True, eq=False)
class PathPoses:
    """What a path message carries: poses [x, y, theta] (n x 3) and, for a timed path, the
    time of each (s, increasing); ``times`` None for an untimed one. Non-finite values are
    kept (:meth:`PathTracker.prepare` refuses them, naming the pose).

    Raises:
        PathRejected: not numbers, not n x 3 with 2 <= n <= MAX_PATH_POINTS, or not one time
            per pose.
    """

    poses: FloatArray
    times: FloatArray | None = None

    def __post_init__(self) -> None:
        poses = _numbers(self.poses, "poses")
        if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] < 2:
            raise PathRejected(f"a path needs at least 2 poses [x, y, theta], got shape "
                               f"{poses.shape}")
        if poses.shape[0] > _limits.MAX_PATH_POINTS:
            raise PathRejected(f"a path has at most {_limits.MAX_PATH_POINTS:,} poses "
                               f"(rlmpc.limits.MAX_PATH_POINTS), got {poses.shape[0]:,}; "
                               "send it in parts")
        object.__setattr__(self, "poses", poses)
        if self.times is not None:
            times = _numbers(self.times, "times").reshape(-1)
            if times.size != poses.shape[0]:
                raise PathRejected(f"a timed path needs one time per pose, got {times.size} "
                                   f"times for {poses.shape[0]} poses")
            object.__setattr__(self, "times", times)
