"""A tube certified on the slipping robot itself, not only on its linearisation.

On the nonlinear robot the deviation ``y = e - e_bar`` obeys, exactly,

.. math:: y^+ = A_K y + d_{slip} + \\rho, \\qquad d_{slip} \\in D_{slip},\\;
          \\rho \\in W(R, Z),

whenever ``e_bar`` and ``u_bar`` lie in the region R, ``y`` in Z and the slip in its interval
(:mod:`rlmpc.sets.remainder`: W is a rigorous interval enclosure of the remainder over R and
the bounding box of Z). So Z is robust positively invariant for the robot if

.. math:: A_K Z \\oplus D_{slip}(R, Z) \\oplus W(R, Z) \\subseteq Z,

a fixed-point condition, since D_slip and W grow with Z. :func:`design_nonlinear_tube`
iterates ``Z_{i+1} = epsilon-mRPI(A_K, (1 + margin)(D_slip(R, Z_i) + W(R, Z_i)))`` (Rakovic,
Kerrigan, Kouramas and Mayne 2005) from Z_0 = {0} and stops at the first Z_i that passes the
exact containment test on every facet of Z_i (:func:`rlmpc.sets.tube.check_invariance`, with
D_slip and W recomputed for that Z_i, tolerance 0). R must fit inside the tightened sets:
``R_e + Z subseteq E`` and ``R_u + K Z subseteq U``; if Z outgrows that room before it is
certified, a :class:`~rlmpc.errors.SetComputationError` names the component.

The nominal problem then keeps e_bar and u_bar in R (R's boxes replace E - Z and U - K Z as
the nominal QP's state and input boxes) so that the certificate's hypotheses hold at every
step the nominal QP is solved (or its shifted plan is applied); see
:mod:`rlmpc.sets.terminal` for the terminal set and recursive feasibility.

Along a trajectory (:func:`design_nonlinear_envelope_tube`) Z is certified for every
reference (v_r, omega_r) of a speed envelope, and the terminal phase is certified with a
polytope O of nominal errors (:mod:`rlmpc.sets.robust_terminal`): A_K O subseteq O for every
closed loop A + B K of the envelope's interval enclosure, O subseteq R_e, K O subseteq R_u.
The controller (:class:`~rlmpc.control.robust.RobustLMPC` given the
:class:`NonlinearEnvelopeTube`) uses R_e as the nominal state box, R_u intersected with each
sample's tightened box U(k) - w_ff(k) - K Z as the nominal input box (K O inside every one,
checked), rows ``G e_bar_1 <= g`` with O's rows in every window, no relaxed QP, and the
emergency law ``u_bar = K e_bar`` (the tube's gain, unsaturated on O). The QP's input box
and O's rows are shrunk by twice the QP's re-check slack, so every plan the re-check
accepts satisfies the unshrunk rows exactly, DAQP's tolerance included.

    Theorem (terminal phase on the trajectory). Let e_bar(0) = e(0) be in O and the slip
    of each wheel be in [i - delta, i + delta] at every sample, the reference in the
    envelope. Whatever the fallback chain applies at step k (the QP's optimal plan, the
    shifted plan after it passed the QP's feasibility check, or the emergency law),
    e_bar(k+1) is in O and u_bar(k) in R_u intersected with the tightened box: by the rows
    on e_bar_1 and the input rows (the first two), or by O's robust invariance and K O
    inside the box (the third; A(k) + B(k) K lies in the interval enclosure). So for every
    k, e_bar(k) in O subseteq R_e and u_bar(k) in R_u, the hypotheses of the certificate of
    Z hold, and by induction e(k) - e_bar(k) in Z: e(k) in e_bar(k) + Z subseteq R_e + Z
    subseteq E and w(k) = w_ff(k) + u_bar(k) + K (e(k) - e_bar(k)) in U, for every slip
    sequence in the interval.

This is recursive feasibility of the controller (an admissible input exists and is applied
at every step) in the sense of Mayne, Seron and Rakovic (2005, Theorem 1) for the nominal
system and of Mayne, Kerrigan, van Wyk and Falugi (2011) for the tube of the nonlinear
system: the nominal stays in a set from which an admissible continuation is known, and the
robot stays in its tube around it. It does not depend on the Laguerre span: the law that
certifies the continuation, u_bar = K e_bar, is applied outside the QP (its emergency law),
so the Laguerre plan need not contain it; the QP is then only a better choice inside the
same certified set when it is feasible. Not proved: convergence of e_bar to 0, or that the
QP is feasible at every e_bar in O (sampled: ``eight_feasibility`` in
:mod:`rlmpc.studies.certified`). The statement rests on floating-point certificates: the
facet checks of Z (tolerance 0), O's LP and vertex certificates (strict margin 1e-6 of R),
and the vertex enumeration's rounding (1e-12 of the input box) in the check of K O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .. import limits
from .._checks import FloatArray
from ..errors import ParameterError, SetComputationError, ShapeError
from ..model.problem import TrackingProblem
from ..model.reference import SpeedEnvelope
from ..sets.arguments import (
    check_cells,
    check_count,
    check_feasible_set_size,
    check_instance,
    check_real,
    check_subdivisions,
    check_vector,
)
from ..sets.mrpi import MinimalRPIApproximation, minimal_rpi_approximation
from ..sets.remainder import (
    DEFAULT_SUBDIVISIONS,
    RemainderBound,
    RemainderRegion,
    remainder_bound,
)
from ..sets.robust_terminal import RobustTerminalSet, robust_admissible_set
from ..sets.terminal import TerminalSet, maximal_admissible_set
from ..sets.tube import InvarianceCheck, TubeTightening, check_invariance
from ..sets.zonotope import Zonotope
from .lqr import LinearQuadraticRegulator

__all__ = ["CERTIFIED_REGION", "CERTIFIED_SLIP_SPREAD", "NonlinearEnvelopeTube", "NonlinearTube",
           "certified_circle_problem", "design_nonlinear_envelope_tube", "design_nonlinear_tube",
           "region_refusal"]

# The shipped certified scenario (examples/certified_nonlinear.toml): the paper's robot,
# circle and weights with the ZOH model, slip 0.15 +- 0.005 per wheel, and the region
# |e_bar| <= [1 cm, 1 cm, 0.05 rad], |u_bar| <= 0.2 rad/s.
CERTIFIED_SLIP_SPREAD = (0.005, 0.005)
CERTIFIED_REGION = ((-0.01, -0.01, -0.05), (0.01, 0.01, 0.05), (-0.2, -0.2), (0.2, 0.2))

_COMPONENTS = ("e_x", "e_y", "e_theta")
_INPUTS = ("u_l", "u_r")


@dataclass(frozen=True, eq=False)
class NonlinearTube:
    """Z certified on the slipping robot over the region R, with what it was computed from.

    Attributes:
        tightening: K, A_K, Z (with its epsilon-mRPI diagnostics), the certificate, and the
            nominal boxes, which are R's (the controllers take it like the linear tube).
        region: R.
        remainder: W(R, Z) and D_slip(R, Z) for the certified Z.
        slip_spread: delta, slip in [ibar - delta, ibar + delta] per wheel.
        iterations: fixed-point iterations until the certificate passed.
        margin: the relative inflation of D_slip + W inside the iteration.
        history: box half-widths of Z at each iteration, (iterations, 3).
        terminal: O_infinity of the nominal under K inside R (:mod:`rlmpc.sets.terminal`).
    """

    tightening: TubeTightening
    region: RemainderRegion
    remainder: RemainderBound
    slip_spread: FloatArray
    iterations: int
    margin: float
    history: FloatArray
    terminal: TerminalSet

    certified_on = "nonlinear"

    @property
    def z(self) -> Zonotope:
        return self.tightening.z

    @property
    def check(self) -> InvarianceCheck:
        return self.tightening.check

    @property
    def gain(self) -> FloatArray:
        return self.tightening.gain

    @property
    def terminal_rows(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(F_t, lower, upper) for the QP's rows on e_bar_Np: ``F_t e <= g_t``, with the lower
        bound each row has anyway on R_e (redundant there, finite for the solver)."""
        normals = self.terminal.normals
        lower = np.minimum(normals * self.region.error_lower,
                           normals * self.region.error_upper).sum(axis=1)
        return normals, lower, self.terminal.offsets

    def summary(self) -> dict[str, object]:
        """What summary.json reports of the certified tube."""
        return {**_certified_summary(self),
                "certificate": {"method": self.check.method, "facets": self.check.facets,
                                "max_violation": self.check.max_violation},
                "terminal_set": self.terminal.as_dict()}


def certified_circle_problem() -> TrackingProblem:
    """The paper's problem with the ZOH model (the shipped certified scenario)."""
    from ..model.problem import paper_problem
    return paper_problem("zoh")


def _no_fixed_point(where: str, iteration: int, z: Zonotope, slack: float, what: str,
                    bound: RemainderBound, advice: str) -> SetComputationError:
    """The one-line error of a fixed-point iteration whose Z left the room (``_room``):
    which component, by how much, and which remainder component grows most."""
    source = int(np.argmax(bound.halfwidths / np.maximum(z.halfwidths(), 1e-300)))
    return SetComputationError(
        f"no certified nonlinear tube fits{where}: at iteration {iteration} Z (half-widths "
        f"{np.round(z.halfwidths(), 5).tolist()}) leaves {what.split()[0]}'s room by "
        f"{-slack:.3g} with the region; the remainder grows most in {_COMPONENTS[source]} "
        f"(half-width {bound.halfwidths[source]:.3g}, slip set "
        f"{np.round(bound.slip_set.halfwidths(), 5).tolist()}); {advice}")


def _room(problem: TrackingProblem, region: RemainderRegion, z: Zonotope,
          gain: FloatArray, bounds: tuple[FloatArray, FloatArray] | None = None
          ) -> tuple[float, str]:
    """(worst slack, what) of R_e + Z in E and R_u + K Z in U (``bounds`` of the feedback,
    default the problem's): negative means it leaves."""
    hz_up, hz_down = z.support(np.eye(3)), z.support(-np.eye(3))
    kz = z.linear_map(gain)
    hk_up, hk_down = kz.support(np.eye(2)), kz.support(-np.eye(2))
    low, high = problem.feedback_bounds if bounds is None else bounds
    slacks = np.concatenate([problem.error_limit - (region.error_upper + hz_up),
                             problem.error_limit + (region.error_lower - hz_down),
                             high - (region.input_upper + hk_up),
                             (region.input_lower - hk_down) - low])
    names = [f"{c} (upper)" for c in _COMPONENTS] + [f"{c} (lower)" for c in _COMPONENTS] + [
        f"{c} (upper)" for c in _INPUTS] + [f"{c} (lower)" for c in _INPUTS]
    worst = int(np.argmin(slacks))
    return float(slacks[worst]), names[worst]


def region_refusal(problem: TrackingProblem, region: RemainderRegion) -> str:
    """Why R cannot hold a certified tube before any Z is computed (R_e not inside E, R_u
    not inside U's feedback range, or 0 not inside R), or "" if it can."""
    check_instance(problem, TrackingProblem, "problem", "build one with paper_problem() or "
                   "a scenario's problem()")
    check_instance(region, RemainderRegion, "region", "pass RemainderRegion.symmetric("
                   "error_halfwidths, input_halfwidths)")
    if np.any(region.error_lower >= 0.0) or np.any(region.error_upper <= 0.0) or np.any(
            region.input_lower >= 0.0) or np.any(region.input_upper <= 0.0):
        return "the region must hold e_bar = 0, u_bar = 0 in its interior"
    point = Zonotope(np.zeros(3), np.zeros((3, 0)))
    if problem.model.time_varying:  # the tightest feedback box along the reference
        samples = int(getattr(problem.model.reference, "steps", 1))
        slack, what = _envelope_room(problem, region, point, np.zeros((2, 3)), samples)
    else:
        slack, what = _room(problem, region, point, np.zeros((2, 3)))
    if slack <= 0.0:
        return (f"the region leaves no room for a tube in {what} (by {-slack:.3g}); "
                "allowed: e_bar half-widths below E's, u_bar half-widths below U's feedback "
                "range (wheel-speed bounds minus the feedforward)")
    return ""


def _design_arguments(problem: TrackingProblem, lqr: LinearQuadraticRegulator,
                      region: RemainderRegion, slip_spread: ArrayLike, horizon: int,
                      epsilon: float, margin: float, max_iterations: int
                      ) -> tuple[FloatArray, int, float, float, int]:
    """(delta, horizon, epsilon, margin, max_iterations) once the arguments both designs
    share are valid: checked before any set is computed, each refusal one line naming the
    argument, its value, the allowed range and the fix."""
    check_instance(problem, TrackingProblem, "problem", "build one with paper_problem() or "
                   "a scenario's problem()")
    check_instance(lqr, LinearQuadraticRegulator, "lqr", "pass LinearQuadraticRegulator(A, B, "
                   "Q, R) of the problem (or centre_regulator along a trajectory)")
    check_instance(region, RemainderRegion, "region", "pass RemainderRegion.symmetric("
                   "error_halfwidths, input_halfwidths)")
    if problem.wheel_step_limit is not None:
        raise ParameterError(
            "the certified nonlinear tube does not bound wheel steps yet; drop "
            "wheel_acceleration_limit or use the linear tube")
    if lqr.k.shape != (2, 3):
        raise ShapeError(f"lqr's gain K must be 2 x 3 (wheels x error components), got "
                         f"shape {lqr.k.shape}; design it for the robot's error model")
    horizon = check_count(horizon, "horizon", limits.MAX_HORIZON, "MAX_HORIZON",
                          hint="the horizon Np of the controller's Laguerre basis")
    epsilon = check_real(epsilon, "epsilon", limits.MIN_EPSILON, hint="the accuracy of the "
                         "epsilon-mRPI approximation, e.g. 1e-5 (MIN_EPSILON, rlmpc.limits)")
    margin = check_real(margin, "margin", 0.0, 1.0, high_open=True,
                        hint="the relative inflation of D_slip + W, e.g. 0.02")
    max_iterations = check_count(max_iterations, "max_iterations", limits.MAX_SET_ITERATIONS,
                                 "MAX_SET_ITERATIONS", hint="e.g. the default 60")
    spread = check_vector(slip_spread, "slip_spread", 2)
    return spread, horizon, epsilon, margin, max_iterations


def design_nonlinear_tube(problem: TrackingProblem, lqr: LinearQuadraticRegulator,
                          region: RemainderRegion, slip_spread: ArrayLike, horizon: int,
                          epsilon: float = 1e-5, margin: float = 0.02,
                          subdivisions: int | tuple[int, ...] = DEFAULT_SUBDIVISIONS,
                          max_iterations: int = 60) -> NonlinearTube:
    """The fixed point Z of the module docstring and the nominal boxes R.

    Raises ParameterError (one line, before any set is computed) for an argument of the
    wrong type or range: horizon in [1, MAX_HORIZON] and small enough for the invariant
    feasible set of the controller that takes the tube (MAX_FEASIBLE_SET_ENTRIES),
    epsilon >= MIN_EPSILON, margin in [0, 1), max_iterations in [1, MAX_SET_ITERATIONS],
    subdivisions within MAX_REMAINDER_BOXES (rlmpc.limits); SetComputationError (one line,
    naming the component and what to change) when Z leaves the room R leaves in E or U, or
    the iteration does not settle.
    """
    spread, horizon, epsilon, margin, max_iterations = _design_arguments(
        problem, lqr, region, slip_spread, horizon, epsilon, margin, max_iterations)
    if problem.model.time_varying:
        raise ParameterError(
            "design_nonlinear_tube takes a circle (a constant-velocity reference); along a "
            "trajectory use design_nonlinear_envelope_tube")
    pieces = check_subdivisions(subdivisions)
    # The controller that takes this tube computes the invariant feasible set of its QP: at
    # least (n + m) Np rows over one Laguerre function per input. Refused here, not minutes
    # into the controller's construction.
    check_feasible_set_size(5 * horizon, 2, 3, "a controller with a certified tube of horizon "
                            f"{horizon}", "use a shorter horizon (the paper's is 15)", True)
    a_k, gain = lqr.closed_loop, lqr.k
    z = Zonotope(np.zeros(3), np.zeros((3, 0)))
    history: list[FloatArray] = []
    bound = remainder_bound(problem.model, gain, z, region, spread, pieces)
    advice = ("use the ZOH model instead of Euler, a smaller slip interval, a smaller region, "
              "gentler gains (larger R or smaller Q) or a shorter sample time")
    for iteration in range(1, max_iterations + 1):
        disturbance = bound.disturbance.scaled(1.0 + margin)
        rpi: MinimalRPIApproximation = minimal_rpi_approximation(a_k, disturbance, epsilon)
        z = rpi.set
        history.append(z.halfwidths())
        slack, what = _room(problem, region, z, gain)
        if slack <= 0.0:
            raise _no_fixed_point("", iteration, z, slack, what, bound, advice)
        bound = remainder_bound(problem.model, gain, z, region, spread, pieces)
        check = check_invariance(a_k, z, bound.disturbance, tolerance=0.0)
        if check.invariant:
            break
    else:
        raise SetComputationError(
            f"the nonlinear tube's fixed point did not settle in {max_iterations} iterations "
            f"(Z half-widths {np.round(history[-1], 5).tolist()}); {advice}")
    steps = np.tile(region.input_lower, (horizon, 1)), np.tile(region.input_upper, (horizon, 1))
    tightening = TubeTightening(gain, a_k, rpi, check, region.error_lower.copy(),
                                region.error_upper.copy(), steps[0], steps[1])
    terminal = maximal_admissible_set(a_k, gain, (region.error_lower, region.error_upper),
                                      (region.input_lower, region.input_upper))
    return NonlinearTube(tightening, region, bound, spread, iteration, margin,
                         np.array(history), terminal)


# --- along a trajectory: one Z for every reference velocity of a speed envelope -------------

@dataclass(frozen=True, eq=False)
class NonlinearEnvelopeTube:
    """Z certified on the slipping robot for every reference (v_r, omega_r) of an envelope.

    With the centre loop ``A_mid + B_mid K`` and the envelope's entrywise radius R of
    A + B K (:mod:`rlmpc.control.envelope`), the deviation obeys, exactly,
    ``y+ = A_K(p) y + d_slip + rho`` with ``A_K(p) y in A_mid,K y + box(R |y|)``, rho in
    W(R, Z, envelope) (:func:`rlmpc.sets.remainder.envelope_remainder_bound`) and d_slip in
    D_slip(envelope). Certificate (a): ``A_mid,K Z + box(R r_Z) + D_slip + W subseteq Z``
    on every facet of Z (sufficient for every p of the envelope); (b): ``A_K,i Z + D_slip + W
    subseteq Z`` at each of the envelope's four vertices (sufficient under Euler, necessary
    under ZOH). Both with tolerance 0.

    Attributes:
        tube: an :class:`~rlmpc.control.envelope.EnvelopeTube` with this Z whose state box
            is R_e (the controller takes it as a given tube; ``input_region`` clips its
            feedback bounds to R_u).
        region, remainder, slip_spread, iterations, margin, history: as NonlinearTube.
        room: the worst slack of R + Z in E and R_u + K Z in U(k) - w_ff(k) along the
            reference it was designed with.
        terminal: O, robustly positively invariant for the nominal under K for every model
            of the envelope, inside R (:mod:`rlmpc.sets.robust_terminal`): the rows the
            trajectory QP puts on e_bar_1 (module docstring, "Terminal phase").
    """

    tube: object
    region: RemainderRegion
    remainder: RemainderBound
    slip_spread: FloatArray
    iterations: int
    margin: float
    history: FloatArray
    room: float
    terminal: RobustTerminalSet

    certified_on = "nonlinear"

    @property
    def z(self) -> Zonotope:
        return self.tube.z  # type: ignore[attr-defined]

    @property
    def gain(self) -> FloatArray:
        return self.tube.gain  # type: ignore[attr-defined]

    @property
    def input_region(self) -> tuple[FloatArray, FloatArray]:
        return self.region.input_lower, self.region.input_upper

    def summary(self) -> dict[str, object]:
        tube = self.tube
        return {**_certified_summary(self),
                "envelope": {"speed": list(tube.envelope.speed),  # type: ignore
                             "turn_rate": list(tube.envelope.turn_rate)},  # type: ignore
                "certificate": {"method": tube.check.method,  # type: ignore[attr-defined]
                                "facets": tube.check.facets,  # type: ignore[attr-defined]
                                "max_violation": tube.check.max_violation,  # type: ignore
                                "vertex_margin": tube.vertex_margin},  # type: ignore
                "nominal_boxes": {
                    "error": "R_e", "input": "R_u intersected with U(k) - w_ff(k) - K Z "
                    "(R_u itself: room > 0 along the reference)", "room": self.room},
                "terminal_set": self.terminal.as_dict()}


def _envelope_room(problem: TrackingProblem, region: RemainderRegion, z: Zonotope,
                   gain: FloatArray, samples: int) -> tuple[float, str]:
    """(worst slack, what) of R_e + Z in E and R_u + K Z in U(k) - w_ff(k), k < samples."""
    low, high = problem.feedback_bounds_along(0, samples)
    return _room(problem, region, z, gain, (low.max(axis=0), high.min(axis=0)))


def design_nonlinear_envelope_tube(problem: TrackingProblem, envelope: SpeedEnvelope,
                                   lqr: LinearQuadraticRegulator, region: RemainderRegion,
                                   slip_spread: ArrayLike, horizon: int,
                                   epsilon: float = 1e-5, margin: float = 0.02,
                                   cells: tuple[int, int] | None = None,
                                   subdivisions: tuple[int, ...] | None = None,
                                   max_iterations: int = 60,
                                   samples: int | None = None) -> NonlinearEnvelopeTube:
    """The fixed point Z of :class:`NonlinearEnvelopeTube` for ``lqr.k`` (the envelope's
    centre gain, :func:`rlmpc.control.envelope.centre_regulator`).

    Iterates ``Z_{i+1} = epsilon-mRPI(A_mid,K, (1 + margin)(D_slip + W(Z_i) + box(R r_{Z_i})))``
    from Z_0 = {0} and stops at the first Z_i passing certificates (a) and (b). Raises
    ParameterError before any set is computed for an argument of the wrong type or range
    (as :func:`design_nonlinear_tube`; cells within MAX_ENVELOPE_CELLS and sub-boxes times
    cells within MAX_REMAINDER_BOXES), and SetComputationError (one line, naming the
    component and what to change) when Z leaves the room R leaves in E or U(k) - w_ff(k)
    along the problem's reference, or when the iteration does not settle.
    """
    from ..model.interval_model import interval_enclosure
    from ..sets.remainder import (
        DEFAULT_ENVELOPE_CELLS,
        DEFAULT_ENVELOPE_SUBDIVISIONS,
        envelope_cells,
        envelope_remainder_bound,
    )
    from .envelope import EnvelopeTube, check_envelope_vertices
    spread, horizon, epsilon, margin, max_iterations = _design_arguments(
        problem, lqr, region, slip_spread, horizon, epsilon, margin, max_iterations)
    check_instance(envelope, SpeedEnvelope, "envelope", "pass SpeedEnvelope(speed=(v_min, "
                   "v_max), turn_rate=(w_min, w_max)) or SpeedEnvelope.of(reference, samples)")
    counts = check_cells(DEFAULT_ENVELOPE_CELLS if cells is None else cells)
    pieces = check_subdivisions(DEFAULT_ENVELOPE_SUBDIVISIONS if subdivisions is None
                                else subdivisions, cells=counts[0] * counts[1])
    model = problem.model
    if samples is None:
        samples = getattr(model.reference, "steps", 1) + horizon
    else:
        samples = check_count(samples, "samples", limits.MAX_STEPS + limits.MAX_HORIZON,
                              "MAX_STEPS + MAX_HORIZON", hint="the reference's samples the "
                              "room is checked along")
    gain = lqr.k
    a_mid, radius = interval_enclosure(model, envelope).closed_loop(gain)
    grid = envelope_cells(model, envelope, counts)
    named = f"the envelope {envelope.describe()}"
    advice = ("use a faster or gentler reference (higher v_min, smaller turn-rate range), "
              "the ZOH model, a smaller slip interval, a smaller region or gentler gains")

    def reach(z: Zonotope) -> FloatArray:
        return np.maximum(z.support(np.eye(3)), z.support(-np.eye(3)))

    def spread_box(z: Zonotope) -> Zonotope:
        half = np.nextafter(radius @ reach(z), np.inf)
        return Zonotope.box(-half, half)

    def compact(d: Zonotope) -> Zonotope:
        """The same set with its axis-aligned generators merged into one per axis (a sum
        of boxes is a box): fewer generators for the mRPI, the set unchanged."""
        g = d.generators
        aligned = np.count_nonzero(g, axis=0) <= 1
        half = np.abs(g[:, aligned]).sum(axis=1)
        rest = g[:, ~aligned]
        box = np.diag(half)[:, half > 0.0]
        return Zonotope(d.center, np.hstack([rest, box]))

    z = Zonotope(np.zeros(3), np.zeros((3, 0)))
    history: list[FloatArray] = []
    bound = envelope_remainder_bound(model, gain, z, region, grid, spread, pieces)
    for iteration in range(1, max_iterations + 1):
        disturbance = compact(bound.disturbance + spread_box(z)).scaled(1.0 + margin)
        rpi = minimal_rpi_approximation(a_mid, disturbance, epsilon)
        z = rpi.set
        history.append(z.halfwidths())
        slack, what = _envelope_room(problem, region, z, gain, samples)
        if slack <= 0.0:
            raise _no_fixed_point(f" {named}", iteration, z, slack, what, bound, advice)
        bound = envelope_remainder_bound(model, gain, z, region, grid, spread, pieces)
        check = check_invariance(a_mid, z, bound.disturbance + spread_box(z), tolerance=0.0)
        if check.invariant:
            vertex_checks = check_envelope_vertices(gain, z, bound.disturbance, model,
                                                    envelope, tolerance=0.0)  # type: ignore
            if all(vertex.invariant for vertex in vertex_checks):
                break
    else:
        raise SetComputationError(
            f"the nonlinear tube's fixed point for {named} did not settle in "
            f"{max_iterations} iterations (Z half-widths {np.round(history[-1], 5).tolist()}); "
            f"{advice}")
    kz = z.linear_map(gain)
    wheels = np.eye(2)
    upper_margin, lower_margin = kz.support(wheels), kz.support(-wheels)
    tube = EnvelopeTube(envelope, gain, a_mid, radius, rpi,  # type: ignore[arg-type]
                        np.nextafter(radius @ reach(z), np.inf), check, True, vertex_checks,
                        iteration, region.error_lower.copy(), region.error_upper.copy(),
                        np.maximum(upper_margin, lower_margin), None, None, lower_margin,
                        upper_margin)
    terminal = robust_admissible_set(a_mid, radius, gain,
                                     (region.error_lower, region.error_upper),
                                     (region.input_lower, region.input_upper))
    return NonlinearEnvelopeTube(tube, region, bound, spread, iteration, margin,
                                 np.array(history), slack, terminal)


def _certified_summary(tube: NonlinearTube | NonlinearEnvelopeTube) -> dict[str, object]:
    """What summary.json reports of any certified nonlinear tube: Z, the remainder bound,
    the slip interval, the region and the fixed point's iterations."""
    remainder = tube.remainder
    return {"certified_on": tube.certified_on, "z_halfwidths": tube.z.halfwidths().tolist(),
            "remainder_lower": remainder.lower.tolist(),
            "remainder_upper": remainder.upper.tolist(),
            "remainder_halfwidths": remainder.halfwidths.tolist(),
            "slip_set_halfwidths": remainder.slip_set.halfwidths().tolist(),
            "slip_spread": tube.slip_spread.tolist(), "region": tube.region.as_dict(),
            "iterations": tube.iterations}
