"""Terminal set of the nominal problem and a test of recursive feasibility.

Terminal set. The maximal output admissible set (Gilbert and Tan, "Linear systems with state
and control constraints: the theory and application of maximal output admissible sets",
IEEE TAC 36(9), 1991) of the nominal system under the terminal law, ``e+ = A_K e``, inside
the region R (``e in R_e``, ``K e in R_u``),

.. math:: O_\\infty = \\{e : A_K^t e \\in R_e,\\; K A_K^t e \\in R_u,\\; t \\ge 0\\},

is finitely determined because A_K is strictly stable and R is bounded with 0 inside
(their Theorem 4.1): O_t = O_infinity for the first t* with ``O_{t*} = O_{t*+1}``, which
Algorithm 3.1 tests by one linear program per row of the step t*+1 (:func:`maximal_admissible_set`).
It is positively invariant under A_K, and K O_infinity lies in R_u.

Why the classical argument does not apply. Mayne, Seron and Rakovic ("Robust model
predictive control of constrained linear systems with bounded disturbances", Automatica 41,
2005, Proposition 2 and Theorem 1) prove recursive feasibility over FREE input sequences with
a terminal set X_f positively invariant for A_K and the Riccati terminal cost: the shifted
sequence followed by ``K e_bar_Np`` is feasible at the next step. The Laguerre plan is not
free: its shift ``eta <- A_l^T eta`` keeps it a Laguerre plan, but the input it appends at
the end of the horizon is ``L_Np eta``, not ``K e_bar_Np`` (and no finitely determined
terminal set exists for that tail: it runs the open-loop A, whose rotation modes are only
neutrally stable). A pre-stabilised plan ``u_j = K e_j + L_j eta`` would make the shift
exact, but the applied nominal input is ``u_bar_0 = L_0 eta`` in this package's step (Python
and C), so the QP keeps its parametrisation and gets rows instead.

What is proved instead (:func:`invariant_feasible_set`). Let P be the QP's polytope in
(e, eta): its rows (e_bar_j in R_e, u_bar_j in R_u, e_bar_Np in O_infinity) and e in R_e.
A polytope C of nominal errors is computed with

.. math:: C \\subseteq \\mathrm{proj}_e \\{(e, \\eta) \\in P : A e + B L_0 \\eta \\in C\\},

and the QP gets the rows ``e_bar_1 = A e_bar + B L_0 eta in C``. Then, with the nominal
propagated as ``e_bar+ = A e_bar + B L_0 eta`` (Eq. 15):

    Theorem. If the QP (with the rows on e_bar_1) is feasible at e_bar(0) and every step
    applies a plan feasible for it (whichever: optimal or not), the QP is feasible at every
    e_bar(k), and e_bar(k) in R_e, u_bar(k) in R_u for all k.

The controller applies the optimal plan, or the shifted plan only after it passed the QP's
own feasibility check; the statement is for plans that satisfy the rows exactly (the QP
solver's primal tolerance, 1e-9, is outside it).

Proof: a feasible (e_bar, eta) gives e_bar+ = e_bar_1 in C, and every point of C is a
feasible initial state by the inclusion above. The inclusion itself is certified at the
vertices of C: each vertex v has a witness eta_v, (v, eta_v) in P and A v + B L_0 eta_v in C,
checked by multiplying the rows out (the residual is reported); a point of C is a convex
combination of vertices, and the same combination of witnesses satisfies every (linear) row.
C is the limit of C_0 = proj P, C_{i+1} = proj(P with e_1 in C_i), each projection computed
by support functions (:func:`support_hull`); the iteration stops at the first C_i whose
vertices all have witnesses. Not proved: convergence of the nominal to 0 (the cost-decrease
argument needs the shifted candidate, which is infeasible at most vertices: see
:func:`recursive_feasibility`'s ``shifted_feasible``).

:func:`recursive_feasibility` tests the same condition directly on vertices of the QP's
feasible polytope found by LPs in random directions (a sampled check, used by the tests to
confirm the theorem and to show that without the rows on e_bar_1 it fails).

Along a trajectory the nominal model changes with the sample, so the terminal set is robust
over the speed envelope instead (:mod:`rlmpc.sets.robust_terminal`), and recursive
feasibility rests on its invariance under the emergency law rather than on witnesses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.spatial

from .. import limits
from .._checks import FloatArray, as_matrix, show
from ..errors import ParameterError, SetComputationError, ShapeError
from .arguments import (
    check_box,
    check_count,
    check_feasible_set_size,
    check_real,
    check_square,
    check_stable,
)

__all__ = ["FeasibilityReport", "InvariantFeasibleSet", "LinearProgramBudget", "TerminalSet",
           "invariant_feasible_set", "maximal_admissible_set", "recursive_feasibility",
           "support_hull"]


@dataclass(frozen=True, eq=False)
class TerminalSet:
    """``{e : normals @ e <= offsets}`` = O_infinity, determined at step ``t_star``.

    Attributes:
        normals, offsets: the non-redundant rows.
        t_star: Gilbert and Tan's determinedness index.
        rows_generated: rows of O_{t*} before redundant ones were removed.
        max_violation: the certificate, recomputed on the final rows: the largest
            ``max_{e in O} F_i A_K e - g_i`` over the rows, and of the rows of R_e and R_u
            over O (<= 0: A_K O subseteq O subseteq R, up to the LPs' tolerance).
    """

    normals: FloatArray
    offsets: FloatArray
    t_star: int
    rows_generated: int
    max_violation: float = float("nan")

    @property
    def size(self) -> int:
        return int(self.offsets.size)

    def contains(self, e: FloatArray, tol: float = 1e-9) -> bool:
        return bool(np.all(self.normals @ e <= self.offsets + tol))

    def as_dict(self) -> dict[str, object]:
        return {"rows": self.size, "t_star": self.t_star, "rows_generated": self.rows_generated,
                "invariance_max_violation": self.max_violation,
                "method": "maximal output admissible set (Gilbert and Tan 1991), A_K O in O "
                          "and O in R checked by one LP per row"}


def _lp_max(c: FloatArray, a: FloatArray, b: FloatArray) -> float:
    result = scipy.optimize.linprog(-c, A_ub=a, b_ub=b, bounds=[(None, None)] * c.size,
                                    method="highs")
    if result.status != 0:
        raise SetComputationError(f"a linear program of the terminal set failed: {result.message}")
    return float(-result.fun)


def maximal_admissible_set(closed_loop: FloatArray, gain: FloatArray,
                           error_box: tuple[FloatArray, FloatArray],
                           input_box: tuple[FloatArray, FloatArray],
                           max_steps: int = 500, tolerance: float = 1e-9) -> TerminalSet:
    """O_infinity of Gilbert and Tan (1991), Algorithm 3.1 (module docstring).

    Raises ParameterError (before any LP) for a non-finite or misshapen argument, and
    SetComputationError if A_K is not strictly stable (O_infinity is then not finitely
    determined), 0 is not inside R, or ``max_steps`` steps do not determine it.
    """
    closed_loop = check_square(closed_loop, "closed_loop A_K")
    n = closed_loop.shape[0]
    gain = as_matrix(gain, "gain K", (-1, n))
    error_box = check_box(error_box, "error_box", n)
    input_box = check_box(input_box, "input_box", gain.shape[0])
    max_steps = check_count(max_steps, "max_steps", limits.MAX_SET_ITERATIONS,
                            "MAX_SET_ITERATIONS", hint="e.g. the default 500")
    tolerance = check_real(tolerance, "tolerance", 0.0, hint="e.g. the default 1e-9")
    check_stable(closed_loop, "the maximal admissible set")
    output = np.vstack([np.eye(n), -np.eye(n), gain, -gain])
    bound = np.concatenate([error_box[1], -error_box[0], input_box[1], -input_box[0]])
    if np.any(bound <= 0.0):
        raise SetComputationError(
            "the terminal set needs the region to hold e = 0, u = 0 in its interior")
    rows, offsets = [output], [bound]
    power = np.eye(n)
    for t in range(1, max_steps + 1):
        power = closed_loop @ power
        candidate = output @ power
        a, b = np.vstack(rows), np.concatenate(offsets)
        redundant = all(_lp_max(row, a, b) <= level + tolerance
                        for row, level in zip(candidate, bound, strict=True))
        if redundant:
            # remove the redundant rows of O_{t*}: a row is redundant if the others bound it
            keep = np.ones(a.shape[0], dtype=bool)
            for i in range(a.shape[0]):
                keep[i] = False
                if _lp_max(a[i], a[keep], b[keep]) > b[i] + tolerance:
                    keep[i] = True
            normals, levels = a[keep], b[keep]
            worst = max(max(_lp_max(row @ closed_loop, normals, levels) - level
                            for row, level in zip(normals, levels, strict=True)),
                        max(_lp_max(row, normals, levels) - level
                            for row, level in zip(output, bound, strict=True)))
            return TerminalSet(normals, levels, t - 1, a.shape[0], float(worst))
        rows.append(candidate)
        offsets.append(bound)
    raise SetComputationError(
        f"the maximal output admissible set was not determined in {max_steps} steps")


@dataclass(frozen=True)
class FeasibilityReport:
    """Result of :func:`recursive_feasibility`.

    Attributes:
        vertices: vertices of P tested (distinct pairs (e_bar, eta)).
        successors_feasible: how many had a feasible successor initial state.
        shifted_feasible: how many had the shifted plan feasible at the successor.
        worst_violation: the largest constraint violation of the best plan found at a
            successor (<= 0 when every successor is feasible).
    """

    vertices: int
    successors_feasible: int
    shifted_feasible: int
    worst_violation: float

    @property
    def holds(self) -> bool:
        return self.successors_feasible == self.vertices


def _rows(qp: object, error_box: tuple[FloatArray, FloatArray], a: FloatArray,
          b: FloatArray, first: FloatArray) -> tuple[FloatArray, FloatArray]:
    """P = {(e, eta) : lower <= C eta + S e <= upper, e in R_e} as ``G [e; eta] <= g``, once
    the QP and the model are checked and P's size is within
    ``rlmpc.limits.MAX_FEASIBLE_SET_ENTRIES`` (before any LP is solved)."""
    arrays = [getattr(qp, name, None) for name in ("constraints", "offset", "lower", "upper")]
    if not all(isinstance(x, np.ndarray) for x in arrays):
        raise ParameterError(f"qp must be a CondensedQP (constraints, offset, lower, upper), "
                             f"got {show(qp)}; pass the controller's planner QP")
    c, s, lower, upper = arrays
    if c.ndim != 2 or s.ndim != 2 or s.shape[0] != c.shape[0] or lower.shape != (
            c.shape[0],) or upper.shape != (c.shape[0],):
        raise ShapeError(f"qp's rows disagree: constraints {c.shape}, offset {s.shape}, "
                         f"lower {lower.shape}, upper {upper.shape}")
    n, size = s.shape[1], c.shape[1]
    check_feasible_set_size(c.shape[0], size, n, f"the QP of {c.shape[0]:,} rows and {size} "
                            "variables", "use a shorter horizon or lower Laguerre orders "
                            "(the paper's Np = 15, N = [2, 2])")
    check_square(a, "A", n)
    as_matrix(b, "B", (n, -1))
    as_matrix(first, "first (L_0)", (np.shape(b)[1] if np.ndim(b) == 2 else -1, size))
    error_box = check_box(error_box, "error_box", n)
    block = np.hstack([s, c])
    eye = np.hstack([np.eye(n), np.zeros((n, c.shape[1]))])
    g_matrix = np.vstack([block, -block, eye, -eye])
    g_vector = np.concatenate([upper, -lower, error_box[1], -error_box[0]])
    return g_matrix, g_vector


def _least_violation(g_matrix: FloatArray, g_vector: FloatArray, e: FloatArray,
                     n: int) -> tuple[float, FloatArray]:
    """min over eta of the largest violation of P's rows at e (an LP with a slack t)."""
    size = g_matrix.shape[1] - n
    a = np.hstack([g_matrix[:, n:], -np.ones((g_matrix.shape[0], 1))])
    b = g_vector - g_matrix[:, :n] @ e
    cost = np.zeros(size + 1)
    cost[-1] = 1.0
    result = scipy.optimize.linprog(cost, A_ub=a, b_ub=b, bounds=[(None, None)] * (size + 1),
                                    method="highs")
    if result.status != 0:
        raise SetComputationError(f"feasibility LP failed: {result.message}")
    return float(result.x[-1]), result.x[:-1]


def recursive_feasibility(qp: object, a: FloatArray, b: FloatArray, first: FloatArray,
                          shift: FloatArray, error_box: tuple[FloatArray, FloatArray],
                          directions: int = 200, seed: int = 0,
                          tolerance: float = 1e-9) -> FeasibilityReport:
    """Test the condition of the module docstring on vertices of P.

    ``qp`` is a CondensedQP without input-step rows (its ``constraints``, ``offset``,
    ``lower``, ``upper``), (a, b) the nominal model, ``first`` the map eta -> u_0 and
    ``shift`` A_l^T. Each vertex maximises a random direction over P.
    """
    g_matrix, g_vector = _rows(qp, error_box, a, b, first)
    n = a.shape[0]
    as_matrix(shift, "shift (A_l^T)", (g_matrix.shape[1] - n, g_matrix.shape[1] - n))
    directions = check_count(directions, "directions", limits.MAX_SET_ITERATIONS,
                             "MAX_SET_ITERATIONS", hint="e.g. the default 200")
    tolerance = check_real(tolerance, "tolerance", 0.0, hint="e.g. the default 1e-9")
    rng = np.random.default_rng(seed)
    seen: list[FloatArray] = []
    feasible = shifted = 0
    worst = -np.inf
    for _ in range(directions):
        c = rng.normal(size=g_matrix.shape[1])
        result = scipy.optimize.linprog(-c, A_ub=g_matrix, b_ub=g_vector,
                                        bounds=[(None, None)] * c.size, method="highs")
        if result.status != 0:
            raise SetComputationError(f"vertex LP failed: {result.message}")
        x = result.x
        if any(np.allclose(x, other, atol=1e-9) for other in seen):
            continue
        seen.append(x)
        e, eta = x[:n], x[n:]
        successor = a @ e + b @ (first @ eta)
        violation, _ = _least_violation(g_matrix, g_vector, successor, n)
        worst = max(worst, violation)
        feasible += violation <= tolerance
        candidate = np.concatenate([successor, shift @ eta])
        shifted += bool(np.max(g_matrix @ candidate - g_vector) <= tolerance)
    return FeasibilityReport(len(seen), feasible, shifted, float(worst))


# --- an invariant feasible set: recursive feasibility of the Laguerre QP, proved ----------


@dataclass(frozen=True, eq=False)
class InvariantFeasibleSet:
    """A polytope C of nominal errors for which the QP P (rows ``G [e; eta] <= g``) with the
    extra rows ``e_1 = A e + B L_0 eta in C`` is feasible at every point of C.

    Attributes:
        normals, offsets: C = ``{e : normals @ e <= offsets}`` (the facets of its hull).
        vertices: C's vertices, (V, n).
        witnesses: for each vertex v an eta with (v, eta) in P and A v + B L_0 eta in C.
        residual: the largest row violation of the witnesses, computed by multiplying the
            rows out (<= 0, or a rounding-sized positive number: the certificate).
        iterations: projections computed.
    """

    normals: FloatArray
    offsets: FloatArray
    vertices: FloatArray
    witnesses: FloatArray
    residual: float
    iterations: int

    @property
    def size(self) -> int:
        return int(self.offsets.size)

    def contains(self, e: FloatArray, tol: float = 1e-9) -> bool:
        return bool(np.all(self.normals @ e <= self.offsets + tol))

    def as_dict(self) -> dict[str, object]:
        return {"rows": self.size, "vertices": int(self.vertices.shape[0]),
                "witness_residual": self.residual, "iterations": self.iterations,
                "method": "C = projection of the QP's polytope with e_1 in C, one witness "
                          "plan per vertex of C (convexity covers the rest)"}


class LinearProgramBudget:
    """At most ``limit`` linear programs for one computation: :meth:`spend` counts one and
    raises SetComputationError past the limit, naming ``what`` and ``fix``. It bounds the
    time of an iteration whose number of rounds is not known in advance."""

    def __init__(self, limit: int, what: str, fix: str) -> None:
        self.limit, self.what, self.fix, self.used = limit, what, fix, 0

    def spend(self) -> None:
        self.used += 1
        if self.used > self.limit:
            raise SetComputationError(
                f"{self.what} did not settle within {self.limit:,} linear programs "
                f"(rlmpc.limits.MAX_FEASIBLE_SET_LPS); {self.fix}")


def support_hull(g_matrix: FloatArray, g_vector: FloatArray, n: int,
                 tolerance: float = 1e-7, seed: int = 0,
                 max_rounds: int = 200, budget: LinearProgramBudget | None = None
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The projection onto its first ``n`` coordinates of ``{x : G x <= g}`` (bounded), as
    (vertices, normals, offsets), by support functions: the hull of LP maximisers in a few
    directions, refined by maximising along each hull facet's normal until no facet moves
    out by more than ``tolerance``. Every vertex is the projection of a point of the
    polytope (an LP solution), so the hull is inside the projection and within
    ``tolerance`` of it along every facet normal. Each LP is counted against ``budget``
    if given."""
    size = g_matrix.shape[1]

    def argmax(direction: FloatArray) -> tuple[float, FloatArray]:
        if budget is not None:
            budget.spend()
        c = np.concatenate([direction, np.zeros(size - n)])
        result = scipy.optimize.linprog(-c, A_ub=g_matrix, b_ub=g_vector,
                                        bounds=[(None, None)] * size, method="highs")
        if result.status != 0:
            raise SetComputationError(f"a projection LP failed: {result.message}")
        return float(-result.fun), result.x[:n]

    rng = np.random.default_rng(seed)
    directions = [sign * np.eye(n)[i] for i in range(n) for sign in (1.0, -1.0)]
    directions += list(rng.normal(size=(4 * n * n, n)))
    points = [argmax(d)[1] for d in directions]
    settled: set[tuple[float, ...]] = set()
    for _ in range(max_rounds):
        hull = scipy.spatial.ConvexHull(np.array(points))
        moved = False
        for equation in hull.equations:
            key = tuple(np.round(equation, 9))
            if key in settled:
                continue
            value, point = argmax(equation[:n])
            if value > -equation[n] + tolerance:
                points.append(point)
                moved = True
            else:
                settled.add(key)
        if not moved:
            # qhull splits a facet into triangles: keep one row of each (equal to rounding)
            _, first = np.unique(np.round(hull.equations, 10), axis=0, return_index=True)
            equations = hull.equations[np.sort(first)]
            return hull.points[hull.vertices], equations[:, :n], -equations[:, n]
    raise SetComputationError(f"the projection did not settle in {max_rounds} rounds")


def _witness(g_matrix: FloatArray, g_vector: FloatArray, e: FloatArray,
             n: int, budget: LinearProgramBudget) -> FloatArray:
    budget.spend()
    return _least_violation(g_matrix, g_vector, e, n)[1]


def invariant_feasible_set(qp: object, a: FloatArray, b: FloatArray, first: FloatArray,
                           error_box: tuple[FloatArray, FloatArray],
                           max_iterations: int = 20, tolerance: float = 1e-7
                           ) -> InvariantFeasibleSet:
    """C with ``C subseteq proj{(e, eta) in P : A e + B L_0 eta in C}`` (class docstring).

    P is the QP's polytope with e in R_e (``qp`` a CondensedQP without input-step rows,
    ``first`` = L_0, the map eta -> u_0). C_0 = proj P, C_{i+1} = proj(P and e_1 in C_i)
    (each a :func:`support_hull`), until every vertex of C_i has a witness eta: then C_i is
    the set, and the QP with the rows ``e_1 in C_i`` is recursively feasible (module
    docstring).

    Its time is bounded twice (rlmpc.limits): each LP holds at most
    MAX_FEASIBLE_SET_ENTRIES entries (refused with a ParameterError before any LP, as is a
    misshapen argument), and the whole computation solves at most MAX_FEASIBLE_SET_LPS of
    them (SetComputationError once they are spent: the projections' count is not known in
    advance). SetComputationError also if no C_i passes in ``max_iterations`` projections.
    """
    g_matrix, g_vector = _rows(qp, error_box, a, b, first)
    n = a.shape[0]
    max_iterations = check_count(max_iterations, "max_iterations", limits.MAX_SET_ITERATIONS,
                                 "MAX_SET_ITERATIONS", hint="e.g. the default 20")
    tolerance = check_real(tolerance, "tolerance", 0.0, low_open=True,
                           hint="e.g. the default 1e-7")
    successor = np.hstack([a, b @ first])
    budget = LinearProgramBudget(
        limits.MAX_FEASIBLE_SET_LPS, f"the invariant feasible set of the QP of "
        f"{g_matrix.shape[0] // 2 - n:,} rows and {g_matrix.shape[1] - n} variables",
        "use a shorter horizon or other Laguerre orders (the paper's Np = 15, N = [2, 2] "
        "takes about 600)")
    vertices, normals, offsets = support_hull(g_matrix, g_vector, n, tolerance, budget=budget)
    worst = np.inf
    for iteration in range(1, max_iterations + 1):
        rows = np.vstack([g_matrix, normals @ successor])
        levels = np.concatenate([g_vector, offsets])
        witnesses = np.array([_witness(rows, levels, v, n, budget) for v in vertices])
        points = np.hstack([vertices, witnesses])
        worst = float(np.max(points @ rows.T - levels))
        if worst <= 1e-12:
            return InvariantFeasibleSet(normals, offsets, vertices, witnesses, worst,
                                        iteration)
        vertices, normals, offsets = support_hull(rows, levels, n, tolerance, budget=budget)
    raise SetComputationError(
        f"no invariant feasible set of the QP was found in {max_iterations} projections "
        f"(worst witness violation {worst:.3g})")
