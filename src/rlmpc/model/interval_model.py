"""The error models of a speed envelope, enclosed entrywise.

Along a trajectory the error model's (A, B) depend on the reference's speed and turn rate
(paper Eqs. 5-6 at (v_r, omega_r)). For a box of (v_r, omega_r), a speed envelope,
:func:`interval_enclosure` gives the centre and radius of every entry of A, B and A + B K
over the box: A, B and A + B K are affine in v for a fixed omega, so the speed bounds
suffice; under Euler they are affine in omega too (the corners suffice); under ZOH omega is
gridded and a Lipschitz bound of the matrix exponential pads the gaps. The envelope tube
(:mod:`rlmpc.control.envelope`), the remainder bound over an envelope
(:mod:`rlmpc.sets.remainder`) and the robust terminal set use it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .. import limits
from .._checks import FloatArray, as_matrix, show
from ..errors import ParameterError
from .error_model import ErrorModel
from .reference import SpeedEnvelope

__all__ = ["IntervalModel", "interval_enclosure"]

ZOH_GRID = 513  # omega samples of the ZOH enclosure (its padding shrinks as 1 / grid)


class IntervalModel(NamedTuple):
    """The models of an envelope as the grid they are enclosed from: ``a``, ``b`` at the
    speed bounds and the turn rates of the grid (the corners under Euler), and the padding
    that covers every model between grid points (0 under Euler)."""

    a: FloatArray
    b: FloatArray
    padding_a: float
    padding_b: float

    @staticmethod
    def _range(samples: FloatArray, padding: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        low, high = samples.min(axis=0) - padding, samples.max(axis=0) + padding
        return 0.5 * (low + high), 0.5 * (high - low)

    @property
    def a_mid(self) -> FloatArray:
        return self._range(self.a, self._a_padding)[0]

    @property
    def a_radius(self) -> FloatArray:
        return self._range(self.a, self._a_padding)[1]

    @property
    def b_mid(self) -> FloatArray:
        return self._range(self.b, self.padding_b)[0]

    @property
    def b_radius(self) -> FloatArray:
        return self._range(self.b, self.padding_b)[1]

    @property
    def _a_padding(self) -> FloatArray:
        padding = np.full(self.a.shape[1:], self.padding_a)
        padding[2] = 0.0  # the third row of A is [0, 0, 1] for every model
        return padding

    def closed_loop(self, gain: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(centre, radius) of the entrywise enclosure of ``A + B K`` over the envelope.

        Taken from the sampled closed loops themselves, not from the enclosures of A and B
        (A and B move together with (v, omega): adding their radii would count the same
        motion twice); each entry is padded by ``padding_a + padding_b sum_l |K_lj|``."""
        gain = as_matrix(gain, "gain K", (self.b.shape[2], self.a.shape[1]))
        padding = self._a_padding + self.padding_b * np.abs(gain).sum(axis=0)
        padding[2] = 0.0  # the third rows of A and B do not depend on (v, omega)
        return self._range(self.a + self.b @ gain, padding)


def interval_enclosure(model: ErrorModel, envelope: SpeedEnvelope,
                       grid: int = ZOH_GRID) -> IntervalModel:
    """:class:`IntervalModel` of the model's (A(v, omega), B(v, omega)) over the envelope
    (module docstring): A, B and A + B K are affine in v for a fixed omega, so the
    speed bounds suffice; under Euler they are affine in omega too (the corners suffice),
    under ZOH omega is gridded and the Lipschitz bound of the matrix exponential covers the
    gaps.

    Raises ParameterError, before any model is evaluated, unless ``model`` is an ErrorModel,
    ``envelope`` a SpeedEnvelope and ``grid`` an integer in [2, MAX_ENCLOSURE_GRID]."""
    if not isinstance(model, ErrorModel):
        raise ParameterError(f"model must be an ErrorModel, got {show(model)}; pass the "
                             "problem's error model")
    if not isinstance(envelope, SpeedEnvelope):
        raise ParameterError(f"envelope must be a SpeedEnvelope, got {show(envelope)}; pass "
                             "SpeedEnvelope(speed=(v_min, v_max), turn_rate=(w_min, w_max))")
    if isinstance(grid, (bool, np.bool_)) or not isinstance(grid, (int, np.integer)) or not (
            2 <= grid <= limits.MAX_ENCLOSURE_GRID):
        raise ParameterError(f"grid must be an integer in [2, {limits.MAX_ENCLOSURE_GRID:,}] "
                             f"(MAX_ENCLOSURE_GRID, rlmpc.limits), got {show(grid)}: the turn "
                             "rates of the ZOH enclosure, e.g. the default 513")
    (v_low, v_high), (w_low, w_high) = envelope.speed, envelope.turn_rate
    if model.discretisation == "euler" or w_low == w_high:
        omegas = np.array([w_low, w_high]) if model.discretisation == "euler" else np.array([w_low])
        padding_a = padding_b = 0.0
    else:
        omegas = np.linspace(w_low, w_high, grid)
        ts = model.ts
        growth = math.exp((math.sqrt(2.0) * max(abs(w_low), abs(w_high)) + v_high) * ts)
        input_norm = float(np.linalg.norm(model.continuous_input, 2))
        half_step = 0.5 * (w_high - w_low) / (grid - 1)
        padding_a = ts * growth * half_step
        padding_b = 0.5 * ts * ts * growth * input_norm * half_step
    speeds = np.repeat([v_low, v_high], omegas.size)
    a, b = model.discrete_matrices(speeds, np.tile(omegas, 2))
    return IntervalModel(a, b, padding_a, padding_b)
