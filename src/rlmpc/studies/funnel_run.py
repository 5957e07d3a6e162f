"""A run's certified controller: the slip certificate of a scenario and its law online.

With ``[tube] model = "funnel"`` a run certifies its scenario
(:mod:`rlmpc.studies.slip_certificate`) and runs the certified law
(:class:`~rlmpc.control.funnel_law.CertifiedLMPC`) beside the four controllers of the
paper's experiment:

- on a circle, :func:`~rlmpc.studies.slip_certificate.certify_circle` from the run's
  e(0) with the start box ``tube.start_box`` (0: the one start);
- along a sampled trajectory, :func:`~rlmpc.studies.slip_certificate.certify_periodic` from
  the start box at sample 0, which must hold the run's e(0) (refused in one line otherwise:
  the certificate would not cover the run).

:func:`funnel_gauge` is the tube test of the run against the certificate's own sets: the
gauge of e(k) - e_bar(k) in Z_k (Z_inf from the handoff on; Z_(k mod L) along the
periodic trajectory), so a tube exit is an exit from what is proved.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, as_vector
from ..control.funnel_law import CertifiedLMPC
from ..control.laguerre import LaguerreBasis
from ..errors import ParameterError
from ..model.problem import TrackingProblem
from .slip_certificate import (
    CircleCertificate,
    PeriodicCertificate,
    certify_circle,
    certify_periodic,
    funnel_law,
)

__all__ = ["certified_controller", "certify_run", "funnel_gauge"]

Certificate = CircleCertificate | PeriodicCertificate


def certify_run(problem: TrackingProblem, spread: float, initial_error: ArrayLike,
                start_box: ArrayLike) -> Certificate:
    """The certificate of a run (module docstring); SetComputationError (one line) where the
    scenario is not certified, ParameterError where the run's e(0) lies outside the start
    box of a trajectory's certificate."""
    e0 = as_vector(initial_error, "initial_error", 3)
    box = as_vector(start_box, "tube.start_box", 3)
    if not problem.model.time_varying:
        return certify_circle(problem, spread, e0, start_halfwidths=box)
    if np.any(np.abs(e0) > box):
        raise ParameterError(
            f"run.initial_error {e0.tolist()} lies outside tube.start_box +-{box.tolist()}, "
            "the starts a trajectory's funnel certificate covers; widen tube.start_box or "
            "start inside it")
    return certify_periodic(problem, spread, box)


def certified_controller(problem: TrackingProblem, certificate: Certificate,
                         basis: LaguerreBasis | None = None,
                         native: bool | None = None) -> CertifiedLMPC:
    """The online controller of ``certificate``'s law for ``problem``."""
    return CertifiedLMPC(problem, funnel_law(certificate), certificate, basis, native)


def funnel_gauge(certificate: Certificate, errors: FloatArray) -> FloatArray:
    """The gauge of each e(k) (rows of ``errors``, k = 0, 1, ...) in the certificate's set
    e_bar(k) + Z_k: <= 1 inside. A set of no generators (Z_0 = {0} from one start) has
    gauge 0 at its point and inf elsewhere."""
    out = np.empty(errors.shape[0])
    for k, e in enumerate(errors):
        centre, z = certificate.tube(k)
        if z.order == 0:
            out[k] = 0.0 if np.array_equal(e, centre + z.center) else np.inf
        else:
            out[k] = float(z.gauge(e - centre))
    return out
