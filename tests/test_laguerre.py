"""Laguerre basis (Eqs. 9-11): orthonormality, shift identity, pulse basis."""

import numpy as np
import pytest
import scipy.linalg

from rlmpc import LaguerreBasis, laguerre_network


@pytest.mark.parametrize("pole", [0.0, 0.3, 0.9, 0.97])
@pytest.mark.parametrize("order", [1, 2, 5])
def test_functions_are_orthonormal_over_infinite_horizon(pole, order):
    a_l, gamma0 = laguerre_network(pole, order)
    # sum_k Gamma(k) Gamma(k)^T = X solves X = A_l X A_l^T + Gamma0 Gamma0^T.
    gram = scipy.linalg.solve_discrete_lyapunov(a_l, np.outer(gamma0, gamma0))
    np.testing.assert_allclose(gram, np.eye(order), atol=1e-10)
    # and by direct summation of the impulse responses
    steps = int(np.ceil(np.log(1e-18) / np.log(max(pole, 1e-3)))) + 50
    rows = LaguerreBasis(pole, (order,), steps).functions(steps)[0]
    np.testing.assert_allclose(rows.T @ rows, np.eye(order), atol=1e-9)


def test_network_matches_eq_10_entries():
    a, beta = 0.9, 1 - 0.9**2
    a_l, gamma0 = laguerre_network(a, 4)
    expected = np.array([
        [a, 0, 0, 0],
        [beta, a, 0, 0],
        [-a * beta, beta, a, 0],
        [a**2 * beta, -a * beta, beta, a],
    ])
    np.testing.assert_allclose(a_l, expected, atol=1e-15)
    np.testing.assert_allclose(gamma0, np.sqrt(beta) * np.array([1, -a, a**2, -a**3]))


def test_functions_follow_the_network_recursion():
    basis = LaguerreBasis(0.7, (3,), 10)
    a_l, gamma0 = laguerre_network(0.7, 3)
    rows = basis.functions(10)[0]
    np.testing.assert_allclose(rows[0], gamma0)
    for k in range(9):
        np.testing.assert_allclose(rows[k + 1], a_l @ rows[k], atol=1e-15)


@pytest.mark.parametrize("pole,orders", [(0.9, (2, 2)), (0.5, (3, 1)), (0.0, (4, 4))])
def test_shift_by_transpose_is_exact(pole, orders):
    horizon = 15
    rng = np.random.default_rng(1)
    eta = rng.standard_normal(sum(orders))
    long = LaguerreBasis(pole, orders, horizon + 1)
    short = LaguerreBasis(pole, orders, horizon)
    m = len(orders)
    plan = (long.input_map @ eta).reshape(horizon + 1, m)
    shifted = (short.input_map @ (short.shift @ eta)).reshape(horizon, m)
    np.testing.assert_allclose(shifted, plan[1:], atol=1e-13)


def test_pole_zero_full_order_is_the_pulse_basis():
    basis = LaguerreBasis.pulse(2, 15)
    assert basis.size == 30
    l_map = basis.input_map
    # each column is one unit pulse on one input at one step: a permutation matrix
    assert np.allclose(np.sort(l_map, axis=0)[-1], 1.0)
    np.testing.assert_allclose(l_map.T @ l_map, np.eye(30), atol=0)
    np.testing.assert_allclose(np.abs(l_map).sum(axis=1), 1.0)


def test_input_map_layout_interleaves_inputs():
    basis = LaguerreBasis(0.9, (2, 3), 5)
    first, second = basis.functions(5)
    l_map = basis.input_map
    np.testing.assert_allclose(l_map[0::2, :2], first)
    np.testing.assert_allclose(l_map[1::2, 2:], second)
    assert np.all(l_map[0::2, 2:] == 0) and np.all(l_map[1::2, :2] == 0)
