"""LMPC (paper Eq. 12) and robust tube LMPC (Eqs. 13-18), online.

Both controllers take the measured tracking error e and return total wheel speeds
``w = w_ff + u``. A step never returns NaN: when the QP is not solved to optimality the
controller falls back, in this order, to

1. the shifted previous plan ``eta <- A_l^T eta`` (exact for Laguerre plans),
   if it still satisfies every constraint of the current QP;
2. the relaxed plan: the same QP without its state constraints (inputs and input steps
   only), which is feasible whenever u = 0 is (the reference is within the wheel limits),
   so a robot pushed out of E is driven back by a constrained plan rather than a
   saturated gain;
3. the emergency law: the unconstrained optimal gain, saturated to the input box
   (``u = sat(K e)`` for LMPC; ``u_bar = sat(K e_bar)`` inside the tightened box for the
   robust controller, which keeps the tube law ``u = u_bar + K (e - e_bar)`` inside U).

Each step records which was used. An iteration limit is never taken as success.

Off the model the tube can be left: a disturbance outside D (slip that is not the modelled
one, a physics engine) pushes ``y = e - e_bar`` out of Z, and then the tube law's
``K y`` is unbounded. So the robust controller tests ``y in Z`` at every step and, when it
is not, **re-anchors** its nominal state on the measurement, ``e_bar(k) = e(k)`` (y = 0,
a point of ``e - Z`` as in Mayne, Seron and Rakovic 2005), and plans that step with LMPC's
own QP from e, on the untightened E and U (with its fallback chain): outside its tube the
robust controller is exactly LMPC, so it tracks at least as well wherever LMPC does, and
its command lies in U. The nominal then continues as ``e_bar(k+1) = A e(k) + B u(k)``, so
once the disturbance is back in D, y(k+1) = d(k) lies in Z and the tube law resumes, with
its guarantee from the first step whose tightened QP is solved. The step reports the
re-anchoring (``recovered``) and a run counts it.

Along a sampled trajectory (``problem.model.time_varying``) both controllers predict with
A(k), ..., A(k+Np-1) and the feedforward along the horizon: every sample has its own
condensed QP window (:class:`~rlmpc.control.qp.TimeVaryingQP`, condensed when the sample is
planned for), input box U(k+j) and input-step box, and the robust controller's tube comes from the speed envelope
(:mod:`rlmpc.control.envelope`): one K and one Z for every sample. The step counts samples from
``reset``; a run ends where its reference ends.

Last, every command passes the **command guard**: each wheel speed is clipped into
``[w_min, w_max]`` and, with a wheel acceleration limit, into ``w(k-1) +- Ts a_max``, so no
command of any controller ever leaves the limits. Whenever the guard has to move a command
by more than 1e-9 rad/s the step says so (``saturated``): on the model with every solve
optimal it never does; it catches the emergency law's corner cases and anything off the
model. A measurement so large that the step's arithmetic overflows is refused with
:class:`~rlmpc.errors.MeasurementError` and leaves the controller as it was.

**Native step.** Where the C extension ``rlmpc._native.step`` was built (a C compiler and
DAQP's sources at install time), the whole step above runs in one C call on the same arrays
(:mod:`rlmpc.control.native`), with DAQP's C solver called directly: the default
(``native=None``). ``native=False`` runs this module's Python step, the reference the C step
is tested against (same commands to 1e-12, same statuses and counts); ``native=True``
requires the extension.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, show
from ..affine import affine_into
from ..errors import ControllerStateError, ParameterError, ShapeError
from ..limits import MAX_STEPS
from ..model.problem import TrackingProblem
from .design import ControllerDesign
from .fallback import PlanFollower, plan_follower, untightened_steps
from .laguerre import LaguerreBasis
from .lqr import LinearQuadraticRegulator
from .native import NATIVE_STEP, NativeController
from .qp import Condensation, QPStatus, WindowQP, condense
from .samples import TrajectorySamples, input_box_rule
from .step import (
    GUARD_TOLERANCE,
    NATIVE_MEASUREMENT,
    NATIVE_SAMPLE,
    CommandGuard,
    ControlStep,
    PlanSource,
    is_complex,
    measured_error,
    overflow_error,
)

__all__ = ["LMPC", "ControlStep", "ControllerBase", "LinearRun", "PlanSource",
           "untightened_follower"]

_EMERGENCY = PlanSource.EMERGENCY
_STATUSES, _SOURCES = tuple(QPStatus), tuple(PlanSource)  # by value, for the C step's codes
# the C step's blocks of step vectors (rows of [w_l, w_r], then u, and u_bar): 256 steps each
_STEP_BLOCK = functools.partial(np.empty, (768, 2))


def check_controller_arguments(problem: object, basis: object, max_iterations: object) -> None:
    if not isinstance(problem, TrackingProblem):
        raise ParameterError(
            f"problem must be a TrackingProblem, got {show(problem)}; build one with "
            "rlmpc.paper_problem() or rlmpc.studies.build.problem(scenario)")
    if basis is not None and not isinstance(basis, LaguerreBasis):
        raise ParameterError(f"basis must be a LaguerreBasis or None, got {show(basis)}")
    if basis is not None and basis.inputs != 2:
        raise ParameterError(
            f"the basis has {basis.inputs} Laguerre networks (orders {list(basis.orders)}) but "
            "the robot has 2 inputs; give one order per wheel, e.g. orders=(2, 2)")
    if (isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer))
            or max_iterations < 1):
        raise ParameterError(
            f"max_iterations must be an integer >= 1, got {show(max_iterations)}")


def output_maps(input_map: FloatArray, first: FloatArray,
                 inputs: int) -> tuple[FloatArray, FloatArray]:
    """(map of [u(0); rest], the same map of [eta; rest]) with u(0) = L_0 eta, in Fortran
    order, the fast layout of :mod:`rlmpc.affine`."""
    on_plan = np.hstack([input_map[:, :inputs] @ first, input_map[:, inputs:]])
    return np.asfortranarray(input_map), np.asfortranarray(on_plan)


def tube_output_maps(gain: FloatArray, a: FloatArray, b: FloatArray,
                      first: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The maps of [u_bar; e; e_bar] (and of [eta; e; e_bar]) to [w - w_ff; u; u_bar; e_bar+]
    (Eqs. 14-15) for the model (A, B) of one sample: :func:`output_maps` of
    [[I, K, -K], [I, K, -K], [I, 0, 0], [B, 0, A]]."""
    m, n = gain.shape
    eye, zero = np.eye(m), np.zeros
    return output_maps(np.block([[eye, gain, -gain], [eye, gain, -gain],
                                  [eye, zero((m, 2 * n))], [b, zero((n, n)), a]]), first, m)


class ControllerBase:
    """What LMPC and robust LMPC share around their steps: the problem, the basis, the samples
    of a trajectory, the centre LQR, the plan follower, the command guard, the output bases
    and the sample counter.

    A subclass's ``__init__`` builds in four steps: this class's ``__init__`` (the checked
    arguments, the samples and the LQR), its own follower(s), then :meth:`_set_up_commands`
    (the guard and the output bases) and :meth:`_use_native`. ``reset`` and the per-sample
    selection are this class's; a subclass adds what it holds beyond the follower through
    :meth:`_restart` and :meth:`_select_model`.
    """

    robust: bool
    basis: LaguerreBasis
    problem: TrackingProblem
    lqr: LinearQuadraticRegulator
    qp: WindowQP  # the planner's QP: a CondensedQP, or a TimeVaryingQP along a trajectory
    _planner: PlanFollower
    _guard: CommandGuard
    _samples: TrajectorySamples | None
    _feedforward: FloatArray
    _output_bases: FloatArray
    _output_base: FloatArray
    _ready: bool
    _k: int
    _native: object | None = None  # rlmpc._native.step.Controller, when the step runs in C
    _outputs: int

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None,
                 max_iterations: int) -> None:
        """The checked arguments, the basis (default :class:`LaguerreBasis`), the samples of a
        trajectory (None on a constant model) and the centre LQR: of (A, B, Q, R) on a
        constant model, of the speed envelope's centre along a trajectory."""
        check_controller_arguments(problem, basis, max_iterations)
        self.problem = problem
        self.basis = LaguerreBasis() if basis is None else basis
        self._samples = (TrajectorySamples(problem, self.basis) if problem.model.time_varying
                         else None)
        if self._samples is None:
            a, b = problem.model.matrices
            self.lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
        else:
            self.lqr = self._samples.lqr
        self._steps_free = problem.wheel_step_limit is None
        self._inputs = 2  # m, the wheels
        self._ready = False
        self._k = 0

    def _set_up_commands(self, planner: PlanFollower, outputs: int) -> None:
        """The follower the controller plans with, the command guard from the first sample's
        feedforward and the bases of the ``outputs`` outputs: ``[w_ff(k); 0]`` per sample
        (one row on a constant model), the part of ``[w; ...]`` that is no map's."""
        samples = self._samples
        self._planner = planner
        self.qp = planner.qp
        self._feedforward = (self.problem.model.feedforward if samples is None
                             else samples.feedforward[0])
        self._guard = CommandGuard(self.problem, self._feedforward)
        self._outputs = outputs
        feedforwards = (self._feedforward[np.newaxis] if samples is None
                        else samples.feedforward[:samples.windows])
        self._output_bases = np.hstack(
            [feedforwards, np.zeros((feedforwards.shape[0], outputs - self._inputs))])
        self._output_base = self._output_bases[0]

    @property
    def decision_variables(self) -> int:
        return self.basis.size

    @property
    def planner(self) -> PlanFollower:
        """The plan follower of the controller's QP (the tube's for robust LMPC): the QP, its
        fallback chain and the plan applied last."""
        return self._planner

    @property
    def trajectory_samples(self) -> TrajectorySamples | None:
        """Along a sampled trajectory, its per-sample data (A(k), B(k), w_ff(k), the boxes);
        None on a constant model."""
        return self._samples

    @property
    def native(self) -> bool:
        """Whether the step runs in C (module docstring)."""
        return self._native is not None

    @property
    def plan(self) -> FloatArray | None:
        """The Laguerre plan eta applied last step, or None (before the first step, or when
        the emergency law was applied)."""
        if self._native is not None:
            plan = self._native.plan()  # type: ignore[attr-defined]
            return None if plan is None else np.array(plan)
        return self._planner.current_plan

    @property
    def previous_wheel_speeds(self) -> FloatArray:
        """The command applied last (after reset: the one given to it, or w_ff)."""
        if self._native is not None:
            return np.array(self._native.previous())  # type: ignore[attr-defined]
        return self._guard.previous.copy()

    def _use_native(self, native: bool | None) -> None:
        """Build the C step over this controller's arrays (module docstring)."""
        if native not in (None, True, False):
            raise ParameterError(f"native must be None, True or False, got {show(native)}")
        if native is False or (native is None and not NATIVE_STEP):
            return
        if not NATIVE_STEP:
            raise ParameterError(
                "native=True, but the C step (rlmpc._native.step) was not built: reinstall "
                "rlmpc with a C compiler and network access to DAQP's sources, or pass "
                "native=None to use it where available")
        try:
            self._native = NativeController(self.design)
        except ValueError as e:
            if native:
                raise ParameterError(f"the C step cannot run this controller: {e}") from e
            return
        # the C step builds each ControlStep itself: w, u (and u_bar) as rows of blocks
        self._native.record_steps(  # type: ignore[attr-defined]
            ControlStep, _STATUSES, _SOURCES, 3 if self.robust else 2, _STEP_BLOCK, np.ndarray)

    @functools.cached_property
    def design(self) -> ControllerDesign:
        """The designed controller as one value (:class:`~rlmpc.control.design.ControllerDesign`),
        built once from what this controller holds; the C step and ``rlmpc export`` read it."""
        return self._design()

    def _design(self) -> ControllerDesign:
        raise NotImplementedError

    def _common_design(self) -> dict[str, Any]:
        """The fields every controller's design shares: flags, windows, the guard's limits."""
        problem, samples = self.problem, self._samples
        low, high = problem.wheel_speed_bounds
        step = problem.wheel_step_limit
        if step is not None and not np.all(np.asarray(step) == np.asarray(step).flat[0]):
            raise ParameterError("the C step takes one wheel step limit for both wheels, got "
                                 f"{show(step)}")
        windows = 1 if samples is None else samples.windows
        if samples is None:  # one sample: the constant reference
            model = problem.model
            reference = np.concatenate([[model.reference.speed, model.reference.turn_rate],
                                        self._feedforward])[np.newaxis]
        else:
            reference = samples.reference
        return {"time_varying": int(samples is not None), "streaming": 0, "windows": windows,
                "samples": reference.shape[0],
                "steps_limited": int(problem.wheel_step_limit is not None),
                "outputs": self._outputs, "planner": self._planner.design(),
                "reference": reference, "model": None if samples is None else samples.model,
                "wheel_lower": float(low), "wheel_upper": float(high),
                "wheel_step": 0.0 if step is None else float(np.asarray(step).flat[0]),
                "guard_tolerance": GUARD_TOLERANCE, **self._funnel_fields()}

    def _funnel_fields(self) -> dict[str, Any]:
        """The design's funnel block: none (a controller that plans with its QP)."""
        return {"funnel": 0, "funnel_handoff": 0, "funnel_gain": None, "funnel_nominal": None,
                "funnel_inputs": None}

    def _checked_reset(self, error: ArrayLike, wheel_speeds: ArrayLike | None,
                       start: int) -> tuple[FloatArray, int, FloatArray, FloatArray]:
        """(e0, the start sample, its feedforward, the command the run starts from): every
        argument of ``reset`` checked, and the C step reset, before any Python state changes,
        so a refused reset leaves the controller as it was (the C step's reset checks its
        arguments before it changes anything too)."""
        e0 = measured_error(error)  # a contiguous copy of a strided or non-float64 array
        k = start_sample(self._samples, start)
        feedforward = self._feedforward if self._samples is None else self._samples.feedforward[k]
        previous = self._guard.starting_command(wheel_speeds, feedforward)
        if self._native is not None:
            code = self._native.reset(  # type: ignore[attr-defined]
                e0, previous, k)
            if code != 0:
                raise ControllerStateError(f"the C step refused its reset (code {code})")
        return e0, k, feedforward, previous

    def _step_native(self, e: FloatArray) -> ControlStep:
        """:meth:`step_measured` in one C call: the same commands, statuses and counts. The
        call returns the finished ControlStep (``_native/step_record.h``), or the int code
        of a step that failed (``rlmpc_step``'s, raised here as before)."""
        step = self._native.step_record(e)  # type: ignore[attr-defined]
        if type(step) is not ControlStep:  # e is checked: not NotImplemented, a code
            self._refused(step, e)
        self._k += 1
        return step  # type: ignore[no-any-return]

    def _refused(self, code: int, e: FloatArray) -> NoReturn:
        """Raise the error of a C step that returned ``code`` for e (nothing applied)."""
        if code == NATIVE_SAMPLE and self._samples is not None:
            self._samples.check_sample(self._k)
        if code == NATIVE_MEASUREMENT:
            measured_error(e)  # raises the MeasurementError that names e
        raise overflow_error(e)

    def reset(self, error: ArrayLike, wheel_speeds: ArrayLike | None = None,
              start: int = 0) -> None:
        """Start a run from the measured error e(0): forget the previous plan (robust LMPC:
        and start the nominal at e_bar = e(0), so e - e_bar = 0 lies in Z). ``wheel_speeds``
        is the command the robot runs at now, for the acceleration limit; by default the
        feedforward (a robot already moving along the reference). ``start`` is the sample of
        a trajectory the run starts at (0: its beginning)."""
        e0, k, feedforward, previous = self._checked_reset(error, wheel_speeds, start)
        self._k = k  # from here on nothing can fail
        if self._samples is not None:
            self._select(k)
        self._guard.reset(previous, feedforward)
        self._planner.reset()
        self._restart(e0)
        self._ready = True

    def _restart(self, e0: FloatArray) -> None:
        """What a subclass holds beyond the planner, restarted at e(0) (nothing for LMPC)."""

    def _select(self, k: int) -> None:
        """Plan for sample k of the trajectory: its QP window, its feedforward in the guard and
        the output base, and what the subclass takes from the sample (:meth:`_select_model`)."""
        samples = self._samples
        assert samples is not None  # only called on a time-varying problem
        samples.check_sample(k)
        self._planner.select(k)
        self._feedforward = self._guard.feedforward = samples.feedforward[k]
        self._output_base = self._output_bases[k]
        self._select_model(k)

    def _select_model(self, k: int) -> None:
        """What else follows sample k (nothing for LMPC: its output maps hold at every
        sample)."""

    @property
    def sample(self) -> int:
        """The sample of the reference the next step is for."""
        return self._k

    def step(self, error: ArrayLike) -> ControlStep:
        """Wheel speeds for the measured error e (robust: advances the nominal state)."""
        if not self._ready:
            raise ControllerStateError("call reset(e0) before the first step of a run")
        native = self._native
        if native is not None:  # the C step reads a float64 (3,) ndarray and checks it is finite
            step = native.step_record(error)  # type: ignore[attr-defined]
            if type(step) is ControlStep:
                self._k += 1
                return step  # type: ignore[no-any-return]
            if step is not NotImplemented:
                self._refused(step, error)  # type: ignore[arg-type]
        return self.step_measured(measured_error(error))

    def step_estimating(self, recursion: object, error: ArrayLike, reference: list[float],
                        design: tuple[float, float], band: float,
                        armed: bool) -> ControlStep | tuple[float, float] | None:
        """A slip estimator's observation and this controller's step in one C call
        (``_native/estimating_step.h``; :class:`~rlmpc.control.adaptive.SlipAdaptiveController`):
        the pose of e against the ``reference`` pose is observed by the estimator's C
        ``recursion`` (:attr:`~rlmpc.model.estimation.SlipEstimator.recursion`) under the
        command applied last; then, unless ``armed`` and the estimate lies more than
        ``band`` from ``design`` for a wheel (returned as (i_l, i_r), no step
        taken: the caller re-designs), the step's ControlStep. None, nothing observed or
        stepped, where the step is not native or e is not a finite float64 (3,) ndarray."""
        native = self._native
        if native is None or not self._ready:
            return None
        step = native.step_estimating(  # type: ignore[attr-defined]
            recursion, error, reference, design, band, armed)
        if type(step) is ControlStep:
            self._k += 1
            return step  # type: ignore[no-any-return]
        if type(step) is tuple:
            return step  # type: ignore[no-any-return]
        if step is NotImplemented:
            return None
        self._refused(step, error)  # type: ignore[arg-type]

    def step_measured(self, e: FloatArray) -> ControlStep:
        raise NotImplementedError

    def run_linear(self, maps: FloatArray, offsets: FloatArray, e: FloatArray,
                   steps: int) -> LinearRun | None:
        """``steps`` steps from e on a linear plant e(k+1) = offsets[k] + maps[k].T [e; w]
        (:meth:`~rlmpc.model.plant.LinearPlant.affine_steps`), the whole closed loop in C,
        each step timed around the step alone; None where the step does not run in C.
        The same commands and records as stepping :meth:`step` on that plant."""
        native = self._native
        if native is None:
            return None
        maps, offsets, e = _checked_run(maps, offsets, e, steps)
        if not self._ready:
            raise ControllerStateError("call reset(e0) before the first step of a run")
        run = LinearRun(np.empty((steps + 1, 3)), np.empty((steps + 1, 3)),
                        np.empty((steps, self._outputs)), np.empty((steps, 5), dtype=np.int32),
                        np.empty(steps), np.empty(steps))
        run.errors[0] = e
        run.nominal[0] = self.nominal if self.robust else e  # type: ignore[attr-defined]
        done, code = native.run_linear(  # type: ignore[attr-defined]
            maps, offsets, steps, run.errors, run.nominal, run.outputs, run.codes,
            run.solve_time, run.step_time)
        self._k += done
        if code:
            failed = run.errors[done]
            if code == NATIVE_SAMPLE and self._samples is not None:
                self._samples.check_sample(self._k)
            if code == NATIVE_MEASUREMENT:
                measured_error(failed)
            raise overflow_error(failed)
        return run

    def run_slip(self, *arguments: object) -> bool:
        """Runs on the exact slipping robot with adversarial slip, the whole loop in C:
        ``arguments`` are those of ``rlmpc._native.step.Controller.run_slip``
        (:mod:`rlmpc.studies.slip_runs` builds and checks them), after :meth:`reset`.
        False (nothing run) where the step does not run in C; raises as :meth:`step` for a
        step that failed, the records holding the samples before it."""
        native = self._native
        if native is None:
            return False
        if not self._ready:
            raise ControllerStateError("call reset(e0) before the first step of a run")
        counts, errors = arguments[21], arguments[18]
        before = int(counts[0])  # type: ignore[index]
        code = native.run_slip(*arguments)  # type: ignore[attr-defined]
        done = int(counts[0]) - before  # type: ignore[index]
        self._k += done
        if code:
            failed = errors[done]  # type: ignore[index]
            if code == NATIVE_SAMPLE and self._samples is not None:
                self._samples.check_sample(self._k)
            if code == NATIVE_MEASUREMENT:
                measured_error(failed)
            raise overflow_error(failed)
        return True


def _checked_run(maps: object, offsets: object, e: object,
                 steps: object) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:meth:`ControllerBase.run_linear`'s arguments as C-contiguous float64 arrays, checked
    before anything is allocated: steps an integer in [1, MAX_STEPS], maps (5, 3), (1, 5, 3)
    or (steps, 5, 3), offsets (steps, 3), e (3,), all finite and real; else a typed error."""
    if (isinstance(steps, bool) or not isinstance(steps, (int, np.integer))
            or not 1 <= steps <= MAX_STEPS):
        raise ParameterError(
            f"steps must be an integer from 1 to {MAX_STEPS:,} (rlmpc.limits.MAX_STEPS), got "
            f"{show(steps)}")
    steps = int(steps)
    checked = []
    for name, value, shapes in (("maps", maps, ((5, 3), (1, 5, 3), (steps, 5, 3))),
                                ("offsets", offsets, ((steps, 3),))):
        array = None
        if not is_complex(value):
            try:
                array = np.ascontiguousarray(value, dtype=np.float64)
            except (TypeError, ValueError, OverflowError):
                pass
        if array is None or array.shape not in shapes or not np.isfinite(array).all():
            got = "a complex or non-numeric value" if array is None else f"shape {array.shape}"
            raise ShapeError(
                f"{name} must be finite real numbers of shape "
                f"{' or '.join(str(s) for s in shapes)} for {steps} steps "
                f"(LinearPlant.affine_steps), got {got}: {show(value)}")
        checked.append(array)
    return checked[0], checked[1], measured_error(e)


class LinearRun(NamedTuple):
    """A closed loop on a linear plant run in C (:meth:`ControllerBase.run_linear`): per sample
    the errors and the nominal errors (N + 1 rows), per step the outputs [w; u; ...],
    [status, source, iterations, saturated, recovered], DAQP's time and the step's time."""

    errors: FloatArray
    nominal: FloatArray
    outputs: FloatArray
    codes: np.ndarray
    solve_time: FloatArray
    step_time: FloatArray


class LMPC(ControllerBase):
    """Laguerre MPC of Eq. (12) on the measured error, no tube.

    With ``LaguerreBasis.pulse(2, Np)`` this is standard MPC (2 Np decision variables).
    With a wheel acceleration limit the QP also bounds ``u_j - u_{j-1}`` at every horizon
    step, the first measured from the command applied last.
    """

    robust = False

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 max_iterations: int = 1000, native: bool | None = None) -> None:
        super().__init__(problem, basis, max_iterations)
        m = self._inputs
        self._set_up_commands(untightened_follower(problem, self.basis, self.lqr, self._samples,
                                                   max_iterations), outputs=2 * m)
        # [w; u] = [w_ff; 0] + [I; I] u(0)
        self._input_map, self._plan_map = output_maps(np.vstack([np.eye(m), np.eye(m)]),
                                                       self._planner.first, m)
        self._use_native(native)

    def _design(self) -> ControllerDesign:
        # the output maps of LMPC do not depend on the sample
        return ControllerDesign(
            robust=0, **self._common_design(), outside=None, input_map_t=self._input_map.T,
            plan_map_t=self._plan_map.T, ref_map=None,
            inner_count=0, gauge_count=0, inner=None, gauge=None, centre=None, gauge_limit=1.0,
            ellipsoid=None, ellipsoid_limit=0.0)

    def step_measured(self, e: FloatArray) -> ControlStep:
        """:meth:`step` for an e already checked (a finite contiguous float64 (3,) array)."""
        if self._native is not None:
            return self._step_native(e)
        if self._samples is not None:
            self._select(self._k)
        guard = self._guard
        if self._steps_free:
            v, source, solution = self._planner.plan(e)
        else:
            v, source, solution = self._planner.plan(e, guard.previous - self._feedforward)
        out = np.empty(self._output_base.size)
        affine_into(out, self._input_map if source is _EMERGENCY else self._plan_map,
                    self._output_base, v)
        m = self._inputs
        saturated = guard.apply(out, e)
        self._k += 1
        return ControlStep(out[:m], out[m:], out[m:], solution.status, source,
                           solution.iterations, solution.solve_time, saturated)


def untightened_follower(problem: TrackingProblem, basis: LaguerreBasis,
                         lqr: LinearQuadraticRegulator, samples: TrajectorySamples | None,
                         max_iterations: int, condensation: Condensation | None = None
                         ) -> PlanFollower:
    """LMPC's plan follower: the QP of Eq. (12) from e on the untightened E and U (and the
    wheel steps, with an acceleration limit), on a constant model from ``condensation``
    (default: condensed here), along a trajectory one window per sample. Robust LMPC plans
    with it where the measurement has left its tube (module docstring)."""
    steps = basis.horizon
    error_bounds = (-problem.error_limit, problem.error_limit)
    if samples is not None:
        return samples.follower(problem, basis, error_bounds, input_box_rule(),
                                untightened_steps(problem, steps), max_iterations)
    if condensation is None:
        a, b = problem.model.matrices
        condensation = condense(a, b, problem.q, problem.r, lqr.p, basis)
    lower, upper = problem.feedback_bounds
    return plan_follower(problem, basis, lqr, error_bounds,
                         (np.tile(lower, (steps, 1)), np.tile(upper, (steps, 1))),
                         untightened_steps(problem, steps), max_iterations, condensation)


def start_sample(samples: TrajectorySamples | None, start: int) -> int:
    if (isinstance(start, bool) or not isinstance(start, (int, np.integer)) or start < 0
            or (samples is not None and start >= samples.windows)):
        bound = "" if samples is None else f" below the reference's {samples.windows} samples"
        raise ParameterError(f"start must be an integer >= 0{bound}, got {show(start)}")
    return int(start)
