"""Turns on the spot and reverse segments (rlmpc.ros.maneuvers): the poses split into
segments, the flipped robot is the robot driving backwards, the turn profile is rest to
rest within its limits, and examples/parking.toml parks within 1 cm and 0.02 rad."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rlmpc.errors import ParameterError
from rlmpc.model.error_model import tracking_error
from rlmpc.model.robot import DifferentialDriveRobot, arc_step
from rlmpc.ros.following import follow_poses
from rlmpc.ros.maneuvers import (
    ManeuverTracker,
    TurnLaw,
    flip_command,
    flip_pose,
    segment_points,
    split_poses,
)
from rlmpc.ros.tracker import PathTracker
from rlmpc.studies.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
A_MAX = 25.0  # rad/s^2, the parking example's wheel acceleration limit


@pytest.fixture(scope="module")
def parking():
    return load_scenario(EXAMPLES / "parking.toml")


def test_poses_split_into_turns_drives_and_cusps():
    poses = [[0, 0, 0], [0, 0, math.pi / 2],  # a turn on the spot
             [0, 1, math.pi / 2], [0, 2, math.pi / 2],  # forwards
             [0, 1.5, math.pi / 2], [0.5, 1.0, 2.0],  # a cusp, then backwards
             [0.5, 1.0, 2.5]]  # a last turn
    segments = split_poses(poses)
    assert [s.kind for s in segments] == ["turn", "forward", "reverse", "turn"]
    assert segments[0].heading == pytest.approx(math.pi / 2)
    np.testing.assert_array_equal(segments[1].points, [[0, 0], [0, 1], [0, 2]])
    np.testing.assert_array_equal(segments[2].points, [[0, 2], [0, 1.5], [0.5, 1.0]])
    assert segments[3].heading == 2.5
    # a path that ends on a drive gets a turn to its last heading
    assert split_poses([[0, 0, 0], [1, 0, 0.3]])[-1].kind == "turn"
    dense = segment_points(segments, spacing=0.01)
    for segment in segments[1:3]:  # each drive's curve runs through its points
        distance = [np.min(np.hypot(*(dense - p).T)) for p in segment.points]
        assert max(distance) <= 0.005 + 1e-9  # within half the spacing
    steps = np.hypot(*np.diff(dense, axis=0).T)
    assert np.max(steps) <= 0.011  # at most the spacing apart (the curves join at the cusp)


@pytest.mark.parametrize("slip", [0.0, 0.15, 0.4])
def test_the_flipped_robot_is_the_robot_driving_backwards(slip):
    """Eq. (1): wheels (-w_r, -w_l) on the robot with heading theta + pi give speed -v and
    the same turn rate; one sample of the arc is the same arc; the tracking error of the
    flipped poses is diag(-1, -1, 1) e."""
    robot = DifferentialDriveRobot(0.05, 0.15, slip, slip)
    rng = np.random.default_rng(1)
    for _ in range(20):
        w = rng.uniform(-20, 20, 2)
        v, omega = robot.body_velocity(w)
        v_f, omega_f = robot.body_velocity(flip_command(w))
        assert v_f == pytest.approx(-v, abs=1e-12) and omega_f == pytest.approx(omega, abs=1e-12)
        q = rng.uniform(-2, 2, 3)
        ahead = arc_step(q, v, omega, 0.2)
        flipped = arc_step(flip_pose(q), v_f, omega_f, 0.2)
        np.testing.assert_allclose(flipped[:2], ahead[:2], atol=1e-12)
        assert flipped[2] == pytest.approx(ahead[2] + math.pi, abs=1e-12)
        reference = rng.uniform(-2, 2, 3)
        np.testing.assert_allclose(
            tracking_error(flip_pose(q), flip_pose(reference)),
            np.array([-1.0, -1.0, 1.0]) * tracking_error(q, reference), atol=1e-12)
    np.testing.assert_array_equal(flip_command(flip_command(w)), w)


def test_the_turn_profile_is_rest_to_rest_within_its_limits():
    law = TurnLaw(turn_rate=0.4, turn_acceleration=0.8)
    for turn in (math.pi / 2, -0.1, 3.0):
        _, _, duration = law.profile(turn, 0.0)
        times = np.linspace(0.0, duration, 2001)
        angles, rates = np.array([law.profile(turn, t)[:2] for t in times]).T
        assert angles[0] == 0.0 and rates[0] == 0.0 and rates[-1] == pytest.approx(0.0)
        assert angles[-1] == pytest.approx(turn, abs=1e-12)
        assert np.max(np.abs(rates)) <= 0.4 + 1e-12
        dt = times[1] - times[0]
        assert np.max(np.abs(np.diff(rates))) <= 0.8 * dt * (1 + 1e-9)
        # the rate is the angle's derivative (central differences)
        np.testing.assert_allclose(np.gradient(angles, dt)[1:-1], rates[1:-1], atol=2e-3)


def test_parking_on_the_nonlinear_plant_from_rest_to_rest(parking):
    result = follow_poses(parking)
    assert result.completed
    assert result.final_position_error <= 0.01 and result.final_heading_error <= 0.02
    assert result.acceleration_violations == 0 and result.wheel_limit_violations == 0
    assert result.max_wheel_step <= A_MAX * parking.ts + 1e-9
    assert result.e_violations == 0 and result.tube_exits == 0  # in the tracking modes
    samples = result.samples
    assert samples["turn"] > 0 and samples["tube"] > 0 and samples["reverse tube"] > 0
    assert result.contour_error_max <= 0.05


def test_parking_on_mujoco(parking):
    pytest.importorskip("mujoco")
    result = follow_poses(dataclasses.replace(parking, plant="mujoco"))
    assert result.completed
    assert result.final_position_error <= 0.01 and result.final_heading_error <= 0.02
    assert result.acceleration_violations == 0 and result.e_violations == 0


def test_a_path_that_reverses_needs_a_symmetric_robot(parking):
    lopsided = dataclasses.replace(parking, nominal_slip=(0.15, 0.18))
    with pytest.raises(ParameterError, match="symmetric nominal slip"):
        ManeuverTracker(PathTracker(lopsided), parking.poses)
    ManeuverTracker(PathTracker(lopsided), [[0, 0, 0], [1, 0, 0]])  # forwards only: fine


@pytest.mark.parametrize("poses, words", [
    ([[0, 0, 0]], "at least 2 poses"),
    ([[0, 0], [1, 0]], "poses must have shape"),
    ([[0, 0, 0], [1, float("nan"), 0]], "poses must be finite"),
    ([[0, 0, 0], [1e9, 0, 0]], "within"),
    ("poses", "numeric"),
])
def test_bad_poses_are_refused(poses, words):
    with pytest.raises(ParameterError, match=words):
        split_poses(poses)


def test_poses_on_the_linear_plant_are_refused(parking):
    with pytest.raises(ParameterError, match="not the linear one"):
        follow_poses(dataclasses.replace(parking, plant="linear"))


def test_a_drive_the_tracker_cannot_follow_is_refused_before_the_robot_moves(parking):
    from rlmpc.ros.inputs import PathRejected

    zigzag = [[0, 0, 0], [1, 0, 0], [1.05, 0.9, 0], [2, 0, 0]]  # forwards, far too tight
    with pytest.raises(PathRejected, match="path refused"):
        ManeuverTracker(PathTracker(parking), zigzag)


def test_stale_odometry_in_a_turn_stops_within_the_limit_and_the_turn_starts_again(parking):
    tracker = PathTracker(parking)
    maneuver = ManeuverTracker(tracker, parking.poses)
    ts, robot = tracker.ts, tracker.robot
    pose, last = np.zeros(3), np.zeros(2)
    for k in range(8):  # into the first turn
        command = maneuver.control(pose, k * ts)
        assert command.mode == "turn"
        v, omega = robot.body_velocity(command.wheel_speeds)
        pose, last = arc_step(pose, v, omega, ts), command.wheel_speeds
    assert np.max(np.abs(last)) > 0.5
    assert maneuver.stale(7 * ts + 0.1) is None  # fresh odometry: nothing to do
    for j in range(10):  # odometry stops: the stop ramp, within Ts a_max a sample
        command = maneuver.stale(7 * ts + (j + 3) * ts)
        assert command is not None and command.state.value == "stale_odometry"
        assert np.max(np.abs(command.wheel_speeds - last)) <= A_MAX * ts + 1e-9
        last = command.wheel_speeds
    assert not np.any(last)
    for k in range(20, 120):  # odometry returns: the turn from the robot's heading on
        command = maneuver.control(pose, k * ts)
        assert np.max(np.abs(command.wheel_speeds - last)) <= A_MAX * ts + 1e-9
        v, omega = robot.body_velocity(command.wheel_speeds)
        pose, last = arc_step(pose, v, omega, ts), command.wheel_speeds
        if maneuver.segment is not None and maneuver.segment.kind == "forward":
            break
    assert abs(pose[2] - math.pi / 2) <= 0.02  # the quarter turn done
    assert maneuver.control(pose, 0.0) is None  # a time already answered
