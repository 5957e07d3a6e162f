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
:func:`_jacobian`) and every operation is outward rounded (:mod:`rlmpc.sets.interval`). The
union over sub-boxes encloses rho on the whole box; its overestimate shrinks linearly with
the sub-box width (the mean-value form is second-order accurate, J's width being
proportional to X's). The bound is rigorous for real arithmetic on the declared sets; the
simulation's own rounding (about 1e-15 m) is not part of it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, as_vector, show
from ..errors import ParameterError
from ..model.error_model import ErrorModel
from .interval import Interval, cos, cosc, cosc_derivative, sin, sinc, sinc_derivative
from .zonotope import Zonotope

__all__ = ["RemainderBound", "RemainderRegion", "remainder_bound"]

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


def _exact_map(e: list[Interval], v: Interval, phi: Interval, chord_r: Interval,
               half_turn_r: Interval, turn_r: Interval) -> list[Interval]:
    """F(e, v, phi) of the module docstring."""
    ex, ey, eth = e
    c, s = cos(phi), sin(phi)
    alpha = eth + half_turn_r - phi
    ts_v = v
    return [c * ex + s * ey + chord_r * cos(alpha) - ts_v * sinc(phi),
            -(s * ex) + c * ey + chord_r * sin(alpha) + ts_v * cosc(phi),
            eth + turn_r - phi]


def _jacobian(e: list[Interval], v: Interval, phi: Interval, chord_r: Interval,
              half_turn_r: Interval) -> tuple[list[list[Interval]], list[Interval], list[Interval]]:
    """(dF/de (3 x 3), dF/d(v Ts) (3), dF/dphi (3)) over the box, F as in :func:`_exact_map`
    with ``v`` standing for v Ts."""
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


def _outward(lo: FloatArray, hi: FloatArray) -> Interval:
    return Interval(np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf))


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
            int for all ten or a 10-tuple (their product is the number of sub-boxes).
    """
    if model.time_varying:
        raise ParameterError(
            "remainder_bound takes a circle (constant reference velocities); along a "
            "trajectory use the envelope's vertices")
    k = np.asarray(gain, dtype=np.float64)
    if k.shape != (2, 3):
        raise ParameterError(f"gain K must be 2 x 3, got shape {k.shape}")
    spread = as_vector(slip_spread, "slip_spread", 2)
    nominal = model.robot.nominal_slip
    if np.any(spread < 0.0) or np.any(nominal - spread < 0.0) or np.any(nominal + spread >= 1.0):
        raise ParameterError(
            f"slip_spread {spread.tolist()} around nominal slip {nominal.tolist()} must keep "
            "every slip in [0, 1)")
    pieces = (subdivisions,) * 10 if isinstance(subdivisions, (int, np.integer)) else tuple(
        int(p) for p in subdivisions)
    if len(pieces) != 10 or min(pieces) < 1:
        raise ParameterError(
            f"subdivisions must be an int >= 1 or 10 of them (e_bar 3, u_bar 2, y 3, slip 2), "
            f"got {subdivisions}")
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
        low = high = None
        for u_end, d_end in itertools.product((u_parts[i].lo, u_parts[i].hi),
                                              (parts[8 + i].lo, parts[8 + i].hi)):
            u_pt, d_pt = Interval.point(u_end), Interval.point(d_end)
            corner = u_pt - d_pt * (u_pt + float(feedforward[i])) / Interval(sbar.lo[i],
                                                                            sbar.hi[i])
            low = corner.lo if low is None else np.minimum(low, corner.lo)
            high = corner.hi if high is None else np.maximum(high, corner.hi)
        eff_parts.append(Interval(low, high))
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
    f_c = _exact_map(centres[:3], v_c, phi_c, chord_r, half_turn_r, turn_r)
    rho_c = [f_c[i] - linear(centres, i) for i in range(3)]
    # J_rho(X) (X - x_c)
    v_x, phi_x = speeds(boxes)
    d_e, d_v, d_phi = _jacobian(boxes[:3], v_x, phi_x, chord_r, half_turn_r)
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
    halfwidths = np.maximum(np.abs(lower), np.abs(upper))
    slip_generators = model.slip_disturbance_map() * np.nextafter(spread * wheel_max, np.inf)
    keep = spread > 0.0
    slip_set = Zonotope(np.zeros(3), slip_generators[:, keep])
    return RemainderBound(
        lower=lower, upper=upper, halfwidths=halfwidths, set=Zonotope.box(lower, upper),
        slip_set=slip_set, error_box=(e_box.lo, e_box.hi), input_box=(u_box.lo, u_box.hi),
        effective_input_box=(u_eff.lo, u_eff.hi), wheel_speed_max=wheel_max,
        subdivisions=pieces)
