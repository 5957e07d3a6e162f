"""The ROS 2 controller node's logic without a network (rlmpc.ros.tracker.PathTracker): paths
and odometry in, wheel-speed commands out, closed around the slipping robot of the
figure-eight scenario. No ROS package is needed."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from rlmpc.errors import ParameterError
from rlmpc.model.error_model import tracking_error
from rlmpc.model.paths import figure_eight_trajectory
from rlmpc.ros.tracker import (
    ANCHOR_WINDOW,
    STALE_SAMPLES,
    PathPoses,
    PathRejected,
    PathTracker,
    TrackerState,
)
from rlmpc.studies import build
from rlmpc.studies.experiment import build_controller, draw_realisation, make_plant
from rlmpc.studies.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
T0 = 100.0  # s: the clock time of a timed path's sample 0
A_MAX = 20.0  # rad/s^2: a wheel acceleration limit the figure-eight's own lap respects
STATUS_KEYS = {"state", "sample", "qp_status", "plan_source", "saturated", "recovered",
               "tube_gauge", "slip_estimate", "dropped"}


@pytest.fixture(scope="module")
def eight():
    """examples/figure_eight.toml: Ts = 0.2 s, 300 samples a lap, robust LMPC."""
    return load_scenario(EXAMPLES / "figure_eight.toml")


@pytest.fixture(scope="module")
def limited(eight):
    """The figure-eight with a wheel acceleration limit (Ts a_max = 4 rad/s a sample). An
    untimed path's profile may use ``acceleration_share`` of it (x 1.2 when sampled), and
    the tube's tightened wheel step leaves about 1.6 rad/s a sample: a quarter keeps a
    profile of waypoints trackable."""
    return dataclasses.replace(eight, wheel_acceleration=A_MAX, acceleration_share=0.25)


@pytest.fixture(scope="module")
def lap(eight):
    """The figure-eight's own reference (a Trajectory)."""
    return PathTracker(eight).problem.model.reference


def _timed(poses, t0=T0, ts=0.2):
    """A stamped path: pose j at t0 + j Ts."""
    poses = np.asarray(poses, dtype=np.float64)
    return PathPoses(poses, t0 + ts * np.arange(poses.shape[0]))


def _clock(k, t0=T0, ts=0.2):
    return t0 + ts * k


class _Robot:
    """The scenario's slipping robot (its seeded slip realisation), at rest at the initial
    error of the scenario's reference; ``drive`` runs one sample at the given wheel speeds."""

    def __init__(self, tracker, steps=400):
        config, problem = tracker.config, tracker.problem
        slips = draw_realisation(config, problem, config.seed, steps)
        self.plant = make_plant(config, problem, slips, config.seed)
        self.plant.reset(np.array(config.initial_error), rolling=False)
        self.k = 0

    @property
    def pose(self):
        return self.plant.pose.copy()

    def drive(self, wheel_speeds):
        self.plant.step(self.k, np.asarray(wheel_speeds, dtype=np.float64))
        self.k += 1


def _start(tracker, path, robot, time=T0):
    """Prepare and offer ``path``; returns the prepared path."""
    prepared = tracker.prepare(path)
    message = tracker.offer(prepared, robot.pose, time)
    assert "adopted" in message, message
    return prepared


def _track(tracker, robot, samples, t0=T0):
    """One command per sample k in ``samples``, at t0 + k Ts, each driven for one sample."""
    commands = []
    for k in samples:
        command = tracker.control(robot.pose, _clock(k, t0))
        assert command is not None
        commands.append(command)
        robot.drive(command.wheel_speeds)
    return commands


def _assert_zero(command, state):
    assert command is not None
    assert command.state is state
    np.testing.assert_array_equal(command.wheel_speeds, np.zeros(2))
    assert command.speed == 0.0 and command.turn_rate == 0.0
    assert command.sample is None and command.step is None and command.dropped == 0


def _one_line(error):
    text = str(error.value if hasattr(error, "value") else error)
    assert text and "\n" not in text, text
    return text


# --- 1. no path ---------------------------------------------------------------------------

def test_without_a_path_every_command_is_zero_and_says_no_path(eight):
    tracker = PathTracker(eight)
    assert tracker.state is TrackerState.NO_PATH
    assert tracker.trajectory is None and tracker.controller is None
    _assert_zero(tracker.stale(5.0), TrackerState.NO_PATH)  # no odometry ever
    _assert_zero(tracker.control([0.0, 0.0, 0.0], 5.0), TrackerState.NO_PATH)
    assert tracker.stale(5.0 + 0.5 * tracker.ts) is None  # the odometry is fresh
    # stale odometry without a path is still "no path", not STALE_ODOMETRY
    _assert_zero(tracker.stale(5.0 + 10.0 * tracker.ts), TrackerState.NO_PATH)
    assert tracker.state is TrackerState.NO_PATH
    np.testing.assert_array_equal(tracker.last_command, np.zeros(2))


# --- 2. a timed path on its own clock -----------------------------------------------------

def test_a_timed_path_waits_for_its_start_then_matches_a_direct_loop(eight, lap):
    tracker = PathTracker(eight)
    ts, steps = tracker.ts, lap.steps
    prepared = tracker.prepare(_timed(lap.poses))
    assert prepared.start == T0 and prepared.trajectory.steps == steps
    np.testing.assert_allclose(prepared.trajectory.poses, lap.poses, rtol=0, atol=1e-12)
    assert tracker.trajectory is None  # preparing is pure

    robot = _Robot(tracker)
    start_pose = robot.pose
    assert "starts at" in tracker.offer(prepared, robot.pose, T0 - 1.0)
    for t in (T0 - 1.0, T0 - 0.6, T0 - 0.6 * ts):  # before the start (less half a sample)
        _assert_zero(tracker.control(robot.pose, t), TrackerState.WAITING)
        assert tracker.state is TrackerState.WAITING and tracker.trajectory is None

    wheels = []
    for k in range(steps):
        t = _clock(k) + 0.4 * ts * math.sin(1.7 * k)  # jittered stamps, within half a sample
        command = tracker.control(robot.pose, t)
        assert command.state is TrackerState.TRACKING and tracker.state is TrackerState.TRACKING
        assert command.sample == k == round((t - T0) / ts) and command.dropped == 0
        assert tracker.trajectory is prepared.trajectory and tracker.origin == T0
        wheels.append(command.wheel_speeds)
        robot.drive(command.wheel_speeds)

    # the same plant realisation, closed around a controller of its own
    config = tracker.config
    controller = build_controller("robust_lmpc", build.problem_on(eight, prepared.trajectory,
                                                                  tracker.envelope), config)
    assert controller is not prepared.controller
    direct = _Robot(tracker)
    np.testing.assert_array_equal(direct.pose, start_pose)
    poses = prepared.trajectory.poses
    controller.reset(tracking_error(direct.pose, poses[0]), np.zeros(2))
    expected = []
    for k in range(steps):
        expected.append(controller.step(tracking_error(direct.pose, poses[k])).wheel_speeds)
        direct.drive(expected[-1])
    np.testing.assert_allclose(wheels, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(robot.pose, direct.pose, rtol=0, atol=1e-12)


# --- 3. duplicate odometry ----------------------------------------------------------------

def test_odometry_for_a_sample_already_served_gives_no_command(eight, lap):
    tracker = PathTracker(eight)
    robot = _Robot(tracker)
    _start(tracker, _timed(lap.poses[:21]), robot)
    _track(tracker, robot, range(5))
    sample, last = tracker.controller.sample, tracker.last_command
    assert sample == 5
    for t in (_clock(4), _clock(4) + 0.4 * tracker.ts, _clock(3)):  # served samples 4 and 3
        assert tracker.control(robot.pose + [0.05, -0.05, 0.1], t) is None
        assert tracker.controller.sample == sample  # not advanced
        np.testing.assert_array_equal(tracker.last_command, last)
        assert tracker.state is TrackerState.TRACKING
    command = tracker.control(robot.pose, _clock(5))
    assert command.sample == 5 and command.dropped == 0


# --- 4. missed odometry -------------------------------------------------------------------

def test_missed_odometry_is_counted_and_the_controller_reanchors_on_the_clock(eight, lap):
    tracker = PathTracker(eight)
    robot = _Robot(tracker)
    _start(tracker, _timed(lap.poses[:31]), robot)
    _track(tracker, robot, range(5))
    for _ in range(3):  # samples 5, 6, 7: the robot moves on, no odometry arrives
        robot.drive(tracker.last_command)
    command = tracker.control(robot.pose, _clock(8) + 0.03)
    assert command.state is TrackerState.TRACKING
    assert command.sample == 8 and command.dropped == 3
    assert command.tube_gauge == 0.0  # re-anchored: e_bar = e
    assert tracker.controller.sample == 9
    robot.drive(command.wheel_speeds)
    later = tracker.control(robot.pose, _clock(9))
    assert later.sample == 9 and later.dropped == 0


# --- 5. the end of the path ---------------------------------------------------------------

def test_the_end_of_the_path_stops_the_robot_and_stays_complete(eight, lap):
    tracker = PathTracker(eight)
    robot = _Robot(tracker)
    prepared = _start(tracker, _timed(lap.poses[:11]), robot)
    assert prepared.trajectory.steps == 10
    commands = _track(tracker, robot, range(10))
    assert [c.sample for c in commands] == list(range(10))
    end = tracker.control(robot.pose, _clock(10))
    assert end.state is TrackerState.PATH_COMPLETE and "ended" in end.message
    assert tracker.state is TrackerState.PATH_COMPLETE and tracker.trajectory is None
    assert tracker.control(robot.pose, _clock(10)) is None  # that time has its answer
    # the stop ramp: both wheels scaled down together, by the profile's acceleration
    rate = eight.max_acceleration / (0.05 * (1.0 - 0.15))  # rad/s^2 (no wheel limit set)
    ramp = [commands[-1].wheel_speeds, end.wheel_speeds]
    for k in range(11, 20):
        command = tracker.control(robot.pose, _clock(k))
        assert command.state is TrackerState.PATH_COMPLETE and command.sample is None
        ramp.append(command.wheel_speeds)
    ramp = np.array(ramp)
    steps = np.abs(np.diff(ramp, axis=0))
    assert np.max(steps) <= rate * tracker.ts + 1e-9
    assert np.all(np.abs(np.diff(np.abs(ramp), axis=0)) >= -1e-12)  # never speeds up
    np.testing.assert_allclose(ramp[1:4, 0] / ramp[1:4, 1], ramp[1, 0] / ramp[1, 1])
    assert np.all(ramp[-1] == 0.0)
    _assert_zero(tracker.stale(_clock(30)), TrackerState.PATH_COMPLETE)
    assert tracker.state is TrackerState.PATH_COMPLETE
    np.testing.assert_array_equal(tracker.last_command, np.zeros(2))


# --- 6. stale odometry --------------------------------------------------------------------

def test_stale_odometry_stops_the_robot_and_tracking_resumes_from_rest(limited, lap):
    tracker = PathTracker(limited)
    ts = tracker.ts
    np.testing.assert_allclose(tracker.problem.wheel_step_limit, ts * A_MAX)
    step = ts * A_MAX
    robot = _Robot(tracker)
    prepared = _start(tracker, _timed(lap.poses[:41]), robot)
    commands = _track(tracker, robot, range(10))
    last = _clock(9)
    assert tracker.stale(last + 1.5 * ts) is None  # within two samples
    assert np.all(tracker.last_command != 0.0)
    stopped = tracker.stale(last + (STALE_SAMPLES + 0.5) * ts)
    assert stopped.state is TrackerState.STALE_ODOMETRY and "old" in stopped.message
    assert tracker.state is TrackerState.STALE_ODOMETRY
    assert tracker.trajectory is prepared.trajectory  # the path is kept
    # the stop ramp, one watchdog call a sample: within Ts a_max a sample, down to rest
    ramp = [commands[-1].wheel_speeds, stopped.wheel_speeds]
    for j in (3.5, 4.5, 5.5):
        command = tracker.stale(last + j * ts)
        assert command.state is TrackerState.STALE_ODOMETRY
        ramp.append(command.wheel_speeds)
    assert np.max(np.abs(np.diff(ramp, axis=0))) <= step + 1e-9
    assert np.all(ramp[-1] == 0.0) and np.all(tracker.last_command == 0.0)
    # a late odometry stamp given to the watchdog makes the odometry fresh again
    assert tracker.stale(last + 5.5 * ts, odometry_time=last + 4.0 * ts) is None

    for _ in range(3):  # samples 10, 11, 12 at rest
        robot.drive(np.zeros(2))
    resumed = _track(tracker, robot, range(13, 30))
    first = resumed[0]
    assert first.state is TrackerState.TRACKING and tracker.state is TrackerState.TRACKING
    assert first.sample == 13 and first.dropped == 3 and first.tube_gauge == 0.0
    assert np.all(np.abs(first.wheel_speeds) <= step + 1e-9)  # reset from the zero command
    wheels = np.array([np.zeros(2)] + [c.wheel_speeds for c in resumed])
    assert np.max(np.abs(np.diff(wheels, axis=0))) <= step + 1e-9
    assert max(np.max(np.abs(np.diff([c.wheel_speeds for c in commands], axis=0))),
               np.max(np.abs(commands[0].wheel_speeds))) <= step + 1e-9


# --- 7. a new path mid-run ----------------------------------------------------------------

def test_a_new_path_mid_run_is_reanchored_without_a_jump_beyond_the_limit(limited, lap):
    tracker = PathTracker(limited)
    ts = tracker.ts
    step = float(np.max(tracker.problem.wheel_step_limit))
    assert step == pytest.approx(ts * A_MAX)
    robot = _Robot(tracker)
    path_a = _start(tracker, _timed(lap.poses), robot)
    commands = _track(tracker, robot, range(100))
    # the lap's own profile respects the limit: from rest, the guard never has to clip
    assert not any(c.step.saturated for c in commands)

    # B: the same lap 0.3 m to the side, on the same clock
    shifted = lap.poses + [0.0, 0.3, 0.0]
    path_b = tracker.prepare(_timed(shifted))
    assert tracker.trajectory is path_a.trajectory  # preparing does not touch the path
    message = tracker.offer(path_b, robot.pose, _clock(100))
    assert "adopted at sample 100" in message, message
    assert tracker.trajectory is path_b.trajectory and tracker.origin == T0
    on_b = _track(tracker, robot, range(100, 160))
    assert [c.sample for c in on_b] == list(range(100, 160))
    assert all(c.dropped == 0 for c in on_b)
    offset = np.hypot(*(robot.pose[:2] - path_b.trajectory.poses[160, :2]))
    assert offset < 0.05  # it has joined B (0.3 m away at the switch)

    # C: an untimed path of waypoints through the robot's neighbourhood, starting behind it
    x, y, theta = robot.pose
    forward, left = np.array([np.cos(theta), np.sin(theta)]), np.array([-np.sin(theta),
                                                                         np.cos(theta)])
    local = [(-0.6, 0.0), (0.4, 0.02), (1.4, 0.1), (2.4, 0.3), (3.4, 0.6)]
    points = np.array([[x, y] + a * forward + b * left for a, b in local])
    path_c = tracker.prepare(PathPoses(np.column_stack([points, np.zeros(len(local))])))
    assert path_c.start is None
    trajectory = path_c.trajectory
    now = _clock(160)
    window = sum(1 for k in range(trajectory.steps) if k * ts < ANCHOR_WINDOW)
    nearest = int(np.argmin(np.hypot(*(trajectory.poses[:window, :2] - robot.pose[:2]).T)))
    assert 0 < nearest < window
    message = tracker.offer(path_c, robot.pose, now)
    assert f"adopted at sample {nearest} of {trajectory.steps}" in message, message
    assert tracker.trajectory is trajectory
    assert tracker.origin == pytest.approx(now - nearest * ts, abs=1e-9)
    on_c = _track(tracker, robot, range(160, 160 + trajectory.steps - nearest))
    assert [c.sample for c in on_c] == list(range(nearest, trajectory.steps))
    assert all(c.dropped == 0 and c.state is TrackerState.TRACKING for c in on_c)
    end = tracker.control(robot.pose, _clock(160 + trajectory.steps - nearest))
    _assert_zero(end, TrackerState.PATH_COMPLETE)

    # from rest, through both switches: no step beyond Ts a_max on either wheel
    wheels = np.array([np.zeros(2)] + [c.wheel_speeds for c in commands + on_b + on_c])
    assert np.max(np.abs(np.diff(wheels, axis=0))) <= step + 1e-9


def test_an_untimed_path_is_joined_at_its_nearest_sample_within_the_anchor_window(eight):
    tracker = PathTracker(eight)
    ts = tracker.ts
    line = np.column_stack([np.linspace(0.0, 8.0, 9), np.zeros(9), np.zeros(9)])
    cruise = tracker.limits.max_speed  # a robot moving at the path's cruise speed
    wheels = tracker.robot.wheel_speeds(cruise, 0.0)
    prepared = tracker.prepare(PathPoses(line), wheels)
    trajectory = prepared.trajectory
    window = math.ceil(ANCHOR_WINDOW / ts)
    assert prepared.start is None and trajectory.steps > window

    message = tracker.adopt(prepared, [1.0, 0.05, 0.0], 50.0)
    nearest = int(np.argmin(np.abs(trajectory.poses[:window, 0] - 1.0)))
    assert 0 < nearest < window - 1
    assert f"adopted at sample {nearest} " in message, message
    assert tracker.origin == pytest.approx(50.0 - nearest * ts, abs=1e-9)
    command = tracker.control([1.0, 0.05, 0.0], 50.0)
    assert command.sample == nearest and command.state is TrackerState.TRACKING

    # a robot far along the path joins it at the window's end, not at its nearest sample
    message = tracker.adopt(prepared, [7.5, 0.0, 0.0], 60.0)
    assert f"adopted at sample {window - 1} " in message, message
    assert np.hypot(*(trajectory.poses[window - 1, :2] - [7.5, 0.0])) > 1.0


def test_a_path_from_rest_is_re_timed_from_where_the_robot_stands(eight):
    """A path timed from rest, the robot at rest 1 m along it: joining at the nearest
    sample would ask for that sample's speed at once; the path is re-timed from there,
    from rest, and its first command is within the start ramp."""
    tracker = PathTracker(eight)
    line = np.column_stack([np.linspace(0.0, 8.0, 9), np.zeros(9), np.zeros(9)])
    prepared = tracker.prepare(PathPoses(line), np.zeros(2))
    message = tracker.adopt(prepared, [1.0, 0.05, 0.0], 50.0)
    joined = tracker.trajectory
    assert "adopted at sample 0 " in message and joined is not prepared.trajectory
    assert np.hypot(*(joined.poses[0, :2] - [1.0, 0.0])) < 0.05  # from the robot's point
    assert joined.speeds[0] <= tracker.limits.max_acceleration * tracker.ts * (1 + 1e-6)
    np.testing.assert_allclose(joined.poses[-1, :2], [8.0, 0.0], atol=1e-6)  # to the end
    command = tracker.control([1.0, 0.05, 0.0], 50.0)
    assert command.mode == "ramp" and np.max(np.abs(command.wheel_speeds)) < 2.0


# --- 8. a path outside the envelope -------------------------------------------------------

def test_a_path_outside_the_envelope_is_rejected_and_the_tracked_path_kept(eight, lap):
    tracker, twin = PathTracker(eight), PathTracker(eight)
    robot, twin_robot = _Robot(tracker), _Robot(twin)
    prepared = _start(tracker, _timed(lap.poses[:31]), robot)
    _start(twin, _timed(lap.poses[:31]), twin_robot)
    _track(tracker, robot, range(5))
    _track(twin, twin_robot, range(5))
    controller, sample = tracker.controller, tracker.controller.sample

    faster = figure_eight_trajectory(6.0, 40.0, tracker.ts)  # v_r up to 0.67 m/s
    with pytest.raises(PathRejected) as refused:
        tracker.prepare(_timed(faster.poses, _clock(5)))
    text = _one_line(refused)
    assert text.startswith("path refused") and "envelope" in text
    assert tracker.envelope.describe() in text
    fastest = figure_eight_trajectory(6.0, 20.0, tracker.ts)  # beyond the wheel limits too
    with pytest.raises(PathRejected) as refused:
        tracker.prepare(_timed(fastest.poses, _clock(5)))
    assert _one_line(refused).startswith("path refused")

    assert tracker.trajectory is prepared.trajectory and tracker.controller is controller
    assert tracker.controller.sample == sample and tracker.state is TrackerState.TRACKING
    ours = _track(tracker, robot, range(5, 30))
    theirs = _track(twin, twin_robot, range(5, 30))
    assert [c.sample for c in ours] == list(range(5, 30))
    np.testing.assert_array_equal([c.wheel_speeds for c in ours],
                                  [c.wheel_speeds for c in theirs])


# --- 9. untimed paths ---------------------------------------------------------------------

GENTLE = np.array([[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [2.0, 0.4, 0.0], [3.0, 0.9, 0.0]])


def test_an_untimed_path_is_timed_inside_a_declared_envelope(eight):
    declared = dataclasses.replace(eight, envelope_speed=(0.15, 0.5),
                                   envelope_turn_rate=(-0.4, 0.4))
    tracker = PathTracker(declared)
    assert tracker.envelope.speed == (0.15, 0.5)
    assert tracker.envelope.turn_rate == (-0.4, 0.4)
    moving = tracker.robot.wheel_speeds(0.3, 0.0)  # the robot runs at 0.3 m/s
    prepared = tracker.prepare(PathPoses(GENTLE), moving)
    assert prepared.start is None
    trajectory = prepared.trajectory
    first, last = prepared.tube  # the samples before and after: the ramp to and from rest
    assert first == 0 < last < trajectory.steps  # moving at the start, at rest at the end
    v, w = trajectory.velocities(first, last - first)
    assert tracker.envelope.contains(v, w)
    # inside, by the profile's inset (2 %), to the sampling's rounding
    assert np.all(v >= 0.15) and np.all(v <= 0.98 * 0.5 + 1e-4)
    assert np.all(np.abs(w) <= 0.98 * 0.4 + 1e-4)
    assert abs(trajectory.speeds[0] - 0.3) <= declared.max_acceleration * tracker.ts
    np.testing.assert_allclose(trajectory.poses[0, :2], GENTLE[0, :2], atol=1e-9)
    np.testing.assert_allclose(trajectory.poses[-1, :2], GENTLE[-1, :2], atol=0.05)


def test_an_untimed_path_the_scenarios_own_envelope_cannot_hold_is_rejected(eight):
    line = dataclasses.replace(eight, reference_kind="line")  # v_r = 0.4, omega_r = 0
    tracker = PathTracker(line)
    with pytest.raises(PathRejected) as refused:
        tracker.prepare(PathPoses(GENTLE))
    text = _one_line(refused)
    assert text.startswith("path refused") and "envelope" in text
    assert tracker.envelope.describe() in text
    assert tracker.state is TrackerState.NO_PATH and tracker.trajectory is None


# --- 10. bad input ------------------------------------------------------------------------

@pytest.mark.parametrize("poses, times", [
    ([[0.0, 0.0, 0.0]], None),  # one pose
    ([[0.0, 0.0, 0.0]], [0.0]),
    ([0.0, 1.0, 2.0], None),  # not n x 3
    ([[0.0, 0.0], [1.0, 0.0]], None),
    (np.zeros((2, 3, 1)), None),
    ([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [0.0, 1.0, 2.0]),  # one time too many
    ([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], [0.0]),
], ids=["one_pose", "one_timed_pose", "flat", "two_columns", "three_dims", "times_more",
        "times_fewer"])
def test_a_malformed_path_message_is_rejected_in_one_line(poses, times):
    with pytest.raises(PathRejected) as refused:
        PathPoses(poses, times)
    assert "path" in _one_line(refused)


def test_a_path_that_cannot_be_timed_is_rejected_in_one_line(eight):
    tracker = PathTracker(eight)
    poses = np.column_stack([np.linspace(0.0, 2.0, 5), np.zeros(5), np.zeros(5)])
    for path in (PathPoses(poses, [0.0, 1.0, 1.0, 2.0, 3.0]),  # times that do not increase
                 PathPoses(poses[::-1], np.arange(5.0)),  # driving backwards
                 PathPoses(np.where(np.eye(5, 3) > 0, np.nan, poses))):  # not finite
        with pytest.raises(PathRejected) as refused:
            tracker.prepare(path)
        assert _one_line(refused).startswith("path refused")
    with pytest.raises(ParameterError) as refused:
        tracker.prepare(poses)  # not a PathPoses
    _one_line(refused)


@pytest.mark.parametrize("pose, time", [
    ([np.nan, 0.0, 0.0], 1.0), ([0.0, np.inf, 0.0], 1.0), ([0.0, 0.0, -np.inf], 1.0),
    ([0.0, 0.0], 1.0), ([[0.0, 0.0, 0.0]], 1.0), ([0.0, 0.0, 0.0], np.nan),
    ([0.0, 0.0, 0.0], np.inf),
], ids=["nan_x", "inf_y", "inf_theta", "two_numbers", "row", "nan_time", "inf_time"])
def test_bad_odometry_raises_a_parameter_error(eight, pose, time):
    tracker = PathTracker(eight)
    with pytest.raises(ParameterError) as refused:
        tracker.control(pose, time)
    assert "odometry" in _one_line(refused)
    assert tracker.state is TrackerState.NO_PATH
    _assert_zero(tracker.stale(1.0), TrackerState.NO_PATH)  # it did not count as odometry


def test_a_tracker_needs_a_scenario_and_a_known_controller(eight):
    for scenario in (str(EXAMPLES / "figure_eight.toml"), None, build.problem(eight)):
        with pytest.raises(ParameterError) as refused:
            PathTracker(scenario)
        assert "Scenario" in _one_line(refused)
    with pytest.raises(ParameterError) as refused:
        PathTracker(eight, "pid")
    assert "robust_lmpc" in _one_line(refused)


# --- 11. the twist ------------------------------------------------------------------------

def test_the_twist_is_the_wheel_speeds_without_slip(eight, lap):
    tracker = PathTracker(eight)
    robot = _Robot(tracker)
    _start(tracker, _timed(lap.poses[:41]), robot)
    commands = _track(tracker, robot, range(40))
    r, h = tracker.robot.wheel_radius, tracker.robot.track_width
    for command in commands:
        w_l, w_r = command.wheel_speeds
        assert command.speed == pytest.approx(r * (w_l + w_r) / 2.0, rel=1e-12, abs=1e-15)
        assert command.turn_rate == pytest.approx(r * (w_r - w_l) / h, rel=1e-12, abs=1e-15)
        # a base controller without slip turns the twist back into the same wheel speeds
        half = 0.5 * command.turn_rate * h
        np.testing.assert_allclose([(command.speed - half) / r, (command.speed + half) / r],
                                   command.wheel_speeds, rtol=1e-12, atol=1e-12)
    assert min(c.speed for c in commands[5:]) > 0.1  # it moves forwards


# --- 12. status ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["robust_lmpc", "lmpc"])
def test_the_status_is_json_ready(eight, lap, name):
    tracker = PathTracker(eight, name)
    robot = _Robot(tracker)
    waiting = tracker.prepare(_timed(lap.poses[:61]))
    tracker.offer(waiting, robot.pose, T0 - 1.0)
    statuses = [tracker.control(robot.pose, T0 - 1.0).status()]
    commands = _track(tracker, robot, range(60))
    statuses += [c.status() for c in commands]
    statuses.append(tracker.control(robot.pose, _clock(60)).status())
    for status in statuses:
        assert STATUS_KEYS <= set(status)
        assert json.loads(json.dumps(status, allow_nan=False)) == status
    assert statuses[0]["state"] == "waiting" and statuses[0]["qp_status"] is None
    assert statuses[-1]["state"] == "path_complete" and statuses[-1]["sample"] is None
    tracking = statuses[1:-1]
    assert [s["sample"] for s in tracking] == list(range(60))
    assert all(s["state"] == "tracking" and s["dropped"] == 0 for s in tracking)
    assert all(s["slip_estimate"] is None for s in statuses)
    optimal = sum(s["qp_status"] == "optimal" for s in tracking)
    assert optimal >= 0.9 * len(tracking)
    assert all(isinstance(s["plan_source"], str) and isinstance(s["saturated"], bool)
               and isinstance(s["recovered"], bool) for s in tracking)
    if name == "lmpc":
        assert all(s["tube_gauge"] is None for s in statuses)
        return
    for command in commands:
        gauge = command.tube_gauge
        assert isinstance(gauge, float) and math.isfinite(gauge) and gauge >= 0.0
        if not command.step.recovered:
            assert gauge <= 1.0 + 1e-6  # inside Z unless the tube was left
    assert commands[0].tube_gauge == 0.0  # e_bar = e at the start


# --- 13. the slip estimate ----------------------------------------------------------------

def test_with_the_slip_estimated_the_status_carries_the_estimate(eight, lap):
    tracker = PathTracker(dataclasses.replace(eight, estimate_slip=True))
    robot = _Robot(tracker)
    _start(tracker, _timed(lap.poses[:21]), robot)
    commands = _track(tracker, robot, range(20))
    for command in commands:
        estimate = command.status()["slip_estimate"]
        assert isinstance(estimate, list) and len(estimate) == 2
        assert all(0.0 <= value < 1.0 for value in estimate)


# --- bugs: the odometry clock -------------------------------------------------------------

def test_an_out_of_order_odometry_message_does_not_turn_the_watchdog_back(eight, lap):
    tracker = PathTracker(eight)
    robot = _Robot(tracker)
    _start(tracker, _timed(lap.poses[:21]), robot)
    _track(tracker, robot, range(5))
    assert tracker.control(robot.pose, _clock(3)) is None  # late: sample 3 was served
    # the newest odometry (sample 4) is 1.5 samples old: not stale
    assert tracker.stale(_clock(4) + 1.5 * tracker.ts) is None


def test_a_path_offered_after_its_sample_was_served_counts_no_dropped_odometry(eight, lap):
    tracker = PathTracker(eight)
    robot = _Robot(tracker)
    _start(tracker, _timed(lap.poses[:31]), robot)
    _track(tracker, robot, range(5))
    # as the node's watchdog does: offer at the stamp of the last odometry (sample 4)
    replacement = tracker.prepare(_timed(lap.poses[:31]))
    # sample 4 was served on the old path: the new one starts at 5
    assert "adopted at sample 5" in tracker.offer(replacement, robot.pose, _clock(4))
    command = tracker.control(robot.pose, _clock(5))  # every odometry arrived
    assert command.sample == 5 and command.dropped == 0


def test_a_path_offered_after_its_sample_was_served_does_not_serve_it_again(eight, lap):
    tracker = PathTracker(eight)
    robot = _Robot(tracker)
    _start(tracker, _timed(lap.poses[:31]), robot)
    _track(tracker, robot, range(5))
    replacement = tracker.prepare(_timed(lap.poses[:31]))
    tracker.offer(replacement, robot.pose, _clock(4))
    assert tracker.control(robot.pose, _clock(4)) is None  # sample 4 has its command


def test_a_pending_path_refused_at_adoption_leaves_the_tracked_path_tracking(eight, lap):
    tracker = PathTracker(eight)
    robot = _Robot(tracker)
    tracked = _start(tracker, _timed(lap.poses[:41]), robot)
    _track(tracker, robot, range(5))
    short = tracker.prepare(_timed(lap.poses[10:14], _clock(10)))  # 3 samples from t_10
    assert "starts at" in tracker.offer(short, robot.pose, _clock(5))
    for _ in range(10):  # samples 5..14: no odometry arrives; the short path ends meanwhile
        robot.drive(tracker.last_command)
    command = tracker.control(robot.pose, _clock(15))
    assert tracker.trajectory is tracked.trajectory
    assert command.state is TrackerState.TRACKING and tracker.state is TrackerState.TRACKING
    assert command.sample == 15 and command.dropped == 10


def test_an_untimed_path_under_an_acceleration_limit_is_timed_for_the_tube(eight):
    """With the default acceleration share (0.5) the profile's sampled steps (up to
    1.2 Ts share a_max = 2.4 rad/s) would pass the tube's tightened wheel step: the tracker
    fits the share to the tube, so the path is accepted and every feedforward step of it
    stays within the tightened step."""
    tracker = PathTracker(dataclasses.replace(eight, wheel_acceleration=A_MAX))
    room = tracker.tube.step_room
    assert room is not None
    assert 1.2 * tracker.ts * 0.5 * A_MAX >= np.min(room)  # the default would not fit
    assert tracker.limits.acceleration_share < 0.5
    prepared = tracker.prepare(PathPoses(GENTLE))
    trajectory = prepared.trajectory
    feedforward = tracker.robot.wheel_speeds(trajectory.speeds, trajectory.turn_rates)
    assert np.all(np.abs(np.diff(feedforward, axis=0)) < room)


def test_a_declared_envelope_is_the_tube_s_whatever_the_scenario_s_reference():
    """examples/ros_robot.toml declares the envelope planner paths are timed in; on the
    paper's circle too the declared envelope, not the circle's point, is the tube's."""
    from rlmpc.studies.scenario import paper_scenario

    circle = dataclasses.replace(paper_scenario(), envelope_speed=(0.15, 0.5),
                                 envelope_turn_rate=(-0.4, 0.4))
    assert PathTracker(circle).envelope.speed == (0.15, 0.5)
    robot = load_scenario(EXAMPLES / "ros_robot.toml")
    tracker = PathTracker(robot)
    assert tracker.envelope.speed == (0.15, 0.5)
    assert tracker.envelope.turn_rate == (-0.4, 0.4)
    prepared = tracker.prepare(PathPoses(GENTLE))
    first, last = prepared.tube
    v, w = prepared.trajectory.velocities(first, last - first)
    assert tracker.envelope.contains(v, w)
