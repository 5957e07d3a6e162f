"""The controller ``rlmpc export`` writes for a scenario: the one ``rlmpc run`` runs.

``rlmpc run`` builds its controllers with :func:`rlmpc.studies.experiment.build_controller`
(robust LMPC's tube checked on every facet of Z, and with ``[tube] model = "nonlinear"`` the
tube certified on the slipping robot, its terminal set's rows included). The export goes
through the same function with the same arguments, so the exported constants are those of
the controller the run steps; only where the step runs differs (``native=False``: the Python
step, whose closed loop the export's test vectors record).

``mpc`` and ``tube_mpc`` are the run's standard MPC and tube MPC: the same C step on the
pulse basis (2 Np decision variables), the QP the Laguerre controllers are measured against.

``certified`` (a scenario with ``[tube] model = "funnel"``) is the certified funnel law
``rlmpc run`` runs beside the four controllers (:mod:`rlmpc.studies.funnel_run`): the
scenario is certified first, and its law exported.

What the C step cannot carry is refused in one line before anything is designed: the
slip-adaptive controller (``estimate_slip``) re-designs itself while it runs, and the C step
holds one designed controller.
"""

from __future__ import annotations

from typing import Literal

from .. import limits
from ..control.controller import LMPC
from ..control.robust import RobustLMPC
from ..control.sample_model import REFERENCE_WIDTH
from ..errors import ParameterError
from ..studies import build
from ..studies.experiment import build_controller, design_certified_tube
from ..studies.funnel_run import certified_controller, certify_run
from ..studies.scenario import Scenario
from .checks import Precision

__all__ = ["EXPORTABLE", "Exportable", "scenario_controller"]

Exportable = Literal["robust_lmpc", "lmpc", "mpc", "tube_mpc", "certified"]
EXPORTABLE: tuple[Exportable, ...] = ("robust_lmpc", "lmpc", "mpc", "tube_mpc", "certified")
# per sample: the reference [v_r, omega_r, w_ff_l, w_ff_r]
_CONSTANTS_PER_SAMPLE = REFERENCE_WIDTH


def scenario_controller(scenario: Scenario, name: Exportable = "robust_lmpc",
                        precision: Precision = "double",
                        max_flash: int = limits.DEFAULT_EXPORT_FLASH,
                        streaming: bool = False) -> LMPC | RobustLMPC:
    """``name`` as ``rlmpc run`` builds it for ``scenario``, with its Python step.

    A trajectory whose per-sample data alone would exceed ``max_flash`` bytes is refused
    before the design (:data:`_CONSTANTS_PER_SAMPLE` constants a sample: the reference), so
    a reference of a thousand laps is not designed only to be refused by the export; a
    ``streaming`` export stores no samples, so nothing is refused for them."""
    if name not in EXPORTABLE:
        raise ParameterError(f"the export writes one of {', '.join(EXPORTABLE)}, got {name!r}")
    if scenario.estimate_slip:
        raise ParameterError(
            "the scenario sets estimate_slip = true: its controller re-designs itself around "
            "the slip estimate while it runs, and the exported C step holds one designed "
            "controller; set estimate_slip = false to export the controller designed for the "
            "nominal slip")
    if name == "certified" and scenario.tube_model != "funnel":
        raise ParameterError(
            f"the certified controller is the funnel certificate's law, and tube.model is "
            f"{scenario.tube_model!r}; set [tube] model = \"funnel\" to export it")
    # the QP windows' size, before anything is built (the certified law keeps robust LMPC's)
    build.check_sizes(scenario, ("robust_lmpc" if name == "certified" else name,))
    config = build.experiment_config(scenario)
    problem = build.problem(scenario)
    samples = getattr(problem.model.reference, "steps", None)
    if samples is not None and not streaming:
        least = int(samples) * _CONSTANTS_PER_SAMPLE * (8 if precision == "double" else 4)
        if least + limits.EXPORT_CODE_BYTES > max_flash:
            raise ParameterError(
                f"the reference has {int(samples):,} samples: their data alone take at least "
                f"{limits.format_bytes(least)} of flash in {precision} "
                f"({_CONSTANTS_PER_SAMPLE} constants a sample), more than --max-flash "
                f"{max_flash:,} B; shorten the reference (fewer samples or laps), use "
                "--precision float or --streaming, or raise --max-flash to the target's "
                "flash")
    if name == "certified":
        certificate = certify_run(problem, config.slip_spread, config.initial_error,
                                  config.tube_start_box)
        return certified_controller(problem, certificate, native=False)
    certified = (design_certified_tube(problem, config)
                 if config.tube_model == "nonlinear" and name in ("robust_lmpc", "tube_mpc")
                 else None)
    # the run checks robust LMPC's tube on every facet of Z (its reported tube)
    verification = "facets" if name == "robust_lmpc" else "certificate"
    controller = build_controller(name, problem, config, verification, certified, native=False)
    assert isinstance(controller, (LMPC, RobustLMPC))  # estimate_slip is refused above
    return controller
