"""Robust LMPC closed loop: the tube guarantee on the linear model, as measured facts."""

import numpy as np
import pytest

from rlmpc import (
    LMPC,
    LaguerreBasis,
    LinearPlant,
    NonlinearPlant,
    RobustLMPC,
    draw_disturbances,
    paper_problem,
    simulate,
)

PROBLEM = paper_problem()
ROBUST = RobustLMPC(PROBLEM)
TUBE = (ROBUST.tube.z, ROBUST.tube.z.facets())
PAPER_E0 = np.array([-0.1, -0.2, -0.2])


def _initial_error(seed):
    if seed % 2 == 0:
        return PAPER_E0
    return np.random.default_rng(10_000 + seed).uniform([-0.3, -0.3, -0.3], [0.3, 0.3, 0.3])


@pytest.mark.parametrize("vertices", [False, True], ids=["uniform", "vertex"])
def test_robust_lmpc_keeps_the_tube_and_the_constraints(vertices):
    runs = 100
    for seed in range(runs):
        d = draw_disturbances(PROBLEM.disturbance, 160, seed, vertices=vertices)
        result = simulate(ROBUST, LinearPlant(PROBLEM.model, d), PROBLEM, _initial_error(seed),
                          160, tube=TUBE)
        assert result.tube_exits == 0, f"seed {seed}"
        assert result.violations == 0, f"seed {seed}"
        assert result.qp_failures == 0 and result.fallbacks == 0, f"seed {seed}"
        # the tube law: deviation obeys y+ = A_K y + d exactly
        y = result.error - result.nominal
        np.testing.assert_allclose(y[1:], y[:-1] @ ROBUST.tube.closed_loop.T + d, atol=1e-12)
        # nominal state and input stay in the tightened sets
        assert np.all(result.nominal <= ROBUST.tube.error_upper + 1e-7)
        assert np.all(result.nominal >= ROBUST.tube.error_lower - 1e-7)
        assert np.all(result.nominal_feedback <= ROBUST.tube.feedback_upper[0] + 1e-7)
        assert np.all(result.nominal_feedback >= ROBUST.tube.feedback_lower[0] - 1e-7)


def test_robust_lmpc_under_active_wheel_limits():
    # tighter wheel limits make the input constraints bind early in the run
    from rlmpc import TrackingProblem

    problem = TrackingProblem(wheel_speed_bounds=(-17.0, 17.0))
    controller = RobustLMPC(problem)
    tube = (controller.tube.z, controller.tube.z.facets())
    active = 0
    for seed in range(20):
        d = draw_disturbances(problem.disturbance, 80, seed, vertices=True)
        result = simulate(controller, LinearPlant(problem.model, d), problem,
                          np.array([0.3, -0.3, 0.3]), 80, tube=tube)
        assert result.tube_exits == 0 and result.violations == 0 and result.qp_failures == 0
        upper = controller.tube.feedback_upper[0]
        active += int(np.sum(np.isclose(result.nominal_feedback, upper, atol=1e-6)))
    assert active > 0


def test_tube_mpc_also_keeps_the_tube():
    controller = RobustLMPC(PROBLEM, LaguerreBasis.pulse(2, 15))
    for seed in range(10):
        d = draw_disturbances(PROBLEM.disturbance, 160, seed, vertices=True)
        result = simulate(controller, LinearPlant(PROBLEM.model, d), PROBLEM, PAPER_E0, 160,
                          tube=TUBE)
        assert result.tube_exits == 0 and result.violations == 0 and result.qp_failures == 0


def test_lmpc_without_tube_leaves_its_disturbance_free_tube():
    # the membership check can fail: plain LMPC is not confined to Z around its calm run
    controller = LMPC(PROBLEM)
    calm = simulate(controller, LinearPlant(PROBLEM.model, np.zeros((160, 3))), PROBLEM,
                    PAPER_E0, 160)
    d = draw_disturbances(PROBLEM.disturbance, 160, 0)
    result = simulate(controller, LinearPlant(PROBLEM.model, d), PROBLEM, PAPER_E0, 160,
                      tube=TUBE, nominal=calm.error)
    assert result.tube_exits > 0


def test_nonlinear_robot_with_nominal_slip_and_zero_error_stays_on_the_reference():
    slips = np.tile(PROBLEM.model.robot.nominal_slip, (160, 1))
    result = simulate(ROBUST, NonlinearPlant(PROBLEM.model, slips), PROBLEM, np.zeros(3), 160,
                      tube=TUBE)
    np.testing.assert_allclose(result.error, 0.0, atol=1e-9)
    np.testing.assert_allclose(result.pose[:, :2], result.reference[:, :2], atol=1e-9)
    assert result.tube_exits == 0


def test_same_seed_same_run():
    d = draw_disturbances(PROBLEM.disturbance, 50, 3)
    first = simulate(ROBUST, LinearPlant(PROBLEM.model, d), PROBLEM, PAPER_E0, 50)
    second = simulate(ROBUST, LinearPlant(PROBLEM.model, d), PROBLEM, PAPER_E0, 50)
    np.testing.assert_array_equal(first.error, second.error)
    np.testing.assert_array_equal(first.wheel_speeds, second.wheel_speeds)


def test_robust_lmpc_keeps_the_tube_for_a_slip_derived_d():
    from dataclasses import replace

    from rlmpc import slip_disturbance_set

    d_set = slip_disturbance_set(PROBLEM.model, [0.03, 0.03], PROBLEM.wheel_speed_bounds)
    problem = replace(PROBLEM, disturbance=d_set)
    controller = RobustLMPC(problem)
    tube = (controller.tube.z, controller.tube.z.facets())
    for seed in range(20):
        d = draw_disturbances(d_set, 160, seed, vertices=True)
        result = simulate(controller, LinearPlant(problem.model, d), problem, PAPER_E0, 160,
                          tube=tube)
        assert result.tube_exits == 0 and result.violations == 0 and result.qp_failures == 0
