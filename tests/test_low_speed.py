"""The low-speed mode: the point-ahead law is exactly linear on the kinematic robot, its
saturation keeps the direction, and a floor slower than the envelope is followed to the end
within the wheel and acceleration limits."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rlmpc.control.point_ahead import PointAheadLaw, point_ahead_twist
from rlmpc.errors import ParameterError
from rlmpc.model.paths import waypoint_geometry
from rlmpc.ros.following import follow
from rlmpc.ros.low_speed import LowSpeedFollower
from rlmpc.studies.scenario import paper_scenario


def _ahead(pose: np.ndarray, b: float) -> np.ndarray:
    return pose[:2] + b * np.array([math.cos(pose[2]), math.sin(pose[2])])


def test_the_point_error_decays_at_the_gain_for_every_heading() -> None:
    """d/dt (P_r - P) = -k (P_r - P), by central differences of the unicycle's motion and of
    the reference point moving along a circle of radius R at speed v_r."""
    law = PointAheadLaw(lead=0.08, gain=1.7, max_speed=50.0, max_turn_rate=500.0)
    rng = np.random.default_rng(3)
    radius, v_r, h = 1.3, 0.11, 1e-6
    for _ in range(50):
        phi = rng.uniform(-math.pi, math.pi)  # the reference's place on the circle
        point = radius * np.array([math.cos(phi), math.sin(phi)])
        heading = phi + 0.5 * math.pi
        pose = np.array([*(point + rng.uniform(-0.2, 0.2, 2)), rng.uniform(-math.pi, math.pi)])
        v, omega = point_ahead_twist(law, pose, point, heading, 1.0 / radius, v_r)

        def robot(t: float) -> np.ndarray:  # the unicycle's pose under (v, omega) for t
            theta = pose[2] + omega * t
            return np.array([pose[0] + v * (math.sin(theta) - math.sin(pose[2])) / omega,
                             pose[1] - v * (math.cos(theta) - math.cos(pose[2])) / omega,
                             theta])

        def target(t: float) -> np.ndarray:  # P_r on the circle, moving at v_r
            a = phi + v_r * t / radius
            return radius * np.array([math.cos(a), math.sin(a)]) + law.lead * np.array(
                [-math.sin(a), math.cos(a)])

        rate = ((target(h) - _ahead(robot(h), law.lead))
                - (target(-h) - _ahead(robot(-h), law.lead))) / (2.0 * h)
        error = target(0.0) - _ahead(pose, law.lead)
        np.testing.assert_allclose(rate, -law.gain * error, atol=1e-7)


def test_the_caps_scale_the_twist_keeping_its_direction() -> None:
    free = PointAheadLaw(lead=0.05, gain=2.0, max_speed=1e6, max_turn_rate=1e6)
    capped = replace(free, max_speed=0.04, max_turn_rate=0.3)
    rng = np.random.default_rng(5)
    for _ in range(100):
        pose = np.array([*rng.uniform(-1.0, 1.0, 2), rng.uniform(-math.pi, math.pi)])
        args = (pose, rng.uniform(-1.0, 1.0, 2), rng.uniform(-3.0, 3.0), rng.uniform(-2.0, 2.0),
                rng.uniform(0.0, 0.1))
        v0, w0 = point_ahead_twist(free, *args)
        v1, w1 = point_ahead_twist(capped, *args)
        assert abs(v1) <= 0.04 * (1 + 1e-12) and abs(w1) <= 0.3 * (1 + 1e-12)
        assert abs(v0 * w1 - w0 * v1) <= 1e-12 * max(1.0, abs(v0), abs(w0))  # parallel
        assert v0 * v1 + w0 * w1 >= 0.0  # same sense


def test_the_law_refuses_a_lead_of_zero() -> None:
    with pytest.raises(ParameterError, match="lead"):
        PointAheadLaw(lead=0.0, gain=1.0, max_speed=0.1, max_turn_rate=1.0)


def test_the_follower_brings_the_kinematic_robot_along_the_path_to_its_end() -> None:
    """On the kinematic robot from 3 cm off the path the distance to the path shrinks and
    the robot ends at the path's last point; the reference never runs more than its lead
    beyond the robot's progress."""
    angles = np.linspace(0.0, 1.5 * math.pi, 40)
    geometry = waypoint_geometry(np.column_stack([np.cos(angles), np.sin(angles)]))
    ts = 0.1
    follower = LowSpeedFollower(geometry, 0.0, 0.06, 0.2, 0.5, ts)
    pose = np.array([1.03, 0.0, 0.5 * math.pi])
    distances = []
    for _ in range(3000):
        progress = (math.atan2(pose[1], pose[0]) % (2.0 * math.pi))  # radius 1: s = angle
        v, omega = follower.twist(pose, progress)
        assert follower.progress <= progress + 0.05 + 1e-12 or follower.ended
        pose = pose + ts * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), omega])
        distances.append(abs(math.hypot(pose[0], pose[1]) - 1.0))
    assert max(distances[200:]) < 0.005 < distances[0]
    end = np.asarray(geometry.spline(geometry.u_grid[-1]))[:2]
    assert follower.ended and math.hypot(*(pose[:2] - end)) < 0.01


def test_a_floor_slower_than_the_envelope_is_followed_in_the_low_speed_mode() -> None:
    """The 1.2 kg MuJoCo robot on friction 0.3 with drag 25 cannot deliver the circle's
    envelope: the path is completed in the low-speed mode, every command within the wheel
    bounds and Ts a_max (the switch from the tube mode included)."""
    circle = replace(paper_scenario(), envelope_speed=(0.2, 0.6), envelope_turn_rate=(-0.4, 0.4),
                     plant="mujoco", floor_friction=0.3, ground_drag=25.0, chassis_mass=1.0,
                     wheel_acceleration=25.0)
    result = follow(circle)
    assert result.samples.get("low", 0) > 0
    assert result.completed
    assert result.wheel_limit_violations == 0 and result.acceleration_violations == 0
