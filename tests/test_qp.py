"""Condensed QP (Eq. 12): algebra against simulation, DAQP against quadprog, statuses."""

import numpy as np
import pytest
import quadprog

from rlmpc import LMPC, LaguerreBasis, PlanSource, QPStatus, TrackingProblem, paper_problem


def _simulate_cost(problem, qp, basis, e0, eta):
    a, b = problem.model.matrices
    u = (basis.input_map @ eta).reshape(basis.horizon, -1)
    e, cost, states = e0, 0.0, []
    for j in range(basis.horizon):
        cost += e @ problem.q @ e + u[j] @ problem.r @ u[j]
        e = a @ e + b @ u[j]
        states.append(e)
    p = LMPC(problem, basis).lqr.p
    return cost + e @ p @ e, np.array(states), u


def _quadprog(qp, e0):
    f, lower, upper = qp.data(e0)
    c = qp.constraints
    # quadprog: min 1/2 x'Gx - a'x  s.t.  C'x >= b
    g_mat = np.vstack([c, -c]).T
    b_vec = np.concatenate([lower, -upper])
    return quadprog.solve_qp(qp.hessian, -f, g_mat, b_vec)[0]


BASES = [LaguerreBasis(0.9, (2, 2), 15), LaguerreBasis(0.5, (3, 2), 10), LaguerreBasis.pulse(2, 15)]
TIGHT = TrackingProblem(wheel_speed_bounds=(-16.0, 16.0))  # feedback upper bound ~1.8 rad/s


@pytest.mark.parametrize("basis", BASES, ids=["laguerre", "laguerre32", "pulse"])
def test_condensed_cost_and_constraints_match_simulation(basis):
    problem = paper_problem()
    qp = LMPC(problem, basis).qp
    rng = np.random.default_rng(2)
    e0 = np.array([-0.1, -0.2, -0.2])
    eta = rng.standard_normal(basis.size)
    total, states, inputs = _simulate_cost(problem, qp, basis, e0, eta)
    free, _, _ = _simulate_cost(problem, qp, basis, e0, np.zeros(basis.size))
    assert total - free == pytest.approx(2 * qp.cost(eta, e0), rel=1e-10)
    rows = qp.constraints @ eta + qp.offset @ e0
    m = problem.model.matrices[1].shape[1]
    np.testing.assert_allclose(rows[: basis.horizon * m], inputs.reshape(-1), atol=1e-12)
    np.testing.assert_allclose(rows[basis.horizon * m:], states.reshape(-1), atol=1e-12)


@pytest.mark.parametrize("basis", BASES, ids=["laguerre", "laguerre32", "pulse"])
@pytest.mark.parametrize("problem", [paper_problem(), TIGHT], ids=["paper", "tight"])
def test_daqp_agrees_with_quadprog(basis, problem):
    qp = LMPC(problem, basis).qp
    rng = np.random.default_rng(7)
    active = compared = 0
    for e0 in [np.array([-0.1, -0.2, -0.2]), np.array([0.4, -0.45, 0.4]), *rng.uniform(-0.3, 0.3, (8, 3))]:
        solution = qp.solve(e0)
        reference = None
        try:
            reference = _quadprog(qp, e0)
        except ValueError:  # quadprog: constraints inconsistent
            assert solution.status is QPStatus.INFEASIBLE
            continue
        assert solution.is_optimal
        np.testing.assert_allclose(solution.eta, reference, atol=1e-8 * max(1, np.abs(reference).max()))
        compared += 1
        _, lower, upper = qp.data(e0)
        row = qp.constraints @ solution.eta
        active += int(np.any(np.isclose(row, upper, atol=1e-9)) or np.any(np.isclose(row, lower, atol=1e-9)))
    assert compared >= 8  # most initial errors are feasible: the comparison is not vacuous
    if problem is TIGHT:
        assert active > 0  # the comparison covered active constraints


def test_pole_zero_reproduces_standard_mpc():
    problem = TIGHT
    laguerre_qp = LMPC(problem, LaguerreBasis(0.0, (15, 15), 15)).qp
    a, b = problem.model.matrices
    steps, (n, m) = 15, b.shape
    p = LMPC(problem).lqr.p
    # standard MPC written independently: variables u_0..u_14, predictions by recursion
    phi = np.zeros((steps * n, n))
    gamma = np.zeros((steps * n, steps * m))
    power = np.eye(n)
    for j in range(steps):
        power = a @ power
        phi[j * n:(j + 1) * n] = power
        for i in range(j + 1):
            gamma[j * n:(j + 1) * n, i * m:(i + 1) * m] = np.linalg.matrix_power(a, j - i) @ b
    weights = np.kron(np.eye(steps), problem.q)
    weights[-n:, -n:] = p
    hessian = gamma.T @ weights @ gamma + np.kron(np.eye(steps), problem.r)
    low, high = problem.feedback_bounds
    for e0 in [np.array([-0.1, -0.2, -0.2]), np.array([0.3, 0.2, -0.3])]:
        f = gamma.T @ weights @ phi @ e0
        c = np.vstack([np.eye(steps * m), gamma])
        lower = np.concatenate([np.tile(low, steps), np.tile(-problem.error_limit, steps) - phi @ e0])
        upper = np.concatenate([np.tile(high, steps), np.tile(problem.error_limit, steps) - phi @ e0])
        u_ref = quadprog.solve_qp(hessian, -f, np.vstack([c, -c]).T, np.concatenate([lower, -upper]))[0]
        solution = laguerre_qp.solve(e0)
        assert solution.is_optimal
        np.testing.assert_allclose(laguerre_qp.basis.input_map @ solution.eta, u_ref, atol=1e-8)


def test_infeasible_then_feasible_status_is_not_stale():
    qp = LMPC(paper_problem()).qp
    bad = qp.solve(np.array([0.9, 0.0, 0.0]))  # e_x cannot return below 0.5 in one step
    assert bad.status is QPStatus.INFEASIBLE and not bad.is_optimal
    assert np.all(np.isnan(bad.eta))
    good = qp.solve(np.array([-0.1, -0.2, -0.2]))
    fresh = LMPC(paper_problem()).qp.solve(np.array([-0.1, -0.2, -0.2]))
    assert good.is_optimal
    np.testing.assert_allclose(good.eta, fresh.eta, atol=1e-10)


def test_iteration_limit_is_not_success_and_falls_back():
    problem = TIGHT
    capped = LMPC(problem, LaguerreBasis.pulse(2, 15), max_iterations=1)
    e0 = np.array([0.4, -0.45, 0.4])
    solution = capped.qp.solve(e0)
    assert solution.status is QPStatus.ITERATION_LIMIT
    assert not solution.is_optimal and np.all(np.isnan(solution.eta))
    capped.reset(e0)
    step = capped.step(e0)
    assert step.status is QPStatus.ITERATION_LIMIT
    assert step.source is PlanSource.EMERGENCY  # no previous plan to shift
    assert np.all(np.isfinite(step.wheel_speeds))
    low, high = problem.feedback_bounds
    assert np.all(step.feedback >= low - 1e-12) and np.all(step.feedback <= high + 1e-12)


def test_shifted_plan_is_used_when_feasible():
    problem = paper_problem()
    controller = LMPC(problem, native=False)  # the Python step: its DAQP model is reachable
    e0 = np.array([-0.1, -0.2, -0.2])
    controller.reset(e0)
    first = controller.step(e0)
    assert first.source is PlanSource.OPTIMAL
    plan = controller.plan.copy()
    # next step: make the solver fail by capping iterations, on the exact predicted state
    a, b = problem.model.matrices
    e1 = a @ e0 + b @ first.feedback
    controller.qp._model.settings = {"iter_limit": 0}
    second = controller.step(e1)
    controller.qp._model.settings = {"iter_limit": 1000}
    assert second.status is not QPStatus.OPTIMAL
    assert second.source is PlanSource.SHIFTED
    expected = (controller.basis.input_map @ plan).reshape(15, 2)[1]
    np.testing.assert_allclose(second.feedback, expected, atol=1e-12)
