"""Tube sets Z_0, Z_1, ... of the slipping robot, linearised about the nominal, not about 0.

The closed loop. At sample k the controller holds a nominal error e_bar(k) and nominal
input u_bar(k) (its own floating-point numbers) and commands the wheel speeds

.. math:: w(k) = w_{ff}(k) + \\bar u(k) + K (e(k) - \\bar e(k)),

the slip of wheel j being ``i_j = ibar_j + Delta i_j``, ``|Delta i_j| <= delta_j``, on the
TOTAL wheel speed (design notes, sec. 3.3). Over the sample the robot runs the exact arc of
(v, omega) = (r (s_l w_l + s_r w_r) / 2, r (s_r w_r - s_l w_l) / h), ``s_j = 1 - i_j``, and
the reference its own arc of (v_r, omega_r), so the deviation ``y = e - e_bar`` obeys,
exactly (F the exact error map of :mod:`rlmpc.sets.remainder`),

.. math:: y(k+1) = G_k(y(k), \\Delta i(k)) := F(\\bar e(k) + y, v T_s, \\omega T_s)
          - \\bar e(k+1).

G_k is a smooth function of five variables x = (y, Delta i). Nothing is split off as an
additive disturbance: the bilinear omega e terms, v_r (cos e_theta - 1),
v_r (sin e_theta - e_theta) and the slip's product with the total wheel speed are all part
of G_k, and each is linearised about the nominal, where it is known.

The enclosure (first-order Taylor form with a rigorous remainder; Althoff, Stursberg and
Buss, "Reachability analysis of nonlinear systems with uncertain parameters using
conservative linearization", CDC 2008, with the interval mean-value form of Moore 1966 and
Neumaier 1990, sec. 2.3, for the remainder). Let Z_k be a zonotope with centre c and
generators Gamma, X its bounding box times [-delta, delta]^2, S = Z_k x [-delta, delta]^2,
x_c = (c, 0) and J_m a point matrix (the Jacobian at x_c, or a fixed one for the invariant
set). With ``Q(x) = G_k(x) - J_m (x - x_c)``,

.. math:: G_k(S) \\subseteq J_m (S - x_c) \\oplus [q_{lo}, q_{hi}],

where [q_lo, q_hi] encloses Q over the pieces P of a uniform subdivision of X that meet
Z_k: on P with centre p, by the mean value theorem,
``Q(P) subseteq [G_k(p)] - J_m (p - x_c) + (J(P) - J_m)(P - p)``, J(P) the interval Jacobian
over P (:func:`deviation_jacobian`), every operation outward rounded. Q is second order in
(y - c, Delta i): it grows with Z, not with the distance of the nominal from 0.
The product ``J_m Gamma`` is a floating-point product; its rounding error is at most
``gamma_5 |J_m| |Gamma|`` (Higham, "Accuracy and Stability of Numerical Algorithms",
2002, sec. 3.5, gamma_5 < 6e-16), covered by a box of ``ROUNDING |J_m| |Gamma|``. Every
sum of non-negative floats that bounds a radius is multiplied by (1 + ROUNDING) and
rounded up. So Z_{k+1} contains every y(k+1) from every y(k) in Z_k and every slip in the
interval, for real arithmetic on the robot.

Order reduction (Girard, "Reachability of uncertain linear systems using zonotopes",
HSCC 2005): the generators with the smallest ``||g||_1 - ||g||_inf`` are replaced by the
box of their absolute sum, an outer bound.

What a funnel proves (:func:`propagate`): if e(0) is in e_bar(0) + Z_0, then e(k) is in
e_bar(k) + Z_k for every k it covers and every slip sequence in the interval; with the
margins of :class:`StepMargins` positive, e(k) is in E and w(k) within the wheel limits.
What the invariant set proves (:func:`invariant_tube`): at nominal 0 on a constant
reference, G(Z) subseteq Z (checked on Z's facets), so e(k) in Z_inf implies e(k+1) in
Z_inf under w = w_ff + K e, for ever.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, as_matrix, as_vector
from ..errors import ParameterError, SetComputationError
from ..model.robot import DifferentialDriveRobot
from .interval import Interval, sinc
from .mrpi import minimal_rpi_approximation
from .remainder import exact_error_jacobian, exact_error_map
from .zonotope import Zonotope

__all__ = ["ClosedLoop", "Funnel", "InvariantTube", "SampleStep", "StepMargins",
           "contained_in", "deviation_jacobian", "deviation_map", "invariant_tube",
           "jacobian_at", "margins", "propagate", "reduce_order", "step_enclosure"]

# Relative pad on floating-point sums and products of non-negative terms: gamma_n = n u /
# (1 - n u) with u = 2^-53 is below 1e-13 for n <= 400 terms (Higham 2002, Lemma 3.1).
ROUNDING = 1e-13
# Relative slack a facet inclusion must keep: the facet normals of a zonotope are computed
# in floating point, so {x : f x <= h_Z(f)} exceeds Z by about 1e-15 relative; 1e-9 covers
# that with six orders of magnitude to spare.
FACET_SLACK = 1e-9
MAX_GENERATORS = 40  # of a funnel set, after order reduction (3-D zonotopes)
DEFAULT_SUBDIVISIONS = (6, 6, 6, 2, 2)  # pieces of (y_x, y_y, y_theta, Delta i_l, Delta i_r)


def _up(x: FloatArray) -> FloatArray:
    """An upper bound of a non-negative sum computed in floats (0 stays 0: a sum of
    non-negative floats is 0 only when every term is)."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x == 0.0, 0.0, np.nextafter(x * (1.0 + ROUNDING), np.inf))


@dataclass(frozen=True)
class ClosedLoop:
    """The robot, its sample time, the tube gain K and the slip interval.

    Attributes:
        robot: geometry and nominal slip ibar.
        ts: sample time, s.
        gain: K (2 x 3), rad/s per m, m, rad.
        slip_spread: delta (2,), slip in [ibar - delta, ibar + delta], on the total speed.
        wheel_limit: |w_j| <= wheel_limit, rad/s (on the command w_ff + u).
        error_limit: |e_j| <= error_limit_j, (3,) [m, m, rad] (the box E).
    """

    robot: DifferentialDriveRobot
    ts: float
    gain: FloatArray
    slip_spread: FloatArray
    wheel_limit: float
    error_limit: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", as_matrix(self.gain, "gain K", (2, 3)))
        spread = as_vector(self.slip_spread, "slip_spread", 2)
        nominal = self.robot.nominal_slip
        if np.any(spread < 0.0) or np.any(nominal - spread < 0.0) or np.any(
                nominal + spread >= 1.0):
            raise ParameterError(
                f"slip_spread {spread.tolist()} around the nominal slip {nominal.tolist()} "
                "must be >= 0 and keep every slip in [0, 1); give a smaller spread")
        object.__setattr__(self, "slip_spread", spread)
        object.__setattr__(self, "error_limit", as_vector(self.error_limit, "error_limit", 3))
        if not (self.ts > 0.0 and self.wheel_limit > 0.0):
            raise ParameterError(f"ts and wheel_limit must be positive, got ts = {self.ts}, "
                                 f"wheel_limit = {self.wheel_limit}")


@dataclass(frozen=True)
class SampleStep:
    """What sample k depends on besides Z_k (floats: the controller's own numbers).

    Attributes:
        speed, turn_rate: the reference's (v_r, omega_r) over the sample, m/s and rad/s.
        feedforward: w_ff(k) (2,), rad/s.
        nominal_error, nominal_input: e_bar(k) (3,) and u_bar(k) (2,).
        next_nominal_error: e_bar(k+1) (3,).
    """

    speed: float
    turn_rate: float
    feedforward: FloatArray
    nominal_error: FloatArray
    nominal_input: FloatArray
    next_nominal_error: FloatArray

    @classmethod
    def at_rest(cls, speed: float, turn_rate: float, feedforward: ArrayLike) -> SampleStep:
        """The nominal at 0: e_bar(k) = e_bar(k+1) = 0, u_bar(k) = 0."""
        return cls(float(speed), float(turn_rate), np.asarray(feedforward, dtype=np.float64),
                   np.zeros(3), np.zeros(2), np.zeros(3))


@dataclass(frozen=True)
class StepMargins:
    """Slack of e_bar(k) + Z_k in E and of w_ff + u_bar + K Z_k in the wheel limits (both
    outward rounded; > 0 means inside), with the components that are tightest."""

    error: float
    error_component: int
    wheel: float
    wheel_component: int

    @property
    def holds(self) -> bool:
        return self.error > 0.0 and self.wheel > 0.0


def _wheels_and_speeds(loop: ClosedLoop, step: SampleStep, y: list[Interval],
                       slip: list[Interval]
                       ) -> tuple[list[Interval], list[Interval], Interval, Interval]:
    """(w, s = 1 - i, v Ts, omega Ts) over y and Delta i."""
    k = loop.gain
    wheels = []
    for j in range(2):
        total = Interval.point(float(step.feedforward[j])) + float(step.nominal_input[j])
        for m in range(3):
            total = total + y[m] * float(k[j, m])
        wheels.append(total)
    grip = [1.0 - Interval.point(float(loop.robot.nominal_slip[j])) - slip[j] for j in range(2)]
    r = Interval.point(loop.robot.wheel_radius)
    h = Interval.point(loop.robot.track_width)
    ts = Interval.point(loop.ts)
    left, right = grip[0] * wheels[0] * r, grip[1] * wheels[1] * r
    return wheels, grip, (left + right) * 0.5 * ts, (right - left) / h * ts


def _reference(loop: ClosedLoop, step: SampleStep) -> tuple[Interval, Interval, Interval]:
    """(chord c_r = v_r Ts S(phi_r / 2), phi_r / 2, phi_r) of the reference's arc."""
    ts = Interval.point(loop.ts)
    turn_r = Interval.point(step.turn_rate) * ts
    half = turn_r * 0.5
    return Interval.point(step.speed) * ts * sinc(half), half, turn_r


def deviation_map(loop: ClosedLoop, step: SampleStep, y: list[Interval],
                  slip: list[Interval]) -> list[Interval]:
    """Enclosure of G_k(y, Delta i) (module docstring) over the given intervals."""
    chord_r, half_r, turn_r = _reference(loop, step)
    _, _, v_ts, phi = _wheels_and_speeds(loop, step, y, slip)
    e = [y[m] + float(step.nominal_error[m]) for m in range(3)]
    f = exact_error_map(e, v_ts, phi, chord_r, half_r, turn_r)
    return [f[m] - float(step.next_nominal_error[m]) for m in range(3)]


def deviation_jacobian(loop: ClosedLoop, step: SampleStep, y: list[Interval],
                       slip: list[Interval]) -> list[list[Interval]]:
    """dG_k/d(y, Delta i) over the given intervals, as 3 rows of 5 intervals.

    With w_j = w_ff_j + u_bar_j + K_j y and s_j = 1 - ibar_j - Delta i_j:
    d(v Ts)/dy = Ts r (s_l K_l + s_r K_r) / 2, d(omega Ts)/dy = Ts r (s_r K_r - s_l K_l) / h,
    d(v Ts)/dDelta i_j = -Ts r w_j / 2, d(omega Ts)/dDelta i = Ts r (w_l, -w_r) / h;
    dG/dx = dF/de [I 0] + dF/d(v Ts) d(v Ts)/dx + dF/dphi dphi/dx."""
    chord_r, half_r, _ = _reference(loop, step)
    wheels, grip, v_ts, phi = _wheels_and_speeds(loop, step, y, slip)
    e = [y[m] + float(step.nominal_error[m]) for m in range(3)]
    d_e, d_v, d_phi = exact_error_jacobian(e, v_ts, phi, chord_r, half_r)
    k = loop.gain
    ts_r = Interval.point(loop.ts) * loop.robot.wheel_radius
    ts_r_h = ts_r / Interval.point(loop.robot.track_width)
    dv = [(grip[0] * float(k[0, m]) + grip[1] * float(k[1, m])) * ts_r * 0.5 for m in range(3)]
    dphi = [(grip[1] * float(k[1, m]) - grip[0] * float(k[0, m])) * ts_r_h for m in range(3)]
    dv += [-(wheels[0] * ts_r * 0.5), -(wheels[1] * ts_r * 0.5)]
    dphi += [wheels[0] * ts_r_h, -(wheels[1] * ts_r_h)]
    rows = []
    for i in range(3):
        row = []
        for m in range(5):
            entry = d_v[i] * dv[m] + d_phi[i] * dphi[m]
            row.append(entry + d_e[i][m] if m < 3 else entry)
        rows.append(row)
    return rows


def jacobian_at(loop: ClosedLoop, step: SampleStep, x: FloatArray) -> FloatArray:
    """dG/d(y, Delta i) at the point x = (y, Delta i) (3 x 5, the midpoint of its
    enclosure): at the nominal 0 and x = 0 it is [A + B K, slip map] of the ZOH model."""
    rows = deviation_jacobian(loop, step, [Interval.point(float(v)) for v in x[:3]],
                              [Interval.point(float(v)) for v in x[3:]])
    return np.array([[float(entry.mid) for entry in row] for row in rows])


def _box_of(z: Zonotope) -> tuple[FloatArray, FloatArray]:
    """(centre, rounded-up half-widths) of Z's bounding box."""
    return z.center, _up(np.abs(z.generators).sum(axis=1))


def _pieces(low: FloatArray, high: FloatArray, counts: tuple[int, ...]
            ) -> tuple[list[Interval], FloatArray]:
    """The uniform subdivision of the box [low, high] into ``counts`` pieces per variable:
    (the pieces as one Interval per variable, arrays over the pieces; their centres, (5, P)).
    The outer edges are the box's own (linspace ends exactly at low and high)."""
    edges = [np.linspace(lo, hi, n + 1) for lo, hi, n in zip(low, high, counts, strict=True)]
    grids = np.meshgrid(*[np.arange(n) for n in counts], indexing="ij")
    index = [g.reshape(-1) for g in grids]
    parts = [Interval(edges[j][index[j]], edges[j][index[j] + 1]) for j in range(len(counts))]
    return parts, np.array([part.mid for part in parts])


EXCLUSION_GENERATORS = 24  # order of the outer zonotope that decides which pieces meet Z


def _meets(z: Zonotope, parts: list[Interval]) -> FloatArray:
    """Which pieces (boxes of y) may meet Z: False only where a facet of an outer zonotope
    Z' of Z (:func:`reduce_order`) separates the piece, with a slack of 1e-12 of the terms'
    magnitude on each side (the facet's offset is rounded up, the piece's minimum down), so
    a piece left out holds no point of Z."""
    if z.order < 3 or z.affine_rank() < 3:
        return np.ones(parts[0].lo.shape, dtype=bool)
    outer = reduce_order(z, EXCLUSION_GENERATORS)
    normals, offsets = outer.facets()
    scale = np.abs(normals) @ np.abs(outer.center) + np.abs(normals @ outer.generators).sum(1)
    ceiling = offsets + 1e-12 * scale
    mid = np.array([part.mid for part in parts])
    rad = np.array([0.5 * (part.hi - part.lo) for part in parts])
    lowest = normals @ mid - np.abs(normals) @ rad
    size = np.abs(normals) @ (np.abs(mid) + rad)
    separated = lowest - 1e-12 * size[...] > ceiling[:, None]
    return ~np.any(separated, axis=0)


def step_enclosure(loop: ClosedLoop, step: SampleStep, z: Zonotope,
                   linear: FloatArray | None = None,
                   subdivisions: tuple[int, ...] = DEFAULT_SUBDIVISIONS) -> Zonotope:
    """Z_{k+1} of the module docstring: a zonotope holding G_k(Z_k x Delta).

    The linear part J_m is ``linear`` (3 x 5) or, when None, the Jacobian at x_c. The rest,
    ``Q(x) = G(x) - J_m (x - x_c)``, is enclosed on a uniform subdivision of X into pieces P
    with centres p (``subdivisions`` per variable of (y, Delta i)): by the mean value
    theorem on P, ``Q(P) subseteq [G(p)] - J_m (p - x_c) + (J(P) - J_m)(P - p)``, every term
    outward rounded; the union of the pieces is a box [q_lo, q_hi]. So

    .. math:: G_k(Z_k \\times \\Delta) \\subseteq J_m (S - x_c) \\oplus [q_{lo}, q_{hi}],

    S - x_c the zonotope of generators [[Gamma, 0], [0, diag(delta)]]. The result's
    generators are ``[J_m Gamma, J_m[:, 3:] diag(delta), diag(box)]`` in that order. The
    pieces' remainder (J(P) - J_m)(P - p) is second order in the piece width, so the box
    tends to the exact range of Q as the subdivision is refined. Pieces that do not meet Z
    (:func:`_meets`) are left out: no point of Z x Delta lies in them."""
    centre, radius = _box_of(z)
    delta = loop.slip_spread
    low = np.concatenate([np.nextafter(centre - radius, -np.inf), -delta])
    high = np.concatenate([np.nextafter(centre + radius, np.inf), delta])
    x_c = np.concatenate([centre, np.zeros(2)])
    j_m = jacobian_at(loop, step, x_c) if linear is None else np.asarray(linear,
                                                                          dtype=np.float64)
    spans = np.concatenate([radius, delta])  # a variable of zero span is one piece
    counts = tuple(n if spans[j] > 0.0 else 1 for j, n in enumerate(subdivisions))
    parts, centres = _pieces(low, high, counts)
    meets = _meets(z, parts[:3])
    parts = [Interval(part.lo[meets], part.hi[meets]) for part in parts]
    centres = centres[:, meets]
    points = [Interval.point(centres[j]) for j in range(5)]
    g_p = deviation_map(loop, step, points[:3], points[3:])
    j_p = deviation_jacobian(loop, step, parts[:3], parts[3:])
    from_centre = [points[j] - float(x_c[j]) for j in range(5)]
    within = [parts[j] - points[j] for j in range(5)]
    q_lo, q_hi = np.empty(3), np.empty(3)
    for i in range(3):
        total = g_p[i]
        for j in range(5):
            total = total - from_centre[j] * float(j_m[i, j]) + (j_p[i][j] - float(j_m[i, j])
                                                                 ) * within[j]
        q_lo[i], q_hi[i] = float(np.min(total.lo)), float(np.max(total.hi))
    new_centre = 0.5 * (q_lo + q_hi)
    gens_x = np.zeros((5, z.order + 2))
    gens_x[:3, : z.order] = z.generators
    gens_x[3, z.order], gens_x[4, z.order + 1] = delta[0], delta[1]
    generators = j_m @ gens_x
    product_pad = ROUNDING * (np.abs(j_m) @ np.abs(gens_x)).sum(axis=1)
    box = _up(_up(np.maximum(q_hi - new_centre, new_centre - q_lo)) + product_pad)
    return Zonotope(new_centre, np.hstack([generators, np.diag(box)]))


def reduce_order(z: Zonotope, max_generators: int = MAX_GENERATORS) -> Zonotope:
    """An outer zonotope of at most ``max_generators`` generators (Girard 2005): the
    generators with the smallest ||g||_1 - ||g||_inf are replaced by their box."""
    n, p = z.generators.shape
    keep_count = max_generators - n
    if p <= max_generators:
        return z
    g = z.generators
    score = np.abs(g).sum(axis=0) - np.abs(g).max(axis=0)
    order = np.argsort(score)
    boxed, kept = order[: p - keep_count], order[p - keep_count:]
    box = _up(np.abs(g[:, boxed]).sum(axis=1))
    return Zonotope(z.center, np.hstack([g[:, kept], np.diag(box)]))


def margins(loop: ClosedLoop, step: SampleStep, z: Zonotope) -> StepMargins:
    """Slack of e_bar(k) + Z_k in E and of the commands w_ff + u_bar + K Z_k in the wheel
    limits (outward rounded)."""
    centre, radius = _box_of(z)
    e = Interval.point(step.nominal_error) + centre + Interval(-radius, radius)
    error_slack = np.concatenate([loop.error_limit - e.hi, e.lo + loop.error_limit])
    kz_gens = loop.gain @ z.generators
    kz_radius = _up(np.abs(kz_gens).sum(axis=1)
                    + ROUNDING * (np.abs(loop.gain) @ np.abs(z.generators)).sum(axis=1))
    kc = Interval.point(0.0 * centre[:2])
    for m in range(3):
        kc = kc + Interval.point(loop.gain[:, m]) * float(centre[m])
    w = (Interval.point(step.feedforward) + step.nominal_input) + kc + Interval(-kz_radius,
                                                                              kz_radius)
    wheel_slack = np.concatenate([loop.wheel_limit - w.hi, w.lo + loop.wheel_limit])
    e_worst, w_worst = int(np.argmin(error_slack)), int(np.argmin(wheel_slack))
    return StepMargins(float(np.nextafter(error_slack[e_worst], -np.inf)), e_worst % 3,
                       float(np.nextafter(wheel_slack[w_worst], -np.inf)), w_worst % 2)


def contained_in(inner: Zonotope, outer: Zonotope, shift: ArrayLike = (0.0, 0.0, 0.0)
                 ) -> float:
    """Worst relative slack of ``shift + inner`` in ``outer`` on outer's facets:
    min over facets f of (h_outer(f) - h_{shift+inner}(f)) / scale - FACET_SLACK, scale the
    magnitude of the terms; > 0 is inclusion (module docstring, FACET_SLACK)."""
    normals, offsets = outer.facets()
    moved = np.asarray(shift, dtype=np.float64) + inner.center
    support = normals @ moved + np.abs(normals @ inner.generators).sum(axis=1)
    scale = (np.abs(normals) @ np.abs(moved) + np.abs(normals @ inner.generators).sum(axis=1)
             + np.abs(normals) @ np.abs(outer.center)
             + np.abs(normals @ outer.generators).sum(axis=1))
    return float(np.min((offsets - support) / scale)) - FACET_SLACK


@dataclass(frozen=True, eq=False)
class Funnel:
    """Z_0 .. Z_N along a nominal, with each sample's margins.

    Attributes:
        sets: Z_0 .. Z_N (N + 1 zonotopes).
        margins: StepMargins of Z_0 .. Z_{N-1} with their samples' nominal and feedforward.
        first_failure: the first sample whose margins do not hold, or None.
    """

    sets: tuple[Zonotope, ...]
    margins: tuple[StepMargins, ...]
    first_failure: int | None

    @property
    def holds(self) -> bool:
        return self.first_failure is None

    def halfwidths(self) -> FloatArray:
        """(N + 1, 3) box half-widths of the sets."""
        return np.array([_box_of(z)[1] for z in self.sets])


def propagate(loop: ClosedLoop, steps: Sequence[SampleStep], z0: Zonotope,
              max_generators: int = MAX_GENERATORS, stop_on_failure: bool = True,
              subdivisions: tuple[int, ...] = DEFAULT_SUBDIVISIONS) -> Funnel:
    """Z_{k+1} = reduce(step_enclosure(Z_k)) along ``steps`` from Z_0 = ``z0``, with the
    margins of each sample (stops at the first sample that fails them when asked)."""
    sets, found = [z0], []
    failure = None
    z = z0
    for k, step in enumerate(steps):
        margin = margins(loop, step, z)
        found.append(margin)
        if not margin.holds:
            failure = k if failure is None else failure
            if stop_on_failure:
                break
        z = reduce_order(step_enclosure(loop, step, z, None, subdivisions), max_generators)
        sets.append(z)
    return Funnel(tuple(sets), tuple(found), failure)


@dataclass(frozen=True, eq=False)
class InvariantTube:
    """Z_inf with G(Z_inf x Delta) subseteq Z_inf at nominal 0 on a constant reference.

    Attributes:
        set: Z_inf.
        linear: the fixed linear part J_m = dG/dx at x = 0 (3 x 5).
        successor: the enclosure of G(Z_inf x Delta) the check was made on.
        slack: contained_in(successor, Z_inf) (> 0: invariant).
        margins: slack of Z_inf in E and of w_ff + K Z_inf in the wheel limits.
        iterations: fixed-point iterations until the check passed.
    """

    set: Zonotope
    linear: FloatArray
    successor: Zonotope
    slack: float
    margins: StepMargins
    iterations: int


def invariant_tube(loop: ClosedLoop, step: SampleStep, epsilon: float = 1e-5,
                   margin: float = 0.05, max_iterations: int = 40,
                   subdivisions: tuple[int, ...] = DEFAULT_SUBDIVISIONS) -> InvariantTube:
    """The fixed point of ``Z <- mRPI(L, (1 + margin) D(Z))`` checked by
    ``G(Z x Delta) subseteq Z`` on Z's facets (module docstring), where L = dG/dy at 0 and
    D(Z) is the rest of the enclosure: L_Delta diag(delta) [-1, 1]^2 plus the remainder box
    (Rakovic, Kerrigan, Kouramas and Mayne 2005 for the mRPI). ``step`` must be the nominal
    at 0 (:meth:`SampleStep.at_rest`).

    Raises SetComputationError naming the component when Z leaves E or the wheel limits,
    or when the iteration does not settle."""
    if np.any(step.nominal_error != 0.0) or np.any(step.nominal_input != 0.0) or np.any(
            step.next_nominal_error != 0.0):
        raise ParameterError("invariant_tube takes the nominal at 0; build the step with "
                             "SampleStep.at_rest(v_r, omega_r, w_ff)")
    linear = jacobian_at(loop, step, np.zeros(5))
    l_y = linear[:, :3]
    z = Zonotope(np.zeros(3), np.zeros((3, 0)))
    for iteration in range(1, max_iterations + 1):
        successor = step_enclosure(loop, step, z, linear, subdivisions)
        rest = successor.generators[:, z.order:]
        disturbance = Zonotope(np.zeros(3), np.hstack([rest, np.diag(_up(np.abs(
            successor.center)))]))
        rpi = minimal_rpi_approximation(l_y, disturbance.scaled(1.0 + margin), epsilon)
        z = rpi.set  # not reduced: an outer reduction of an invariant set need not be one
        held = margins(loop, step, z)
        if not held.holds:
            what = ("e_x", "e_y", "e_theta")[held.error_component] if held.error <= 0.0 else \
                ("w_l", "w_r")[held.wheel_component]
            raise SetComputationError(
                f"no invariant tube at nominal 0 for slip +-{loop.slip_spread.tolist()}: at "
                f"iteration {iteration} Z (half-widths {np.round(_box_of(z)[1], 4).tolist()}) "
                f"leaves the limit of {what} (error slack {held.error:.3g}, wheel slack "
                f"{held.wheel:.3g}); use a smaller slip interval or other gains")
        successor = step_enclosure(loop, step, z, linear, subdivisions)
        slack = contained_in(successor, z)
        if slack > 0.0:
            return InvariantTube(z, linear, successor, slack, held, iteration)
    raise SetComputationError(
        f"the invariant tube at nominal 0 did not settle in {max_iterations} iterations for "
        f"slip +-{loop.slip_spread.tolist()} (last slack {slack:.3g}); use a smaller slip "
        "interval, a larger margin or other gains")
