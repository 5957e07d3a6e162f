"""Small dense affine maps ``y = c + M [x_1; ...; x_k]``, the arithmetic of a controller step.

A step of the controllers is a handful of products of matrices with at most a few hundred
entries. NumPy spends about a microsecond of call overhead on each such product, which is
more than the arithmetic; the C kernels in ``rlmpc._native.affine`` evaluate the same map
in one call, reading the vectors in place (no concatenation is allocated).

``affine_into(out, M, c, *x)`` writes ``c + M [x_1; ...; x_k]`` into ``out``;
``max_affine(M, c, *x)`` returns its largest entry, NaN if any entry is NaN (so a NaN can
never pass a ``max <= tolerance`` test). Every argument is a contiguous float64 array (the
matrix in C or, faster, Fortran order); ``out`` must not overlap the inputs.

``max_bound_violation(C, x, lower, upper)`` returns ``max_r max((C x)_r - upper_r,
lower_r - (C x)_r)`` (NaN for a NaN): how far a plan x leaves the bounds of rows C x, the
optimality re-check of a QP whose bounds were already formed for its solver.

``max_products_into(out, X, D, absolute=False)`` writes ``max_f D[:, f] . X[p]`` (or of its
absolute value) for each row p of X: the gauge of many points against a polytope with
thousands of facets, without storing the products.

``max_abs_difference(D, x, y)`` returns ``max_f |D[f] . (x - y)|`` (NaN for a NaN): the
gauge of x - y against a symmetric polytope whose scaled facet normals are the rows of D.

``limit_command(out, lower, upper, previous, step, tolerance)`` is the last line of a
controller step: -1 (nothing changed) if any entry of ``out`` is not finite; else it clips
the command ``out[:m]`` into ``[max(lower, previous - step), min(upper, previous + step)]``,
stores the result in ``previous`` and returns how many entries moved by more than
``tolerance``.

If the extension was not built (no C compiler at install time), the NumPy versions below
are used; both are tested to agree. :data:`NATIVE` says which is active.
"""

from __future__ import annotations

import numpy as np

from ._checks import FloatArray

__all__ = [
    "NATIVE", "affine_into", "affine_into_numpy", "limit_command", "limit_command_numpy",
    "max_abs_difference", "max_abs_difference_numpy",
    "max_affine", "max_affine_numpy",
    "max_bound_violation", "max_bound_violation_numpy",
    "max_products_into", "max_products_into_numpy",
]


def affine_into_numpy(out: FloatArray, matrix: FloatArray, base: FloatArray,
                      *vectors: FloatArray) -> None:
    """out = base + matrix @ concat(vectors), in NumPy."""
    np.add(base, matrix @ np.concatenate(vectors), out=out)


def max_affine_numpy(matrix: FloatArray, base: FloatArray, *vectors: FloatArray) -> float:
    """max of base + matrix @ concat(vectors); NaN if any entry is NaN, in NumPy."""
    values = base + matrix @ np.concatenate(vectors)
    return float(values[values.argmax()])  # argmax stops at the first NaN


def max_bound_violation_numpy(constraints: FloatArray, x: FloatArray, lower: FloatArray,
                              upper: FloatArray) -> float:
    """max of (C x - upper, lower - C x) over the rows; NaN if any row is NaN, in NumPy."""
    values = constraints @ x
    excess = np.concatenate([values - upper, lower - values])
    return float(excess[excess.argmax()])  # argmax stops at the first NaN


def max_products_into_numpy(out: FloatArray, points: FloatArray, directions: FloatArray,
                            absolute: bool = False) -> None:
    """out[p] = max_f directions[:, f] . points[p] (of its absolute value if ``absolute``),
    in NumPy, in chunks of points."""
    chunk = max(1, 2_000_000 // max(1, directions.shape[1]))  # bounds the temporary
    for start in range(0, points.shape[0], chunk):
        products = points[start:start + chunk] @ directions
        out[start:start + chunk] = np.max(np.abs(products) if absolute else products, axis=1)


def limit_command_numpy(out: FloatArray, lower: FloatArray, upper: FloatArray,
                        previous: FloatArray, step: FloatArray, tolerance: float) -> int:
    """The command guard (module docstring), in NumPy."""
    if not np.isfinite(out).all():
        return -1
    m = lower.size
    low = np.maximum(lower, previous - step)
    high = np.minimum(upper, previous + step)
    command = out[:m]
    moved = int(np.sum((low - command > tolerance) | (command - high > tolerance)))
    np.minimum(np.maximum(command, low), high, out=command)
    previous[:] = command
    return moved


def max_abs_difference_numpy(directions: FloatArray, x: FloatArray, y: FloatArray) -> float:
    """max_f |directions[f] . (x - y)|, in NumPy (NaN for a NaN in x - y)."""
    difference = x - y
    if np.isnan(difference).any():
        return float("nan")
    return float(np.max(np.abs(directions @ difference), initial=0.0))


try:
    from ._native.affine import (
        affine_into,
        limit_command,
        max_abs_difference,
        max_affine,
        max_bound_violation,
        max_products_into,
    )

    NATIVE = True
except ImportError:  # pragma: no cover - depends on the build
    affine_into, max_affine = affine_into_numpy, max_affine_numpy
    limit_command = limit_command_numpy
    max_abs_difference = max_abs_difference_numpy
    max_bound_violation = max_bound_violation_numpy
    max_products_into = max_products_into_numpy
    NATIVE = False
