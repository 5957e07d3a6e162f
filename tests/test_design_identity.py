"""The faster offline design designs the same controller, to the last bit.

The design's shortcuts (Z's gauge directions without its facet offsets, the facet rows
ordered by one stable sort, the Laguerre matrices and layout expressions made once per
parameter set) change no number: checked here against the direct computation written out
from its definition, against a design made with every cache empty, and against the facts
the numbers must satisfy (the Riccati equation, the invariance of Z on its own facets, each
gauge direction touching Z).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from rlmpc import RobustLMPC, _checks, paper_problem
from rlmpc.control import laguerre, layout
from rlmpc.control.laguerre import LaguerreBasis, laguerre_network
from rlmpc.model.paths import figure_eight_trajectory
from rlmpc.model.problem import TrackingProblem
from rlmpc.sets import zonotope
from rlmpc.sets.tube import check_invariance
from rlmpc.sets.zonotope import Zonotope, lexicographic_order

PAPER = paper_problem()


def _eight() -> TrackingProblem:
    return dataclasses.replace(PAPER, model=dataclasses.replace(
        PAPER.model, reference=figure_eight_trajectory(6.0, 60.0, PAPER.model.ts)))


def _stress() -> TrackingProblem:
    return TrackingProblem(model=PAPER.model, wheel_speed_bounds=(-17.0, 17.0))


def _bits(value: object) -> object:
    """A value's numbers as exact bit patterns (so -0.0 differs from 0.0)."""
    if isinstance(value, np.ndarray):
        return value.dtype.str, value.shape, np.ascontiguousarray(value).tobytes()
    if isinstance(value, float):
        return float.hex(value)
    return value


def _same_design(first: object, second: object, path: str = "design") -> None:
    """Every field of two design values equal, bit for bit, recursively."""
    assert type(first) is type(second), path
    if not dataclasses.is_dataclass(first):
        assert _bits(first) == _bits(second), path
        return
    for f in dataclasses.fields(first):
        _same_design(getattr(first, f.name), getattr(second, f.name), f"{path}.{f.name}")


def _clear_caches() -> None:
    for cached in (laguerre._shift_matrix, laguerre._input_map, layout._compiled,
                   layout.layout, zonotope._pairs, _checks._checked_weight):
        cached.cache_clear()


def _direct_gauge_directions(z: Zonotope) -> np.ndarray:
    """Z's gauge directions from the definition, step by step: every pair of normalised
    generators' cross product, normalised; with their negatives, the rows kept at their
    first occurrence after rounding to 10 decimals (np.lexsort); each row's offset
    h_Z(f) = f c + ||G^T f||_1 computed; one facet of each pair (first non-zero entry > 0)
    divided by ||G^T f||_1."""
    g = z.generators
    lengths = np.linalg.norm(g, axis=0)
    unit = g[:, lengths > 0.0] / lengths[lengths > 0.0]
    first, second = np.triu_indices(unit.shape[1], k=1)
    normals = np.cross(unit[:, first].T, unit[:, second].T)
    norms = np.linalg.norm(normals, axis=1)
    normals = normals[norms > 1e-10] / norms[norms > 1e-10, None]
    rows = np.vstack([normals, -normals])
    rounded = np.round(rows, 10)
    order = np.lexsort(rounded.T[::-1])
    ordered = rounded[order]
    keep = np.concatenate([[True], np.any(ordered[1:] != ordered[:-1], axis=1)])
    f = rows[np.sort(order[keep])]
    offsets = f @ z.center + np.abs(f @ g).sum(axis=-1)
    assert np.array_equal(offsets, z.facets()[1])  # the facet form itself is unchanged
    leading = f[np.arange(f.shape[0]), np.argmax(f != 0.0, axis=1)]
    half = f[leading > 0.0]
    return np.ascontiguousarray((half / np.abs(half @ g).sum(axis=1)[:, None]).T)


@pytest.mark.parametrize("seed", range(40))
def test_the_stable_sort_order_is_lexsort_s_with_ties_and_nan(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rows = rng.integers(-2, 3, size=(int(rng.integers(1, 80)), int(rng.integers(1, 5))))
    rows = rows.astype(np.float64)
    if seed % 3 == 0:
        rows[rng.random(rows.shape) < 0.15] = np.nan
    if seed % 4 == 0:
        rows[rng.random(rows.shape) < 0.2] = -0.0
    assert np.array_equal(lexicographic_order(rows), np.lexsort(rows.T[::-1]))


@pytest.mark.parametrize("make", [lambda: PAPER, _stress, _eight],
                         ids=["paper", "stress", "figure_eight"])
def test_a_fresh_design_equals_the_direct_computation_and_a_cold_one(make) -> None:  # type: ignore[no-untyped-def]
    problem = make()
    _clear_caches()
    cold = RobustLMPC(problem)
    warm = RobustLMPC(problem)  # every cache filled by the first design
    _same_design(cold.design, warm.design)
    z = warm.tube.z
    direct = _direct_gauge_directions(Zonotope(z.center, z.generators))
    assert direct.tobytes() == z.half_gauge_directions.tobytes()
    assert np.ascontiguousarray(direct.T).ravel().tobytes() == warm.design.gauge.tobytes()


def test_the_designed_numbers_satisfy_what_they_stand_for() -> None:
    controller = RobustLMPC(PAPER)
    lqr, tube = controller.lqr, controller.tube
    assert lqr.riccati_residual() <= 1e-9 * max(1.0, float(np.abs(lqr.p).max()))
    check = check_invariance(tube.closed_loop, tube.z, PAPER.disturbance)
    assert check.invariant and check.facets == 8010
    # each gauge direction d is f / h_{Z - c}(f) for a facet f: Z - c touches |d x| = 1
    directions = tube.z.half_gauge_directions.T
    reach = np.abs(directions @ tube.z.generators).sum(axis=1)
    assert np.max(np.abs(reach - 1.0)) <= 1e-12


def test_the_shared_laguerre_matrices_are_read_only_and_keyed_on_exact_bits() -> None:
    basis = LaguerreBasis()
    assert basis.shift is LaguerreBasis().shift  # one array per parameter set
    with pytest.raises(ValueError):
        basis.input_map[0, 0] = 1.0
    for pole in (0.9, 0.5, 0.0, -0.0):  # -0.0 and 0.0 are two keys of the cache
        for orders, horizon in (((2, 2), 15), ((3,), 5), ((1, 4), 7)):
            fresh = LaguerreBasis(pole, orders, horizon)
            direct = scipy.linalg.block_diag(*(laguerre_network(pole, n)[0].T
                                               for n in orders))
            assert fresh.shift.tobytes() == direct.tobytes()
            functions = fresh.functions(horizon)
            for j, rows in enumerate(functions):  # column block j of input j's rows
                start = sum(orders[:j])
                block = fresh.input_map[j::len(orders), start:start + orders[j]]
                assert block.tobytes() == rows.tobytes()
            assert np.count_nonzero(fresh.input_map) == sum(np.count_nonzero(r)
                                                            for r in functions)
