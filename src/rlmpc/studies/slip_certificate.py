"""Certificates on the exact slipping robot from where it starts, and the largest slip
interval they hold for (:mod:`rlmpc.sets.funnel` for the sets and what they prove).

The controller certified is the tube controller whose nominal is the exact error dynamics
under the nominal slip, ``e_bar(k+1) = F(e_bar(k), u_bar(k))`` (the exact arc), with the
nominal law u_bar = K_nom e_bar (K_nom the LQR of (Q, 4 R): NOMINAL_INPUT_WEIGHT) saturated
so that the tube's commands w_ff + u_bar + K Z_k stay inside the wheel limits, and whose
ancillary law is w = w_ff + u_bar + K (e - e_bar) with the paper's K (Mayne, Kerrigan, van
Wyk and Falugi 2011: the nominal follows the nonlinear model, the ancillary gain is
linearised about it). Once the nominal is handed over to the invariant tube at 0 the
command is w_ff + K e for ever. The controller is feasible at every step: there is nothing
to solve, the nominal is computed once from e(0).

On a circle from one start e(0) (:func:`certify_circle`): e_bar(0) = e(0), Z_0 = {0}; the
funnel Z_k of :func:`rlmpc.sets.funnel.propagate` follows the nominal until
``e_bar(k*) + Z_{k*} subseteq Z_inf``, the tube invariant at nominal 0
(:func:`rlmpc.sets.funnel.invariant_tube`). Proved, for every slip sequence in
[ibar - delta, ibar + delta] per wheel (on the total wheel speed) and real arithmetic on the
robot: e(k) in e_bar(k) + Z_k for k <= k*, e(k) in Z_inf for k >= k*, e(k) in E and
|w(k)| <= the wheel limit for every k.

Along a periodic trajectory from a box of starts X_0 (:func:`certify_periodic`): e_bar = 0,
Z_0 = X_0; the funnel runs one period L and ``Z_L subseteq Z_0`` is checked (boxes,
outward rounded). The sample maps repeat with the period, and each Z_{k+1} encloses the
image of every point of Z_k, so by induction e(jL + k) in Z_k for every lap j: the same
statement for every slip sequence, for ever, from every e(0) in X_0 at sample 0.

:func:`largest_slip` bisects delta between a certified and a refused value; every value
it reports as certified has its own certificate (nothing is interpolated).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, as_vector
from ..control.funnel_law import FunnelLaw
from ..control.lqr import LinearQuadraticRegulator
from ..errors import ParameterError, SetComputationError
from ..model.problem import TrackingProblem
from ..sets.funnel import (
    DEFAULT_SUBDIVISIONS,
    ClosedLoop,
    Funnel,
    InvariantTube,
    SampleStep,
    StepMargins,
    contained_in,
    invariant_tube,
    margins,
    propagate,
)
from ..sets.zonotope import Zonotope

__all__ = ["PAPER_START", "CircleCertificate", "PeriodicCertificate", "SlipFrontier",
           "certify_circle", "certify_periodic", "funnel_law", "largest_slip", "paper_gain",
           "start_frontier"]

PAPER_START = (-0.10, -0.20, -0.20)  # e(0) of the paper's circle experiment, m, m, rad
INVARIANT_SUBDIVISIONS = (10, 10, 10, 3, 3)  # pieces of (y, Delta i) for Z_inf
FUNNEL_SUBDIVISIONS = (8, 8, 8, 2, 2)  # pieces of (y, Delta i) for each Z_k of a funnel
FUNNEL_GENERATORS = 80  # generators of each Z_k after order reduction
INVARIANT_MARGIN = 0.2  # relative inflation of D(Z) in Z_inf's fixed point: room for the
# funnel's own sets (reduced in order, coarser subdivision) to fit inside it
MAX_TRANSIENT = 400  # samples the funnel may take to reach Z_inf


# The nominal law's input weight relative to R: with the paper's own gain the nominal's
# heading error swings from -0.2 to +0.45 rad at sample 2 from the paper's start, leaving no
# room for the tube inside |e_theta| <= 0.5; the LQR of (Q, 4 R) swings to +0.37 rad.
NOMINAL_INPUT_WEIGHT = 4.0


def paper_gain(problem: TrackingProblem, input_weight: float = 1.0) -> FloatArray:
    """K of the LQR of (A, B, Q, input_weight R) of the problem's model at its first sample
    (input_weight 1: the tube gain of the paper's robust LMPC)."""
    a, b = problem.model.matrices_along(0, 1)
    return LinearQuadraticRegulator(a[0], b[0], problem.q, input_weight * problem.r).k


def _loop(problem: TrackingProblem, gain: FloatArray, spread: float) -> ClosedLoop:
    low, high = problem.wheel_speed_bounds
    if low != -high:
        raise ParameterError(f"the certificate takes symmetric wheel limits, got [{low}, "
                             f"{high}] rad/s; give -w_max <= w <= w_max")
    return ClosedLoop(problem.model.robot, problem.model.ts, gain, [spread, spread],
                      float(high), problem.error_limit)


@dataclass(frozen=True, eq=False)
class CircleCertificate:
    """What :func:`certify_circle` proved (module docstring).

    Attributes:
        slip_spread: delta (one for both wheels).
        gain: K.
        initial_error: e(0) (the centre of the start box e_bar(0) + Z_0).
        nominal: e_bar(0) .. e_bar(k*), (k* + 1, 3).
        nominal_inputs: u_bar(0) .. u_bar(k* - 1), (k*, 2).
        funnel: Z_0 .. Z_{k*} and each sample's margins.
        handoff: k*, the first sample with e_bar(k*) + Z_{k*} inside Z_inf.
        handoff_slack: contained_in(Z_{k*}, Z_inf, e_bar(k*)) (> 0).
        invariant: Z_inf at nominal 0 with its check.
        seconds: time taken.
    """

    slip_spread: float
    gain: FloatArray
    initial_error: FloatArray
    nominal: FloatArray
    nominal_inputs: FloatArray
    funnel: Funnel
    handoff: int
    handoff_slack: float
    invariant: InvariantTube
    seconds: float

    def command(self, k: int, e: FloatArray) -> FloatArray:
        """The feedback u(k) = u_bar(k) + K (e - e_bar(k)) (K e from the handoff on)."""
        if k < self.handoff:
            return self.nominal_inputs[k] + self.gain @ (e - self.nominal[k])
        return self.gain @ e

    def tube(self, k: int) -> tuple[FloatArray, Zonotope]:
        """(e_bar(k), Z_k): the set e(k) is proved to lie in is e_bar(k) + Z_k."""
        if k < self.handoff:
            return self.nominal[k], self.funnel.sets[k]
        return np.zeros(3), self.invariant.set

    def summary(self) -> dict[str, object]:
        """The certificate's numbers for summary.json."""
        error_margin = min([m.error for m in self.funnel.margins[: self.handoff]]
                           + [self.invariant.margins.error])
        wheel_margin = min([m.wheel for m in self.funnel.margins[: self.handoff]]
                           + [self.invariant.margins.wheel])
        return {
            "certified_on": "nonlinear",
            "kind": "funnel to an invariant tube at nominal 0",
            "slip_spread": self.slip_spread,
            "initial_error": self.initial_error.tolist(),
            "start_halfwidths": self.funnel.halfwidths()[0].tolist(),
            "gain": self.gain.tolist(),
            "handoff_sample": self.handoff,
            "handoff_slack": self.handoff_slack,
            "funnel_halfwidths": self.funnel.halfwidths()[: self.handoff + 1].tolist(),
            "invariant_halfwidths": self.invariant.set.halfwidths().tolist(),
            "invariant_generators": self.invariant.set.order,
            "invariant_slack": self.invariant.slack,
            "error_margin": error_margin,
            "wheel_margin": wheel_margin,
            "seconds": self.seconds,
            "proved": ("for every slip sequence in nominal +- slip_spread per wheel, on the "
                       "total wheel speed, under w = w_ff + u_bar + K (e - e_bar) from "
                       "initial_error (u_bar, e_bar the nominal; K e from the handoff): e(k) in "
                       "e_bar(k) + Z_k for k < handoff_sample and in Z_inf after, inside E, "
                       "with every wheel command within the limits, for ever"),
        }


def _refusal(what: str, spread: float, k: int, margin: StepMargins) -> SetComputationError:
    error, wheel = margin.error, margin.wheel
    component = (("e_x", "e_y", "e_theta")[margin.error_component]
                 if error <= 0.0 else ("w_l", "w_r")[margin.wheel_component])
    return SetComputationError(
        f"{what} is not certified for slip +-{spread:g}: at sample {k} the tube leaves the "
        f"limit of {component} (error slack {error:.3g}, wheel slack {wheel:.3g}); use a "
        "smaller slip interval, a smaller start or other gains")


NOMINAL_ROOM = 0.01  # rad/s the saturated nominal input keeps from the wheel limits


def _nominal_input(loop: ClosedLoop, wanted: FloatArray, feedforward: FloatArray,
                   z: Zonotope) -> FloatArray:
    """u_bar = K e_bar, saturated so that w_ff + u_bar + K Z stays NOMINAL_ROOM inside the
    wheel limits where that is possible (elsewhere the margins refuse the sample)."""
    kz = z.linear_map(loop.gain)
    reach = np.abs(kz.generators).sum(axis=1)
    low = -loop.wheel_limit - feedforward - kz.center + reach + NOMINAL_ROOM
    high = loop.wheel_limit - feedforward - kz.center - reach - NOMINAL_ROOM
    return np.minimum(np.maximum(wanted, low), np.maximum(high, low))


def certify_circle(problem: TrackingProblem, spread: float, initial_error: ArrayLike,
                   gain: ArrayLike | None = None, nominal_gain: ArrayLike | None = None,
                   subdivisions: tuple[int, ...] = FUNNEL_SUBDIVISIONS,
                   invariant_margin: float = INVARIANT_MARGIN,
                   max_generators: int = FUNNEL_GENERATORS,
                   start_halfwidths: ArrayLike = (0.0, 0.0, 0.0),
                   invariant_subdivisions: tuple[int, ...] = INVARIANT_SUBDIVISIONS
                   ) -> CircleCertificate:
    """The certificate of the module docstring on a circle, or SetComputationError (one
    line) naming the sample and the limit where it fails.

    ``gain``: the ancillary K (default: the paper's LQR); ``nominal_gain``: K_nom (default:
    the LQR of (Q, NOMINAL_INPUT_WEIGHT R)); ``subdivisions`` and ``max_generators``: of
    each funnel set; ``invariant_margin``: the inflation in Z_inf's fixed point;
    ``start_halfwidths``: Z_0 = the box +-h, so that every e(0) in initial_error + Z_0 is
    covered (0: the one start); ``invariant_subdivisions``: of Z_inf's remainder (finer
    pieces certify larger slip intervals, at a cost growing with their product)."""
    tic = time.perf_counter()
    if problem.model.time_varying:
        raise ParameterError("certify_circle takes a circle; along a periodic trajectory use "
                             "certify_periodic")
    e0 = as_vector(initial_error, "initial_error", 3)
    k = paper_gain(problem) if gain is None else np.asarray(gain, dtype=np.float64)
    k_nominal = (paper_gain(problem, NOMINAL_INPUT_WEIGHT) if nominal_gain is None
                 else np.asarray(nominal_gain, dtype=np.float64))
    loop = _loop(problem, k, spread)
    model = problem.model
    v_r, w_r, w_ff = model.reference.speed, model.reference.turn_rate, model.feedforward
    half = np.abs(as_vector(start_halfwidths, "start_halfwidths", 3))
    start = Zonotope.box(-half, half)  # Z_0: e(0) anywhere in e_bar(0) + Z_0
    where = f"the start {e0.tolist()}" + (f" +- {half.tolist()}" if np.any(half > 0.0) else "")
    first = SampleStep(v_r, w_r, w_ff, e0, _nominal_input(loop, k_nominal @ e0, w_ff, start),
                       e0)
    if not margins(loop, first, start).holds:  # refused before any set is computed
        raise _refusal(where, spread, 0, margins(loop, first, start))
    invariant = invariant_tube(loop, SampleStep.at_rest(v_r, w_r, w_ff),
                               margin=invariant_margin, subdivisions=invariant_subdivisions)
    nominal, inputs, steps = [e0], [], []
    funnel = propagate(loop, [], start, stop_on_failure=True)
    for sample in range(MAX_TRANSIENT):
        e_bar = nominal[-1]
        slack = contained_in(funnel.sets[-1], invariant.set, e_bar)
        if slack > 0.0:
            return CircleCertificate(float(spread), k, e0, np.array(nominal),
                                     np.array(inputs).reshape(-1, 2), funnel, sample,
                                     slack, invariant, time.perf_counter() - tic)
        u_bar = _nominal_input(loop, k_nominal @ e_bar, w_ff, funnel.sets[-1])
        e_next = model.sampled_error(e_bar, u_bar, sample * model.ts)
        steps.append(SampleStep(v_r, w_r, w_ff, e_bar, u_bar, e_next))
        more = propagate(loop, steps[-1:], funnel.sets[-1], max_generators,
                         stop_on_failure=True, subdivisions=subdivisions)
        if not more.holds:
            raise _refusal(where, spread, sample, more.margins[0])
        funnel = Funnel(funnel.sets + more.sets[1:], funnel.margins + more.margins, None)
        nominal.append(e_next)
        inputs.append(u_bar)
    raise SetComputationError(
        f"the funnel from {e0.tolist()} did not enter the invariant tube within "
        f"{MAX_TRANSIENT} samples for slip +-{spread:g}; use a smaller slip interval")


@dataclass(frozen=True, eq=False)
class PeriodicCertificate:
    """What :func:`certify_periodic` proved (module docstring).

    Attributes:
        slip_spread, gain: delta and K.
        start_halfwidths: X_0 = box(-h, h).
        funnel: Z_0 .. Z_L over one period.
        return_slack: min over components of (h - |Z_L|'s box), > 0 (Z_L inside X_0).
        seconds: time taken.
    """

    slip_spread: float
    gain: FloatArray
    start_halfwidths: FloatArray
    funnel: Funnel
    return_slack: float
    seconds: float

    def tube(self, k: int) -> tuple[FloatArray, Zonotope]:
        """(0, Z_{k mod L})."""
        return np.zeros(3), self.funnel.sets[k % (len(self.funnel.sets) - 1)]

    def summary(self) -> dict[str, object]:
        widths = self.funnel.halfwidths()
        return {
            "certified_on": "nonlinear",
            "kind": "periodic funnel around the reference",
            "slip_spread": self.slip_spread,
            "start_halfwidths": self.start_halfwidths.tolist(),
            "gain": self.gain.tolist(),
            "period_samples": len(self.funnel.sets) - 1,
            "largest_halfwidths": widths.max(axis=0).tolist(),
            "last_halfwidths": widths[-1].tolist(),
            "return_slack": self.return_slack,
            "error_margin": min(m.error for m in self.funnel.margins),
            "wheel_margin": min(m.wheel for m in self.funnel.margins),
            "seconds": self.seconds,
            "proved": ("for every slip sequence in nominal +- slip_spread per wheel, on the "
                       "total wheel speed, under w = w_ff + K e from every e(0) in the start "
                       "box at sample 0, on the reference repeated lap after lap: e(k) in "
                       "Z_(k mod period), inside E, with every wheel command within the "
                       "limits, for ever"),
        }


def certify_periodic(problem: TrackingProblem, spread: float, start_halfwidths: ArrayLike,
                     gain: ArrayLike | None = None,
                     subdivisions: tuple[int, ...] = DEFAULT_SUBDIVISIONS
                     ) -> PeriodicCertificate:
    """The periodic certificate of the module docstring over the problem's sampled
    reference (one period), or SetComputationError naming the sample and limit."""
    tic = time.perf_counter()
    if not problem.model.time_varying:
        raise ParameterError("certify_periodic takes a sampled trajectory; on a circle use "
                             "certify_circle")
    half = np.abs(as_vector(start_halfwidths, "start_halfwidths", 3))
    model = problem.model
    period = int(model.reference.steps)  # type: ignore[attr-defined]
    k = paper_gain(problem) if gain is None else np.asarray(gain, dtype=np.float64)
    loop = _loop(problem, k, spread)
    speeds, turns = model.reference.velocities(0, period)
    feedforward = model.feedforward_along(0, period)
    steps = [SampleStep.at_rest(float(speeds[i]), float(turns[i]), feedforward[i])
             for i in range(period)]
    funnel = propagate(loop, steps, Zonotope.box(-half, half), stop_on_failure=True)
    if not funnel.holds:
        index = funnel.first_failure or 0
        raise _refusal(f"the start box +-{half.tolist()}", spread, index, funnel.margins[index])
    last = funnel.sets[-1]
    reach = np.abs(last.center) + np.nextafter(np.abs(last.generators).sum(axis=1)
                                               * (1 + 1e-13), np.inf)
    slack = float(np.min(half - reach))
    if not slack > 0.0:
        raise SetComputationError(
            f"the start box +-{half.tolist()} is not certified for slip +-{spread:g}: after "
            f"one period the tube reaches {np.round(reach, 5).tolist()}, outside the box; use "
            "a smaller slip interval or a larger start box")
    return PeriodicCertificate(float(spread), k, half, funnel, slack,
                               time.perf_counter() - tic)


def funnel_law(certificate: CircleCertificate | PeriodicCertificate) -> FunnelLaw:
    """The law ``certificate`` is for, as the tables of the online controller
    (:class:`~rlmpc.control.funnel_law.CertifiedLMPC`): on a circle e_bar(0..k*-1),
    u_bar(0..k*-1) and K; along a periodic trajectory K alone (u = K e)."""
    if isinstance(certificate, CircleCertificate):
        k_star = certificate.handoff
        return FunnelLaw(certificate.gain, certificate.nominal[:k_star],
                         certificate.nominal_inputs[:k_star])
    return FunnelLaw(certificate.gain, np.zeros((0, 3)), np.zeros((0, 2)))


@dataclass(frozen=True, eq=False)
class SlipFrontier:
    """:func:`largest_slip`: the largest certified delta found and the smallest refused.

    Attributes:
        certified: the certificate at the largest certified delta (None if none was).
        refused: the smallest delta refused, with the refusal, or None.
        tried: (delta, certified?, seconds) in the order tried.
    """

    certified: CircleCertificate | PeriodicCertificate | None
    refused: tuple[float, str] | None
    tried: tuple[tuple[float, bool, float], ...]


def largest_slip(certify: Callable[[float], CircleCertificate | PeriodicCertificate],
                 low: float, high: float, resolution: float = 5e-4,
                 progress: Callable[[float, bool], None] | None = None) -> SlipFrontier:
    """Bisection of delta in [low, high] on ``certify(delta)`` until the bracket is below
    ``resolution``; ``high`` is tried first (it may certify), then ``low``."""
    if not 0.0 <= low < high:
        raise ParameterError(f"largest_slip needs 0 <= low < high, got low = {low}, high = "
                             f"{high}")
    best: CircleCertificate | PeriodicCertificate | None = None
    refused: tuple[float, str] | None = None
    tried: list[tuple[float, bool, float]] = []

    def attempt(delta: float) -> bool:
        nonlocal best, refused
        tic = time.perf_counter()
        try:
            found = certify(delta)
        except SetComputationError as error:
            if refused is None or delta < refused[0]:
                refused = (delta, str(error))
            tried.append((delta, False, time.perf_counter() - tic))
            if progress is not None:
                progress(delta, False)
            return False
        if best is None or delta > best.slip_spread:
            best = found
        tried.append((delta, True, time.perf_counter() - tic))
        if progress is not None:
            progress(delta, True)
        return True

    if attempt(high):
        return SlipFrontier(best, refused, tuple(tried))
    if low > 0.0 and not attempt(low):
        return SlipFrontier(best, refused, tuple(tried))
    while high - low > resolution:
        middle = 0.5 * (low + high)
        if attempt(middle):
            low = middle
        else:
            high = middle
    return SlipFrontier(best, refused, tuple(tried))


def start_frontier(problem: TrackingProblem, initial_error: ArrayLike,
                   boxes: list[tuple[float, float, float]], low: float, high: float,
                   resolution: float = 5e-4) -> list[tuple[tuple[float, float, float],
                                                           SlipFrontier]]:
    """The largest certified slip interval for each start box around ``initial_error`` (on
    a circle) or for each start box at sample 0 (along a periodic trajectory): the
    frontier of slip interval against region size (``python -m
    rlmpc.studies.slip_attack --frontier`` prints the circle's)."""
    out = []
    for box in boxes:
        if problem.model.time_varying:
            def certify(delta: float, box: tuple[float, float, float] = box
                        ) -> CircleCertificate | PeriodicCertificate:
                return certify_periodic(problem, delta, box)
        else:
            def certify(delta: float, box: tuple[float, float, float] = box
                        ) -> CircleCertificate | PeriodicCertificate:
                return certify_circle(problem, delta, initial_error, start_halfwidths=box)
        out.append((box, largest_slip(certify, low, high, resolution)))
    return out
