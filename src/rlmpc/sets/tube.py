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

Input steps (wheel acceleration), ``|u(k) - u(k-1)| <= s``: with the tube law,
``u(k) - u(k-1) = u_bar(k) - u_bar(k-1) + K (y(k) - y(k-1))`` and
``y(k) - y(k-1) = (A_K - I) y(k-1) + d(k-1) in (A_K - I) Z + D``. So the nominal steps
along the horizon (j >= 1) are kept in ``[-s, s] - (K (A_K - I) Z + K D)``; the first step
needs no margin, because y(k) is known when it is taken: ``|u_bar(0) - (u(k-1) - K y(k))|
<= s`` is the real constraint, exactly.

Off the model (a disturbance outside D) e - e_bar can leave Z; :class:`TubeMembership`
decides that cheaply at every step, so that the controller can re-anchor its nominal state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import limits
from .._checks import FloatArray, show
from ..affine import max_abs_difference
from ..errors import EmptyTightenedSetError, ParameterError
from .arguments import check_count, check_instance, check_real, check_square, check_zonotope
from .mrpi import MinimalRPIApproximation
from .zonotope import Zonotope

__all__ = [
    "InvarianceCheck", "TubeMembership", "TubeTightening", "certify_invariance",
    "check_invariance", "step_tightening", "tighten_box",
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


def _sets_and_tolerance(a_k: FloatArray, z: Zonotope, d: Zonotope, tolerance: float) -> float:
    """The tolerance, once A_K is a finite n x n matrix and Z, D zonotopes in R^n."""
    check_zonotope(z, "the tube set Z")
    check_zonotope(d, "the disturbance set D", z.dim)
    check_square(a_k, "A_K", z.dim)
    return check_real(tolerance, "tolerance", 0.0, hint="e.g. the default 1e-9")


def check_invariance(
    a_k: FloatArray, z: Zonotope, d: Zonotope, tolerance: float = 1e-9
) -> InvarianceCheck:
    """Check ``A_K Z + D subseteq Z`` exactly on the facets of Z."""
    tolerance = _sets_and_tolerance(a_k, z, d, tolerance)
    normals, offsets = z.facets()
    successor = z.support(normals @ a_k) + d.support(normals)
    violation = float(np.max(successor - offsets))
    return InvarianceCheck(violation <= tolerance, violation, tolerance, normals.shape[0])


def certify_invariance(
    a_k: FloatArray, rpi: MinimalRPIApproximation, d: Zonotope, tolerance: float = 1e-9
) -> InvarianceCheck:
    """Check the hypothesis of Rakovic et al.'s Theorem 1 for ``rpi`` and D (see
    :class:`InvarianceCheck`); A_K^s is recomputed here, not taken from the algorithm."""
    check_instance(rpi, MinimalRPIApproximation, "rpi", "pass minimal_rpi_approximation's "
                   "result")
    tolerance = _sets_and_tolerance(a_k, rpi.set, d, tolerance)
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
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ParameterError(f"the bounds of {name} must be finite, got [{show(lower)}, "
                             f"{show(upper)}]")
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


def step_tightening(step_limit: FloatArray, gain: FloatArray, closed_loop: FloatArray,
                    z: Zonotope, d: Zonotope, horizon: int) -> tuple[FloatArray, FloatArray]:
    """(lower, upper), shape (Np, m) each, of the nominal input steps (module docstring):
    row 0 is ``[-s, s]`` (exact), rows j >= 1 ``[-s, s] - (K (A_K - I) Z + K D)``.

    Raises EmptyTightenedSetError if the margin leaves no room for a step."""
    horizon = check_count(horizon, "horizon", limits.MAX_HORIZON, "MAX_HORIZON")
    limit = np.tile(np.asarray(step_limit, dtype=np.float64), (horizon, 1))
    drift = gain @ (closed_loop - np.eye(closed_loop.shape[0]))  # rows: K_i (A_K - I)
    margin_up = z.support(drift) + d.support(gain)
    margin_down = z.support(-drift) + d.support(-gain)
    lower, upper = -limit.copy(), limit.copy()
    lower[1:] += margin_down
    upper[1:] -= margin_up
    if horizon > 1 and np.any(upper[1:] <= lower[1:]):
        raise EmptyTightenedSetError(
            f"the tightened wheel-step limit is empty: steps of at most "
            f"{np.asarray(step_limit).tolist()} rad/s per sample leave nothing after the tube's "
            f"margin {np.maximum(margin_up, margin_down).tolist()}; raise the wheel "
            "acceleration limit or shrink D")
    return lower, upper


ELLIPSOID_MARGIN = 1e-9  # relative: the pre-test's radius is shrunk by it against rounding


def _inscribed_ellipsoid(generators: FloatArray, rows: FloatArray) -> tuple[FloatArray, float]:
    """An ellipsoid inside ``{y : max_f |rows[f] . y| <= 1}``, shaped like the zonotope of
    ``generators`` (full rank): with ``S`` the Cholesky factor of ``G G^T`` and
    ``r = 1 / max_f ||S^T rows[f]||_2``, every ``y = S x`` with ``||x||_2 <= r`` has
    ``|rows[f] . y| = |(S^T rows[f]) . x| <= ||S^T rows[f]||_2 r <= 1`` (Cauchy-Schwarz).
    Returns ``(W, rho)``, ``W = S^{-1}`` (lower triangular, row-major 3 x 3) and
    ``rho = (r (1 - ELLIPSOID_MARGIN))^2``: ``||W y||^2 <= rho`` then holds only for points
    whose first test gives at most ``1 - 1e-9`` up to rounding far below the test's own
    ``1 + tolerance``, so the pre-test never says inside where the facet scans would not."""
    shape = np.linalg.cholesky(generators @ generators.T)
    radius = 1.0 / float(np.max(np.linalg.norm(rows @ shape, axis=1)))
    whitening = np.tril(np.linalg.inv(shape))  # exactly lower triangular (a C-order copy)
    return whitening, (radius * (1.0 - ELLIPSOID_MARGIN)) ** 2


class TubeMembership:
    """Whether ``y = e - e_bar`` lies in Z, in about a microsecond a step.

    Z (a zonotope with many small generators) contains the zonotope Z_in of its
    ``inner_generators`` largest generators. Most deviations lie well inside Z_in, so a
    first test, one C pass over the facet pairs of Z_in (120 for 16 generators), settles
    them; the rest get Z's exact gauge (:meth:`Zonotope.gauge`, thousands of facet pairs).
    :meth:`gauge` returns 0.0 for a deviation inside Z (up to the relative ``tolerance``)
    and the exact gauge (> 1) otherwise.
    """

    def __init__(self, z: Zonotope, tolerance: float = 1e-9,
                 inner_generators: int = 16) -> None:
        check_zonotope(z, "the tube set Z")
        tolerance = check_real(tolerance, "tolerance", 0.0, hint="e.g. the default 1e-9")
        inner_generators = check_count(inner_generators, "inner_generators",
                                       limits.MAX_ZONOTOPE_GENERATORS,
                                       "MAX_ZONOTOPE_GENERATORS", hint="e.g. the default 16")
        self.z, self.tolerance = z, tolerance
        generators = z.generators
        scaled = generators / np.maximum(z.halfwidths(), 1e-300)[:, None]
        keep = np.argsort(-np.linalg.norm(scaled, axis=0))[:inner_generators]
        inner = Zonotope(z.center, generators[:, keep])
        self._ellipsoid: tuple[FloatArray, float] | None = None
        if inner.affine_rank() == z.dim:
            # rows f / ||G_in^T f||_1, one per facet pair: max |D y| <= 1 + tol <=> y in
            # (1 + tol) Z_in, inside (1 + tol) Z
            self._inner: FloatArray | None = np.ascontiguousarray(
                inner.half_gauge_directions.T)
            self._ellipsoid = _inscribed_ellipsoid(inner.generators, self._inner)
        else:
            self._inner = None
        self._limit = 1.0 + tolerance
        self._centre = z.center if np.any(z.center != 0.0) else None  # 0 for a symmetric D

    @property
    def inner_directions(self) -> FloatArray | None:
        """The first test's rows (facet pairs of Z_in, 3 each), or None without one."""
        return self._inner

    @property
    def ellipsoid(self) -> tuple[FloatArray, float] | None:
        """The pre-test of the first test (:func:`_inscribed_ellipsoid`): (W, rho) with
        ``||W (y - c)||^2 <= rho`` only where every row of the first test gives at most 1;
        None without a first test."""
        return self._ellipsoid

    @property
    def limit(self) -> float:
        """1 + tolerance: the largest |row . (y - c)| counted as inside."""
        return self._limit

    @property
    def centre(self) -> FloatArray | None:
        """Z's centre c, or None where it is 0."""
        return self._centre

    def gauge(self, e: FloatArray, e_bar: FloatArray) -> float:
        """0.0 if e - e_bar lies in Z, else its gauge (> 1 + tolerance)."""
        centred = e if self._centre is None else e - self._centre  # y - c, c Z's centre
        if self._inner is not None and max_abs_difference(self._inner, centred,
                                                          e_bar) <= self._limit:
            return 0.0
        value = float(self.z.gauge(e - e_bar))  # Zonotope.gauge measures about the centre
        return value if value > self._limit or value != value else 0.0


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
        step_lower, step_upper: the nominal input-step box (:func:`step_tightening`),
            shape (Np, m), or None without a wheel acceleration limit.
    """

    gain: FloatArray
    closed_loop: FloatArray
    rpi: MinimalRPIApproximation
    check: InvarianceCheck
    error_lower: FloatArray
    error_upper: FloatArray
    feedback_lower: FloatArray
    feedback_upper: FloatArray
    step_lower: FloatArray | None = None
    step_upper: FloatArray | None = None

    @property
    def z(self) -> Zonotope:
        """The tube cross-section Z."""
        return self.rpi.set
