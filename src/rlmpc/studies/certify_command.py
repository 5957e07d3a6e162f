"""``rlmpc certify SCENARIO --out DIR``: the slip certificate of a scenario, written down.

The scenario gives the robot, the reference, Ts, Q and R (the tube gain is their LQR), E,
the wheel limits, the slip interval (``[disturbance] slip_spread``) and the start
(``[run] initial_error``). On a circle the certificate is
:func:`~rlmpc.studies.slip_certificate.certify_circle` from that start (with ``start_box``,
from every start within it); along a trajectory it is
:func:`~rlmpc.studies.slip_certificate.certify_periodic` from the box ``start_box`` (one
lap, repeated). With ``largest`` the slip interval is bisected up to it
(:func:`~rlmpc.studies.slip_certificate.largest_slip`) and the largest certificate found is
written; with ``runs`` each adversary of :mod:`rlmpc.studies.slip_attack` runs that many
times against it. ``DIR/certificate.json`` holds the certificate's numbers, what was proved
and the campaign's counts; nothing is written when nothing is certified (the refusal is
the command's one error line).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..errors import ParameterError, SetComputationError
from ..files import check_folder, write_text
from ..limits import MAX_RUNS
from . import build
from .scenario_value import Scenario
from .slip_attack import ADVERSARIES, attack
from .slip_certificate import (
    CircleCertificate,
    PeriodicCertificate,
    certify_circle,
    certify_periodic,
    largest_slip,
)

__all__ = ["DEFAULT_START_BOX", "certify_scenario"]

DEFAULT_START_BOX = (0.02, 0.02, 0.05)  # m, m, rad: a trajectory's start box by default


def certify_scenario(scenario: Scenario, out: Path, start_box: tuple[float, ...] | None = None,
                     largest: float | None = None, runs: int = 0) -> Path:
    """Certify ``scenario`` (module docstring) and write ``out/certificate.json``; returns
    its path. ``runs`` is 0 (no campaign) or a whole number up to
    :data:`~rlmpc.limits.MAX_RUNS`; ``out`` is checked before anything is computed.

    Raises:
        SetComputationError: nothing certifies (one line).
        ParameterError: a bad ``runs`` or ``largest``; an
            :class:`~rlmpc.errors.OutputPathError` for an ``out`` that cannot be written.
    """
    if (isinstance(runs, bool) or not isinstance(runs, (int, np.integer))
            or not 0 <= runs <= MAX_RUNS):
        raise ParameterError(f"--runs must be 0 (no campaign) or a whole number up to "
                             f"{MAX_RUNS:,} (rlmpc.limits.MAX_RUNS), got {runs!r:.40}")
    check_folder(out, ["certificate.json"], "--out")  # before the work, not after it
    problem = build.problem(scenario)
    spread = float(scenario.slip_spread)
    if largest is not None and not largest > spread:
        raise ParameterError(f"--largest {largest} must exceed the scenario's slip_spread "
                             f"{spread}; give the upper end of the bisection")
    if problem.model.time_varying:
        box = DEFAULT_START_BOX if start_box is None else start_box

        def certify(delta: float) -> CircleCertificate | PeriodicCertificate:
            return certify_periodic(problem, delta, box)
        steps = int(problem.model.reference.steps)  # type: ignore[attr-defined]
    else:
        box = (0.0, 0.0, 0.0) if start_box is None else start_box

        def certify(delta: float) -> CircleCertificate | PeriodicCertificate:
            return certify_circle(problem, delta, scenario.initial_error,
                                  start_halfwidths=box)
        steps = 160
    frontier = None
    if largest is None:
        certificate = certify(spread)
    else:
        frontier = largest_slip(certify, spread, largest)
        if frontier.certified is None:
            why = frontier.refused[1] if frontier.refused else "nothing certified"
            raise SetComputationError(f"no slip interval in [{spread}, {largest}] is "
                                      f"certified: {why}")
        certificate = frontier.certified
    content: dict[str, object] = {"certificate": certificate.summary()}
    if frontier is not None:
        content["bisection"] = {
            "tried": [{"slip_spread": d, "certified": ok, "seconds": s}
                      for d, ok, s in frontier.tried],
            "smallest_refused": None if frontier.refused is None else {
                "slip_spread": frontier.refused[0], "why": frontier.refused[1]}}
    if runs > 0:
        content["campaign"] = {adversary: asdict(attack(problem, certificate, adversary, runs,
                                                        steps))
                               for adversary in ADVERSARIES}
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps(content, indent=2, default=lambda x: np.asarray(x).tolist()) + "\n"
    return write_text(out / "certificate.json", text, "--out")
