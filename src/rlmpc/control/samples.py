"""A time-varying tracking problem, sample by sample, for the controllers along a trajectory."""

from __future__ import annotations

import numpy as np

from .. import limits
from .._checks import FloatArray
from ..errors import ControllerStateError, ParameterError
from ..model.problem import TrackingProblem
from .design import ErrorModelDesign, InputBoxDesign
from .envelope import SpeedEnvelope, centre_regulator
from .fallback import PlanFollower
from .laguerre import LaguerreBasis
from .qp import TimeVaryingQP, WindowSource
from .sample_model import sample_model

__all__ = ["TrajectorySamples", "input_box_rule"]


def input_box_rule(lower_margin: FloatArray | None = None,
                   upper_margin: FloatArray | None = None,
                   clamp: tuple[FloatArray, FloatArray] | None = None,
                   shrink: float = 0.0) -> InputBoxDesign:
    """The input box U(k) = [w_min, w_max] - w_ff(k) raised by ``lower_margin``, lowered by
    ``upper_margin`` (default 0: untightened), clamped to ``clamp`` = (lower, upper) and
    shrunk by ``shrink`` on both sides (:func:`~rlmpc.control.sample_model.input_box`)."""
    zero = np.zeros(2)
    return InputBoxDesign(
        clamped=int(clamp is not None),
        lower_margin=zero if lower_margin is None else lower_margin,
        upper_margin=zero if upper_margin is None else upper_margin,
        clamp_lower=None if clamp is None else clamp[0],
        clamp_upper=None if clamp is None else clamp[1], shrink=float(shrink))


class TrajectorySamples:
    """A time-varying problem, sample by sample: the reference [v_r(k), omega_r(k),
    w_ff(k)] over the trajectory and its horizon extension (:attr:`reference`, what the
    designed controller stores per sample), the error model's constants (:attr:`model`:
    A(k), B(k) follow from them and the reference), the centre LQR (terminal weight P,
    emergency gain) and the wheel box; each QP window is condensed from these when it is
    planned for (:mod:`rlmpc.control.controller`), so nothing here grows faster than a few
    numbers per sample. :attr:`a`, :attr:`b` are the error model's own matrices along the
    reference, for checks at design time; the step computes A(k), B(k) from the reference."""

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis) -> None:
        model = problem.model
        envelope = problem.envelope
        self.windows = int(getattr(model.reference, "steps", 1))
        steps = basis.horizon
        need = limits.trajectory_bytes(self.windows, steps, basis.size, basis.inputs)
        if need > limits.MAX_MATRIX_BYTES:
            raise ParameterError(
                f"a trajectory of {self.windows:,} samples needs about "
                f"{limits.format_bytes(need)} of model samples, more than "
                f"{limits.format_bytes(limits.MAX_MATRIX_BYTES)} (rlmpc.limits); track it in "
                "parts or with a longer sample time")
        self.envelope = (SpeedEnvelope.of(model.reference, self.windows + steps)
                         if envelope is None else envelope)
        v, w = model.reference.velocities(0, self.windows + steps)
        if not self.envelope.contains(v, w):
            raise ParameterError(
                f"the reference leaves the envelope {self.envelope.describe()}: its speeds span "
                f"[{v.min():.4g}, {v.max():.4g}] m/s and its turn rates [{w.min():.4g}, "
                f"{w.max():.4g}] rad/s; widen the envelope or slow the profile")
        self.a, self.b = model.matrices_along(0, self.windows + steps)
        self.feedforward = model.feedforward_along(0, self.windows + steps)
        # the samples the windows 0..W-1 predict with: W + Np - 1
        self.reference = np.ascontiguousarray(
            np.column_stack([v, w, self.feedforward])[:self.windows + steps - 1])
        self.model = ErrorModelDesign(zoh=int(model.discretisation == "zoh"), ts=model.ts,
                                      input_matrix=model.continuous_input)
        self.lqr = centre_regulator(problem, self.envelope)
        self.q, self.r = problem.q, problem.r
        low, high = problem.wheel_speed_bounds
        self.wheel_bounds = (float(low), float(high))
        self.input_lower = low - self.feedforward  # U(k) of the feedback, for design checks
        self.input_upper = high - self.feedforward

    def source(self, inputs: InputBoxDesign) -> WindowSource:
        """The windows' source with the input box rule ``inputs``."""
        return WindowSource(self.reference, self.model, self.wheel_bounds, inputs)

    def model_at(self, k: int) -> tuple[FloatArray, FloatArray]:
        """(A(k), B(k)) computed from sample k of the reference (the step's model)."""
        row = self.reference[k]
        a, b = sample_model(self.model, row[:1], row[1:2])
        return a[0], b[0]

    def follower(self, problem: TrackingProblem, basis: LaguerreBasis,
                 error_bounds: tuple[FloatArray, FloatArray],
                 inputs: InputBoxDesign,
                 step_bounds: tuple[FloatArray, FloatArray] | None,
                 max_iterations: int,
                 first_state: tuple[FloatArray, FloatArray, FloatArray] | None = None,
                 emergency: InputBoxDesign | None = None
                 ) -> PlanFollower:
        """:func:`plan_follower` over the windows: ``inputs`` the rule of each sample's input
        box; ``step_bounds`` (Np, m) on the total wheel steps; ``first_state`` rows on e_1
        of every window (the planned QP only); ``emergency`` the rule of the emergency law's
        box (default ``inputs``)."""
        source = self.source(inputs)
        planned, relaxed = (
            TimeVaryingQP(source, self.windows, self.q, self.r, self.lqr.p, basis, bounds,
                          max_iterations=max_iterations, input_step_bounds=step_bounds,
                          first_state=first)
            for bounds, first in ((error_bounds, first_state), (None, None)))
        return PlanFollower(planned, self.lqr.k, None, None, relaxed,
                            source if emergency is None else self.source(emergency))

    def check_sample(self, k: int) -> None:
        if k >= self.windows:
            raise ControllerStateError(
                f"the reference ends after {self.windows} samples; a run on it ends there "
                "(reset to start again)")
