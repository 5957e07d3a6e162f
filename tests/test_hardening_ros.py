"""Hostile input on the ROS 2 side: odometry stamps and malformed arguments of PathTracker
(no network), the controller node's callbacks, and the refusals of the ROS 2 commands.

A refused stamp changes nothing: it ends no path, drops no pending path and leaves the
watchdog answering. Every malformed argument is a ParameterError. Every refused command
line is one line on stderr, exit 2, no traceback, within seconds, nothing left behind.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _ros_domains import ros_domain_id

from rlmpc import limits
from rlmpc.errors import ParameterError
from rlmpc.ros.tracker import (
    DEFAULT_MAX_FUTURE_STAMP,
    STALE_SAMPLES,
    PathPoses,
    PathRejected,
    PathTracker,
    StampRefused,
    TrackerState,
)
from rlmpc.studies.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
EIGHT = ROOT / "examples" / "figure_eight.toml"
T0 = 100.0  # s: the clock time of a timed path's sample 0
MAX_LINE = 500  # characters of one refusal


@pytest.fixture(scope="module")
def eight():
    """examples/figure_eight.toml: Ts = 0.2 s, robust LMPC."""
    return load_scenario(EIGHT)


@pytest.fixture(scope="module")
def lap(eight):
    return PathTracker(eight).problem.model.reference


def _timed(poses, t0=T0, ts=0.2):
    poses = np.asarray(poses, dtype=np.float64)
    return PathPoses(poses, t0 + ts * np.arange(poses.shape[0]))


def _clock(k, t0=T0, ts=0.2):
    return t0 + ts * k


def _tracking(tracker, lap, samples=5):
    """A tracker following a timed 30-sample path for ``samples`` samples (odometry on the
    reference's poses, stamped on the clock); returns the tracker."""
    prepared = tracker.prepare(_timed(lap.poses[:31]))
    assert "adopted" in tracker.offer(prepared, lap.poses[0], T0)
    for k in range(samples):
        command = tracker.control(lap.poses[k], _clock(k), now=_clock(k))
        assert command is not None and command.state is TrackerState.TRACKING
    return tracker


def _snapshot(tracker):
    """What a refused stamp must leave as it was."""
    return (tracker.state, tracker.trajectory, tracker._pending, tracker._served,
            tracker._last_odometry, tracker._next, tracker.paths_adopted,
            tracker.last_command.tolist(), None if tracker.controller is None
            else tracker.controller.sample)


def _one_line(error) -> str:
    text = str(error.value if hasattr(error, "value") else error)
    assert text and "\n" not in text and len(text) <= MAX_LINE, text
    return text


# --- stamps ahead of the clock ------------------------------------------------------------

def test_a_stamp_far_ahead_of_the_clock_changes_nothing(eight, lap):
    """Before: one odometry stamped 1e6 s ahead ended the path, and every later control()
    and stale() returned None until the clock reached it."""
    tracker = _tracking(PathTracker(eight), lap)
    before = _snapshot(tracker)
    now = _clock(4) + 0.1
    with pytest.raises(StampRefused) as refused:
        tracker.control(lap.poses[5], now + 1e6, now=now)
    assert "ahead of the clock" in _one_line(refused) and "max_future_stamp" in str(refused.value)
    assert _snapshot(tracker) == before
    # the path goes on at its next sample, and the watchdog still watches
    command = tracker.control(lap.poses[5], _clock(5), now=_clock(5))
    assert command.state is TrackerState.TRACKING and command.sample == 5
    assert tracker.stale(_clock(5) + 0.5 * tracker.ts) is None
    stopped = tracker.stale(_clock(5) + (STALE_SAMPLES + 0.5) * tracker.ts)
    assert stopped is not None and stopped.state is TrackerState.STALE_ODOMETRY


def test_the_tolerance_is_max_future_stamp_ahead_of_now(eight, lap):
    assert DEFAULT_MAX_FUTURE_STAMP == 1.0
    tracker = _tracking(PathTracker(eight), lap)
    now = _clock(4)
    with pytest.raises(StampRefused):
        tracker.control(lap.poses[5], now + 1.0 + 1e-6, now=now)
    command = tracker.control(lap.poses[5], now + 1.0, now=now)  # at the tolerance: believed
    assert command is not None and command.sample == 9 and command.dropped == 4
    wide = _tracking(PathTracker(eight, max_future_stamp=10.0), lap)
    assert wide.control(lap.poses[5], now + 5.0, now=now).sample == 29


def test_a_stamp_ahead_never_drops_a_pending_path(eight, lap):
    tracker = PathTracker(eight)
    later = tracker.prepare(_timed(lap.poses[:31], t0=T0 + 10.0))
    assert "starts at" in tracker.offer(later, lap.poses[0], T0)
    for stamp in (T0 + 1e6, math.nan, math.inf, -math.inf, 1.7e308):
        with pytest.raises(StampRefused):
            tracker.control(lap.poses[0], stamp, now=T0)
        assert tracker._pending is later and tracker.state is TrackerState.NO_PATH
    # the path starts on time, at its sample 0
    command = tracker.control(lap.poses[0], T0 + 10.0, now=T0 + 10.0)
    assert command.state is TrackerState.TRACKING and command.sample == 0


@pytest.mark.parametrize("stamp", [math.nan, math.inf, -math.inf, 1.7e308, -1.7e308,
                                   limits.MAX_STAMP * 1.01, "12.5", b"1", None, [1.0], True],
                         ids=["nan", "inf", "-inf", "1.7e308", "-1.7e308", "past_max",
                              "text", "bytes", "none", "list", "bool"])
def test_a_malformed_stamp_is_refused_and_changes_nothing(eight, lap, stamp):
    tracker = _tracking(PathTracker(eight), lap)
    before = _snapshot(tracker)
    for now in (None, _clock(4)):
        with pytest.raises(StampRefused) as refused:
            tracker.control(lap.poses[5], stamp, now=now)
        assert "odometry stamp" in _one_line(refused)
        with pytest.raises(StampRefused):
            tracker.check_stamp(stamp, now)
        assert _snapshot(tracker) == before
    assert tracker.control(lap.poses[5], _clock(5), now=_clock(5)).sample == 5


def test_a_stamp_behind_the_newest_gives_no_command_and_check_stamp_says_why(eight, lap):
    tracker = _tracking(PathTracker(eight), lap)
    before = _snapshot(tracker)
    assert tracker.control(lap.poses[3], _clock(2), now=_clock(4)) is None
    assert _snapshot(tracker) == before
    with pytest.raises(StampRefused) as refused:
        tracker.check_stamp(_clock(2), _clock(4))
    assert "behind the newest" in _one_line(refused)
    assert tracker.check_stamp(_clock(4), _clock(4)) == _clock(4)  # a repeat is not behind


def test_the_watchdog_answers_when_the_newest_odometry_is_ahead_of_its_clock(eight, lap):
    """A control() without a clock believes its stamp; the watchdog, which has one, then
    stops the robot instead of waiting for the clock to catch up."""
    tracker = _tracking(PathTracker(eight), lap)
    tracker.control(lap.poses[5], _clock(25))  # no clock: believed, the path jumps ahead
    moving = tracker.last_command
    stopped = tracker.stale(_clock(5))
    assert stopped is not None and stopped.state is TrackerState.STALE_ODOMETRY
    assert "ahead of the clock" in stopped.message
    # the stop ramp (rlmpc.ros.rest), one sample's step though the clock is behind
    assert np.all(np.abs(stopped.wheel_speeds) < np.abs(moving))
    for k in range(6, 16):  # one call a sample, the odometry still ahead of the clock
        stopped = tracker.stale(_clock(k))
        assert "ahead of the clock" in stopped.message
    np.testing.assert_array_equal(stopped.wheel_speeds, np.zeros(2))


def test_the_watchdog_refuses_a_late_stamp_far_ahead_and_keeps_watching(eight, lap):
    tracker = _tracking(PathTracker(eight), lap)
    before = _snapshot(tracker)
    with pytest.raises(StampRefused):
        tracker.stale(_clock(5), odometry_time=_clock(5) + 1e6)
    assert _snapshot(tracker) == before
    assert tracker.stale(_clock(4) + 0.5 * tracker.ts) is None
    assert tracker.stale(_clock(4) + 3 * tracker.ts).state is TrackerState.STALE_ODOMETRY


# --- malformed arguments -------------------------------------------------------------------

def test_offering_a_path_at_a_nan_time_is_refused(eight, lap):
    """Before: accepted, and every later control() raised ValueError."""
    tracker = PathTracker(eight)
    prepared = tracker.prepare(_timed(lap.poses[:31]))
    for time_, pose in ((math.nan, lap.poses[0]), (math.inf, lap.poses[0]),
                        (1.7e308, lap.poses[0]), ("100", lap.poses[0]),
                        (T0, [math.nan, 0.0, 0.0]), (T0, "pose"), (T0, [0.0, 0.0]),
                        (T0, [1e300, 0.0, 0.0])):
        with pytest.raises(ParameterError) as refused:
            tracker.offer(prepared, pose, time_)
        _one_line(refused)
        with pytest.raises(ParameterError):
            tracker.adopt(prepared, pose, time_)
        assert tracker._pending is None and tracker.trajectory is None
    assert "adopted" in tracker.offer(prepared, lap.poses[0], T0)
    assert tracker.control(lap.poses[0], T0, now=T0).state is TrackerState.TRACKING


def _malformed(tracker, lap):
    """(name, call) pairs that each must raise a ParameterError."""
    prepared = tracker.prepare(_timed(lap.poses[:31]))
    poses = lap.poses[:6]
    return [
        ("poses_text", lambda: PathPoses("abc")),
        ("poses_ragged", lambda: PathPoses([[0.0, 0.0, 0.0], [1.0, 0.0]])),
        ("poses_objects", lambda: PathPoses([[0.0, 0.0, "x"], [1.0, 0.0, 0.0]])),
        ("poses_dict", lambda: PathPoses({"x": 1})),
        ("poses_too_many", lambda: PathPoses(np.zeros((limits.MAX_PATH_POINTS + 1, 3)))),
        ("times_text", lambda: PathPoses(poses, "abc")),
        ("times_wrong_count", lambda: PathPoses(poses, [0.0, 1.0])),
        ("times_1.7e308", lambda: tracker.prepare(PathPoses(poses, [-1.7e308, 0, 1, 2, 3,
                                                                    1.7e308]))),
        ("times_inf", lambda: tracker.prepare(PathPoses(poses, [0, 1, 2, 3, 4, math.inf]))),
        ("times_nan", lambda: tracker.prepare(PathPoses(poses, [0, 1, 2, 3, 4, math.nan]))),
        ("poses_huge", lambda: tracker.prepare(PathPoses(poses * 1e300))),
        ("prepare_not_a_path", lambda: tracker.prepare(poses)),
        ("wheels_text", lambda: tracker.prepare(_timed(poses), "fast")),
        # timed paths ignore the wheel speeds: only their own check can refuse them
        ("wheels_shape", lambda: tracker.prepare(_timed(poses), [1.0, 2.0, 3.0])),
        ("wheels_nan", lambda: tracker.prepare(_timed(poses), [math.nan, 1.0])),
        ("wheels_huge", lambda: tracker.prepare(_timed(poses), [1e300, 1.0])),
        ("offer_not_prepared", lambda: tracker.offer("path", poses[0], T0)),
        ("adopt_not_prepared", lambda: tracker.adopt(None, poses[0], T0)),
        ("control_pose_text", lambda: tracker.control("here", T0)),
        ("control_pose_shape", lambda: tracker.control([[0.0, 0.0, 0.0]], T0)),
        ("control_pose_huge", lambda: tracker.control([0.0, 1.7e308, 0.0], T0)),
        ("control_now_nan", lambda: tracker.control(poses[0], T0, now=math.nan)),
        ("control_now_text", lambda: tracker.control(poses[0], T0, now="now")),
        ("stale_nan", lambda: tracker.stale(math.nan)),
        ("stale_text", lambda: tracker.stale("now")),
        ("stale_odometry_text", lambda: tracker.stale(T0, "then")),
        ("stale_odometry_inf", lambda: tracker.stale(T0, math.inf)),
        ("tracker_tolerance", lambda: PathTracker(tracker.scenario, max_future_stamp=0.0)),
        ("tracker_controller", lambda: PathTracker(tracker.scenario, ["lmpc"])),
        ("offer_time_1.7e308", lambda: tracker.offer(prepared, poses[0], 1.7e308)),
    ]


def test_every_malformed_argument_is_a_parameter_error(eight, lap):
    """Before: OverflowError, ValueError, IndexError or TypeError (14 cases)."""
    tracker = PathTracker(eight)
    for name, call in _malformed(tracker, lap):
        try:
            call()
        except ParameterError as error:
            _one_line(error)
        except Exception as error:  # noqa: BLE001 - the point of the test
            pytest.fail(f"{name}: {type(error).__name__}: {error}")
        else:
            pytest.fail(f"{name}: accepted")
    assert tracker.state is TrackerState.NO_PATH and tracker._pending is None


def test_a_rejected_path_is_a_parameter_error():
    assert issubclass(PathRejected, ParameterError) and issubclass(StampRefused,
                                                                   ParameterError)


@pytest.mark.parametrize("tolerance", [0.0, -1.0, math.nan, math.inf,
                                       limits.MAX_FUTURE_STAMP * 2, "1", True, None])
def test_the_stamp_tolerance_must_be_a_positive_number_of_seconds(eight, tolerance):
    with pytest.raises(ParameterError) as refused:
        PathTracker(eight, max_future_stamp=tolerance)
    assert "max_future_stamp" in _one_line(refused)


# --- the controller node (callbacks, no traffic off the host) -----------------------------

@pytest.fixture()
def node(context, eight):
    from rlmpc.ros.controller_node import make_controller_node

    made = make_controller_node(eight, name="rlmpc_hardening", context=context,
                                keep_record=True)
    yield made
    made.destroy_node()


def _odometry(pose, stamp):
    from rlmpc.ros.messages import odometry_message

    return odometry_message(np.asarray(pose, dtype=np.float64), 0.0, 0.0, stamp, "odom",
                            "base_link")


def _ready(node, timeout=30.0):
    deadline = time.monotonic() + timeout
    while node._ready is None and not node.events:
        assert time.monotonic() < deadline, "the path was not prepared in time"
        time.sleep(0.01)


def test_node_refuses_odometry_far_ahead_and_keeps_the_pending_path(node, lap):
    """Before: over ROS the node offered the prepared path at the odometry's stamp, 1e6 s
    ahead: the good path was refused as over, and later odometry was ignored."""
    from rlmpc.ros.messages import path_message

    start = node.now() + 0.5
    node.on_path(path_message(lap.poses, start + lap.ts * np.arange(lap.steps + 1), start,
                              "odom"))
    _ready(node)
    prepared = node._ready
    assert prepared is not None
    node.on_odometry(_odometry(lap.poses[0], node.now() + 1e6))
    row = node.record[-1]
    assert row["state"] == "bad_stamp" and "ahead of the clock" in row["message"], row
    assert node._ready is prepared and node.tracker.paths_adopted == 0  # not offered
    node.on_odometry(_odometry([math.nan, 0.0, 0.0], node.now()))
    assert "must be finite" in node.record[-1]["message"] and node._ready is prepared
    node.on_odometry(_odometry(lap.poses[0], start))  # on time: the path is offered
    assert node._ready is None and node.tracker.paths_adopted == 1
    rows = [r for r in node.record if not r.get("event")]
    assert rows[-1]["state"] == "tracking" and rows[-1]["sample"] == 0, node.record[-3:]


def test_node_refuses_odometry_behind_the_newest(node):
    now = node.now()
    node.on_odometry(_odometry(np.zeros(3), now))
    before = node.tracker._served
    node.on_odometry(_odometry(np.zeros(3), now - 0.05))
    row = node.record[-1]
    assert row["state"] == "bad_stamp" and "behind the newest" in row["message"]
    assert node.tracker._served == before and row["event"]


def test_node_parameters_take_integers_for_numbers_and_refuse_other_types(eight):
    pytest.importorskip("rclpy", reason="needs the ros extra: pip install 'rlmpc[ros]'")
    import rclpy

    from rlmpc.ros.controller_node import make_controller_node

    for value, refused in (("2", None), ("2.5", None), ("fast", "must be a number"),
                           ("0.0", "max_future_stamp must lie")):
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=ros_domain_id(),
                   args=["x", "--ros-args", "-p", f"max_future_stamp:={value}"])
        try:
            if refused is None:
                made = make_controller_node(eight, name="rlmpc_params", context=ctx)
                assert made.tracker.max_future_stamp == float(value)
                made.destroy_node()
            else:
                with pytest.raises(ParameterError, match=refused):
                    make_controller_node(eight, name="rlmpc_params", context=ctx)
        finally:
            rclpy.try_shutdown(context=ctx)


# --- the ROS 2 commands --------------------------------------------------------------------

CLI_CASES = {
    "duration_nan": (["ros-sim", "--duration", "nan"], "finite"),
    "duration_inf": (["ros-sim", "--duration", "inf"], "finite"),
    "duration_1e300": (["ros-sim", "--duration", "1e300"], "MAX_SIM_SAMPLES"),
    "duration_1e8": (["ros-sim", "--duration", "1e8"], "MAX_SIM_SAMPLES"),
    "duration_negative": (["ros-sim", "--duration", "-1"], "at least one sample"),
    "duration_zero": (["ros-sim", "--duration", "0"], "at least one sample"),
    "lead_nan": (["ros-path", "--lead", "nan"], "lead must lie"),
    "lead_inf": (["ros-path", "--lead", "inf"], "lead must lie"),
    "speedup_tiny": (["ros-demo", "--out", "demo", "--speedup", "1e-300"], "MIN_SPEEDUP"),
    "speedup_nan": (["ros-demo", "--out", "demo", "--speedup", "nan"], "speedup"),
    "ros_parameter_type": (["ros-sim", "--ros-args", "-p", "speedup:=fast"], "speedup"),
    "ros_parameter_range": (["ros-sim", "--ros-args", "-p", "speedup:=1e-300"], "speedup"),
    "ros_unknown_flag": (["ros", "--ros-args", "--no-such-flag"], "--no-such-flag"),
    "ros_trailing_flag": (["ros", "--ros-args", "-p"], "--ros-args"),
    "ros_tolerance": (["ros", "--ros-args", "-p", "max_future_stamp:=nan"], "max_future_stamp"),
    "ros_topic": (["ros", "--ros-args", "-p", "odom_topic:=bad topic!"], "topic"),
    "record_no_folder": (["ros", "--record", "no/such/dir/r.json"], "does not exist"),
    "record_a_folder": (["ros-sim", "--record", "."], "is a folder"),
}


@pytest.mark.parametrize("case", sorted(CLI_CASES))
def test_a_ros_command_refuses_a_bad_argument_before_starting(tmp_path, case):
    pytest.importorskip("rclpy", reason="needs the ros extra: pip install 'rlmpc[ros]'")
    arguments, expected = CLI_CASES[case]
    if "--ros-args" in arguments:
        split = arguments.index("--ros-args")
        arguments = [*arguments[:split], "--scenario", str(EIGHT), *arguments[split:]]
    elif arguments[0] != "ros-demo":
        arguments = [*arguments, "--scenario", str(EIGHT)]
    environment = {**os.environ, "ROS_LOCALHOST_ONLY": "1",
                   "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   "PYTHONPATH": os.pathsep.join([str(ROOT / "src"),
                                                  os.environ.get("PYTHONPATH", "")])}
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "rlmpc", *arguments], cwd=tmp_path,
                          env=environment, capture_output=True, text=True, timeout=60)
    elapsed = time.monotonic() - started
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    lines = done.stderr.strip("\n").splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("rlmpc: error: ") and expected in lines[0], lines[0]
    assert len(lines[0]) <= MAX_LINE and "Traceback" not in done.stderr
    assert done.stdout == ""
    assert elapsed < 30.0, elapsed
    assert list(tmp_path.iterdir()) == []  # nothing left behind
