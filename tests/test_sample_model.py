"""Per-sample data is the reference: A(k), B(k) and the input boxes computed at the step.

The closed-form error model of a sample equals the error model's own discretisation (scipy's
matrix exponential for ZOH) on both branches of its turn integrals; the input box rule gives
the wheel box back; the C step computing them from the reference equals the Python step to
1e-12 on a path whose turn rates reach the direct branch; and the designed controller grows
by exactly the reference's four numbers a sample (32 bytes in double, 16 in float).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rlmpc import LMPC, RobustLMPC, paper_problem
from rlmpc.control.design import ErrorModelDesign
from rlmpc.control.native import NATIVE_STEP
from rlmpc.control.sample_model import (
    REFERENCE_WIDTH,
    SERIES_LIMIT,
    input_box,
    sample_model,
    turn_integrals,
)
from rlmpc.control.samples import input_box_rule
from rlmpc.export.checks import estimate_size
from rlmpc.model.paths import figure_eight_trajectory
from rlmpc.model.reference import SpeedEnvelope
from rlmpc.model.trajectory import Trajectory

needs_native = pytest.mark.skipif(not NATIVE_STEP, reason="the C step was not built")

# speeds and turn rates on both sides of the series limit (omega Ts = +-0.5 at Ts = 0.2)
SPEEDS = np.array([0.05, 0.3, 0.6, 1.0, 2.0] * 8)
TURN_RATES = np.array([0.0, 1e-12, -1e-7, 1e-4, -0.01, 0.3, -0.9, 2.4999999, 2.5, -2.5,
                       2.5000001, -3.0, 4.0, -6.0, 10.0, 0.7, -1.3, 1.9, -2.2, 0.05] * 2)


def _model(discretisation: str) -> tuple:  # type: ignore[type-arg]
    model = paper_problem(discretisation).model  # type: ignore[arg-type]
    design = ErrorModelDesign(zoh=int(discretisation == "zoh"), ts=model.ts,
                              input_matrix=model.continuous_input)
    return model, design


def test_the_zoh_closed_form_is_the_matrix_exponential_on_both_branches() -> None:
    model, design = _model("zoh")
    assert np.any(np.abs(TURN_RATES * model.ts) < SERIES_LIMIT)
    assert np.any(np.abs(TURN_RATES * model.ts) >= SERIES_LIMIT)
    a_exp, b_exp = model.discrete_matrices(SPEEDS, TURN_RATES)  # scipy.linalg.expm
    a, b = sample_model(design, SPEEDS, TURN_RATES)
    np.testing.assert_allclose(a, a_exp, rtol=0, atol=1e-14)
    np.testing.assert_allclose(b, b_exp, rtol=0, atol=1e-15)


def test_the_euler_model_is_eq_6_to_the_last_bit() -> None:
    model, design = _model("euler")
    a_ref, b_ref = model.discrete_matrices(SPEEDS, TURN_RATES)
    a, b = sample_model(design, SPEEDS, TURN_RATES)
    np.testing.assert_array_equal(a, a_ref)
    np.testing.assert_array_equal(b, b_ref)


def test_the_turn_integrals_are_continuous_at_the_series_limit() -> None:
    below = np.nextafter(SERIES_LIMIT, 0.0)
    for x in (below, -below):
        series = np.array(turn_integrals(np.array([x])))[:, 0]
        direct = np.array([np.sin(x) / x, (1 - np.cos(x)) / x, (x - np.sin(x)) / x ** 2,
                           (1 - np.cos(x)) / x ** 2])
        np.testing.assert_allclose(series, direct, rtol=1e-14)


def test_the_untightened_box_plus_the_feedforward_is_the_wheel_box() -> None:
    rng = np.random.default_rng(0)
    feedforward = rng.uniform(-15.0, 15.0, (50, 2))
    lower, upper = input_box(input_box_rule(), -20.0, 20.0, feedforward)
    np.testing.assert_allclose(lower + feedforward, -20.0, atol=1e-14)
    np.testing.assert_allclose(upper + feedforward, 20.0, atol=1e-14)
    margins = np.array([0.3, 0.5]), np.array([0.2, 0.4])
    clamp = np.array([-1.0, -2.0]), np.array([1.0, 2.0])
    rule = input_box_rule(*margins, clamp, shrink=1e-8)
    lower, upper = input_box(rule, -20.0, 20.0, feedforward)
    assert np.all(lower >= clamp[0] + 1e-8) and np.all(upper <= clamp[1] - 1e-8)
    assert np.all(lower >= -20.0 - feedforward + margins[0])
    assert np.all(upper <= 20.0 - feedforward - margins[1])


@needs_native
def test_the_c_step_equals_the_python_step_where_the_turn_integrals_are_direct() -> None:
    """A ZOH path whose turn rates cross omega Ts = 0.5 both ways: the C step computes A(k),
    B(k) and the boxes from the reference as the Python step does (1e-12 on a closed loop)."""
    problem = paper_problem("zoh")
    steps = 80
    k = np.arange(steps + 40)
    turn_rates = 3.2 * np.sin(k * 0.31)  # |omega Ts| up to 0.64
    path = Trajectory(problem.model.ts, np.zeros(3), np.full(k.size, 0.4), turn_rates)
    problem = dataclasses.replace(problem, model=dataclasses.replace(problem.model,
                                                                     reference=path))
    reference = np.column_stack([path.speeds, turn_rates])
    assert np.any(np.abs(reference[:, 1] * problem.model.ts) >= SERIES_LIMIT)
    python, native = LMPC(problem, native=False), LMPC(problem, native=True)
    a, b = problem.model.matrices_along(0, steps)
    e = np.array([0.05, -0.08, 0.1])
    python.reset(e)
    native.reset(e)
    rng = np.random.default_rng(1)
    for j in range(steps):
        mine, theirs = python.step(e), native.step(e)
        np.testing.assert_allclose(theirs.wheel_speeds, mine.wheel_speeds, rtol=0, atol=1e-12)
        assert (theirs.status, theirs.source) == (mine.status, mine.source)
        e = a[j] @ e + b[j] @ mine.feedback + rng.uniform(-0.01, 0.01, 3)


def _design_entries(controller: LMPC | RobustLMPC) -> tuple[int, int, int]:
    design = controller.design
    return (design.samples, estimate_size(design, "double").constant_bytes,
            estimate_size(design, "float").constant_bytes)


@pytest.mark.parametrize("build", [LMPC, RobustLMPC], ids=["lmpc", "robust_lmpc"])
def test_the_design_grows_by_the_reference_alone(build) -> None:  # type: ignore[no-untyped-def]
    """Two laps of the same figure-eight against one, the envelope fixed: every constant but
    the reference is the same, so the flash grows by 4 numbers a sample (32 B double, 16 B
    float)."""
    paper = paper_problem()
    envelope = SpeedEnvelope((0.3, 0.7), (-0.5, 0.5))
    sizes = []
    for laps in (1, 2):
        path = figure_eight_trajectory(6.0, 40.0, paper.model.ts, laps=laps)
        problem = dataclasses.replace(paper, envelope=envelope, model=dataclasses.replace(
            paper.model, reference=path))
        sizes.append(_design_entries(build(problem, native=False)))
    (samples_1, double_1, float_1), (samples_2, double_2, float_2) = sizes
    added = samples_2 - samples_1
    assert added > 0
    assert double_2 - double_1 == 8 * REFERENCE_WIDTH * added  # 32 bytes a sample
    assert float_2 - float_1 == 4 * REFERENCE_WIDTH * added  # 16 bytes a sample

