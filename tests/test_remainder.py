"""The remainder enclosure W(R) of rlmpc.sets.remainder is never exceeded by the exact robot.

The exact one-step error of the slipping robot (exact arcs, rlmpc.model.robot) minus the
linear model and the slip term, ``rho = e+ - A e - B u - G [Delta i_l w_l, Delta i_r w_r]``,
is sampled densely over the region and maximised adversarially (scipy from many starts);
it must stay inside [lower, upper]. The only allowance is ROUNDING: the simulated pose is
computed in floating point at positions of a few metres, so rho carries about 1e-15 m of
rounding that the bound (of the real map) does not cover.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from rlmpc.control.lqr import LinearQuadraticRegulator
from rlmpc.control.nonlinear_tube import CERTIFIED_REGION, CERTIFIED_SLIP_SPREAD
from rlmpc.control.robust import design_tube
from rlmpc.model.error_model import pose_from_error, tracking_error
from rlmpc.model.problem import paper_problem
from rlmpc.sets.interval import Interval, cos, cosc, sin, sinc
from rlmpc.sets.remainder import RemainderRegion, remainder_bound

ROUNDING = 1e-13  # m: floating-point rounding of the simulated pose (module docstring)
REGION = RemainderRegion(*(np.array(part) for part in CERTIFIED_REGION))


def _setup(discretisation: str):  # type: ignore[no-untyped-def]
    problem = paper_problem(discretisation)
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    z = design_tube(problem, lqr, 15).z
    bound = remainder_bound(problem.model, lqr.k, z, REGION, CERTIFIED_SLIP_SPREAD)
    return problem, lqr, z, bound


def _rho(problem, lqr, e_bar, u_bar, y, slip_deviation):  # type: ignore[no-untyped-def]
    model = problem.model
    a, b = model.matrices
    e = e_bar + y
    u = u_bar + lqr.k @ y
    w = model.feedforward + u
    pose = pose_from_error(model.reference.pose(0.0), e)
    after = model.robot.step(pose, w, model.ts, model.robot.nominal_slip + slip_deviation)
    e_next = tracking_error(after, model.reference.pose(model.ts))
    return e_next - a @ e - b @ u - model.slip_disturbance_map() @ (slip_deviation * w)


@pytest.mark.parametrize("discretisation", ["zoh", "euler"])
def test_dense_sampling_never_exceeds_the_bound(discretisation: str) -> None:
    problem, lqr, z, bound = _setup(discretisation)
    rng = np.random.default_rng(0)
    spread = np.array(CERTIFIED_SLIP_SPREAD)
    worst = np.zeros(3)
    for i in range(2000):
        vertex = i % 2 == 0
        pick = (lambda lo, hi: np.where(rng.random(lo.size) < 0.5, lo, hi)) if vertex else (
            lambda lo, hi: rng.uniform(lo, hi))
        e_bar = pick(REGION.error_lower, REGION.error_upper)
        u_bar = pick(REGION.input_lower, REGION.input_upper)
        y = z.sample(rng, 1, vertices=vertex)[0]
        rho = _rho(problem, lqr, e_bar, u_bar, y, pick(-spread, spread))
        assert np.all(rho >= bound.lower - ROUNDING), (rho, bound.lower)
        assert np.all(rho <= bound.upper + ROUNDING), (rho, bound.upper)
        worst = np.maximum(worst, np.abs(rho))
    ratio = bound.halfwidths[:2] / worst[:2]
    print(f"\n{discretisation}: bound {bound.halfwidths} sampled max {worst} "
          f"conservatism (e_x, e_y) {ratio}")
    assert np.all(ratio >= 1.0)


@pytest.mark.parametrize("discretisation", ["zoh", "euler"])
def test_an_adversarial_search_never_exceeds_the_bound(discretisation: str) -> None:
    problem, lqr, z, bound = _setup(discretisation)
    spread = np.array(CERTIFIED_SLIP_SPREAD)
    zc, zh = z.center, z.halfwidths()
    lower = np.concatenate([REGION.error_lower, REGION.input_lower, zc - zh, -spread])
    upper = np.concatenate([REGION.error_upper, REGION.input_upper, zc + zh, spread])
    rng = np.random.default_rng(1)
    found = np.zeros((2, 2))  # [component, sign]
    for component in range(2):
        for sign in (1.0, -1.0):
            def objective(x):  # type: ignore[no-untyped-def]
                return -sign * _rho(problem, lqr, x[:3], x[3:5], x[5:8], x[8:])[component]
            best = 0.0
            for _ in range(6):
                start = rng.uniform(lower, upper)
                result = scipy.optimize.minimize(objective, start, method="L-BFGS-B",
                                                 bounds=list(zip(lower, upper)))
                value = -result.fun
                best = max(best, value)
            found[component, 0 if sign > 0 else 1] = best
            # y ranges over box(Z), a superset of Z: the bound covers it as well
            limit = bound.upper[component] if sign > 0 else -bound.lower[component]
            assert best <= limit + ROUNDING, (component, sign, best, limit)
    ratio = np.array([bound.upper[:2] / found[:, 0], -bound.lower[:2] / found[:, 1]])
    print(f"\n{discretisation}: adversarial max (+, -) {found.tolist()} bound "
          f"{bound.upper[:2].tolist()}, {bound.lower[:2].tolist()} conservatism {ratio.tolist()}")


def test_the_theta_remainder_is_zero_and_the_zoh_remainder_vanishes_at_the_reference() -> None:
    problem, lqr, z, bound = _setup("zoh")
    assert np.all(np.abs([bound.lower[2], bound.upper[2]]) < 1e-13)
    region = RemainderRegion.symmetric([0, 0, 0], [0, 0])
    from rlmpc.sets.zonotope import Zonotope
    point = Zonotope(np.zeros(3), np.zeros((3, 0)))
    at_zero = remainder_bound(problem.model, lqr.k, point, region, (0.0, 0.0))
    assert np.all(at_zero.halfwidths < 1e-13)  # ZOH is the exact map's Jacobian at e = 0


def test_interval_functions_enclose_their_values() -> None:
    rng = np.random.default_rng(2)
    for _ in range(200):
        lo = rng.uniform(-3.0, 3.0)
        hi = lo + rng.uniform(0.0, 1.0)
        x = Interval(np.array([lo]), np.array([hi]))
        points = np.linspace(lo, hi, 50)
        for f, exact in ((sin, np.sin), (cos, np.cos),
                         (sinc, lambda t: np.sinc(t / np.pi)),
                         (cosc, lambda t: np.where(t == 0, 0.0, (1 - np.cos(t)) / np.where(
                             t == 0, 1.0, t)))):
            enclosure = f(x)
            values = exact(points)
            assert np.all(values >= enclosure.lo[0] - 1e-15)
            assert np.all(values <= enclosure.hi[0] + 1e-15)
