"""The certified funnel law online: the controller the slip certificate is a proof about.

:mod:`rlmpc.studies.slip_certificate` certifies, on the exact slipping robot, a tube
controller that solves no QP (docs/certified-frontier.md, section 2):

    u(k) = u_bar(k) + K_f (e(k) - e_bar(k)),   w(k) = w_ff(k) + u(k),

with the nominal e_bar(0), ..., e_bar(k* - 1) and its inputs u_bar(0), ..., u_bar(k* - 1)
computed once offline (the exact arc map under the nominal slip, u_bar = sat(K_nom e_bar))
and e_bar = u_bar = 0 from the handoff k* on, so that u = K_f e there. Along a periodic
trajectory the certificate's law is u = K_f e from the start (k* = 0).

:class:`FunnelLaw` holds those tables; :class:`CertifiedLMPC` runs them as a controller:
robust LMPC's design value with the funnel block set (``funnel = 1``,
:class:`~rlmpc.control.design.ControllerDesign`), so the C step runs the same law
(``_native/controller/funnel.c``, equal to this module's step to 1e-12) and ``rlmpc export``
writes it. The QP of the design is built (the design value requires a planner) but never
solved: every step reports status OPTIMAL, source :attr:`PlanSource.CERTIFIED
<rlmpc.control.step.PlanSource.CERTIFIED>` and 0 iterations, and the command guard still
checks every command (the certificate proves it never has to move one).

Invariant: the step is a function of (k, e) only; nothing of the run re-anchors or re-plans,
because the certificate is for exactly this law.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray
from ..errors import ParameterError, ShapeError
from ..model.problem import TrackingProblem
from .laguerre import LaguerreBasis
from .qp import QPStatus
from .robust import RobustLMPC
from .step import ControlStep, PlanSource

__all__ = ["CertifiedLMPC", "FunnelLaw"]

_OPTIMAL, _CERTIFIED = QPStatus.OPTIMAL, PlanSource.CERTIFIED


def _table(value: ArrayLike, name: str, width: int) -> FloatArray:
    table = np.array(value, dtype=np.float64, order="C")
    if table.ndim != 2 or table.shape[1] != width:
        raise ShapeError(f"the funnel law's {name} must be a (k*, {width}) table, got shape "
                         f"{table.shape}")
    if not np.isfinite(table).all():
        raise ParameterError(f"the funnel law's {name} must be finite, got {table.tolist()}")
    table.setflags(write=False)
    return table


@dataclass(frozen=True, eq=False)
class FunnelLaw:
    """The certified law (module docstring).

    Attributes:
        gain: K_f (2, 3).
        nominal: e_bar(0..k*-1), (k*, 3).
        inputs: u_bar(0..k*-1), (k*, 2).
    """

    gain: FloatArray
    nominal: FloatArray
    inputs: FloatArray

    def __post_init__(self) -> None:
        gain = _table(self.gain, "gain K_f", 3)
        if gain.shape != (2, 3):
            raise ShapeError(f"the funnel law's gain K_f must be 2 x 3, got {gain.shape}")
        nominal = _table(np.reshape(self.nominal, (-1, 3)), "nominal e_bar", 3)
        inputs = _table(np.reshape(self.inputs, (-1, 2)), "nominal inputs u_bar", 2)
        if nominal.shape[0] != inputs.shape[0]:
            raise ShapeError(f"the funnel law has {nominal.shape[0]} nominal errors and "
                             f"{inputs.shape[0]} nominal inputs; give one of each per sample "
                             "before the handoff")
        object.__setattr__(self, "gain", gain)
        object.__setattr__(self, "nominal", nominal)
        object.__setattr__(self, "inputs", inputs)

    @property
    def handoff(self) -> int:
        """k*: from this sample on e_bar = u_bar = 0."""
        return int(self.nominal.shape[0])

    def nominal_at(self, k: int) -> FloatArray:
        """e_bar(k) (0 from the handoff on)."""
        return self.nominal[k].copy() if 0 <= k < self.handoff else np.zeros(3)

    def outputs(self, k: int, e: FloatArray, feedforward: FloatArray) -> FloatArray:
        """[w; u; u_bar; e_bar(k+1)] at sample k, operation for operation the C step's
        (``funnel.c``): y = e - e_bar, u_i = u_bar_i + ((K_i0 y_0 + K_i1 y_1) + K_i2 y_2)."""
        inside = 0 <= k < self.handoff
        e_bar = self.nominal[k].tolist() if inside else [0.0, 0.0, 0.0]
        u_bar = self.inputs[k].tolist() if inside else [0.0, 0.0]
        y0, y1, y2 = (float(e[0]) - e_bar[0], float(e[1]) - e_bar[1], float(e[2]) - e_bar[2])
        out = np.empty(9)
        for i in range(2):
            row = self.gain[i].tolist()
            u = u_bar[i] + ((row[0] * y0 + row[1] * y1) + row[2] * y2)
            out[i] = float(feedforward[i]) + u
            out[2 + i] = u
            out[4 + i] = u_bar[i]
        out[6:] = self.nominal_at(k + 1) if inside else 0.0
        return out

    def design_fields(self) -> dict[str, Any]:
        """The funnel block of the design value (:class:`~rlmpc.control.design.
        ControllerDesign`)."""
        rows = self.handoff
        return {"funnel": 1, "funnel_handoff": rows, "funnel_gain": self.gain,
                "funnel_nominal": self.nominal if rows else None,
                "funnel_inputs": self.inputs if rows else None}


class CertifiedLMPC(RobustLMPC):
    """The certified funnel law as a controller (module docstring): ``reset(e0)`` starts at
    e_bar(start) of the law's table (the certificate's start, not e0: the certificate covers
    e0 in e_bar(0) + Z_0), each ``step`` applies the law at the sample it is for.

    ``certificate``: what the law was certified by (kept for the report; not read by the
    step); ``law``: its tables.
    """

    def __init__(self, problem: TrackingProblem, law: FunnelLaw, certificate: object = None,
                 basis: LaguerreBasis | None = None, native: bool | None = None) -> None:
        if not isinstance(law, FunnelLaw):
            raise ParameterError(f"law must be a FunnelLaw, got {type(law).__name__}")
        self.law = law
        self.certificate = certificate
        super().__init__(problem, basis, recovery=False, native=native)

    @property
    def decision_variables(self) -> int:
        """0: the law solves no QP."""
        return 0

    def _funnel_fields(self) -> dict[str, Any]:
        return self.law.design_fields()

    def _restart(self, e0: FloatArray) -> None:
        """e_bar = the law's e_bar(k) at the start sample."""
        self.nominal = self.law.nominal_at(self._k)

    def step_measured(self, e: FloatArray) -> ControlStep:
        """:meth:`step` for an e already checked: the law, then the command guard."""
        if self._native is not None:
            return self._step_native(e)
        if self._samples is not None:
            self._select(self._k)
        out = self.law.outputs(self._k, e, self._feedforward)
        saturated = self._guard.apply(out, e)
        self._nominal = out[6:]
        self._k += 1
        return ControlStep(out[:2], out[2:4], out[4:6], _OPTIMAL, _CERTIFIED, 0, 0.0,
                           saturated, False)
