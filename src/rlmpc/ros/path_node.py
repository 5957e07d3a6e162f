"""The path publisher, ``rlmpc ros-path``: a scenario's reference as a ``nav_msgs/Path``.

It waits for the first odometry, then publishes the reference once on ``plan`` (transient
local: a controller that starts later still gets it). Timed (the default), pose k is
stamped ``t_s + k Ts`` with ``t_s`` the first odometry's stamp plus ``lead`` rounded to whole
samples, so the path's samples fall on the odometry's; untimed (``--untimed``), every stamp
is zero and the controller times the path itself, as it does a planner's. A circle is
published as one lap. ROS parameters: ``plan_topic``, ``odom_topic``, ``frame_id``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .._checks import FloatArray
from ..model.reference import CircleReference
from ..model.trajectory import Trajectory, circle_trajectory
from ..studies.scenario import Scenario
from .messages import path_message, ros, seconds
from .runtime import spin_until_shutdown

__all__ = ["make_path_node", "run_path_node", "scenario_path"]


def scenario_path(scenario: Scenario) -> Trajectory:
    """The scenario's reference as a trajectory (a circle: one lap)."""
    reference = scenario.problem().model.reference
    if isinstance(reference, CircleReference):
        return circle_trajectory(reference, scenario.ts, scenario.run_steps(reference))
    assert isinstance(reference, Trajectory)
    return reference


def make_path_node(scenario: Scenario, lead: float = 2.0, timed: bool = True,
                   name: str = "rlmpc_path") -> Any:
    """The path publisher (rclpy must be initialised)."""
    r = ros()
    qos = r.rclpy.qos

    class PathNode(r.rclpy.node.Node):  # type: ignore[misc, name-defined]
        def __init__(self) -> None:
            super().__init__(name)
            self.trajectory = scenario_path(scenario)
            self.frame = str(self.declare_parameter("frame_id", "odom").value)
            plan = str(self.declare_parameter("plan_topic", "plan").value)
            odom = str(self.declare_parameter("odom_topic", "odom").value)
            latched = qos.QoSProfile(depth=1, durability=qos.DurabilityPolicy.TRANSIENT_LOCAL,
                                     reliability=qos.ReliabilityPolicy.RELIABLE)
            self.publisher = self.create_publisher(r.nav.Path, plan, latched)
            self.subscription = self.create_subscription(r.nav.Odometry, odom, self.on_odometry,
                                                         10)
            self.start: float | None = None

        def on_odometry(self, message: Any) -> None:
            if self.start is not None:
                return
            ts = self.trajectory.ts
            self.start = seconds(message.header.stamp) + round(lead / ts) * ts
            poses: FloatArray = self.trajectory.poses
            times: FloatArray | None = (self.start + ts * np.arange(poses.shape[0], dtype=np.float64)
                                         if timed else None)
            self.publisher.publish(path_message(poses, times, self.start, self.frame))
            self.get_logger().info(f"published a path of {poses.shape[0]} poses"
                                   + (f" from t = {self.start:.3f} s" if timed else ""))

    return PathNode()


def run_path_node(scenario: Scenario, ros_arguments: Sequence[str] = (), lead: float = 2.0,
                  timed: bool = True) -> int:
    """Spin the path publisher until shutdown."""
    return spin_until_shutdown("rlmpc_path", ros_arguments,
                               lambda: make_path_node(scenario, lead, timed))
