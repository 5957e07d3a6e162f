"""The ROS 2 nodes: the controller node driven by direct callbacks, message round trips,
and the end-to-end demo of three processes on loopback against the same lap without ROS."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from _ros_domains import ros_domain_id

pytest.importorskip("rclpy", reason="needs the ros extra: pip install 'rlmpc[ros]'")

from rlmpc.ros.demo import run_demo
from rlmpc.ros.messages import (
    odometry_message,
    odometry_pose,
    path_message,
    path_poses,
    seconds,
    time_message,
)
from rlmpc.ros.tracker import PathRejected
from rlmpc.studies import build
from rlmpc.studies.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(EXAMPLES / "figure_eight.toml")


@pytest.fixture()
def node(context, scenario):
    from rlmpc.ros.controller_node import make_controller_node

    made = make_controller_node(scenario, context=context, keep_record=True)
    yield made
    made.destroy_node()


def _prepared(node, timeout: float = 30.0) -> None:
    """Wait for the worker thread to finish preparing the newest path."""
    deadline = time.monotonic() + timeout
    while node._ready is None and not node.events:
        assert time.monotonic() < deadline, "the path was not prepared in time"
        time.sleep(0.01)


def test_messages_round_trip_poses_times_and_paths():
    for t in (0.0, 1.5, 1797201034.790123456):
        assert abs(seconds(time_message(t)) - t) <= 1e-9 * max(1.0, abs(t)) + 1e-9
    pose = np.array([1.25, -3.5, 2.9])
    message = odometry_message(pose, 0.3, -0.1, 12.5, "odom", "base_link")
    got, stamp = odometry_pose(message)
    assert np.allclose(got, pose, atol=1e-12) and stamp == pytest.approx(12.5)
    poses = np.column_stack([np.linspace(0, 1, 5), np.zeros(5), np.linspace(-3, 3, 5)])
    timed = path_poses(path_message(poses, 10.0 + np.arange(5), 10.0, "odom"))
    assert timed.times is not None and np.allclose(timed.times, 10.0 + np.arange(5))
    assert np.allclose(np.cos(timed.poses[:, 2] - poses[:, 2]), 1.0)
    assert path_poses(path_message(poses, None, 0.0, "odom")).times is None
    with pytest.raises(PathRejected, match="at least 2"):
        path_poses(path_message(poses[:1], None, 0.0, "odom"))
    partly = path_message(poses, 10.0 + np.arange(5), 10.0, "odom")
    partly.poses[2].header.stamp = time_message(0.0)
    with pytest.raises(PathRejected, match="no stamp"):
        path_poses(partly)


def test_controller_node_no_path_gives_zero_commands(node):
    node.on_odometry(odometry_message(np.zeros(3), 0.0, 0.0, node.now(), "odom", "base_link"))
    row = node.record[-1]
    assert row["state"] == "no_path" and row["wheel_speeds"] == [0.0, 0.0]


def test_controller_node_tracks_a_path_from_its_callbacks(node, scenario):
    """A timed path through on_path (prepared on a worker thread), then odometry on the
    path's own samples: one command per sample, the first from the path's start."""
    lap = node.tracker.problem.model.reference
    start = node.now()  # the path starts now: its odometry is at most 0.8 s ahead of the clock
    node.on_path(path_message(lap.poses, start + lap.ts * np.arange(lap.steps + 1), start,
                              "odom"))
    _prepared(node)
    e0 = np.array(scenario.initial_error)
    from rlmpc.model.error_model import pose_from_error

    pose = pose_from_error(lap.poses[0], e0)
    for k in range(5):
        node.on_odometry(odometry_message(pose, 0.0, 0.0, start + k * lap.ts, "odom",
                                          "base_link"))
    commands = [row for row in node.record if not row.get("event")]
    tracking = [row for row in commands if row["state"] == "tracking"]
    # odometry stamped in the past by more than two samples is late: not acted on
    assert len(tracking) == 5, [row["message"] for row in node.record]
    assert [row["sample"] for row in tracking] == list(range(tracking[0]["sample"],
                                                             tracking[0]["sample"]
                                                             + len(tracking)))
    assert all(row["latency"] is not None and row["latency"] >= 0.0 for row in tracking)
    assert all(math.isfinite(row["tube_gauge"]) for row in tracking)
    json.dumps(node.record)  # the record is what the status topic carries: JSON


def test_controller_node_refuses_other_frames_and_late_odometry(node):
    before = len(node.record)
    node.on_odometry(odometry_message(np.zeros(3), 0.0, 0.0, node.now(), "map", "base_link"))
    assert "frame 'map' refused" in node.record[-1]["message"] and len(node.record) == before + 1
    lap = node.tracker.problem.model.reference
    node.on_path(path_message(lap.poses, None, 0.0, "map"))
    assert "path refused" in node.record[-1]["message"]
    late = node.now() - 5 * node.tracker.ts
    node.on_odometry(odometry_message(np.zeros(3), 0.0, 0.0, late, "odom", "base_link"))
    row = node.record[-1]
    assert row["wheel_speeds"] == [0.0, 0.0] and "old" in row["message"]


def test_controller_node_rejects_a_path_outside_the_envelope_and_keeps_the_last(node):
    lap = node.tracker.problem.model.reference
    start = node.now() + 1.0  # the path starts in a second
    node.on_path(path_message(lap.poses, start + lap.ts * np.arange(lap.steps + 1), start,
                              "odom"))
    _prepared(node)
    node.on_watchdog()  # offers the prepared path
    kept = node.tracker._pending or node.tracker._active
    assert kept is not None
    fast = start + 0.3 * lap.ts * np.arange(lap.steps + 1)  # the same path 3.3 times faster
    node.on_path(path_message(lap.poses, fast, start, "odom"))
    _prepared(node)
    node.on_watchdog()
    messages = [row["message"] for row in node.record if row.get("event")]
    assert any("path refused" in line for line in messages), messages
    assert (node.tracker._pending or node.tracker._active) is kept


def test_demo_over_ros_matches_the_same_lap_without_ros(tmp_path):
    """The end-to-end loop on loopback: three processes, one figure-eight lap at 5x; the
    tracking errors agree with the same controller on the same robot without ROS (exactly
    when no sample was dropped: the loop adds only timing)."""
    summary = run_demo(tmp_path, speedup=5.0, domain_id=ros_domain_id())
    assert (tmp_path / "summary.json").exists() and (tmp_path / "trajectory.png").exists()
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    samples = summary["samples"]
    assert summary["commands_tracking"] == samples
    assert summary["commands_received"] >= samples
    ros, direct = summary["ros"], summary["without_ros"]
    dropped = summary["dropped_samples"] + summary["skipped_by_controller"]
    assert dropped <= 0.05 * samples, summary
    if dropped == 0:  # the same steps: the same errors and the same solver outcomes
        assert summary["max_error_difference"] < 1e-6, summary
        assert summary["qp_failures"] == summary["qp_failures_without_ros"], summary
    assert abs(ros["rms_position"] - direct["rms_position"]) <= (
        0.1 * direct["rms_position"] + 1e-3), summary
    latency = summary["latency_odometry_to_command"]
    assert latency["median_ms"] is not None and latency["median_ms"] > 0.0


def test_simulated_robot_turns_cmd_vel_into_the_same_wheel_speeds_and_refuses_bad_ones(
        context, scenario):
    """The twist the controller sends (without slip) is turned back into the wheel speeds
    it came from; malformed commands are refused and the previous one is held."""
    from rlmpc.ros.sim_node import make_sim_node

    sim = make_sim_node(scenario, duration=10.0, context=context)
    try:
        r, h = sim._r, sim._h
        wheels = np.array([7.5, 9.25])
        twist = type("Twist", (), {})()
        twist.linear = type("V", (), {"x": 0.5 * r * (wheels[0] + wheels[1])})()
        twist.angular = type("W", (), {"z": r * (wheels[1] - wheels[0]) / h})()
        sim.on_twist(twist)
        np.testing.assert_allclose(sim.command, wheels, rtol=1e-12)
        bad = type("Array", (), {"data": [1.0, float("nan")]})()
        sim.on_wheels(bad)
        np.testing.assert_allclose(sim.command, wheels, rtol=1e-12)
        sim.on_wheels(type("Array", (), {"data": [1.0, 2.0, 3.0]})())
        np.testing.assert_allclose(sim.command, wheels, rtol=1e-12)
        start = sim.poses[-1].copy()
        sim.tick()
        # one exact arc of the slipping robot at the held command
        robot = build.robot(scenario)
        expected = robot.step(start, wheels, scenario.ts, sim.plant.slip_record[-1])
        np.testing.assert_allclose(sim.poses[-1], expected, atol=1e-12)
        assert sim.dropped == [False]  # the twist answered the first odometry
        sim.tick()  # nothing answered the second
        assert sim.dropped == [False, True] and len(sim.poses) == 3
    finally:
        sim.destroy_node()


def test_ros_nodes_need_the_ros_extra(monkeypatch):
    import sys

    from rlmpc.errors import DependencyError
    from rlmpc.ros.messages import ros

    monkeypatch.setitem(sys.modules, "rclpy", None)  # as if it were not installed
    ros.cache_clear()  # imported once per process: import again
    try:
        with pytest.raises(DependencyError, match=r"rlmpc\[ros\]"):
            ros()
    finally:
        ros.cache_clear()


def test_controller_node_refuses_an_oversized_path_before_reading_it(node):
    from rlmpc import limits

    message = path_message(np.zeros((2, 3)), None, 0.0, "odom")
    message.poses = [message.poses[0]] * (limits.MAX_PATH_POINTS + 1)
    node.on_path(message)
    assert "more than" in node.record[-1]["message"] and node._building == 0


def test_controller_node_keeps_no_history_unless_recording(context, scenario):
    """A node that runs for days must not grow: without a record file nothing is kept."""
    from rlmpc.ros.controller_node import make_controller_node

    lean = make_controller_node(scenario, name="rlmpc_lean", context=context)
    try:
        lap = lean.tracker.problem.model.reference
        lean.on_path(path_message(lap.poses, None, 0.0, "map"))  # refused: another frame
        for k in range(20):
            lean.on_odometry(odometry_message(np.zeros(3), 0.0, 0.0, lean.now() + 0.01 * k,
                                              "odom", "base_link"))
        assert lean.record == [] and lean.paths == []
    finally:
        lean.destroy_node()


def test_controller_node_follows_a_path_that_turns_on_the_spot_and_reverses(context,
                                                                            scenario):
    """An untimed path with a quarter turn on the spot, a drive, a cusp and a reverse drive
    (what a planner sends for a parking manoeuvre): followed by the node itself, every
    command within the wheel bounds and Ts a_max of the one before, in every mode."""
    import dataclasses

    from rlmpc.model.robot import arc_step
    from rlmpc.ros.controller_node import make_controller_node

    limited = dataclasses.replace(scenario, wheel_acceleration=25.0)
    node = make_controller_node(limited, context=context, keep_record=True)

    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2], [0.0, 1.5, math.pi / 2],
                      [0.0, 3.0, math.pi / 2], [0.0, 2.0, math.pi / 2]])
    node.on_path(path_message(poses, None, 0.0, "odom"))
    _prepared(node)
    tracker, ts = node.tracker, node.tracker.ts
    pose, start = np.zeros(3), node.now()
    clock = [start]
    node.now = lambda: clock[0]  # the node's clock follows the simulated odometry
    for k in range(400):
        clock[0] = start + k * ts
        node.on_odometry(odometry_message(pose, 0.0, 0.0, clock[0], "odom", "base_link"))
        row = node.record[-1]
        if row.get("event"):
            continue
        v, omega = tracker.robot.body_velocity(row["wheel_speeds"])
        pose = arc_step(pose, v, omega, ts)
        if node._maneuver is None and k > 10:
            break
    commands = [row for row in node.record if not row.get("event")]
    modes = {row["mode"] for row in commands}
    assert {"turn", "tube", "reverse tube"} <= modes, modes
    wheels = np.array([[0.0, 0.0]] + [row["wheel_speeds"] for row in commands])
    step = np.max(np.abs(np.diff(wheels, axis=0)))
    assert step <= 25.0 * ts + 1e-9
    assert np.max(np.abs(wheels)) <= 20.0
    assert node._maneuver is None and np.hypot(pose[0], pose[1] - 2.0) < 0.05
    node.destroy_node()



@pytest.mark.parametrize("during", ["turn", "reverse tube"])
def test_a_path_arriving_mid_manoeuvre_takes_over_from_the_command_sent(context, scenario,
                                                                        monkeypatch, during):
    """A new path received while the robot turns on the spot (a turn sets none of the
    tracker's commands) or drives backwards (the tracker's command is then the flipped
    robot's) starts from the command sent: every command within the wheel bounds and Ts
    a_max of the one before, the switch included, although there the tracker's own last
    command is further than Ts a_max from the one sent."""
    import dataclasses

    from rlmpc.model.robot import arc_step
    from rlmpc.ros import maneuvers
    from rlmpc.ros.controller_node import make_controller_node

    fast = maneuvers.TurnLaw(turn_rate=8.0, turn_acceleration=20.0)  # wheels ~10 rad/s
    monkeypatch.setattr(maneuvers, "tracker_turn_law", lambda tracker: fast)
    node = make_controller_node(dataclasses.replace(scenario, wheel_acceleration=25.0),
                                context=context, keep_record=True)
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2], [0.0, 1.5, math.pi / 2],
                      [0.0, 3.0, math.pi / 2], [0.0, 2.0, math.pi / 2]])
    node.on_path(path_message(poses, None, 0.0, "odom"))
    _prepared(node)
    tracker, ts = node.tracker, node.tracker.ts
    limit = 25.0 * ts
    pose, start = np.zeros(3), node.now()
    clock = [start]
    node.now = lambda: clock[0]
    gap = None
    for k in range(300):
        clock[0] = start + k * ts
        node.on_odometry(odometry_message(pose, 0.0, 0.0, clock[0], "odom", "base_link"))
        row = node.record[-1]
        if row.get("event"):
            continue
        sent = np.array(row["wheel_speeds"])
        if gap is None and row["mode"] == during:
            own = tracker.last_command if during != "turn" else np.zeros(2)  # at rest before
            if during != "turn":
                own = maneuvers.flip_command(sent)  # what the flipped tracker computed
            if np.max(np.abs(own - sent)) > 1.5 * limit:  # a straight path arrives now
                gap = float(np.max(np.abs(own - sent)))
                node.on_path(path_message(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0],
                                                    [2.0, 0.0, 0.0]]) + [pose[0], pose[1], 0],
                                          None, 0.0, "odom"))
                _prepared(node)
        v, omega = tracker.robot.body_velocity(sent)
        pose = arc_step(pose, v, omega, ts)
        if gap is not None and node._maneuver is None and row["mode"] == "stop":
            break
    assert gap is not None, f"the {during} never took its wheels beyond 1.5 Ts a_max"
    commands = [row for row in node.record if not row.get("event")]
    assert node._maneuver is None and {"tube", during} <= {row["mode"] for row in commands}
    wheels = np.array([[0.0, 0.0]] + [row["wheel_speeds"] for row in commands])
    assert np.max(np.abs(np.diff(wheels, axis=0))) <= limit + 1e-9
    assert np.max(np.abs(wheels)) <= 20.0
    node.destroy_node()
