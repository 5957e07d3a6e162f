"""Tube design for robust LMPC (paper Eqs. 13-18), offline.

With ``u = u_bar + K (e - e_bar)`` (Eq. 14) and the nominal system
``e_bar+ = A e_bar + B u_bar`` (Eq. 15), the deviation ``y = e - e_bar`` (Eq. 18) obeys
``y+ = A_K y + d`` (Eq. 17), ``A_K = A + B K``. If Z is robust positively invariant,
``A_K Z + D subseteq Z``, and ``y(0) = 0 in Z``, then ``e(k) in e_bar(k) + Z`` for every
disturbance sequence in D (the Proposition of Sec. IV). The nominal plan is then kept in the
tightened sets ``E - Z`` and ``U(k) - K Z`` so that e and u satisfy the real constraints.

Both tightenings are exact for boxes and need only support functions: a box
``lo <= x <= hi`` minus a set X is ``lo + h_X(-e_j) <= x_j <= hi - h_X(e_j)``, and
``h_{K Z}(c) = h_Z(K^T c)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import FloatArray
from .errors import EmptyTightenedSetError
from .mrpi import MinimalRPIApproximation
from .zonotope import Zonotope

__all__ = [
    "InvarianceCheck", "TubeTightening", "certify_invariance", "check_invariance", "tighten_box",
]


@dataclass(frozen=True)
class InvarianceCheck:
    """Result of a check that ``A_K Z + D subseteq Z``.

    ``method`` says which of two exact tests was run (both in floating point):

    - ``"facets"``: Z is a full-dimensional zonotope, so its facet form is exact and the
      containment holds iff ``h_Z(A_K^T f) + h_D(f) <= h_Z(f)`` for every facet normal f of
      Z (thousands of facets: the exhaustive check).
    - ``"certificate"``: Z is Rakovic et al.'s ``(1 - alpha)^{-1} sum_{i<s} A_K^i D'``
      with D' the (inflated) disturbance set of the algorithm; by their Theorem 1 it is
      RPI for D' if ``A_K^s D' subseteq alpha D'``, and then for every D subseteq D'. Both
      containments are checked on the few facets f of D':
      ``h_{D'}((A_K^s)^T f) <= alpha h_{D'}(f)`` and ``h_D(f) <= h_{D'}(f)``.

    Attributes:
        invariant: the worst violation is <= ``tolerance``.
        max_violation: the worst facet violation (state units; negative means strict
            containment).
        tolerance: absolute tolerance used.
        facets: number of facets checked.
        method: "facets" or "certificate".
    """

    invariant: bool
    max_violation: float
    tolerance: float
    facets: int
    method: str = "facets"


def check_invariance(
    a_k: FloatArray, z: Zonotope, d: Zonotope, tolerance: float = 1e-9
) -> InvarianceCheck:
    """Check ``A_K Z + D subseteq Z`` exactly on the facets of Z."""
    normals, offsets = z.facets()
    successor = z.support(normals @ a_k) + d.support(normals)
    violation = float(np.max(successor - offsets))
    return InvarianceCheck(violation <= tolerance, violation, tolerance, normals.shape[0])


def certify_invariance(
    a_k: FloatArray, rpi: MinimalRPIApproximation, d: Zonotope, tolerance: float = 1e-9
) -> InvarianceCheck:
    """Check the hypothesis of Rakovic et al.'s Theorem 1 for ``rpi`` and D (see
    :class:`InvarianceCheck`); A_K^s is recomputed here, not taken from the algorithm."""
    inflated = rpi.disturbance_set
    normals, offsets = inflated.facets()
    power = np.linalg.matrix_power(a_k, rpi.s)
    shrinks = inflated.support(normals @ power) - rpi.alpha * offsets
    covers = d.support(normals) - offsets
    violation = float(max(np.max(shrinks), np.max(covers)))
    return InvarianceCheck(violation <= tolerance, violation, tolerance, normals.shape[0],
                           "certificate")


def tighten_box(
    lower: FloatArray, upper: FloatArray, shrink: Zonotope, name: str, what: str
) -> tuple[FloatArray, FloatArray]:
    """(lo + h_X(-e_j), hi - h_X(e_j)) for the box [lo, hi] minus X; raise if empty.

    ``lower`` and ``upper`` may be (k, n) arrays of boxes (one per horizon step).
    """
    identity = np.eye(shrink.dim)
    tight_lower = lower + shrink.support(-identity)
    tight_upper = upper - shrink.support(identity)
    gap = tight_upper - tight_lower
    if np.any(gap <= 0.0):
        index = np.unravel_index(int(np.argmin(gap)), gap.shape)[-1]
        raise EmptyTightenedSetError(
            f"the tightened set {name} is empty: component {index} has bounds "
            f"[{np.min(lower[..., index]):.6g}, {np.max(upper[..., index]):.6g}] but {what} needs "
            f"{shrink.support(-identity)[index]:.6g} below and {shrink.support(identity)[index]:.6g} "
            "above; shrink the disturbance set D, loosen the constraint, or retune Q, R"
        )
    return tight_lower, tight_upper


@dataclass(frozen=True, eq=False)
class TubeTightening:
    """Z, the ancillary gain and the tightened constraint boxes of the nominal problem.

    Attributes:
        gain: K (m x n), u = u_bar + K (e - e_bar).
        closed_loop: A_K = A + B K.
        rpi: the epsilon-mRPI approximation Z with its diagnostics.
        check: the invariance check of Z against the ORIGINAL (possibly flat) D.
        error_lower, error_upper: E - Z, shape (n,).
        feedback_lower, feedback_upper: U(k) - K Z, shape (Np, m).
    """

    gain: FloatArray
    closed_loop: FloatArray
    rpi: MinimalRPIApproximation
    check: InvarianceCheck
    error_lower: FloatArray
    error_upper: FloatArray
    feedback_lower: FloatArray
    feedback_upper: FloatArray

    @property
    def z(self) -> Zonotope:
        """The tube cross-section Z."""
        return self.rpi.set
