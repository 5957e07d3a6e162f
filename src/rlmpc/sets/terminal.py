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

Theorem relied on (Mayne, Seron and Rakovic, "Robust model predictive control of constrained
linear systems with bounded disturbances", Automatica 41, 2005, Proposition 2 and
Theorem 1): with a terminal set X_f positively invariant for A_K inside the tightened
sets and the terminal cost P of the Riccati equation, the nominal problem over FREE input
sequences is recursively feasible, since the shifted sequence followed by ``K e_bar_Np`` is
feasible at the next step. The Laguerre plan is not free: its shift ``eta <- A_l^T eta``
keeps it a Laguerre plan, but the input it appends at the end of the horizon is
``L_Np eta``, not ``K e_bar_Np``, so the MSR argument does not carry over (and no
finitely determined terminal set exists for the shifted Laguerre tail: it runs the open-loop
A, whose rotation modes are only neutrally stable). What this package states instead, for
the Laguerre QP with the terminal rows ``e_bar_Np in O_infinity``:

    Recursive feasibility holds iff, for every feasible pair (e_bar, eta) of the QP (the
    polytope P), the successor ``A e_bar + B L_0 eta`` is again a feasible initial state.

The successors form the linear image of P and the feasible initial states the projection of
P, both convex, so it suffices to check the vertices of P. :func:`recursive_feasibility`
tests it on vertices of P found by linear programs in many random directions (and on their
successors' successors), and reports whether the shifted candidate was itself feasible at
each; it is a sampled check of a finite condition, not a proof over all vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from .._checks import FloatArray
from ..errors import SetComputationError

__all__ = ["FeasibilityReport", "TerminalSet", "maximal_admissible_set",
           "recursive_feasibility"]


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
    """O_infinity of Gilbert and Tan (1991), Algorithm 3.1 (module docstring)."""
    n = closed_loop.shape[0]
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


def _rows(qp: object, error_box: tuple[FloatArray, FloatArray]) -> tuple[FloatArray, FloatArray]:
    """P = {(e, eta) : lower <= C eta + S e <= upper, e in R_e} as ``G [e; eta] <= g``."""
    c, s = qp.constraints, qp.offset  # type: ignore[attr-defined]
    lower, upper = qp.lower, qp.upper  # type: ignore[attr-defined]
    n = s.shape[1]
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
    g_matrix, g_vector = _rows(qp, error_box)
    n = a.shape[0]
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
