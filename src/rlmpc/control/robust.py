"""Robust tube LMPC (paper Eqs. 13-18) online, and the design of its tube.

:func:`design_tube` gives K, Z (the epsilon-mRPI of A_K for D, certified), E - Z and
U - K Z; :class:`RobustLMPC` plans the nominal with the tightened QP and applies the tube
law ``u = u_bar + K (e - e_bar)``, re-anchoring when the measured error leaves e_bar + Z
(the fallbacks, the command guard and the native step are those of
:mod:`rlmpc.control.controller`). Along a trajectory the tube comes from the speed envelope
(:mod:`rlmpc.control.envelope`) or, certified on the slipping robot, from
:mod:`rlmpc.control.nonlinear_tube`.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np

from .._checks import FloatArray, show
from ..affine import affine_into
from ..errors import ParameterError, SetComputationError
from ..model.problem import TrackingProblem
from ..sets.mrpi import minimal_rpi_approximation
from ..sets.robust_terminal import VERTEX_ROUNDING
from ..sets.terminal import InvariantFeasibleSet, invariant_feasible_set
from ..sets.tube import (
    TubeMembership,
    TubeTightening,
    certify_invariance,
    check_invariance,
    step_tightening,
    tighten_box,
)
from ..sets.zonotope import Zonotope
from .controller import ControllerBase, tube_output_maps, untightened_follower
from .design import ControllerDesign, InputBoxDesign
from .envelope import EnvelopeTube, check_tube_feedforward, design_envelope_tube
from .fallback import PlanFollower, plan_follower
from .laguerre import LaguerreBasis
from .lqr import LinearQuadraticRegulator
from .nonlinear_tube import NonlinearEnvelopeTube, NonlinearTube
from .qp import CondensedQP, condense, feasibility_slack
from .samples import TrajectorySamples, input_box_rule
from .step import ControlStep, PlanSource

__all__ = ["RobustLMPC", "Verification", "design_tube"]

_EMERGENCY = PlanSource.EMERGENCY


Verification = Literal["certificate", "facets"]


def design_tube(problem: TrackingProblem, lqr: LinearQuadraticRegulator, horizon: int,
                epsilon: float = 1e-5, flat_inflation: float = 1e-3,
                verification: Verification = "certificate") -> TubeTightening:
    """K, Z, the invariance check and E - Z, U - K Z (and the input-step box, with a wheel
    acceleration limit) for ``problem``.

    ``verification`` picks how ``A_K Z + D subseteq Z`` is checked (see
    :class:`~rlmpc.sets.tube.InvarianceCheck`): "certificate" (default) checks Rakovic et al.'s
    sufficient condition on the facets of D' (a fraction of a millisecond); "facets" checks
    the containment itself on every facet of Z (thousands; tens of milliseconds).

    Raises SetComputationError if Z fails its invariance check and EmptyTightenedSetError
    if a tightened set is empty.
    """
    if verification not in ("certificate", "facets"):
        raise ParameterError(
            f"verification must be 'certificate' or 'facets', got {verification!r}"
        )
    a_k = lqr.closed_loop
    rpi = minimal_rpi_approximation(a_k, problem.disturbance, epsilon, flat_inflation)
    if verification == "facets":
        check = check_invariance(a_k, rpi.set, problem.disturbance)
    else:
        check = certify_invariance(a_k, rpi, problem.disturbance)
    if not check.invariant:
        raise SetComputationError(
            f"Z fails its invariance check by {check.max_violation:.3g} (> {check.tolerance:g}); "
            "lower epsilon or report this model"
        )
    disturbance_bound = problem.disturbance.halfwidths()
    error_lower, error_upper = tighten_box(
        -problem.error_limit, problem.error_limit, rpi.set, "E - Z",
        f"the tube for D with half-widths {disturbance_bound.tolist()}",
    )
    lower, upper = problem.feedback_bounds
    feedback_lower, feedback_upper = tighten_box(
        np.tile(lower, (horizon, 1)), np.tile(upper, (horizon, 1)), rpi.set.linear_map(lqr.k),
        "U - K Z", f"K Z for D with half-widths {disturbance_bound.tolist()}",
    )
    if np.any(feedback_lower > 0.0) or np.any(feedback_upper < 0.0):
        raise SetComputationError(
            f"U - K Z = [{feedback_lower[0].tolist()}, {feedback_upper[0].tolist()}] excludes "
            "u = 0, so the nominal robot cannot follow the reference; shrink D or widen the "
            "wheel-speed bounds"
        )
    step_lower = step_upper = None
    step_limit = problem.wheel_step_limit
    if step_limit is not None:
        step_lower, step_upper = step_tightening(step_limit, lqr.k, a_k, rpi.set,
                                                 problem.disturbance, horizon)
    return TubeTightening(lqr.k, a_k, rpi, check, error_lower, error_upper,
                          feedback_lower, feedback_upper, step_lower, step_upper)


_COMPONENTS = ("e_x", "e_y", "e_theta", "u_l", "u_r")


def check_tube_horizon(rows: int, horizon: int) -> None:
    """A tube designed beforehand tightens ``rows`` horizon steps; the basis predicts
    ``horizon``: they must agree, or the QP's input rows and their bounds would not."""
    if rows != horizon:
        raise ParameterError(
            f"the tube was designed for horizon {rows} but the Laguerre basis has horizon "
            f"{horizon}; design the tube with horizon={horizon} or use a basis with "
            f"horizon={rows}")


def check_tube_room(problem: TrackingProblem, region: tuple[FloatArray, ...], z: Zonotope,
                    gain: FloatArray, feedback: tuple[FloatArray, FloatArray]) -> None:
    """The room check of a tube designed in place, for a certified tube designed beforehand:
    ``R_e + Z`` inside this problem's E and ``R_u + K Z`` inside ``feedback`` (its feedback
    box, or the tightest one along its reference), every component with slack > 0 as the
    design demands; else a one-line ParameterError naming the component. ``region`` is
    (R_e lower, R_e upper, R_u lower, R_u upper)."""
    eye3, eye2 = np.eye(3), np.eye(2)
    kz = z.linear_map(gain)
    reach_up = np.concatenate([region[1] + z.support(eye3), region[3] + kz.support(eye2)])
    reach_down = np.concatenate([region[0] - z.support(-eye3), region[2] - kz.support(-eye2)])
    high = np.concatenate([problem.error_limit, feedback[1]])
    low = np.concatenate([-problem.error_limit, feedback[0]])
    slack = np.minimum(high - reach_up, reach_down - low)
    if np.all(slack > 0.0):  # also False for a NaN
        return
    i = int(np.argmin(np.where(np.isnan(slack), -np.inf, slack)))
    raise ParameterError(
        f"the given tube's region plus Z reaches [{reach_down[i]:.6g}, {reach_up[i]:.6g}] in "
        f"{_COMPONENTS[i]}, which leaves this problem's {'E' if i < 3 else 'feedback box'} "
        f"[{low[i]:.6g}, {high[i]:.6g}] (slack {slack[i]:.3g}, must be > 0), so its "
        "certificate does not hold here: design the tube for this problem")


def _check_error_tightening(problem: TrackingProblem, tube: EnvelopeTube) -> None:
    """A linear envelope tube's nominal box lies inside this problem's E - Z (as a tube
    designed in place has it); else ParameterError naming the component."""
    z, eye = tube.z, np.eye(3)
    low = -problem.error_limit + z.support(-eye)
    high = problem.error_limit - z.support(eye)
    bad = np.flatnonzero(~((tube.error_lower >= low) & (tube.error_upper <= high)))
    if bad.size:
        i = int(bad[0])
        raise ParameterError(
            f"the given tube's nominal box [{tube.error_lower[i]:.6g}, "
            f"{tube.error_upper[i]:.6g}] in {_COMPONENTS[i]} leaves this problem's E - Z = "
            f"[{low[i]:.6g}, {high[i]:.6g}], so its certificate does not hold here (the tube "
            "was designed for a larger error box E): design the tube for this problem")


def _given_tube(tube: object, samples: TrajectorySamples, problem: TrackingProblem,
                horizon: int) -> EnvelopeTube:
    """A tube designed beforehand, checked to be for this envelope, gain and horizon, its
    nominal box checked against this problem's E - Z and its tightened input box against
    this reference's feedforward."""
    if not isinstance(tube, EnvelopeTube):
        raise ParameterError(f"tube must be an EnvelopeTube, got {show(tube)}")
    if tube.envelope != samples.envelope or not np.array_equal(tube.gain, samples.lqr.k):
        raise ParameterError(
            f"the tube is for the envelope {tube.envelope.describe()} and another gain; this "
            f"problem's envelope is {samples.envelope.describe()}: design its own (tube=None)")
    if tube.step_lower is not None:
        check_tube_horizon(int(tube.step_lower.shape[0]), horizon)
    check_tube_feedforward(problem, tube, samples.windows + horizon)
    return tube


def _certified_trajectory_rows(
        certified: NonlinearEnvelopeTube, samples: TrajectorySamples, inputs: InputBoxDesign,
        tube: EnvelopeTube, lqr: LinearQuadraticRegulator,
        primal_tolerance: float = 1e-9,
) -> tuple[InputBoxDesign, InputBoxDesign, tuple[FloatArray, FloatArray, FloatArray]]:
    """(the rule of the QP's input boxes, the rule of the emergency law's boxes, the rows on
    e_bar_1) of the certified trajectory controller (module docstring of
    :mod:`rlmpc.control.nonlinear_tube`); ``inputs`` is the rule of U(k) - w_ff(k) - K Z.

    The nominal input box of sample k is R_u intersected with U(k) - w_ff(k) - K Z; the
    emergency law u_bar = K e_bar keeps it unsaturated on O (checked: K O inside every
    sample's box), so it maps O into O. The QP's input box and O's rows are shrunk by twice
    the QP's feasibility slack, so every plan the QP's re-check accepts (DAQP's tolerance
    included) satisfies the unshrunk ones exactly. Raises a one-line ParameterError if the
    boxes do not intersect at some sample, SetComputationError if K O leaves one.
    """
    if not np.array_equal(tube.gain, lqr.k):
        raise ParameterError(
            "the certified tube's gain K is not the emergency law's (the envelope's centre "
            "LQR); design the tube with centre_regulator(problem, envelope)")
    region = certified.region
    tightened = samples.source(inputs).input_boxes()
    clamp = (region.input_lower, region.input_upper)
    emergency = input_box_rule(inputs.lower_margin, inputs.upper_margin, clamp)
    lower, upper = samples.source(emergency).input_boxes()
    empty = np.flatnonzero(np.any(lower >= upper, axis=1))
    if empty.size:
        k = int(empty[0])
        raise ParameterError(
            f"the region's input box R_u = [{region.input_lower.tolist()}, "
            f"{region.input_upper.tolist()}] rad/s and the tightened box U(k) - w_ff(k) - K Z = "
            f"[{np.round(tightened[0][k], 6).tolist()}, "
            f"{np.round(tightened[1][k], 6).tolist()}] rad/s do not intersect at sample {k}; "
            "use a smaller region or a slower reference")
    windows = samples.windows
    terminal = certified.terminal
    reach = terminal.vertices @ lqr.k.T  # K O's vertices: K O lies in their hull
    low_k, high_k = reach.min(axis=0), reach.max(axis=0)
    # O's rows imply K e in R_u exactly; the enumerated vertices carry rounding, so they
    # may cross R_u's side by a few ulps: 1e-12 of the box is rounding, more is a failure
    rounding = VERTEX_ROUNDING * float(np.max(np.abs(np.concatenate([lower, upper]))))
    outside = np.flatnonzero(np.any((low_k < lower[:windows] - rounding)
                                    | (high_k > upper[:windows] + rounding), axis=1))
    if outside.size:
        k = int(outside[0])
        raise SetComputationError(
            f"K O = [{np.round(low_k, 6).tolist()}, {np.round(high_k, 6).tolist()}] rad/s leaves "
            f"the certified input box [{np.round(lower[k], 6).tolist()}, "
            f"{np.round(upper[k], 6).tolist()}] at sample {k}, so the emergency law would "
            "saturate on O; use a smaller region input box or a slower reference")
    normals, offsets = terminal.normals, terminal.offsets
    box = region.error_lower, region.error_upper
    floor = np.minimum(normals * box[0], normals * box[1]).sum(axis=1)  # the row on R_e
    widest = max(float(np.max(upper - lower)), float(np.max(box[1] - box[0])),
                 float(np.max(offsets - floor)))
    shrink = 2.0 * feasibility_slack(primal_tolerance, widest)  # twice the QP's slack
    planned = input_box_rule(inputs.lower_margin, inputs.upper_margin, clamp, shrink)
    return planned, emergency, (normals, floor, offsets - shrink)


class _Settings(NamedTuple):
    """RobustLMPC's design settings (its arguments of the same names)."""

    epsilon: float
    flat_inflation: float
    verification: Verification
    max_iterations: int
    recovery: bool


class _TubeDesign(NamedTuple):
    """What a robust controller plans with: its tube, the certified tube it comes from (or
    None), the invariant feasible set of a certified circle's QP (or None), the follower of
    the nominal QP and, with recovery, LMPC's own follower for steps outside the tube."""

    tube: TubeTightening | EnvelopeTube
    certified: NonlinearTube | NonlinearEnvelopeTube | None
    invariant: InvariantFeasibleSet | None
    planner: PlanFollower
    outside: PlanFollower | None


def _step_box(tube: TubeTightening | EnvelopeTube) -> tuple[FloatArray, FloatArray] | None:
    """The tube's nominal input-step box, or None without a wheel acceleration limit."""
    if tube.step_lower is None or tube.step_upper is None:
        return None
    return tube.step_lower, tube.step_upper


def _invariant_rows(invariant: InvariantFeasibleSet, box: tuple[FloatArray, FloatArray]
                    ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(F_c, lower, upper) of the rows ``e_bar_1 in C``: the lower bound of each row is the
    one it has anyway on the nominal box ``box`` (R_e), min over the box of F_c e."""
    normals = invariant.normals
    lower = np.minimum(normals * box[0], normals * box[1]).sum(axis=1)
    return normals, lower, invariant.offsets


def _circle_tube(problem: TrackingProblem, lqr: LinearQuadraticRegulator, horizon: int,
                 given: object, settings: _Settings
                 ) -> tuple[TubeTightening, NonlinearTube | None]:
    """(the tube, the certified tube or None) on a constant model: :func:`design_tube`, or a
    :class:`NonlinearTube` designed beforehand, checked to be for this gain, horizon and
    problem (its region plus Z inside E and U)."""
    if given is None:
        return design_tube(problem, lqr, horizon, settings.epsilon, settings.flat_inflation,
                           settings.verification), None
    if not isinstance(given, NonlinearTube):
        raise ParameterError(
            f"on a constant model tube= takes a NonlinearTube (design_nonlinear_tube), "
            f"got {show(given)}; an EnvelopeTube is for a trajectory")
    if not np.array_equal(given.gain, lqr.k):
        raise ParameterError(
            "the certified tube was designed with another gain K than this problem's LQR; "
            "design it with LinearQuadraticRegulator(A, B, Q, R) of this problem")
    check_tube_horizon(int(given.tightening.feedback_lower.shape[0]), horizon)
    region = given.region
    check_tube_room(problem, (region.error_lower, region.error_upper, region.input_lower,
                              region.input_upper), given.z, given.gain, problem.feedback_bounds)
    return given.tightening, given


def _circle_design(problem: TrackingProblem, basis: LaguerreBasis,
                   lqr: LinearQuadraticRegulator, given: object, settings: _Settings
                   ) -> _TubeDesign:
    """The tube and followers on a constant model (one condensation shared by every QP).

    With a certified tube the nominal QP carries its terminal set's rows on e_bar_Np and the
    rows ``e_bar_1 in C`` of the QP's invariant feasible set C (computed on the QP with the
    terminal rows: recursive feasibility, proved in :mod:`rlmpc.sets.terminal`), and has no
    relaxed plan: that drops the state rows which keep e_bar in the region R the certificate
    holds on, so the chain is the shifted plan, then sat(K e_bar) in R_u."""
    tube, certified = _circle_tube(problem, lqr, basis.horizon, given, settings)
    a, b = problem.model.matrices
    condensation = condense(a, b, problem.q, problem.r, lqr.p, basis)
    error_box = tube.error_lower, tube.error_upper
    input_box = tube.feedback_lower, tube.feedback_upper
    iterations = settings.max_iterations
    invariant = None
    if certified is None:
        planner = plan_follower(problem, basis, lqr, error_box, input_box, _step_box(tube),
                                iterations, condensation)
    else:  # a certified tube has no input-step box (design_nonlinear_tube refuses a limit)
        terminal = certified.terminal_rows
        terminal_qp = CondensedQP(a, b, problem.q, problem.r, lqr.p, basis, error_box,
                                  input_box, max_iterations=iterations,
                                  condensation=condensation, terminal=terminal)
        invariant = invariant_feasible_set(terminal_qp, a, b, basis.first_input_map(),
                                           error_box)
        planner = plan_follower(problem, basis, lqr, error_box, input_box, None, iterations,
                                condensation, terminal, _invariant_rows(invariant, error_box),
                                relaxed=False)
    outside = (untightened_follower(problem, basis, lqr, None, iterations, condensation)
               if settings.recovery else None)
    return _TubeDesign(tube, certified, invariant, planner, outside)


def _envelope_tube(problem: TrackingProblem, samples: TrajectorySamples, horizon: int,
                   given: object, certified: NonlinearEnvelopeTube | None,
                   settings: _Settings) -> EnvelopeTube:
    """Along a trajectory, :func:`design_envelope_tube` for the samples' envelope, or a tube
    designed beforehand for it (e.g. once for every path a node receives), checked: a linear
    one's nominal box inside this problem's E - Z, a certified one's region plus Z inside E
    and the tightest feedback box along the reference."""
    if given is None:
        return design_envelope_tube(problem, samples.envelope, samples.lqr, horizon,
                                    settings.epsilon, settings.flat_inflation,
                                    settings.verification, samples=samples.windows + horizon)
    tube = _given_tube(given if certified is None else certified.tube, samples, problem,
                       horizon)
    if certified is None:
        _check_error_tightening(problem, tube)
    else:
        region = certified.region
        low, high = problem.feedback_bounds_along(0, samples.windows + horizon)
        check_tube_room(problem, (region.error_lower, region.error_upper,
                                  region.input_lower, region.input_upper),
                        certified.z, certified.gain, (low.max(axis=0), high.min(axis=0)))
    return tube


def _trajectory_design(problem: TrackingProblem, basis: LaguerreBasis,
                       samples: TrajectorySamples, given: object, settings: _Settings
                       ) -> _TubeDesign:
    """The tube and followers along a trajectory (one QP window per sample).

    The nominal input box of sample k is U(k) - w_ff(k) - K Z; with a certified envelope
    tube it is intersected with R_u, every window carries O's rows on e_bar_1 and there is
    no relaxed plan (it drops the rows that keep e_bar in O, and so in R): the chain is the
    optimal plan, the shifted plan, then u_bar = K e_bar (:func:`_certified_trajectory_rows`)."""
    if isinstance(given, NonlinearTube):
        raise ParameterError(
            "a NonlinearTube is built for a circle; along a trajectory give the envelope's "
            "tube (an EnvelopeTube, or a NonlinearEnvelopeTube from "
            "design_nonlinear_envelope_tube) or none")
    horizon, iterations = basis.horizon, settings.max_iterations
    certified = given if isinstance(given, NonlinearEnvelopeTube) else None
    tube = _envelope_tube(problem, samples, horizon, given, certified, settings)
    error_box = tube.error_lower, tube.error_upper
    # U(k) - K Z on each side: h_KZ(-e_l) raises the lower, h_KZ(e_l) lowers the upper
    inputs = input_box_rule(tube.feedback_lower_margin, tube.feedback_upper_margin)
    if certified is None:
        planner = samples.follower(problem, basis, error_box, inputs, _step_box(tube),
                                   iterations)
    else:
        inputs, emergency, rows = _certified_trajectory_rows(certified, samples, inputs, tube,
                                                             samples.lqr)
        planner = samples.follower(problem, basis, error_box, inputs, _step_box(tube),
                                   iterations, rows, emergency).without_relaxed()
    outside = (untightened_follower(problem, basis, samples.lqr, samples, iterations)
               if settings.recovery else None)
    return _TubeDesign(tube, certified, None, planner, outside)


class RobustLMPC(ControllerBase):
    """Tube-based robust LMPC (Eqs. 13-18).

    The nominal error e_bar starts at the first measured error (``reset``) and is propagated
    as ``e_bar+ = A e_bar + B u_bar`` (Eq. 15); the nominal QP is Eq. (12) from e_bar with
    E - Z and U(k) - K Z, and the applied input is ``u = u_bar + K (e - e_bar)`` (Eq. 14).
    When e - e_bar has left Z the nominal state is re-anchored first (module docstring;
    ``recovery=False`` turns that off, for a study of the plain tube law).

    On a sampled trajectory the tube is :func:`~rlmpc.control.envelope.design_envelope_tube` for
    ``problem.envelope`` (default: the smallest one holding the reference), and A, B, w_ff
    and the boxes follow the sample.

    ``tube``, a tube designed beforehand: on a circle a
    :class:`~rlmpc.control.nonlinear_tube.NonlinearTube` for this problem, used instead of
    :func:`design_tube` (its Z, its region R as the nominal boxes and its terminal set as rows
    on e_bar_Np); on a trajectory the :class:`~rlmpc.control.envelope.EnvelopeTube` of
    ``problem.envelope`` (a node's tube, designed once for every path it receives), or a
    :class:`~rlmpc.control.nonlinear_tube.NonlinearEnvelopeTube` for it: then the nominal
    boxes are R_e and R_u intersected with each sample's tightened box, every window's QP
    carries O's rows on e_bar_1, there is no relaxed QP, and the emergency law is
    ``u_bar = K e_bar`` unsaturated on O (the theorem of
    :mod:`rlmpc.control.nonlinear_tube`: from e_bar(0) in O every step keeps e_bar in O).

    Attributes:
        lqr: the centre LQR (K the tube's gain, P the terminal weight).
        tube: Z and the nominal boxes (a TubeTightening on a circle, an EnvelopeTube along a
            trajectory).
        certified: the tube certified on the slipping robot it was built from, or None.
        invariant: on a circle with a certified tube, the invariant feasible set C of the
            nominal QP (its rows ``e_bar_1 in C``, :attr:`invariant_rows`); else None.
        membership: the test ``e - e_bar in Z`` of the re-anchoring, or None without it.
    """

    robust = True

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 epsilon: float = 1e-5, flat_inflation: float = 1e-3,
                 max_iterations: int = 1000, verification: Verification = "certificate",
                 recovery: bool = True, native: bool | None = None,
                 tube: EnvelopeTube | NonlinearTube | NonlinearEnvelopeTube | None = None
                 ) -> None:
        super().__init__(problem, basis, max_iterations)
        n, m = 3, self._inputs
        settings = _Settings(epsilon, flat_inflation, verification, max_iterations, recovery)
        samples = self._samples
        design = (_circle_design(problem, self.basis, self.lqr, tube, settings)
                  if samples is None else
                  _trajectory_design(problem, self.basis, samples, tube, settings))
        self.tube: TubeTightening | EnvelopeTube = design.tube
        self.certified: NonlinearTube | NonlinearEnvelopeTube | None = design.certified
        self.invariant: InvariantFeasibleSet | None = design.invariant
        self._outside = design.outside
        self._set_up_commands(design.planner, outputs=3 * m + n)
        self.membership = TubeMembership(self.tube.z) if recovery else None
        self._membership_gauge = self.membership.gauge if self.membership is not None else None
        self.nominal = np.zeros(n)
        # One affine map of [u_bar; e; e_bar] gives, row blocks in this order, the command
        # w = w_ff + u, Eq. (14)'s u = u_bar + K (e - e_bar), u_bar itself and Eq. (15)'s
        # e_bar+ = A e_bar + B u_bar; with u_bar = L_0 eta it acts on the plan directly.
        # A time-varying problem builds it at each sample from A(k), B(k) (_select_model).
        self._input_map, self._plan_map = self._tube_maps(*self._model_at(0))
        # The first input step is measured from u(k-1) - K (e - e_bar) (module docstring of
        # rlmpc.sets.tube): [I, -K, K] [w(k-1); e; e_bar] - w_ff.
        self._ref_map = np.asfortranarray(np.hstack([np.eye(m), -self.lqr.k, self.lqr.k]))
        self._ref_base = -self._feedforward
        self._use_native(native)

    @property
    def invariant_rows(self) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """(F_c, lower, upper) of the rows ``e_bar_1 in C`` (C = :attr:`invariant`), with the
        lower bound each row has anyway on R_e; None without a certified tube."""
        if self.invariant is None:
            return None
        return _invariant_rows(self.invariant, (self.tube.error_lower, self.tube.error_upper))

    def _restart(self, e0: FloatArray) -> None:
        """e_bar = e(0), and LMPC's follower forgets its plan too."""
        self.nominal = e0.copy()
        if self._outside is not None:
            self._outside.reset()

    def _select_model(self, k: int) -> None:
        """The input-step reference's base -w_ff(k) and the output maps of A(k), B(k)."""
        self._ref_base = -self._feedforward
        self._input_map, self._plan_map = self._tube_maps(*self._model_at(k))

    def _model_at(self, k: int) -> tuple[FloatArray, FloatArray]:
        """(A, B) of sample k (the constant model's on a circle)."""
        samples = self._samples
        return self.problem.model.matrices if samples is None else samples.model_at(k)

    def _design(self) -> ControllerDesign:
        samples, membership = self._samples, self.membership
        outside = self._outside if membership is not None else None
        inner = None if membership is None else membership.inner_directions
        ellipsoid = None if outside is None or inner is None else membership.ellipsoid  # type: ignore[union-attr]
        # rows: one facet of each pair of Z
        gauge = None if outside is None else membership.z.half_gauge_directions.T  # type: ignore[union-attr]
        maps: dict[str, FloatArray | None] = (  # along a trajectory: built per sample in C
            {"input_map_t": self._input_map.T, "plan_map_t": self._plan_map.T}
            if samples is None else {"input_map_t": None, "plan_map_t": None})
        return ControllerDesign(
            robust=1, **self._common_design(),
            outside=None if outside is None else outside.design(), **maps,
            ref_map=self._ref_map.T,
            inner_count=0 if outside is None or inner is None else inner.shape[0],
            gauge_count=0 if gauge is None else gauge.shape[0],
            inner=None if outside is None else inner, gauge=gauge,
            centre=None if outside is None else membership.centre,  # type: ignore[union-attr]
            gauge_limit=1.0 if outside is None else membership.limit,  # type: ignore[union-attr]
            ellipsoid=None if ellipsoid is None else ellipsoid[0],
            ellipsoid_limit=0.0 if ellipsoid is None else ellipsoid[1])

    def _tube_maps(self, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
        return tube_output_maps(self.lqr.k, a, b, self._planner.first)

    def _reference(self, e: FloatArray, nominal: FloatArray) -> FloatArray | None:
        if self._steps_free:
            return None
        ref = np.empty(self._inputs)
        affine_into(ref, self._ref_map, self._ref_base, self._guard.previous, e, nominal)
        return ref

    @property
    def nominal(self) -> FloatArray:
        """The nominal error e_bar (Eq. 15) the next step starts from."""
        if self._native is not None:
            return np.array(self._native.nominal())  # type: ignore[attr-defined]
        return self._nominal

    @nominal.setter
    def nominal(self, value: FloatArray) -> None:
        self._nominal = value

    def step_measured(self, e: FloatArray) -> ControlStep:
        """:meth:`step` for an e already checked (a finite contiguous float64 (3,) array)."""
        if self._native is not None:
            return self._step_native(e)
        if self._samples is not None:
            self._select(self._k)
        nominal = self._nominal
        outside = self._outside
        recovered = outside is not None and self._membership_gauge(e, nominal) > 0.0
        if recovered:  # re-anchor e_bar = e and plan as LMPC (module docstring)
            assert outside is not None  # for the type checker: recovered implies it
            nominal = e
            if self._samples is not None:
                outside.select(self._k)
            outside.adopt(self._planner.current_plan)  # the plan applied last, to shift
            v, source, solution = outside.plan(e, self._reference(e, e))
            self._planner.adopt(outside.current_plan)
        elif self._steps_free:
            v, source, solution = self._planner.plan(nominal)
        else:
            v, source, solution = self._planner.plan(nominal, self._reference(e, nominal))
        out = np.empty(self._output_base.size)
        affine_into(out, self._input_map if source is _EMERGENCY else self._plan_map,
                    self._output_base, v, e, nominal)
        m = self._inputs
        saturated = self._guard.apply(out, e)
        self._nominal = out[3 * m:]
        self._k += 1
        return ControlStep(out[:m], out[m:2 * m], out[2 * m:3 * m], solution.status, source,
                           solution.iterations, solution.solve_time, saturated, recovered)
