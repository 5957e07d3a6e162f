"""The tube gauge of many points without visiting every facet of Z.

For a zonotope Z with centre c the gauge of x about c is (:meth:`Zonotope.gauge`)

    gauge(x) = max_f |d_f . y|,   y = x - c,   d_f = f / ||G^T f||_1,

over one facet f of each pair (f, -f): thousands of directions for a tube of many
generators (4,005 for the paper's Z). That is the support function at y of the polar
polytope P = conv{+-d_f} (Z = {y : h_P(y) <= 1} about c), and a linear function on a convex
polytope has no local maximum along the polytope's edges other than the global one. A
:class:`GaugeTable` holds P's vertices and the edges of a triangulation of its boundary
(scipy's Qhull; the triangulation keeps every edge of P and adds diagonals of its faces),
a few seed vertices spread over P, and as extras the directions Qhull did not take as
vertices yet found more than 1e-12 max ||d|| outside the hull of the others (none on the
tubes shipped; those inside or on the boundary, faces of Z that are not facets, never
exceed the maximum by more than that). The C kernel (``rlmpc/_native/loop/gauge.c``)
starts at the best seed (or where the previous point's climb ended), moves to the best
neighbour while that is strictly better, and takes the extras' products too: on the
paper's Z about 120 products a point instead of 4,005.

In exact arithmetic the climb's end is the maximum. In floating point a climb ends when no
neighbour's computed product is larger; the result is one of the same products the full
evaluation takes, and agrees with it to rounding and the tolerance above
(tests/test_gauge_table.py: to 1e-15 relative on the paper's Z and 1e-13 on the
figure-eight's, over random and closed-loop points). Without the C kernel, or for a polytope Qhull
cannot triangulate (1-D, or degenerate), every direction is visited
(:func:`rlmpc.affine.max_products_into`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._checks import FloatArray
from ..affine import max_products_into

try:
    from .._native.gauge import polar_gauge
except ImportError:  # pragma: no cover - depends on the build
    polar_gauge = None

__all__ = ["NATIVE", "GaugeTable", "gauge_table"]

NATIVE = polar_gauge is not None
BOUNDARY_TOLERANCE = 1e-12  # relative distance outside P's hull from which a row is kept
SEEDS = 32  # seed vertices, spread by farthest-point sampling over the unit sphere


@dataclass(frozen=True, eq=False)
class GaugeTable:
    """P's vertex directions and graph (module docstring).

    points: (V, n), the 2 M directions +-d_f; offsets: (V + 1,) int64, the neighbours of
    vertex v are neighbours[offsets[v]:offsets[v + 1]]; seeds: the climb's start vertices;
    extras: rows evaluated at every point (no climb reaches them). ``climbs`` is False when
    the table is the full evaluation (no graph).
    """

    points: FloatArray
    offsets: NDArray[np.int64]
    neighbours: NDArray[np.int64]
    seeds: NDArray[np.int64]
    extras: NDArray[np.int64]
    climbs: bool

    @property
    def dim(self) -> int:
        return int(self.points.shape[1])

    def gauge(self, ys: FloatArray) -> FloatArray:
        """max_f |d_f . y| for each row y of ``ys`` (k, n) (NaN for a row with NaN)."""
        rows = np.ascontiguousarray(ys, dtype=np.float64).reshape(-1, self.dim)
        out = np.empty(rows.shape[0])
        if polar_gauge is not None:
            polar_gauge(out, rows, *self.arrays())
        else:  # pragma: no cover - depends on the build
            max_products_into(out, rows, np.ascontiguousarray(self.points.T))
        return out

    def arrays(self) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.int64],
                              NDArray[np.int64], NDArray[np.int64]]:
        """(points, offsets, neighbours, seeds, extras), as the C kernels take them."""
        return self.points, self.offsets, self.neighbours, self.seeds, self.extras


def gauge_table(directions: FloatArray) -> GaugeTable:
    """The table of the columns d_f of ``directions`` (n, M): P = conv{+-d_f}."""
    d = np.asarray(directions, dtype=np.float64).T
    points = np.ascontiguousarray(np.vstack([d, -d]))
    count = points.shape[0]
    hull = _hull(points)
    if hull is None:  # no graph: every row is an extra, from one seed
        return GaugeTable(points, np.zeros(count + 1, np.int64), np.zeros(0, np.int64),
                          np.zeros(1, np.int64), np.arange(count, dtype=np.int64), False)
    pairs, extras = hull
    offsets = np.zeros(count + 1, np.int64)
    offsets[1:] = np.cumsum(np.bincount(pairs[:, 0], minlength=count))
    flat = np.ascontiguousarray(pairs[:, 1])  # pairs sorted by their first vertex
    vertices = np.flatnonzero(np.diff(offsets) > 0)
    unit = points[vertices] / np.linalg.norm(points[vertices], axis=1)[:, None]
    chosen = [0]
    nearest = unit @ unit[0]
    for _ in range(min(SEEDS, vertices.size) - 1):
        chosen.append(int(np.argmin(nearest)))
        nearest = np.maximum(nearest, unit @ unit[chosen[-1]])
    return GaugeTable(points, offsets, flat, vertices[chosen].astype(np.int64), extras, True)


def _hull(points: FloatArray) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """Of a triangulation of conv(points)'s boundary by Qhull: its directed edges (a, b),
    sorted (a row that is not a vertex has none), and the rows that are no vertex but lie
    more than BOUNDARY_TOLERANCE max ||d|| outside their nearest facet. None when Qhull cannot
    build it.

    Qhull keeps every row it does not take as a vertex either inside the hull or, within its
    precision, on a facet (option Qc lists those with their nearest facet). A row p at most
    eta outside (inside, or on the boundary: a supporting plane of Z through an edge or a
    vertex, not a facet) has p . y <= max_v v . y + eta ||y|| for every y, so leaving it out
    moves the gauge by at most eta ||y||."""
    if points.shape[1] < 2 or points.shape[0] <= points.shape[1]:
        return None
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points, qhull_options="Qc" if points.shape[1] <= 4 else "Qc Qx")
    except (QhullError, ValueError):
        return None
    simplices = hull.simplices
    corners = simplices.shape[1]
    pairs = np.array([(i, j) for i in range(corners) for j in range(corners) if i != j])
    edges = np.stack([simplices[:, pairs[:, 0]].ravel(), simplices[:, pairs[:, 1]].ravel()],
                     axis=1).astype(np.int64)
    coplanar = hull.coplanar  # rows [point, nearest facet, nearest vertex]
    planes = hull.equations[coplanar[:, 1]]  # unit normal . x + offset <= 0 inside
    height = np.einsum("ij,ij->i", points[coplanar[:, 0]], planes[:, :-1]) + planes[:, -1]
    margin = BOUNDARY_TOLERANCE * float(np.max(np.linalg.norm(points, axis=1)))
    return np.unique(edges, axis=0), np.unique(coplanar[height > margin, 0]).astype(np.int64)
