"""Zonotopes, the epsilon-mRPI approximation and the tube: invariance as a fact."""

import dataclasses

import numpy as np
import pytest

from rlmpc import (
    LinearQuadraticRegulator,
    RobustLMPC,
    SetComputationError,
    TrackingProblem,
    Zonotope,
    certify_invariance,
    check_invariance,
    minimal_rpi_approximation,
    paper_problem,
    slip_disturbance_set,
)
from rlmpc.sets.mrpi import rakovic_alpha, rakovic_m

RAKOVIC_A_K = np.array([[1.0, 1.0], [0.0, 1.0]]) - np.array([[1.0], [1.0]]) @ np.array([[1.17, 1.03]])
UNIT_BOX = Zonotope.box([-1.0, -1.0], [1.0, 1.0])


def test_rakovic_2005_example_eq_15():
    result = minimal_rpi_approximation(RAKOVIC_A_K, UNIT_BOX, epsilon=5e-5)
    assert result.s == 10
    assert result.alpha == pytest.approx(1.9e-5, rel=0.05)
    assert result.epsilon_bound <= 5e-5
    assert check_invariance(RAKOVIC_A_K, result.set, UNIT_BOX).invariant
    # one term fewer would not meet the accuracy
    assert rakovic_alpha(RAKOVIC_A_K, UNIT_BOX, 9) > 5e-5 / (5e-5 + rakovic_m(RAKOVIC_A_K, UNIT_BOX, 9))


def test_alpha_is_the_smallest_scaling():
    # A^s W subseteq alpha W, and not for a smaller alpha
    for s in (1, 3, 6):
        alpha = rakovic_alpha(RAKOVIC_A_K, UNIT_BOX, s)
        image = UNIT_BOX.linear_map(np.linalg.matrix_power(RAKOVIC_A_K, s))
        f, g = UNIT_BOX.facets()
        assert np.all(image.support(f) <= alpha * g + 1e-15)
        assert np.any(image.support(f) > 0.999 * alpha * g)


def test_support_function_against_vertex_enumeration():
    rng = np.random.default_rng(0)
    z = Zonotope(rng.standard_normal(3), rng.standard_normal((3, 5)))
    corners = np.array(np.meshgrid(*[[-1, 1]] * 5)).reshape(5, -1).T
    points = z.center + corners @ z.generators.T
    directions = rng.standard_normal((50, 3))
    np.testing.assert_allclose(z.support(directions), np.max(directions @ points.T, axis=1))


@pytest.mark.parametrize("dim,generators", [(2, 4), (3, 3), (3, 7), (4, 6)])
def test_facets_describe_the_zonotope(dim, generators):
    rng = np.random.default_rng(dim * 10 + generators)
    z = Zonotope(rng.standard_normal(dim), rng.standard_normal((dim, generators)))
    f, g = z.facets()
    corners = np.array(np.meshgrid(*[[-1, 1]] * generators)).reshape(generators, -1).T
    vertices = z.center + corners @ z.generators.T
    assert np.all(vertices @ f.T <= g + 1e-9)  # every generator point is inside
    # every facet is touched by some vertex (no slack facets)
    assert np.all(np.isclose(np.max(vertices @ f.T, axis=0), g, atol=1e-9))
    # a point beyond the support in any direction is rejected by the facet form
    for direction in rng.standard_normal((20, dim)):
        direction /= np.linalg.norm(direction)
        beyond = z.center + direction * (z.support(direction) - direction @ z.center + 1e-6)
        assert not z.contains(beyond[None, :], (f, g))[0]


def test_vertices_2d_match_support():
    rng = np.random.default_rng(5)
    z = Zonotope(rng.standard_normal(2), rng.standard_normal((2, 6)))
    vertices = z.vertices_2d()
    directions = rng.standard_normal((100, 2))
    np.testing.assert_allclose(np.max(directions @ vertices.T, axis=1), z.support(directions),
                               atol=1e-12)


def test_paper_tube_is_invariant_for_the_flat_paper_d():
    problem = paper_problem()
    assert problem.disturbance.affine_rank() == 2  # the paper's D is flat: d_2 = 0
    controller = RobustLMPC(problem)
    tube = controller.tube
    assert tube.rpi.inflation > 0.0
    check = check_invariance(tube.closed_loop, tube.z, problem.disturbance)
    assert check.invariant and check.max_violation < 0
    # invariant for the inflated full-dimensional D' too (which contains D)
    assert check_invariance(tube.closed_loop, tube.z, tube.rpi.disturbance_set).invariant
    # Z contains every truncated sum point of the minimal RPI set (sampled sequences)
    rng = np.random.default_rng(0)
    d = problem.disturbance.sample(rng, 4000, vertices=True).reshape(40, 100, 3)
    y = np.zeros((100, 3))
    facets = tube.z.facets()
    for k in range(40):
        y = y @ tube.closed_loop.T + d[k]
        assert np.all(tube.z.contains(y, facets))


def _slip_problem() -> TrackingProblem:
    problem = paper_problem("zoh")
    d = slip_disturbance_set(problem.model, [0.005, 0.005], problem.wheel_speed_bounds)
    return TrackingProblem(model=problem.model, disturbance=d)


FULL_DIMENSIONAL_D = Zonotope.box([-0.01, -0.004, -0.01], [0.01, 0.004, 0.01])


def test_tube_is_invariant_for_a_full_dimensional_d():
    problem = TrackingProblem(disturbance=FULL_DIMENSIONAL_D)
    tube = RobustLMPC(problem, verification="facets").tube
    assert tube.rpi.inflation == 0.0
    assert tube.check.invariant and tube.check.method == "facets"


def test_tube_is_invariant_for_a_slip_derived_d():
    tube = RobustLMPC(_slip_problem(), verification="facets").tube
    assert tube.check.invariant


@pytest.mark.parametrize("make_problem", [paper_problem, _slip_problem,
                                          lambda: TrackingProblem(disturbance=FULL_DIMENSIONAL_D)])
def test_certificate_and_facet_check_agree(make_problem):
    problem = make_problem()
    tube = RobustLMPC(problem).tube  # default: the certificate
    assert tube.check.method == "certificate" and tube.check.invariant
    assert tube.check.facets <= 6  # the facets of D', not of Z
    exhaustive = check_invariance(tube.closed_loop, tube.z, problem.disturbance)
    assert exhaustive.invariant and exhaustive.facets > 1000


def test_certificate_fails_when_alpha_is_too_small_or_d_is_larger():
    tube = RobustLMPC(paper_problem()).tube
    a_k, rpi = tube.closed_loop, tube.rpi
    too_small = dataclasses.replace(rpi, alpha=0.5 * rpi.alpha)
    assert not certify_invariance(a_k, too_small, paper_problem().disturbance).invariant
    larger_d = paper_problem().disturbance.scaled(1.01)
    check = certify_invariance(a_k, rpi, larger_d)
    assert not check.invariant and check.max_violation > 0


def test_truncated_sum_scaled_by_a_guess_can_fail_the_check():
    # the check is able to fail: F_s alone (alpha = 0) is not invariant for this system
    a_k = RAKOVIC_A_K
    terms = [np.linalg.matrix_power(a_k, i) for i in range(3)]
    f_s = Zonotope(np.zeros(2), np.hstack([t @ UNIT_BOX.generators for t in terms]))
    assert not check_invariance(a_k, f_s, UNIT_BOX).invariant


@pytest.mark.parametrize("epsilon", [1e-2, 1e-4, 1e-6])
def test_epsilon_bound_and_outer_approximation(epsilon):
    problem = paper_problem()
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    result = minimal_rpi_approximation(lqr.closed_loop, problem.disturbance, epsilon)
    assert result.epsilon_bound <= epsilon
    # Z contains the long truncated sum (an inner approximation of F_inf) in every direction
    long = minimal_rpi_approximation(lqr.closed_loop, problem.disturbance, 1e-9)
    directions = np.random.default_rng(1).standard_normal((300, 3))
    assert np.all(long.set.support(directions) * (1 - long.alpha)
                  <= result.set.support(directions) + 1e-12)


def test_unstable_closed_loop_is_rejected():
    with pytest.raises(SetComputationError, match="spectral radius"):
        minimal_rpi_approximation(np.diag([1.01, 0.5]), UNIT_BOX)


def test_tube_gauge_is_one_on_the_boundary_and_scales():
    rng = np.random.default_rng(4)
    z = Zonotope(np.array([0.1, -0.2, 0.05]), rng.standard_normal((3, 6)))
    facets = z.facets()
    signs = rng.choice([-1.0, 1.0], size=(50, 6))
    boundary = z.center + signs @ z.generators.T  # generator-cube vertices: in Z, often on it
    gauges = z.gauge(boundary, facets)
    assert np.all(gauges <= 1.0 + 1e-12)
    # the support point in each facet direction is exactly on the boundary
    f, _ = facets
    support_points = z.center + np.sign(f @ z.generators) @ z.generators.T
    np.testing.assert_allclose(z.gauge(support_points, facets), 1.0, atol=1e-12)
    # scaling about the centre scales the gauge
    scaled = z.center + 2.5 * (support_points - z.center)
    np.testing.assert_allclose(z.gauge(scaled, facets), 2.5, atol=1e-12)
    np.testing.assert_allclose(z.gauge(z.center[None, :], facets), 0.0, atol=1e-15)


def test_gauge_on_half_the_facets_equals_the_full_facet_form():
    z = RobustLMPC(paper_problem()).tube.z
    f, g = z.facets()
    points = z.center + np.random.default_rng(4).normal(scale=0.03, size=(400, 3))
    full = z.gauge(points, (f.copy(), g.copy()))  # a copy: the general path, every facet
    np.testing.assert_allclose(z.gauge(points), full, rtol=1e-12, atol=1e-15)
    assert z.gauge(z.center) == 0.0
