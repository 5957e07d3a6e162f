"""DARE solution and ancillary gain: residual, agreement with SciPy, closed-loop stability."""

import numpy as np
import pytest
import scipy.linalg

from rlmpc import LinearQuadraticRegulator, NotStabilisableError, paper_problem


@pytest.mark.parametrize("discretisation", ["euler", "zoh"])
def test_paper_dare_residual_and_gain(discretisation):
    problem = paper_problem(discretisation)
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    assert lqr.riccati_residual() < 1e-8 * np.abs(lqr.p).max()
    p = scipy.linalg.solve_discrete_are(a, b, problem.q, problem.r)
    np.testing.assert_allclose(lqr.p, p, rtol=1e-9)
    k = -np.linalg.solve(problem.r + b.T @ p @ b, b.T @ p @ a)
    np.testing.assert_allclose(lqr.k, k, rtol=1e-9)
    assert lqr.spectral_radius < 1.0
    assert np.all(np.linalg.eigvalsh(lqr.p) > 0)


def test_gain_is_optimal_for_the_unconstrained_problem():
    # K minimises e'Qe + u'Ru + (Ae+Bu)'P(Ae+Bu) over u: gradient zero at u = K e
    problem = paper_problem()
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    e = np.array([0.1, -0.05, 0.2])
    u = lqr.k @ e
    gradient = 2 * problem.r @ u + 2 * b.T @ lqr.p @ (a @ e + b @ u)
    assert np.linalg.norm(gradient) < 1e-8 * np.linalg.norm(2 * b.T @ lqr.p @ a @ e)


@pytest.mark.parametrize("seed", range(5))
def test_random_systems(seed):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((3, 3))
    b = rng.standard_normal((3, 2))
    lqr = LinearQuadraticRegulator(a, b, np.eye(3), np.eye(2))
    assert lqr.riccati_residual() < 1e-8 * max(1.0, np.abs(lqr.p).max())
    assert lqr.spectral_radius < 1.0


def test_uncontrollable_stable_mode_is_accepted_unstable_is_not():
    b = np.array([[0.0], [1.0]])
    LinearQuadraticRegulator(np.diag([0.5, 1.2]), b, np.eye(2), np.eye(1))
    with pytest.raises(NotStabilisableError, match="1.2"):
        LinearQuadraticRegulator(np.diag([1.2, 0.5]), b, np.eye(2), np.eye(1))
