"""Tracking error and its linear model (paper Eqs. 4-8).

Sign convention (one for the whole package)
-------------------------------------------
The error is expressed in the robot frame (Eq. 4),

.. math:: e = R(\\theta) (q_r - q), \\quad e_\\theta = \\mathrm{wrap}(\\theta_r - \\theta),

and the feedback wheel speeds ``u = [u_l, u_r]`` are ADDED to the feedforward:
``w = w_ff + u``. Differentiating (Kanayama's error dynamics) and linearising at e = 0,
u = 0 under the nominal slip gives the continuous model

.. math::

    \\dot e = A_c e + B_c u, \\quad
    A_c = \\begin{bmatrix} 0 & \\omega_r & 0 \\\\ -\\omega_r & 0 & v_r \\\\ 0 & 0 & 0 \\end{bmatrix},\\quad
    B_c = -r \\begin{bmatrix} (1-i_l)/2 & (1-i_r)/2 \\\\ 0 & 0 \\\\ -(1-i_l)/h & (1-i_r)/h \\end{bmatrix}.

Eq. (5) of the paper prints B_c with the opposite sign and a wrong entry; Eq. (6) is the
forward-Euler discretisation ``A = I + Ts A_c``, ``B = Ts B_c`` of the model with u
subtracted. ``discretisation="euler"`` reproduces Eq. (6) (with our sign);
``discretisation="zoh"`` is the exact zero-order-hold discretisation, which equals the
Jacobian of the sampled nonlinear robot (tested by finite differences).

A slip deviation ``Delta i`` on a wheel turning at the TOTAL speed ``w`` removes
``r Delta i w`` from that wheel's contact speed, exactly as a feedback input of
``-Delta i w / (1 - i)`` would. So the additive disturbance of Eq. (8) is

.. math:: d = -B \\,\\mathrm{diag}(1/(1-i_l), 1/(1-i_r)) \\,[\\Delta i_l w_l, \\Delta i_r w_r]^T,

whose e_y component is zero for Euler: the paper's D is flat.

Along a reference whose velocities change every sample (a sampled
:class:`~rlmpc.model.trajectory.Trajectory`), the same linearisation holds sample by sample with
v_r(k), omega_r(k): ``e(k+1) = A(k) e(k) + B(k) u(k) + d(k)`` (:meth:`ErrorModel.matrices_along`,
:meth:`ErrorModel.feedforward_along`); B(k) varies only under ZOH.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from .._checks import FloatArray, as_vector, check_positive, show
from ..errors import ParameterError
from .reference import CircleReference, Reference
from .robot import DifferentialDriveRobot

__all__ = [
    "Discretisation",
    "ErrorModel",
    "continuous_error_dynamics",
    "pose_from_error",
    "tracking_error",
    "wrap_angle",
]

Discretisation = Literal["euler", "zoh"]


def wrap_angle(angle: FloatArray | float) -> FloatArray | float:
    """Angle wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def tracking_error(pose: ArrayLike, reference_pose: ArrayLike) -> FloatArray:
    """Error e = R(theta)(q_r - q) of Eq. (4), in the robot frame, e_theta wrapped."""
    x, y, theta = np.asarray(pose, dtype=np.float64)
    xr, yr, thr = np.asarray(reference_pose, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    dx, dy = xr - x, yr - y
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(thr - theta))])


def pose_from_error(reference_pose: ArrayLike, error: ArrayLike) -> FloatArray:
    """The robot pose q whose tracking error against ``reference_pose`` is ``error``
    (shape (3,), or (k, 3) for k pairs of rows)."""
    reference = np.asarray(reference_pose, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    xr, yr, thr = reference[..., 0], reference[..., 1], reference[..., 2]
    ex, ey, eth = e[..., 0], e[..., 1], e[..., 2]
    theta = thr - eth
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([xr - (c * ex - s * ey), yr - (s * ex + c * ey), theta], axis=-1)


def continuous_error_dynamics(
    error: ArrayLike, v: float, omega: float, v_r: float, omega_r: float
) -> FloatArray:
    """Nonlinear error dynamics de/dt for a robot moving at (v, omega)."""
    ex, ey, eth = np.asarray(error, dtype=np.float64)
    return np.array(
        [omega * ey - v + v_r * np.cos(eth), -omega * ex + v_r * np.sin(eth), omega_r - omega]
    )


@dataclass(frozen=True)
class ErrorModel:
    """Linear error model ``e+ = A e + B u + d`` of a robot tracking a reference.

    On a circle v_r and omega_r are constant, so (A, B) is time-invariant (paper, Sec. V):
    :attr:`matrices` and :attr:`feedforward`. Along a sampled trajectory they vary per
    sample: :meth:`matrices_along` and :meth:`feedforward_along` (which also serve the circle).

    Attributes:
        robot: the robot and its nominal slip.
        reference: the circle or trajectory it tracks.
        ts: sampling time Ts, in s.
        discretisation: "euler" (paper Eq. 6) or "zoh" (exact).
    """

    robot: DifferentialDriveRobot = field(default_factory=DifferentialDriveRobot)
    reference: Reference = field(default_factory=CircleReference)
    ts: float = 0.2  # s
    discretisation: Discretisation = "zoh"

    def __post_init__(self) -> None:
        object.__setattr__(self, "ts", check_positive(self.ts, "ts (sampling time)", "s"))
        if self.discretisation not in ("euler", "zoh"):
            raise ParameterError(
                f"discretisation must be 'euler' or 'zoh', got {show(self.discretisation)}"
            )
        if not all(hasattr(type(self.reference), name)  # on the type: speed may raise
                   for name in ("pose", "velocities", "is_constant", "speed", "turn_rate")):
            raise ParameterError(
                f"reference must be a CircleReference or a Trajectory, got {show(self.reference)}")
        reference_ts = getattr(self.reference, "ts", None)
        if reference_ts is not None and abs(reference_ts - self.ts) > 1e-12 * self.ts:
            raise ParameterError(
                f"the trajectory is sampled at {reference_ts} s but the model at ts = {self.ts} "
                "s; sample the trajectory at the model's ts")

    @property
    def time_varying(self) -> bool:
        """The reference is a sampled trajectory, so (A, B) and w_ff are taken per sample
        (even if that trajectory happens to be constant); False for the circle."""
        return not isinstance(self.reference, CircleReference)

    def _constant_velocity(self) -> tuple[float, float]:
        if not self.reference.is_constant:
            raise ParameterError(
                "this reference's speed and turn rate change along it, so the error model "
                "has no single (A, B) or feedforward; use matrices_along(k, count) and "
                "feedforward_along(k, count), or the controllers with a Trajectory problem")
        return self.reference.speed, self.reference.turn_rate

    @property
    def continuous_input(self) -> FloatArray:
        """B_c of the linearised continuous error dynamics (it does not depend on the
        reference)."""
        r, h = self.robot.wheel_radius, self.robot.track_width
        gain_l, gain_r = 1.0 - self.robot.slip_left, 1.0 - self.robot.slip_right
        return -r * np.array([[gain_l / 2, gain_r / 2], [0.0, 0.0], [-gain_l / h, gain_r / h]])

    @property
    def continuous(self) -> tuple[FloatArray, FloatArray]:
        """(A_c, B_c) of the linearised continuous error dynamics (constant references)."""
        v_r, w_r = self._constant_velocity()
        a_c = np.array([[0.0, w_r, 0.0], [-w_r, 0.0, v_r], [0.0, 0.0, 0.0]])
        return a_c, self.continuous_input

    def discrete_matrices(self, speeds: ArrayLike,
                          turn_rates: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(A, B) stacked, shapes (k, 3, 3) and (k, 3, 2), for the velocities (v_r, omega_r)
        given per entry: the model's discretisation of A_c(v_r, omega_r), B_c."""
        v = np.asarray(speeds, dtype=np.float64).reshape(-1)
        w = np.asarray(turn_rates, dtype=np.float64).reshape(-1)
        count = v.size
        a_c = np.zeros((count, 3, 3))
        a_c[:, 0, 1], a_c[:, 1, 0], a_c[:, 1, 2] = w, -w, v
        b_c = np.broadcast_to(self.continuous_input, (count, 3, 2))
        if self.discretisation == "euler":
            return np.eye(3) + self.ts * a_c, self.ts * np.array(b_c)
        augmented = np.zeros((count, 5, 5))
        augmented[:, :3, :3], augmented[:, :3, 3:] = a_c, b_c
        transition = scipy.linalg.expm(self.ts * augmented)
        return np.ascontiguousarray(transition[:, :3, :3]), np.ascontiguousarray(
            transition[:, :3, 3:])

    @property
    def matrices(self) -> tuple[FloatArray, FloatArray]:
        """(A, B) of the discrete model (constant references)."""
        a_c, b_c = self.continuous
        if self.discretisation == "euler":
            return np.eye(3) + self.ts * a_c, self.ts * b_c
        augmented = np.zeros((5, 5))
        augmented[:3, :3], augmented[:3, 3:] = a_c, b_c
        transition = scipy.linalg.expm(self.ts * augmented)
        return transition[:3, :3], transition[:3, 3:]

    def matrices_along(self, start: int, count: int) -> tuple[FloatArray, FloatArray]:
        """(A(k), B(k)) for k = start..start+count-1, shapes (count, 3, 3), (count, 3, 2).
        On a circle every entry is :attr:`matrices`."""
        if not self.time_varying:
            a, b = self.matrices
            return np.broadcast_to(a, (count, 3, 3)).copy(), np.broadcast_to(
                b, (count, 3, 2)).copy()
        return self.discrete_matrices(*self.reference.velocities(start, count))

    @property
    def feedforward(self) -> FloatArray:
        """Wheel speeds [w_l, w_r] (rad/s) that track the reference under nominal slip
        (constant references)."""
        return self.robot.wheel_speeds(*self._constant_velocity())

    def feedforward_along(self, start: int, count: int) -> FloatArray:
        """w_ff(k) for k = start..start+count-1, shape (count, 2), rad/s."""
        return self.robot.wheel_speeds(*self.reference.velocities(start, count))

    def slip_disturbance_map(self) -> FloatArray:
        """G with d = G [Delta i_l w_l, Delta i_r w_r] (module docstring), shape (3, 2);
        for a time-varying reference, that of its first sample."""
        b = self.matrices_along(0, 1)[1][0]
        return -b / (1.0 - self.robot.nominal_slip)

    def sampled_error(self, error: ArrayLike, feedback: ArrayLike, t: float = 0.0) -> FloatArray:
        """Error after one sample of the nonlinear robot under nominal slip (for checks).

        Starts at ``error`` against the reference at time t and applies ``w_ff + feedback``.
        """
        reference_now = self.reference.pose(t)
        pose = pose_from_error(reference_now, as_vector(error, "error", 3))
        wheels = self.feedforward_along(int(round(t / self.ts)), 1)[0] + as_vector(
            feedback, "feedback", 2)
        pose_next = self.robot.step(pose, wheels, self.ts)
        return tracking_error(pose_next, self.reference.pose(t + self.ts))
