"""The C kernels of Z's facet normals in R^3 and of its gauge directions give NumPy's numbers
to the last bit, and the rows are facets: unit normals of faces spanned by two generators,
in pairs (f, -f), none repeated; each gauge direction d has max over Z of d (x - c) = 1.

Agreement is checked on the paper's Z and its inner zonotope and on zonotopes built to hit
every branch: parallel and zero generators, coplanar triples (repeated normals), integer
generators (exact ties and signed zeros), tiny and huge scales. A hostile call is refused
with a typed error before anything is written.
"""

from __future__ import annotations

import numpy as np
import pytest

from rlmpc import RobustLMPC, paper_problem
from rlmpc.sets import facet_normals
from rlmpc.sets.zonotope import Zonotope, facet_rows

pytestmark = pytest.mark.skipif(not facet_normals.NATIVE,
                                reason="the C kernel rlmpc._native.facets was not built")


def _same_bits(first: np.ndarray, second: np.ndarray) -> bool:
    return (first.shape == second.shape
            and np.ascontiguousarray(first).tobytes() == np.ascontiguousarray(second).tobytes())


def _generators(seed: int) -> np.ndarray:
    """Generators of a zonotope in R^3 with the structure ``seed`` picks (module docstring)."""
    rng = np.random.default_rng(seed)
    count = int(rng.integers(3, 40))
    g = rng.standard_normal((3, count)) * rng.uniform(1e-4, 10.0, count)
    kind = seed % 6
    if kind == 1:  # parallel generators: their normal is dropped, the others repeat
        g[:, 1] = -2.5 * g[:, 0]
        g[:, 2] = 1e-3 * g[:, 0]
    elif kind == 2:  # coplanar triples: one face normal from several pairs
        g[:, 2] = 0.3 * g[:, 0] - 1.7 * g[:, 1]
        g[:, 3] = g[:, 0] + g[:, 1]
    elif kind == 3:  # small integers: axis-aligned normals, exact ties and signed zeros
        g = rng.integers(-2, 3, size=g.shape).astype(np.float64)
        g[:, :3] = np.eye(3)
    elif kind == 4:  # a zero generator among tiny and huge ones
        g[:, 0] = 0.0
        g[:, 1] *= 1e-150
        g[:, 2] *= 1e150
    return g


def _paper_sets() -> list[np.ndarray]:
    controller = RobustLMPC(paper_problem())
    assert controller.membership is not None  # the paper's controller re-anchors
    return [controller.tube.z.generators, controller.membership.z.generators]


@pytest.mark.parametrize("seed", range(36))
def test_the_kernel_gives_numpys_rows_to_the_last_bit(seed: int) -> None:
    g = _generators(seed)
    native, numpy = facet_normals.facet_rows_native(g), facet_rows(g)
    assert _same_bits(native[0], numpy[0]) and _same_bits(native[1], numpy[1])
    assert not native[0].flags.writeable and not native[1].flags.writeable


def test_the_paper_s_tube_and_its_inner_zonotope_agree_to_the_last_bit() -> None:
    for g in _paper_sets():
        native, numpy = facet_normals.facet_rows_native(g), facet_rows(g)
        assert _same_bits(native[0], numpy[0]) and _same_bits(native[1], numpy[1])


def test_repeated_normals_are_removed_keeping_the_first() -> None:
    g = _generators(2)  # coplanar: (0, 1), (0, 2), (1, 2), (0, 3)... share one normal
    pairs = g.shape[1] * (g.shape[1] - 1) // 2
    f, _ = facet_normals.facet_rows_native(g)
    assert f.shape[0] < 2 * pairs  # some rows were repeats
    units = g / np.linalg.norm(g, axis=0)
    first = np.cross(units[:, 0], units[:, 1])
    assert np.array_equal(f[0], first / np.linalg.norm(first))  # the first pair's normal


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5, 11])
def test_every_row_is_a_facet_of_the_zonotope(seed: int) -> None:
    """Each row f is a unit vector orthogonal to two non-parallel generators; its negative is
    a row too, exactly one of the two leads with a positive entry, no two rows coincide
    after rounding. A face of a zonotope is spanned by the generators orthogonal to its
    normal, so two independent ones make it a facet of the 3-D zonotope."""
    g = _generators(seed)
    f, half = facet_normals.facet_rows_native(g)
    assert np.allclose(np.linalg.norm(f, axis=1), 1.0, rtol=0.0, atol=1e-15)
    nonzero = np.linalg.norm(g, axis=0) > 0.0
    units = g[:, nonzero] / np.linalg.norm(g[:, nonzero], axis=0)
    products = np.abs(f @ units)
    for row, touching in zip(f, products <= 1e-12):
        spanned = units[:, touching]
        assert np.linalg.matrix_rank(spanned, tol=1e-9) == 2, row
    rounded = {tuple(r) for r in np.round(f, 10) + 0.0}
    assert len(rounded) == f.shape[0]
    assert all(tuple(r) in rounded for r in np.round(-f, 10) + 0.0)
    assert 2 * half.shape[0] == f.shape[0]
    leads = np.array([r[np.flatnonzero(r)[0]] > 0.0 for r in f])
    assert np.array_equal(f[leads], half)
    if seed % 6 in (0, 5):  # generators in general position: p (p - 1) facets, no fewer
        assert f.shape[0] == g.shape[1] * (g.shape[1] - 1)


@pytest.mark.parametrize("count", [0, 1, 7, 8, 9, 16, 17, 90, 127, 128, 129, 136, 257, 1000])
def test_the_gauge_sums_are_numpys_pairwise_sums_to_the_last_bit(count: int) -> None:
    """Every row length: the short sums (< 8 terms), the eight running sums (<= 128), the
    halves of a longer row; with a zero row and magnitudes 12 decades apart."""
    rng = np.random.default_rng(count)
    half = rng.standard_normal((40, 3))
    spread = rng.standard_normal((40, count)) * 10.0 ** rng.uniform(-6, 6, (40, count))
    spread[3] = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):  # the zero row: inf and nan
        numpy = np.ascontiguousarray((half / np.abs(spread).sum(axis=1)[:, None]).T)
    assert _same_bits(facet_normals.gauge_directions_native(half, spread), numpy)


def test_each_gauge_direction_touches_the_zonotope() -> None:
    """d = f / ||G^T f||_1 has support h_{Z - c}(d) = 1: Z's boundary is where the gauge,
    the largest |d (x - c)|, reaches 1."""
    g = _generators(0)
    z = Zonotope(np.ones(3), g)
    directions = z.half_gauge_directions
    assert np.allclose(np.abs(directions.T @ g).sum(axis=1), 1.0, rtol=1e-13, atol=0.0)
    vertex = z.center + g @ np.sign(directions[:, 0] @ g)  # the vertex d_0 points to
    assert abs(float(z.gauge(vertex)) - 1.0) <= 1e-12


def test_a_hostile_call_is_refused_before_anything_is_written() -> None:
    kernel = facet_normals._facet_normals_into  # the binding itself, beneath the wrapper
    assert kernel is not None
    g = _generators(0)
    p = g.shape[1]
    pairs = p * (p - 1) // 2

    def buffers() -> tuple[np.ndarray, np.ndarray]:
        return np.full((2 * pairs, 3), 7.0), np.full((pairs, 3), 7.0)

    nan = g.copy()
    nan[1, 2] = np.nan
    cases = [
        (TypeError, lambda f, h: kernel(f, h)),
        (TypeError, lambda f, h: kernel(f, h, g.astype(np.float32))),
        (TypeError, lambda f, h: kernel(f, h, np.asfortranarray(g))),
        (TypeError, lambda f, h: kernel(f[:, :2].copy(), h, g)),
        (TypeError, lambda f, h: kernel(f, h, g.ravel())),
        (ValueError, lambda f, h: kernel(f, h, g[:2].copy())),
        (ValueError, lambda f, h: kernel(f, h, nan)),
        (ValueError, lambda f, h: kernel(f[:-1], h, g)),
        (ValueError, lambda f, h: kernel(f, h[:-1], g)),
        (ValueError, lambda f, h: kernel(f, f[:pairs], g)),
    ]
    for error, call in cases:
        f, h = buffers()
        with pytest.raises(error):
            call(f, h)
        assert np.all(f == 7.0) and np.all(h == 7.0)
    frozen, h = buffers()
    frozen.setflags(write=False)
    with pytest.raises(TypeError, match="writable"):
        kernel(frozen, h, g)
    with pytest.raises(ValueError, match="column 2"):
        facet_normals.facet_rows_native(nan)


def test_no_generators_and_one_give_no_facets() -> None:
    for count in (0, 1):
        f, half = facet_normals.facet_rows_native(np.ones((3, count)))
        assert f.shape == (0, 3) and half.shape == (0, 3)


def test_a_hostile_gauge_call_is_refused_before_anything_is_written() -> None:
    kernel = facet_normals._gauge_directions_into  # the binding itself, beneath the wrapper
    assert kernel is not None
    half, spread = np.ones((5, 3)), np.ones((5, 4))
    for error, args in [
        (TypeError, (np.full((3, 5), 7.0), half)),
        (TypeError, (np.full((3, 5), 7.0), half.astype(np.float32), spread)),
        (TypeError, (np.full((3, 5), 7.0), np.ones((5, 2)), spread)),
        (TypeError, (np.full((3, 5), 7.0), half, np.asfortranarray(spread))),
        (ValueError, (np.full((3, 4), 7.0), half, spread)),
        (ValueError, (np.full((3, 5), 7.0), half, np.ones((4, 4)))),
    ]:
        out = args[0]
        with pytest.raises(error):
            kernel(*args)
        assert np.all(out == 7.0)
    shared = np.full((5, 3), 7.0)
    with pytest.raises(ValueError, match="overlap"):
        kernel(shared.reshape(3, 5), shared, spread)  # out a view of half
    assert np.all(shared == 7.0)


def test_without_the_kernel_the_zonotope_gives_the_same_facets_and_directions(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The paper's Z enumerated in NumPy (as without a C compiler) and by the kernels."""
    z = RobustLMPC(paper_problem()).tube.z
    native = Zonotope(z.center, z.generators)
    directions, facets = native.half_gauge_directions, native.facets()  # by the kernels
    monkeypatch.setattr(facet_normals, "NATIVE", False)
    numpy = Zonotope(z.center, z.generators)
    assert _same_bits(numpy.half_gauge_directions, directions)
    assert all(_same_bits(x, y) for x, y in zip(numpy.facets(), facets))
