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

Off the paper, the plant may differ from the model (:class:`~rlmpc.model.plant.PlantSpec`:
actual slip, slip events, actuator lag, measurement noise), be the MuJoCo robot
(``plant="mujoco"``, :mod:`rlmpc.robots.mujoco_robot`), and every controller may estimate the
slip online (``estimate_slip``, :class:`~rlmpc.control.adaptive.SlipAdaptiveController`). The
disturbance-free run is always the controller on its own model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from .. import limits
from .._checks import (
    FloatArray,
    as_vector,
    check_finite_scalar,
    check_positive,
    check_positive_int,
    show,
)
from ..control.adaptive import SlipAdaptiveController
from ..control.controller import LMPC
from ..control.envelope import EnvelopeTube, SpeedEnvelope, centre_regulator
from ..control.funnel_law import CertifiedLMPC
from ..control.laguerre import LaguerreBasis
from ..control.lqr import LinearQuadraticRegulator
from ..control.nonlinear_tube import (
    CERTIFIED_REGION,
    NonlinearEnvelopeTube,
    NonlinearTube,
    design_nonlinear_envelope_tube,
    design_nonlinear_tube,
)
from ..control.robust import RobustLMPC, Verification
from ..errors import ParameterError
from ..model.estimation import SlipEstimator
from ..model.plant import (
    LinearPlant,
    NoisyMeasurement,
    NonlinearPlant,
    PlantSpec,
    draw_disturbances,
    slip_schedule,
)
from ..model.problem import TrackingProblem, paper_problem, slip_disturbance_set
from ..robots.mujoco_robot import MujocoPlant, MujocoRobot
from ..sets.remainder import RemainderRegion
from ..sets.terminal import InvariantFeasibleSet
from ..sets.tube import TubeTightening
from .funnel_run import Certificate, certified_controller, certify_run, funnel_gauge
from .progress import progress_bar, wants_progress
from .simulation import ClosedLoopResult, simulate

__all__ = ["CONTROLLERS", "PLANTS", "TUBE_MODELS", "ExperimentConfig", "ExperimentResult",
           "build_controller", "design_certified_tube", "draw_realisation", "make_plant",
           "run_experiment"]

PLANTS = ("linear", "nonlinear", "mujoco")
TUBE_MODELS = ("linear", "nonlinear", "funnel")
# R of the shipped certified scenario (rlmpc.control.nonlinear_tube.CERTIFIED_REGION)
DEFAULT_TUBE_REGION = (float(CERTIFIED_REGION[1][0]), float(CERTIFIED_REGION[1][1]),
                       float(CERTIFIED_REGION[1][2]), float(CERTIFIED_REGION[3][0]))
AnyController = LMPC | RobustLMPC | SlipAdaptiveController
AnyPlant = LinearPlant | NonlinearPlant | NoisyMeasurement | MujocoPlant

CONTROLLERS = ("lmpc", "robust_lmpc", "mpc", "tube_mpc")
LABELS = {"lmpc": "LMPC", "robust_lmpc": "Robust LMPC", "mpc": "MPC", "tube_mpc": "Tube MPC",
          "certified": "Certified"}  # "certified": the funnel law, with tube_model "funnel"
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
        plant_spec: how the robot differs from the model (nonlinear and MuJoCo plants;
            measurement noise on any plant).
        mujoco: the MuJoCo robot's physical parameters (``plant="mujoco"``).
        estimate_slip: every controller estimates the slip online and re-designs itself.
        forgetting, redesign_step: the estimator's forgetting factor and the slip
            resolution of the designs.
        tube_model: the model the robust controllers' tube is certified on: "linear" (the
            error model with d in D, :func:`~rlmpc.control.robust.design_tube`) or
            "nonlinear" (the slipping robot with slip in ``[i - slip_spread, i +
            slip_spread]``, :func:`~rlmpc.control.nonlinear_tube.design_nonlinear_tube` on
            a circle, :func:`~rlmpc.control.nonlinear_tube.design_nonlinear_envelope_tube`
            over a trajectory's speed envelope), or "funnel": the four controllers with the
            linear tube, and besides them the certified funnel law ("certified",
            :mod:`rlmpc.studies.funnel_run`), certified on the slipping robot for that
            slip interval from e(0) + ``tube_start_box``.
        tube_start_box: half-widths [e_x m, e_y m, e_theta rad] of the starts the funnel
            certificate covers: around e(0) on a circle, around 0 at sample 0 along a
            trajectory (which must hold e(0)).
        tube_region: the nominal region R of the nonlinear tube, half-widths
            [e_x m, e_y m, e_theta rad, u rad/s] of the boxes of e_bar and u_bar.
    """

    plant: Literal["linear", "nonlinear", "mujoco"] = "linear"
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
    plant_spec: PlantSpec = PlantSpec()
    mujoco: MujocoRobot = MujocoRobot()
    estimate_slip: bool = False
    forgetting: float = 0.9
    redesign_step: float = 0.01
    tube_model: Literal["linear", "nonlinear"] = "linear"
    tube_region: tuple[float, float, float, float] = DEFAULT_TUBE_REGION
    tube_start_box: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        # Invariant: sizes are checked against rlmpc.limits here, before anything is built.
        if self.plant not in PLANTS:
            raise ParameterError(
                f"plant must be one of {', '.join(PLANTS)}, got {show(self.plant)}")
        if not isinstance(self.plant_spec, PlantSpec):
            raise ParameterError(f"plant_spec must be a PlantSpec, got {show(self.plant_spec)}")
        if not isinstance(self.mujoco, MujocoRobot):
            raise ParameterError(f"mujoco must be a MujocoRobot, got {show(self.mujoco)}")
        if not isinstance(self.estimate_slip, bool):
            raise ParameterError(
                f"estimate_slip must be True or False, got {show(self.estimate_slip)}")
        forgetting = check_finite_scalar(self.forgetting, "forgetting")
        if not 0.0 < forgetting <= 1.0:
            raise ParameterError(f"forgetting must lie in (0, 1], got {forgetting}")
        check_positive(self.redesign_step, "redesign_step")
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
        if self.steps > limits.MAX_RUN_STEPS:  # the traces' budget, before any is allocated
            raise ParameterError(
                f"steps = {self.steps:,}: the run would record about "
                f"{limits.format_bytes(limits.run_bytes(self.steps))}, more than "
                f"{limits.format_bytes(limits.MAX_RUN_BYTES)} (rlmpc.limits.MAX_RUN_BYTES); "
                f"use at most {limits.MAX_RUN_STEPS:,} steps (rlmpc.limits.MAX_RUN_STEPS), or "
                "several shorter runs")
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
        if self.tube_model not in TUBE_MODELS:
            raise ParameterError(f"tube_model must be one of {', '.join(TUBE_MODELS)}, got "
                                 f"{show(self.tube_model)}")
        region = as_vector(self.tube_region, "tube_region", 4)
        if np.any(region <= 0.0) or float(np.max(region)) > limits.MAX_LENGTH:
            raise ParameterError(
                f"tube_region half-widths must lie in (0, {limits.MAX_LENGTH:g}], got "
                f"{show(region)}")
        box = as_vector(self.tube_start_box, "tube_start_box", 3)
        if np.any(box < 0.0) or float(np.max(box)) > limits.MAX_LENGTH:
            raise ParameterError(
                f"tube_start_box half-widths must lie in [0, {limits.MAX_LENGTH:g}], got "
                f"{show(box)}")
        if self.tube_model != "linear" and self.estimate_slip:
            raise ParameterError(
                f"the {self.tube_model} tube is certified for one slip interval; it does not "
                "combine with estimate_slip (the re-designs would drop the certificate)")

    def region(self) -> RemainderRegion:
        """R of the nonlinear tube (:attr:`tube_region` as symmetric boxes)."""
        e_x, e_y, e_theta, u = self.tube_region
        return RemainderRegion.symmetric([e_x, e_y, e_theta], [u, u])


@dataclass(frozen=True, eq=False)
class ExperimentResult:
    """Closed-loop results of the four controllers and the tube they share."""

    config: ExperimentConfig
    problem: TrackingProblem
    tube: TubeTightening | EnvelopeTube
    results: dict[str, ClosedLoopResult] = field(default_factory=dict)
    decision_variables: dict[str, int] = field(default_factory=dict)
    # the tube certified on the robot, if asked for (on a trajectory: over its envelope)
    certified: NonlinearTube | NonlinearEnvelopeTube | None = None
    invariant: InvariantFeasibleSet | None = None  # robust LMPC's invariant feasible set
    # tube_model "funnel": the slip certificate the "certified" controller runs
    funnel: Certificate | None = None


def build_controller(
    name: str, problem: TrackingProblem, config: ExperimentConfig,
    verification: Verification = "certificate",
    tube: EnvelopeTube | NonlinearTube | NonlinearEnvelopeTube | None = None,
    native: bool | None = None,
) -> AnyController:
    """One of :data:`CONTROLLERS` for ``problem``, with the basis and epsilon of ``config``;
    ``verification`` is how a robust controller's tube is checked (see :func:`design_tube`);
    ``tube``, a trajectory's envelope tube designed beforehand for ``problem.envelope``, or
    on a circle a :class:`~rlmpc.control.nonlinear_tube.NonlinearTube` (robust controllers
    only: the others ignore it); ``native``, where the step runs (LMPC's ``native``).
    With ``config.estimate_slip`` the controller is wrapped in a
    :class:`~rlmpc.control.adaptive.SlipAdaptiveController` that re-designs it around the estimate
    (D follows the estimate when it is derived from the slip)."""
    if name not in CONTROLLERS:
        raise ParameterError(
            f"controller must be one of {', '.join(CONTROLLERS)}, got {show(name)}")
    if name in ("lmpc", "robust_lmpc"):
        basis = LaguerreBasis(config.pole, config.orders, config.horizon)
    else:
        basis = LaguerreBasis.pulse(len(config.orders), config.horizon)

    if tube is None and config.tube_model == "nonlinear" and name in ("robust_lmpc", "tube_mpc"):
        tube = design_certified_tube(problem, config)

    def build(at: TrackingProblem) -> LMPC | RobustLMPC:
        if name in ("robust_lmpc", "tube_mpc"):
            return RobustLMPC(at, basis, epsilon=config.epsilon, verification=verification,
                              tube=tube if at is problem else None, native=native)
        return LMPC(at, basis, native=native)

    if not config.estimate_slip:
        return build(problem)
    model = problem.model
    spread = [config.slip_spread] * 2 if config.disturbance_set == "slip" else None
    return SlipAdaptiveController(problem, build, SlipEstimator(model.robot, model.ts,
                                                                config.forgetting),
                                  config.redesign_step, spread)


def draw_realisation(config: ExperimentConfig, problem: TrackingProblem, seed: int,
                     steps: int | None = None) -> FloatArray:
    """The disturbance (linear plant, (N, 3)) or slip (kinematic robot, (N, 2)) sequence of
    one run; the MuJoCo robot draws nothing (its slip comes from friction): (N, 0)."""
    steps = config.steps if steps is None else steps
    if config.plant == "linear":
        return draw_disturbances(problem.disturbance, steps, seed,
                                 config.disturbance == "vertex")
    if config.plant == "mujoco":
        return np.zeros((steps, 0))
    return slip_schedule(problem.model.robot.nominal_slip, config.plant_spec,
                         [config.slip_spread] * 2, problem.model.ts, steps, seed)


def make_plant(config: ExperimentConfig, problem: TrackingProblem, realisation: FloatArray,
               seed: int) -> AnyPlant:
    """The plant of ``config`` with ``realisation`` (from :func:`draw_realisation`) and,
    with measurement noise, noise seeded by ``seed``."""
    spec = config.plant_spec
    plant: LinearPlant | NonlinearPlant | MujocoPlant
    if config.plant == "linear":
        plant = LinearPlant(problem.model, realisation)
    elif config.plant == "mujoco":
        plant = MujocoPlant(problem.model, config.mujoco)
    else:
        plant = NonlinearPlant(problem.model, realisation, spec.actuator_lag)
    if spec.measurement_noise is None:
        return plant
    noise_seed = int(np.random.SeedSequence([seed, 2]).generate_state(1, np.uint32)[0])
    return NoisyMeasurement(plant, spec.measurement_noise, noise_seed)


def model_plant(config: ExperimentConfig, problem: TrackingProblem) -> LinearPlant | NonlinearPlant:
    """The controller's own model as a plant: no disturbance, or the nominal slip."""
    steps = config.steps
    if config.plant == "linear":
        return LinearPlant(problem.model, np.zeros((steps, 3)))
    return NonlinearPlant(problem.model, np.tile(problem.model.robot.nominal_slip, (steps, 1)))


def design_certified_tube(problem: TrackingProblem, config: ExperimentConfig
                          ) -> NonlinearTube | NonlinearEnvelopeTube:
    """The tube certified on the slipping robot for ``config`` (``tube_model = "nonlinear"``):
    R = ``config.region()``, slip in [i - slip_spread, i + slip_spread], Np = horizon; on a
    trajectory over the speed envelope the controllers use (``problem.envelope``, default the
    smallest one holding the reference and its horizon), with its centre gain and the robust
    terminal set O; on either, epsilon = ``config.epsilon``."""
    model = problem.model
    if model.time_varying:
        samples = int(getattr(model.reference, "steps", 1)) + config.horizon
        envelope = (SpeedEnvelope.of(model.reference, samples) if problem.envelope is None
                    else problem.envelope)
        return design_nonlinear_envelope_tube(
            problem, envelope, centre_regulator(problem, envelope), config.region(),
            [config.slip_spread] * 2, config.horizon, epsilon=config.epsilon)
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    return design_nonlinear_tube(problem, lqr, config.region(), [config.slip_spread] * 2,
                                 config.horizon, epsilon=config.epsilon)


def _controllers(
    problem: TrackingProblem, config: ExperimentConfig, progress: bool | None = False
) -> tuple[dict[str, AnyController], TubeTightening | EnvelopeTube,
           NonlinearTube | NonlinearEnvelopeTube | None]:
    """The four controllers, the tube they share (Z does not depend on the basis) and, with
    ``tube_model = "nonlinear"``, the certified tube it comes from; with "funnel" also the
    slip certificate's controller ("certified", which holds its certificate); ``progress``:
    a bar over the designs (:func:`~rlmpc.studies.progress.progress_bar`)."""
    nonlinear = config.tube_model == "nonlinear"
    funnel = config.tube_model == "funnel"
    if funnel and problem.wheel_step_limit is not None:
        raise ParameterError(
            "the funnel certificate bounds the wheel speeds, not their steps: it does not "
            "combine with a wheel acceleration limit (leave limits.wheel_acceleration out)")
    with progress_bar(len(CONTROLLERS) + nonlinear + 2 * funnel, "design",
                      "designing the controllers", progress) as bar:
        certified = None
        if nonlinear:
            bar.set_postfix_str("certified tube")
            certified = design_certified_tube(problem, config)
            bar.update()
        controllers: dict[str, AnyController] = {}
        for name in CONTROLLERS:
            bar.set_postfix_str(name)
            # The reported tube (robust LMPC's) is checked exhaustively, on every facet of Z.
            controllers[name] = build_controller(
                name, problem, config, "facets" if name == "robust_lmpc" else "certificate",
                certified)
            bar.update()
        if funnel:
            bar.set_postfix_str("slip certificate")
            certificate = certify_run(problem, config.slip_spread, config.initial_error,
                                      config.tube_start_box)
            bar.update()
            controllers["certified"] = certified_controller(problem, certificate)
            bar.update()
    robust = controllers["robust_lmpc"]
    assert isinstance(robust, (RobustLMPC, SlipAdaptiveController))
    return controllers, robust.tube, certified


def run_experiment(
    config: ExperimentConfig | None = None,
    problem: TrackingProblem | None = None,
    progress: Callable[[int], None] | None = None,
    design_progress: bool | None = None,
) -> ExperimentResult:
    """Run the four controllers of the paper's experiment; ``progress(n)`` after n steps.

    ``design_progress``: a bar on stderr over the controllers' designs while they take more
    than a second (a nonlinear tube's take tens of seconds); by default (None) only when
    stderr is a terminal, False prints nothing."""
    wants_progress(design_progress)  # refused before any work
    config = ExperimentConfig() if config is None else config
    if problem is None:
        problem = paper_problem(config.discretisation)
        if config.disturbance_set == "slip":
            spread = [config.slip_spread] * 2
            d = slip_disturbance_set(problem.model, spread, problem.wheel_speed_bounds)
            problem = replace(problem, disturbance=d)
    steps = config.steps
    samples = getattr(problem.model.reference, "steps", None)
    if samples is not None and steps > samples:
        raise ParameterError(
            f"the run asks for {steps} steps but its reference ends after {samples} samples; "
            f"a run on a trajectory ends where the trajectory ends: set steps <= {samples}")
    controllers, tube, certified = _controllers(problem, config, design_progress)
    funnel = controllers.get("certified")
    certificate = funnel.certificate if isinstance(funnel, CertifiedLMPC) else None
    facets = tube.z.facets()
    e0 = np.asarray(config.initial_error, dtype=np.float64)
    realisation = draw_realisation(config, problem, config.seed)

    done = 0

    def tick(_: int) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done)

    out = ExperimentResult(config, problem, tube, certified=certified,
                           invariant=getattr(controllers["robust_lmpc"], "invariant", None),
                           funnel=certificate)
    for name, controller in controllers.items():
        warm = model_plant(config, problem)
        controller.reset(warm.reset(e0))
        for k in range(min(WARM_UP_STEPS, steps)):
            warm.step(k, controller.step(warm.error).wheel_speeds)
        nominal = None
        if not controller.robust:
            calm_run = simulate(controller, model_plant(config, problem), problem, e0, steps,
                                progress=tick)
            nominal = calm_run.error
        own = name == "certified"  # tested against the certificate's own sets
        result = simulate(controller, make_plant(config, problem, realisation, config.seed),
                          problem, e0, steps, tube=None if own else (tube.z, facets),
                          nominal=nominal, progress=tick)
        if own:
            assert certificate is not None  # "certified" exists only with a certificate
            result = replace(result, tube_gauge=funnel_gauge(certificate, result.error))
        out.results[name] = result
        out.decision_variables[name] = controller.decision_variables
    return out


def total_steps(config: ExperimentConfig) -> int:
    """Steps :func:`run_experiment` reports to ``progress`` (for a progress bar)."""
    return config.steps * (len(CONTROLLERS) + 2 + (config.tube_model == "funnel"))
