"""A rigorous bound on how far the slipping robot's exact error map is from the linear model.

The plant. Over one sample the robot runs at constant wheel speeds ``w = w_ff + u`` with slip
``i_j = ibar_j + Delta i_j``, ``|Delta i_j| <= delta_j``, so it moves on an exact circular arc
at ``v = r ((1-i_l) w_l + (1-i_r) w_r) / 2``, ``omega = r ((1-i_r) w_r - (1-i_l) w_l) / h``
(:func:`rlmpc.model.robot.arc_step`); the reference (a circle) moves on its own arc at
(v_r, omega_r). In the robot frame at sample k, with ``phi = omega Ts``,
``phi_r = omega_r Ts`` and ``alpha = e_theta + phi_r / 2 - phi``, the error after the sample
is exactly

.. math::

    F_x &= \\cos\\phi\\, e_x + \\sin\\phi\\, e_y + c_r \\cos\\alpha - v T_s \\,\\mathrm{S}(\\phi), \\\\
    F_y &= -\\sin\\phi\\, e_x + \\cos\\phi\\, e_y + c_r \\sin\\alpha + v T_s \\,\\mathrm{C}(\\phi), \\\\
    F_\\theta &= e_\\theta + \\phi_r - \\phi,

with ``S(x) = sin(x)/x``, ``C(x) = (1 - cos x)/x`` and the reference's chord
``c_r = v_r Ts S(phi_r / 2)``.

The decomposition. Write the slip's effect as an input: ``u_eff_j = u_j - Delta i_j w_j /
(1 - ibar_j)``. Then ``(v - v_r, omega - omega_r) = M u_eff + c_0`` exactly, with
``M = r [[sbar_l/2, sbar_r/2], [-sbar_l/h, sbar_r/h]]`` (``sbar = 1 - ibar``) and c_0 the
(rounding-sized) mismatch of the floating-point feedforward, and

.. math:: e^+ = A e + B u + d_{slip} + \\rho, \\qquad d_{slip} = G [\\Delta i_l w_l, \\Delta i_r w_r]^T
          \\in D_{slip},\\qquad \\rho = F(e, u_{eff}) - A e - B u_{eff},

where G = -B diag(1/sbar) is the linear model's slip map (:mod:`rlmpc.model.error_model`) and
``D_slip = G diag(delta_j max|w_j|) [-1, 1]^2``. The remainder rho is a function of five
variables (e, u_eff) only; :func:`remainder_bound` encloses it over a box of them that
covers the declared region (:class:`RemainderRegion`): e = e_bar + y and
u = u_bar + K y with e_bar, u_bar in the region's boxes and y in the bounding box of Z.

The method: the mean-value form of interval analysis (Moore 1966; Neumaier, "Interval
Methods for Systems of Equations", Cambridge 1990, sec. 2.3; Moore, Kearfott and Cloud,
"Introduction to Interval Analysis", SIAM 2009, sec. 6.4) on a uniform subdivision of the
region's variables (e_bar, u_bar, y in the bounding box of Z, Delta i): each piece maps to a
box X of (e, u_eff), which keeps the correlation of e and u through y up to the piece's
width, and on X, with centre x_c,

.. math:: \\rho(X) \\subseteq \\rho(x_c) + J_\\rho(X) (X - x_c),

where ``J_rho(X)`` is the natural interval extension of rho's Jacobian (written out in
:func:`exact_error_jacobian`) and every operation is outward rounded
(:mod:`rlmpc.sets.interval`). The union over sub-boxes encloses rho on the whole box; its overestimate shrinks linearly with
the sub-box width (the mean-value form is second-order accurate, J's width being
proportional to X's). The bound is rigorous for real arithmetic on the declared sets; the
simulation's own rounding (about 1e-15 m) is not part of it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, as_matrix, as_vector, show
from ..errors import ParameterError, SetComputationError
from ..model.error_model import ErrorModel
from ..model.interval_model import interval_enclosure
from .arguments import (
    check_cells,
    check_instance,
    check_subdivisions,
    check_vector,
    check_zonotope,
)
from .interval import Interval, cos, cosc, cosc_derivative, sin, sinc, sinc_derivative
from .zonotope import Zonotope

__all__ = ["EnvelopeCells", "RemainderBound", "RemainderRegion", "envelope_cells",
           "envelope_remainder_bound", "exact_error_jacobian", "exact_error_map",
           "remainder_bound"]

DEFAULT_SUBDIVISIONS = (1, 1, 1, 1, 1, 12, 12, 12, 1, 1)  # pieces of [e_bar, u_bar, y, Delta i]


@dataclass(frozen=True)
class RemainderRegion:
    """The nominal region R: boxes of the nominal error e_bar and the nominal input u_bar.

    Attributes:
        error_lower, error_upper: e_bar box, shape (3,) [m, m, rad].
        input_lower, input_upper: u_bar box, shape (2,) [rad/s].
    """

    error_lower: FloatArray
    error_upper: FloatArray
    input_lower: FloatArray
    input_upper: FloatArray

    def __post_init__(self) -> None:
        for name, size in (("error_lower", 3), ("error_upper", 3), ("input_lower", 2),
                           ("input_upper", 2)):
            object.__setattr__(self, name, as_vector(getattr(self, name), f"region {name}",
                                                     size))
        if np.any(self.error_lower > self.error_upper) or np.any(
                self.input_lower > self.input_upper):
            raise ParameterError(
                f"region boxes need lower <= upper, got e_bar [{show(self.error_lower)}, "
                f"{show(self.error_upper)}], u_bar [{show(self.input_lower)}, "
                f"{show(self.input_upper)}]")

    @classmethod
    def symmetric(cls, error_halfwidths: ArrayLike, input_halfwidths: ArrayLike
                  ) -> RemainderRegion:
        """|e_bar_j| <= error_halfwidths_j, |u_bar_j| <= input_halfwidths_j."""
        e = np.abs(as_vector(error_halfwidths, "region error half-widths", 3))
        u = np.abs(as_vector(input_halfwidths, "region input half-widths", 2))
        return cls(-e, e, -u, u)

    def as_dict(self) -> dict[str, list[float]]:
        return {"error_lower": self.error_lower.tolist(), "error_upper": self.error_upper.tolist(),
                "input_lower": self.input_lower.tolist(), "input_upper": self.input_upper.tolist()}


@dataclass(frozen=True, eq=False)
class RemainderBound:
    """An enclosure ``lower <= rho <= upper`` of the remainder and the slip set D_slip.

    Attributes:
        lower, upper: the enclosure of rho = F - A e - B u_eff (module docstring), (3,).
        halfwidths: max(|lower|, |upper|), the box half-widths of W.
        set: W = the box [lower, upper] as a zonotope (flat where a side is 0).
        slip_set: D_slip (two generators; empty without a slip spread).
        error_box, input_box, effective_input_box: (lo, hi) of e, u and u_eff covered.
        wheel_speed_max: max |w_j| over the region, rad/s (D_slip's scale).
        subdivisions: pieces per variable [e_bar (3), u_bar (2), y (3), Delta i (2)].
        method: how it was computed.
    """

    lower: FloatArray
    upper: FloatArray
    halfwidths: FloatArray
    set: Zonotope
    slip_set: Zonotope
    error_box: tuple[FloatArray, FloatArray]
    input_box: tuple[FloatArray, FloatArray]
    effective_input_box: tuple[FloatArray, FloatArray]
    wheel_speed_max: FloatArray
    subdivisions: tuple[int, ...]
    method: str = ("interval mean-value form (Moore 1966; Neumaier 1990, sec. 2.3) on a "
                   "uniform subdivision, outward rounding by one ulp per operation")

    @property
    def disturbance(self) -> Zonotope:
        """D_slip + W: what the tube must absorb besides A_K y."""
        return self.slip_set + self.set


def exact_error_map(e: list[Interval], v: Interval, phi: Interval, chord_r: Interval,
                    half_turn_r: Interval, turn_r: Interval) -> list[Interval]:
    """F(e, v, phi) of the module docstring."""
    ex, ey, eth = e
    c, s = cos(phi), sin(phi)
    alpha = eth + half_turn_r - phi
    ts_v = v
    return [c * ex + s * ey + chord_r * cos(alpha) - ts_v * sinc(phi),
            -(s * ex) + c * ey + chord_r * sin(alpha) + ts_v * cosc(phi),
            eth + turn_r - phi]


def exact_error_jacobian(e: list[Interval], v: Interval, phi: Interval, chord_r: Interval,
                         half_turn_r: Interval
                         ) -> tuple[list[list[Interval]], list[Interval], list[Interval]]:
    """(dF/de (3 x 3), dF/d(v Ts) (3), dF/dphi (3)) over the box, F as in
    :func:`exact_error_map` with ``v`` standing for v Ts."""
    ex, ey, eth = e
    c, s = cos(phi), sin(phi)
    alpha = eth + half_turn_r - phi
    ca, sa = cos(alpha), sin(alpha)
    zero, one = Interval.point(0.0), Interval.point(1.0)
    d_e = [[c, s, -(chord_r * sa)], [-s, c, chord_r * ca], [zero, zero, one]]
    d_v = [-sinc(phi), cosc(phi), zero]
    d_phi = [-(s * ex) + c * ey + chord_r * sa - v * sinc_derivative(phi),
             -(c * ex) - s * ey - chord_r * ca + v * cosc_derivative(phi),
             -one]
    return d_e, d_v, d_phi


def _finite_halfwidths(lower: FloatArray, upper: FloatArray) -> FloatArray:
    """max(|lower|, |upper|), once the enclosure is finite: an endpoint that overflowed
    float64 (or 0 times an overflow) leaves no bound to certify with."""
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise SetComputationError(
            f"the remainder bound is not finite (lower {show(lower)}, upper {show(upper)}): "
            "the region, Z or the gain are too large for float64; use a smaller region")
    return np.maximum(np.abs(lower), np.abs(upper))


def _outward(lo: FloatArray, hi: FloatArray) -> Interval:
    return Interval(np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf))


def _effective_input(u: Interval, d: Interval, sbar: Interval, wheel: int,
                     feedforward: tuple) -> Interval:  # type: ignore[type-arg]
    """Enclosure of wheel ``wheel``'s effective input u - d (u + w_ff) / sbar over the ends
    of u, of the slip deviation d and of the feedforward (its ends, or one value): it is
    multilinear in (u, d, w_ff), so its extremes over the box are at its corners."""
    low = high = None
    for u_end, d_end, f_end in itertools.product((u.lo, u.hi), (d.lo, d.hi), feedforward):
        u_pt, d_pt = Interval.point(u_end), Interval.point(d_end)
        corner = u_pt - d_pt * (u_pt + Interval.point(f_end)) / Interval(sbar.lo[wheel],
                                                                         sbar.hi[wheel])
        low = corner.lo if low is None else np.minimum(low, corner.lo)
        high = corner.hi if high is None else np.maximum(high, corner.hi)
    return Interval(low, high)


def _gain_and_slip(model: ErrorModel, gain: ArrayLike, z: Zonotope, region: RemainderRegion,
                   slip_spread: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """K (2 x 3), the slip spread and the nominal slip, checked with the other arguments
    every bound takes: every slip in [0, 1), Z a zonotope in R^3, R a region."""
    check_instance(model, ErrorModel, "model", "pass the problem's error model")
    k = as_matrix(gain, "gain K", (2, 3))
    check_zonotope(z, "the tube set Z", 3)
    check_instance(region, RemainderRegion, "region", "pass RemainderRegion.symmetric("
                   "error_halfwidths, input_halfwidths)")
    spread = check_vector(slip_spread, "slip_spread", 2)
    nominal = model.robot.nominal_slip
    if np.any(spread < 0.0) or np.any(nominal - spread < 0.0) or np.any(nominal + spread >= 1.0):
        raise ParameterError(
            f"slip_spread {spread.tolist()} around nominal slip {nominal.tolist()} must keep "
            "every slip in [0, 1)")
    return k, spread, nominal


def remainder_bound(model: ErrorModel, gain: ArrayLike, z: Zonotope, region: RemainderRegion,
                    slip_spread: ArrayLike = (0.0, 0.0),
                    subdivisions: int | tuple[int, ...] = DEFAULT_SUBDIVISIONS
                    ) -> RemainderBound:
    """Enclose the remainder rho and D_slip over ``region`` (module docstring).

    Args:
        model: the error model (a circle: constant v_r, omega_r; Euler or ZOH).
        gain: K (2 x 3) of the tube law u = u_bar + K y.
        z: the tube set Z (its bounding box is what y ranges over).
        region: the nominal boxes of e_bar and u_bar.
        slip_spread: delta_j, slip within [ibar_j - delta_j, ibar_j + delta_j].
        subdivisions: pieces per variable of [e_bar (3), u_bar (2), y (3), Delta i (2)], one
            int for all ten or a 10-tuple (their product is the number of sub-boxes, at
            most ``rlmpc.limits.MAX_REMAINDER_BOXES``: about 4e-5 s and 1 kB each).

    Raises ParameterError (one line, before any sub-box is made) for an argument of the
    wrong type, shape or range, and SetComputationError when the enclosure is not finite.
    """
    k, spread, nominal = _gain_and_slip(model, gain, z, region, slip_spread)
    if model.time_varying:
        raise ParameterError(
            "remainder_bound takes a circle (constant reference velocities); along a "
            "trajectory use envelope_remainder_bound")
    pieces = check_subdivisions(subdivisions)  # the sub-boxes counted before any is made
    a, b = model.matrices
    ts = Interval.point(model.ts)
    robot = model.robot
    radius, track = robot.wheel_radius, robot.track_width
    v_r, w_r = model.reference.speed, model.reference.turn_rate
    feedforward = model.feedforward

    # y in box(Z), K y in box(K Z): outward-rounded centre +- half-width
    z_box = _outward(z.center - z.halfwidths(), z.center + z.halfwidths())
    kz = z.linear_map(k)
    kz_box = _outward(kz.center - kz.halfwidths(), kz.center + kz.halfwidths())
    e_box = Interval(region.error_lower, region.error_upper) + z_box
    u_box = Interval(region.input_lower, region.input_upper) + kz_box
    wheels = u_box + Interval.point(feedforward)
    wheel_max = wheels.magnitude
    sbar = 1.0 - Interval.point(nominal)

    # u_eff = u - d w / sbar, d in [-delta, delta]: bilinear in (u, d), extreme at corners
    corners = []
    for u_end, d_end in itertools.product((u_box.lo, u_box.hi), (-spread, spread)):
        u_pt, d_pt = Interval.point(u_end), Interval.point(d_end)
        corners.append(u_pt - d_pt * (u_pt + Interval.point(feedforward)) / sbar)
    u_eff = corners[0]
    for corner in corners[1:]:
        u_eff = u_eff.hull(corner)

    # (v - v_r, omega - omega_r) = M u_eff + c0
    r_i, h_i = Interval.point(radius), Interval.point(track)
    m11 = (r_i * Interval(sbar.lo[0], sbar.hi[0])) * 0.5
    m12 = (r_i * Interval(sbar.lo[1], sbar.hi[1])) * 0.5
    m21 = -(r_i * Interval(sbar.lo[0], sbar.hi[0])) / h_i
    m22 = (r_i * Interval(sbar.lo[1], sbar.hi[1])) / h_i
    ff_l, ff_r = Interval.point(feedforward[0]), Interval.point(feedforward[1])
    c0_v = m11 * ff_l + m12 * ff_r - v_r
    c0_w = m21 * ff_l + m22 * ff_r - w_r

    turn_r = Interval.point(w_r) * ts
    half_turn_r = turn_r * 0.5
    chord_r = Interval.point(v_r) * ts * sinc(half_turn_r)

    # The subdivision: e_bar, u_bar, y (in box(Z)) and Delta i, each cut into equal pieces;
    # a sub-box maps to the box of (e, u_eff) = (e_bar + y, u_bar + K y - Delta i w / sbar),
    # so the correlation of e and u through y is kept up to the pieces' width.
    lows = np.concatenate([region.error_lower, region.input_lower, z_box.lo, -spread])
    highs = np.concatenate([region.error_upper, region.input_upper, z_box.hi, spread])
    edges = [np.linspace(lo, hi, p + 1) for lo, hi, p in zip(lows, highs, pieces, strict=True)]
    grids = np.meshgrid(*[np.arange(p) for p in pieces], indexing="ij")
    index = [g.reshape(-1) for g in grids]
    # the pieces' outer edges are the box's own (linspace ends exactly at lo and hi)
    parts = [Interval(edges[j][index[j]], edges[j][index[j] + 1]) for j in range(10)]
    e_parts = [parts[j] + parts[5 + j] for j in range(3)]
    u_parts = []
    for i in range(2):
        total = parts[3 + i]
        for j in range(3):
            total = total + parts[5 + j] * float(k[i, j])
        u_parts.append(total)
    eff_parts = []
    for i in range(2):
        eff_parts.append(_effective_input(u_parts[i], parts[8 + i], sbar, i,
                                          (float(feedforward[i]),)))
    boxes = e_parts + eff_parts
    centres = [Interval.point(box.mid) for box in boxes]

    def speeds(x: list[Interval]) -> tuple[Interval, Interval]:
        """(v Ts, phi) at u_eff = x[3:5]."""
        nu_v = m11 * x[3] + m12 * x[4] + c0_v
        nu_w = m21 * x[3] + m22 * x[4] + c0_w
        return (nu_v + v_r) * ts, (nu_w + w_r) * ts

    def linear(x: list[Interval], row: int) -> Interval:
        total = Interval.point(0.0)
        for j in range(3):
            total = total + x[j] * float(a[row, j])
        for j in range(2):
            total = total + x[3 + j] * float(b[row, j])
        return total

    # rho(x_c)
    v_c, phi_c = speeds(centres)
    f_c = exact_error_map(centres[:3], v_c, phi_c, chord_r, half_turn_r, turn_r)
    rho_c = [f_c[i] - linear(centres, i) for i in range(3)]
    # J_rho(X) (X - x_c)
    v_x, phi_x = speeds(boxes)
    d_e, d_v, d_phi = exact_error_jacobian(boxes[:3], v_x, phi_x, chord_r, half_turn_r)
    offsets = [box - centre for box, centre in zip(boxes, centres, strict=True)]
    # d(v Ts)/du_eff_j = M_1j Ts, dphi/du_eff_j = M_2j Ts
    dv_du = [m11 * ts, m12 * ts]
    dphi_du = [m21 * ts, m22 * ts]
    lower, upper = np.empty(3), np.empty(3)
    for i in range(3):
        total = rho_c[i]
        for j in range(3):
            total = total + (d_e[i][j] - float(a[i, j])) * offsets[j]
        for j in range(2):
            slope = d_v[i] * dv_du[j] + d_phi[i] * dphi_du[j] - float(b[i, j])
            total = total + slope * offsets[3 + j]
        lower[i], upper[i] = float(np.min(total.lo)), float(np.max(total.hi))
    halfwidths = _finite_halfwidths(lower, upper)
    slip_generators = model.slip_disturbance_map() * np.nextafter(spread * wheel_max, np.inf)
    keep = spread > 0.0
    slip_set = Zonotope(np.zeros(3), slip_generators[:, keep])
    return RemainderBound(
        lower=lower, upper=upper, halfwidths=halfwidths, set=Zonotope.box(lower, upper),
        slip_set=slip_set, error_box=(e_box.lo, e_box.hi), input_box=(u_box.lo, u_box.hi),
        effective_input_box=(u_eff.lo, u_eff.hi), wheel_speed_max=wheel_max,
        subdivisions=pieces)


# --- along a trajectory: the same bound over every (v_r, omega_r) of a speed envelope -------

DEFAULT_ENVELOPE_CELLS = (4, 8)  # cells of the envelope box in (v_r, omega_r)
DEFAULT_ENVELOPE_SUBDIVISIONS = (1, 1, 1, 1, 1, 6, 6, 6, 1, 1)
CELL_GRID = 17  # omega samples of each cell's ZOH enclosure of A, B (interval_enclosure)


@dataclass(frozen=True, eq=False)
class EnvelopeCells:
    """What the envelope bound needs of the model per cell, independent of Z and K.

    Attributes:
        centres: (cells, 2) cell centres p_c = (v_c, omega_c).
        lows, highs: (cells, 2) cell boxes.
        a_c, b_c: A(p_c), B(p_c), (cells, 3, 3) and (cells, 3, 2).
        a_lo, a_hi, b_lo, b_hi: entrywise enclosures of A(p), B(p) over each cell.
        feedforward_lo, feedforward_hi: (cells, 2) range of w_ff(p) over each cell.
        b_mid, b_radius: the enclosure of B over the whole envelope (D_slip's map).
    """

    centres: FloatArray
    lows: FloatArray
    highs: FloatArray
    a_c: FloatArray
    b_c: FloatArray
    a_lo: FloatArray
    a_hi: FloatArray
    b_lo: FloatArray
    b_hi: FloatArray
    feedforward_lo: FloatArray
    feedforward_hi: FloatArray
    b_mid: FloatArray
    b_radius: FloatArray
    counts: tuple[int, int]


def envelope_cells(model: ErrorModel, envelope: object,
                   cells: tuple[int, int] = DEFAULT_ENVELOPE_CELLS) -> EnvelopeCells:
    """Split the envelope's (v_r, omega_r) box into ``cells`` and enclose A, B, w_ff on each
    (:func:`rlmpc.model.interval_model.interval_enclosure`: exact corners under Euler, a grid
    with the matrix exponential's Lipschitz padding under ZOH)."""
    from ..model.reference import SpeedEnvelope
    check_instance(model, ErrorModel, "model", "pass the problem's error model")
    check_instance(envelope, SpeedEnvelope, "envelope", "pass SpeedEnvelope(speed=(v_min, "
                   "v_max), turn_rate=(w_min, w_max))")
    (v_low, v_high), (w_low, w_high) = envelope.speed, envelope.turn_rate  # type: ignore
    n_v, n_w = check_cells(cells)  # each cell costs a grid of models: counted first
    v_edges, w_edges = np.linspace(v_low, v_high, n_v + 1), np.linspace(w_low, w_high, n_w + 1)
    rows = []
    for i in range(n_v):
        for j in range(n_w):
            box = SpeedEnvelope((float(v_edges[i]), float(v_edges[i + 1])),
                                (float(w_edges[j]), float(w_edges[j + 1])))
            enclosure = interval_enclosure(model, box, CELL_GRID)
            centre = (0.5 * (v_edges[i] + v_edges[i + 1]), 0.5 * (w_edges[j] + w_edges[j + 1]))
            a_c, b_c = model.discrete_matrices([centre[0]], [centre[1]])
            corners = np.array([[v, w] for v in box.speed for w in box.turn_rate])
            ff = model.robot.wheel_speeds(corners[:, 0], corners[:, 1])
            rows.append((centre, (v_edges[i], w_edges[j]), (v_edges[i + 1], w_edges[j + 1]),
                         a_c[0], b_c[0],
                         enclosure.a_mid - enclosure.a_radius, enclosure.a_mid + enclosure.a_radius,
                         enclosure.b_mid - enclosure.b_radius, enclosure.b_mid + enclosure.b_radius,
                         ff.min(axis=0), ff.max(axis=0)))
    whole = interval_enclosure(model, envelope)  # type: ignore[arg-type]
    stacked = [np.array([row[k] for row in rows], dtype=np.float64) for k in range(11)]
    # the enclosures are widened by one ulp (the cell's A(p) - A(p_c) is taken from them)
    stacked[5], stacked[7], stacked[9] = (np.nextafter(x, -np.inf) for x in
                                          (stacked[5], stacked[7], stacked[9]))
    stacked[6], stacked[8], stacked[10] = (np.nextafter(x, np.inf) for x in
                                           (stacked[6], stacked[8], stacked[10]))
    return EnvelopeCells(*stacked, b_mid=whole.b_mid, b_radius=whole.b_radius,
                         counts=(n_v, n_w))


def envelope_remainder_bound(model: ErrorModel, gain: ArrayLike, z: Zonotope,
                             region: RemainderRegion, cells: EnvelopeCells,
                             slip_spread: ArrayLike = (0.0, 0.0),
                             subdivisions: tuple[int, ...] = DEFAULT_ENVELOPE_SUBDIVISIONS
                             ) -> RemainderBound:
    """:func:`remainder_bound` for every reference velocity p = (v_r, omega_r) of an envelope,
    against the linear model of that same p (the model the nominal uses at that sample).

    On a cell P of the envelope with centre p_c, and x = (e, u_eff):

    .. math:: \\rho(x, p) = G(x, p) - (A(p) - A(p_c)) e - (B(p) - B(p_c)) u_{eff},\\qquad
              G(x, p) = F(x; p) - A(p_c) e - B(p_c) u_{eff},

    G enclosed by the mean-value form in all seven variables (x and p; dF/dv_r and
    dF/domega_r written out below), the second part by the cell's entrywise enclosure of A
    and B times the boxes of e and u_eff. D_slip = B(p) S over the envelope, S the box of
    the slip's effective inputs: B_mid S plus the box |B - B_mid| |S|.
    """
    k, spread, nominal = _gain_and_slip(model, gain, z, region, slip_spread)
    check_instance(cells, EnvelopeCells, "cells", "pass envelope_cells(model, envelope)")
    n_cells = cells.centres.shape[0]
    pieces = check_subdivisions(subdivisions, cells=n_cells)  # sub-boxes x cells, counted
    ts_f = model.ts
    ts = Interval.point(ts_f)
    robot = model.robot
    radius, track = robot.wheel_radius, robot.track_width
    sbar = 1.0 - Interval.point(nominal)

    z_box = _outward(z.center - z.halfwidths(), z.center + z.halfwidths())
    kz = z.linear_map(k)
    kz_box = _outward(kz.center - kz.halfwidths(), kz.center + kz.halfwidths())
    e_box = Interval(region.error_lower, region.error_upper) + z_box
    u_box = Interval(region.input_lower, region.input_upper) + kz_box
    ff_all = Interval(cells.feedforward_lo.min(axis=0), cells.feedforward_hi.max(axis=0))
    wheels = u_box + ff_all
    wheel_max = wheels.magnitude

    # sub-boxes: every cell x every piece of (e_bar, u_bar, y, Delta i)
    lows = np.concatenate([region.error_lower, region.input_lower, z_box.lo, -spread])
    highs = np.concatenate([region.error_upper, region.input_upper, z_box.hi, spread])
    edges = [np.linspace(lo, hi, p + 1) for lo, hi, p in zip(lows, highs, pieces, strict=True)]
    grids = np.meshgrid(np.arange(n_cells), *[np.arange(p) for p in pieces], indexing="ij")
    cell = grids[0].reshape(-1)
    index = [g.reshape(-1) for g in grids[1:]]
    parts = [Interval(edges[j][index[j]], edges[j][index[j] + 1]) for j in range(10)]
    e_parts = [parts[j] + parts[5 + j] for j in range(3)]
    ff_lo, ff_hi = cells.feedforward_lo[cell], cells.feedforward_hi[cell]
    eff_parts = []
    for i in range(2):
        total = parts[3 + i]
        for j in range(3):
            total = total + parts[5 + j] * float(k[i, j])
        # u_eff = u - d (u + w_ff) / sbar: bilinear in (u, d, w_ff), extreme at corners
        eff_parts.append(_effective_input(total, parts[8 + i], sbar, i,
                                          (ff_lo[:, i], ff_hi[:, i])))
    boxes = e_parts + eff_parts
    centres = [Interval.point(box.mid) for box in boxes]
    p_lo, p_hi, p_c = cells.lows[cell], cells.highs[cell], cells.centres[cell]
    v_box, w_box = Interval(p_lo[:, 0], p_hi[:, 0]), Interval(p_lo[:, 1], p_hi[:, 1])
    v_c, w_c = Interval.point(p_c[:, 0]), Interval.point(p_c[:, 1])

    r_i, h_i = Interval.point(radius), Interval.point(track)
    m11 = (r_i * Interval(sbar.lo[0], sbar.hi[0])) * 0.5
    m12 = (r_i * Interval(sbar.lo[1], sbar.hi[1])) * 0.5
    m21 = -(r_i * Interval(sbar.lo[0], sbar.hi[0])) / h_i
    m22 = (r_i * Interval(sbar.lo[1], sbar.hi[1])) / h_i
    # c0: M w_ff(p) - p, the floating-point feedforward's rounding (a few ulps of p, well
    # below the 1e-14 taken here)
    c0 = Interval(-1e-14 * np.ones(1), 1e-14 * np.ones(1))

    def evaluate(x: list[Interval], v_r: Interval, w_r: Interval
                 ) -> tuple[list[Interval], Interval, Interval, Interval, Interval, Interval]:
        nu_v = m11 * x[3] + m12 * x[4] + c0
        nu_w = m21 * x[3] + m22 * x[4] + c0
        v_ts, phi = (nu_v + v_r) * ts, (nu_w + w_r) * ts
        turn_r = w_r * ts
        half_turn_r = turn_r * 0.5
        chord_r = v_r * ts * sinc(half_turn_r)
        return x[:3], v_ts, phi, chord_r, half_turn_r, turn_r

    def linear(x: list[Interval], row: int, a: FloatArray, b: FloatArray) -> Interval:
        total = Interval.point(0.0)
        for j in range(3):
            total = total + x[j] * a[:, row, j]
        for j in range(2):
            total = total + x[3 + j] * b[:, row, j]
        return total

    a_c, b_c = cells.a_c[cell], cells.b_c[cell]
    # G(x_c, p_c)
    f_c = exact_error_map(*evaluate(centres, v_c, w_c))
    g_c = [f_c[i] - linear(centres, i, a_c, b_c) for i in range(3)]
    # Jacobians over the whole sub-box (x and p)
    e_x, v_ts, phi, chord_r, half_turn_r, _ = evaluate(boxes, v_box, w_box)
    d_e, d_v, d_phi = exact_error_jacobian(e_x, v_ts, phi, chord_r, half_turn_r)
    alpha = e_x[2] + half_turn_r - phi
    ca, sa = cos(alpha), sin(alpha)
    # dF/dv_r = Ts dF/d(v Ts) + Ts S(phi_r / 2) dF/dc_r
    s_half = sinc(half_turn_r)
    d_vr = [ts * d_v[0] + ts * s_half * ca, ts * d_v[1] + ts * s_half * sa, Interval.point(0.0)]
    # dF/domega_r = Ts dF/dphi + Ts dF/dphi_r + c_r'(omega_r) dF/dc_r, with dF/dphi_r =
    # (-c_r sin(alpha) / 2, c_r cos(alpha) / 2, 1) and c_r' = v_r Ts S'(phi_r / 2) Ts / 2
    chord_slope = v_box * ts * sinc_derivative(half_turn_r) * ts * 0.5
    d_wr = [ts * d_phi[0] - ts * chord_r * sa * 0.5 + chord_slope * ca,
            ts * d_phi[1] + ts * chord_r * ca * 0.5 + chord_slope * sa,
            Interval.point(0.0)]  # Ts (-1) + Ts (1): F_theta does not depend on omega_r
    offsets = [box - centre for box, centre in zip(boxes, centres, strict=True)]
    dv_du = [m11 * ts, m12 * ts]
    dphi_du = [m21 * ts, m22 * ts]
    dv_off, dw_off = v_box - v_c, w_box - w_c
    a_lo, a_hi = cells.a_lo[cell] - a_c, cells.a_hi[cell] - a_c
    b_lo, b_hi = cells.b_lo[cell] - b_c, cells.b_hi[cell] - b_c
    a_lo, a_hi = np.nextafter(a_lo, -np.inf), np.nextafter(a_hi, np.inf)
    b_lo, b_hi = np.nextafter(b_lo, -np.inf), np.nextafter(b_hi, np.inf)
    lower, upper = np.empty(3), np.empty(3)
    for i in range(3):
        total = g_c[i]
        for j in range(3):
            total = total + (d_e[i][j] - a_c[:, i, j]) * offsets[j]
        for j in range(2):
            slope = d_v[i] * dv_du[j] + d_phi[i] * dphi_du[j] - b_c[:, i, j]
            total = total + slope * offsets[3 + j]
        total = total + d_vr[i] * dv_off + d_wr[i] * dw_off
        # - (A(p) - A(p_c)) e - (B(p) - B(p_c)) u_eff
        for j in range(3):
            total = total - Interval(a_lo[:, i, j], a_hi[:, i, j]) * boxes[j]
        for j in range(2):
            total = total - Interval(b_lo[:, i, j], b_hi[:, i, j]) * boxes[3 + j]
        lower[i], upper[i] = float(np.min(total.lo)), float(np.max(total.hi))
    halfwidths = _finite_halfwidths(lower, upper)
    # D_slip = B(p) S, S = diag(-Delta i w / sbar): B_mid S + box(|B - B_mid| |S|)
    s_max = np.nextafter(spread * wheel_max / (1.0 - nominal), np.inf) * (1.0 + 1e-12)
    keep = spread > 0.0
    generators = -cells.b_mid * s_max
    slip_set = Zonotope(np.zeros(3), generators[:, keep])
    box = np.nextafter(cells.b_radius @ s_max, np.inf)
    if np.any(box > 0.0):
        slip_set = slip_set + Zonotope.box(-box, box)
    u_eff = eff_parts[0], eff_parts[1]
    return RemainderBound(
        lower=lower, upper=upper, halfwidths=halfwidths, set=Zonotope.box(lower, upper),
        slip_set=slip_set, error_box=(e_box.lo, e_box.hi), input_box=(u_box.lo, u_box.hi),
        effective_input_box=(np.array([float(np.min(u.lo)) for u in u_eff]),
                             np.array([float(np.max(u.hi)) for u in u_eff])),
        wheel_speed_max=wheel_max, subdivisions=pieces,
        method=("interval mean-value form in (e, u_eff, v_r, omega_r) per envelope cell "
                "(Moore 1966; Neumaier 1990, sec. 2.3), outward rounding by one ulp"))
