"""Adversarial slip runs in C (rlmpc.studies.slip_runs, Controller.run_slip) against the
Python reference (rlmpc.studies.certified.run_adversarial): from the same seed the same
slip sequence, the same states and gauges to 1e-12 and identical counts, for the bang-bang,
greedy and random-search adversaries, on the certified circle (its certified tube, and the linear tube at
a slip spread that leaves it) and along the figure-eight (a time-varying model, runs
starting mid-lap, a terminal-set count); and the entry point's refusals."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from rlmpc.errors import ControllerStateError
from rlmpc.studies.certified import (
    CampaignCounts,
    certified_controller,
    initial_errors,
    run_adversarial,
    run_adversarial_native,
)
from rlmpc.studies.slip_runs import (
    ADVERSARIES,
    GREEDY,
    bang_bang_choices,
    run_slip,
    slip_corners,
)

MODES = ADVERSARIES


@pytest.fixture(scope="module")
def circle():
    problem, tube, controller = certified_controller()
    if not controller.native:
        pytest.skip("the C step is not built")
    return problem, tube, controller


def test_bulk_draws_are_the_per_sample_draws() -> None:
    one, bulk = np.random.default_rng(11), np.random.default_rng(11)
    each = [int(one.integers(4)) for _ in range(500)]
    np.testing.assert_array_equal(bang_bang_choices(bulk, 500), each)
    assert one.random() == bulk.random()  # the generator is left in the same state


def compare(problem, tube, controller, starts, steps, mode, seed, spread=None,
            start_samples=None, terminal=None) -> CampaignCounts:
    """Runs both ways from each start with generators of the same seed; returns the counts."""
    python, native = CampaignCounts(), CampaignCounts()
    rng_python, rng_native = np.random.default_rng(seed), np.random.default_rng(seed)
    for i, e0 in enumerate(starts):
        start = 0 if start_samples is None else int(start_samples[i])
        trace: list = []
        run_adversarial(problem, tube, controller, e0, steps, mode, rng_python, python,
                        spread=spread, start=start, terminal=terminal, trace=trace)
        run = run_adversarial_native(problem, tube, controller, e0, steps, mode, rng_native,
                                     native, spread=spread, start=start, terminal=terminal)
        assert run is not None
        errors = np.array([row[0] for row in trace])
        np.testing.assert_array_equal(run.slips, np.array([row[1] for row in trace]))
        np.testing.assert_allclose(run.errors[:-1], errors, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(run.gauges, [row[2] for row in trace], rtol=1e-12, atol=0.0)
    for name in ("runs", "steps", "exits", "violations", "qp_failures", "fallbacks",
                 "terminal_exits"):
        assert getattr(native, name) == getattr(python, name), name
    assert native.max_gauge == pytest.approx(python.max_gauge, rel=1e-12, abs=0.0)
    assert native.cost == pytest.approx(python.cost, rel=1e-12, abs=0.0)
    assert rng_native.random() == rng_python.random()  # the same draws were taken
    return native


@pytest.mark.parametrize("mode", MODES)
def test_the_certified_circle_in_c_is_the_python_run(circle, mode: str) -> None:
    problem, tube, controller = circle
    starts = initial_errors(tube, 4, np.random.default_rng(2))
    counts = compare(problem, tube, controller, starts, 160, mode, seed=3)
    assert counts.exits == 0 and counts.max_gauge > 0.1  # certified: inside, not trivially


@pytest.mark.parametrize("mode", MODES)
def test_runs_that_leave_the_tube_count_the_same(circle, mode: str) -> None:
    """Slip far beyond the certified interval (+-0.05): exits and violations, both ways."""
    problem, tube, controller = circle
    starts = initial_errors(tube, 3, np.random.default_rng(4))
    counts = compare(problem, None, controller, starts, 160, mode, seed=5,
                     spread=np.array([0.05, 0.05]))
    assert counts.exits > 0


@dataclass
class Halfspaces:
    """O = {e : normals e <= offsets}, as RobustTerminalSet tests it (tol = 0)."""

    normals: np.ndarray
    offsets: np.ndarray

    def contains(self, e: np.ndarray, tol: float = 1e-12) -> bool:
        return bool(np.all(self.normals @ e <= self.offsets * (1.0 + tol)))


@pytest.fixture(scope="module")
def eight():
    from rlmpc.studies.campaign import _prepared
    from rlmpc.studies.scenario import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "examples"
                             / "figure_eight_linear.toml")
    item = _prepared(scenario, "robust_lmpc")
    if not item.controller.native:
        pytest.skip("the C step is not built")
    return item.problem, item.controller


@pytest.mark.parametrize("mode", MODES)
def test_the_figure_eight_from_mid_lap_with_a_terminal_count(eight, mode: str) -> None:
    problem, controller = eight
    box = np.array([0.005, 0.005, 0.005])  # smaller than the starts: e_bar begins outside
    terminal = Halfspaces(np.vstack([np.eye(3), -np.eye(3)]), np.concatenate([box, box]))
    starts = np.random.default_rng(6).uniform(-0.01, 0.01, size=(3, 3))
    counts = compare(problem, None, controller, starts, 120, mode, seed=7,
                     spread=np.array([0.01, 0.01]), start_samples=[0, 80, 150],
                     terminal=terminal)
    assert counts.terminal_exits > 0


def valid_arguments(problem, controller, steps: int = 5) -> list:
    """The arguments of Controller.run_slip for a short bang-bang run, after reset."""
    model = problem.model
    e0 = np.zeros(3)
    controller.reset(e0)
    z = controller.tube.z
    references = np.ascontiguousarray(model.reference.pose(model.ts * np.arange(steps + 1)))
    low, high = problem.wheel_speed_bounds
    errors = np.zeros((steps + 1, 3))
    return [references[0].copy(), references, steps,
            slip_corners(model.robot, np.array([0.01, 0.01])), np.zeros(steps, np.int32),
            np.array([model.robot.wheel_radius, model.robot.track_width, model.ts]),
            np.concatenate([problem.error_limit, np.broadcast_to(low, 2),
                            np.broadcast_to(high, 2)]).astype(np.float64),
            np.concatenate([problem.q.ravel(), problem.r.ravel()]), *z.gauge_table.arrays(),
            np.array(z.center, dtype=np.float64), np.zeros((0, 3)), np.zeros(0), 0, 0, errors,
            np.zeros((steps, 2)), np.zeros(steps), np.zeros(6, np.int64), np.zeros(3),
            np.zeros((steps, 0, 2))]


def test_the_entry_point_refuses_bad_arguments(circle) -> None:
    problem, _, controller = circle
    arguments = valid_arguments(problem, controller)
    assert controller.run_slip(*arguments) and arguments[21][0] == 5

    def with_(index: int, value: object) -> list:
        changed = valid_arguments(problem, controller)
        changed[index] = value
        return changed

    nan_pose = np.array([np.nan, 0.0, 0.0])
    bad = [with_(0, nan_pose), with_(1, np.zeros((5, 3))), with_(2, -1), with_(2, 10**9),
           with_(3, np.zeros((3, 2))), with_(4, np.full(5, 4, np.int32)),
           with_(4, np.full(5, -2, np.int32)), with_(5, np.array([0.05, 0.0, 0.2])),
           with_(6, np.zeros(6)), with_(7, np.zeros(12)), with_(10, np.array([10**6])),
           with_(11, np.zeros(0, np.int64)), with_(14, np.zeros((2, 2))),
           with_(15, np.zeros(1)), with_(16, -1), with_(19, np.zeros((4, 2))),
           with_(20, np.zeros(6)), with_(21, np.zeros(5, np.int64)), with_(22, np.zeros(2)),
           with_(23, np.zeros((4, 1, 2))), with_(23, np.zeros((5, 1, 3))),
           with_(23, np.full((5, 1, 2), np.inf))]
    errors = np.zeros((6, 3))
    overlapping = with_(18, errors)
    overlapping[20] = errors.reshape(-1)[:5]  # the gauges inside the errors
    bad.append(overlapping)
    for arguments in bad:
        with pytest.raises(ValueError):
            controller.run_slip(*arguments)
    for arguments in [with_(0, np.zeros(3, np.float32)), with_(4, np.zeros(5, np.int64)),
                      with_(18, np.zeros((6, 3))[:, ::1].T.copy().T),
                      with_(21, np.zeros(6, np.int32)), with_(8, None)]:
        with pytest.raises(TypeError):
            controller.run_slip(*arguments)
    with pytest.raises(TypeError):
        controller.run_slip(*arguments[:-1])


def test_a_run_before_reset_is_refused(circle) -> None:
    problem, tube, _ = circle
    from rlmpc.control.robust import RobustLMPC

    fresh = RobustLMPC(problem, tube=tube)
    with pytest.raises(ControllerStateError):
        run = valid_arguments(problem, fresh)
        fresh2 = RobustLMPC(problem, tube=tube)
        fresh2.run_slip(*run)
    assert run_slip(problem, RobustLMPC(problem, tube=tube, native=False), np.zeros(3), 3,
                    slip_corners(problem.model.robot, tube.slip_spread),
                    np.full(3, GREEDY, np.int32)) is None
