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
the command's one error line). A scenario with ``[tube] model = "funnel"`` gives the start
box as ``tube.start_box`` (``start_box`` overrides it).

With ``frontier`` the largest certified slip interval is also bisected for the start boxes
0, 0.5, 1 and 2 times the start box (a circle from one start: times +-[1 cm, 1 cm,
0.02 rad]) in [FRONTIER_LOW, ``largest`` or 2.5 slip_spread] to 1e-3, and written as
``DIR/frontier.json`` and ``DIR/frontier.png`` (:mod:`rlmpc.studies.frontier_plot`). A bar
on stderr (a terminal only) counts the certificates, frontier boxes and adversarial runs.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..errors import ParameterError, SetComputationError
from ..files import check_folder, write_atomically, write_text
from ..limits import MAX_RUNS
from . import build
from .frontier_plot import FRONTIER_SCALES, draw_frontier, frontier_data
from .progress import progress_bar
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
CIRCLE_FRONTIER_BOX = (0.01, 0.01, 0.02)  # m, m, rad: the frontier's base box from one start
FRONTIER_LOW = 0.001  # the frontier's bisection starts here
BISECTION_RESOLUTION = 5e-4  # largest_slip's default


def certify_scenario(scenario: Scenario, out: Path, start_box: tuple[float, ...] | None = None,
                     largest: float | None = None, runs: int = 0, frontier: bool = False,
                     progress: bool | None = None) -> Path:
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
    names = ["certificate.json"] + (["frontier.json", "frontier.png"] if frontier else [])
    check_folder(out, names, "--out")  # before the work, not after it
    problem = build.problem(scenario)
    spread = float(scenario.slip_spread)
    if largest is not None and not largest > spread:
        raise ParameterError(f"--largest {largest} must exceed the scenario's slip_spread "
                             f"{spread}; give the upper end of the bisection")
    if start_box is None and scenario.tube_model == "funnel":
        start_box = tuple(scenario.tube_start_box)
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
    bisections = 0 if largest is None else 2 + int(np.ceil(np.log2(
        max((largest - spread) / BISECTION_RESOLUTION, 1.0))))
    total = max(bisections, 1) + len(FRONTIER_SCALES) * frontier + len(ADVERSARIES) * runs
    with progress_bar(total, "task", "certifying", progress) as bar:
        bisection = None
        if largest is None:
            bar.set_postfix_str(f"slip +-{spread:g}")
            certificate = certify(spread)
            bar.update()
        else:
            bisection = largest_slip(certify, spread, largest,
                                     progress=lambda delta, _: bar.update())
            if bisection.certified is None:
                why = bisection.refused[1] if bisection.refused else "nothing certified"
                raise SetComputationError(f"no slip interval in [{spread}, {largest}] is "
                                          f"certified: {why}")
            certificate = bisection.certified
        content: dict[str, object] = {"certificate": certificate.summary()}
        if bisection is not None:
            content["bisection"] = {
                "tried": [{"slip_spread": d, "certified": ok, "seconds": s}
                          for d, ok, s in bisection.tried],
                "smallest_refused": None if bisection.refused is None else {
                    "slip_spread": bisection.refused[0], "why": bisection.refused[1]}}
        if runs > 0:
            campaign = {}
            for adversary in ADVERSARIES:
                bar.set_postfix_str(adversary)
                campaign[adversary] = asdict(attack(problem, certificate, adversary, runs,
                                                    steps, progress=bar.update))
            content["campaign"] = campaign
        rows = None
        if frontier:
            bar.set_postfix_str("frontier")
            base = box if any(b > 0.0 for b in box) or problem.model.time_varying else \
                CIRCLE_FRONTIER_BOX
            rows = frontier_data(problem, scenario.initial_error, base, FRONTIER_LOW,
                                 largest if largest is not None else 2.5 * spread,
                                 progress=bar.update)
    out.mkdir(parents=True, exist_ok=True)
    if rows is not None:
        write_text(out / "frontier.json", json.dumps(rows, indent=2) + "\n", "--out")
        kind = "trajectory" if problem.model.time_varying else "circle"
        write_atomically(out / "frontier.png", lambda path: draw_frontier(
            rows, f"largest certified slip interval against the start box ({kind})", path),
            "--out")
    text = json.dumps(content, indent=2, default=lambda x: np.asarray(x).tolist()) + "\n"
    return write_text(out / "certificate.json", text, "--out")
