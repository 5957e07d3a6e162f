"""What one controller step returns, and the command guard every command passes.

A step (:class:`ControlStep`) reports the total wheel speeds ``w = w_ff + u``, the feedback
u, the nominal input, the QP's status and iterations, where the applied plan came from
(:class:`PlanSource`) and whether the guard had to move the command. The guard
(:class:`CommandGuard`) clips each wheel speed into ``[w_min, w_max]`` and, with a wheel
acceleration limit, into ``w(k-1) +- Ts a_max``: no command of any controller leaves the
limits, and a move larger than :data:`GUARD_TOLERANCE` is reported as saturation.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, show
from ..affine import limit_command
from ..errors import MeasurementError, ShapeError
from ..model.problem import TrackingProblem
from .qp import QPStatus

__all__ = ["GUARD_TOLERANCE", "CommandGuard", "ControlStep", "PlanSource", "StepCode", "is_complex",
           "measured_error"]


class PlanSource(enum.IntEnum):
    """Where the applied (nominal) input came from."""

    OPTIMAL = 0
    SHIFTED = 1
    EMERGENCY = 2
    RELAXED = 3  # the QP without state constraints (tried before the emergency law)
    CERTIFIED = 4  # the certified funnel law, which solves no QP (rlmpc.control.funnel_law)

    def __str__(self) -> str:  # the name, not IntEnum's value; the values are the C step's
        return self.name


_OPTIMAL, _FROM_PLAN, _EMERGENCY = QPStatus.OPTIMAL, PlanSource.OPTIMAL, PlanSource.EMERGENCY
_STATUSES, _SOURCES = tuple(QPStatus), tuple(PlanSource)  # by value, for the C step's codes


class StepCode(enum.IntEnum):
    """What the C step's init, reset and step return (``enum rlmpc_error``)."""

    OK = 0
    ERROR_OVERFLOW = -1  # the step's arithmetic overflowed: nothing applied
    ERROR_SAMPLE = -2  # the reference has ended (or a bad start sample)
    ERROR_SETUP = -3  # DAQP could not set a QP up (H not positive definite)
    ERROR_NOT_READY = -4  # reset before init, or step before init and reset
    ERROR_MEASUREMENT = -5  # a measured error or wheel speed is not finite
    ERROR_PREVIEW = -6  # streaming: the reference preview is NULL, too short or not finite
    ERROR_ARGUMENT = -7  # a NULL pointer where the call needs an array


NATIVE_SAMPLE = StepCode.ERROR_SAMPLE  # the reference has ended
NATIVE_MEASUREMENT = StepCode.ERROR_MEASUREMENT  # e is not finite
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


def new_step(fields: tuple) -> ControlStep:  # type: ignore[type-arg]
    """A ControlStep from its nine fields, without NamedTuple's argument parsing."""
    return tuple.__new__(ControlStep, fields)


def is_complex(value: object) -> bool:
    """Whether ``value`` is an array or scalar of a complex dtype, which a float64 conversion
    would silently cut to its real part (NumPy's ComplexWarning)."""
    if isinstance(value, complex):
        return True
    dtype = getattr(value, "dtype", None)
    return isinstance(dtype, np.dtype) and dtype.kind == "c"


def measured_error(error: ArrayLike) -> FloatArray:
    """e as a finite C-contiguous float64 (3,) array: ``error`` itself if it is one, else a
    copy (a strided view is copied); ShapeError for anything but 3 real numbers (a complex
    array included), MeasurementError for a value that is not finite."""
    if (type(error) is np.ndarray and error.dtype is _FLOAT64 and error.shape == (3,)
            and error.strides == (8,)):
        x, y, theta = error.tolist()
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(theta):
            return error
    if is_complex(error):
        raise ShapeError(
            f"measured error must be 3 real numbers [e_x m, e_y m, e_theta rad], got a complex "
            f"value {show(error)}; pass its real part if that is the error")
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
            f"measured error must be 3 real numbers [e_x m, e_y m, e_theta rad], got {got}"
        )
    if not np.isfinite(e).all():
        raise MeasurementError(
            f"measured error {e.tolist()} is not finite; check the pose estimate before "
            "calling the controller"
        )
    return np.ascontiguousarray(e)


def overflow_error(e: FloatArray) -> MeasurementError:
    return MeasurementError(
        f"measured error {e.tolist()} is so large that the controller's arithmetic overflows; "
        "check the pose estimate before calling the controller")


class CommandGuard:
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
            raise overflow_error(e)
        if moved:
            m = self.lower.size
            out[m:2 * m] = out[:m] - self.feedforward  # u is what the clipped command applies
        return moved > 0

    def starting_command(self, wheel_speeds: ArrayLike | None,
                         feedforward: FloatArray) -> FloatArray:
        """The command a run starts from: ``wheel_speeds`` clipped into the wheel box, or
        ``feedforward`` (the start sample's) for None; a new array, the guard unchanged.
        ShapeError if ``wheel_speeds`` is not 2 finite real numbers."""
        if wheel_speeds is None:
            return np.array(feedforward, dtype=np.float64)
        w = np.full(1, np.nan)
        if not is_complex(wheel_speeds):
            try:
                w = np.asarray(wheel_speeds, dtype=np.float64)
            except (TypeError, ValueError, OverflowError):
                pass
        if w.shape != (2,) or not np.isfinite(w).all():
            raise ShapeError(
                f"previous wheel speeds must be 2 finite real numbers [w_l, w_r] in rad/s, got "
                f"{show(wheel_speeds)}")
        return np.minimum(np.maximum(w, self.lower), self.upper)

    def reset(self, previous: FloatArray, feedforward: FloatArray) -> None:
        """Start from ``previous`` (:meth:`starting_command`) at a sample whose feedforward is
        ``feedforward``."""
        self.feedforward = feedforward
        self.previous = previous
