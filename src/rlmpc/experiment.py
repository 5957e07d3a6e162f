"""The paper's circle experiment (Sec. V, Table 1, Figures 2-5), four controllers.

All four controllers run on the same drawn disturbance (linear plant) or slip (nonlinear
plant) sequence from the same initial error:

=========== =================================== ==================
name        controller                          decision variables
=========== =================================== ==================
lmpc        LMPC, Eq. (12), a = 0.9, N = [2, 2] 4
robust_lmpc tube LMPC, Eqs. (13-18)             4
mpc         standard MPC (pulse basis)          2 Np = 30
tube_mpc    standard tube MPC (pulse basis)     2 Np = 30
=========== =================================== ==================

The tube of a non-robust controller (for Figures 4-5 and its tube-exit count) is Z around
the same controller's disturbance-free run: that is how the paper shows LMPC leaving it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from . import limits
from ._checks import (FloatArray, as_vector, check_finite_scalar, check_positive,
                      check_positive_int, show)
from .controller import LMPC, RobustLMPC, Verification
from .errors import ParameterError
from .laguerre import LaguerreBasis
from .plant import LinearPlant, NonlinearPlant, draw_disturbances, draw_slips
from .problem import TrackingProblem, paper_problem, slip_disturbance_set
from .simulation import ClosedLoopResult, simulate
from .tube import TubeTightening

__all__ = ["CONTROLLERS", "ExperimentConfig", "ExperimentResult", "build_controller",
           "run_experiment"]

CONTROLLERS = ("lmpc", "robust_lmpc", "mpc", "tube_mpc")
LABELS = {"lmpc": "LMPC", "robust_lmpc": "Robust LMPC", "mpc": "MPC", "tube_mpc": "Tube MPC"}
WARM_UP_STEPS = 20  # untimed steps per controller before its run (imports, caches)


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of one run of the paper's experiment.

    Attributes:
        plant: "linear" (Eq. 8 with d in D) or "nonlinear" (slipping robot).
        steps: samples to simulate; 160 is one lap of the paper's circle.
        seed: seed of the disturbance or slip sequence.
        disturbance: "uniform" in D or at its "vertex" points (linear plant).
        slip_spread: |i - i_nominal| bound per wheel (nonlinear plant, and D if "slip").
        disturbance_set: D as the paper's "box" (|d_1|, |d_3| <= 0.015, d_2 = 0) or derived
            from the "slip" spread and the wheel-speed limits.
        initial_error: e(0) = [e_x m, e_y m, e_theta rad].
        epsilon: accuracy of the minimal-RPI approximation (m / rad).
        discretisation: "euler" (paper Eq. 6) or "zoh".
        pole, orders, horizon: the Laguerre network and Np.
    """

    plant: Literal["linear", "nonlinear"] = "linear"
    steps: int = 160
    seed: int = 0
    disturbance: Literal["uniform", "vertex"] = "uniform"
    slip_spread: float = 0.01
    disturbance_set: Literal["box", "slip"] = "box"
    initial_error: tuple[float, float, float] = (-0.10, -0.20, -0.20)
    epsilon: float = 1e-5
    discretisation: Literal["euler", "zoh"] = "euler"
    pole: float = 0.9
    orders: tuple[int, ...] = (2, 2)
    horizon: int = 15

    def __post_init__(self) -> None:
        # Invariant: sizes are checked against rlmpc.limits here, before anything is built.
        if self.plant not in ("linear", "nonlinear"):
            raise ParameterError(f"plant must be 'linear' or 'nonlinear', got {show(self.plant)}")
        if self.disturbance_set not in ("box", "slip"):
            raise ParameterError(
                f"disturbance_set must be 'box' or 'slip', got {show(self.disturbance_set)}"
            )
        if self.disturbance not in ("uniform", "vertex"):
            raise ParameterError(
                f"disturbance must be 'uniform' or 'vertex', got {show(self.disturbance)}"
            )
        check_positive_int(
            self.steps, "steps", limits.MAX_STEPS,
            lambda n: f"the run would record about "
                      f"{limits.format_bytes(limits.experiment_bytes(n))}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0, got {show(self.seed)}")
        if self.seed > limits.MAX_SEED:
            raise ParameterError(f"seed must be an integer in [0, 2**64 - 1] (rlmpc.limits), "
                                 f"got {show(self.seed)}")
        epsilon = check_positive(self.epsilon, "epsilon")
        if epsilon < limits.MIN_EPSILON:
            raise ParameterError(
                f"epsilon must be >= {limits.MIN_EPSILON:g} (rlmpc.limits), got {epsilon:g}: "
                "finer than float64 resolves, and the tube's facets grow with 1/epsilon")
        e0 = as_vector(self.initial_error, "initial_error", 3)
        if float(np.max(np.abs(e0))) > limits.MAX_LENGTH:
            raise ParameterError(
                f"initial_error must lie within +-{limits.MAX_LENGTH:g} m or rad "
                f"(rlmpc.limits), got {show(e0)}")
        spread = check_finite_scalar(self.slip_spread, "slip_spread")
        if not 0.0 <= spread < 1.0:
            raise ParameterError(f"slip_spread must lie in [0, 1), got {spread}")
        # MPC and tube MPC use the pulse basis, m Np decision variables: check Np for it first.
        inputs = min(len(self.orders), limits.MAX_INPUTS) if isinstance(
            self.orders, (tuple, list)) and self.orders else 2
        check_positive_int(
            self.horizon, "horizon Np", limits.MAX_DECISION_VARIABLES // inputs,
            lambda n: f"standard MPC would have {inputs} x {show(n)} decision variables, more "
                      f"than {limits.MAX_DECISION_VARIABLES:,}, and its matrices would take about "
                      f"{limits.format_bytes(limits.basis_bytes([n] * inputs, n))}")
        LaguerreBasis(self.pole, self.orders, self.horizon)  # validates pole, orders, horizon


@dataclass(frozen=True, eq=False)
class ExperimentResult:
    """Closed-loop results of the four controllers and the tube they share."""

    config: ExperimentConfig
    problem: TrackingProblem
    tube: TubeTightening
    results: dict[str, ClosedLoopResult] = field(default_factory=dict)
    decision_variables: dict[str, int] = field(default_factory=dict)


def build_controller(
    name: str, problem: TrackingProblem, config: ExperimentConfig,
    verification: Verification = "certificate",
) -> LMPC | RobustLMPC:
    """One of :data:`CONTROLLERS` for ``problem``, with the basis and epsilon of ``config``;
    ``verification`` is how a robust controller's tube is checked (see :func:`design_tube`)."""
    if name not in CONTROLLERS:
        raise ParameterError(
            f"controller must be one of {', '.join(CONTROLLERS)}, got {show(name)}")
    if name in ("lmpc", "robust_lmpc"):
        basis = LaguerreBasis(config.pole, config.orders, config.horizon)
    else:
        basis = LaguerreBasis.pulse(len(config.orders), config.horizon)
    if name in ("robust_lmpc", "tube_mpc"):
        return RobustLMPC(problem, basis, epsilon=config.epsilon, verification=verification)
    return LMPC(problem, basis)


def _controllers(
    problem: TrackingProblem, config: ExperimentConfig
) -> tuple[dict[str, LMPC | RobustLMPC], TubeTightening]:
    """The four controllers, and the tube they share (Z does not depend on the basis)."""
    # The reported tube (robust LMPC's) is checked exhaustively, on every facet of Z.
    controllers = {name: build_controller(name, problem, config,
                                          "facets" if name == "robust_lmpc" else "certificate")
                   for name in CONTROLLERS}
    robust = controllers["robust_lmpc"]
    assert isinstance(robust, RobustLMPC)
    return controllers, robust.tube


def run_experiment(
    config: ExperimentConfig | None = None,
    problem: TrackingProblem | None = None,
    progress: Callable[[int], None] | None = None,
) -> ExperimentResult:
    """Run the four controllers of the paper's experiment; ``progress(n)`` after n steps."""
    config = ExperimentConfig() if config is None else config
    if problem is None:
        problem = paper_problem(config.discretisation)
        if config.disturbance_set == "slip":
            spread = [config.slip_spread] * 2
            d = slip_disturbance_set(problem.model, spread, problem.wheel_speed_bounds)
            problem = replace(problem, disturbance=d)
    controllers, tube = _controllers(problem, config)
    facets = tube.z.facets()
    steps = config.steps
    e0 = np.asarray(config.initial_error, dtype=np.float64)

    if config.plant == "linear":
        realisation = draw_disturbances(
            problem.disturbance, steps, config.seed, config.disturbance == "vertex")
        calm: FloatArray = np.zeros_like(realisation)

        def make_plant(sequence: FloatArray) -> LinearPlant | NonlinearPlant:
            return LinearPlant(problem.model, sequence)
    else:
        nominal_slip = problem.model.robot.nominal_slip
        realisation = draw_slips(nominal_slip, [config.slip_spread] * 2, steps, config.seed)
        calm = np.tile(nominal_slip, (steps, 1))

        def make_plant(sequence: FloatArray) -> LinearPlant | NonlinearPlant:
            return NonlinearPlant(problem.model, sequence)

    done = 0

    def tick(_: int) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done)

    out = ExperimentResult(config, problem, tube)
    for name, controller in controllers.items():
        warm = make_plant(calm)
        controller.reset(warm.reset(e0))
        for k in range(min(WARM_UP_STEPS, steps)):
            warm.step(k, controller.step(warm.error).wheel_speeds)
        nominal = None
        if not controller.robust:
            calm_run = simulate(controller, make_plant(calm), problem, e0, steps, progress=tick)
            nominal = calm_run.error
        out.results[name] = simulate(controller, make_plant(realisation), problem, e0, steps,
                                     tube=(tube.z, facets), nominal=nominal, progress=tick)
        out.decision_variables[name] = controller.decision_variables
    return out


def total_steps(config: ExperimentConfig) -> int:
    """Steps :func:`run_experiment` reports to ``progress`` (for a progress bar)."""
    return config.steps * (len(CONTROLLERS) + 2)
