"""Tracking any reference: the time-varying controllers on figure-eights and random paths,
the circle as the degenerate case, and the end of a reference."""

import dataclasses

import numpy as np
import pytest

from rlmpc import (
    LMPC,
    ControllerStateError,
    LinearPlant,
    NonlinearPlant,
    RobustLMPC,
    draw_disturbances,
    paper_problem,
    simulate,
)
from rlmpc.errors import ParameterError
from rlmpc.model.paths import (
    circle_trajectory,
    figure_eight_trajectory,
    random_smooth_path,
    waypoint_trajectory,
)
from rlmpc.model.plant import PlantSpec, SlipEvent, slip_schedule
from rlmpc.model.profile import SpeedLimits
from rlmpc.model.reference import SpeedEnvelope

PAPER = paper_problem()
PAPER_E0 = np.array([-0.1, -0.2, -0.2])


def _on(reference, problem=PAPER, **changes):
    return dataclasses.replace(problem, model=dataclasses.replace(problem.model,
                                                                  reference=reference), **changes)


EIGHT = _on(figure_eight_trajectory(6.0, 60.0, PAPER.model.ts))
LIMITS = SpeedLimits(PAPER.model.robot, PAPER.wheel_speed_bounds, min_speed=0.2,
                     max_speed=0.6, max_turn_rate=0.4)


def _initial_error(tube, rng):
    """e(0) drawn in the box of E - Z: the nominal QP is feasible from it."""
    return rng.uniform(0.8 * tube.error_lower, 0.8 * tube.error_upper)


def _assert_tube_law(controller, problem, result):
    """y = e - e_bar obeys y(k+1) = A_K(k) y(k) + d(k) exactly, with the sample's A(k)."""
    a, b = problem.model.matrices_along(0, result.wheel_speeds.shape[0])
    y = result.error - result.nominal
    closed = a + b @ controller.tube.gain
    predicted = np.einsum("kij,kj->ki", closed, y[:-1])
    return predicted, y[1:]


@pytest.mark.parametrize("controller_class", [LMPC, RobustLMPC])
def test_the_circle_given_as_samples_gives_the_circles_commands(controller_class):
    circle = _on(circle_trajectory(PAPER.model.reference, PAPER.model.ts, 160))
    assert circle.model.time_varying and not PAPER.model.time_varying
    d = draw_disturbances(PAPER.disturbance, 160, 0)
    ours = simulate(controller_class(circle), LinearPlant(circle.model, d), circle, PAPER_E0, 160)
    paper = simulate(controller_class(PAPER), LinearPlant(PAPER.model, d), PAPER, PAPER_E0, 160)
    np.testing.assert_allclose(ours.wheel_speeds, paper.wheel_speeds, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.error, paper.error, rtol=0, atol=1e-9)


def test_the_circles_envelope_tube_is_the_papers_tube():
    circle = _on(circle_trajectory(PAPER.model.reference, PAPER.model.ts, 160))
    ours, paper = RobustLMPC(circle), RobustLMPC(PAPER)
    assert np.array_equal(ours.tube.z.generators, paper.tube.z.generators)
    assert ours.tube.invariant and ours.tube.iterations == 1


@pytest.mark.parametrize("vertices", [False, True], ids=["uniform", "vertex"])
def test_figure_eight_linear_time_varying_plant_keeps_tube_and_constraints(vertices):
    controller = RobustLMPC(EIGHT)
    tube = controller.tube
    assert tube.invariant and tube.vertex_margin <= 1e-9
    steps = EIGHT.model.reference.steps
    rng = np.random.default_rng(7 + vertices)
    facets = (tube.z, tube.z.facets())
    for seed in range(500):
        e0 = PAPER_E0 if seed == 0 else _initial_error(tube, rng)
        d = draw_disturbances(EIGHT.disturbance, steps, seed, vertices=vertices)
        result = simulate(controller, LinearPlant(EIGHT.model, d), EIGHT, e0, steps, tube=facets)
        assert result.tube_exits == 0 and result.violations == 0, f"seed {seed}"
        assert result.qp_failures == 0 and result.fallbacks == 0, f"seed {seed}"
        assert result.recoveries == 0 and result.saturated_samples == 0, f"seed {seed}"
        if seed < 5:
            predicted, actual = _assert_tube_law(controller, EIGHT, result)
            np.testing.assert_allclose(actual - predicted, d, rtol=0, atol=1e-12)


def test_figure_eight_zoh_model_keeps_tube_and_constraints_at_the_vertices_of_d():
    zoh = _on(EIGHT.model.reference, dataclasses.replace(
        PAPER, model=dataclasses.replace(PAPER.model, discretisation="zoh")))
    controller = RobustLMPC(zoh)
    assert controller.tube.invariant
    steps = zoh.model.reference.steps
    rng = np.random.default_rng(11)
    for seed in range(100):
        d = draw_disturbances(zoh.disturbance, steps, seed, vertices=True)
        result = simulate(controller, LinearPlant(zoh.model, d), zoh,
                          _initial_error(controller.tube, rng), steps,
                          tube=(controller.tube.z, controller.tube.z.facets()))
        assert result.tube_exits == 0 and result.violations == 0, seed
        assert result.qp_failures == 0 and result.fallbacks == 0, seed


def test_random_waypoint_paths_keep_tube_and_constraints():
    runs = 0
    for path_seed in range(40):
        reference = waypoint_trajectory(random_smooth_path(path_seed), PAPER.model.ts, LIMITS)
        problem = _on(reference)
        controller = RobustLMPC(problem)
        tube = controller.tube
        assert tube.invariant, path_seed
        facets = (tube.z, tube.z.facets())
        rng = np.random.default_rng(path_seed)
        for run in range(25):
            seed = 1000 * path_seed + run
            d = draw_disturbances(problem.disturbance, reference.steps, seed,
                                  vertices=run % 2 == 1)
            result = simulate(controller, LinearPlant(problem.model, d), problem,
                              _initial_error(tube, rng), reference.steps, tube=facets)
            assert result.tube_exits == 0 and result.violations == 0, (path_seed, run)
            assert result.qp_failures == 0 and result.fallbacks == 0, (path_seed, run)
            runs += 1
    assert runs == 1000


def test_acceleration_limits_hold_along_the_figure_eight():
    limited = dataclasses.replace(EIGHT, wheel_acceleration_limit=30.0)
    controller = RobustLMPC(limited)
    steps = limited.model.reference.steps
    for seed in range(20):
        d = draw_disturbances(limited.disturbance, steps, seed, vertices=True)
        result = simulate(controller, LinearPlant(limited.model, d), limited, PAPER_E0, steps,
                          tube=(controller.tube.z, controller.tube.z.facets()))
        assert result.tube_exits == 0 and result.violations == 0 and result.fallbacks == 0
        previous = np.vstack([limited.model.feedforward_along(0, 1), result.wheel_speeds[:-1]])
        jumps = np.abs(result.wheel_speeds - previous)
        assert np.max(jumps) <= 30.0 * limited.model.ts + 1e-9


def test_off_the_model_a_slip_jump_on_the_figure_eight_fails_gracefully():
    spec = PlantSpec(slip=(0.15, 0.15), slip_events=(SlipEvent(10.0, 20.0, (0.5, 0.5)),))
    steps = EIGHT.model.reference.steps
    slips = slip_schedule(EIGHT.model.robot.nominal_slip, spec, [0.01, 0.01], EIGHT.model.ts,
                          steps, 3)
    low, high = EIGHT.wheel_speed_bounds
    for controller in (LMPC(EIGHT), RobustLMPC(EIGHT)):
        result = simulate(controller, NonlinearPlant(EIGHT.model, slips), EIGHT, PAPER_E0, steps)
        assert np.isfinite(result.wheel_speeds).all()
        assert result.wheel_speeds.min() >= low and result.wheel_speeds.max() <= high
        assert np.abs(result.error[-1]).max() < 0.05  # tracked again after the patch
    assert result.recoveries > 0  # the robust one left its tube in the patch, and came back


def test_a_run_ends_where_its_reference_ends():
    reference = waypoint_trajectory([[0.0, 0.0], [2.0, 0.0]], PAPER.model.ts, LIMITS)
    problem = _on(reference)
    for controller in (LMPC(problem), RobustLMPC(problem)):
        controller.reset(np.zeros(3))
        for _ in range(reference.steps):
            controller.step(np.zeros(3))
        with pytest.raises(ControllerStateError, match="ends after"):
            controller.step(np.zeros(3))
        controller.reset(np.zeros(3), start=reference.steps - 1)
        controller.step(np.zeros(3))


def test_a_reference_outside_its_declared_envelope_is_refused():
    narrow = dataclasses.replace(EIGHT, envelope=SpeedEnvelope((0.3, 0.4), (-0.1, 0.1)))
    with pytest.raises(ParameterError, match="leaves the envelope"):
        RobustLMPC(narrow)


def test_a_wider_declared_envelope_gives_a_larger_certified_tube():
    wide = dataclasses.replace(EIGHT, envelope=SpeedEnvelope((0.2, 0.6), (-0.4, 0.4)))
    own, widened = RobustLMPC(EIGHT).tube, RobustLMPC(wide).tube
    assert widened.invariant
    assert np.all(widened.z.halfwidths() >= own.z.halfwidths() - 1e-12)
    assert np.any(widened.z.halfwidths() > own.z.halfwidths() * 1.05)


def test_slip_estimation_on_the_figure_eight_redesigns_at_the_current_sample():
    from rlmpc.control.adaptive import SlipAdaptiveController

    steps = EIGHT.model.reference.steps
    no_slip = np.zeros((steps, 2))  # the robot does not slip; the model says 0.15
    adaptive = SlipAdaptiveController(EIGHT, RobustLMPC)
    result = simulate(adaptive, NonlinearPlant(EIGHT.model, no_slip), EIGHT, PAPER_E0, steps)
    assert adaptive.redesigns > 0 and adaptive.design_failures == 0
    assert adaptive.inner.sample == steps  # every design stepped along the same samples
    np.testing.assert_allclose(adaptive.slip_estimate, [0.0, 0.0], atol=1e-6)
    fixed = simulate(RobustLMPC(EIGHT), NonlinearPlant(EIGHT.model, no_slip), EIGHT, PAPER_E0,
                     steps)
    # the estimate removes the offset a wrong slip leaves (the circle's no_slip case)
    assert np.abs(result.error[-1]).max() < 0.2 * np.abs(fixed.error[-1]).max()
