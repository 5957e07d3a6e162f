"""The facet normals of a zonotope in R^3 by the C kernel ``rlmpc._native.facets``.

:func:`facet_rows_native` gives what :func:`rlmpc.sets.zonotope.facet_rows` gives in
NumPy, to the last bit: the unit facet normals

    F = [f_1; ...; f_k; -f_1; ...; -f_k]  without the rows equal to an earlier one after
        rounding to 10 decimals,  f = (u_i x u_j) / ||u_i x u_j||  (i < j, u the unit
        generators, ||u_i x u_j|| > 1e-10),

and the rows of F whose first non-zero entry is positive (one facet of each pair (f, -f),
what the gauge about the centre needs); :func:`gauge_directions_native` divides those by
``||G^T f||_1``, summed as NumPy sums. The kernel makes the same floating-point operations
in the same order (compiled without fused multiply-add), and finds the repeated rows by a
hash of the rounded rows instead of a sort: the first row of each class is kept either way.
Both are tested to agree. :data:`NATIVE` says whether the kernel was built (without a C
compiler at install time, NumPy enumerates the facets).
"""

from __future__ import annotations

import numpy as np

from .._checks import FloatArray

try:
    from .._native.facets import facet_normals_into as _facet_normals_into
    from .._native.facets import gauge_directions_into as _gauge_directions_into
except ImportError:  # no compiler at install time: NumPy enumerates the facets
    _facet_normals_into = _gauge_directions_into = None

__all__ = ["NATIVE", "facet_rows_native", "gauge_directions_native"]

NATIVE = _facet_normals_into is not None


def facet_rows_native(generators: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(F, H) of a zonotope in R^3 with finite generators G (3 x p), both read-only (module
    docstring); the caller checks the memory limit and the full dimension. Raises
    RuntimeError without the kernel, ValueError for a G of other than 3 rows or not finite."""
    if _facet_normals_into is None:
        raise RuntimeError("the C kernel rlmpc._native.facets was not built; use "
                           "rlmpc.sets.zonotope.facet_rows")
    p = generators.shape[1]
    pairs = p * (p - 1) // 2
    facets, half = np.empty((2 * pairs, 3)), np.empty((pairs, 3))
    rows, half_rows = _facet_normals_into(facets, half, np.ascontiguousarray(generators))
    # Copies of exactly the rows written, made after the kernel's scratch is freed: keeping
    # the buffers themselves (allocated before that scratch) left the heap so that glibc
    # trimmed and re-faulted the pages of the next large temporaries (h_Z on every facet,
    # 1,300 page faults a call), which these copies do not.
    f, h = facets[:rows].copy(), half[:half_rows].copy()
    f.setflags(write=False)
    h.setflags(write=False)
    return f, h


def gauge_directions_native(half: FloatArray, spread: FloatArray) -> FloatArray:
    """``np.ascontiguousarray((H / r[:, None]).T)`` with ``r = np.abs(S).sum(axis=1)``, by
    the C kernel: Z's gauge directions f / ||G^T f||_1 as columns (3, k), from the rows H
    (k x 3) of one facet of each pair and their products ``S = H @ G`` (k x p, C order).
    The kernel adds |S| along each row in NumPy's pairwise order, so the numbers are
    NumPy's. Raises RuntimeError without the kernel, ValueError for shapes that disagree."""
    if _gauge_directions_into is None:
        raise RuntimeError("the C kernel rlmpc._native.facets was not built")
    out = np.empty((3, half.shape[0]))
    _gauge_directions_into(out, np.ascontiguousarray(half), np.ascontiguousarray(spread))
    return out
