"""The path publisher, ``rlmpc ros-path``: a scenario's reference as a ``nav_msgs/Path``.

It waits for the first odometry, then publishes the reference once on ``plan`` (transient
local: a controller that starts later still gets it). Timed (the default), pose k is
stamped ``t_s + k Ts`` with ``t_s`` the first odometry's stamp plus ``lead`` rounded to whole
samples, so the path's samples fall on the odometry's; untimed (``--untimed``), every stamp
is zero and the controller times the path itself, as it does a planner's. A circle is
published as one lap. ``lead`` lies in [0, :data:`~rlmpc.limits.MAX_LEAD`] s, checked before
the node starts (:func:`check_lead`). ROS parameters: ``plan_topic``, ``odom_topic``,
``frame_id``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import limits
from .._checks import FloatArray, show
from ..errors import ParameterError
from ..model.paths import circle_trajectory
from ..model.reference import CircleReference
from ..model.trajectory import Trajectory
from ..studies import build
from ..studies.scenario import Scenario
from .messages import path_message, ros, seconds
from .runtime import declare_parameters, spin_until_shutdown

__all__ = ["check_lead", "make_path_node", "run_path_node", "scenario_path"]


def check_lead(lead: object) -> float:
    """``lead`` (s from the first odometry to the path's start) within [0, MAX_LEAD].

    Raises:
        ParameterError: not a number in that range.
    """
    if isinstance(lead, bool) or not isinstance(lead, (int, float)):
        raise ParameterError(f"lead must be a number of seconds, got {show(lead)}")
    value = float(lead)
    if not (math.isfinite(value) and 0.0 <= value <= limits.MAX_LEAD):
        raise ParameterError(f"lead must lie in [0, {limits.MAX_LEAD:g}] s (rlmpc.limits."
                             f"MAX_LEAD), got {show(lead)}; a path that starts before the "
                             "first odometry is joined late or not at all")
    return value


def scenario_path(scenario: Scenario) -> Trajectory:
    """The scenario's reference as a trajectory (a circle: one lap)."""
    reference = build.problem(scenario).model.reference
    if isinstance(reference, CircleReference):
        return circle_trajectory(reference, scenario.ts, build.run_steps(scenario, reference))
    assert isinstance(reference, Trajectory)
    return reference


def make_path_node(scenario: Scenario, lead: float = 2.0, timed: bool = True,
                   name: str = "rlmpc_path") -> Any:
    """The path publisher (rclpy must be initialised)."""
    lead = check_lead(lead)
    r = ros()
    qos = r.rclpy.qos

    class PathNode(r.rclpy.node.Node):  # type: ignore[misc, name-defined]
        def __init__(self) -> None:
            super().__init__(name)
            p = declare_parameters(self, {"frame_id": "odom", "plan_topic": "plan",
                                          "odom_topic": "odom"})
            self.trajectory = scenario_path(scenario)
            self.frame, plan, odom = p["frame_id"], p["plan_topic"], p["odom_topic"]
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
    """Spin the path publisher until shutdown (``lead`` checked before rclpy starts)."""
    lead = check_lead(lead)
    return spin_until_shutdown("rlmpc_path", ros_arguments,
                               lambda: make_path_node(scenario, lead, timed))
