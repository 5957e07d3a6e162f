"""The C step (rlmpc._native.step) against the Python step it replaces.

Both controllers are built from one problem and step on the same measured errors, in closed
loops on and off the model: every command agrees to 1e-12 rad/s, and every status, plan
source, iteration count, saturation and re-anchoring flag is the same.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rlmpc
from rlmpc import LaguerreBasis, LinearPlant, NonlinearPlant, paper_problem, simulate
from rlmpc.bench.runner import bench_scenarios, figure_eight_problem
from rlmpc.control.controller import LMPC
from rlmpc.control.native import NATIVE_STEP, NativeController, controller_spec
from rlmpc.control.qp import QPStatus
from rlmpc.control.robust import RobustLMPC
from rlmpc.control.step import ControlStep, PlanSource

pytestmark = pytest.mark.skipif(not NATIVE_STEP, reason="rlmpc._native.step was not built")

PAPER = paper_problem()
E0 = np.array([-0.10, -0.20, -0.20])
TOLERANCE = 1e-12  # rad/s


class Twin:
    """Steps a Python and a native controller on the same errors and compares each step."""

    def __init__(self, build) -> None:  # type: ignore[no-untyped-def]
        self.python, self.native = build(native=False), build(native=True)
        assert not self.python.native and self.native.native
        self.robust = self.python.robust
        self.seen: list[tuple[QPStatus, PlanSource, bool, bool]] = []
        self.worst = 0.0

    def reset(self, error, wheel_speeds=None, start: int = 0) -> None:  # type: ignore[no-untyped-def]
        self.python.reset(error, wheel_speeds, start)
        self.native.reset(error, wheel_speeds, start)

    @property
    def nominal(self) -> np.ndarray:
        np.testing.assert_allclose(self.native.nominal, self.python.nominal, rtol=0,
                                   atol=TOLERANCE)
        return self.python.nominal

    def step(self, error) -> ControlStep:  # type: ignore[no-untyped-def]
        a, b = self.python.step(error), self.native.step(error)
        for name in ("wheel_speeds", "feedback", "nominal_feedback"):
            difference = float(np.max(np.abs(getattr(a, name) - getattr(b, name))))
            assert difference <= TOLERANCE, (name, a, b)
            self.worst = max(self.worst, difference)
        assert (a.status, a.source, a.iterations, a.saturated, a.recovered) == (
            b.status, b.source, b.iterations, b.saturated, b.recovered), (a, b)
        assert self.python.sample == self.native.sample
        plans = self.python.plan, self.native.plan
        assert (plans[0] is None) == (plans[1] is None)
        if plans[0] is not None:
            np.testing.assert_allclose(plans[1], plans[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(self.native.previous_wheel_speeds,
                                   self.python.previous_wheel_speeds, rtol=0, atol=TOLERANCE)
        self.seen.append((a.status, a.source, a.saturated, a.recovered))
        return a


def _both(problem, basis=None, **options):  # type: ignore[no-untyped-def]
    return [Twin(lambda native: LMPC(problem, basis, native=native)),
            Twin(lambda native: RobustLMPC(problem, basis, native=native, **options))]


def _slips(steps: int, base: float, patch: float, start: int = 40, stop: int = 60) -> np.ndarray:
    slips = np.full((steps, 2), base)
    slips[start:stop] = patch
    return slips


@pytest.mark.parametrize("basis", [None, LaguerreBasis.pulse(2, 15)], ids=["lmpc", "mpc"])
def test_paper_run_on_the_linear_model_with_vertex_disturbances(basis) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(3)
    d = rng.choice([-1.0, 1.0], size=(160, 3)) * np.array([0.015, 0.0, 0.015])
    for twin in _both(PAPER, basis):
        simulate(twin, LinearPlant(PAPER.model, d), PAPER, E0, 160)
        assert len(twin.seen) == 160


def test_stress_scenario_from_the_corners_of_the_tightened_box() -> None:
    scenario = bench_scenarios()["stress"]
    for e0 in scenario.initial_errors:
        for twin in _both(scenario.problem):
            simulate(twin, LinearPlant(scenario.problem.model, np.zeros((40, 3))),
                     scenario.problem, e0, 40)


def test_figure_eight_on_the_robot_with_its_window_per_sample() -> None:
    eight = figure_eight_problem()
    steps = int(eight.model.reference.steps)
    slips = np.tile(eight.model.robot.nominal_slip, (steps, 1))
    for twin in _both(eight):
        simulate(twin, NonlinearPlant(eight.model, slips), eight, E0, steps)
        assert twin.native.sample == steps


def test_mud_patch_with_clipping_recoveries_and_every_fallback() -> None:
    """Slip 0.6 for 4 s: the QP goes infeasible, the relaxed plan and the emergency law act,
    the robust controller re-anchors; and the plain tube law is clipped by the guard."""
    slips = _slips(160, 0.15, 0.6)
    twins = [*_both(PAPER), Twin(lambda native: RobustLMPC(PAPER, recovery=False,
                                                            native=native))]
    for twin in twins:
        simulate(twin, NonlinearPlant(PAPER.model, slips), PAPER, E0, 160)
    seen = {entry for twin in twins for entry in twin.seen}
    assert any(entry[3] for entry in seen)  # a re-anchoring
    assert any(entry[2] for entry in seen)  # a clipped command
    assert {entry[0] for entry in seen} >= {QPStatus.OPTIMAL, QPStatus.INFEASIBLE}


def test_an_acceleration_limit_bounds_the_input_steps_in_both() -> None:
    from dataclasses import replace

    limited = replace(PAPER, wheel_acceleration_limit=25.0)
    for twin in _both(limited):
        simulate(twin, NonlinearPlant(limited.model, _slips(160, 0.15, 0.3)), limited, E0, 160)


def test_mujoco_robot() -> None:
    pytest.importorskip("mujoco", reason='the MuJoCo plant needs: pip install "rlmpc[mujoco]"')
    from rlmpc.robots.mujoco_robot import MujocoPlant, MujocoRobot

    for twin in _both(PAPER):
        simulate(twin, MujocoPlant(PAPER.model, MujocoRobot()), PAPER, E0, 80)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(e0=st.tuples(*(st.floats(-1.5, 1.5),) * 3),
       iterations=st.sampled_from([1, 2, 3, 1000]),
       patch=st.floats(0.0, 0.7), seed=st.integers(0, 2**16))
def test_random_runs_agree_at_every_status(e0, iterations, patch, seed) -> None:  # type: ignore[no-untyped-def]
    """Random starts (inside and far outside E), iteration caps that stop DAQP early, and
    slip patches: whatever status and fallback a step ends in, both steps end in it."""
    rng = np.random.default_rng(seed)
    slips = _slips(60, 0.15, patch, start=int(rng.integers(0, 30)), stop=60)
    twins = [Twin(lambda native: LMPC(PAPER, max_iterations=iterations, native=native)),
             Twin(lambda native: RobustLMPC(PAPER, max_iterations=iterations, native=native))]
    for twin in twins:
        simulate(twin, NonlinearPlant(PAPER.model, slips), PAPER, np.array(e0), 60)


def test_the_fixed_sweep_visits_every_status_and_source() -> None:
    """The statuses and plan sources the property test means to cover, shown to be reached."""
    seen: set[tuple[QPStatus, PlanSource, bool, bool]] = set()
    for iterations, e0, patch in [(1, (0.4, -0.4, 0.4), 0.15), (2, (1.2, 1.0, -1.0), 0.6),
                                  (1000, E0, 0.6), (1, E0, 0.4)]:
        for twin in _both(PAPER) if iterations == 1000 else [
                Twin(lambda native: LMPC(PAPER, max_iterations=iterations, native=native)),
                Twin(lambda native: RobustLMPC(PAPER, max_iterations=iterations,
                                               native=native))]:
            simulate(twin, NonlinearPlant(PAPER.model, _slips(60, 0.15, patch)), PAPER,
                     np.array(e0), 60)
            seen |= set(twin.seen)
    assert {entry[0] for entry in seen} == set(QPStatus) - {QPStatus.NUMERICAL_FAILURE}
    # the certified funnel law's source is its own (tests/test_funnel_law.py)
    assert {entry[1] for entry in seen} == set(PlanSource) - {PlanSource.CERTIFIED}


def test_a_malformed_spec_is_refused_not_read_out_of_bounds() -> None:
    spec = controller_spec(RobustLMPC(PAPER, native=False), 1e-9)
    spec["planner"]["qp"]["hessian"] = spec["planner"]["qp"]["hessian"][:-1]
    with pytest.raises(ValueError, match="hessian"):
        NativeController(spec)
    spec = controller_spec(RobustLMPC(PAPER, native=False), 1e-9)
    spec["planner"]["qp"]["size"] = 10_000
    with pytest.raises(ValueError):
        NativeController(spec)
    del spec["planner"]
    with pytest.raises(ValueError, match="planner"):
        NativeController(spec)
    controller = NativeController(controller_spec(LMPC(PAPER, native=False), 1e-9))
    assert controller.reset(E0, None, 0) == 0
    with pytest.raises(ValueError, match="out"):
        controller.step(E0, np.empty(3))
    with pytest.raises(ValueError, match="e"):
        controller.step(np.zeros(2), np.empty(4))


@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_a_step_that_overflows_is_refused_and_changes_nothing_it_reports(native: bool) -> None:
    controller = RobustLMPC(PAPER, native=native)
    controller.reset(E0)
    controller.step(E0)
    before = controller.nominal, controller.previous_wheel_speeds, controller.sample
    with pytest.raises(rlmpc.errors.MeasurementError, match="overflows"):
        controller.step(np.array([1.7e308, -1.7e308, 1.7e308]))
    after = controller.nominal, controller.previous_wheel_speeds, controller.sample
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])
    assert before[2] == after[2]
    controller.step(E0)  # and it goes on


def test_certified_nonlinear_tube_with_terminal_rows_under_adversarial_slip() -> None:
    """The certified tube's region and terminal rows are QP rows of the same layout: the C
    step gives the Python step's commands on the exact robot with greedy slip."""
    from rlmpc.model.error_model import pose_from_error, tracking_error
    from rlmpc.studies.certified import certified_controller

    problem, tube, _ = certified_controller(native=False)
    twin = Twin(lambda native: RobustLMPC(problem, tube=tube, native=native))
    assert twin.python.qp.constraints.shape[0] > 3 * 15 + 2 * 15  # terminal rows present
    model, robot = problem.model, problem.model.robot
    e = np.array([0.006, -0.004, 0.03])
    pose = pose_from_error(model.reference.pose(0.0), e)
    twin.reset(e)
    rng = np.random.default_rng(5)
    for k in range(160):
        step = twin.step(e)
        slip = robot.nominal_slip + rng.choice([-1.0, 1.0], 2) * tube.slip_spread
        pose = robot.step(pose, step.wheel_speeds, model.ts, slip)
        e = tracking_error(pose, model.reference.pose((k + 1) * model.ts))
        assert step.status is QPStatus.OPTIMAL and not step.recovered
    assert twin.worst <= TOLERANCE


def test_certified_eight_with_o_rows_on_the_first_state_agrees_in_c() -> None:
    """Along the certified figure-eight every window carries O's rows on e_bar_1 (condensed
    at the step in C, in NumPy for the Python step): the same commands, statuses and sources
    on the exact robot with bang-bang slip from e(0) in O, and through the fallback chain
    (shifted plan, emergency law, re-anchoring) from outside O with a mud patch."""
    from rlmpc.model.error_model import pose_from_error, tracking_error
    from rlmpc.studies.certified import certified_eight_controller, initial_errors

    problem, tube, _ = certified_eight_controller(native=False)
    twin = Twin(lambda native: RobustLMPC(problem, tube=tube, native=native))
    horizon = twin.python.basis.horizon
    assert twin.python.qp.lower.size == horizon * 5 + tube.terminal.size  # O's rows present
    assert twin.native._native is not None
    model, robot = problem.model, problem.model.robot
    rng = np.random.default_rng(8)
    starts = [(initial_errors(tube, 1, rng)[0], 2000, 0.15), (tube.region.error_upper, 6000, 0.5)]
    for e, start, patch in starts:
        pose = pose_from_error(model.reference.pose(start * model.ts), e)
        twin.reset(e, start=start)
        for k in range(start, start + 150):
            step = twin.step(e)
            slip = robot.nominal_slip + rng.choice([-1.0, 1.0], 2) * tube.slip_spread
            if 40 <= k - start < 50:
                slip = np.full(2, patch)
            pose = robot.step(pose, step.wheel_speeds, model.ts, slip)
            e = tracking_error(pose, model.reference.pose((k + 1) * model.ts))
    sources = {seen[1] for seen in twin.seen[:150]}
    assert sources == {PlanSource.OPTIMAL}  # from O with slip in the interval
    assert len({seen[1] for seen in twin.seen[150:]}) > 1  # the chain acts outside O
    assert twin.worst <= TOLERANCE


def test_a_100000_sample_path_is_accepted_and_its_windows_are_condensed_at_the_step() -> None:
    """334 laps of the figure-eight: the controller keeps the model along the path, not a
    window per sample, and the native step follows the Python one on it."""
    from dataclasses import replace

    from rlmpc import figure_eight_trajectory

    eight = figure_eight_problem()
    long_path = figure_eight_trajectory(6.0, 60.0, 0.2, laps=334)
    assert long_path.steps >= 100_000
    problem = replace(eight, model=replace(eight.model, reference=long_path), envelope=None)
    twin = Twin(lambda native: RobustLMPC(problem, native=native))
    twin.reset(E0, start=99_000)
    e = E0.copy()
    for _ in range(20):
        e = 0.9 * e
        twin.step(e)
    assert twin.native.sample == 99_020


def test_the_native_step_compiled_the_daqp_that_is_installed() -> None:
    from rlmpc.control.native import DAQP_VERSION, INSTALLED_DAQP_VERSION

    assert DAQP_VERSION == INSTALLED_DAQP_VERSION == "0.11.0"  # pinned in pyproject.toml


class _StepByStep:
    """A controller seen only through reset and step (simulate's loop in Python)."""

    def __init__(self, controller) -> None:  # type: ignore[no-untyped-def]
        self.controller, self.robust = controller, controller.robust

    def reset(self, error) -> None:  # type: ignore[no-untyped-def]
        self.controller.reset(error)

    def step(self, error) -> ControlStep:  # type: ignore[no-untyped-def]
        return self.controller.step(error)

    @property
    def nominal(self) -> np.ndarray:
        return self.controller.nominal


@pytest.mark.parametrize("scenario", ["paper", "figure_eight", "stress"])
def test_a_closed_loop_on_the_linear_plant_in_c_records_what_the_step_loop_records(scenario):  # type: ignore[no-untyped-def]
    from rlmpc.model.plant import draw_disturbances

    if scenario == "figure_eight":
        problem, e0, steps = figure_eight_problem(), E0, 300
    else:
        bench = bench_scenarios()[scenario]
        problem, e0, steps = bench.problem, bench.initial_errors[0], 160
    d = 4.0 * draw_disturbances(problem.disturbance, steps, 5)  # off the model: re-anchoring
    for build in (LMPC, RobustLMPC):
        fast, slow = build(problem), build(problem)
        z = fast.tube.z if fast.robust else None
        tube = None if z is None else (z, z.facets())
        a = simulate(fast, LinearPlant(problem.model, d), problem, e0, steps, tube=tube)
        b = simulate(_StepByStep(slow), LinearPlant(problem.model, d), problem, e0, steps,
                     tube=tube)
        assert fast.sample == slow.sample == steps
        for name in ("error", "nominal", "feedback", "nominal_feedback", "wheel_speeds",
                     "status", "source", "iterations", "saturated", "recovered", "pose",
                     "tube_gauge", "state_violation", "input_violation"):
            left, right = getattr(a, name), getattr(b, name)
            if left is None or right is None:
                assert left is None and right is None, name
            else:
                np.testing.assert_array_equal(left, right, err_msg=name)
        assert a.step_time.shape == (steps,) and np.all(a.step_time > 0)
        if fast.robust:
            assert a.recoveries > 0  # the off-model part was reached


def test_without_the_extension_the_python_step_runs_and_native_true_says_why() -> None:
    """No compiler at install: the Python step is the default and gives the same commands;
    asking for the C step is a ParameterError that says how to get it."""
    import json
    import subprocess
    import sys

    script = (
        "import sys, json; sys.modules['rlmpc._native.step'] = None\n"
        "import numpy as np, rlmpc\n"
        "from rlmpc.errors import ParameterError\n"
        "p = rlmpc.paper_problem(); c = rlmpc.RobustLMPC(p)\n"
        "assert not c.native\n"
        "try:\n    rlmpc.RobustLMPC(p, native=True)\nexcept ParameterError as e:\n"
        "    assert 'was not built' in str(e)\nelse:\n    raise SystemExit('no error')\n"
        "plant = rlmpc.LinearPlant(p.model, rlmpc.draw_disturbances(p.disturbance, 40, 3))\n"
        "r = rlmpc.simulate(c, plant, p, [-0.1, -0.2, -0.2], 40)\n"
        "print(json.dumps(r.wheel_speeds.tolist()))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, timeout=120)
    from rlmpc.model.plant import draw_disturbances

    c = RobustLMPC(PAPER)
    assert c.native
    plant = LinearPlant(PAPER.model, draw_disturbances(PAPER.disturbance, 40, 3))
    r = simulate(c, plant, PAPER, [-0.1, -0.2, -0.2], 40)
    np.testing.assert_allclose(np.array(json.loads(done.stdout)), r.wheel_speeds, rtol=0,
                               atol=TOLERANCE)


@pytest.mark.parametrize(("basis", "coupled"), [(LaguerreBasis(orders=(3, 2)), False),
                                                 (LaguerreBasis.pulse(2, 6), True)],
                         ids=["five-variables", "pulse-coupled-q"])
def test_figure_eight_windows_of_other_sizes_and_a_coupled_weight_agree(basis, coupled) -> None:  # type: ignore[no-untyped-def]
    """A window's condensation and its M = C R^-1 are unrolled for the default basis' four
    variables; other sizes take the general loops, and a Q with off-diagonal entries the full
    W Gamma L (the diagonal one its shortcut): every step agrees to 1e-12 all the same."""
    import dataclasses

    eight = figure_eight_problem()
    if coupled:
        eight = dataclasses.replace(eight, q=eight.q + np.array([[0.0, 30.0, 0.0],
                                                                 [30.0, 0.0, 2.0],
                                                                 [0.0, 2.0, 0.0]]))
    steps = 120
    slips = np.tile(eight.model.robot.nominal_slip, (steps, 1))
    for twin in _both(eight, basis):
        simulate(twin, NonlinearPlant(eight.model, slips), eight, E0, steps)
        assert twin.native.sample == steps


def test_a_window_formed_with_avx_steps_as_with_sse2() -> None:
    """Where the processor runs AVX the native step condenses a window and forms its M four
    variables to a register (window.c, window_ldp.c); with RLMPC_NATIVE_NO_AVX set it takes
    the SSE2 pairs. The shipped build lets the compiler reassociate sums (DAQP's
    -fassociative-math), so the two agree to rounding: a figure-eight run off the model gives
    every command to 1e-12 and the same statuses, sources and iteration counts (bit for bit
    where built without it: tests/test_native_asan.py)."""
    import json
    import os
    import subprocess
    import sys

    from rlmpc._native import step as native_step

    if not native_step.WINDOW_AVX:
        pytest.skip("this build or processor forms a window without AVX")
    script = (
        "import json, numpy as np\n"
        "from rlmpc import NonlinearPlant, simulate\n"
        "from rlmpc._native import step as native_step\n"
        "from rlmpc.bench.runner import figure_eight_problem\n"
        "from rlmpc.control.robust import RobustLMPC\n"
        "assert native_step.WINDOW_AVX == 0\n"
        "eight = figure_eight_problem(); steps = 150\n"
        "slips = np.tile(eight.model.robot.nominal_slip, (steps, 1)) * 0.97\n"
        "r = simulate(RobustLMPC(eight, native=True), NonlinearPlant(eight.model, slips),\n"
        "             eight, [-0.10, -0.20, -0.20], steps)\n"
        "print(json.dumps({'w': r.wheel_speeds.tolist(), 'codes': [[int(s), int(o), int(i)] "
        "for s, o, i in zip(r.status, r.source, r.iterations)]}))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, timeout=300,
                          env={**os.environ, "RLMPC_NATIVE_NO_AVX": "1"})
    without = json.loads(done.stdout)
    eight = figure_eight_problem()
    steps = 150
    slips = np.tile(eight.model.robot.nominal_slip, (steps, 1)) * 0.97
    run = simulate(RobustLMPC(eight, native=True), NonlinearPlant(eight.model, slips), eight,
                   E0, steps)
    np.testing.assert_allclose(run.wheel_speeds, np.array(without["w"]), rtol=0,
                               atol=TOLERANCE)
    assert [[int(s), int(o), int(i)] for s, o, i in zip(run.status, run.source, run.iterations)
            ] == without["codes"]
