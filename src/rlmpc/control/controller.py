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

import enum
import math
from typing import Literal, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike

from .. import limits
from .._checks import FloatArray, show
from ..affine import affine_into, limit_command
from ..errors import (
    ControllerStateError,
    MeasurementError,
    ParameterError,
    SetComputationError,
    ShapeError,
)
from ..model.problem import TrackingProblem
from ..sets.mrpi import minimal_rpi_approximation
from ..sets.robust_terminal import VERTEX_ROUNDING
from ..sets.terminal import InvariantFeasibleSet, invariant_feasible_set
from ..sets.tube import (
    TubeMembership,
    TubeTightening,
    certify_invariance,
    check_invariance,
    step_tightening,
    tighten_box,
)
from .envelope import (
    EnvelopeTube,
    SpeedEnvelope,
    centre_regulator,
    check_tube_feedforward,
    design_envelope_tube,
)
from .laguerre import LaguerreBasis
from .lqr import LinearQuadraticRegulator
from .native import NATIVE_STEP, NativeController, controller_spec
from .nonlinear_tube import NonlinearEnvelopeTube, NonlinearTube
from .qp import (
    Condensation,
    CondensedQP,
    QPSolution,
    QPStatus,
    TimeVaryingQP,
    WindowSource,
    condense,
)

__all__ = ["LMPC", "ControlStep", "PlanSource", "RobustLMPC", "design_tube"]


class PlanSource(enum.IntEnum):
    """Where the applied (nominal) input came from."""

    OPTIMAL = 0
    SHIFTED = 1
    EMERGENCY = 2
    RELAXED = 3  # the QP without state constraints (tried before the emergency law)


_OPTIMAL, _FROM_PLAN, _EMERGENCY = QPStatus.OPTIMAL, PlanSource.OPTIMAL, PlanSource.EMERGENCY
_STATUSES, _SOURCES = tuple(QPStatus), tuple(PlanSource)  # by value, for the C step's codes
_NATIVE_SAMPLE = -2  # RLMPC_ERROR_SAMPLE: the reference has ended
_NATIVE_MEASUREMENT = -5  # RLMPC_ERROR_MEASUREMENT: e is not finite
_FLOAT64 = np.dtype(np.float64)
GUARD_TOLERANCE = 1e-9  # rad/s a command may be moved by the guard without counting as saturated


class ControlStep(NamedTuple):
    """One controller step.

    Attributes:
        wheel_speeds: total command w_ff + u, rad/s.
        feedback: u, rad/s.
        nominal_feedback: u_bar (equals u for LMPC).
        status: the QP outcome.
        source: optimal plan, shifted plan or emergency law.
        iterations: QP iterations.
        solve_time: time inside DAQP, s.
        saturated: the command guard had to clip the command into the wheel limits (module
            docstring); wheel_speeds and feedback are the clipped values.
        recovered: the robust controller re-anchored its nominal state this step, because
            e - e_bar had left Z.
    """

    wheel_speeds: FloatArray
    feedback: FloatArray
    nominal_feedback: FloatArray
    status: QPStatus
    source: PlanSource
    iterations: int
    solve_time: float
    saturated: bool = False
    recovered: bool = False


def _new_step(fields: tuple) -> ControlStep:  # type: ignore[type-arg]
    """A ControlStep from its nine fields, without NamedTuple's argument parsing."""
    return tuple.__new__(ControlStep, fields)


def _measured(error: ArrayLike) -> FloatArray:
    if (type(error) is np.ndarray and error.dtype is _FLOAT64 and error.shape == (3,)
            and error.strides == (8,)):
        x, y, theta = error.tolist()
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(theta):
            return error
    try:
        e = np.asarray(error, dtype=np.float64)
    except OverflowError:
        raise MeasurementError(
            f"measured error {show(error)} does not fit in a float; check the pose "
            "estimate before calling the controller") from None
    except (TypeError, ValueError):
        e = None
    if e is None or e.shape != (3,):
        got = show(error) if e is None else f"shape {e.shape}: {show(error)}"
        raise ShapeError(
            f"measured error must be 3 numbers [e_x m, e_y m, e_theta rad], got {got}"
        )
    if not np.isfinite(e).all():
        raise MeasurementError(
            f"measured error {e.tolist()} is not finite; check the pose estimate before "
            "calling the controller"
        )
    return np.ascontiguousarray(e)


def _overflow(e: FloatArray) -> MeasurementError:
    return MeasurementError(
        f"measured error {e.tolist()} is so large that the controller's arithmetic overflows; "
        "check the pose estimate before calling the controller")


def _check_controller_arguments(problem: object, basis: object, max_iterations: object) -> None:
    if not isinstance(problem, TrackingProblem):
        raise ParameterError(
            f"problem must be a TrackingProblem, got {show(problem)}; build one with "
            "rlmpc.paper_problem() or Scenario.problem()")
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


class _CommandGuard:
    """The wheel-speed box and the step limit, and the command applied last (module
    docstring); ``previous`` is what the rate limit and the input-step rows measure from."""

    def __init__(self, problem: TrackingProblem, feedforward: FloatArray) -> None:
        low, high = problem.wheel_speed_bounds
        self.lower, self.upper = np.full(2, low), np.full(2, high)
        step = problem.wheel_step_limit
        self.step = np.full(2, np.inf) if step is None else step
        self.feedforward = feedforward  # of the current sample
        self.previous = self.feedforward.copy()

    def apply(self, out: FloatArray, e: FloatArray) -> bool:
        """Guard the step's results ``out = [w; u; ...]`` in place (module docstring):
        clip w, make u = w - w_ff if it moved, and remember w; True if it was clipped.
        Raises MeasurementError (nothing changed) if ``out`` is not finite."""
        moved = limit_command(out, self.lower, self.upper, self.previous, self.step,
                              GUARD_TOLERANCE)
        if moved < 0:
            raise _overflow(e)
        if moved:
            m = self.lower.size
            out[m:2 * m] = out[:m] - self.feedforward  # u is what the clipped command applies
        return moved > 0

    def reset(self, wheel_speeds: ArrayLike | None, feedforward: FloatArray) -> None:
        """Start from ``wheel_speeds`` (default: ``feedforward``, the current sample's)."""
        self.feedforward = feedforward
        if wheel_speeds is None:
            self.previous = feedforward.copy()
            return
        try:
            w = np.asarray(wheel_speeds, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            w = np.full(1, np.nan)
        if w.shape != (2,) or not np.isfinite(w).all():
            raise ShapeError(
                f"previous wheel speeds must be 2 finite numbers [w_l, w_r] in rad/s, got "
                f"{show(wheel_speeds)}")
        self.previous = np.minimum(np.maximum(w, self.lower), self.upper)


def _output_maps(input_map: FloatArray, first: FloatArray,
                 inputs: int) -> tuple[FloatArray, FloatArray]:
    """(map of [u(0); rest], the same map of [eta; rest]) with u(0) = L_0 eta, in Fortran
    order, the fast layout of :mod:`rlmpc.affine`."""
    on_plan = np.hstack([input_map[:, :inputs] @ first, input_map[:, inputs:]])
    return np.asfortranarray(input_map), np.asfortranarray(on_plan)


def _tube_output_maps(gain: FloatArray, a: FloatArray, b: FloatArray,
                      first: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The maps of [u_bar; e; e_bar] (and of [eta; e; e_bar]) to [w - w_ff; u; u_bar; e_bar+]
    (Eqs. 14-15) for the model (A, B) of one sample: :func:`_output_maps` of
    [[I, K, -K], [I, K, -K], [I, 0, 0], [B, 0, A]]."""
    m, n = gain.shape
    eye, zero = np.eye(m), np.zeros
    return _output_maps(np.block([[eye, gain, -gain], [eye, gain, -gain],
                                  [eye, zero((m, 2 * n))], [b, zero((n, n)), a]]), first, m)


class PlanQP(Protocol):
    """What the fallback chain needs of a QP: its basis, a typed solve and a feasibility test.

    :class:`~rlmpc.control.qp.CondensedQP` is one; a QP solved by another solver can be another.
    """

    @property
    def basis(self) -> LaguerreBasis: ...

    def solve(self, e0: FloatArray, ref: FloatArray | None = None) -> QPSolution: ...

    def is_feasible(self, eta: FloatArray, e0: FloatArray,
                    ref: FloatArray | None = None) -> bool: ...


class _PlanFollower:
    """Shared machinery: a condensed QP, the previous plan and the fallback chain."""

    def __init__(self, qp: PlanQP, gain: FloatArray, lower: FloatArray,
                 upper: FloatArray, relaxed: PlanQP | None = None) -> None:
        """``lower``, ``upper``: the QP's first-step input box, shape (m,), or (W, m) with
        one row per window of time-varying QPs."""
        self.qp = qp
        self.relaxed = relaxed
        self.gain = gain
        self.first = qp.basis.first_input_map()
        self._shift = qp.basis.shift
        self._emergency_lower, self._emergency_upper = np.atleast_2d(lower, upper)
        self._plan: FloatArray | None = None  # the plan applied last step, if any
        self._windowed = False  # time-varying QPs, selected per sample
        self._sample = 0  # the sample planned for (0 on a constant model)

    def select(self, k: int) -> None:
        """Time-varying QPs: plan for sample k from now on (the relaxed QP and the
        emergency box follow only when the chain reaches them)."""
        self._windowed = True
        self._sample = k
        self.qp.select(k)  # type: ignore[attr-defined]

    def reset(self) -> None:
        self._plan = None

    @property
    def current_plan(self) -> FloatArray | None:
        """The plan eta applied last step (None after reset or the emergency law)."""
        return self._plan

    def adopt(self, plan: FloatArray | None) -> None:
        """Take a plan applied by another follower (or None) as the previous plan."""
        self._plan = plan

    def plan(self, e0: FloatArray,
             ref: FloatArray | None = None) -> tuple[FloatArray, PlanSource, QPSolution]:
        """(v, source, solution) from initial state e0 (and input-step reference ``ref``,
        for a QP with input-step rows).

        v is the applied plan eta (source OPTIMAL or SHIFTED, u(0) = L_0 eta) or, for the
        emergency law, the input u(0) itself; ``solution`` is this step's QP outcome.
        """
        solution = self.qp.solve(e0) if ref is None else self.qp.solve(e0, ref)
        if solution.status is _OPTIMAL:
            self._plan = solution.eta
            return solution.eta, _FROM_PLAN, solution
        if self._plan is not None:
            shifted = self._shift @ self._plan
            if (self.qp.is_feasible(shifted, e0) if ref is None
                    else self.qp.is_feasible(shifted, e0, ref)):
                self._plan = shifted
                return shifted, PlanSource.SHIFTED, solution
        if self.relaxed is not None:
            if self._windowed:
                self.relaxed.select(self._sample)  # type: ignore[attr-defined]
            relaxed = self.relaxed.solve(e0) if ref is None else self.relaxed.solve(e0, ref)
            if relaxed.status is _OPTIMAL:
                self._plan = relaxed.eta
                return relaxed.eta, PlanSource.RELAXED, solution
        lower, upper = self._emergency_lower[self._sample], self._emergency_upper[self._sample]
        with np.errstate(over="ignore", invalid="ignore"):
            gain = self.gain @ e0
        if not np.isfinite(gain).all():
            raise _overflow(e0)
        self._plan = None
        return np.minimum(np.maximum(gain, lower), upper), PlanSource.EMERGENCY, solution


def _plan_follower(problem: TrackingProblem, basis: LaguerreBasis,
                   lqr: LinearQuadraticRegulator, error_bounds: tuple[FloatArray, FloatArray],
                   input_bounds: tuple[FloatArray, FloatArray],
                   step_bounds: tuple[FloatArray, FloatArray] | None,
                   max_iterations: int, condensation: Condensation,
                   terminal: tuple[FloatArray, FloatArray, FloatArray] | None = None,
                   first_state: tuple[FloatArray, FloatArray, FloatArray] | None = None
                   ) -> _PlanFollower:
    """The condensed QP of Eq. (12) for these bounds, its relaxed twin (no state rows) and
    the fallback chain over them; ``input_bounds`` are (Np, m) boxes; ``terminal`` adds
    terminal rows on e_Np, ``first_state`` rows on e_1, to the first QP only."""
    a, b = problem.model.matrices
    qps = [CondensedQP(a, b, problem.q, problem.r, lqr.p, basis, bounds, input_bounds,
                       max_iterations=max_iterations, input_step_bounds=step_bounds,
                       condensation=condensation, terminal=rows, first_state=first)
           for bounds, rows, first in ((error_bounds, terminal, first_state),
                                       (None, None, None))]
    return _PlanFollower(qps[0], lqr.k, input_bounds[0][0], input_bounds[1][0], qps[1])


def _untightened_steps(problem: TrackingProblem,
                       horizon: int) -> tuple[FloatArray, FloatArray] | None:
    limit = problem.wheel_step_limit
    if limit is None:
        return None
    return np.tile(-limit, (horizon, 1)), np.tile(limit, (horizon, 1))


class _Samples:
    """A time-varying problem, sample by sample: A(k), B(k), w_ff(k) over the reference and
    its horizon extension, the centre LQR (terminal weight P, emergency gain) and the input
    boxes U(k); each QP window is condensed from these when it is planned for (module
    docstring), so nothing here grows faster than a few numbers per sample."""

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
                 ) -> _PlanFollower:
        """:func:`_plan_follower` over the windows: ``input_bounds`` are (S, m), per sample;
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
        return _PlanFollower(planned, self.lqr.k, emergency[0][:self.windows],
                             emergency[1][:self.windows], relaxed)

    def check_sample(self, k: int) -> None:
        if k >= self.windows:
            raise ControllerStateError(
                f"the reference ends after {self.windows} samples; a run on it ends there "
                "(reset to start again)")


class _Controller:
    """What LMPC and robust LMPC share around their steps: the basis, the plan follower,
    the command guard and the sample counter (set up by the subclasses)."""

    basis: LaguerreBasis
    problem: TrackingProblem
    _planner: _PlanFollower
    _guard: _CommandGuard
    _samples: _Samples | None
    _ready: bool
    _k: int
    _native: object | None = None  # rlmpc._native.step.Controller, when the step runs in C
    _outputs: int

    @property
    def decision_variables(self) -> int:
        return self.basis.size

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
            self._native = NativeController(controller_spec(self, GUARD_TOLERANCE))
        except ValueError as e:
            if native:
                raise ParameterError(f"the C step cannot run this controller: {e}") from e

    def _reset_native(self, e0: FloatArray) -> None:
        if self._native is not None:
            code = self._native.reset(  # type: ignore[attr-defined]
                e0, self._guard.previous, self._k if self._samples is not None else 0)
            if code != 0:
                raise ControllerStateError(f"the C step refused its reset (code {code})")

    def _step_native(self, e: FloatArray) -> ControlStep:
        """:meth:`step_measured` in one C call: the same commands, statuses and counts."""
        out = np.empty(self._outputs)
        code, status, source, iterations, solve_time, saturated, recovered = (
            self._native.step(e, out))  # type: ignore[attr-defined]
        if code:
            if code == _NATIVE_SAMPLE and self._samples is not None:
                self._samples.check_sample(self._k)
            if code == _NATIVE_MEASUREMENT:
                _measured(e)  # raises the MeasurementError that names e
            raise _overflow(e)
        self._k += 1
        feedback = out[2:4]
        return _new_step((out[:2], feedback, out[4:6] if self.robust else feedback,
                          _STATUSES[status], _SOURCES[source], iterations, solve_time,
                          saturated == 1, recovered == 1))

    @property
    def sample(self) -> int:
        """The sample of the reference the next step is for."""
        return self._k

    def step(self, error: ArrayLike) -> ControlStep:
        """Wheel speeds for the measured error e (robust: advances the nominal state)."""
        if not self._ready:
            raise ControllerStateError("call reset(e0) before the first step of a run")
        if (self._native is not None and type(error) is np.ndarray
                and error.dtype is _FLOAT64 and error.shape == (3,) and error.strides == (8,)):
            return self._step_native(error)  # the C step checks that e is finite
        return self.step_measured(_measured(error))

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
        run = LinearRun(np.empty((steps + 1, 3)), np.empty((steps + 1, 3)),
                        np.empty((steps, self._outputs)), np.empty((steps, 5), dtype=np.int32),
                        np.empty(steps), np.empty(steps))
        run.errors[0] = e
        run.nominal[0] = self.nominal if self.robust else e  # type: ignore[attr-defined]
        done, code = native.run_linear(  # type: ignore[attr-defined]
            np.ascontiguousarray(maps, dtype=np.float64),
            np.ascontiguousarray(offsets, dtype=np.float64), steps, run.errors, run.nominal,
            run.outputs, run.codes, run.solve_time, run.step_time)
        self._k += done
        if code:
            failed = run.errors[done]
            if code == _NATIVE_SAMPLE and self._samples is not None:
                self._samples.check_sample(self._k)
            if code == _NATIVE_MEASUREMENT:
                _measured(failed)
            raise _overflow(failed)
        return run


class LinearRun(NamedTuple):
    """A closed loop on a linear plant run in C (:meth:`_Controller.run_linear`): per sample
    the errors and the nominal errors (N + 1 rows), per step the outputs [w; u; ...],
    [status, source, iterations, saturated, recovered], DAQP's time and the step's time."""

    errors: FloatArray
    nominal: FloatArray
    outputs: FloatArray
    codes: np.ndarray
    solve_time: FloatArray
    step_time: FloatArray


class LMPC(_Controller):
    """Laguerre MPC of Eq. (12) on the measured error, no tube.

    With ``LaguerreBasis.pulse(2, Np)`` this is standard MPC (2 Np decision variables).
    With a wheel acceleration limit the QP also bounds ``u_j - u_{j-1}`` at every horizon
    step, the first measured from the command applied last.
    """

    robust = False

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 max_iterations: int = 1000, native: bool | None = None) -> None:
        _check_controller_arguments(problem, basis, max_iterations)
        self.problem = problem
        self.basis = LaguerreBasis() if basis is None else basis
        steps = self.basis.horizon
        error_bounds = (-problem.error_limit, problem.error_limit)
        m = 2
        self._samples = None if not problem.model.time_varying else _Samples(
            problem, self.basis)
        samples = self._samples
        if samples is None:
            a, b = problem.model.matrices
            self.lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
            lower, upper = problem.feedback_bounds
            self._planner = _plan_follower(
                problem, self.basis, self.lqr, error_bounds,
                (np.tile(lower, (steps, 1)), np.tile(upper, (steps, 1))),
                _untightened_steps(problem, steps), max_iterations,
                condense(a, b, problem.q, problem.r, self.lqr.p, self.basis))
            self._feedforward = problem.model.feedforward
        else:
            self.lqr = samples.lqr
            self._planner = samples.follower(
                problem, self.basis, error_bounds, (samples.input_lower, samples.input_upper),
                _untightened_steps(problem, steps), max_iterations)
            self._feedforward = samples.feedforward[0]
            self._output_bases = np.hstack([samples.feedforward[:samples.windows],
                                            np.zeros((samples.windows, m))])
        self.qp = self._planner.qp
        self._guard = _CommandGuard(problem, self._feedforward)
        self._steps_free = problem.wheel_step_limit is None
        # [w; u] = [w_ff; 0] + [I; I] u(0)
        self._input_map, self._plan_map = _output_maps(np.vstack([np.eye(m), np.eye(m)]),
                                                       self._planner.first, m)
        self._output_base = np.concatenate([self._feedforward, np.zeros(m)])
        self._inputs = m
        self._ready = False
        self._k = 0
        self._outputs = 2 * m
        self._use_native(native)

    def reset(self, error: ArrayLike, wheel_speeds: ArrayLike | None = None,
              start: int = 0) -> None:
        """Forget the previous plan (call at the start of a run). ``wheel_speeds`` is the
        command the robot runs at now, for the acceleration limit; by default the
        feedforward (a robot already moving along the reference). ``start`` is the sample
        of a trajectory the run starts at (0: its beginning)."""
        _measured(error)
        self._k = _start_sample(self._samples, start)
        if self._samples is not None:
            self._select(self._k)
        self._guard.reset(wheel_speeds, self._feedforward)
        self._planner.reset()
        self._reset_native(np.asarray(error, dtype=np.float64))
        self._ready = True

    def _select(self, k: int) -> None:
        samples = self._samples
        assert samples is not None  # only called on a time-varying problem
        samples.check_sample(k)
        self._planner.select(k)
        self._feedforward = self._guard.feedforward = samples.feedforward[k]
        self._output_base = self._output_bases[k]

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


def _start_sample(samples: _Samples | None, start: int) -> int:
    if (isinstance(start, bool) or not isinstance(start, (int, np.integer)) or start < 0
            or (samples is not None and start >= samples.windows)):
        bound = "" if samples is None else f" below the reference's {samples.windows} samples"
        raise ParameterError(f"start must be an integer >= 0{bound}, got {show(start)}")
    return int(start)


Verification = Literal["certificate", "facets"]


def design_tube(problem: TrackingProblem, lqr: LinearQuadraticRegulator, horizon: int,
                epsilon: float = 1e-5, flat_inflation: float = 1e-3,
                verification: Verification = "certificate") -> TubeTightening:
    """K, Z, the invariance check and E - Z, U - K Z (and the input-step box, with a wheel
    acceleration limit) for ``problem``.

    ``verification`` picks how ``A_K Z + D subseteq Z`` is checked (see
    :class:`~rlmpc.sets.tube.InvarianceCheck`): "certificate" (default) checks Rakovic et al.'s
    sufficient condition on the facets of D' (a fraction of a millisecond); "facets" checks
    the containment itself on every facet of Z (thousands; tens of milliseconds).

    Raises SetComputationError if Z fails its invariance check and EmptyTightenedSetError
    if a tightened set is empty.
    """
    if verification not in ("certificate", "facets"):
        raise ParameterError(
            f"verification must be 'certificate' or 'facets', got {verification!r}"
        )
    a_k = lqr.closed_loop
    rpi = minimal_rpi_approximation(a_k, problem.disturbance, epsilon, flat_inflation)
    if verification == "facets":
        check = check_invariance(a_k, rpi.set, problem.disturbance)
    else:
        check = certify_invariance(a_k, rpi, problem.disturbance)
    if not check.invariant:
        raise SetComputationError(
            f"Z fails its invariance check by {check.max_violation:.3g} (> {check.tolerance:g}); "
            "lower epsilon or report this model"
        )
    disturbance_bound = problem.disturbance.halfwidths()
    error_lower, error_upper = tighten_box(
        -problem.error_limit, problem.error_limit, rpi.set, "E - Z",
        f"the tube for D with half-widths {disturbance_bound.tolist()}",
    )
    lower, upper = problem.feedback_bounds
    feedback_lower, feedback_upper = tighten_box(
        np.tile(lower, (horizon, 1)), np.tile(upper, (horizon, 1)), rpi.set.linear_map(lqr.k),
        "U - K Z", f"K Z for D with half-widths {disturbance_bound.tolist()}",
    )
    if np.any(feedback_lower > 0.0) or np.any(feedback_upper < 0.0):
        raise SetComputationError(
            f"U - K Z = [{feedback_lower[0].tolist()}, {feedback_upper[0].tolist()}] excludes "
            "u = 0, so the nominal robot cannot follow the reference; shrink D or widen the "
            "wheel-speed bounds"
        )
    step_lower = step_upper = None
    step_limit = problem.wheel_step_limit
    if step_limit is not None:
        step_lower, step_upper = step_tightening(step_limit, lqr.k, a_k, rpi.set,
                                                 problem.disturbance, horizon)
    return TubeTightening(lqr.k, a_k, rpi, check, error_lower, error_upper,
                          feedback_lower, feedback_upper, step_lower, step_upper)


def _given_tube(tube: object, samples: _Samples, problem: TrackingProblem,
                horizon: int) -> EnvelopeTube:
    """A tube designed beforehand, checked to be for this envelope and gain, and its
    tightened input box checked against this reference's feedforward."""
    if not isinstance(tube, EnvelopeTube):
        raise ParameterError(f"tube must be an EnvelopeTube, got {show(tube)}")
    if tube.envelope != samples.envelope or not np.array_equal(tube.gain, samples.lqr.k):
        raise ParameterError(
            f"the tube is for the envelope {tube.envelope.describe()} and another gain; this "
            f"problem's envelope is {samples.envelope.describe()}: design its own (tube=None)")
    check_tube_feedforward(problem, tube, samples.windows + horizon)
    return tube


def _certified_trajectory_rows(
        certified: NonlinearEnvelopeTube, inputs: tuple[FloatArray, FloatArray], windows: int,
        tube: EnvelopeTube, lqr: LinearQuadraticRegulator,
        primal_tolerance: float = 1e-9,
) -> tuple[tuple[FloatArray, FloatArray], tuple[FloatArray, FloatArray],
           tuple[FloatArray, FloatArray, FloatArray]]:
    """(the QP's input boxes, the emergency law's boxes, the rows on e_bar_1) of the certified
    trajectory controller (module docstring of :mod:`rlmpc.control.nonlinear_tube`).

    The nominal input box of sample k is R_u intersected with U(k) - w_ff(k) - K Z; the
    emergency law u_bar = K e_bar keeps it unsaturated on O (checked: K O inside every
    sample's box), so it maps O into O. The QP's input box and O's rows are shrunk by twice
    the QP's feasibility slack, so every plan the QP's re-check accepts (DAQP's tolerance
    included) satisfies the unshrunk ones exactly. Raises a one-line ParameterError if the
    boxes do not intersect at some sample, SetComputationError if K O leaves one.
    """
    if not np.array_equal(tube.gain, lqr.k):
        raise ParameterError(
            "the certified tube's gain K is not the emergency law's (the envelope's centre "
            "LQR); design the tube with centre_regulator(problem, envelope)")
    region = certified.region
    lower = np.maximum(inputs[0], region.input_lower)
    upper = np.minimum(inputs[1], region.input_upper)
    empty = np.flatnonzero(np.any(lower >= upper, axis=1))
    if empty.size:
        k = int(empty[0])
        raise ParameterError(
            f"the region's input box R_u = [{region.input_lower.tolist()}, "
            f"{region.input_upper.tolist()}] rad/s and the tightened box U(k) - w_ff(k) - K Z = "
            f"[{np.round(inputs[0][k], 6).tolist()}, {np.round(inputs[1][k], 6).tolist()}] "
            f"rad/s do not intersect at sample {k}; use a smaller region or a slower reference")
    terminal = certified.terminal
    reach = terminal.vertices @ lqr.k.T  # K O's vertices: K O lies in their hull
    low_k, high_k = reach.min(axis=0), reach.max(axis=0)
    # O's rows imply K e in R_u exactly; the enumerated vertices carry rounding, so they
    # may cross R_u's side by a few ulps: 1e-12 of the box is rounding, more is a failure
    rounding = VERTEX_ROUNDING * float(np.max(np.abs(np.concatenate([lower, upper]))))
    outside = np.flatnonzero(np.any((low_k < lower[:windows] - rounding)
                                    | (high_k > upper[:windows] + rounding), axis=1))
    if outside.size:
        k = int(outside[0])
        raise SetComputationError(
            f"K O = [{np.round(low_k, 6).tolist()}, {np.round(high_k, 6).tolist()}] rad/s leaves "
            f"the certified input box [{np.round(lower[k], 6).tolist()}, "
            f"{np.round(upper[k], 6).tolist()}] at sample {k}, so the emergency law would "
            "saturate on O; use a smaller region input box or a slower reference")
    normals, offsets = terminal.normals, terminal.offsets
    box = region.error_lower, region.error_upper
    floor = np.minimum(normals * box[0], normals * box[1]).sum(axis=1)  # the row on R_e
    widest = max(float(np.max(upper - lower)), float(np.max(box[1] - box[0])),
                 float(np.max(offsets - floor)))
    shrink = 2.0 * 10.0 * primal_tolerance * (1.0 + widest)  # twice the QP's slack
    return ((lower + shrink, upper - shrink), (lower, upper),
            (normals, floor, offsets - shrink))


class RobustLMPC(_Controller):
    """Tube-based robust LMPC (Eqs. 13-18).

    The nominal error e_bar starts at the first measured error (``reset``) and is propagated
    as ``e_bar+ = A e_bar + B u_bar`` (Eq. 15); the nominal QP is Eq. (12) from e_bar with
    E - Z and U(k) - K Z, and the applied input is ``u = u_bar + K (e - e_bar)`` (Eq. 14).
    When e - e_bar has left Z the nominal state is re-anchored first (module docstring;
    ``recovery=False`` turns that off, for a study of the plain tube law).

    On a sampled trajectory the tube is :func:`~rlmpc.control.envelope.design_envelope_tube` for
    ``problem.envelope`` (default: the smallest one holding the reference), and A, B, w_ff
    and the boxes follow the sample.

    ``tube``, a tube designed beforehand: on a circle a
    :class:`~rlmpc.control.nonlinear_tube.NonlinearTube` for this problem, used instead of
    :func:`design_tube` (its Z, its region R as the nominal boxes and its terminal set as rows
    on e_bar_Np); on a trajectory the :class:`~rlmpc.control.envelope.EnvelopeTube` of
    ``problem.envelope`` (a node's tube, designed once for every path it receives), or a
    :class:`~rlmpc.control.nonlinear_tube.NonlinearEnvelopeTube` for it: then the nominal
    boxes are R_e and R_u intersected with each sample's tightened box, every window's QP
    carries O's rows on e_bar_1, there is no relaxed QP, and the emergency law is
    ``u_bar = K e_bar`` unsaturated on O (the theorem of
    :mod:`rlmpc.control.nonlinear_tube`: from e_bar(0) in O every step keeps e_bar in O).
    """

    robust = True

    def __init__(self, problem: TrackingProblem, basis: LaguerreBasis | None = None,
                 epsilon: float = 1e-5, flat_inflation: float = 1e-3,
                 max_iterations: int = 1000, verification: Verification = "certificate",
                 recovery: bool = True, native: bool | None = None,
                 tube: EnvelopeTube | NonlinearTube | NonlinearEnvelopeTube | None = None
                 ) -> None:
        _check_controller_arguments(problem, basis, max_iterations)
        self.problem = problem
        self.basis = LaguerreBasis() if basis is None else basis
        steps = self.basis.horizon
        n, m = 3, 2
        self._samples = None if not problem.model.time_varying else _Samples(
            problem, self.basis)
        samples = self._samples
        untightened = (-problem.error_limit, problem.error_limit)
        self.tube: TubeTightening | EnvelopeTube
        if samples is None:
            if tube is not None and not isinstance(tube, NonlinearTube):
                raise ParameterError(
                    f"on a constant model tube= takes a NonlinearTube (design_nonlinear_tube), "
                    f"got {show(tube)}; an EnvelopeTube is for a trajectory")
            a, b = problem.model.matrices
            self.lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
            terminal = None
            if tube is None:
                tube = design_tube(problem, self.lqr, steps, epsilon, flat_inflation,
                                   verification)
            else:
                if not np.array_equal(tube.gain, self.lqr.k):  # type: ignore[attr-defined]
                    raise ParameterError(
                        "the certified tube was designed with another gain K than this "
                        "problem's LQR; design it with LinearQuadraticRegulator(A, B, Q, R) "
                        "of this problem")
                self.certified = tube
                terminal = tube.terminal_rows  # type: ignore[attr-defined]
                tube = tube.tightening  # type: ignore[attr-defined]
            self.tube = tube
            condensation = condense(a, b, problem.q, problem.r, self.lqr.p, self.basis)
            self._planner = _plan_follower(
                problem, self.basis, self.lqr, (tube.error_lower, tube.error_upper),
                (tube.feedback_lower, tube.feedback_upper),
                None if tube.step_lower is None or tube.step_upper is None
                else (tube.step_lower, tube.step_upper), max_iterations, condensation,
                terminal)
            self.invariant: InvariantFeasibleSet | None = None
            if terminal is not None:
                # rows e_bar_1 in C, C invariant for the QP: recursive feasibility, proved
                # (rlmpc.sets.terminal); computed on the QP's own rows, then added to them
                self.invariant = invariant_feasible_set(
                    self._planner.qp, a, b, self._planner.first,
                    (tube.error_lower, tube.error_upper))
                self._planner = _plan_follower(
                    problem, self.basis, self.lqr, (tube.error_lower, tube.error_upper),
                    (tube.feedback_lower, tube.feedback_upper), None, max_iterations,
                    condensation, terminal, self.invariant_rows)
                # no relaxed plan: it drops the state rows that keep e_bar in the region R
                # the certificate holds on; the chain is shifted plan, then sat(K e_bar) in R_u
                self._planner.relaxed = None
            # Outside the tube: LMPC's own problem, on the untightened E and U.
            lower, upper = problem.feedback_bounds
            self._outside = _plan_follower(
                problem, self.basis, self.lqr, untightened,
                (np.tile(lower, (steps, 1)), np.tile(upper, (steps, 1))),
                _untightened_steps(problem, steps), max_iterations,
                condensation) if recovery else None
            self._feedforward = problem.model.feedforward
            first_model = a, b
        else:
            if isinstance(tube, NonlinearTube):
                raise ParameterError(
                    "a NonlinearTube is built for a circle; along a trajectory give the "
                    "envelope's tube (an EnvelopeTube, or a NonlinearEnvelopeTube from "
                    "design_nonlinear_envelope_tube) or none")
            self.lqr = samples.lqr
            certified = tube if isinstance(tube, NonlinearEnvelopeTube) else None
            if tube is None:
                envelope_tube = design_envelope_tube(
                    problem, samples.envelope, self.lqr, steps, epsilon, flat_inflation,
                    verification, samples=samples.windows + steps)
            else:  # designed once for the envelope, e.g. for every path a node receives
                envelope_tube = _given_tube(tube if certified is None else certified.tube,
                                            samples, problem, steps)
            self.tube = envelope_tube
            # U(k) - K Z on each side: h_KZ(-e_l) raises the lower, h_KZ(e_l) lowers the upper
            inputs = (samples.input_lower + envelope_tube.feedback_lower_margin,
                      samples.input_upper - envelope_tube.feedback_upper_margin)
            rows = emergency = None
            if certified is not None:  # R_e, R_u and O's rows (module docstring)
                self.certified = certified
                inputs, emergency, rows = _certified_trajectory_rows(
                    certified, inputs, samples.windows, envelope_tube, self.lqr)
            self._planner = samples.follower(
                problem, self.basis, (envelope_tube.error_lower, envelope_tube.error_upper),
                inputs,
                None if envelope_tube.step_lower is None or envelope_tube.step_upper is None
                else (envelope_tube.step_lower, envelope_tube.step_upper), max_iterations,
                rows, emergency)
            if certified is not None:
                # no relaxed plan: it drops the rows that keep e_bar in O (and so in R); the
                # chain is the optimal plan, the shifted plan, then u_bar = K e_bar
                self._planner.relaxed = None
            self._outside = samples.follower(
                problem, self.basis, untightened, (samples.input_lower, samples.input_upper),
                _untightened_steps(problem, steps), max_iterations) if recovery else None
            self._feedforward = samples.feedforward[0]
            first_model = samples.a[0], samples.b[0]
        self.qp = self._planner.qp
        self._guard = _CommandGuard(problem, self._feedforward)
        self.membership = TubeMembership(self.tube.z) if recovery else None
        self._membership_gauge = self.membership.gauge if self.membership is not None else None
        self._steps_free = problem.wheel_step_limit is None
        self.nominal = np.zeros(n)
        # One affine map of [u_bar; e; e_bar] gives, row blocks in this order, the command
        # w = w_ff + u, Eq. (14)'s u = u_bar + K (e - e_bar), u_bar itself and Eq. (15)'s
        # e_bar+ = A e_bar + B u_bar; with u_bar = L_0 eta it acts on the plan directly.
        # A time-varying problem builds it at each sample from A(k), B(k) (_select).
        self._input_map, self._plan_map = self._tube_maps(*first_model)
        self._output_zeros = np.zeros(2 * m + n)  # [u; u_bar; e_bar+] have no base
        self._output_base = np.concatenate([self._feedforward, self._output_zeros])
        # The first input step is measured from u(k-1) - K (e - e_bar) (module docstring of
        # rlmpc.sets.tube): [I, -K, K] [w(k-1); e; e_bar] - w_ff.
        self._ref_map = np.asfortranarray(np.hstack([np.eye(m), -self.lqr.k, self.lqr.k]))
        self._ref_base = -self._feedforward
        self._inputs = m
        self._ready = False
        self._k = 0
        self._outputs = 3 * m + n
        self._use_native(native)

    @property
    def invariant_rows(self) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """(F_c, lower, upper) of the rows ``e_bar_1 in C`` (C = :attr:`invariant`), with the
        lower bound each row has anyway on R_e; None without a certified tube."""
        invariant = getattr(self, "invariant", None)
        if invariant is None:
            return None
        box = self.tube.error_lower, self.tube.error_upper
        normals = invariant.normals
        lower = np.minimum(normals * box[0], normals * box[1]).sum(axis=1)
        return normals, lower, invariant.offsets

    def reset(self, error: ArrayLike, wheel_speeds: ArrayLike | None = None,
              start: int = 0) -> None:
        """Start a run: e_bar = e(0), so e - e_bar = 0 lies in Z. ``wheel_speeds`` is the
        command the robot runs at now, for the acceleration limit; by default the
        feedforward. ``start`` is the sample of a trajectory the run starts at."""
        nominal = _measured(error).copy()
        self._k = _start_sample(self._samples, start)
        if self._samples is not None:
            self._select(self._k)
        self.nominal = nominal
        self._guard.reset(wheel_speeds, self._feedforward)
        self._planner.reset()
        if self._outside is not None:
            self._outside.reset()
        self._reset_native(nominal)
        self._ready = True

    def _select(self, k: int) -> None:
        samples = self._samples
        assert samples is not None  # only called on a time-varying problem
        samples.check_sample(k)
        self._planner.select(k)
        self._feedforward = self._guard.feedforward = samples.feedforward[k]
        self._ref_base = -self._feedforward
        self._output_base = np.concatenate([self._feedforward, self._output_zeros])
        self._input_map, self._plan_map = self._tube_maps(samples.a[k], samples.b[k])

    def _tube_maps(self, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
        return _tube_output_maps(self.lqr.k, a, b, self._planner.first)

    def _reference(self, e: FloatArray, nominal: FloatArray) -> FloatArray | None:
        if self._steps_free:
            return None
        ref = np.empty(self._inputs)
        affine_into(ref, self._ref_map, self._ref_base, self._guard.previous, e, nominal)
        return ref

    @property
    def nominal(self) -> FloatArray:
        """The nominal error e_bar (Eq. 15) the next step starts from."""
        if self._native is not None:
            return np.array(self._native.nominal())  # type: ignore[attr-defined]
        return self._nominal

    @nominal.setter
    def nominal(self, value: FloatArray) -> None:
        self._nominal = value

    def step_measured(self, e: FloatArray) -> ControlStep:
        """:meth:`step` for an e already checked (a finite contiguous float64 (3,) array)."""
        if self._native is not None:
            return self._step_native(e)
        if self._samples is not None:
            self._select(self._k)
        nominal = self._nominal
        outside = self._outside
        recovered = outside is not None and self._membership_gauge(e, nominal) > 0.0
        if recovered:  # re-anchor e_bar = e and plan as LMPC (module docstring)
            assert outside is not None  # for the type checker: recovered implies it
            nominal = e
            if self._samples is not None:
                outside.select(self._k)
            outside.adopt(self._planner.current_plan)  # the plan applied last, to shift
            v, source, solution = outside.plan(e, self._reference(e, e))
            self._planner.adopt(outside.current_plan)
        elif self._steps_free:
            v, source, solution = self._planner.plan(nominal)
        else:
            v, source, solution = self._planner.plan(nominal, self._reference(e, nominal))
        out = np.empty(self._output_base.size)
        affine_into(out, self._input_map if source is _EMERGENCY else self._plan_map,
                    self._output_base, v, e, nominal)
        m = self._inputs
        saturated = self._guard.apply(out, e)
        self._nominal = out[3 * m:]
        self._k += 1
        return ControlStep(out[:m], out[m:2 * m], out[2 * m:3 * m], solution.status, source,
                           solution.iterations, solution.solve_time, saturated, recovered)
