"""Outer epsilon-approximation of the minimal robust positively invariant set.

Rakovic, Kerrigan, Kouramas, Mayne, "Invariant approximations of the minimal robust
positively invariant set", IEEE TAC 50(3), 2005. For ``x+ = A_K x + w``, w in W, with
A_K strictly stable and W a polytope containing the origin in its interior,

.. math:: F_s = \\bigoplus_{i=0}^{s-1} A_K^i W, \\qquad F(\\alpha, s) = (1-\\alpha)^{-1} F_s

is RPI whenever ``A_K^s W subseteq alpha W`` (their Theorem 1), and it lies within
epsilon (in the infinity norm) of the minimal RPI set F_inf when additionally
``alpha (1-alpha)^{-1} M(s) <= epsilon`` (their Theorem 3), where

.. math::

    \\alpha^o(s) = \\max_i h_W((A_K^s)^T f_i) / g_i \\quad (W = \\{w : f_i^T w \\le g_i\\}),
    \\qquad
    M(s) = \\max_j \\sum_{i<s} \\max(h_W((A_K^i)^T e_j), h_W(-(A_K^i)^T e_j)).

Algorithm 1 of the paper increments s until ``alpha^o(s) <= epsilon / (epsilon + M(s))``.

A flat W (empty interior, like the paper's D with d_2 = 0) has facets with g_i = 0 and
``alpha^o`` is infinite: ``A_K^s W`` leaves the plane of W. Any full-dimensional W' that
contains W gives a set RPI for W too, so W is inflated along its missing directions by
``flat_inflation`` times its largest half-width; the inflation and the extra width it
adds to the tube are reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import limits
from .._checks import FloatArray
from ..errors import ParameterError, SetComputationError
from .arguments import check_count, check_real, check_square, check_zonotope
from .zonotope import Zonotope

__all__ = [
    "MinimalRPIApproximation",
    "inflate_to_full_dimension",
    "minimal_rpi_approximation",
    "rakovic_alpha",
    "rakovic_m",
]


@dataclass(frozen=True, eq=False)
class MinimalRPIApproximation:
    """F(alpha, s) and the diagnostics of Algorithm 1.

    Attributes:
        set: F(alpha, s) as a zonotope.
        s: number of terms in the truncated sum.
        alpha: the scaling alpha^o(s) < 1.
        epsilon: the requested accuracy (infinity norm, state units).
        epsilon_bound: alpha (1-alpha)^{-1} M(s) <= epsilon, the accuracy achieved.
        m_s: M(s).
        inflation: half-width added along each missing direction of a flat W (0 if none).
        inflation_halfwidths: box half-widths of the part of the set due to the inflation
            (an upper bound on how much larger the set is than for W itself).
        disturbance_set: the (possibly inflated) W actually used.
    """

    set: Zonotope
    s: int
    alpha: float
    epsilon: float
    epsilon_bound: float
    m_s: float
    inflation: float
    inflation_halfwidths: FloatArray
    disturbance_set: Zonotope


def inflate_to_full_dimension(w: Zonotope, ratio: float) -> tuple[Zonotope, float, FloatArray]:
    """(W', delta, N): W' = W + delta * N [-1, 1]^k, N spanning the directions W lacks."""
    missing = w.missing_directions()
    if missing.shape[1] == 0:
        return w, 0.0, missing
    largest = float(np.max(w.halfwidths())) if w.order else 0.0
    if largest <= 0.0:
        raise ParameterError("the disturbance set is a single point; give it a width")
    delta = ratio * largest
    return Zonotope(w.center, np.hstack([w.generators, delta * missing])), delta, missing


def _loop_and_set(a_k: FloatArray, w: Zonotope) -> tuple[FloatArray, Zonotope]:
    """A_K as a finite square matrix and W as a zonotope of its dimension."""
    a_k = check_square(a_k, "A_K")
    return a_k, check_zonotope(w, "the disturbance set W", a_k.shape[0])


def rakovic_alpha(a_k: FloatArray, w: Zonotope, s: int) -> float:
    """alpha^o(s) = max_i h_W((A_K^s)^T f_i) / g_i, Eq. (11) of Rakovic et al. (2005)."""
    a_k, w = _loop_and_set(a_k, w)
    s = check_count(s, "s", limits.MAX_SET_ITERATIONS, "MAX_SET_ITERATIONS", low=0)
    facets, offsets = w.facets()
    power = np.linalg.matrix_power(a_k, s)
    return float(np.max(w.support(facets @ power) / offsets))


def rakovic_m(a_k: FloatArray, w: Zonotope, s: int) -> float:
    """M(s) of Eq. (13) of Rakovic et al. (2005): the box half-width of F_s."""
    a_k, w = _loop_and_set(a_k, w)
    s = check_count(s, "s", limits.MAX_SET_ITERATIONS, "MAX_SET_ITERATIONS", low=0)
    powers = [np.linalg.matrix_power(a_k, i) for i in range(s)]
    upper = sum(w.support(p) for p in powers)  # rows of A^i are (A^i)^T e_j
    lower = sum(w.support(-p) for p in powers)
    return float(np.max(np.maximum(upper, lower)))


def minimal_rpi_approximation(
    a_k: FloatArray,
    w: Zonotope,
    epsilon: float = 1e-5,
    flat_inflation: float = 1e-3,
    max_terms: int = 10_000,
) -> MinimalRPIApproximation:
    """Algorithm 1 of Rakovic et al. (2005) on a zonotope W, flat or not.

    Raises SetComputationError if rho(A_K) >= 1, the loop does not converge in
    ``max_terms`` terms, or the set would have more than
    ``rlmpc.limits.MAX_ZONOTOPE_GENERATORS`` generators (checked before it is built; the
    message gives the memory its facet form would take).
    """
    a_k, w = _loop_and_set(a_k, w)
    epsilon = check_real(epsilon, "epsilon", 0.0, low_open=True, hint="e.g. 1e-5")
    flat_inflation = check_real(flat_inflation, "flat_inflation", 0.0, low_open=True,
                                hint="e.g. 1e-3")
    max_terms = check_count(max_terms, "max_terms", limits.MAX_SET_ITERATIONS,
                            "MAX_SET_ITERATIONS", hint="e.g. the default 10,000")
    rho = float(np.max(np.abs(np.linalg.eigvals(a_k))))
    if rho >= 1.0:
        raise SetComputationError(
            f"A_K has spectral radius {rho:.6g} >= 1: no bounded invariant set exists; "
            "use a stabilising gain K"
        )
    w_full, delta, missing = inflate_to_full_dimension(w, flat_inflation)
    facets, offsets = w_full.facets()
    if np.any(offsets <= 0.0):
        raise SetComputationError(
            "the disturbance set must contain the origin in its interior (Rakovic et al. "
            f"2005); its smallest facet offset is {offsets.min():.3g}"
        )
    n = a_k.shape[0]
    center, spread = w_full.center, w_full.generators
    # The loop of Algorithm 1 over s = 1, 2, ..., evaluated BLOCK values of s at a time:
    # terms[i] = A_K^i, and for each s the sums over i < s are running (cumulative) sums,
    # added in the same order as the one-at-a-time loop.
    block = 32
    terms = [np.eye(n)]
    upper = np.zeros(n)  # sum_{i<s} h_W((A_K^i)^T e_j), the rows of A^i being (A^i)^T e_j
    lower = np.zeros(n)  # sum_{i<s} h_W(-(A_K^i)^T e_j)
    found = None
    while found is None and len(terms) - 1 < max_terms:
        first = len(terms) - 1  # the block covers s = first + 1 .. first + block
        for _ in range(block):
            terms.append(a_k @ terms[-1])
        current = np.array(terms[first : first + block])  # A^i, i = s - 1
        following = np.array(terms[first + 1 : first + block + 1])  # A^s
        shift, width = current @ center, np.abs(current @ spread).sum(axis=2)
        uppers = upper + np.cumsum(width + shift, axis=0)
        lowers = lower + np.cumsum(width - shift, axis=0)
        m_values = np.maximum(uppers, lowers).max(axis=1)
        directions = facets @ following  # (block, facets, n)
        alphas = ((directions @ center + np.abs(directions @ spread).sum(axis=2)) / offsets
                  ).max(axis=1)
        done = np.flatnonzero(alphas <= epsilon / (epsilon + m_values))
        done = done[first + done + 1 <= max_terms]
        if done.size:
            found = int(done[0])
            s, alpha, m_s = first + found + 1, float(alphas[found]), float(m_values[found])
        upper, lower = uppers[-1], lowers[-1]
    if found is None:
        raise SetComputationError(
            f"epsilon-mRPI did not converge in {max_terms} terms (alpha = {alphas[-1]:.3g}); "
            "raise epsilon or max_terms"
        )
    count = s * spread.shape[1]
    if count > limits.MAX_ZONOTOPE_GENERATORS:
        raise SetComputationError(
            f"the tube set would have {count:,} generators (s = {s:,} terms of "
            f"{spread.shape[1]} each; alpha = {alpha:.3g}), more than "
            f"{limits.MAX_ZONOTOPE_GENERATORS:,} (rlmpc.limits.MAX_ZONOTOPE_GENERATORS): its "
            f"facet form could take up to {limits.format_bytes(limits.facet_bytes(n, count))}"
            f" (estimated); A_K is barely stable (spectral radius {rho:.6g}): raise epsilon, "
            "or use a faster reference (near v_r = 0 the error model is nearly uncontrollable)"
        )
    powers = np.array(terms[:s])  # A_K^i, i < s
    scale = 1.0 / (1.0 - alpha)
    center_z = scale * (powers @ center).sum(axis=0)
    generators = scale * np.concatenate(list(powers @ spread), axis=1)
    inflation_part = (np.concatenate(list(powers @ (delta * missing)), axis=1) if delta
                      else np.zeros((n, 0)))
    return MinimalRPIApproximation(
        set=Zonotope(center_z, generators),
        s=s,
        alpha=alpha,
        epsilon=epsilon,
        epsilon_bound=alpha * scale * m_s,
        m_s=m_s,
        inflation=delta,
        inflation_halfwidths=scale * np.abs(inflation_part).sum(axis=1),
        disturbance_set=w_full,
    )
