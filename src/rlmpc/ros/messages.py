"""ROS 2 messages to and from the arrays of rlmpc: times, poses, paths, commands.

Poses are [x, y, theta] in the frame of the odometry (theta the yaw of the orientation's
quaternion, a rotation about z); times are seconds of ROS time (``builtin_interfaces/Time``
to float and back, to the nanosecond). A ``nav_msgs/Path`` whose pose stamps all equal zero
is untimed (a planner's); otherwise its pose stamps are the times of a timed path.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from .._checks import FloatArray
from ..errors import DependencyError
from .tracker import PathPoses, PathRejected

__all__ = [
    "odometry_message", "odometry_pose", "path_message", "path_poses", "seconds",
    "time_message", "yaw_of",
]


@functools.cache
def ros() -> Any:
    """The ROS 2 Python modules this package uses (rclpy and the message packages), imported
    once."""
    try:
        import rclpy
        import rclpy.executors
        import rclpy.node
        import rclpy.qos
        from geometry_msgs import msg as geometry
        from nav_msgs import msg as nav
        from rosgraph_msgs import msg as rosgraph
        from std_msgs import msg as std
    except ImportError as error:
        raise DependencyError(
            f"the ROS 2 nodes need ROS 2's Python client and messages ({error}); install "
            "them with: pip install \"rlmpc[ros]\"") from None
    import types

    return types.SimpleNamespace(rclpy=rclpy, geometry=geometry, nav=nav, std=std,
                                 rosgraph=rosgraph)


def seconds(stamp: Any) -> float:
    """A ``builtin_interfaces/Time`` in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def time_message(time: float) -> Any:
    """``builtin_interfaces/Time`` of ``time`` seconds (rounded to the nanosecond)."""
    from builtin_interfaces.msg import Time

    nanoseconds = round(time * 1e9)
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def yaw_of(q: Any) -> float:
    """The yaw of a ``geometry_msgs/Quaternion`` (its rotation about z)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _pose_message(pose: FloatArray, out: Any) -> Any:
    out.position.x, out.position.y, out.position.z = float(pose[0]), float(pose[1]), 0.0
    half = 0.5 * float(pose[2])
    out.orientation.x = out.orientation.y = 0.0
    out.orientation.z, out.orientation.w = math.sin(half), math.cos(half)
    return out


def odometry_pose(message: Any) -> tuple[FloatArray, float]:
    """([x, y, theta], stamp in s) of a ``nav_msgs/Odometry``."""
    p = message.pose.pose
    return (np.array([p.position.x, p.position.y, yaw_of(p.orientation)]),
            seconds(message.header.stamp))


def odometry_message(pose: FloatArray, speed: float, turn_rate: float, time: float,
                     frame: str, child_frame: str) -> Any:
    """A ``nav_msgs/Odometry`` at ``pose`` moving at (v, omega), stamped ``time``."""
    message = ros().nav.Odometry()
    message.header.stamp = time_message(time)
    message.header.frame_id = frame
    message.child_frame_id = child_frame
    _pose_message(pose, message.pose.pose)
    message.twist.twist.linear.x = float(speed)
    message.twist.twist.angular.z = float(turn_rate)
    return message


def path_poses(message: Any) -> PathPoses:
    """The poses (and, if any stamp is set, the times) of a ``nav_msgs/Path``.

    Raises:
        PathRejected: fewer than 2 poses, or stamps set on some poses and not others.
    """
    stamped = message.poses
    poses = np.array([[s.pose.position.x, s.pose.position.y, yaw_of(s.pose.orientation)]
                      for s in stamped], dtype=np.float64).reshape(-1, 3)
    times = np.array([seconds(s.header.stamp) for s in stamped], dtype=np.float64)
    if poses.shape[0] < 2:
        raise PathRejected(f"path refused: it has {poses.shape[0]} poses, at least 2 needed")
    if not times.any():
        return PathPoses(poses)
    if not times.all():
        raise PathRejected(f"path refused: {int(np.sum(times == 0.0))} of its {times.size} "
                           "poses have no stamp; stamp all of them (timed) or none (untimed)")
    return PathPoses(poses, times)


def path_message(poses: FloatArray, times: FloatArray | None, stamp: float,
                 frame: str) -> Any:
    """A ``nav_msgs/Path`` of ``poses`` (n x 3) stamped ``times`` (None: untimed)."""
    r = ros()
    message = r.nav.Path()
    message.header.stamp = time_message(stamp)
    message.header.frame_id = frame
    out = []
    for j, pose in enumerate(poses):
        stamped = r.geometry.PoseStamped()
        stamped.header.frame_id = frame
        if times is not None:
            stamped.header.stamp = time_message(float(times[j]))
        _pose_message(pose, stamped.pose)
        out.append(stamped)
    message.poses = out
    return message
