"""Zonotopes: the set representation used for D and for the tube set Z.

A zonotope is ``Z = {c + G xi : ||xi||_inf <= 1}`` with centre c (n) and generators
G (n x p). The disturbance sets of this package are zonotopes (the paper's box, or the
linear image of a slip box), and so is every truncated minimal-RPI sum
``sum_i A_K^i D``. Everything the tube needs is exact and cheap on this form:

- support function ``h_Z(a) = a^T c + ||G^T a||_1``;
- linear images ``M Z`` and Minkowski sums (concatenate generators);
- the facet (half-space) form, by enumerating (n-1)-subsets of generators; exact for any
  zonotope, so set containment ``X subseteq Z`` reduces to ``h_X(f) <= g`` on Z's facets.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from functools import cached_property
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import limits
from .._checks import FloatArray, as_matrix, as_vector, show
from ..affine import max_products_into
from ..errors import ParameterError, SetComputationError, ShapeError
from . import facet_normals
from .gauge_table import GaugeTable, gauge_table

__all__ = ["Zonotope"]

# Z's gauge table (rlmpc.sets.gauge_table) is built once the gauge has taken this many facet
# products in all (points x facet pairs; about 0.2 s of them), about what building it costs
GAUGE_TABLE_WORK = 2e8


@dataclass(frozen=True, eq=False)
class Zonotope:
    """``{center + generators @ xi : ||xi||_inf <= 1}``.

    Attributes:
        center: c, shape (n,).
        generators: G, shape (n, p); p may be 0 (a point).
    """

    center: FloatArray
    generators: FloatArray

    def __post_init__(self) -> None:
        center = as_vector(self.center, "zonotope center", np.size(self.center))
        generators = np.asarray(self.generators, dtype=np.float64)
        if generators.ndim == 1 and generators.size == 0:
            generators = generators.reshape(center.size, 0)
        generators = as_matrix(generators, "zonotope generators", (center.size, -1))
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "generators", generators)

    @classmethod
    def box(cls, lower: ArrayLike, upper: ArrayLike) -> Zonotope:
        """The axis-aligned box lower <= x <= upper (a flat box has a zero side)."""
        lo = as_vector(lower, "box lower bound", np.size(lower))
        hi = as_vector(upper, "box upper bound", np.size(upper))
        if lo.shape != hi.shape or lo.ndim != 1:
            raise ParameterError(
                f"box bounds must be vectors of one length, got {lo.shape} and {hi.shape}"
            )
        if np.any(hi < lo):
            raise ParameterError(
                f"box upper bound {show(hi)} is below its lower bound {show(lo)}"
            )
        half = 0.5 * (hi - lo)
        keep = half > 0.0
        return cls(0.5 * (hi + lo), np.diag(half)[:, keep])

    @property
    def dim(self) -> int:
        """n."""
        return self.center.size

    @property
    def order(self) -> int:
        """Number of generators p."""
        return self.generators.shape[1]

    def support(self, directions: ArrayLike) -> FloatArray:
        """h_Z(a) for each row a of ``directions`` (shape (k, n)), or a scalar for one a."""
        a = np.asarray(directions, dtype=np.float64)
        spread = np.asarray(a @ self.generators)
        np.abs(spread, out=spread)  # in place: one temporary of k x p, not two
        return a @ self.center + spread.sum(axis=-1)

    def halfwidths(self) -> FloatArray:
        """Half-widths of the smallest box around Z (about its centre): ||G_i||_1 by row."""
        return np.abs(self.generators).sum(axis=1)

    def linear_map(self, matrix: ArrayLike) -> Zonotope:
        """M Z."""
        m = as_matrix(matrix, "the linear map M", (-1, self.dim))
        return Zonotope(m @ self.center, m @ self.generators)

    def scaled(self, factor: float) -> Zonotope:
        """factor * Z."""
        return Zonotope(factor * self.center, factor * self.generators)

    def __add__(self, other: Zonotope) -> Zonotope:
        """Minkowski sum."""
        if not isinstance(other, Zonotope) or other.dim != self.dim:
            got = f"one in R^{other.dim}" if isinstance(other, Zonotope) else show(other)
            raise ShapeError(f"a Minkowski sum needs two zonotopes in R^{self.dim}, got {got}")
        return Zonotope(
            self.center + other.center, np.hstack([self.generators, other.generators])
        )

    def affine_rank(self) -> int:
        """Dimension of the affine hull (n for a full-dimensional zonotope)."""
        return self._affine_rank

    @cached_property
    def _affine_rank(self) -> int:
        """:meth:`affine_rank`, computed once (Z is immutable; the facet form and the tube's
        membership test both ask)."""
        if self.order == 0:
            return 0
        return int(np.linalg.matrix_rank(self.generators))

    def missing_directions(self) -> FloatArray:
        """Orthonormal basis (n x k) of the complement of span(G); empty if full-dimensional."""
        if self.order == 0:
            return np.eye(self.dim)
        u, s, _ = np.linalg.svd(self.generators)
        rank = int(np.sum(s > s[0] * 1e-12)) if s.size else 0
        return u[:, rank:]

    def facets(self) -> tuple[FloatArray, FloatArray]:
        """Half-space form ``{x : F x <= g}`` with unit-norm rows of F.

        Each facet normal of a full-dimensional zonotope is orthogonal to n - 1 linearly
        independent generators; every such normal (and its negative) is a facet. Raises
        for a lower-dimensional zonotope, whose half-space form needs equalities.

        Computed once per zonotope (it is immutable); the arrays are read-only. Raises
        SetComputationError, before anything is enumerated, when the estimated memory
        (:func:`rlmpc.limits.facet_bytes`) is past ``rlmpc.limits.MAX_MATRIX_BYTES``.
        """
        return self._facet_form

    @cached_property
    def _facet_form(self) -> tuple[FloatArray, FloatArray]:
        f = self._facet_normals
        g = self.support(f)
        g.setflags(write=False)
        return f, g

    @property
    def _facet_normals(self) -> FloatArray:
        """F of :meth:`facets` alone (read-only): the gauge directions need no offsets g,
        whose products with every generator cost more than the enumeration itself."""
        return self._facet_rows[0]

    @cached_property
    def _facet_rows(self) -> tuple[FloatArray, FloatArray]:
        """(F, the rows of F whose first non-zero entry is positive: one facet of each pair
        (f, -f)), both read-only (:func:`facet_rows`), once the memory limit and the full
        dimension are checked."""
        n = self.dim
        need = limits.facet_bytes(n, self.order)
        if need > limits.MAX_MATRIX_BYTES:
            raise SetComputationError(
                f"the facet form of a zonotope of {self.order:,} generators in R^{n} "
                f"(up to {2 * math.comb(self.order, n - 1):,} facets) could take up to "
                f"{limits.format_bytes(need)} (estimated), more than "
                f"{limits.format_bytes(limits.MAX_MATRIX_BYTES)} (rlmpc.limits."
                "MAX_MATRIX_BYTES); use fewer generators (for a tube, a larger epsilon)")
        if self.affine_rank() < n:
            raise ParameterError(
                f"zonotope of dimension {self.affine_rank()} in R^{n} has no bounded "
                "facet form; inflate it to full dimension first"
            )
        if self.dim == 3 and facet_normals.NATIVE:
            return facet_normals.facet_rows_native(self.generators)
        return facet_rows(self.generators)

    def gauge(self, points: ArrayLike,
              facets: tuple[FloatArray, FloatArray] | None = None) -> FloatArray:
        """Gauge of each point (rows) w.r.t. Z about its centre c.

        ``max_i f_i^T (x - c) / (g_i - f_i^T c)`` over the facets ``f_i^T x <= g_i``: the
        smallest lambda >= 0 with ``x in c + lambda (Z - c)``; x lies in Z iff it is <= 1.

        Z is symmetric about c: its facets come in pairs (f, -f) with the same
        ``g - f^T c = ||G^T f||_1``, so with Z's own facets (``facets`` None or
        ``self.facets()``) this is ``max |f^T (x - c)| / ||G^T f||_1`` over one facet of
        each pair, half the products; and once this Z's gauges have taken GAUGE_TABLE_WORK
        products in all, the maximum is found by climbing the polar polytope
        (:attr:`gauge_table`, built then, once), about 120 products a point instead of 4,005
        on the paper's Z, the same maximum to rounding.
        """
        x = np.ascontiguousarray(np.asarray(points, dtype=np.float64) - self.center)
        rows = x.reshape(-1, self.dim)
        out = np.empty(rows.shape[0])
        if facets is None or facets is self._facet_form:
            directions = self._half_gauge_directions
            # work done so far, a cache like the cached properties (a race only adds late)
            work = self.__dict__.get("_gauge_work", 0.0) + rows.shape[0] * directions.shape[1]
            self.__dict__["_gauge_work"] = work
            if "gauge_table" in self.__dict__ or work >= GAUGE_TABLE_WORK:
                out = self.gauge_table.gauge(rows)
            else:  # so far cheaper than building the table
                max_products_into(out, rows, directions, True)
        else:
            f, g = facets
            radius = g - f @ self.center  # > 0: the facet form exists only for full dimension
            max_products_into(out, rows, np.ascontiguousarray((f / radius[:, None]).T))
        out = np.maximum(out, 0.0)
        return out.reshape(x.shape[:-1]) if x.ndim > 1 else out[0]

    @cached_property
    def gauge_table(self) -> GaugeTable:
        """The polar polytope's vertices and graph for :meth:`gauge` about the centre
        (:mod:`rlmpc.sets.gauge_table`), built once (0.3 s for the paper's Z)."""
        return gauge_table(self._half_gauge_directions)

    @property
    def half_gauge_directions(self) -> FloatArray:
        """f / ||G^T f||_1 for one facet f of each pair (f, -f), as columns (n, pairs): the
        gauge about the centre is the largest |product| with them (:meth:`gauge`)."""
        return self._half_gauge_directions

    @cached_property
    def _half_gauge_directions(self) -> FloatArray:
        """f / ||G^T f||_1 for one facet f of each pair (f, -f), as columns (n, pairs)."""
        half = self._facet_rows[1]  # the facet whose first non-zero entry is positive
        spread = half @ self.generators
        if self.dim == 3 and facet_normals.NATIVE:  # the sums below, in C, NumPy's order
            return facet_normals.gauge_directions_native(half, spread)
        np.abs(spread, out=spread)
        radius = spread.sum(axis=1)
        return np.ascontiguousarray((half / radius[:, None]).T)

    def contains(self, points: ArrayLike, facets: tuple[FloatArray, FloatArray] | None = None,
                 tol: float = 1e-9) -> NDArray[np.bool_]:
        """Whether each point (rows) lies in Z, up to a relative ``tol`` on the gauge."""
        return self.gauge(points, facets) <= 1.0 + tol

    def vertices_2d(self) -> FloatArray:
        """Vertices, counter-clockwise, of a zonotope in R^2 (for plots)."""
        if self.dim != 2:
            raise ParameterError(f"vertices_2d needs a zonotope in R^2, got R^{self.dim}")
        g = self.generators[:, np.linalg.norm(self.generators, axis=0) > 0.0]
        if g.shape[1] == 0:
            return self.center.reshape(1, 2)
        g = np.where(g[1] < 0.0, -g, g)  # all generators in the upper half-plane
        g = np.where((g[1] == 0.0) & (g[0] < 0.0), -g, g)
        g = g[:, np.argsort(np.arctan2(g[1], g[0]))]
        start = self.center - g.sum(axis=1)
        path = start + np.cumsum(np.hstack([2.0 * g, -2.0 * g]), axis=1).T
        return np.vstack([start, path[:-1]])

    def sample(self, rng: np.random.Generator, count: int, vertices: bool) -> FloatArray:
        """``count`` points c + G xi with xi uniform in the cube, or at its vertices.

        For a box this is the uniform distribution on the box, or on its vertices.
        """
        if isinstance(count, (bool, np.bool_)) or not isinstance(count, (int, np.integer)) or (
                count < 0):
            raise ParameterError(f"count must be an integer >= 0, got {show(count)}")
        if vertices:
            xi = rng.choice(np.array([-1.0, 1.0]), size=(count, self.order))
        else:
            xi = rng.uniform(-1.0, 1.0, size=(count, self.order))
        return self.center + xi @ self.generators.T


def facet_rows(generators: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(F, H) of the full-dimensional zonotope with generators G (n x p), in NumPy: F the
    unit facet normals, in rows, and H the rows of F whose first non-zero entry is positive
    (one facet of each pair (f, -f)); both read-only.

    Each normal is orthogonal to n - 1 linearly independent generators (in R^3 the cross
    product ``u_i x u_j``, i < j, of two unit generators, normalised); F is
    ``[f_1; ...; f_k; -f_1; ...; -f_k]`` without the rows equal to an earlier one after
    rounding to 10 decimals. The C kernel of :mod:`rlmpc.sets.facet_normals` gives the same
    numbers in R^3. The caller checks the memory limit and the full dimension.
    """
    n = generators.shape[0]
    lengths = np.linalg.norm(generators, axis=0)
    units = _divided(generators.T, lengths, 0.0).T
    if n == 1:
        normals = np.ones((1, 1))
    elif n == 2:
        normals = np.stack([-units[1], units[0]], axis=1)
    elif n == 3:
        first, second = _pairs(units.shape[1])
        normals = np.cross(units[:, first].T, units[:, second].T)
    else:
        rows = []
        for subset in combinations(range(units.shape[1]), n - 1):
            u, s, _ = np.linalg.svd(units[:, subset])
            if s[-1] > 1e-10:
                rows.append(u[:, -1])
        normals = np.array(rows).reshape(-1, n)
    normals = _divided(normals, np.linalg.norm(normals, axis=1), 1e-10)
    f = _unique_rows(np.vstack([normals, -normals]))
    f.setflags(write=False)
    nonzero = f != 0.0
    leading = f[np.arange(f.shape[0]), np.argmax(nonzero, axis=1)]
    half = f[leading > 0.0]  # the facet whose first non-zero entry is positive
    half.setflags(write=False)
    return f, half


def _unique_rows(rows: FloatArray, decimals: int = 10) -> FloatArray:
    """Rows without repeats (equal after rounding), in their first-seen order."""
    if rows.shape[0] < 2:
        return rows
    rounded = np.round(rows, decimals)
    order = lexicographic_order(rounded)
    ordered = rounded[order]
    new = ordered[1:, 0] != ordered[:-1, 0]  # a row differs from the one before it
    for column in range(1, ordered.shape[1]):
        new |= ordered[1:, column] != ordered[:-1, column]
    first = np.concatenate([[True], new])
    return rows[np.sort(order[first])]


def lexicographic_order(rows: FloatArray) -> NDArray[np.intp]:
    """``np.lexsort(rows.T[::-1])`` (rows ordered by their first column, ties by the next,
    equal rows by index), computed as one stable sort of the first column and a lexsort of
    each run of equal first entries only: the same permutation, several times faster when
    ties are few (facet normals of a zonotope).

    Invariant: a stable sort keeps rows with equal first entries in index order, so sorting
    each such run by the remaining columns, stably, gives the lexicographic order.
    """
    if rows.shape[0] < 2 or rows.shape[1] < 2:
        return np.lexsort(rows.T[::-1])
    order = np.argsort(rows[:, 0], kind="stable")
    first = rows[order, 0]
    # NaN sorts last in both; its run is one run here as in lexsort
    same = (first[1:] == first[:-1]) | (np.isnan(first[1:]) & np.isnan(first[:-1]))
    if not same.any():
        return order
    edges = np.flatnonzero(np.diff(np.concatenate([[False], same, [False]]).astype(np.int8)))
    for start, stop in zip(edges[::2], edges[1::2] + 1):  # runs [start, stop) of ties
        run = order[start:stop]
        order[start:stop] = run[np.lexsort(rows[run, 1:].T[::-1])]
    return order


def _divided(rows: FloatArray, lengths: FloatArray, floor: float) -> FloatArray:
    """``rows[lengths > floor] / lengths[lengths > floor, None]``, without the two copies
    where every length passes (the common case): the same numbers."""
    keep = lengths > floor
    if keep.all():
        return rows / lengths[:, None]
    return rows[keep] / lengths[keep, None]


@functools.lru_cache(maxsize=16)  # keyed on the count: a design needs two or three
def _pairs(count: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """``np.triu_indices(count, k=1)``, read-only: every pair i < j of ``count`` items."""
    first, second = np.triu_indices(count, k=1)
    first.setflags(write=False)
    second.setflags(write=False)
    return first, second
