"""The tube test's ellipsoid pre-test says inside only where the facet scans do: an
ellipsoid inscribed in the first test's set (Cauchy-Schwarz), checked on random points, on
the ellipsoid's boundary, on the points where it touches a facet and beside them, and on
Z's own boundary; and the native step, which runs the pre-test, decides every such point as
the Python step (which scans the facets) does."""

import numpy as np
import pytest

from rlmpc.bench.scenarios import bench_scenarios
from rlmpc.control.robust import RobustLMPC
from rlmpc.sets.tube import ELLIPSOID_MARGIN


@pytest.fixture(scope="module", params=["paper", "figure_eight"])
def controllers(request):
    problem = bench_scenarios()[request.param].problem
    return RobustLMPC(problem, native=False), RobustLMPC(problem, native=True)


def _points(membership, rng):
    """Deviations y - c (about Z's centre) of every kind the module docstring lists."""
    whitening, rho = membership.ellipsoid
    shape = np.linalg.inv(whitening)
    rows, z = membership.inner_directions, membership.z
    halfwidths = z.halfwidths()
    radius = np.sqrt(rho)
    points = [rng.uniform(-1.2, 1.2, size=(400, 3)) * halfwidths]
    sphere = rng.normal(size=(200, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    for scale in (1.0 - 1e-12, 1.0, 1.0 + 1e-12, 1.0 + 1e-9):
        points.append(scale * radius * sphere @ shape.T)
    # where the unshrunk ellipsoid (radius r) touches the plane d . y = r ||S^T d|| of row
    # d of the first test: y = r S S^T d / ||S^T d|| (|d . y| = 1 on the rows that bind)
    unshrunk = radius / (1.0 - ELLIPSOID_MARGIN)
    touching = np.array([unshrunk * shape @ (shape.T @ d) / np.linalg.norm(shape.T @ d)
                         for d in rows])
    assert np.isclose(np.max(np.abs(touching @ rows.T)), 1.0, rtol=1e-12, atol=0)
    points.append(touching)
    points.append(touching * (1.0 + 1e-10))
    points.append(touching + 1e-6 * rng.normal(size=touching.shape) * halfwidths)
    # Z's boundary: random directions scaled to gauge 1 -+ 1e-9
    directions = rng.normal(size=(60, 3)) * halfwidths
    gauges = np.array([z.gauge(z.center + v) for v in directions])
    for scale in (1.0 - 1e-9, 1.0 + 1e-9):
        points.append(directions / gauges[:, None] * scale)
    return np.vstack(points)


def test_the_pre_test_never_says_inside_where_the_scans_do_not(controllers):
    python, _ = controllers
    membership = python.membership
    whitening, rho = membership.ellipsoid
    rows, z, limit = membership.inner_directions, membership.z, membership.limit
    rng = np.random.default_rng(5)
    points = _points(membership, rng)
    pre = np.sum((points @ whitening.T) ** 2, axis=1) <= rho
    inner = np.max(np.abs(points @ rows.T), axis=1) <= limit
    full = np.array([z.gauge(z.center + y) <= limit for y in points])
    assert np.all(inner[pre]) and np.all(full[pre])
    assert 0.2 < pre.mean() < 0.9  # the kinds of point fall on both sides
    assert not np.all(full)  # and some lie outside Z


def test_native_step_decides_the_tube_as_the_python_step(controllers):
    python, native = controllers
    membership = python.membership
    rng = np.random.default_rng(6)
    points = _points(membership, rng)[::3]
    centre = membership.z.center
    differs = 0
    recovered = 0
    for y in points:
        decisions = []
        for controller in (python, native):
            controller.reset(np.zeros(3))
            decisions.append(controller.step(centre + y).recovered)
        differs += decisions[0] != decisions[1]
        recovered += decisions[0]
    assert differs == 0
    assert 0 < recovered < len(points)
