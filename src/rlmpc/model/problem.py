"""The tracking problem: model, weights, constraints and disturbance set.

Constraints (paper Sec. V): the error box ``|e_j| <= error_limit_j`` (E) and the wheel-speed
box ``w_min <= w_ff + u <= w_max`` on the TOTAL wheel speed. With the feedforward w_ff the
feedback limits ``U(k) = [w_min - w_ff(k), w_max - w_ff(k)]`` are asymmetric; on the
paper's circle about [-34.2, 5.8] and [-33.5, 6.5] rad/s.

An optional wheel acceleration limit (traction) bounds the change of each total wheel speed
between two samples, ``|w(k) - w(k-1)| <= Ts * a_max``.

The disturbance set D is a zonotope: the paper's box, or the image of a slip interval and
the wheel-speed limits (:func:`slip_disturbance_set`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .._checks import (
    FloatArray,
    as_vector,
    check_finite_scalar,
    check_positive,
    check_symmetric_psd,
    show,
)
from ..errors import ParameterError
from ..sets.zonotope import Zonotope
from .error_model import Discretisation, ErrorModel
from .reference import CircleReference, SpeedEnvelope
from .robot import DifferentialDriveRobot

__all__ = ["TrackingProblem", "paper_problem", "slip_disturbance_set"]


def slip_disturbance_set(
    model: ErrorModel, slip_spread: ArrayLike, wheel_speed_bounds: tuple[float, float]
) -> Zonotope:
    """D for slip deviations |Delta i_j| <= spread_j on wheels within the speed bounds.

    ``d = G [Delta i_l w_l, Delta i_r w_r]`` (see :mod:`rlmpc.model.error_model`), and each product
    ``Delta i_j w_j`` ranges over ``spread_j * max(|w_min|, |w_max|)`` in absolute value,
    so D is the zonotope with generators ``G[:, j] * spread_j * max|w|``.
    """
    spread = as_vector(slip_spread, "slip_spread", 2)
    nominal = model.robot.nominal_slip
    if np.any(spread < 0.0) or np.any(nominal - spread < 0.0) or np.any(nominal + spread >= 1.0):
        raise ParameterError(
            f"slip_spread {spread.tolist()} around nominal slip {nominal.tolist()} must keep "
            "every slip in [0, 1)"
        )
    largest_speed = max(abs(wheel_speed_bounds[0]), abs(wheel_speed_bounds[1]))
    generators = model.slip_disturbance_map() * (spread * largest_speed)
    keep = spread > 0.0
    return Zonotope(np.zeros(3), generators[:, keep])


@dataclass(frozen=True, eq=False)
class TrackingProblem:
    """Everything the controllers of Eq. (12) and Eq. (15) need, with the paper's values.

    Attributes:
        model: the error model (robot, reference, Ts, discretisation).
        q: state weight Q (3 x 3, symmetric PSD).
        r: input weight R (2 x 2, symmetric PD), on the feedback wheel speeds.
        error_limit: half-widths of E: |e_x|, |e_y| <= m, |e_theta| <= rad.
        wheel_speed_bounds: (w_min, w_max) on each total wheel speed, rad/s.
        disturbance: D, a zonotope in error coordinates.
        wheel_acceleration_limit: a_max on each total wheel speed, rad/s^2, or None (no
            limit); the controllers keep ``|w(k) - w(k-1)| <= Ts a_max``.
        envelope: the reference velocities the robust controller's tube must hold for
            (:class:`~rlmpc.model.reference.SpeedEnvelope`), for a sampled trajectory; None: the
            smallest envelope holding the trajectory and its horizon.
    """

    model: ErrorModel = field(default_factory=lambda: ErrorModel(discretisation="euler"))
    q: FloatArray = field(default_factory=lambda: 100.0 * np.diag([30.0, 4.0, 0.01]))
    r: FloatArray = field(default_factory=lambda: 0.25 * np.eye(2))
    error_limit: FloatArray = field(default_factory=lambda: np.array([0.5, 0.5, 0.5]))
    wheel_speed_bounds: tuple[float, float] = (-20.0, 20.0)  # rad/s
    disturbance: Zonotope = field(
        default_factory=lambda: Zonotope.box([-0.015, 0.0, -0.015], [0.015, 0.0, 0.015])
    )
    wheel_acceleration_limit: float | None = None  # rad/s^2
    envelope: SpeedEnvelope | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "q", check_symmetric_psd(self.q, "Q", 3, definite=False))
        object.__setattr__(self, "r", check_symmetric_psd(self.r, "R", 2, definite=True))
        limit = as_vector(self.error_limit, "error_limit", 3)
        if np.any(limit <= 0.0):
            raise ParameterError(f"error_limit must be > 0 in every component, got {limit.tolist()}")
        object.__setattr__(self, "error_limit", limit)
        bounds = self.wheel_speed_bounds
        if not isinstance(bounds, (tuple, list, np.ndarray)) or len(bounds) != 2:
            raise ParameterError(
                f"wheel_speed_bounds must be a pair (min, max) in rad/s, got {show(bounds)}"
            )
        low, high = (check_finite_scalar(v, "wheel_speed_bounds") for v in bounds)
        if not low < high:
            raise ParameterError(f"wheel_speed_bounds must be (min, max) with min < max, got {(low, high)}")
        object.__setattr__(self, "wheel_speed_bounds", (low, high))
        if not isinstance(self.disturbance, Zonotope) or self.disturbance.dim != 3:
            raise ParameterError("disturbance must be a Zonotope in R^3 (error coordinates)")
        if self.wheel_acceleration_limit is not None:
            object.__setattr__(self, "wheel_acceleration_limit", check_positive(
                self.wheel_acceleration_limit, "wheel_acceleration_limit", "rad/s^2"))
        if self.envelope is not None and not isinstance(self.envelope, SpeedEnvelope):
            raise ParameterError(
                f"envelope must be a SpeedEnvelope or None, got {show(self.envelope)}")
        samples = getattr(self.model.reference, "steps", 1)
        feedforward = self.model.feedforward_along(0, samples)
        outside = np.flatnonzero(np.any((feedforward <= low) | (feedforward >= high), axis=1))
        if outside.size:
            k = int(outside[0])
            where = "" if not self.model.time_varying else f" at sample {k} (of {outside.size})"
            raise ParameterError(
                f"the feedforward wheel speeds {np.round(feedforward[k], 4).tolist()} rad/s of "
                f"the reference{where} lie outside wheel_speed_bounds {(low, high)}; slow the "
                "reference down or widen the bounds"
            )

    @property
    def wheel_step_limit(self) -> FloatArray | None:
        """Ts a_max per wheel (rad/s per sample), or None without an acceleration limit."""
        if self.wheel_acceleration_limit is None:
            return None
        return np.full(2, self.wheel_acceleration_limit * self.model.ts)

    @property
    def feedback_bounds(self) -> tuple[FloatArray, FloatArray]:
        """(U lower, U upper) on the feedback wheel speeds, shape (2,) each (constant
        references)."""
        feedforward = self.model.feedforward
        return self.wheel_speed_bounds[0] - feedforward, self.wheel_speed_bounds[1] - feedforward

    def feedback_bounds_along(self, start: int, count: int) -> tuple[FloatArray, FloatArray]:
        """(U(k) lower, U(k) upper) for k = start..start+count-1, shape (count, 2) each."""
        feedforward = self.model.feedforward_along(start, count)
        return self.wheel_speed_bounds[0] - feedforward, self.wheel_speed_bounds[1] - feedforward


def paper_problem(discretisation: Discretisation = "euler") -> TrackingProblem:
    """The paper's scenario (Sec. V): r = 0.05 m, h = 0.15 m, slip 0.15, Ts = 0.2 s, ..."""
    model = ErrorModel(
        robot=DifferentialDriveRobot(),
        reference=CircleReference(),
        ts=0.2,
        discretisation=discretisation,
    )
    return TrackingProblem(model=model)
