"""Time scaling: the speed-scale law (rlmpc.control.time_scaling), the slowed reference and
the run report (rlmpc.ros.scaling), the path progress (rlmpc.model.progress), and the
tracker slowing an untimed path down when the robot cannot keep up."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from rlmpc.control.time_scaling import SpeedScale, SpeedScaleLaw
from rlmpc.errors import ParameterError
from rlmpc.model.paths import time_geometry, waypoint_geometry, waypoint_trajectory
from rlmpc.model.profile import SAMPLED_ACCELERATION_SLACK, SpeedLimits
from rlmpc.model.progress import PathProgress
from rlmpc.model.reference import SpeedEnvelope
from rlmpc.ros.rest import tube_samples
from rlmpc.ros.scaling import COMPLETION_DISTANCE, RunReport, slowed
from rlmpc.ros.tracker import PathPoses, PathTracker, TrackerState
from rlmpc.studies.experiment import draw_realisation, make_plant
from rlmpc.studies.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CIRCLE = np.column_stack([3 * np.cos(np.linspace(0, 2 * np.pi, 73)),
                          -3 * np.sin(np.linspace(0, 2 * np.pi, 73))])
LIMITS = SpeedLimits(min_speed=0.2, max_speed=0.5, max_turn_rate=0.4)


# --- the law -----------------------------------------------------------------------------

def test_without_a_trigger_sigma_stays_one():
    scale = SpeedScale()
    for _ in range(500):
        assert not scale.update(False, False, 0.3, 0.5, 0.5)
    assert scale.sigma == 1.0 and scale.triggers == 0 and scale.changes == 0


def test_a_trigger_lowers_sigma_to_what_the_floor_delivers_and_calm_raises_it_back():
    law = SpeedScaleLaw(sigma_min=0.3, step_down=0.1, step_up=0.05, calm_samples=4,
                        hold_samples=2, margin=0.8, release_samples=40)
    scale = SpeedScale(law)
    assert scale.update(True, False, 0.0, 0.25, 0.5)  # delivered 0.8 * 0.25 / 0.5 = 0.4
    assert scale.sigma == pytest.approx(0.4)
    assert not scale.update(True, False, 0.0, 0.25, 0.5)  # held: one sample since the change
    assert scale.update(False, True, 0.0, 0.5, 0.5)  # saturated: at least step_down
    assert scale.sigma == pytest.approx(0.3)
    scale.update(True, False, 0.0, 0.0, 0.5)
    assert scale.sigma == pytest.approx(0.3)  # never below sigma_min
    sigmas = []
    for _ in range(80):  # 14 raises of 0.05, one each 4 calm samples, paused at the ceiling
        scale.update(False, False, 0.0, 0.5, 0.5)
        sigmas.append(scale.sigma)
    assert sigmas[2] == pytest.approx(0.3)  # not before 4 calm samples
    assert sigmas[3] == pytest.approx(0.35)
    # up to what the floor delivered at the first trigger (0.25 of 0.5), until 40 calm samples
    assert max(sigmas[:39]) == pytest.approx(0.5) and sigmas[15] == pytest.approx(0.5)
    assert np.all(np.diff(sigmas) <= 0.05 + 1e-12) and sigmas[-1] == 1.0


def _raises_after_a_failed_raise_stay_below_it(law: SpeedScaleLaw, seed: int) -> int:
    """Random triggers and measured speeds through the law: once a trigger follows a raise
    at level s, sigma never exceeds s again until release_samples calm samples in a row
    have passed (the ceiling's invariant); returns how many such triggers were checked."""
    rng = np.random.default_rng(seed)
    scale, cap = SpeedScale(law), 0.5
    raised, bound, calm, checked = True, 1.0, 0, 0
    for k in range(4000):
        burst = (k // 200) % 2 == 0  # stretches with frequent triggers, then quiet ones
        trigger = bool(rng.random() < (0.08 if burst else 0.002))
        before = scale.sigma
        changed = scale.update(trigger, False, 0.0, cap * rng.uniform(0.2, 1.1), cap)
        calm = 0 if trigger else calm + 1
        if trigger and raised:
            bound, checked = min(bound, before), checked + 1
        if calm >= law.release_samples:
            bound = 1.0
        assert scale.sigma <= bound + 1e-15, (k, scale.sigma, bound)
        assert scale.sigma <= max(before, scale.ceiling)  # no raise past the ceiling
        if changed:
            raised = scale.sigma > before
    return checked


@pytest.mark.parametrize("seed", range(4))
def test_after_a_trigger_that_follows_a_raise_sigma_stays_below_that_level(seed):
    law = SpeedScaleLaw(calm_samples=5, hold_samples=2, release_samples=120)
    assert _raises_after_a_failed_raise_stay_below_it(law, seed) > 5


def test_the_ceiling_is_released_after_a_long_calm_stretch():
    law = SpeedScaleLaw(calm_samples=3, hold_samples=1, release_samples=30)
    scale = SpeedScale(law)
    assert scale.update(True, False, 0.0, 0.35, 0.5)  # 1 -> 0.85 * 0.7 = 0.595
    assert scale.ceiling == pytest.approx(0.7)  # what the floor delivered: 0.35 of 0.5
    levels = [scale.sigma]
    for _ in range(29):
        scale.update(False, False, 0.0, 0.5, 0.5)
        levels.append(scale.sigma)
    assert max(levels) == pytest.approx(0.7)  # 0.595, 0.645, then up to the ceiling only
    assert levels[-1] == max(levels)  # and held there while the ceiling stands
    for _ in range(40):
        scale.update(False, False, 0.0, 0.5, 0.5)
    assert scale.ceiling == 1.0 and scale.sigma > 0.9  # released: raised on towards 1


def test_the_lag_triggers_only_when_asked_to():
    off, on = SpeedScale(), SpeedScale(SpeedScaleLaw(lag=0.2))
    assert not off.update(False, False, 0.5, 0.1, 0.5)
    assert on.update(False, False, 0.5, 0.1, 0.5) and on.sigma < 1.0


@pytest.mark.parametrize("changes, words", [
    ({"sigma_min": 0.0}, "sigma_min"), ({"step_up": 1.5}, "step_up must lie in (0, 1]"),
    ({"calm_samples": 0}, "calm_samples"), ({"hold_samples": 2.5}, "hold_samples"),
    ({"lag": -1.0}, "lag"), ({"release_samples": 0}, "release_samples"),
])
def test_a_bad_law_is_refused(changes, words):
    with pytest.raises(ParameterError) as refused:
        SpeedScaleLaw(**changes)
    assert words in str(refused.value)


# --- the slowed reference ----------------------------------------------------------------

def test_time_geometry_from_the_start_is_the_waypoint_trajectory():
    geometry = waypoint_geometry(CIRCLE)
    trajectory, arc = time_geometry(geometry, 0.2, LIMITS)
    same = waypoint_trajectory(CIRCLE, 0.2, LIMITS)
    np.testing.assert_array_equal(trajectory.speeds, same.speeds)
    np.testing.assert_array_equal(trajectory.poses, same.poses)
    assert arc[0] == 0.0 and np.all(np.diff(arc) > 0)


def test_the_slowed_reference_brakes_to_the_cap_inside_the_envelope():
    limits = dataclasses.replace(LIMITS, start_speed=0.0, end_speed=0.0)
    geometry = waypoint_geometry(CIRCLE)
    nominal, arc = time_geometry(geometry, 0.2, limits)
    k = 40
    trajectory, rest = slowed(geometry, float(arc[k]), float(nominal.speeds[k]), 0.2, limits,
                              0.5)
    assert rest[0] == pytest.approx(arc[k], abs=geometry.ds)
    np.testing.assert_allclose(trajectory.poses[0, :2], nominal.poses[k, :2], atol=0.02)
    v = trajectory.speeds
    cap = 0.5 * limits.max_speed
    assert abs(v[0] - nominal.speeds[k]) <= limits.max_acceleration * 0.2 + 1e-6
    assert np.all(np.diff(v[:10]) <= 1e-6)  # braking, never speeding up to the cap
    # the sampled steps within the profile's documented sampling slack
    assert np.all(np.abs(np.diff(v)) <= limits.max_acceleration * 0.2
                  * SAMPLED_ACCELERATION_SLACK)
    first, last = tube_samples(trajectory, SpeedEnvelope((0.2 * 0.98, 0.6), (-0.4, 0.4)))
    assert np.all(v[first:last] >= limits.min_speed * (1 - 1e-6))
    assert np.max(v[20:last]) <= cap * (1 + 1e-6)
    assert trajectory.duration > nominal.duration - k * 0.2
    np.testing.assert_allclose(trajectory.poses[-1, :2], nominal.poses[-1, :2], atol=1e-6)


# --- progress and the report -------------------------------------------------------------

def test_progress_follows_a_robot_along_the_path_and_measures_its_offset():
    trajectory, arc = time_geometry(waypoint_geometry(CIRCLE), 0.2, LIMITS)
    progress = PathProgress(trajectory)
    assert progress.length == pytest.approx(2 * np.pi * 3, rel=1e-3)
    for k in range(0, trajectory.steps, 7):
        x, y, theta = trajectory.poses[k]
        outward = 0.05 * np.array([np.sin(theta), -np.cos(theta)])  # 5 cm to the right
        s, distance = progress.locate(np.array([x, y]) + outward)
        assert distance == pytest.approx(0.05, abs=2e-3)
        assert s == pytest.approx(arc[k], abs=0.01)  # the spline's arc length there


def test_the_report_completes_only_at_the_end_of_the_path():
    trajectory = waypoint_trajectory(CIRCLE, 0.2, LIMITS)
    report = RunReport(trajectory, 10.0, 0)
    middle = report.observe(trajectory.poses[20], 14.0, 0.8, False)
    assert not middle["completed"] and 0 < middle["progress"] < 0.5
    assert middle["time_ratio"] == pytest.approx(4.0 / trajectory.duration)
    for k in range(20, trajectory.steps + 1, 10):
        report.observe(trajectory.poses[k], 10.0 + 0.2 * k, 1.0, False)
    late = report.observe(trajectory.poses[-1] + [2 * COMPLETION_DISTANCE, 0, 0], 60.0, 1.0,
                          True)
    assert not late["completed"]  # the clock is over but the robot is not at the end
    end = report.observe(trajectory.poses[-1], 61.0, 1.0, True)
    assert end["completed"] and end["progress"] == pytest.approx(1.0, abs=1e-6)
    assert end["speed_scale_min"] == 0.8 and 0.8 < end["speed_scale_mean"] < 1.0


# --- the tracker -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def circle_scenario():
    from rlmpc.studies.scenario import paper_scenario

    return dataclasses.replace(paper_scenario(), envelope_speed=(0.2, 0.6),
                               envelope_turn_rate=(-0.4, 0.4), plant="nonlinear")


def _run(tracker, steps):
    config, problem = tracker.config, tracker.problem
    plant = make_plant(config, problem, draw_realisation(config, problem, config.seed, steps),
                       config.seed)
    plant.reset(np.zeros(3), rolling=False)
    prepared = tracker.prepare(PathPoses(np.column_stack([CIRCLE, np.zeros(73)])),
                               np.zeros(2))
    tracker.offer(prepared, plant.pose, 0.0)
    commands = []
    for k in range(steps):
        command = tracker.control(plant.pose, k * tracker.ts)
        commands.append(command)
        plant.step(k, command.wheel_speeds)
    return prepared, commands


def test_on_the_model_plant_time_scaling_changes_nothing(circle_scenario):
    """The nonlinear robot at its nominal slip (slip spread 0): no tube exit, no clipping,
    so the law never triggers and the commands are those without time scaling."""
    model = dataclasses.replace(circle_scenario, slip_spread=0.0)
    on, off = PathTracker(model), PathTracker(model, time_scaling=None)
    _, with_scaling = _run(on, 180)
    _, without = _run(off, 180)
    for a, b in zip(with_scaling, without):
        np.testing.assert_array_equal(a.wheel_speeds, b.wheel_speeds)
    assert all(c.status()["speed_scale"] in (1.0, None) for c in with_scaling)
    done = [c for c in with_scaling if c.state is TrackerState.PATH_COMPLETE]
    assert done and done[0].status()["completed"]
    assert done[0].status()["time_ratio"] == pytest.approx(1.0, abs=0.02)


def test_a_robot_that_cannot_keep_up_is_given_a_slower_reference(circle_scenario):
    """The robot's real slip (0.45) far beyond the nominal 0.15: the tube is left, sigma
    drops, the reference is re-timed slower, and the run still reports its progress."""
    slippery = dataclasses.replace(circle_scenario, plant_slip=(0.45, 0.45))
    tracker = PathTracker(slippery)
    prepared, commands = _run(tracker, 120)
    statuses = [c.status() for c in commands]
    scales = [s["speed_scale"] for s in statuses if s["speed_scale"] is not None]
    assert min(scales) < 1.0
    assert tracker.trajectory is not prepared.trajectory  # re-timed
    slowest = max(tracker.trajectory.speeds)
    assert slowest < max(prepared.trajectory.speeds)
    assert 0.0 < statuses[-1]["progress"] < 1.0
    wheels = np.array([np.zeros(2)] + [c.wheel_speeds for c in commands])
    assert np.all(np.abs(wheels) <= 20.0)


def _linear_run(tracker, scenario, vertices):
    """An untimed circle from rest on the LINEAR error model of its own timing, d(k) in D
    (at D's vertices: the worst case), stepped through the tracker."""
    from rlmpc.model.plant import LinearPlant, draw_disturbances
    from rlmpc.studies import build

    prepared = tracker.prepare(PathPoses(np.column_stack([CIRCLE, np.zeros(73)])),
                               np.zeros(2))
    steps = prepared.trajectory.steps
    model = build.problem_on(scenario, prepared.trajectory, tracker.envelope).model
    d = draw_disturbances(tracker.problem.disturbance, steps, 7, vertices)
    plant = LinearPlant(model, d)
    plant.reset(np.array([-0.05, -0.05, -0.05]))
    tracker.offer(prepared, plant.pose, 0.0)
    commands = []
    for k in range(steps):
        command = tracker.control(plant.pose, k * tracker.ts)
        commands.append(command)
        plant.step(k, command.wheel_speeds)
    return commands


@pytest.mark.parametrize("vertices", [False, True])
def test_on_the_linear_model_with_d_in_d_time_scaling_never_triggers(circle_scenario,
                                                                     vertices):
    linear = dataclasses.replace(circle_scenario, plant="linear")
    on = _linear_run(PathTracker(linear), linear, vertices)
    off = _linear_run(PathTracker(linear, time_scaling=None), linear, vertices)
    tube = [c for c in on if c.mode == "tube"]
    assert len(tube) > 100
    assert not any(c.step.recovered or c.step.saturated for c in tube)  # the certificate
    assert all(c.tube_gauge <= 1.0 + 1e-9 for c in tube)
    assert all(c.status()["speed_scale"] == 1.0 for c in tube)
    for a, b in zip(on, off):  # the same commands, to the last digit
        np.testing.assert_array_equal(a.wheel_speeds, b.wheel_speeds)


def test_a_timed_path_keeps_its_clock_with_time_scaling_on():
    eight = load_scenario(EXAMPLES / "figure_eight.toml")
    linear = dataclasses.replace(eight, plant="linear", plant_slip=(0.45, 0.45))
    runs = []
    for law in (SpeedScaleLaw(), None):
        tracker = PathTracker(linear, time_scaling=law)
        lap = tracker.problem.model.reference
        prepared = tracker.prepare(PathPoses(lap.poses[:61], 10.0 + 0.2 * np.arange(61)))
        tracker.offer(prepared, lap.poses[0] + [0.1, 0.0, 0.0], 10.0)
        runs.append([tracker.control(lap.poses[k] + [0.1, 0.0, 0.0], 10.0 + 0.2 * k)
                     for k in range(60)])
        assert tracker.trajectory is prepared.trajectory  # never re-timed
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a.wheel_speeds, b.wheel_speeds)
        assert a.status()["speed_scale"] == 1.0
