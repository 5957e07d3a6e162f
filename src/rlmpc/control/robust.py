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

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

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
from .controller import ControllerBase, check_controller_arguments, tube_output_maps
from .design import ControllerDesign, InputBoxDesign
from .envelope import EnvelopeTube, check_tube_feedforward, design_envelope_tube
from .fallback import plan_follower, untightened_steps
from .laguerre import LaguerreBasis
from .lqr import LinearQuadraticRegulator
from .nonlinear_tube import NonlinearEnvelopeTube, NonlinearTube
from .qp import condense, feasibility_slack
from .samples import TrajectorySamples, input_box_rule
from .step import CommandGuard, ControlStep, PlanSource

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
    """

    robust = True

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 epsilon: float = 1e-5, flat_inflation: float = 1e-3,
                 max_iterations: int = 1000, verification: Verification = "certificate",
                 recovery: bool = True, native: bool | None = None,
                 tube: EnvelopeTube | NonlinearTube | NonlinearEnvelopeTube | None = None
                 ) -> None:
        check_controller_arguments(problem, basis, max_iterations)
        self.problem = problem
        self.basis = LaguerreBasis() if basis is None else basis
        steps = self.basis.horizon
        n, m = 3, 2
        self._samples = None if not problem.model.time_varying else TrajectorySamples(
            problem, self.basis)
        samples = self._samples
        untightened = (-problem.error_limit, problem.error_limit)
        self.tube: TubeTightening | EnvelopeTube
        if samples is None:
            if tube is not None and not isinstance(tube, NonlinearTube):
                raise ParameterError(
                    f"on a constant model tube= takes a NonlinearTube (design_nonlinear_tube), "
                    f"got {show(tube)}; an EnvelopeTube is for a trajectory")
            a, b = problem.model.matrices
            self.lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
            terminal = None
            if tube is None:
                tube = design_tube(problem, self.lqr, steps, epsilon, flat_inflation,
                                   verification)
            else:
                if not np.array_equal(tube.gain, self.lqr.k):  # type: ignore[attr-defined]
                    raise ParameterError(
                        "the certified tube was designed with another gain K than this "
                        "problem's LQR; design it with LinearQuadraticRegulator(A, B, Q, R) "
                        "of this problem")
                check_tube_horizon(int(tube.tightening.feedback_lower.shape[0]), steps)
                region = tube.region
                check_tube_room(problem, (region.error_lower, region.error_upper,
                                          region.input_lower, region.input_upper),
                                tube.z, tube.gain, problem.feedback_bounds)
                self.certified = tube
                terminal = tube.terminal_rows  # type: ignore[attr-defined]
                tube = tube.tightening  # type: ignore[attr-defined]
            self.tube = tube
            condensation = condense(a, b, problem.q, problem.r, self.lqr.p, self.basis)
            self._planner = plan_follower(
                problem, self.basis, self.lqr, (tube.error_lower, tube.error_upper),
                (tube.feedback_lower, tube.feedback_upper),
                None if tube.step_lower is None or tube.step_upper is None
                else (tube.step_lower, tube.step_upper), max_iterations, condensation,
                terminal)
            self.invariant: InvariantFeasibleSet | None = None
            if terminal is not None:
                # rows e_bar_1 in C, C invariant for the QP: recursive feasibility, proved
                # (rlmpc.sets.terminal); computed on the QP's own rows, then added to them
                self.invariant = invariant_feasible_set(
                    self._planner.qp, a, b, self._planner.first,
                    (tube.error_lower, tube.error_upper))
                self._planner = plan_follower(
                    problem, self.basis, self.lqr, (tube.error_lower, tube.error_upper),
                    (tube.feedback_lower, tube.feedback_upper), None, max_iterations,
                    condensation, terminal, self.invariant_rows)
                # no relaxed plan: it drops the state rows that keep e_bar in the region R
                # the certificate holds on; the chain is shifted plan, then sat(K e_bar) in R_u
                self._planner.relaxed = None
            # Outside the tube: LMPC's own problem, on the untightened E and U.
            lower, upper = problem.feedback_bounds
            self._outside = plan_follower(
                problem, self.basis, self.lqr, untightened,
                (np.tile(lower, (steps, 1)), np.tile(upper, (steps, 1))),
                untightened_steps(problem, steps), max_iterations,
                condensation) if recovery else None
            self._feedforward = problem.model.feedforward
            first_model = a, b
        else:
            if isinstance(tube, NonlinearTube):
                raise ParameterError(
                    "a NonlinearTube is built for a circle; along a trajectory give the "
                    "envelope's tube (an EnvelopeTube, or a NonlinearEnvelopeTube from "
                    "design_nonlinear_envelope_tube) or none")
            self.lqr = samples.lqr
            certified = tube if isinstance(tube, NonlinearEnvelopeTube) else None
            if tube is None:
                envelope_tube = design_envelope_tube(
                    problem, samples.envelope, self.lqr, steps, epsilon, flat_inflation,
                    verification, samples=samples.windows + steps)
            else:  # designed once for the envelope, e.g. for every path a node receives
                envelope_tube = _given_tube(tube if certified is None else certified.tube,
                                            samples, problem, steps)
                if certified is None:
                    _check_error_tightening(problem, envelope_tube)
                else:
                    region = certified.region
                    low, high = problem.feedback_bounds_along(0, samples.windows + steps)
                    check_tube_room(problem, (region.error_lower, region.error_upper,
                                              region.input_lower, region.input_upper),
                                    certified.z, certified.gain,
                                    (low.max(axis=0), high.min(axis=0)))
            self.tube = envelope_tube
            # U(k) - K Z on each side: h_KZ(-e_l) raises the lower, h_KZ(e_l) lowers the upper
            inputs = input_box_rule(envelope_tube.feedback_lower_margin,
                                    envelope_tube.feedback_upper_margin)
            rows = emergency = None
            if certified is not None:  # R_e, R_u and O's rows (module docstring)
                self.certified = certified
                inputs, emergency, rows = _certified_trajectory_rows(
                    certified, samples, inputs, envelope_tube, self.lqr)
            self._planner = samples.follower(
                problem, self.basis, (envelope_tube.error_lower, envelope_tube.error_upper),
                inputs,
                None if envelope_tube.step_lower is None or envelope_tube.step_upper is None
                else (envelope_tube.step_lower, envelope_tube.step_upper), max_iterations,
                rows, emergency)
            if certified is not None:
                # no relaxed plan: it drops the rows that keep e_bar in O (and so in R); the
                # chain is the optimal plan, the shifted plan, then u_bar = K e_bar
                self._planner.relaxed = None
            self._outside = samples.follower(
                problem, self.basis, untightened, input_box_rule(),
                untightened_steps(problem, steps), max_iterations) if recovery else None
            self._feedforward = samples.feedforward[0]
            first_model = samples.model_at(0)
        self.qp = self._planner.qp
        self._guard = CommandGuard(problem, self._feedforward)
        self.membership = TubeMembership(self.tube.z) if recovery else None
        self._membership_gauge = self.membership.gauge if self.membership is not None else None
        self._steps_free = problem.wheel_step_limit is None
        self.nominal = np.zeros(n)
        # One affine map of [u_bar; e; e_bar] gives, row blocks in this order, the command
        # w = w_ff + u, Eq. (14)'s u = u_bar + K (e - e_bar), u_bar itself and Eq. (15)'s
        # e_bar+ = A e_bar + B u_bar; with u_bar = L_0 eta it acts on the plan directly.
        # A time-varying problem builds it at each sample from A(k), B(k) (_select).
        self._input_map, self._plan_map = self._tube_maps(*first_model)
        self._output_zeros = np.zeros(2 * m + n)  # [u; u_bar; e_bar+] have no base
        self._output_base = np.concatenate([self._feedforward, self._output_zeros])
        # The first input step is measured from u(k-1) - K (e - e_bar) (module docstring of
        # rlmpc.sets.tube): [I, -K, K] [w(k-1); e; e_bar] - w_ff.
        self._ref_map = np.asfortranarray(np.hstack([np.eye(m), -self.lqr.k, self.lqr.k]))
        self._ref_base = -self._feedforward
        self._inputs = m
        self._ready = False
        self._k = 0
        self._outputs = 3 * m + n
        self._use_native(native)

    @property
    def invariant_rows(self) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """(F_c, lower, upper) of the rows ``e_bar_1 in C`` (C = :attr:`invariant`), with the
        lower bound each row has anyway on R_e; None without a certified tube."""
        invariant = getattr(self, "invariant", None)
        if invariant is None:
            return None
        box = self.tube.error_lower, self.tube.error_upper
        normals = invariant.normals
        lower = np.minimum(normals * box[0], normals * box[1]).sum(axis=1)
        return normals, lower, invariant.offsets

    def reset(self, error: ArrayLike, wheel_speeds: ArrayLike | None = None,
              start: int = 0) -> None:
        """Start a run: e_bar = e(0), so e - e_bar = 0 lies in Z. ``wheel_speeds`` is the
        command the robot runs at now, for the acceleration limit; by default the
        feedforward. ``start`` is the sample of a trajectory the run starts at."""
        e0, k, feedforward, previous = self._checked_reset(error, wheel_speeds, start)
        self._k = k  # from here on nothing can fail
        if self._samples is not None:
            self._select(k)
        self.nominal = e0.copy()
        self._guard.reset(previous, feedforward)
        self._planner.reset()
        if self._outside is not None:
            self._outside.reset()
        self._ready = True

    def _select(self, k: int) -> None:
        samples = self._samples
        assert samples is not None  # only called on a time-varying problem
        samples.check_sample(k)
        self._planner.select(k)
        self._feedforward = self._guard.feedforward = samples.feedforward[k]
        self._ref_base = -self._feedforward
        self._output_base = np.concatenate([self._feedforward, self._output_zeros])
        self._input_map, self._plan_map = self._tube_maps(*samples.model_at(k))

    def _design(self) -> ControllerDesign:
        samples, membership = self._samples, self.membership
        outside = self._outside if membership is not None else None
        inner = None if membership is None else membership.inner_directions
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
            gauge_limit=1.0 if outside is None else membership.limit)  # type: ignore[union-attr]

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
