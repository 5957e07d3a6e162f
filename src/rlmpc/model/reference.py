"""Reference trajectories and their feedforward (paper Section V).

A reference gives, at time t, the pose [x_r, y_r, theta_r] and the body velocities
(v_r, omega_r) of a robot that follows it exactly; the feedforward wheel speeds are those
that produce (v_r, omega_r) under the nominal slip.

Every reference answers :class:`Reference`: its pose at any time and its velocities per
sample, held constant over each sample. The circle is the constant case (the paper's); a
sampled :class:`~rlmpc.model.trajectory.Trajectory` (lines, figure-eights, waypoint paths, files)
varies, and then the error model is time-varying.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray, check_finite_scalar, check_positive, show
from ..errors import ParameterError

__all__ = ["CircleReference", "Reference", "SpeedEnvelope"]


class Reference(Protocol):
    """What the error model, the plants and the controllers need of a reference.

    ``velocities(start, count)`` gives v_r(k), omega_r(k) for samples start..start+count-1
    (a sampled reference repeats its last sample beyond its end); ``is_constant`` says both
    never change, so the error model is time-invariant; ``speed`` and ``turn_rate`` are then
    those constants.
    """

    @property
    def is_constant(self) -> bool: ...

    @property
    def speed(self) -> float: ...

    @property
    def turn_rate(self) -> float: ...

    def pose(self, t: float | FloatArray) -> FloatArray: ...

    def velocities(self, start: int, count: int) -> tuple[FloatArray, FloatArray]: ...


@dataclass(frozen=True)
class CircleReference:
    """A circle run at constant speed.

    The polar angle is ``phi(t) = phase + s rate t`` with ``s = -1`` clockwise; the pose is
    ``(cx + R cos phi, cy + R sin phi, phi + s pi/2)``. The paper's circle,
    ``x = 3 cos(pi t/16), y = -3 sin(pi t/16)``, is the default: R = 3 m, rate = pi/16 rad/s,
    clockwise, so v_r = 3 pi/16 m/s, omega_r = -pi/16 rad/s and theta_r(0) = -pi/2.

    Attributes:
        radius: R, in m.
        angular_rate: |d phi/dt|, in rad/s.
        clockwise: direction of travel.
        center_x, center_y: circle centre, in m.
        phase: polar angle at t = 0, in rad.
    """

    radius: float = 3.0  # m
    angular_rate: float = np.pi / 16.0  # rad/s
    clockwise: bool = True
    center_x: float = 0.0  # m
    center_y: float = 0.0  # m
    phase: float = 0.0  # rad

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", check_positive(self.radius, "radius", "m"))
        object.__setattr__(
            self, "angular_rate", check_positive(self.angular_rate, "angular_rate", "rad/s")
        )
        for name in ("center_x", "center_y", "phase"):
            object.__setattr__(self, name, check_finite_scalar(getattr(self, name), name))

    @property
    def _sign(self) -> float:
        return -1.0 if self.clockwise else 1.0

    @property
    def speed(self) -> float:
        """v_r, in m/s (constant on a circle)."""
        return self.radius * self.angular_rate

    @property
    def turn_rate(self) -> float:
        """omega_r = d theta_r / dt, in rad/s (constant on a circle)."""
        return self._sign * self.angular_rate

    @property
    def is_constant(self) -> bool:
        """True: v_r and omega_r never change on a circle."""
        return True

    def velocities(self, start: int, count: int) -> tuple[FloatArray, FloatArray]:
        """(v_r, omega_r) for ``count`` samples (constant)."""
        return np.full(count, self.speed), np.full(count, self.turn_rate)

    def pose(self, t: float | FloatArray) -> FloatArray:
        """[x_r, y_r, theta_r] at time t (s): shape (3,), or (k, 3) for k times."""
        phi = self.phase + self._sign * self.angular_rate * np.asarray(t, dtype=np.float64)
        return np.stack(
            [
                self.center_x + self.radius * np.cos(phi),
                self.center_y + self.radius * np.sin(phi),
                phi + self._sign * 0.5 * np.pi,
            ],
            axis=-1,
        )


@dataclass(frozen=True)
class SpeedEnvelope:
    """The reference velocities a tube is designed for: v_r in ``speed``, omega_r in
    ``turn_rate``. v_min must be > 0: at v_r = omega_r = 0 the linearisation is not
    stabilisable (e_y is uncontrollable), so no common K exists for an envelope that
    contains that point.

    Attributes:
        speed: (v_min, v_max), m/s.
        turn_rate: (omega_min, omega_max), rad/s.
    """

    speed: tuple[float, float]
    turn_rate: tuple[float, float]

    def __post_init__(self) -> None:
        pairs = []
        for name, value, unit in (("speed", self.speed, "m/s"),
                                  ("turn_rate", self.turn_rate, "rad/s")):
            if not isinstance(value, (tuple, list, np.ndarray)) or len(value) != 2:
                raise ParameterError(
                    f"envelope {name} must be a pair (min, max) in {unit}, got {show(value)}")
            low, high = (check_finite_scalar(v, f"envelope {name}") for v in value)
            if low > high:
                raise ParameterError(
                    f"envelope {name} must be (min, max) with min <= max, got {(low, high)}")
            pairs.append((low, high))
        if pairs[0][0] <= 0.0:
            raise ParameterError(
                f"envelope speed must stay above 0 m/s, got v_min = {pairs[0][0]}: at v_r = 0 "
                "the tracking error e_y cannot be controlled; keep the profile's v_min > 0")
        object.__setattr__(self, "speed", pairs[0])
        object.__setattr__(self, "turn_rate", pairs[1])

    @classmethod
    def of(cls, reference: Reference, samples: int, margin: float = 0.0) -> SpeedEnvelope:
        """The smallest envelope holding the first ``samples`` samples of ``reference``
        (the horizon's extension included by the caller's count), widened by ``margin``
        times its extent on each side."""
        v, w = reference.velocities(0, samples)
        v_low, v_high, w_low, w_high = (float(np.min(v)), float(np.max(v)),
                                        float(np.min(w)), float(np.max(w)))
        dv, dw = margin * (v_high - v_low), margin * (w_high - w_low)
        return cls((max(v_low - dv, 0.5 * v_low), v_high + dv), (w_low - dw, w_high + dw))

    @property
    def centre(self) -> tuple[float, float]:
        """(v, omega) at the middle of the envelope."""
        return 0.5 * (self.speed[0] + self.speed[1]), 0.5 * (self.turn_rate[0] + self.turn_rate[1])

    @property
    def vertices(self) -> FloatArray:
        """The four corners (v, omega), shape (4, 2)."""
        return np.array([[v, w] for v in self.speed for w in self.turn_rate])

    def contains(self, speeds: ArrayLike, turn_rates: ArrayLike, tolerance: float = 1e-12) -> bool:
        """Whether every (v, omega) pair lies inside the envelope."""
        v, w = np.asarray(speeds, dtype=np.float64), np.asarray(turn_rates, dtype=np.float64)
        return bool(np.all((v >= self.speed[0] - tolerance) & (v <= self.speed[1] + tolerance)
                           & (w >= self.turn_rate[0] - tolerance)
                           & (w <= self.turn_rate[1] + tolerance)))

    def describe(self) -> str:
        return (f"v_r in [{self.speed[0]:.4g}, {self.speed[1]:.4g}] m/s, omega_r in "
                f"[{self.turn_rate[0]:.4g}, {self.turn_rate[1]:.4g}] rad/s")
