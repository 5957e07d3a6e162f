"""A time-varying tracking problem, sample by sample, for the controllers along a trajectory."""

from __future__ import annotations

import numpy as np

from .. import limits
from .._checks import FloatArray
from ..errors import ControllerStateError, ParameterError
from ..model.problem import TrackingProblem
from .envelope import SpeedEnvelope, centre_regulator
from .fallback import PlanFollower
from .laguerre import LaguerreBasis
from .qp import TimeVaryingQP, WindowSource

__all__ = ["TrajectorySamples"]


class TrajectorySamples:
    """A time-varying problem, sample by sample: A(k), B(k), w_ff(k) over the reference and
    its horizon extension, the centre LQR (terminal weight P, emergency gain) and the input
    boxes U(k); each QP window is condensed from these when it is planned for
    (:mod:`rlmpc.control.controller`), so nothing here grows faster than a few numbers per sample."""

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
        self.lqr = centre_regulator(problem, self.envelope)
        self.q, self.r = problem.q, problem.r
        low, high = problem.wheel_speed_bounds
        self.input_lower = low - self.feedforward  # U(k) of the feedback, per sample
        self.input_upper = high - self.feedforward
        # w_ff(k) - w_ff(k-1): what the input steps u_j - u_{j-1} leave of the wheel steps
        self.jumps = np.vstack([np.zeros((1, 2)), np.diff(self.feedforward, axis=0)])

    def follower(self, problem: TrackingProblem, basis: LaguerreBasis,
                 error_bounds: tuple[FloatArray, FloatArray],
                 input_bounds: tuple[FloatArray, FloatArray],
                 step_bounds: tuple[FloatArray, FloatArray] | None,
                 max_iterations: int,
                 first_state: tuple[FloatArray, FloatArray, FloatArray] | None = None,
                 emergency_bounds: tuple[FloatArray, FloatArray] | None = None
                 ) -> PlanFollower:
        """:func:`plan_follower` over the windows: ``input_bounds`` are (S, m), per sample;
        ``step_bounds`` (Np, m) on the total wheel steps; ``first_state`` rows on e_1 of
        every window (the planned QP only); ``emergency_bounds`` (S, m) the emergency law's
        box (default ``input_bounds``)."""
        source = WindowSource(self.a, self.b, input_bounds[0], input_bounds[1],
                              None if step_bounds is None else self.jumps)
        planned, relaxed = (
            TimeVaryingQP(source, self.windows, self.q, self.r, self.lqr.p, basis, bounds,
                          max_iterations=max_iterations, input_step_bounds=step_bounds,
                          first_state=first)
            for bounds, first in ((error_bounds, first_state), (None, None)))
        emergency = input_bounds if emergency_bounds is None else emergency_bounds
        return PlanFollower(planned, self.lqr.k, emergency[0][:self.windows],
                             emergency[1][:self.windows], relaxed)

    def check_sample(self, k: int) -> None:
        if k >= self.windows:
            raise ControllerStateError(
                f"the reference ends after {self.windows} samples; a run on it ends there "
                "(reset to start again)")
