"""A controller that estimates the wheel slip online and re-designs itself around it.

:class:`SlipAdaptiveController` wraps LMPC or robust LMPC. At each step it rebuilds the
robot's pose from the measured error and the reference (``q = q_r - R(theta)^T e``), feeds
the last sample to a :class:`~rlmpc.model.estimation.SlipEstimator`, and when the estimate has
moved from the slip the inner controller was designed for by more than 3/4 of
``redesign_step`` (per wheel) it switches to a controller designed for the estimate rounded to that step:
feedforward ``w_ff`` and B from the estimated slip, K, Z, the tightening and the QP
redesigned (a few milliseconds: the step that switches takes that long), D rebuilt around
the estimate when it comes from a slip interval. Designs are cached by rounded slip (up to
``cache_size``), so a slip that comes back costs nothing.

The switch keeps what the robot is doing: the new controller starts from the old nominal
state e_bar (it re-anchors at once if e - e_bar is outside its own Z) and from the command
applied last (for the acceleration limit). A design that fails (the estimated slip needs
wheel speeds beyond the limits, or empties a tightened set) keeps the current controller
and is counted in ``design_failures``; the estimate itself is always reported.

Where the estimator's recursion and the inner step both run in C, a step is one C call
(:meth:`~rlmpc.control.controller.ControllerBase.step_estimating`): observe, then step unless the
estimate left the design's band, in which case it returns unstepped and the re-design and
its step follow here; the commands, estimates and re-designs are those of the Python
composition (observe, switch, step) to the last bit.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, check_positive, check_positive_int, show
from ..errors import ControllerStateError, ParameterError, RlmpcError
from ..model.estimation import SlipEstimator
from ..model.problem import TrackingProblem, slip_disturbance_set
from .controller import LMPC
from .robust import RobustLMPC
from .step import ControlStep, measured_error

__all__ = ["SlipAdaptiveController", "problem_with_slip"]

Controller = LMPC | RobustLMPC
_REFERENCE_BLOCK = 256  # reference poses computed at a time
_HYSTERESIS = 0.75  # of redesign_step


def problem_with_slip(problem: TrackingProblem, slip: ArrayLike,
                      slip_spread: ArrayLike | None = None) -> TrackingProblem:
    """``problem`` for a robot whose nominal slip is ``slip``: new B and feedforward; D
    rebuilt from ``slip_spread`` around it if given (else the same D)."""
    left, right = (float(v) for v in np.asarray(slip, dtype=np.float64))
    robot = replace(problem.model.robot, slip_left=left, slip_right=right)
    model = replace(problem.model, robot=robot)
    out = replace(problem, model=model)
    if slip_spread is not None:
        out = replace(out, disturbance=slip_disturbance_set(model, slip_spread,
                                                            problem.wheel_speed_bounds))
    return out


class SlipAdaptiveController:
    """Slip estimation around an LMPC or robust LMPC (module docstring).

    Args:
        problem: the problem at the prior (nominal) slip.
        build: makes the inner controller for a problem, e.g. ``rlmpc.RobustLMPC``.
        estimator: the slip estimator; by default one with the problem's robot and Ts.
        redesign_step: slip resolution of the designs (per wheel).
        slip_spread: if given, D is the slip-derived set of this spread around each
            estimate (:func:`rlmpc.slip_disturbance_set`); else D stays the problem's.
        cache_size: designs kept.
    """

    def __init__(self, problem: TrackingProblem, build: Callable[[TrackingProblem], Controller],
                 estimator: SlipEstimator | None = None, redesign_step: float = 0.01,
                 slip_spread: ArrayLike | None = None, cache_size: int = 64) -> None:
        if not isinstance(problem, TrackingProblem):
            raise ParameterError(f"problem must be a TrackingProblem, got {show(problem)}")
        if not callable(build):
            raise ParameterError(f"build must make a controller from a problem (e.g. "
                                 f"rlmpc.RobustLMPC), got {show(build)}")
        if estimator is not None and not isinstance(estimator, SlipEstimator):
            raise ParameterError(f"estimator must be a SlipEstimator or None, got "
                                 f"{show(estimator)}")
        if isinstance(redesign_step, (bool, np.bool_)):
            raise ParameterError(f"redesign_step must be a slip step > 0 (e.g. 0.01), got "
                                 f"{redesign_step!r}")
        self.problem = problem
        self.build = build
        model = problem.model
        self.estimator = SlipEstimator(model.robot, model.ts) if estimator is None else estimator
        self.redesign_step = check_positive(redesign_step, "redesign_step")
        self.slip_spread = slip_spread
        self.cache_size = check_positive_int(cache_size, "cache_size")
        self._designs: OrderedDict[tuple[float, float], Controller] = OrderedDict()
        self._prior = model.robot.nominal_slip
        self.design_slip = (float(self._prior[0]), float(self._prior[1]))
        self.inner = self._design(self.design_slip)
        self.robust = self.inner.robust
        self.redesigns = 0
        self.design_failures = 0
        self._ready = False
        self._k = self._start = 0
        self._reference: list[list[float]] = []
        self._reference_start = -_REFERENCE_BLOCK  # the sample of _reference[0]
        # the estimator's C recursion where the inner step is native too: both in one call
        self._recursion = self.estimator.recursion if self.inner.native else None

    # --- what a simulation reads --------------------------------------------------------

    @property
    def nominal(self) -> FloatArray:
        """The inner robust controller's nominal state e_bar."""
        return self.inner.nominal  # type: ignore[union-attr]

    @property
    def tube(self):  # type: ignore[no-untyped-def]
        """The inner robust controller's current tube."""
        return self.inner.tube  # type: ignore[union-attr]

    @property
    def slip_estimate(self) -> FloatArray:
        """The estimated slip [i_l, i_r] the last step used."""
        return self.estimator.slip

    @property
    def decision_variables(self) -> int:
        return self.inner.decision_variables

    @property
    def qp(self):  # type: ignore[no-untyped-def]
        """The inner controller's condensed QP."""
        return self.inner.qp

    @property
    def plan(self) -> FloatArray | None:
        """The inner controller's applied plan."""
        return self.inner.plan

    @property
    def previous_wheel_speeds(self) -> FloatArray:
        return self.inner.previous_wheel_speeds

    @property
    def sample(self) -> int:
        """The sample of the reference the next step is for."""
        return self._k

    # --- designs --------------------------------------------------------------------------

    def _design(self, slip: tuple[float, float]) -> Controller:
        if slip in self._designs:
            self._designs.move_to_end(slip)
            return self._designs[slip]
        controller = self.build(problem_with_slip(self.problem, slip, self.slip_spread))
        self._designs[slip] = controller
        if len(self._designs) > self.cache_size:
            self._designs.popitem(last=False)
        return controller

    def _switch(self, slip: tuple[float, float]) -> None:
        try:
            controller = self._design(slip)
        except RlmpcError:  # the estimate cannot be designed for: keep the current one
            self.design_failures += 1
            return
        old = self.inner
        # the new design takes over at this sample of the reference, from the old nominal
        controller.reset(old.nominal if old.robust else np.zeros(3),  # type: ignore[union-attr]
                         old.previous_wheel_speeds, start=self._k)
        self.inner = controller
        self.design_slip = slip
        self.redesigns += 1

    # --- the controller interface ---------------------------------------------------------

    def reset(self, error: ArrayLike, wheel_speeds: ArrayLike | None = None,
              start: int = 0) -> None:
        """Start a run from the prior slip and its design, at sample ``start`` of the
        reference."""
        self.estimator.reset(self._prior)
        prior = (float(self._prior[0]), float(self._prior[1]))
        if self.design_slip != prior:
            self.inner = self._design(prior)
            self.design_slip = prior
        self.inner.reset(error, wheel_speeds, start=start)
        self.redesigns = self.design_failures = 0
        self._k = self._start = start
        self._reference_start = -_REFERENCE_BLOCK  # no block of reference poses yet
        self._ready = True

    def step(self, error: ArrayLike) -> ControlStep:
        """Estimate from the last sample, re-design if the estimate moved, then step."""
        if not self._ready:
            raise ControllerStateError("call reset(e0) before the first step of a run")
        k = self._k
        block = k - self._reference_start
        if not 0 <= block < _REFERENCE_BLOCK:  # the next block of reference poses, from k
            times = self.problem.model.ts * np.arange(k, k + _REFERENCE_BLOCK)
            self._reference = self.problem.model.reference.pose(times).tolist()
            self._reference_start, block = k, 0
        recursion = self._recursion
        if recursion is not None:  # observe and step in one C call (ControllerBase.step_estimating)
            # From the second step of a run on (the estimator forgets its last pose at
            # reset), an estimate 3/4 of a step away from the design returns unstepped.
            done = self.inner.step_estimating(recursion, error, self._reference[block],
                                              self.design_slip,
                                              _HYSTERESIS * self.redesign_step, k > self._start)
            if type(done) is ControlStep:
                self._k = k + 1
                return done
            if done is not None:  # observed, not stepped: re-design, then step (e is checked)
                self._switch(self._rounded(*done))  # type: ignore[misc]
                command = self.inner.step(error)
                self._k = k + 1
                return command
        return self._step_observing(error, k, block)

    def _rounded(self, left: float, right: float) -> tuple[float, float]:
        """The design slip of an estimate: each wheel rounded to redesign_step."""
        q = self.redesign_step
        return round(round(left / q) * q, 10), round(round(right / q) * q, 10)

    def _step_observing(self, error: ArrayLike, k: int, block: int) -> ControlStep:
        """:meth:`step` with the estimator's :meth:`~SlipEstimator.observe` called here (the
        C step and recursion not both at hand, or an e the C step does not read)."""
        e = measured_error(error)  # typed errors for a bad measurement, before any state changes
        ex, ey, eth = e.tolist()
        # the pose of e against the reference at k; from the second step of a run on (the
        # estimator forgets its last pose at reset), the sample since the last one
        xr, yr, thr = self._reference[block]
        w_l, w_r = self.inner.previous_wheel_speeds.tolist()  # the command applied last
        left, right = self.estimator.observe(ex, ey, eth, xr, yr, thr, w_l, w_r)
        if k > self._start:
            design, q = self.design_slip, self.redesign_step
            # Switch to the rounded estimate once it is 3/4 of a step away from the design:
            # the estimate converges onto a design (no offset of a whole step is left), and
            # noise around a rounding boundary does not make it chatter.
            if abs(left - design[0]) > _HYSTERESIS * q or abs(right - design[1]) > _HYSTERESIS * q:
                self._switch(self._rounded(left, right))
        command = self.inner.step(e)  # e is a finite float64 (3,) array: the C step's fast path
        self._k = k + 1
        return command
