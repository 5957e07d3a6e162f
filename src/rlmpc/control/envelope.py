"""A tube guaranteed for every reference inside a speed envelope, offline.

Along a trajectory v_r(k) and omega_r(k) vary, so the deviation ``y = e - e_bar`` of the tube
law (Eqs. 14-18) obeys ``y(k+1) = A_K(k) y(k) + d(k)`` with ``A_K(k) = A(k) + B(k) K``, a
linear system whose matrix moves inside the set

.. math:: \\mathcal A_K = \\{A(v, \\omega) + B(v, \\omega) K :
          v \\in [v_{min}, v_{max}],\\ \\omega \\in [\\omega_{min}, \\omega_{max}]\\}

(a polytopic LDI). One gain K and one set Z serve every reference in the envelope if
``A_K Z + D subseteq Z`` for every closed loop ``A_K = A + B K`` in it (the image of Z
under the closed loop: not the Minkowski sum ``A Z + B K Z``, which is larger).

Method (multiplicative uncertainty treated as an additive, state-dependent disturbance, as
in Langson, Chryssochoos, Rakovic and Mayne 2004 and Fleming, Kouvaritakis and Cannon 2015):

1. **Interval enclosure.** Every closed loop A + B K of the set lies in ``A_mid +- R``
   entrywise (:func:`interval_enclosure`, :meth:`IntervalModel.closed_loop`), taken from the
   closed loops themselves since A and B move together. Under Euler A and B are affine in
   (v, omega), so the enclosure is exact; under ZOH v enters affinely and omega is gridded,
   each entry's grid range being widened by its Lipschitz bound times half the grid step
   (``|dA/domega| <= Ts e^{|A_c| Ts}``, ``|dB/domega| <= Ts^2/2 e^{|A_c| Ts} |B_c|``).
2. **Spread.** For y in Z, ``|(A - A_mid) y| <= R |y|`` entrywise, so ``(A - A_mid) y``
   lies in the box ``W(Z)`` of half-widths ``R r_Z`` with ``r_Z,j = max_{y in Z} |y_j| =
   max(h_Z(e_j), h_Z(-e_j)) = |c_Z,j| + h_j`` (h Z's half-widths about its centre c_Z:
   with a D not centred at 0, Z is not either, and its centre moves by ``(A - A_mid) c_Z``).
3. **Fixed point.** Z is Rakovic et al.'s (2005) mRPI approximation for the centre loop
   ``A_mid`` and the disturbance ``D + W``; W is grown until ``W(Z) <= W`` (a few
   iterations). Then ``A y + d in A_mid Z + W(Z) + D subseteq Z``: Z is RPI for every A of
   the envelope, hence for every reference inside it.

The certificate is checked exactly, twice: (a) the containment for the centre loop and
``D + W`` (Rakovic's certificate on D's facets, or every facet of Z) together with
``W(Z) <= W`` componentwise, which is sufficient for the whole envelope; (b) independently,
``A_K,i Z + D subseteq Z`` on every facet of Z for each of the envelope's four vertices,
which under Euler is also sufficient by convexity (the set is their convex hull) and under
ZOH is necessary: a vertex that fails is a counterexample, and the design raises. With a
constant reference the envelope is a point, R = 0, W = 0 and Z is exactly the paper's tube.

The tightening follows the feedforward: ``E - Z``, ``U(k) - K Z = [w_min - w_ff(k) +
h_KZ(-e_l), w_max - w_ff(k) - h_KZ(e_l)]`` per wheel l (the two differ by ``2 K_l c_Z``
when Z is not centred at 0), and input steps ``[-s, s] - (K (A_mid - I) Z + K (D + W))``
shifted by the feedforward's own step (see :mod:`rlmpc.sets.tube`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .. import limits
from .._checks import FloatArray, as_matrix, show
from ..errors import EmptyTightenedSetError, ParameterError, SetComputationError
from ..model.error_model import ErrorModel
from ..model.interval_model import interval_enclosure
from ..model.problem import TrackingProblem
from ..model.profile import SAMPLED_ACCELERATION_SLACK, SpeedLimits
from ..model.reference import SpeedEnvelope
from ..sets.arguments import check_count, check_instance, check_real, check_zonotope
from ..sets.mrpi import MinimalRPIApproximation, minimal_rpi_approximation
from ..sets.tube import (
    InvarianceCheck,
    certify_invariance,
    check_invariance,
    step_tightening,
    tighten_box,
)
from ..sets.zonotope import Zonotope
from .lqr import LinearQuadraticRegulator

__all__ = [
    "EnvelopeTube", "SpeedEnvelope", "centre_regulator",
    "check_envelope_vertices", "check_tube_feedforward",
    "design_envelope_tube", "profile_limits",
]

PROFILE_RESERVE = 0.05  # a profile fitted to a tube keeps 5 % of the room it is given

def centre_regulator(problem: TrackingProblem,
                     envelope: SpeedEnvelope) -> LinearQuadraticRegulator:
    """The LQR of the model at the envelope's centre: the ancillary gain K of its tube, and
    the terminal weight P and emergency gain of the controllers along a trajectory.

    It depends only on (A, B, Q, R) at the centre, so the last few are kept: a node that
    builds a controller for every path it receives solves the Riccati equation once."""
    check_instance(problem, TrackingProblem, "problem", "build one with a scenario's problem()")
    check_instance(envelope, SpeedEnvelope, "envelope", "pass SpeedEnvelope(speed=(v_min, "
                   "v_max), turn_rate=(w_min, w_max)) or SpeedEnvelope.of(reference, samples)")
    a, b = problem.model.discrete_matrices(*([c] for c in envelope.centre))
    a, b = np.ascontiguousarray(a[0]), np.ascontiguousarray(b[0])
    key = (a.tobytes(), b.tobytes(), np.asarray(problem.q, dtype=np.float64).tobytes(),
           np.asarray(problem.r, dtype=np.float64).tobytes())
    regulator = _REGULATORS.get(key)
    if regulator is None:
        regulator = LinearQuadraticRegulator(a, b, problem.q, problem.r)
        if len(_REGULATORS) >= 8:
            _REGULATORS.pop(next(iter(_REGULATORS)))
        _REGULATORS[key] = regulator
    return regulator


# (A, B, Q, R) at an envelope's centre -> its LQR (frozen), the last 8 (centre_regulator)
_REGULATORS: dict[tuple[bytes, ...], LinearQuadraticRegulator] = {}


def check_envelope_vertices(gain: FloatArray, z: Zonotope, d: Zonotope, model: ErrorModel,
                            envelope: SpeedEnvelope,
                            tolerance: float = 1e-9) -> tuple[InvarianceCheck, ...]:
    """``A_K,i Z + D subseteq Z`` on every facet of Z, for each vertex i of the envelope
    (module docstring, check b)."""
    check_zonotope(z, "the tube set Z")
    check_zonotope(d, "the disturbance set D", z.dim)
    gain = as_matrix(gain, "gain K", (-1, z.dim))
    check_instance(model, ErrorModel, "model", "pass the problem's error model")
    check_instance(envelope, SpeedEnvelope, "envelope", "pass SpeedEnvelope(speed=(v_min, "
                   "v_max), turn_rate=(w_min, w_max))")
    tolerance = check_real(tolerance, "tolerance", 0.0, hint="e.g. the default 1e-9")
    vertices = envelope.vertices
    a, b = model.discrete_matrices(vertices[:, 0], vertices[:, 1])
    return tuple(check_invariance(a[i] + b[i] @ gain, z, d, tolerance)
                 for i in range(vertices.shape[0]))


@dataclass(frozen=True)
class EnvelopeTube:
    """The tube for an envelope and its certificate (module docstring).

    Attributes:
        envelope: the velocities it is valid for.
        gain: K, the ancillary gain for every sample.
        closed_loop: A_mid + B_mid K, the centre loop Z is computed for.
        closed_loop_radius: the entrywise radius R of A + B K over the envelope.
        rpi: the mRPI approximation of the centre loop for D + W.
        spread: half-widths of W, the box that covers ``(A - A_mid) Z``.
        check: certificate (a) for the centre loop and D + W.
        spread_covered: ``R h_Z <= W`` componentwise (certificate (a), second part).
        vertex_checks: certificate (b), one per vertex.
        iterations: fixed-point iterations used.
        error_lower, error_upper: E - Z.
        feedback_margin: per wheel, the larger of h_KZ(e_l) and h_KZ(-e_l): U(k) shrunk by
            it on both sides lies inside U(k) - K Z (equal to it when Z is centred at 0).
        feedback_lower_margin, feedback_upper_margin: h_KZ(-e_l) and h_KZ(e_l):
            ``U(k) - K Z = [lower + h_KZ(-e_l), upper - h_KZ(e_l)]`` exactly
            (:meth:`feedback_bounds`).
        step_lower, step_upper: the nominal input-step box (Np, m) before the feedforward's
            own step is taken off, or None without an acceleration limit.
    """

    envelope: SpeedEnvelope
    gain: FloatArray
    closed_loop: FloatArray
    closed_loop_radius: FloatArray
    rpi: MinimalRPIApproximation
    spread: FloatArray
    check: InvarianceCheck
    spread_covered: bool
    vertex_checks: tuple[InvarianceCheck, ...]
    iterations: int
    error_lower: FloatArray
    error_upper: FloatArray
    feedback_margin: FloatArray
    step_lower: FloatArray | None = None
    step_upper: FloatArray | None = None
    feedback_lower_margin: FloatArray | None = None  # None: feedback_margin (centred Z)
    feedback_upper_margin: FloatArray | None = None

    def __post_init__(self) -> None:
        for name in ("feedback_lower_margin", "feedback_upper_margin"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, self.feedback_margin)

    @property
    def z(self) -> Zonotope:
        return self.rpi.set

    @property
    def invariant(self) -> bool:
        """Both certificates hold: (a) Z is RPI for every A of the envelope, and (b) no
        vertex of the envelope violates ``A_K Z + D subseteq Z`` (vertex_margin <= its
        tolerance)."""
        return (self.check.invariant and self.spread_covered
                and all(check.invariant for check in self.vertex_checks))

    @property
    def vertex_margin(self) -> float:
        """The worst facet violation over the envelope's vertices (<= 0: all contained)."""
        return max(check.max_violation for check in self.vertex_checks)

    @property
    def step_room(self) -> FloatArray | None:
        """Per wheel, the tightened input step the feedforward's own steps must stay below
        (the horizon's last row, the tightest), rad/s; None without an acceleration limit."""
        if self.step_lower is None or self.step_upper is None:
            return None
        return np.minimum(self.step_upper[-1], -self.step_lower[-1])

    def feedback_bounds(self, problem: TrackingProblem, start: int,
                        count: int) -> tuple[FloatArray, FloatArray]:
        """U(k) - K Z for k = start..start+count-1, shape (count, 2) each: the lower bounds
        raised by h_KZ(-e_l), the upper ones lowered by h_KZ(e_l)."""
        lower, upper = problem.feedback_bounds_along(start, count)
        return lower + self.feedback_lower_margin, upper - self.feedback_upper_margin


def profile_limits(limits: SpeedLimits, tube: EnvelopeTube, ts: float,
                   reserve: float = PROFILE_RESERVE) -> SpeedLimits | None:
    """``limits`` with what a profile must leave the tube's feedback, or None if they leave
    it already: a wheel margin below h_KZ is raised to h_KZ (times ``1 + reserve``), and an
    acceleration share whose sampled feedforward steps, up to
    ``SAMPLED_ACCELERATION_SLACK Ts share a_max``, could reach the tightened step is
    lowered to fit it (times ``1 - reserve``)."""
    check_instance(limits, SpeedLimits, "limits", "pass the profile's SpeedLimits")
    check_instance(tube, EnvelopeTube, "tube", "pass design_envelope_tube's result")
    ts = check_real(ts, "ts", 0.0, low_open=True, hint="the sampling time in s, e.g. 0.2")
    reserve = check_real(reserve, "reserve", 0.0, 1.0, high_open=True,
                         hint=f"the share of room a profile keeps, e.g. {PROFILE_RESERVE}")
    needed = float(np.max(tube.feedback_margin))
    margin = limits.wheel_margin if needed < limits.wheel_margin else (1.0 + reserve) * needed
    share = limits.acceleration_share
    room, a_max = tube.step_room, limits.wheel_acceleration_limit
    if room is not None and a_max is not None:
        step = SAMPLED_ACCELERATION_SLACK * ts * a_max  # per unit of share
        if share * step >= float(np.min(room)) > 0.0:
            share = (1.0 - reserve) * float(np.min(room)) / step
    if margin == limits.wheel_margin and share == limits.acceleration_share:
        return None
    return replace(limits, wheel_margin=margin, acceleration_share=share)


def _reach(z: Zonotope) -> FloatArray:
    """``max_{y in Z} |y_j|`` per component: ``max(h_Z(e_j), h_Z(-e_j)) = |c_j| + h_j``."""
    identity = np.eye(z.dim)
    return np.maximum(z.support(identity), z.support(-identity))


def _with_spread(d: Zonotope, spread: FloatArray) -> Zonotope:
    if not np.any(spread > 0.0):
        return d  # a point envelope: exactly the paper's D
    return d + Zonotope(np.zeros(d.dim), np.diag(spread)[:, spread > 0.0])


def design_envelope_tube(problem: TrackingProblem, envelope: SpeedEnvelope,
                         lqr: LinearQuadraticRegulator, horizon: int, epsilon: float = 1e-5,
                         flat_inflation: float = 1e-3, verification: str = "certificate",
                         samples: int | None = None, growth: float = 1.02,
                         max_iterations: int = 50,
                         check_feedforward: bool = True) -> EnvelopeTube:
    """K (``lqr.k``), Z and the tightening for every reference inside ``envelope``
    (module docstring); ``samples`` is how many samples of the problem's reference the
    feedforward checks cover (default: the whole reference). ``check_feedforward=False``
    leaves out the checks of the reference's feedforward against U - K Z and the
    tightened steps (to learn the margin a profile must leave).

    Raises ParameterError, before any set is computed, for an argument of the wrong type
    or range (horizon within ``rlmpc.limits.MAX_HORIZON``, epsilon at least MIN_EPSILON,
    growth > 1, counts not truth values); SetComputationError if the fixed point is not
    reached (the envelope is too wide for one K) or a certificate fails (at the centre loop,
    or at a vertex of the envelope: a vertex that fails is a model of the envelope Z is not
    invariant for), and EmptyTightenedSetError if a tightened set is empty; each names the
    envelope.
    """
    check_instance(problem, TrackingProblem, "problem", "build one with a scenario's problem()")
    check_instance(envelope, SpeedEnvelope, "envelope", "pass SpeedEnvelope(speed=(v_min, "
                   "v_max), turn_rate=(w_min, w_max)) or SpeedEnvelope.of(reference, samples)")
    check_instance(lqr, LinearQuadraticRegulator, "lqr", "pass centre_regulator(problem, "
                   "envelope)")
    horizon = check_count(horizon, "horizon", limits.MAX_HORIZON, "MAX_HORIZON",
                          hint="the horizon Np of the controller's Laguerre basis")
    epsilon = check_real(epsilon, "epsilon", limits.MIN_EPSILON, hint="the accuracy of the "
                         "epsilon-mRPI approximation, e.g. 1e-5 (MIN_EPSILON, rlmpc.limits)")
    flat_inflation = check_real(flat_inflation, "flat_inflation", 0.0, low_open=True,
                                hint="the inflation of a flat D, e.g. 1e-3")
    growth = check_real(growth, "growth", 1.0, low_open=True,
                        hint="the spread's growth factor per iteration, e.g. 1.02")
    max_iterations = check_count(max_iterations, "max_iterations", limits.MAX_SET_ITERATIONS,
                                 "MAX_SET_ITERATIONS", hint="e.g. the default 50")
    if samples is not None:
        samples = check_count(samples, "samples", limits.MAX_STEPS + limits.MAX_HORIZON,
                              "MAX_STEPS + MAX_HORIZON", hint="the reference's samples the "
                              "feedforward checks cover")
    if not isinstance(check_feedforward, (bool, np.bool_)):
        raise ParameterError(f"check_feedforward must be True or False, got "
                             f"{show(check_feedforward)}")
    if verification not in ("certificate", "facets"):
        raise ParameterError(
            f"verification must be 'certificate' or 'facets', got {show(verification)}")
    model, d = problem.model, problem.disturbance
    gain = lqr.k
    a_mid, radius = interval_enclosure(model, envelope).closed_loop(gain)
    named = f"the envelope {envelope.describe()}"
    spread = np.zeros(d.dim)
    rpi = None
    for iteration in range(1, max_iterations + 1):
        rpi = minimal_rpi_approximation(a_mid, _with_spread(d, spread), epsilon, flat_inflation)
        needed = radius @ _reach(rpi.set)
        if np.all(needed <= spread):
            break
        if np.any(rpi.set.halfwidths() > problem.error_limit):
            raise EmptyTightenedSetError(
                f"no tube fits E for {named}: Z grows to half-widths "
                f"{np.round(rpi.set.halfwidths(), 4).tolist()} beyond E "
                f"{problem.error_limit.tolist()}; use a slower profile or a narrower envelope")
        spread = growth * needed
    else:
        raise SetComputationError(
            f"the tube for {named} did not settle in {max_iterations} iterations; use a slower "
            "profile or a narrower envelope")
    assert rpi is not None  # the loop ran at least once
    widened = _with_spread(d, spread)
    check = (certify_invariance(a_mid, rpi, widened) if verification == "certificate"
             else check_invariance(a_mid, rpi.set, widened))
    if not check.invariant:
        raise SetComputationError(
            f"Z fails its invariance check for {named} by {check.max_violation:.3g}; lower "
            "epsilon or report this model")
    z = rpi.set
    vertex_checks = check_envelope_vertices(gain, z, d, model, envelope)
    worst = max(vertex_checks, key=lambda vertex: vertex.max_violation)
    if not worst.invariant:
        corner = vertex_checks.index(worst)
        v, w = envelope.vertices[corner]
        raise SetComputationError(
            f"Z fails A_K Z + D in Z at the envelope vertex (v, omega) = ({v:.4g}, {w:.4g}) by "
            f"{worst.max_violation:.3g} (> {worst.tolerance:g}) for {named}; use a narrower "
            "envelope or report this model")
    error_lower, error_upper = tighten_box(
        -problem.error_limit, problem.error_limit, z, "E - Z", f"the tube for {named}")
    wheels = np.eye(gain.shape[0])
    feedback = z.linear_map(gain)
    upper_margin, lower_margin = feedback.support(wheels), feedback.support(-wheels)
    margin = np.maximum(upper_margin, lower_margin)
    samples = getattr(model.reference, "steps", 1) if samples is None else samples
    step_lower = step_upper = None
    limit = problem.wheel_step_limit
    if limit is not None:
        step_lower, step_upper = step_tightening(limit, gain, a_mid, z, widened, horizon)
    tube = EnvelopeTube(envelope, gain, a_mid, radius, rpi, spread, check, True, vertex_checks,
                        iteration, error_lower, error_upper, margin, step_lower, step_upper,
                        lower_margin, upper_margin)
    if check_feedforward:
        _check_feedforward(problem, tube, samples, horizon, named)
    return tube


def check_tube_feedforward(problem: TrackingProblem, tube: EnvelopeTube,
                           samples: int | None = None) -> None:
    """For a tube designed once over an envelope and used on a new reference inside it:
    u = 0 lies in U(k) - K Z along ``problem``'s reference (its first ``samples``, default
    all) and its feedforward's steps in the tightened step box; else EmptyTightenedSetError.
    That the reference lies inside the envelope is the caller's to check."""
    check_instance(problem, TrackingProblem, "problem", "build one with a scenario's problem()")
    check_instance(tube, EnvelopeTube, "tube", "pass design_envelope_tube's result")
    steps = tube.step_lower.shape[0] if tube.step_lower is not None else 1
    if samples is None:
        samples = getattr(problem.model.reference, "steps", 1)
    else:
        samples = check_count(samples, "samples", limits.MAX_STEPS + limits.MAX_HORIZON,
                              "MAX_STEPS + MAX_HORIZON", hint="the reference's samples the "
                              "feedforward checks cover")
    _check_feedforward(problem, tube, samples, steps,
                       f"the envelope {tube.envelope.describe()}")


def _check_feedforward(problem: TrackingProblem, tube: EnvelopeTube, samples: int,
                       horizon: int, named: str) -> None:
    """u = 0 lies inside U(k) - K Z at every sample, and the feedforward's own steps inside
    the tightened step box; else EmptyTightenedSetError naming the sample."""
    model, margin = problem.model, tube.feedback_margin
    lower, upper = tube.feedback_bounds(problem, 0, samples)
    free = np.minimum(-lower, upper)  # room of u = 0 inside U(k) - K Z
    if np.any(free <= 0.0):
        k = int(np.unravel_index(int(np.argmin(free)), free.shape)[0])
        feedforward = model.feedforward_along(k, 1)[0]
        raise EmptyTightenedSetError(
            f"the feedforward {np.round(feedforward, 3).tolist()} rad/s at sample {k} leaves "
            f"no room inside U - K Z (K Z needs {np.round(margin, 3).tolist()} rad/s inside "
            f"the wheel limits {problem.wheel_speed_bounds}) for {named}; use a slower profile")
    room = tube.step_room
    if room is not None:
        feedforward = model.feedforward_along(0, samples + 1)
        jumps = np.abs(np.diff(feedforward, axis=0))
        if horizon > 1 and np.any(jumps >= room):
            k = int(np.unravel_index(int(np.argmax(jumps - room)), jumps.shape)[0])
            raise EmptyTightenedSetError(
                f"the feedforward changes by {np.round(jumps[k], 3).tolist()} rad/s at sample "
                f"{k + 1}, more than the tightened wheel step {np.round(room, 3).tolist()} rad/s "
                f"leaves for {named}; use a profile with gentler acceleration")
