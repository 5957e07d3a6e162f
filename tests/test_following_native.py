"""The per-step mode machine in C (rlmpc._native.following) against its Python reference
(rlmpc.control.following_step): equal to 1e-12 in every mode (ramp, tube, turn, stop,
reverse, slowed, raised back, low speed, emergency stop) on scripted and random sequences, and the
facts each mode promises: the guard's wheel box and step limit at every step and switch,
a re-timed preview inside the envelope, sigma never moving without a trigger."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlmpc.control.following_design import FollowingDesign, following_design
from rlmpc.control.following_step import (
    FollowingCode,
    FollowingMachine,
    FollowingMode,
    FollowingPlan,
    FollowingRequest,
    feedforward,
    retime,
)
from rlmpc.control.low_speed_rule import enters_low_speed
from rlmpc.control.path_table import PathTable, drive_table
from rlmpc.control.time_scaling import SpeedScaleLaw
from rlmpc.control.turn_law import TurnLaw
from rlmpc.model.paths import waypoint_geometry
from rlmpc.model.profile import SpeedLimits
from rlmpc.model.robot import DifferentialDriveRobot

native = pytest.importorskip("rlmpc._native.following")

HORIZON = 8
TS = 0.1
ROBOT = DifferentialDriveRobot()
BOUNDS = (-16.0, 16.0)
STEP = 2.5  # rad/s a sample: Ts a_max with a_max = 25 rad/s^2
LIMITS = SpeedLimits(robot=ROBOT, wheel_speed_bounds=BOUNDS, wheel_acceleration_limit=25.0,
                     wheel_margin=3.0, max_acceleration=0.4, min_speed=0.2, max_speed=0.45,
                     max_turn_rate=0.9)


def _design(slip: float | None = None, lag: float | None = None) -> FollowingDesign:
    return following_design(
        ts=TS, wheel_radius=ROBOT.wheel_radius, track_width=ROBOT.track_width,
        nominal_slip=(ROBOT.slip_left, ROBOT.slip_right), wheel_bounds=BOUNDS,
        wheel_step=STEP, stop_rate=STEP / TS, low_speed=0.18, top_speed=0.45,
        min_speed=0.2, acceleration=0.4,
        speed_law=SpeedScaleLaw(calm_samples=6, slip=slip, lag=lag),
        turn_law=TurnLaw(turn_rate=0.8, turn_acceleration=2.0))


def _table(points: list[list[float]]) -> PathTable:
    return drive_table(waypoint_geometry(np.array(points)), LIMITS)


S_PATH = _table([[0.0, 0.0], [1.0, 0.3], [2.0, -0.3], [3.0, 0.0]])


class Pair:
    """The Python and the C machine stepped in lockstep, compared at every step."""

    def __init__(self, design: FollowingDesign) -> None:
        self.design = design
        self.py = FollowingMachine(design, HORIZON)
        self.c = native.Machine(design)
        self.modes: list[FollowingMode] = []
        self.changes: list[float] = []
        self.commands: list[np.ndarray] = []
        self.previews: list[np.ndarray] = []
        self.py_results: list = []  # type: ignore[type-arg]

    def begin_drive(self, reverse: bool) -> None:
        self.py.begin_drive(reverse)
        assert self.c.begin_drive(reverse) == 0

    def begin_turn(self, point: np.ndarray, heading: float, target: float) -> None:
        self.py.begin_turn(point, heading, target)
        assert self.c.begin_turn(point, heading, target) == 0

    def step(self, pose: np.ndarray, request: FollowingRequest, table: PathTable | None,
             controller) -> np.ndarray:  # type: ignore[no-untyped-def]
        preview = np.zeros((HORIZON, 4))
        rows = None if table is None else np.ascontiguousarray(table.rows)
        code, c_result, c_plan = self.c.prepare(
            list(pose), int(request), rows, 0 if table is None else table.first,
            0 if table is None else table.points, 1.0 if table is None else table.ds, preview)
        assert code == FollowingCode.OK
        planned = self.py.prepare(pose, request, table)
        if isinstance(planned, FollowingPlan):
            assert c_result is None and c_plan is not None
            np.testing.assert_allclose(c_plan[:3], planned.error, rtol=0, atol=1e-12)
            assert bool(c_plan[3]) == planned.reset
            np.testing.assert_allclose(c_plan[4:], planned.previous, rtol=0, atol=1e-12)
            np.testing.assert_allclose(preview, planned.preview, rtol=0, atol=1e-12)
            self.previews.append(planned.preview)
            command, recovered, saturated = controller(planned)
            code, c_result = self.c.finish(list(command), recovered, saturated)
            assert code == FollowingCode.OK
            result = self.py.finish(command, recovered, saturated)
        else:
            assert c_plan is None
            result = planned
        np.testing.assert_allclose(c_result[:2], result.wheel_speeds, rtol=0, atol=1e-12)
        assert c_result[2] == result.mode and bool(c_result[3]) == result.clipped
        assert abs(c_result[4] - result.sigma) <= 1e-12 and bool(c_result[5]) == \
            result.sigma_changed
        assert abs(c_result[6] - result.progress) <= 1e-12
        assert abs(c_result[7] - result.speed) <= 1e-12
        state = self.c.state()
        assert state["mode"] == self.py.mode
        assert abs(state["progress"] - self.py.progress) <= 1e-12
        assert abs(state["speed"] - self.py.speed) <= 1e-12
        assert abs(state["sigma"] - self.py.scale.sigma) <= 1e-12
        assert abs(state["ceiling"] - self.py.scale.ceiling) <= 1e-12
        # the guard: the wheel box and Ts a_max at every step and switch (emergency aside)
        w = result.wheel_speeds
        if result.mode != FollowingMode.EMERGENCY:
            last = self.commands[-1] if self.commands else np.zeros(2)
            assert np.all(np.abs(w - last) <= STEP + 1e-12)
        assert np.all((w >= BOUNDS[0] - 1e-12) & (w <= BOUNDS[1] + 1e-12))
        self.modes.append(result.mode)
        self.py_results.append(result)
        self.commands.append(w.copy())
        if result.sigma_changed:
            self.changes.append(result.sigma)
        return w


def _move(pose: np.ndarray, w: np.ndarray, delivered: float) -> np.ndarray:
    """The kinematic robot one sample on: the wheels deliver (1 - i_nom) ``delivered`` of
    their speed (delivered 1: the nominal slip)."""
    r, h = ROBOT.wheel_radius, ROBOT.track_width
    grip = (1.0 - ROBOT.slip_left) * delivered
    v = r * grip * (w[0] + w[1]) / 2.0
    omega = r * grip * (w[1] - w[0]) / h
    theta = pose[2] + TS * omega
    return np.array([pose[0] + TS * v * math.cos(pose[2] + 0.5 * TS * omega),
                     pose[1] + TS * v * math.sin(pose[2] + 0.5 * TS * omega), theta])


def _feedback(design: FollowingDesign, rng: np.random.Generator | None = None,
              flags: float = 0.0):  # type: ignore[no-untyped-def]
    """A controller: the preview's feedforward plus a proportional correction; with ``rng``,
    re-anchored / saturated flags at random with probability ``flags``."""
    def step(plan: FollowingPlan) -> tuple[np.ndarray, bool, bool]:
        e = plan.error
        v = plan.preview[0, 0] + 1.0 * e[0]
        omega = plan.preview[0, 1] + 2.0 * e[1] + 1.5 * e[2]
        w = np.array(feedforward(design, v, omega))
        recovered = bool(rng is not None and rng.random() < flags)
        saturated = bool(rng is not None and rng.random() < flags)
        return w, recovered, saturated
    return step


def _drive(pair: Pair, table: PathTable, pose: np.ndarray, reverse: bool, controller,
           delivered=lambda k: 1.0, steps: int = 600,
           request=lambda k: FollowingRequest.RUN) -> np.ndarray:  # type: ignore[no-untyped-def]
    pair.begin_drive(reverse)
    for k in range(steps):
        w = pair.step(pose, request(k), table, controller)
        if pair.py.mode == FollowingMode.DONE:
            break
        pose = _move(pose, w, delivered(k))
    return pose


def test_a_forward_drive_from_rest_to_rest_agrees_in_every_mode() -> None:
    pair = Pair(_design())
    pose = _drive(pair, S_PATH, np.array([0.0, 0.0, float(S_PATH.rows[0, 2])]), False,
                  _feedback(pair.design))
    seen = set(pair.modes)
    assert {FollowingMode.RAMP, FollowingMode.TUBE, FollowingMode.DONE} <= seen
    # ramp, tube, ramp, then done: the end ramp reaches L at rest, so the stop is at once
    first_tube, last_tube = pair.modes.index(FollowingMode.TUBE), len(pair.modes) - 1 - \
        pair.modes[::-1].index(FollowingMode.TUBE)
    assert set(pair.modes[:first_tube]) == {FollowingMode.RAMP}
    assert set(pair.modes[first_tube:last_tube + 1]) == {FollowingMode.TUBE}
    assert set(pair.modes[last_tube + 1:-1]) == {FollowingMode.RAMP}
    assert pair.modes[-1] == FollowingMode.DONE and not np.any(pair.commands[-1])
    assert not pair.changes, "no trigger, so sigma never changes"
    assert np.hypot(*(pose[:2] - S_PATH.rows[-1, :2])) < 0.05
    for preview in pair.previews:  # inside the envelope the tube is designed for
        assert np.all(preview[:, 0] >= 0.18) and np.all(preview[:, 0] <= 0.45 + 1e-12)
        assert np.all(np.abs(preview[:, 1]) <= 0.9 + 1e-9)


def test_a_reverse_drive_is_the_flipped_robot_and_agrees() -> None:
    pair = Pair(_design())
    start = np.array([0.0, 0.0, float(S_PATH.rows[0, 2]) + math.pi])  # facing away
    pose = _drive(pair, S_PATH, start, True, _feedback(pair.design))
    assert FollowingMode.TUBE in pair.modes and pair.modes[-1] == FollowingMode.DONE
    assert np.hypot(*(pose[:2] - S_PATH.rows[-1, :2])) < 0.05
    # driving backwards: both wheels turn backwards while it cruises
    cruising = [w for w, m in zip(pair.commands, pair.modes) if m == FollowingMode.TUBE]
    assert all(w[0] < 0 and w[1] < 0 for w in cruising)


def test_a_floor_that_cannot_deliver_slows_the_path_and_calm_raises_it_back() -> None:
    pair = Pair(_design(slip=0.3))
    # the wheels deliver 55 % of the nominal speed for a while, then all of it again: short
    # enough that no trigger finds sigma at its floor (else the low-speed mode, below)
    _drive(pair, S_PATH, np.array([0.0, 0.0, float(S_PATH.rows[0, 2])]), False,
           _feedback(pair.design), delivered=lambda k: 0.55 if 20 <= k < 26 else 1.0)
    lowered = [s for s, before in zip(pair.changes, [1.0, *pair.changes]) if s < before]
    raised = [s for s, before in zip(pair.changes, [1.0, *pair.changes]) if s > before]
    assert lowered and raised
    assert min(pair.changes) >= pair.design.sigma_min
    assert pair.modes[-1] == FollowingMode.DONE


def test_a_raise_that_triggers_again_is_not_repeated_and_c_agrees() -> None:
    """Trigger, raise, trigger again (the raise did not hold): the two machines agree at every
    step, and no later raise reaches the level that triggered after the raise."""
    pair = Pair(_design())
    tube_steps = [0]
    plain = _feedback(pair.design)

    def controller(plan: FollowingPlan) -> tuple[np.ndarray, bool, bool]:
        tube_steps[0] += 1
        w, _, _ = plain(plan)
        # saturated at the 5th tube step, then twice more soon after the first raises
        return w, False, tube_steps[0] in (5, 14, 30)

    _drive(pair, S_PATH, np.array([0.0, 0.0, float(S_PATH.rows[0, 2])]), False, controller)
    levels = [1.0, *pair.changes]
    raised = [k for k in range(1, len(levels)) if levels[k] > levels[k - 1]]
    lowered_after_raise = [k for k in range(2, len(levels))
                           if levels[k] < levels[k - 1] and levels[k - 1] > levels[k - 2]]
    assert raised and lowered_after_raise  # the sequence did trigger, raise, trigger again
    failed = levels[lowered_after_raise[0] - 1]  # the raised level that triggered
    later = levels[lowered_after_raise[0]:]
    assert len(later) > 1 and max(later) < failed  # raised back after it, never up to it
    assert pair.modes[-1] == FollowingMode.DONE


def test_a_turn_on_the_spot_agrees_and_ends_at_rest_on_its_heading() -> None:
    pair = Pair(_design())
    pose = np.array([0.5, -0.2, 0.3])
    pair.begin_turn(pose[:2], float(pose[2]), 0.3 + 2.0)
    for _ in range(400):
        w = pair.step(pose, FollowingRequest.RUN, None, None)
        if pair.py.mode == FollowingMode.DONE:
            break
        pose = _move(pose, w, 1.0)
    assert pair.modes[-1] == FollowingMode.DONE and FollowingMode.TURN in pair.modes
    assert abs((pose[2] - 2.3 + math.pi) % (2 * math.pi) - math.pi) < 0.01
    assert np.hypot(pose[0] - 0.5, pose[1] + 0.2) < 0.01


def test_a_stop_request_ramps_down_and_an_emergency_stop_is_zero_at_once() -> None:
    pair = Pair(_design())
    pose = np.array([0.0, 0.0, float(S_PATH.rows[0, 2])])
    _drive(pair, S_PATH, pose, False, _feedback(pair.design), steps=500,
           request=lambda k: FollowingRequest.STOP if k >= 25 else FollowingRequest.RUN)
    assert pair.modes[24] == FollowingMode.TUBE and pair.modes[25] == FollowingMode.STOP
    assert pair.modes[-1] == FollowingMode.DONE
    pair = Pair(_design())
    _drive(pair, S_PATH, pose, False, _feedback(pair.design), steps=40,
           request=lambda k: FollowingRequest.EMERGENCY if k >= 30 else FollowingRequest.RUN)
    assert pair.modes[30] == FollowingMode.EMERGENCY and not np.any(pair.commands[30])
    assert np.any(pair.commands[29])
    assert set(pair.modes[30:]) == {FollowingMode.EMERGENCY}


@pytest.mark.parametrize("seed", range(6))
def test_random_sequences_agree(seed: int) -> None:
    """Random paths, start poses, floors, controller flags, requests and segments."""
    rng = np.random.default_rng(seed)
    pair = Pair(_design(slip=float(rng.choice([0.2, 0.4])), lag=float(rng.choice([0.05, 0.5]))))
    pose = np.array([0.0, 0.0, 0.0])
    for _ in range(3):
        kind = rng.integers(3)
        if kind == 2:
            pair.begin_turn(pose[:2], float(pose[2]), float(rng.uniform(-3, 3)))
            for _ in range(200):
                w = pair.step(pose + rng.normal(0, 0.002, 3), FollowingRequest.RUN, None, None)
                if pair.py.mode == FollowingMode.DONE:
                    break
                pose = _move(pose, w, float(rng.uniform(0.7, 1.0)))
            continue
        ys = rng.uniform(-0.4, 0.4, 4)
        points = [[pose[0] + 0.9 * j, pose[1] + (ys[j] if j else 0.0)] for j in range(4)]
        table = _table(points)
        reverse = bool(kind == 1)
        heading = float(table.rows[0, 2]) + (math.pi if reverse else 0.0)
        pose = np.array([pose[0], pose[1], heading + rng.normal(0, 0.05)])
        stop_at = int(rng.integers(30, 400))
        pose = _drive(pair, table, pose, reverse, _feedback(pair.design, rng, 0.05),
                      delivered=lambda k: float(rng.uniform(0.5, 1.0)), steps=500,
                      request=lambda k, s=stop_at: FollowingRequest.STOP if k >= s
                      else FollowingRequest.RUN)


def test_a_table_window_is_read_only_where_it_must_be() -> None:
    """A window around the progress gives the same step as the whole table; one that misses
    a row the step needs is refused, the state unchanged."""
    design = _design()
    whole, windowed = FollowingMachine(design, HORIZON), native.Machine(design)
    whole.begin_drive(False)
    windowed.begin_drive(False)
    pose = np.array([0.0, 0.0, float(S_PATH.rows[0, 2])])
    preview = np.zeros((HORIZON, 4))
    rows = np.ascontiguousarray(S_PATH.rows)
    for _ in range(40):
        first = max(int(whole.progress / S_PATH.ds) - 1, 0)
        window = rows[first:first + 300]
        code, result, _ = windowed.prepare(list(pose), 0, window, first, S_PATH.points,
                                              S_PATH.ds, preview)
        assert code == 0
        planned = whole.prepare(pose, FollowingRequest.RUN, S_PATH)
        if isinstance(planned, FollowingPlan):
            np.testing.assert_allclose(preview, planned.preview, rtol=0, atol=1e-12)
            w = planned.preview[0, 2:]
            code, result = windowed.finish(list(w), False, False)
            planned = whole.finish(w, False, False)
        np.testing.assert_allclose(result[:2], planned.wheel_speeds, rtol=0, atol=1e-12)
        pose = _move(pose, planned.wheel_speeds, 1.0)
    assert whole.mode == FollowingMode.TUBE
    before = windowed.state()
    first = int(whole.progress / S_PATH.ds) + 5  # starts past the progress
    code, _, _ = windowed.prepare(list(pose), 0, rows[first:first + 300], first,
                                  S_PATH.points, S_PATH.ds, preview)
    assert code == FollowingCode.ERROR_TABLE and windowed.state() == before
    with pytest.raises(LookupError):
        whole.prepare(pose, FollowingRequest.RUN, PathTable(S_PATH.rows[first:first + 300],
                                                            first, S_PATH.points, S_PATH.ds))


def test_the_retimed_preview_brakes_within_the_path_acceleration_to_the_slowed_cap() -> None:
    design = _design()
    timed = retime(design, S_PATH, 1.0, 0.45, 0.5, 40)
    assert timed is not None
    speeds = timed[0][:, 0]
    cap = max(0.5 * design.top_speed, design.min_speed)
    assert np.all(np.diff(speeds) >= -design.acceleration * TS * (1 + 1e-9))
    assert np.all(np.diff(speeds) <= design.acceleration * TS * (1 + 1e-9))
    assert speeds[-1] == pytest.approx(cap) and np.all(speeds >= cap - 1e-12)


def test_hostile_calls_return_their_codes_and_change_nothing() -> None:
    design = _design()
    machine = native.Machine(design)
    machine.begin_drive(False)
    rows = np.ascontiguousarray(S_PATH.rows)
    preview = np.zeros((HORIZON, 4))
    before = machine.state()
    args = (0, rows, 0, S_PATH.points, S_PATH.ds)
    assert machine.prepare([np.nan, 0.0, 0.0], *args, preview)[0] == FollowingCode.ERROR_ARGUMENT
    assert machine.prepare([0.0, 0.0, 0.0], 7, *args[1:], preview)[0] == \
        FollowingCode.ERROR_ARGUMENT
    assert machine.prepare([0.0, 0.0, 0.0], *args, np.zeros((1, 4)))[0] == \
        FollowingCode.ERROR_ARGUMENT  # a preview of one sample
    assert machine.prepare([0.0, 0.0, 0.0], 0, None, 0, 0, 1.0, preview)[0] == \
        FollowingCode.ERROR_TABLE  # a drive without its table
    for first, points, ds in ((-1, S_PATH.points, S_PATH.ds), (0, 3, S_PATH.ds),
                              (0, S_PATH.points, 0.0), (0, S_PATH.points, np.nan)):
        assert machine.prepare([0.0, 0.0, 0.0], 0, rows, first, points, ds, preview)[0] == \
            FollowingCode.ERROR_TABLE
    broken = rows.copy()
    broken[0, 3] = np.inf
    assert machine.prepare([0.0, 0.0, 0.0], 0, broken, 0, S_PATH.points, S_PATH.ds,
                           preview)[0] == FollowingCode.ERROR_ARGUMENT
    assert machine.finish([0.0, 0.0], False, False)[0] == FollowingCode.ERROR_STATE
    assert machine.begin_turn([0.0, np.nan], 0.0, 1.0) == FollowingCode.ERROR_ARGUMENT
    assert machine.state() == before
    for _ in range(6):  # to the tube mode: a plan waits for its command
        code, _, plan = machine.prepare([0.0, 0.0, float(rows[0, 2])], *args, preview)
        assert code == 0
    assert plan is not None
    pending = machine.state()
    assert machine.finish([np.inf, 0.0], False, False)[0] == FollowingCode.ERROR_ARGUMENT
    assert machine.state() == pending


def test_a_design_out_of_range_is_refused_naming_the_field() -> None:
    from rlmpc.errors import ParameterError
    with pytest.raises(ParameterError, match="low_speed <= min_speed"):
        following_design(ts=TS, wheel_radius=0.05, track_width=0.15, nominal_slip=(0.15, 0.15),
                         wheel_bounds=BOUNDS, wheel_step=STEP, stop_rate=25.0, low_speed=0.3,
                         top_speed=0.45, min_speed=0.2, acceleration=0.4,
                         speed_law=SpeedScaleLaw(), turn_law=TurnLaw(0.8, 2.0))
    with pytest.raises(ParameterError, match="FollowingDesign.ts"):
        FollowingDesign(**{**_design().__dict__, "ts": float("nan")})
    with pytest.raises(ValueError, match="finite"):
        native.Machine({**_design().__dict__, "acceleration": float("inf")})


@pytest.mark.parametrize("reverse", [False, True])
def test_a_floor_below_the_envelope_enters_the_low_speed_mode_to_the_end(reverse: bool) -> None:
    """The wheels deliver 55 % from sample 20 on: sigma reaches its floor, the floor's speed
    stays below v_low, and the next trigger switches to the low-speed mode (the host's rule),
    which follows the rest of the path to its end; C = Python at every step (Pair), the guard's
    wheel box and Ts a_max at every step and at the switch."""
    design = _design(slip=0.3)
    pair = Pair(design)
    heading = float(S_PATH.rows[0, 2]) + (math.pi if reverse else 0.0)
    pose = _drive(pair, S_PATH, np.array([0.0, 0.0, heading]), reverse, _feedback(design),
                  delivered=lambda k: 0.55 if k >= 20 else 1.0, steps=900)
    modes = pair.modes
    assert FollowingMode.LOW_SPEED in modes and modes[-1] == FollowingMode.DONE
    first = modes.index(FollowingMode.LOW_SPEED)
    assert modes[first - 1] == FollowingMode.TUBE  # entered from the tube mode
    assert abs(min(pair.changes) - design.sigma_min) <= 1e-12  # at the floor when it began
    after = modes[first:]
    end = after.index(FollowingMode.STOP) if FollowingMode.STOP in after else after.index(
        FollowingMode.DONE)
    assert set(after[:end]) == {FollowingMode.LOW_SPEED}  # never left before the path's end
    assert set(after[end:]) <= {FollowingMode.STOP, FollowingMode.DONE}
    # the switch into it: within the wheel box and one Ts a_max of the tube's last command
    switch = pair.commands[first] - pair.commands[first - 1]
    assert np.all(np.abs(switch) <= STEP + 1e-12)
    assert np.all((pair.commands[first] >= BOUNDS[0]) & (pair.commands[first] <= BOUNDS[1]))
    # the robot arrives at the path's end (the point-ahead law brings the axle onto it)
    assert np.hypot(*(pose[:2] - S_PATH.rows[-1, :2])) < 2.0 * design.low_done
    # the reference ran below the envelope, at or above the floor
    ran = [pair.py_results[k].speed for k in range(first, first + end)]
    assert all(design.low_floor <= v < design.low_speed or v == 0.0 for v in ran)
    progress = [pair.py_results[k].progress for k in range(first, first + end)]
    assert np.all(np.diff(progress) >= 0.0)  # s_r never decreases
    assert progress[-1] == pytest.approx(S_PATH.length)


def test_the_low_speed_mode_starts_only_on_a_trigger_at_the_floor_below_the_envelope() -> None:
    assert enters_low_speed(True, 0.3, 0.3, 0.1, 0.18)
    assert not enters_low_speed(False, 0.3, 0.3, 0.1, 0.18)  # no trigger
    assert not enters_low_speed(True, 0.31, 0.3, 0.1, 0.18)  # sigma above its floor
    assert not enters_low_speed(True, 0.3, 0.3, 0.18, 0.18)  # the floor delivers v_low
    # a floor that delivers the envelope: slowed, never the low-speed mode
    pair = Pair(_design(slip=0.3))
    _drive(pair, S_PATH, np.array([0.0, 0.0, float(S_PATH.rows[0, 2])]), False,
           _feedback(pair.design), delivered=lambda k: 0.55 if 20 <= k < 26 else 1.0)
    assert FollowingMode.LOW_SPEED not in pair.modes


def test_bad_low_speed_constants_are_refused_naming_the_field() -> None:
    from rlmpc.errors import ParameterError
    base = _design().__dict__
    for name, value, match in (("low_lead", 0.0, "FollowingDesign.low_lead"),
                               ("low_gain", -1.0, "FollowingDesign.low_gain"),
                               ("low_ahead", float("nan"), "FollowingDesign.low_ahead"),
                               ("low_done", 0.0, "FollowingDesign.low_done"),
                               ("low_margin", 1.5, "FollowingDesign.low_margin"),
                               ("low_floor", 0.2, "low_floor <= low_speed")):
        with pytest.raises(ParameterError, match=match):
            FollowingDesign(**{**base, name: value})
    with pytest.raises(ValueError, match="low_lead"):
        native.Machine({**base, "low_lead": 0.0})


def test_the_guard_holds_a_tight_acceleration_limit_at_the_switch_into_low_speed() -> None:
    """Ts a_max of 0.3 rad/s and a stiff point-ahead gain: the law asks for more than the
    guard allows at the switch into the low-speed mode; the guard clips it (and says so),
    and no step, the switch included, moves a wheel by more than 0.3 rad/s or leaves the box;
    C = Python throughout."""
    tight = 0.3
    design = FollowingDesign(**{**_design(slip=0.3).__dict__, "wheel_step": tight,
                                "low_gain": 4.0})
    pair = Pair(design)
    _drive(pair, S_PATH, np.array([0.0, 0.0, float(S_PATH.rows[0, 2])]), False,
           _feedback(design), delivered=lambda k: 0.55 if k >= 20 else 1.0, steps=900)
    first = pair.modes.index(FollowingMode.LOW_SPEED)
    assert pair.py_results[first].clipped  # the switch needed the guard
    steps = np.abs(np.diff(np.array([np.zeros(2), *pair.commands]), axis=0))
    assert np.all(steps <= tight + 1e-12)
    assert np.all(np.abs(np.array(pair.commands)) <= BOUNDS[1])
    assert pair.modes[-1] == FollowingMode.DONE


def test_a_low_speed_step_whose_window_misses_its_row_changes_nothing() -> None:
    """In the low-speed mode a table window that starts past the reference's progress is
    ERROR_TABLE in C and LookupError in Python, and neither machine's state moves."""
    design = _design(slip=0.3)
    pair = Pair(design)
    pose = np.array([0.0, 0.0, float(S_PATH.rows[0, 2])])
    pair.begin_drive(False)
    controller = _feedback(design)
    for k in range(400):
        w = pair.step(pose, FollowingRequest.RUN, S_PATH, controller)
        if pair.py.mode == FollowingMode.LOW_SPEED and pair.modes[-1] == FollowingMode.LOW_SPEED:
            break
        pose = _move(pose, w, 0.55 if k >= 20 else 1.0)
    assert pair.py.mode == FollowingMode.LOW_SPEED
    before, progress = pair.c.state(), pair.py.progress
    first = int(progress / S_PATH.ds) + 5
    rows = np.ascontiguousarray(S_PATH.rows[first:first + 300])
    code, _, _ = pair.c.prepare(list(pose), 0, rows, first, S_PATH.points, S_PATH.ds,
                                np.zeros((HORIZON, 4)))
    assert code == FollowingCode.ERROR_TABLE and pair.c.state() == before
    with pytest.raises(LookupError):
        pair.py.prepare(pose, FollowingRequest.RUN,
                        PathTable(S_PATH.rows[first:first + 300], first, S_PATH.points,
                                  S_PATH.ds))
    assert pair.py.progress == progress and pair.py.mode == FollowingMode.LOW_SPEED
