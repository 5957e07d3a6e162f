"""The optimality re-check: C eta against the bounds DAQP was given is the same test as the
stacked map of [eta; p], and its kernel agrees with NumPy (NaN never passes)."""

import numpy as np
import pytest

from rlmpc import affine
from rlmpc.affine import max_affine, max_bound_violation_numpy
from rlmpc.bench.scenarios import bench_scenarios
from rlmpc.control.robust import RobustLMPC

KERNELS = [max_bound_violation_numpy]
if affine.NATIVE:
    KERNELS.append(affine.max_bound_violation)


@pytest.mark.parametrize("kernel", KERNELS)
def test_kernel_is_the_largest_excess_over_either_bound(kernel):
    rng = np.random.default_rng(7)
    for rows, cols in [(1, 1), (5, 4), (75, 4), (150, 30)]:
        c = rng.normal(size=(rows, cols))
        x = rng.normal(size=cols)
        lower = rng.normal(size=rows) - 1.0
        upper = lower + rng.uniform(0.0, 3.0, size=rows)
        values = c @ x
        expected = max(np.max(values - upper), np.max(lower - values))
        assert kernel(c, x, lower, upper) == pytest.approx(expected, abs=1e-13)


@pytest.mark.parametrize("kernel", KERNELS)
def test_a_nan_anywhere_fails_the_check(kernel):
    c, lower, upper = np.eye(3), -np.ones(3), np.ones(3)
    for where in range(3):
        x = np.zeros(3)
        x[where] = np.nan
        assert np.isnan(kernel(c, x, lower, upper))
        assert not kernel(c, x, lower, upper) <= 1.0


@pytest.mark.skipif(not affine.NATIVE, reason="C kernels not built")
def test_native_kernel_rejects_shapes_that_do_not_fit():
    with pytest.raises(ValueError, match="do not fit"):
        affine.max_bound_violation(np.ones((2, 3)), np.ones(2), np.zeros(2), np.ones(2))
    with pytest.raises(ValueError, match="do not fit"):
        affine.max_bound_violation(np.ones((2, 3)), np.ones(3), np.zeros(3), np.ones(2))


@pytest.mark.parametrize("scenario", ["paper", "stress"])
def test_recheck_equals_the_stacked_map_of_eta_and_e0(scenario):
    """max(C eta - upper(e0), lower(e0) - C eta) is max([C -T; -C T][eta; e0] + base)."""
    qp = RobustLMPC(bench_scenarios()[scenario].problem, native=False).qp
    design = qp.design()
    size = qp.size
    rows = design.rows
    check_map = np.asarray(design.check_map_t).reshape(size + design.params, 2 * rows).T
    check_base = np.asarray(design.check_base).reshape(2 * rows)
    rng = np.random.default_rng(11)
    decided = set()
    for _ in range(300):
        e0 = rng.normal(scale=0.1, size=3)
        eta = rng.normal(scale=2.0, size=size)
        _, lower, upper = qp.data(e0)
        new = affine.max_bound_violation(qp.constraints, eta, lower, upper)
        old = max_affine(np.ascontiguousarray(check_map), check_base, eta, e0)
        assert new == pytest.approx(old, abs=1e-12)
        decided.add(qp.is_feasible(eta, e0))
        assert qp.is_feasible(eta, e0) == (old <= qp.feasibility_slack)
    assert decided == {True, False}  # both outcomes were exercised
