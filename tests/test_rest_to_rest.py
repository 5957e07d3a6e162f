"""From rest to rest: untimed paths timed from the robot's speed to rest, the ramp mode below
the envelope, and the stop ramp at the end of a path and on stale odometry (rlmpc.ros.rest,
rlmpc.model.profile ramps, rlmpc.ros.tracker)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from rlmpc.control.qp import QPStatus
from rlmpc.errors import ParameterError
from rlmpc.model.error_model import tracking_error
from rlmpc.model.paths import _profile_times, waypoint_trajectory
from rlmpc.model.profile import SpeedLimits, ramp_points, speed_profile
from rlmpc.ros.rest import guarded, stop_command
from rlmpc.ros.tracker import STALE_SAMPLES, PathPoses, PathTracker, TrackerState
from rlmpc.studies.experiment import draw_realisation, make_plant
from rlmpc.studies.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
A_MAX = 20.0  # rad/s^2
PAPER_E0 = np.array([-0.10, -0.20, -0.20])
BEND = np.array([[0.0, 0.0], [1.0, 0.1], [2.0, 0.4], [3.0, 0.9], [4.0, 1.0]])
T0 = 50.0


@pytest.fixture(scope="module")
def limited():
    """The figure-eight scenario with a declared envelope and Ts a_max = 4 rad/s."""
    eight = load_scenario(EXAMPLES / "figure_eight.toml")
    return dataclasses.replace(eight, envelope_speed=(0.15, 0.5),
                               envelope_turn_rate=(-0.4, 0.4), wheel_acceleration=A_MAX,
                               acceleration_share=0.25)


def _limits(**changes):
    return dataclasses.replace(SpeedLimits(min_speed=0.2, max_speed=0.5, max_turn_rate=0.4),
                               **changes)


# --- the profile -------------------------------------------------------------------------

def test_a_profile_from_rest_to_rest_ramps_only_at_its_ends():
    kappa = np.full(400, 0.2)
    ds = 0.01
    limits = _limits(start_speed=0.0, end_speed=0.0)
    v = speed_profile(kappa, ds, limits)
    assert v[0] == 0.0 and v[-1] == 0.0
    ramp = ramp_points(v, limits.min_speed)
    assert ramp[0] and ramp[-1] and not ramp[200]
    inner = np.flatnonzero(~ramp)
    assert not np.any(ramp[inner[0]:inner[-1] + 1])  # two ramps, nothing slow in between
    assert np.all(v[~ramp] >= limits.min_speed * (1 - 1e-9))
    # the ramps obey the path acceleration: v^2 grows by at most 2 a ds a point
    assert np.all(np.abs(np.diff(v ** 2)) <= 2 * limits.max_acceleration * ds * (1 + 1e-9))
    # the default limits have no ramp, as before
    assert not np.any(ramp_points(speed_profile(kappa, ds, _limits()), 0.2))


def test_the_time_of_a_ramp_is_exact_at_constant_acceleration():
    a, ds = 0.5, 0.001
    s = np.arange(0, 1001) * ds
    v = np.sqrt(2 * a * s)  # from rest at constant acceleration: t = v / a
    # every step slower than min_speed = 2 m/s: all of it is timed as a ramp
    np.testing.assert_allclose(_profile_times(v, ds, 2.0), v / a, rtol=1e-12, atol=1e-15)
    fast = np.linspace(0.3, 0.5, 50)  # no ramp: the trapezoid in 1/v, as before
    expected = np.concatenate(([0.0], np.cumsum(0.5 * ds * (1 / fast[1:] + 1 / fast[:-1]))))
    np.testing.assert_array_equal(_profile_times(fast, ds, 0.2), expected)


def test_a_waypoint_path_to_rest_ends_on_its_last_point():
    limits = _limits(start_speed=0.0, end_speed=0.0, wheel_acceleration_limit=A_MAX,
                     acceleration_share=0.25)
    trajectory = waypoint_trajectory(BEND, 0.2, limits)
    assert trajectory.speeds[0] < 0.5 * limits.max_acceleration * 0.2 * (1 + 1e-6)
    np.testing.assert_allclose(trajectory.poses[-1, :2], BEND[-1], atol=1e-9)
    assert trajectory.speeds[-1] < 0.1
    wheels = limits.robot.wheel_speeds(trajectory.speeds, trajectory.turn_rates)
    steps = np.abs(np.diff(np.vstack([np.zeros(2), wheels, np.zeros(2)]), axis=0))
    assert np.max(steps) <= 1.2 * 0.2 * 0.25 * A_MAX  # from and to rest within the share


@pytest.mark.parametrize("changes, words", [
    ({"start_speed": -0.1}, "start_speed must lie in [0, max_speed]"),
    ({"end_speed": 0.6}, "end_speed must lie in [0, max_speed]"),
    ({"end_speed": 0.0, "wheel_speed_bounds": (2.0, 20.0), "wheel_margin": 1.0},
     "passes wheel speeds near 0"),
])
def test_a_start_or_end_speed_out_of_range_is_refused(changes, words):
    with pytest.raises(ParameterError) as refused:
        _limits(**changes)
    assert words in str(refused.value)


# --- the stop ramp -----------------------------------------------------------------------

def test_the_stop_ramp_scales_both_wheels_within_the_rate():
    w = np.array([8.0, -2.0])
    nxt = stop_command(w, 20.0, 1.0, 0.2)  # elapsed clipped to Ts: 4 rad/s at most
    np.testing.assert_allclose(nxt, [4.0, -1.0])
    np.testing.assert_allclose(stop_command(w, 20.0, 0.1, 0.2), [6.0, -1.5])
    np.testing.assert_array_equal(stop_command(np.array([3.0, 1.0]), 20.0, 0.2, 0.2),
                                  np.zeros(2))
    np.testing.assert_array_equal(stop_command(w, 20.0, 0.0, 0.2), w)  # no time, no change
    np.testing.assert_allclose(stop_command(w, 20.0, -1.0, 0.2), [4.0, -1.0])  # clock back
    out, clipped = guarded(np.array([10.0, 0.0]), np.array([2.0, 2.0]), (-20.0, 20.0),
                           np.array([4.0, 4.0]))
    np.testing.assert_array_equal(out, [6.0, 0.0])
    assert clipped


def _robot(tracker, e0=PAPER_E0):
    """The scenario's slipping robot at rest at the error e0 of the scenario's reference."""
    config, problem = tracker.config, tracker.problem
    plant = make_plant(config, problem, draw_realisation(config, problem, config.seed, 400),
                       config.seed)
    plant.reset(e0, rolling=False)
    return plant


def _drive(tracker, plant, samples, start=0):
    commands = []
    for k in range(start, start + samples):
        command = tracker.control(plant.pose, T0 + k * tracker.ts)
        commands.append(command)
        plant.step(k, command.wheel_speeds)
    return commands


def test_a_path_from_rest_to_rest_keeps_every_wheel_step_within_ts_a_max(limited):
    tracker = PathTracker(limited)
    plant = _robot(tracker, np.zeros(3))
    x, y, theta = plant.pose
    heading = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    points = BEND @ heading.T + [x, y]
    prepared = tracker.prepare(PathPoses(np.column_stack([points, np.zeros(len(BEND))])),
                               np.zeros(2))
    first, last = prepared.tube
    trajectory = prepared.trajectory
    assert 0 < first < last < trajectory.steps  # a start ramp and an end ramp
    assert "adopted at sample 0" in tracker.offer(prepared, plant.pose, T0)
    commands = _drive(tracker, plant, trajectory.steps + 6)
    modes = [c.mode for c in commands[:trajectory.steps]]
    assert modes == ["ramp"] * first + ["tube"] * (last - first) + ["ramp"] * (
        trajectory.steps - last)
    entering = commands[first]
    assert entering.tube_gauge == 0.0  # re-anchored on the measurement: e - e_bar = 0
    after = commands[trajectory.steps:]
    assert all(c.state is TrackerState.PATH_COMPLETE for c in after)
    wheels = np.array([np.zeros(2)] + [c.wheel_speeds for c in commands])
    assert np.max(np.abs(np.diff(wheels, axis=0))) <= 0.2 * A_MAX + 1e-9
    assert np.all(wheels[-1] == 0.0)  # at rest at the end
    assert np.hypot(*(plant.pose[:2] - points[-1])) < 0.05
    # the ramps are the guarded feedforward (no step); the tube mode's solves are optimal
    assert all(c.step is None for c in commands if c.mode == "ramp")
    assert all(c.step.status == QPStatus.OPTIMAL for c in commands[first:last])


def test_a_robot_at_rest_at_the_paper_error_stays_inside_e(limited):
    tracker = PathTracker(limited)
    plant = _robot(tracker)
    reference = tracker.problem.model.reference
    path = np.column_stack([reference.poses[:120:4, :2], np.zeros(30)])
    prepared = tracker.prepare(PathPoses(path), np.zeros(2))
    message = tracker.offer(prepared, plant.pose, T0)
    assert "adopted" in message, message
    bound = np.asarray(limited.error_limit)
    wheels = [np.zeros(2)]
    for k in range(prepared.trajectory.steps):
        if tracker.trajectory is None:
            break
        # against the reference tracked now (time scaling may have re-timed the path)
        sample = round((T0 + k * tracker.ts - tracker.origin) / tracker.ts)
        error = tracking_error(plant.pose, tracker.trajectory.poses[sample])
        assert np.all(np.abs(error) <= bound), (k, error)
        command = tracker.control(plant.pose, T0 + k * tracker.ts)
        wheels.append(command.wheel_speeds)
        plant.step(k, command.wheel_speeds)
    assert np.max(np.abs(np.diff(wheels, axis=0))) <= 0.2 * A_MAX + 1e-9


def test_a_watchdog_faster_than_ts_ramps_by_the_time_elapsed(limited):
    tracker = PathTracker(limited)
    plant = _robot(tracker, np.zeros(3))
    prepared = tracker.prepare(PathPoses(np.column_stack([BEND, np.zeros(len(BEND))])
                                         + [*plant.pose[:2], 0.0]), np.zeros(2))
    tracker.offer(prepared, plant.pose, T0)
    commands = _drive(tracker, plant, 12)
    last = T0 + 11 * tracker.ts
    ramp = [commands[-1].wheel_speeds]
    now = last + (STALE_SAMPLES + 0.5) * tracker.ts
    while True:
        command = tracker.stale(now)
        assert command.state is TrackerState.STALE_ODOMETRY
        ramp.append(command.wheel_speeds)
        if np.all(command.wheel_speeds == 0.0):
            break
        now += 0.5 * tracker.ts
    steps = np.max(np.abs(np.diff(ramp, axis=0)), axis=1)
    assert steps[0] <= 0.2 * A_MAX + 1e-9  # the first after 2.5 samples: one Ts a_max
    assert np.all(steps[1:] <= 0.1 * A_MAX + 1e-9)  # then half a sample each
    assert len(ramp) >= 3


def test_the_emergency_stop_is_an_immediate_zero_and_drops_the_path(limited):
    tracker = PathTracker(limited)
    plant = _robot(tracker, np.zeros(3))
    prepared = tracker.prepare(PathPoses(np.column_stack([BEND, np.zeros(len(BEND))])
                                         + [*plant.pose[:2], 0.0]), np.zeros(2))
    tracker.offer(prepared, plant.pose, T0)
    commands = _drive(tracker, plant, 15)
    assert np.max(np.abs(commands[-1].wheel_speeds)) > 0.2 * A_MAX  # beyond one ramp step
    stop = tracker.emergency_stop()
    assert stop.state is TrackerState.EMERGENCY_STOP and tracker.trajectory is None
    np.testing.assert_array_equal(stop.wheel_speeds, np.zeros(2))
    later = tracker.control(plant.pose, T0 + 15 * tracker.ts)
    assert later.state is TrackerState.EMERGENCY_STOP
    np.testing.assert_array_equal(later.wheel_speeds, np.zeros(2))
    assert later.status()["state"] == "emergency_stop"
