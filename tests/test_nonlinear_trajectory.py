"""The certified nonlinear tube used by the controller along the figure-eight: the robust
terminal set O, the QP rows on e_bar_1, the theorem's consequences and the one-line refusals."""

from __future__ import annotations

import copy
import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from rlmpc.control.nonlinear_tube import NonlinearEnvelopeTube
from rlmpc.control.qp import QPStatus
from rlmpc.control.robust import RobustLMPC, _certified_trajectory_rows
from rlmpc.control.samples import input_box_rule
from rlmpc.errors import ParameterError, SetComputationError
from rlmpc.export.checks import estimate_size
from rlmpc.model.interval_model import interval_enclosure
from rlmpc.sets.remainder import RemainderRegion
from rlmpc.sets.robust_terminal import robust_admissible_set
from rlmpc.studies.certified import (
    CampaignCounts,
    certified_eight_controller,
    eight_feasibility,
    eight_starts,
    initial_errors,
    run_adversarial,
)


@pytest.fixture(scope="module")
def eight() -> tuple:  # type: ignore[type-arg]
    """examples/certified_nonlinear_eight.toml: problem, certified tube, robust LMPC (Python)."""
    return certified_eight_controller(native=False)


def _in_box(points: np.ndarray, low: np.ndarray, high: np.ndarray, scale: float) -> bool:
    rounding = 1e-12 * scale  # the enumerated vertices' rounding (VERTEX_ROUNDING)
    return bool(np.all(points >= low - rounding) and np.all(points <= high + rounding))


def test_terminal_set_is_certified_and_inside_the_region(eight: tuple) -> None:  # type: ignore[type-arg]
    _, tube, controller = eight
    terminal, region = tube.terminal, tube.region
    assert terminal.certified
    assert terminal.certificate < 0.0 and terminal.vertex_certificate < 0.0
    assert _in_box(terminal.vertices, region.error_lower, region.error_upper, 1e-3)
    assert _in_box(terminal.vertices @ controller.lqr.k.T, region.input_lower,
                   region.input_upper, 5e-3)
    assert np.all(terminal.reach > 0.0)  # a full-dimensional set around 0
    assert terminal.contains(np.zeros(3), tol=0.0)


def test_terminal_set_is_invariant_for_sampled_models_and_the_trajectory(eight: tuple
                                                                         ) -> None:  # type: ignore[type-arg]
    """A_K O in O at O's vertices and sampled points, for models drawn in the envelope and
    for the actual A(k) + B(k) K along the whole lap (the theorem's third case)."""
    problem, tube, controller = eight
    model, gain, terminal = problem.model, controller.lqr.k, tube.terminal
    rng = np.random.default_rng(5)
    points = np.vstack([terminal.vertices, initial_errors(tube, 200, rng)])
    (v0, v1), (w0, w1) = tube.tube.envelope.speed, tube.tube.envelope.turn_rate
    a, b = model.discrete_matrices(rng.uniform(v0, v1, 300), rng.uniform(w0, w1, 300))
    samples = controller._samples
    loops = np.concatenate([a + b @ gain, samples.a + samples.b @ gain])
    successors = np.einsum("kij,pj->kpi", loops, points)
    margins = np.einsum("ri,kpi->kpr", terminal.normals, successors) - terminal.offsets
    assert float(margins.max()) <= 0.0, float(margins.max())
    # and a point just outside O along a vertex direction is outside (O is not all of R_e)
    assert not terminal.contains(1.01 * terminal.vertices[0], tol=0.0)


def test_the_interval_enclosure_is_what_o_was_computed_for(eight: tuple) -> None:  # type: ignore[type-arg]
    problem, tube, controller = eight
    a_mid, radius = interval_enclosure(problem.model, tube.tube.envelope).closed_loop(
        controller.lqr.k)
    np.testing.assert_array_equal(a_mid, tube.tube.closed_loop)
    np.testing.assert_array_equal(radius, tube.tube.closed_loop_radius)
    samples = controller._samples
    deviation = np.abs(samples.a + samples.b @ controller.lqr.k - a_mid)
    assert np.all(deviation <= radius)


def test_the_controller_carries_r_and_o_and_no_relaxed_plan(eight: tuple) -> None:  # type: ignore[type-arg]
    _, tube, controller = eight
    qp = controller.qp
    assert controller._planner.relaxed is None
    np.testing.assert_array_equal(qp.state_bounds[0], tube.region.error_lower)
    normals, _, upper = qp.first_state
    np.testing.assert_array_equal(normals, tube.terminal.normals)
    assert np.all(upper < tube.terminal.offsets)  # shrunk by twice the re-check's slack
    assert np.all(tube.terminal.offsets - upper >= 2.0 * qp.feasibility_slack)
    input_lower, input_upper = qp.source.input_boxes()
    assert np.all(input_lower > tube.region.input_lower)
    assert np.all(input_upper < tube.region.input_upper)
    assert np.array_equal(controller._planner.gain, tube.gain)  # the emergency law is K e_bar
    horizon = controller.basis.horizon
    assert qp.lower.size == horizon * (2 + 3) + tube.terminal.size


def test_the_certified_eight_fits_a_megabyte_in_double_and_half_in_float(eight: tuple) -> None:  # type: ignore[type-arg]
    """9,600 samples of the reference (32 bytes each in double), Z's gauge directions and
    O's rows: the export's flash estimate (constants and code) is within 1 MB in double and
    512 kB in float."""
    _, _, controller = eight
    design = controller.design
    assert design.windows == 9600
    assert estimate_size(design, "double").flash_bytes <= 1_000_000
    assert estimate_size(design, "float").flash_bytes <= 512_000


def test_qp_with_o_rows_is_feasible_from_o_along_the_lap(eight: tuple,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:  # type: ignore[type-arg]
    """Recursive feasibility, sampled: from O's vertices and points in O at windows spread
    over the lap; the emergency law keeps e_bar in O unsaturated at every one of them."""
    _, tube, controller = eight
    counts = eight_feasibility(controller, tube, windows=60, sampled=10)
    assert counts.points == 60 * (tube.terminal.vertices.shape[0] + 10)
    assert counts.emergency_outside == 0 and counts.emergency_saturated == 0
    with capsys.disabled():
        print(f"\nQP with O's rows infeasible at {counts.infeasible} of {counts.points} "
              f"(window, e_bar in O) pairs")


def test_certified_runs_on_the_exact_robot_never_leave_the_tube(eight: tuple) -> None:  # type: ignore[type-arg]
    problem, tube, controller = eight
    rng = np.random.default_rng(2)
    starts = eight_starts(problem, 4, 150)
    for mode in ("bang_bang", "greedy"):
        counts = CampaignCounts()
        for e0, start in zip(initial_errors(tube, 4, rng), starts, strict=True):
            run_adversarial(problem, tube, controller, e0, 150, mode, rng, counts,
                            start=int(start), terminal=tube.terminal)
        assert counts.steps == 600
        assert (counts.exits, counts.violations, counts.qp_failures, counts.fallbacks,
                counts.terminal_exits) == (0, 0, 0, 0, 0), (mode, counts)
        assert counts.max_gauge <= 1.0


def test_a_region_that_misses_a_samples_tightened_box_is_refused(eight: tuple) -> None:  # type: ignore[type-arg]
    _, tube, controller = eight
    samples = copy.copy(controller._samples)
    samples.reference = samples.reference.copy()
    # sample 7's feedforward 1 rad/s below w_min: its tightened box lies above R_u's upper
    # side (0.005 rad/s)
    samples.reference[7, 2:] = samples.wheel_bounds[0] - 1.0
    inputs = input_box_rule(tube.tube.feedback_lower_margin, tube.tube.feedback_upper_margin)
    with pytest.raises(ParameterError) as raised:
        _certified_trajectory_rows(tube, samples, inputs, tube.tube, controller.lqr)
    message = str(raised.value)
    assert "\n" not in message and "do not intersect at sample 7" in message


def test_k_o_outside_the_input_box_is_refused(eight: tuple) -> None:  # type: ignore[type-arg]
    """A region whose input box is smaller than K O: the emergency law would saturate."""
    problem, tube, controller = eight
    smaller = dataclasses.replace(tube, region=RemainderRegion.symmetric(
        tube.region.error_upper, (0.001, 0.001)))
    with pytest.raises(SetComputationError) as raised:
        RobustLMPC(problem, controller.basis, tube=smaller, native=False)
    message = str(raised.value)
    assert "\n" not in message and "emergency law would saturate" in message


def test_o_is_refused_in_one_line_when_empty_or_not_determined(eight: tuple) -> None:  # type: ignore[type-arg]
    _, tube, controller = eight
    a_mid, radius = tube.tube.closed_loop, tube.tube.closed_loop_radius
    gain, region = controller.lqr.k, tube.region
    boxes = (region.error_lower, region.error_upper), (region.input_lower, region.input_upper)
    with pytest.raises(SetComputationError) as raised:  # an interval far too wide
        robust_admissible_set(a_mid, radius + 0.5, gain, *boxes)
    assert "\n" not in str(raised.value) and "O is empty" in str(raised.value)
    with pytest.raises(SetComputationError) as raised:
        robust_admissible_set(a_mid, radius, gain, *boxes, max_iterations=1)
    assert "\n" not in str(raised.value) and "not finitely determined" in str(raised.value)
    with pytest.raises(SetComputationError) as raised:
        robust_admissible_set(a_mid, radius, gain, (region.error_lower * 0.0,
                                                    region.error_upper), boxes[1])
    assert "\n" not in str(raised.value) and "inside the region" in str(raised.value)


def test_from_outside_o_the_chain_still_applies_admissible_inputs(eight: tuple) -> None:  # type: ignore[type-arg]
    """Outside O the theorem says nothing; the chain (optimal, shifted, K e_bar saturated)
    still gives finite commands and statuses, and never the relaxed plan."""
    _, tube, controller = eight
    e0 = tube.region.error_upper.copy()
    controller.reset(e0, start=100)
    seen = set()
    for _ in range(5):
        step = controller.step(e0)
        seen.add(step.source)
        assert np.all(np.isfinite(step.wheel_speeds))
        assert step.status in tuple(QPStatus)
    assert all(source.name != "RELAXED" for source in seen)


def test_off_the_certificate_exits_are_counted_and_the_limits_hold(eight: tuple) -> None:  # type: ignore[type-arg]
    """Slip 20 times the certified interval: the tube is left (and counted), the controller
    re-anchors and falls back, and still no error leaves E and no command leaves the wheel
    limits; a failed solve is never counted as an optimal plan."""
    problem, tube, controller = eight
    counts = CampaignCounts()
    run_adversarial(problem, None, controller, np.zeros(3), 300, "bang_bang",
                    np.random.default_rng(5), counts, spread=20.0 * tube.slip_spread,
                    start=1000)
    assert counts.exits > 0 and counts.violations == 0
    assert counts.fallbacks >= counts.qp_failures


def test_from_outside_o_the_emergency_law_brings_the_nominal_into_o(eight: tuple) -> None:  # type: ignore[type-arg]
    """Outside O the theorem says nothing; on the robot at its nominal slip the chain's
    emergency law u_bar = K e_bar (saturated to R_u) drives e_bar into O, and from there the
    QP plans again, with the error in E and every command in the limits throughout."""
    from rlmpc.control.step import PlanSource
    from rlmpc.model.error_model import pose_from_error, tracking_error

    problem, tube, controller = eight
    model, robot, ts = problem.model, problem.model.robot, problem.model.ts
    low, high = problem.wheel_speed_bounds
    e = tube.region.error_upper.copy()
    assert not tube.terminal.contains(e, tol=0.0)
    pose = pose_from_error(model.reference.pose(1000 * ts), e)
    controller.reset(e, start=1000)
    entered = None
    for k in range(1000, 1400):
        if entered is None and tube.terminal.contains(controller.nominal, tol=0.0):
            entered = k
        step = controller.step(e)
        assert np.all((low <= step.wheel_speeds) & (step.wheel_speeds <= high))
        assert np.all(np.abs(e) <= problem.error_limit)
        if entered is not None and k > entered:
            assert step.source is PlanSource.OPTIMAL
        pose = robot.step(pose, step.wheel_speeds, ts, robot.nominal_slip)
        e = tracking_error(pose, model.reference.pose((k + 1) * ts))
    assert entered is not None


def test_the_certified_tube_type_is_checked(eight: tuple) -> None:  # type: ignore[type-arg]
    _, tube, _ = eight
    assert isinstance(tube, NonlinearEnvelopeTube)
    summary = tube.summary()
    assert summary["certified_on"] == "nonlinear"
    terminal = summary["terminal_set"]
    assert terminal["rows"] == tube.terminal.size and terminal["certified"] is True
    assert len(terminal["normals"]) == terminal["rows"]


@pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                    reason="the export's host test needs cc and make")
def test_the_export_carries_o_rows_and_replays_the_python_step(eight: tuple,
                                                               tmp_path: Path) -> None:  # type: ignore[type-arg]
    """`rlmpc export` of the certified eight: the window source carries O's rows, and the
    exported step (built with make) replays the Python step's commands."""
    from rlmpc.export.codegen import export_controller

    _, tube, controller = eight
    e0 = initial_errors(tube, 1, np.random.default_rng(4))[0]
    out = tmp_path / "eight"
    # 9,600 samples take about 6.7 MB of flash in double: past the board's 4 MiB default
    export_controller(controller, out, e0=e0, test_steps=200, max_flash=16_000_000,
                      on_warning=lambda _: None)
    source = (out / "src" / "rlmpc_controller.c").read_text()
    assert f".first_rows = {tube.terminal.size}" in source
    run = subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True,
                         text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    found = re.search(r"worst (\S+) status_differs (\d+) source_differs (\d+)", run.stdout)
    assert found, run.stdout
    assert float(found.group(1)) <= 1e-9 and found.group(2) == "0" and found.group(3) == "0"
