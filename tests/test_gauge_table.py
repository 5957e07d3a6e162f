"""The gauge by climbing the polar polytope (rlmpc.sets.gauge_table) equals the maximum
over every facet direction: on the paper's tube set Z (random points at every scale and a
closed loop's deviations), on random zonotopes in R^2 and R^3, for NaN and infinite points,
and for a set Qhull cannot triangulate; and its C kernel refuses malformed tables."""

from __future__ import annotations

import numpy as np
import pytest

from rlmpc.affine import max_products_into_numpy
from rlmpc.control.robust import RobustLMPC
from rlmpc.model.plant import LinearPlant, draw_disturbances
from rlmpc.model.problem import paper_problem
from rlmpc.sets.gauge_table import NATIVE
from rlmpc.sets.zonotope import Zonotope
from rlmpc.studies.simulation import simulate


def every_direction(directions: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """max_f |d_f . y| over every column of directions, in NumPy."""
    out = np.empty(ys.shape[0])
    max_products_into_numpy(out, np.ascontiguousarray(ys), directions, True)
    return out


@pytest.fixture(scope="module")
def paper() -> tuple[RobustLMPC, Zonotope]:
    controller = RobustLMPC(paper_problem())
    return controller, controller.tube.z


def test_the_climb_finds_the_largest_product_on_the_papers_tube(paper) -> None:
    _, z = paper
    table = z.gauge_table
    assert table.climbs and table.points.shape == (8010, 3)
    rng = np.random.default_rng(1)
    ys = np.vstack([rng.normal(size=(3000, 3)) * z.halfwidths() * scale
                    for scale in (1e-9, 0.3, 1.0, 5.0, 1e6)])
    ys = np.vstack([ys, rng.normal(size=(1000, 3))])  # isotropic, not Z's shape
    expected = every_direction(z.half_gauge_directions, ys)
    np.testing.assert_allclose(table.gauge(ys), expected, rtol=1e-15, atol=0.0)


def test_the_gauge_of_a_closed_loop_is_the_same_through_the_table(paper) -> None:
    controller, z = paper
    assert z.gauge_table.climbs  # built: z.gauge climbs it from here on
    problem = paper_problem()
    plant = LinearPlant(problem.model, draw_disturbances(problem.disturbance, 1500, 3))
    run = simulate(controller, plant, problem, np.array([-0.1, -0.2, -0.2]), 1500)
    deviation = run.error - run.nominal
    expected = np.maximum(every_direction(z.half_gauge_directions, deviation - z.center), 0.0)
    np.testing.assert_allclose(z.gauge(deviation), expected, rtol=1e-15, atol=0.0)
    assert run.tube_gauge is None  # no tube asked for; with it, the same figures:
    facets = z.facets()
    plant = LinearPlant(problem.model, draw_disturbances(problem.disturbance, 1500, 3))
    with_tube = simulate(controller, plant, problem, np.array([-0.1, -0.2, -0.2]), 1500,
                         tube=(z, facets))
    np.testing.assert_allclose(with_tube.tube_gauge, expected, rtol=1e-15, atol=0.0)


@pytest.mark.parametrize("dim, generators, seed", [(2, 5, 0), (2, 40, 1), (3, 4, 2),
                                                   (3, 12, 3), (3, 30, 4)])
def test_random_zonotopes(dim: int, generators: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    z = Zonotope(rng.normal(size=dim), rng.normal(size=(dim, generators)))
    ys = rng.normal(size=(2000, dim)) * rng.uniform(0.01, 10.0, size=(2000, 1))
    np.testing.assert_allclose(z.gauge_table.gauge(ys),
                               every_direction(z.half_gauge_directions, ys), rtol=1e-15)
    assert z.gauge_table.climbs


def test_nan_and_infinite_points(paper) -> None:
    _, z = paper
    ys = np.array([[np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0], [0.0, -np.inf, 1.0],
                   [0.01, 0.0, 0.0]])
    got = z.gauge_table.gauge(ys)
    assert np.isnan(got[0])
    assert got[1] == np.inf and got[2] == np.inf
    assert got[3] == every_direction(z.half_gauge_directions, ys[3:])[0]


def test_a_set_without_a_graph_visits_every_direction() -> None:
    line = Zonotope(np.zeros(1), np.array([[0.5, 0.25]]))
    table = line.gauge_table
    assert not table.climbs and table.extras.size == table.points.shape[0]
    ys = np.linspace(-3.0, 3.0, 101)[:, None]
    np.testing.assert_allclose(table.gauge(ys), np.abs(ys[:, 0]) / 0.75, rtol=1e-15)


@pytest.mark.skipif(not NATIVE, reason="the C gauge is not built")
def test_the_kernel_refuses_malformed_tables(paper) -> None:
    from rlmpc._native.gauge import polar_gauge

    _, z = paper
    points, offsets, neighbours, seeds, extras = z.gauge_table.arrays()
    ys = np.zeros((4, 3))
    out = np.empty(4)
    polar_gauge(out, ys, points, offsets, neighbours, seeds, extras)
    assert np.all(out == 0.0)
    bad_neighbours = neighbours.copy()
    bad_neighbours[7] = points.shape[0]
    nan_points = points.copy()
    nan_points[3, 1] = np.nan
    back = offsets.copy()
    back[5] = back[6] + 1
    cases = [
        (out, ys, points, offsets, bad_neighbours, seeds, extras),  # index past the vertices
        (out, ys, points, offsets, neighbours, -seeds - 1, extras),  # negative seeds
        (out, ys, points, offsets, neighbours, seeds[:0], extras),  # no seed
        (out, ys, nan_points, offsets, neighbours, seeds, extras),  # a NaN direction
        (out, ys, points, back, neighbours, seeds, extras),  # offsets going back
        (out, ys, points, offsets[:-1], neighbours, seeds, extras),  # offsets too short
        (out, np.zeros((4, 2)), points, offsets, neighbours, seeds, extras),  # wrong width
        (np.empty(3), ys, points, offsets, neighbours, seeds, extras),  # out too short
        (ys.reshape(-1)[:4], ys, points, offsets, neighbours, seeds, extras),  # out in ys
    ]
    for case in cases:
        with pytest.raises(ValueError):
            polar_gauge(*case)
    for case in [(out, ys.astype(np.float32), points, offsets, neighbours, seeds, extras),
                 (out, ys, points, offsets.astype(np.int32), neighbours, seeds, extras),
                 (out, ys[::2], points, offsets, neighbours, seeds, extras),
                 (out, ys, points, offsets, neighbours, seeds)]:
        with pytest.raises(TypeError):
            polar_gauge(*case)


def test_the_figure_eights_tube_whose_facet_form_holds_faces_that_are_not_facets() -> None:
    """Most of this Z's 1,412 directions are no vertices of P (they lie on its boundary:
    supporting planes through edges of Z); the climb over the 437 vertices finds the same
    maximum to 1e-13."""
    from pathlib import Path

    from rlmpc.studies.campaign import _prepared
    from rlmpc.studies.scenario import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "examples"
                             / "figure_eight_linear.toml")
    z = _prepared(scenario, "robust_lmpc").z
    table = z.gauge_table
    assert table.climbs and np.count_nonzero(np.diff(table.offsets)) < table.points.shape[0]
    rng = np.random.default_rng(5)
    ys = np.vstack([rng.normal(size=(4000, 3)) * z.halfwidths() * scale
                    for scale in (1e-6, 0.5, 2.0)])
    np.testing.assert_allclose(table.gauge(ys), every_direction(z.half_gauge_directions, ys),
                               rtol=1e-13, atol=0.0)
