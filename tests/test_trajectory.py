"""Sampled trajectories: exact arcs, the builders' geometry, speed profiles, files, bad paths."""

import math

import numpy as np
import pytest

from rlmpc import limits as rlimits
from rlmpc.errors import ParameterError, PathError
from rlmpc.model.path_files import trajectory_from_csv
from rlmpc.model.paths import (
    circle_trajectory,
    figure_eight_trajectory,
    line_trajectory,
    random_smooth_path,
    waypoint_trajectory,
)
from rlmpc.model.profile import SpeedLimits, speed_profile
from rlmpc.model.reference import CircleReference
from rlmpc.model.robot import DifferentialDriveRobot
from rlmpc.model.trajectory import Trajectory

ROBOT = DifferentialDriveRobot(wheel_radius=0.05, track_width=0.15, slip_left=0.15,
                               slip_right=0.15)
TS = 0.2
LIMITS = SpeedLimits(robot=ROBOT, wheel_speed_bounds=(-20.0, 20.0),
                     wheel_acceleration_limit=30.0)
POINTS = [[0.0, 0.0], [2.0, 0.0], [4.0, 1.0], [5.0, 3.0], [4.0, 5.0]]


def _trajectories():
    return {
        "circle": circle_trajectory(CircleReference(), TS, 80),
        "line": line_trajectory(3.0, 0.4, TS, start=(1.0, -2.0, 0.3)),
        "figure_eight": figure_eight_trajectory(4.0, 40.0, TS),
        "waypoints": waypoint_trajectory(POINTS, TS, LIMITS),
        "closed": waypoint_trajectory([[0, 0], [3, 0], [3, 3], [0, 3]], TS, LIMITS, closed=True),
    }


TRAJECTORIES = _trajectories()


def _distance_to_polyline(point, polyline):
    a, b = polyline[:-1], polyline[1:]
    d = b - a
    u = np.clip(np.sum((point - a) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-30), 0, 1)
    return float(np.min(np.hypot(*(a + u[:, None] * d - point).T)))


def _one_line(error):
    text = str(error.value)
    assert "\n" not in text and len(text) <= 400, text
    return text


@pytest.mark.parametrize("kind", sorted(TRAJECTORIES))
def test_poses_are_the_exact_arcs_of_the_feedforward(kind):
    trajectory = TRAJECTORIES[kind]
    assert trajectory.poses.shape == (trajectory.steps + 1, 3)
    assert trajectory.duration == pytest.approx(trajectory.steps * TS)
    for k in range(trajectory.steps):
        wheels = ROBOT.wheel_speeds(trajectory.speeds[k], trajectory.turn_rates[k])
        after = ROBOT.step(trajectory.poses[k], wheels, TS)
        np.testing.assert_allclose(after, trajectory.poses[k + 1], rtol=0, atol=1e-9)
    # pose() at the samples is the stored pose itself
    times = np.arange(trajectory.steps + 1) * TS
    assert np.array_equal(trajectory.pose(times), trajectory.poses)


def test_circle_matches_the_circle_reference_at_and_between_samples():
    circle = CircleReference()
    trajectory = circle_trajectory(circle, TS, 160)
    np.testing.assert_allclose(trajectory.poses, circle.pose(np.arange(161) * TS), atol=1e-9)
    between = np.linspace(0.0, 160 * TS, 997)
    np.testing.assert_allclose(trajectory.pose(between), circle.pose(between), atol=1e-9)
    np.testing.assert_allclose(trajectory.pose(3.3), circle.pose(3.3), atol=1e-9)
    # past the end the last arc continues: still the circle
    np.testing.assert_allclose(trajectory.pose(40.7), circle.pose(40.7), atol=1e-9)
    assert trajectory.is_constant
    assert trajectory.speed == pytest.approx(circle.speed)
    assert trajectory.turn_rate == pytest.approx(circle.turn_rate)


def test_pose_and_velocities_extend_the_last_sample():
    trajectory = TRAJECTORIES["waypoints"]
    n = trajectory.steps
    v, w = trajectory.velocities(n - 2, 5)
    assert v.tolist() == [trajectory.speeds[n - 2]] + [trajectory.speeds[n - 1]] * 4
    assert w.tolist() == [trajectory.turn_rates[n - 2]] + [trajectory.turn_rates[n - 1]] * 4
    late = trajectory.pose((n + 3) * TS)
    expected = trajectory.poses[n]
    for _ in range(3):
        expected = ROBOT.step(expected, ROBOT.wheel_speeds(v[-1], w[-1]), TS)
    np.testing.assert_allclose(late, expected, atol=1e-9)
    for bad in (-0.1, float("nan"), [0.0, -1.0]):
        with pytest.raises(ParameterError):
            trajectory.pose(bad)


def test_a_varying_reference_has_no_single_speed():
    trajectory = TRAJECTORIES["figure_eight"]
    assert not trajectory.is_constant
    with pytest.raises(ParameterError, match="varies"):
        trajectory.speed
    with pytest.raises(ParameterError, match="varies"):
        trajectory.turn_rate
    low, high = trajectory.speed_range
    assert 0 < low < high


def test_figure_eight_closes_and_turns_both_ways():
    size, period = 4.0, 40.0
    trajectory = figure_eight_trajectory(size, period, TS)
    assert trajectory.closed and trajectory.steps == round(period / TS)
    start, end = trajectory.poses[0], trajectory.poses[-1]
    assert math.hypot(*(end[:2] - start[:2])) < 1e-3
    assert abs(end[2] - start[2]) < 1e-6  # one lobe left, one right: no net turn
    assert trajectory.turn_rates.min() < 0 < trajectory.turn_rates.max()
    a, rate = size / 2, 2 * math.pi / period
    low, high = trajectory.speed_range
    assert low >= 0.99 * math.sqrt(7) / 4 * a * rate and high <= 1.01 * math.sqrt(2) * a * rate
    two = figure_eight_trajectory(size, period, TS, laps=2, center=(1.0, 2.0))
    assert two.steps == 2 * trajectory.steps
    np.testing.assert_allclose(two.poses[trajectory.steps, :2], [1.0, 2.0], atol=1e-9)


def test_line_has_constant_speed_and_the_asked_length():
    trajectory = line_trajectory(3.0, 0.4, TS, start=(1.0, -2.0, 0.3))
    assert trajectory.is_constant and trajectory.turn_rate == 0.0
    assert trajectory.steps == round(3.0 / (0.4 * TS))
    travelled = np.hypot(*(trajectory.poses[-1, :2] - trajectory.poses[0, :2]))
    assert travelled == pytest.approx(3.0, abs=0.4 * TS)


def _check_profile(trajectory, limits):
    half = 0.5 * limits.robot.track_width
    gains = 1.0 / (limits.robot.wheel_radius * (1.0 - limits.robot.nominal_slip))
    wheels = np.stack([trajectory.speeds - half * trajectory.turn_rates,
                       trajectory.speeds + half * trajectory.turn_rates], axis=-1) * gains
    for k in (0, trajectory.steps // 2):
        np.testing.assert_allclose(
            wheels[k], limits.robot.wheel_speeds(trajectory.speeds[k], trajectory.turn_rates[k]))
    w_min, w_max = limits.wheel_speed_bounds
    assert wheels.min() >= w_min + limits.wheel_margin / 2
    assert wheels.max() <= w_max - limits.wheel_margin / 2
    if limits.wheel_acceleration_limit is not None:
        allowed = TS * limits.wheel_acceleration_limit * limits.acceleration_share * 1.2
        assert np.max(np.abs(np.diff(wheels, axis=0))) <= allowed
    assert trajectory.speeds.min() >= limits.min_speed * (1 - 1e-3)


def test_waypoint_trajectory_passes_the_points_within_the_limits():
    trajectory = TRAJECTORIES["waypoints"]
    for point in np.array(POINTS):
        assert _distance_to_polyline(point, trajectory.poses[:, :2]) < 0.02
    _check_profile(trajectory, LIMITS)
    # starts at start_speed (min_speed by default), within one sample of acceleration
    assert trajectory.speeds[0] == pytest.approx(LIMITS.min_speed, abs=LIMITS.max_acceleration * TS)
    fast_start = SpeedLimits(robot=ROBOT, start_speed=0.3)
    started = waypoint_trajectory(POINTS, TS, fast_start)
    assert started.speeds[0] == pytest.approx(0.3, abs=fast_start.max_acceleration * TS)
    _check_profile(started, fast_start)


def test_closed_waypoints_make_a_lap():
    trajectory = TRAJECTORIES["closed"]
    assert trajectory.closed
    np.testing.assert_allclose(trajectory.poses[-1, :2], trajectory.poses[0, :2], atol=1e-6)
    assert trajectory.poses[-1, 2] - trajectory.poses[0, 2] == pytest.approx(2 * np.pi, abs=1e-2)
    _check_profile(trajectory, LIMITS)


def test_two_points_make_a_straight_segment():
    trajectory = waypoint_trajectory([[0.0, 0.0], [3.0, 4.0]], TS, LIMITS)
    np.testing.assert_allclose(trajectory.turn_rates, 0.0, atol=1e-9)
    np.testing.assert_allclose(trajectory.poses[:, 2], math.atan2(4, 3), atol=1e-9)
    assert np.hypot(*trajectory.poses[-1, :2]) == pytest.approx(5.0, abs=0.05)


def test_speed_profile_on_constant_curvature_is_the_wheel_cap():
    kappa = 0.5
    limits = SpeedLimits(robot=ROBOT, max_acceleration=1e3)
    speeds = speed_profile(np.full(2001, kappa), 0.01, limits)
    low, high = limits.wheel_speed_bounds[0] + 3.0, limits.wheel_speed_bounds[1] - 3.0
    gain = ROBOT.wheel_radius * (1 - ROBOT.slip_right)
    cap = high * gain / (1 + kappa * ROBOT.track_width / 2)  # the outer (right) wheel
    assert speeds[1000] == pytest.approx(cap, rel=1e-12)
    assert speeds[0] == pytest.approx(limits.min_speed) and speeds[-1] == pytest.approx(
        limits.min_speed)
    # acceleration from the start follows v^2 = v0^2 + 2 a s until the cap
    gentle = speed_profile(np.full(2001, kappa), 0.01, SpeedLimits(robot=ROBOT))
    s = np.arange(2001) * 0.01
    ramp = np.sqrt(0.05**2 + 2 * 0.5 * s)
    np.testing.assert_allclose(gentle[:40], ramp[:40], rtol=1e-12)
    assert np.all(gentle <= np.minimum(ramp, cap) * (1 + 1e-12))
    # a tight turn: the inner wheel runs backwards, the LOW bound caps it
    tight = 1.0 / 0.05  # radius 5 cm < h/2
    spin = speed_profile(np.full(11, tight), 0.01, limits, closed=True)
    inner = ROBOT.wheel_radius * (1 - ROBOT.slip_left)
    assert spin[5] == pytest.approx(min(high * gain / (1 + tight * 0.075),
                                        low * inner / (1 - tight * 0.075)), rel=1e-12)
    np.testing.assert_allclose(spin, spin[0])  # periodic: no start or end speed


def test_speed_profile_refuses_a_turn_too_tight():
    kappa = np.zeros(100)
    kappa[40:60] = 400.0
    with pytest.raises(PathError, match=r"s = 0\.4 m .*radius 0\.0025 m.*smallest radius") as error:
        speed_profile(kappa, 0.01, SpeedLimits(robot=ROBOT))
    _one_line(error)
    # with a wheel acceleration limit the jump into the turn is refused first
    with pytest.raises(PathError, match=r"s = 0\.39 m .*changes") as error:
        speed_profile(kappa, 0.01, LIMITS)
    _one_line(error)


def test_timed_csv_round_trips(tmp_path):
    trajectory = figure_eight_trajectory(4.0, 40.0, TS)
    times = np.arange(trajectory.steps + 1) * TS
    rows = np.column_stack([times, trajectory.poses])
    for header in (True, False):
        path = tmp_path / f"eight_{header}.csv"
        np.savetxt(path, rows, delimiter=",", header="t,x,y,theta" if header else "",
                   comments="")
        back = trajectory_from_csv(path, TS, LIMITS, closed=True)
        assert back.steps == trajectory.steps and back.closed
        assert np.max(np.abs(back.poses - trajectory.poses)) < 1e-3


def test_untimed_csv_is_a_waypoint_path(tmp_path):
    path = tmp_path / "points.csv"
    path.write_text("\n".join(f"{x}, {y}" for x, y in POINTS) + "\n")
    back = trajectory_from_csv(path, TS, LIMITS)
    np.testing.assert_allclose(back.poses, TRAJECTORIES["waypoints"].poses, atol=1e-12)
    assert back.name == "points"


@pytest.mark.parametrize("text, fragment", [
    ("x,y\n0,0\n1,abc\n", "row 3"),
    ("0,0\n1,1,1\n", "row 2"),
    ("0,0,0\n1,1,1\n", "row 1"),
    ("0,0\n1,nan\n", "row 2"),
    ("t,x,y,theta\n0,0,0,0\n0,1,0,0\n", "row 3"),
    ("0,0,0,0\n1,-1,0,0\n", "sample 0 (t = 0 s, row 1)"),
    ("0,0\n", "2 rows"),
    ("0,0\n0,0\n", "row 2"),
])
def test_bad_csv_files_raise_one_line(tmp_path, text, fragment):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(PathError) as error:
        trajectory_from_csv(path, TS, LIMITS)
    message = _one_line(error)
    assert fragment in message and "bad.csv" in message


def test_missing_and_oversized_files_raise(tmp_path, monkeypatch):
    with pytest.raises(PathError) as error:
        trajectory_from_csv(tmp_path / "absent.csv", TS, LIMITS)
    assert "absent.csv" in _one_line(error)
    path = tmp_path / "big.csv"
    path.write_text("0,0\n1,0\n2,0\n")
    monkeypatch.setattr(rlimits, "MAX_PATH_FILE_BYTES", 5)
    with pytest.raises(PathError, match="MAX_PATH_FILE_BYTES"):
        trajectory_from_csv(path, TS, LIMITS)


@pytest.mark.parametrize("points, fragment", [
    ([[0.0, 0.0]], "at least 2"),
    ([[0.0, 0.0], [1.0, 0.0], [np.inf, 1.0]], "point 2"),
    ([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]], "point 1 and point 2"),
    ([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 0.1]], "point 2"),
    ([[0.0, 0.0], [1.0, 0.0], [1.0 + 1e-7, 0.0]], "point 1 and point 2"),
])
def test_bad_paths_raise_one_line_naming_the_point(points, fragment):
    with pytest.raises(PathError) as error:
        waypoint_trajectory(points, TS, LIMITS)
    assert fragment in _one_line(error)


def test_a_cusp_names_the_angle_and_the_fix():
    with pytest.raises(PathError, match=r"point 2 .*1\d\d\.\d degrees.*intermediate") as error:
        waypoint_trajectory([[0, 0], [1, 0], [2, 0], [1, 0.1]], TS, LIMITS)
    _one_line(error)


def test_too_many_points_raise(monkeypatch):
    monkeypatch.setattr(rlimits, "MAX_PATH_POINTS", 4)
    with pytest.raises(PathError, match="MAX_PATH_POINTS"):
        waypoint_trajectory(np.array(POINTS), TS, LIMITS)


def test_a_tight_corner_of_waypoints_raises():
    limits = SpeedLimits(robot=ROBOT, min_speed=0.6)
    with pytest.raises(PathError, match="radius") as error:
        waypoint_trajectory([[0, 0], [0.3, 0], [0.3, 0.3]], TS, limits)
    _one_line(error)


def test_trajectory_refuses_a_standing_or_reversing_sample():
    with pytest.raises(ParameterError, match=r"speeds\[1\].*uncontrollable"):
        Trajectory(ts=TS, start=np.zeros(3), speeds=np.array([0.1, 0.0]),
                   turn_rates=np.zeros(2))
    for bad in (dict(ts=-1.0), dict(ts=float("nan")), dict(speeds=np.array([0.1]))):
        arguments = dict(ts=TS, start=np.zeros(3), speeds=np.array([0.1, 0.2]),
                         turn_rates=np.zeros(2)) | bad
        with pytest.raises(ParameterError):
            Trajectory(**arguments)


@pytest.mark.parametrize("bad", [
    dict(wheel_speed_bounds=(5.0, 6.0)),
    dict(wheel_margin=-1.0),
    dict(acceleration_share=1.5),
    dict(min_speed=0.0),
    dict(min_speed=1.0),
    dict(max_speed=0.01),
    dict(start_speed=-0.01),
    dict(wheel_acceleration_limit=float("inf")),
])
def test_speed_limits_validate(bad):
    with pytest.raises(ParameterError):
        SpeedLimits(robot=ROBOT, **bad)


def test_builders_validate_their_numbers():
    for call in (lambda: figure_eight_trajectory(-1.0, 40.0, TS),
                 lambda: figure_eight_trajectory(4.0, 1.0, TS),
                 lambda: line_trajectory(3.0, 0.0, TS),
                 lambda: circle_trajectory(CircleReference(), TS, rlimits.MAX_STEPS + 1),
                 lambda: line_trajectory(1e4, 1e-6, TS),
                 lambda: random_smooth_path(-1)):
        with pytest.raises(ParameterError):
            call()


def test_random_paths_are_reproducible_and_trackable():
    first = random_smooth_path(7)
    assert first.shape == (8, 2)
    assert np.array_equal(first, random_smooth_path(7))
    assert not np.array_equal(first, random_smooth_path(8))
    np.testing.assert_allclose(np.hypot(*np.diff(first, axis=0).T), 2.0)
    for seed in range(20):
        points = random_smooth_path(seed)
        trajectory = waypoint_trajectory(points, TS, LIMITS)
        _check_profile(trajectory, LIMITS)
        for point in points[:-1]:
            assert _distance_to_polyline(point, trajectory.poses[:, :2]) < 0.02
