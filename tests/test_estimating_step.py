"""The estimating controller's one-call step (``_native/estimating_step.c``) against the
reference composition: the Python recursion's observe, the hysteresis test and the C step
called one after the other (``SlipEstimator(native=False)``).

Both run the same closed loop off the model (slip that jumps twice, so the estimate leaves
the design's band and the controller re-designs); the C recursion rounds as the Python one
does, so every command, status, estimate and re-design count is equal to the last bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from rlmpc import MeasurementError, NonlinearPlant, RobustLMPC, paper_problem
from rlmpc.control.adaptive import SlipAdaptiveController
from rlmpc.control.step import ControlStep
from rlmpc.model.estimation import NATIVE_RECURSION, SlipEstimator

PROBLEM = paper_problem()
ROBOT, TS = PROBLEM.model.robot, PROBLEM.model.ts
E0 = np.array([-0.10, -0.20, -0.20])
STEPS = 300

pytestmark = pytest.mark.skipif(
    not (NATIVE_RECURSION and RobustLMPC(PROBLEM).native),
    reason="the C recursion or the C step was not built")


def _slips() -> np.ndarray:
    slips = np.full((STEPS, 2), 0.15)
    slips[60:], slips[180:] = [0.02, 0.08], [0.3, 0.22]  # two jumps: re-designs
    return slips


def _pair() -> tuple[SlipAdaptiveController, SlipAdaptiveController]:
    """(one call per step, the reference composition), the same designs cached in each."""
    fast = SlipAdaptiveController(PROBLEM, RobustLMPC, redesign_step=0.02)
    reference = SlipAdaptiveController(PROBLEM, RobustLMPC,
                                       SlipEstimator(ROBOT, TS, native=False),
                                       redesign_step=0.02)
    return fast, reference


def _refuse_observe(*args: object) -> tuple[float, float]:
    raise AssertionError("the one-call step observed in Python")


def _same(a: ControlStep, b: ControlStep) -> None:
    for field in ("wheel_speeds", "feedback", "nominal_feedback"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert (a.status, a.source, a.iterations, a.saturated, a.recovered) == (
        b.status, b.source, b.iterations, b.saturated, b.recovered)


def test_the_one_call_step_runs_the_reference_loop_to_the_last_bit() -> None:
    fast, reference = _pair()
    assert fast.estimator.recursion is not None and reference.estimator.recursion is None
    fast.estimator.observe = _refuse_observe  # type: ignore[method-assign]
    plant = NonlinearPlant(PROBLEM.model, _slips())
    e = plant.reset(E0)
    fast.reset(e)
    reference.reset(e)
    switched = 0
    for k in range(STEPS):
        before = fast.redesigns
        a, b = fast.step(e), reference.step(e)
        _same(a, b)
        switched += fast.redesigns > before
        assert fast.slip_estimate.tolist() == reference.slip_estimate.tolist(), k
        assert fast.estimator.bounded == reference.estimator.bounded, k
        assert (fast.redesigns, fast.design_failures, fast.design_slip) == (
            reference.redesigns, reference.design_failures, reference.design_slip), k
        assert np.array_equal(fast.nominal, reference.nominal), k
        assert fast.sample == reference.sample == fast.inner.sample == k + 1
        assert np.array_equal(fast.previous_wheel_speeds, a.wheel_speeds)
        e = plant.step(k, a.wheel_speeds)
    assert switched >= 3  # the band was left, and the re-design then stepped, several times
    # the estimate followed the last slip (the loop is the estimating one, not a frozen one)
    np.testing.assert_allclose(fast.slip_estimate, [0.3, 0.22], atol=0.02)


def test_measurements_the_c_step_does_not_read_fall_back_to_the_python_observe() -> None:
    """A list, a strided or an int array goes through the Python composition, which then
    reads the command applied last from the C step: the run stays the reference's."""
    fast, reference = _pair()
    plant = NonlinearPlant(PROBLEM.model, _slips()[:120])
    e = plant.reset(E0)
    fast.reset(e)
    reference.reset(e)
    for k in range(120):
        measured: object = e
        if k % 3 == 1:
            measured = e.tolist()
        elif k % 3 == 2:
            measured = np.repeat(e, 2)[::2]
        a, b = fast.step(measured), reference.step(e)  # type: ignore[arg-type]
        _same(a, b)
        assert fast.slip_estimate.tolist() == reference.slip_estimate.tolist(), k
        e = plant.step(k, a.wheel_speeds)
    assert fast.redesigns == reference.redesigns > 0


def test_a_bad_measurement_changes_nothing_on_the_one_call_path() -> None:
    fast, reference = _pair()
    for controller in (fast, reference):
        controller.reset(E0)
        controller.step(E0)
    state = fast.estimator.recursion.state()  # type: ignore[union-attr]
    for measured in (np.array([np.nan, 0.0, 0.0]), np.array([0.0, 0.0, -np.inf]),
                     np.array([0.0, np.nan, np.inf])):
        with pytest.raises(MeasurementError):
            fast.step(measured)
    assert fast.estimator.recursion.state() == state  # type: ignore[union-attr]
    assert fast.sample == 1
    e = E0 * 0.5
    _same(fast.step(e), reference.step(e))
    assert fast.slip_estimate.tolist() == reference.slip_estimate.tolist()


def test_step_estimating_observes_then_steps_or_returns_the_estimate_unstepped() -> None:
    """The controller's entry point by itself: the estimate is the Python recursion's; in
    the band the step is a twin controller's; out of it nothing is stepped."""
    controller, twin = RobustLMPC(PROBLEM), RobustLMPC(PROBLEM)
    estimator = SlipEstimator(ROBOT, TS)
    python = SlipEstimator(ROBOT, TS, native=False)
    e0 = np.array([0.01, -0.02, 0.03])
    for c in (controller, twin):
        c.reset(e0)
    reference = [0.5, 0.2, 0.1]
    design = (0.15, 0.15)
    band = 0.0075  # the hysteresis band of a redesign step of 0.01
    first = controller.step_estimating(estimator.recursion, e0, reference, design, band, True)
    assert type(first) is ControlStep  # the first observation after a reset estimates nothing
    python.observe(*e0.tolist(), *reference, 0.0, 0.0)
    _same(first, twin.step(e0))
    e1 = np.array([0.05, 0.04, -0.02])  # a pose that implies a slip far from the design
    wheels = twin.previous_wheel_speeds.tolist()
    expected = python.observe(*e1.tolist(), 0.52, 0.21, 0.1, *wheels)
    assert abs(expected[0] - 0.15) > 0.0075 or abs(expected[1] - 0.15) > 0.0075
    sample = controller.sample
    got = controller.step_estimating(estimator.recursion, e1, [0.52, 0.21, 0.1], design,
                                     0.0075, True)
    assert got == expected and controller.sample == sample  # observed, not stepped
    # unarmed (the first step of a run), the same observation is stepped on
    unarmed, unarmed_estimator = RobustLMPC(PROBLEM), SlipEstimator(ROBOT, TS)
    unarmed.reset(e0)
    unarmed.step_estimating(unarmed_estimator.recursion, e0, reference, design, 0.0075, False)
    stepped = unarmed.step_estimating(unarmed_estimator.recursion, e1, [0.52, 0.21, 0.1],
                                      design, 0.0075, False)
    assert type(stepped) is ControlStep and unarmed_estimator.slip_pair == expected
    _same(stepped, twin.step(e1))
    state = estimator.recursion.state()  # type: ignore[union-attr]
    for bad in ((3, e1, reference, design, 0.0075, True),  # not a recursion
                (estimator.recursion, e1, [0.5, 0.2], design, 0.0075, True),
                (estimator.recursion, e1, reference, (0.1, "x"), 0.0075, True),
                (estimator.recursion, e1, reference, design, "0.0075", True),
                (estimator.recursion, e1, reference, design, 0.0075, 1)):
        with pytest.raises(TypeError):
            controller.step_estimating(*bad)  # type: ignore[arg-type]
    assert estimator.recursion.state() == state  # type: ignore[union-attr]
    assert controller.step_estimating(estimator.recursion, [0.0, 0.0, 0.0], reference,
                                      design, 0.0075, True) is None
    assert estimator.recursion.state() == state  # type: ignore[union-attr]
    python_only = RobustLMPC(PROBLEM, native=False)
    python_only.reset(e0)
    assert python_only.step_estimating(estimator.recursion, e1, reference, design, 0.0075,
                                       True) is None
    assert estimator.recursion.state() == state  # type: ignore[union-attr]
