"""A terminal set of the nominal that is invariant for every model of a speed envelope.

Along a trajectory the nominal under the tube's gain K obeys ``e+ = A_K(k) e`` with
``A_K(k) = A(k) + B(k) K``, and every such closed loop lies in the entrywise interval
``A_mid +- A_rad`` of the envelope (:meth:`rlmpc.model.interval_model.IntervalModel.closed_loop`).
This module computes a polytope ``O = {e : G e <= g}`` with

.. math:: A O \\subseteq O \\;\\; \\forall A \\in [A_{mid} - A_{rad}, A_{mid} + A_{rad}],
          \\qquad O \\subseteq R_e, \\qquad K O \\subseteq R_u,

i.e. robustly positively invariant under the terminal law ``u = K e`` inside the region R
(a box of errors and one of inputs).

Method (Gilbert and Tan 1991, Algorithm 3.1, with the interval handled as the envelope tube's
certificate handles it, :mod:`rlmpc.control.envelope`). For x in a set with bounding box
half-widths r (``|x_j| <= r_j``) and A in the interval,

.. math:: G_i A x = G_i A_{mid} x + G_i (A - A_{mid}) x
          \\le G_i A_{mid} x + |G_i| A_{rad} r,

so with ``O_0 = {e in R_e : K e in R_u}`` the iteration

.. math:: O_{j+1} = O_j \\cap \\{x : G_i A_{mid} x \\le g_i - |G_i| A_{rad} r(O_j)
          - \\delta\\ \\text{for every row } i \\text{ of } O_j\\}

(r(O_j) by linear programs, ``delta`` a small margin) gives decreasing polytopes; it stops
at the first j whose new rows are all redundant (one LP each), and then ``O = O_j`` satisfies
the certificate

.. math:: \\max_{x \\in O} G_i A_{mid} x + |G_i| A_{rad} r(O) \\le g_i \\quad \\forall i,

which implies ``G_i A x <= g_i`` for every A of the interval and x in O: robust invariance.
It is recomputed on the final rows twice: by one LP per row, and exactly on O's vertices
(enumerated by :class:`scipy.spatial.HalfspaceIntersection`; a linear function's maximum over
a polytope is attained at a vertex). The LPs run in coordinates scaled by R's half-widths (rows
normalised to ``g_i = 1``), so their tolerances are relative to the set's size.

What it is for (the theorem in :mod:`rlmpc.control.nonlinear_tube`): the trajectory QP
carries O's rows on its first predicted nominal state, and the controller's emergency law is
``u_bar = K e_bar``, unsaturated on O; so whichever plan the controller applies, a nominal
that starts in O stays in O, inside R, for every sample of a reference in the envelope.
That is recursive feasibility of the controller without a terminal constraint inside the
Laguerre span: the continuation that certifies it is the law K, applied outside the QP.

O is empty when the interval is too wide for the terminal law to contract a box around 0
(the offsets ``|G_i| A_rad r`` eat the levels), and it may fail to be finitely determined
within the iteration bound: both are a one-line
:class:`~rlmpc.errors.SetComputationError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.spatial

from .. import limits
from .._checks import FloatArray, as_matrix
from ..errors import ParameterError, SetComputationError
from .arguments import check_box, check_count, check_square, check_stable

__all__ = ["VERTEX_ROUNDING", "RobustTerminalSet", "robust_admissible_set"]

MARGIN = 1e-6  # delta, in units of R's half-widths: the certificate's strict margin
TOLERANCE = 1e-9  # redundancy of a row, in the same units
VERTEX_ROUNDING = 1e-12  # relative: how far enumerated vertices may cross a side by rounding


@dataclass(frozen=True, eq=False)
class RobustTerminalSet:
    """``O = {e : normals @ e <= offsets}``, robustly invariant over an interval of closed loops.

    Attributes:
        normals, offsets: the non-redundant rows (in e's units: m, m, rad).
        vertices: O's vertices, (V, 3).
        reach: r(O), the half-widths of O's bounding box (``max_{e in O} |e_j|``).
        iterations: pre-set iterations until the new rows were redundant.
        certificate: ``max_i [max_{x in O} G_i A_mid x + |G_i| A_rad r(O) - g_i] / g_i`` by
            LP (< 0: robustly invariant), relative to each row's level.
        vertex_certificate: the same maximum evaluated exactly on the vertices.
        region_violation: the largest ``row(R_e or R_u) - bound`` over O's vertices,
            relative to the bound. O lies in R_e and K O in R_u by construction (O's rows
            contain R's or rows that imply them); the enumerated vertices carry rounding, so
            a few ulps above 0 (up to :data:`VERTEX_ROUNDING`) are rounding, not a failure.
    """

    normals: FloatArray
    offsets: FloatArray
    vertices: FloatArray
    reach: FloatArray
    iterations: int
    certificate: float
    vertex_certificate: float
    region_violation: float

    @property
    def size(self) -> int:
        return int(self.offsets.size)

    @property
    def certified(self) -> bool:
        return self.certificate <= 0.0 and self.vertex_certificate <= 0.0 and (
            self.region_violation <= VERTEX_ROUNDING)

    def contains(self, e: FloatArray, tol: float = 1e-12) -> bool:
        """Whether ``G e <= g (1 + tol)`` (a relative tolerance; 0 for the exact test)."""
        return bool(np.all(self.normals @ e <= self.offsets * (1.0 + tol)))

    def halfwidths(self) -> FloatArray:
        return self.reach.copy()

    def as_dict(self) -> dict[str, object]:
        return {"rows": self.size, "vertices": int(self.vertices.shape[0]),
                "halfwidths": self.reach.tolist(), "iterations": self.iterations,
                "invariance_certificate": self.certificate,
                "vertex_certificate": self.vertex_certificate,
                "region_violation": self.region_violation, "certified": self.certified,
                "normals": self.normals.tolist(), "offsets": self.offsets.tolist(),
                "method": "robust pre-set iteration over the envelope's interval of A + B K "
                          "(Gilbert and Tan 1991 with max G A_mid x + |G| A_rad r(O) <= g), "
                          "certified by one LP per row and on O's vertices"}


def _lp_max(c: FloatArray, a: FloatArray, b: FloatArray) -> float:
    """max c x over {a x <= b} and |x_j| <= 2 (O lies in the unit box of the scaled
    coordinates, so the bound is active only on a row set that has lost a side of R_e, in
    :func:`_prune`); raises the empty-set error when infeasible."""
    result = scipy.optimize.linprog(-c, A_ub=a, b_ub=b, bounds=[(-2.0, 2.0)] * c.size,
                                    method="highs")
    if result.status == 2:
        raise SetComputationError(
            "the robust terminal set O is empty: the envelope's interval of A + B K is too wide "
            "for the terminal law to keep a box around 0 invariant; use a narrower envelope "
            "(a slower or gentler reference), a smaller region or gentler gains")
    if result.status != 0:
        raise SetComputationError(f"a linear program of the robust terminal set failed: "
                                  f"{result.message}")
    return float(-result.fun)


def _reach(a: FloatArray, b: FloatArray) -> FloatArray:
    n = a.shape[1]
    return np.array([max(_lp_max(sign * np.eye(n)[j], a, b) for sign in (1.0, -1.0))
                     for j in range(n)])


def _prune(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The rows of {a x <= b} that the others do not imply (one LP per row)."""
    keep = np.ones(a.shape[0], dtype=bool)
    for i in range(a.shape[0]):
        keep[i] = False
        if _lp_max(a[i], a[keep], b[keep]) > b[i] + TOLERANCE:
            keep[i] = True
    return a[keep], b[keep]


def _vertices(a: FloatArray, b: FloatArray) -> FloatArray:
    """Vertices of the bounded polytope {a x <= b} with 0 in its interior."""
    halfspaces = np.hstack([a, -b[:, np.newaxis]])
    return scipy.spatial.HalfspaceIntersection(halfspaces, np.zeros(a.shape[1])).intersections


def robust_admissible_set(closed_loop_mid: FloatArray, closed_loop_radius: FloatArray,
                          gain: FloatArray, error_box: tuple[FloatArray, FloatArray],
                          input_box: tuple[FloatArray, FloatArray],
                          max_iterations: int = 200) -> RobustTerminalSet:
    """O of the module docstring for the interval ``closed_loop_mid +- closed_loop_radius``
    of A + B K (``gain`` = K), the error box R_e and the input box R_u (each (lower, upper)).

    Raises ParameterError (one line, before any LP) for an argument that is not finite, of
    the wrong shape, or a radius with a negative entry (an interval's radius is >= 0: a
    negative one would certify a set for an empty interval, a NaN one nothing at all); and
    SetComputationError (one line) if 0 is not inside R, O is empty, or the iteration is not
    finitely determined within ``max_iterations``.
    """
    a_mid = check_square(closed_loop_mid, "closed_loop_mid")
    n = a_mid.shape[0]
    a_rad = check_square(closed_loop_radius, "closed_loop_radius", n)
    if np.any(a_rad < 0.0):
        i, j = np.unravel_index(int(np.argmin(a_rad)), a_rad.shape)
        raise ParameterError(
            f"closed_loop_radius must be >= 0 entrywise (the radius of an interval of A + B K),"
            f" got {a_rad[i, j]:.6g} at ({i}, {j}); pass the IntervalModel's closed_loop(K)")
    k = as_matrix(gain, "gain K", (-1, n))
    e_lo, e_hi = check_box(error_box, "error_box", n)
    u_lo, u_hi = check_box(input_box, "input_box", k.shape[0])
    max_iterations = check_count(max_iterations, "max_iterations", limits.MAX_SET_ITERATIONS,
                                 "MAX_SET_ITERATIONS", hint="e.g. the default 200")
    check_stable(a_mid, "the robust terminal set O (A_mid is a model of the interval)")
    if np.any(e_lo >= 0.0) or np.any(e_hi <= 0.0) or np.any(u_lo >= 0.0) or np.any(u_hi <= 0.0):
        raise SetComputationError(
            f"the robust terminal set O needs e = 0, u = 0 inside the region, got e_bar in "
            f"[{e_lo.tolist()}, {e_hi.tolist()}], u_bar in [{u_lo.tolist()}, {u_hi.tolist()}]; "
            "give a region (and tightened input boxes) around 0")
    # s = x / h: the set in units of R_e's half-widths, rows normalised to level 1
    h = np.maximum(e_hi, -e_lo)
    scale = np.diag(h)
    mid, rad = a_mid @ scale / h[:, np.newaxis], a_rad @ scale / h[:, np.newaxis]
    outputs = np.vstack([np.eye(n) * (h / e_hi)[:, np.newaxis],
                         -np.eye(n) * (h / -e_lo)[:, np.newaxis],
                         (k @ scale) / u_hi[:, np.newaxis], -(k @ scale) / -u_lo[:, np.newaxis]])
    rows, levels = _prune(outputs, np.ones(outputs.shape[0]))
    for iteration in range(1, max_iterations + 1):
        reach = _reach(rows, levels)
        candidates = rows @ mid
        bounds = levels - np.abs(rows) @ rad @ reach - MARGIN
        values = np.array([_lp_max(c, rows, levels) for c in candidates])
        new = values > bounds + TOLERANCE
        if not np.any(new):
            break
        rows, levels = _prune(np.vstack([rows, candidates[new]]),
                              np.concatenate([levels, bounds[new]]))
        norms = levels.copy()
        if np.any(norms <= 0.0):
            raise SetComputationError(
                "the robust terminal set O is empty: a row of the pre-set excludes e = 0 "
                "(the envelope's interval of A + B K is too wide for the terminal law); use "
                "a narrower envelope, a smaller region or gentler gains")
        rows, levels = rows / norms[:, np.newaxis], np.ones(levels.size)
    else:
        raise SetComputationError(
            f"the robust terminal set O was not finitely determined in {max_iterations} "
            f"pre-set iterations ({rows.shape[0]} rows); use a narrower envelope or gentler gains")
    # the certificate on the final rows: by LP, then exactly on the vertices
    reach = _reach(rows, levels)
    offsets = np.abs(rows) @ rad @ reach
    by_lp = max(_lp_max(row @ mid, rows, levels) + offset - level
                for row, offset, level in zip(rows, offsets, levels, strict=True))
    vertices = _vertices(rows, levels)
    vertex_reach = np.max(np.abs(vertices), axis=0)
    by_vertex = float(np.max(vertices @ (rows @ mid).T + np.abs(rows) @ rad @ vertex_reach
                             - levels))
    region = float(np.max(vertices @ outputs.T - 1.0))
    normals = rows / h[np.newaxis, :]  # G s <= 1 with s = x / h: (G / h) x <= 1
    return RobustTerminalSet(normals, levels.copy(), vertices * h, vertex_reach * h, iteration,
                             float(by_lp), by_vertex, region)
