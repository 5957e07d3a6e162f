"""Plants the controllers are closed around.

- :class:`LinearPlant`: the paper's Eq. (8) model, ``e+ = A e + B u + d`` with a drawn
  disturbance sequence in D; the guarantee of the tube holds exactly here.
- :class:`NonlinearPlant`: the robot of :mod:`rlmpc.model.robot`, stepped exactly (circular arcs)
  with a drawn slip sequence; linearisation error and slip acting on the total wheel speed
  make a disturbance that need not lie in D, so tube exits are measured. Optionally its
  wheels follow the command with a first-order lag.
- :class:`NoisyMeasurement`: any plant, with seeded Gaussian noise on the error the
  controller measures (the record keeps the true error).

Plants that differ from the model are described by a :class:`PlantSpec`: the robot's
actual slip (not the controller's nominal one), slip events on time windows ("a patch of
mud"), actuator lag and measurement noise. Realisations are drawn up front so that several
controllers see the same sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .. import limits
from .._checks import FloatArray, as_vector, check_finite_scalar, show
from ..affine import affine_into
from ..errors import ParameterError
from ..sets.zonotope import Zonotope
from .error_model import ErrorModel, pose_from_error, tracking_error
from .robot import arc_step

__all__ = [
    "LinearPlant", "NoisyMeasurement", "NonlinearPlant", "PlantSpec", "SlipEvent",
    "draw_disturbances", "draw_slips", "slip_schedule",
]

LAG_SUBSTEPS = 10  # arcs per sample when the wheels lag the command


@dataclass(frozen=True)
class SlipEvent:
    """Slip [i_l, i_r] on the time window [start, end) in s (e.g. a patch of mud)."""

    start: float  # s
    end: float  # s
    slip: tuple[float, float]

    def __post_init__(self) -> None:
        start = check_finite_scalar(self.start, "slip event start")
        end = check_finite_scalar(self.end, "slip event end")
        if not 0.0 <= start < end:
            raise ParameterError(
                f"a slip event needs 0 <= start < end in s, got start {start}, end {end}")
        slip = as_vector(self.slip, "slip event slip", 2)
        if np.any(slip < 0.0) or np.any(slip >= 1.0):
            raise ParameterError(f"slip event slip {slip.tolist()} must lie in [0, 1)")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        object.__setattr__(self, "slip", (float(slip[0]), float(slip[1])))


@dataclass(frozen=True)
class PlantSpec:
    """How the simulated robot differs from the controller's model.

    Attributes:
        slip: the robot's actual mean slip [i_l, i_r]; None: the model's nominal slip.
        slip_events: windows of other slip, in time order or not (a later event wins).
        actuator_lag: time constant of the wheels' first-order response to the command, s
            (0: the wheels turn at the commanded speed at once).
        measurement_noise: standard deviation of Gaussian noise on the measured error
            [e_x m, e_y m, e_theta rad], or None.
    """

    slip: tuple[float, float] | None = None
    slip_events: tuple[SlipEvent, ...] = ()
    actuator_lag: float = 0.0  # s
    measurement_noise: tuple[float, float, float] | None = None  # m, m, rad

    def __post_init__(self) -> None:
        if self.slip is not None:
            slip = as_vector(self.slip, "plant slip", 2)
            if np.any(slip < 0.0) or np.any(slip >= 1.0):
                raise ParameterError(f"plant slip {slip.tolist()} must lie in [0, 1)")
            object.__setattr__(self, "slip", (float(slip[0]), float(slip[1])))
        if isinstance(self.slip_events, SlipEvent) or not all(
                isinstance(event, SlipEvent) for event in self.slip_events):
            raise ParameterError(
                f"slip_events must be a sequence of SlipEvent, got {self.slip_events!r}")
        object.__setattr__(self, "slip_events", tuple(self.slip_events))
        lag = check_finite_scalar(self.actuator_lag, "actuator_lag")
        if lag < 0.0:
            raise ParameterError(f"actuator_lag must be >= 0 s, got {lag}")
        object.__setattr__(self, "actuator_lag", lag)
        if self.measurement_noise is not None:
            noise = as_vector(self.measurement_noise, "measurement_noise", 3)
            if np.any(noise < 0.0):
                raise ParameterError(
                    f"measurement_noise must be >= 0 in every component, got {noise.tolist()}")
            object.__setattr__(self, "measurement_noise", tuple(float(v) for v in noise))

    @property
    def on_model(self) -> bool:
        """True if the robot is the controller's model (no lag, noise, events or other slip)."""
        return (self.slip is None and not self.slip_events and self.actuator_lag == 0.0
                and self.measurement_noise is None)


def slip_schedule(nominal: ArrayLike, spec: PlantSpec, spread: ArrayLike, ts: float,
                  steps: int, seed: int) -> FloatArray:
    """(steps, 2) slips of the robot: the actual slip (``spec.slip``, else ``nominal``) or
    an event's during its window, each plus a uniform deviation within ``spread``.

    The deviations are those of :func:`draw_slips` for the same seed, so with no events and
    the nominal slip this is ``draw_slips(nominal, spread, steps, seed)``."""
    actual = as_vector(nominal if spec.slip is None else spec.slip, "slip", 2)
    width = as_vector(spread, "slip_spread", 2)
    means = np.tile(actual, (steps, 1))
    times = ts * np.arange(steps)
    for event in spec.slip_events:
        means[(times >= event.start) & (times < event.end)] = event.slip
    low, high = float(np.min(means - width)), float(np.max(means + width))
    if low < 0.0 or high >= 1.0:
        raise ParameterError(
            f"the robot's slip {np.unique(means, axis=0).tolist()} +- {width.tolist()} leaves "
            "[0, 1); reduce slip_spread or the event's slip")
    deviations = draw_slips(actual, width, steps, seed) - actual
    return means + deviations


def _check_draw(steps: object, seed: object) -> None:
    for name, value, high in (("steps", steps, limits.MAX_STEPS), ("seed", seed, limits.MAX_SEED)):
        if (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0
                or value > high):
            raise ParameterError(
                f"{name} must be an integer in [0, {high:,}] (rlmpc.limits), got {show(value)}")


def draw_disturbances(d: Zonotope, steps: int, seed: int, vertices: bool = False) -> FloatArray:
    """(steps, 3) disturbances in D: uniform in its generator cube, or at its vertices."""
    _check_draw(steps, seed)
    return d.sample(np.random.default_rng(seed), steps, vertices)


def draw_slips(nominal: ArrayLike, spread: ArrayLike, steps: int, seed: int) -> FloatArray:
    """(steps, 2) slips drawn uniformly and independently in [nominal - spread, nominal + spread]."""
    _check_draw(steps, seed)
    centre = as_vector(nominal, "nominal slip", 2)
    width = as_vector(spread, "slip_spread", 2)
    if np.any(width < 0.0) or np.any(centre - width < 0.0) or np.any(centre + width >= 1.0):
        raise ParameterError(
            f"slip interval {centre.tolist()} +- {width.tolist()} must lie in [0, 1); "
            "reduce slip_spread"
        )
    return np.random.default_rng(seed).uniform(centre - width, centre + width, size=(steps, 2))


class LinearPlant:
    """``e(k+1) = A(k) e(k) + B(k) (w(k) - w_ff(k)) + d(k)`` with d(k) = ``disturbances[k]``
    (A, B and w_ff constant on a circle).

    Its pose is derived from the error and the reference (``derived_pose``), so a
    simulation can compute all poses after the run.
    """

    derived_pose = True

    def __init__(self, model: ErrorModel, disturbances: ArrayLike) -> None:
        self.model = model
        self.disturbances = np.asarray(disturbances, dtype=np.float64).reshape(-1, 3)
        count = self.disturbances.shape[0]
        if not model.time_varying:
            a, b = model.matrices
            # e+ = [A B] [e; w] + (d(k) - B w_ff): one affine map per step
            self._map = np.asfortranarray(np.hstack([a, b]))
            self._maps = None
            self._offsets = np.ascontiguousarray(self.disturbances - b @ model.feedforward)
        else:
            a_k, b_k = model.matrices_along(0, max(count, 1))
            feedforward = model.feedforward_along(0, max(count, 1))
            # stored transposed: _maps[k].T is the Fortran-ordered [A(k) B(k)]
            self._maps = np.ascontiguousarray(np.concatenate([a_k, b_k], axis=2).transpose(0, 2, 1))
            self._map = self._maps[0].T
            self._offsets = np.ascontiguousarray(
                self.disturbances - np.einsum("kij,kj->ki", b_k, feedforward)[:count])
        self.error = np.zeros(3)
        self.time = 0.0

    @property
    def capacity(self) -> int:
        """Steps this plant can run (one disturbance each)."""
        return self._offsets.shape[0]

    def reset(self, initial_error: ArrayLike) -> FloatArray:
        self.error = np.ascontiguousarray(as_vector(initial_error, "initial error", 3))
        self.time = 0.0
        return self.error

    @property
    def pose(self) -> FloatArray:
        """The pose whose tracking error is the current error (for plots)."""
        return pose_from_error(self.model.reference.pose(self.time), self.error)

    def affine_steps(self, steps: int) -> tuple[FloatArray, FloatArray]:
        """(maps, offsets) of its next ``steps`` steps from step 0: e(k+1) = offsets[k] +
        maps[k].T [e(k); w(k)], maps (1 or steps, 5, 3) (one map on a circle), for a closed
        loop run elsewhere (the native step's); :meth:`ran` then records where it ended."""
        maps = (np.ascontiguousarray(self._map.T)[np.newaxis] if self._maps is None
                else self._maps[:steps])
        return maps, self._offsets[:steps]

    def ran(self, steps: int, error: FloatArray) -> None:
        """A closed loop run elsewhere took ``steps`` steps from the start and ended at
        ``error``."""
        self.error = error
        self.time = steps * self.model.ts

    def step(self, k: int, wheel_speeds: FloatArray) -> FloatArray:
        """The next error (a new array) after applying ``wheel_speeds`` during step k."""
        error = np.empty(3)
        affine_into(error, self._map if self._maps is None else self._maps[k].T,
                    self._offsets[k], self.error,
                    np.ascontiguousarray(wheel_speeds, dtype=np.float64))
        self.error = error
        self.time += self.model.ts
        return error


class NonlinearPlant:
    """The slipping robot, with slip [i_l, i_r] = ``slips[k]`` during step k.

    With ``actuator_lag`` tau > 0 the wheel speeds follow the command w_c as
    ``dw/dt = (w_c - w) / tau`` from the previous sample's speeds (the feedforward at
    reset); each sample is then :data:`LAG_SUBSTEPS` exact arcs, each at the exact mean
    wheel speed over its sub-interval, ``w_c + (w_0 - w_c) tau (e^{-t_0/tau} - e^{-t_1/tau})
    / (t_1 - t_0)``.

    ``slip_record`` holds the slip of each step run, ``wheel_speed_record`` the wheels'
    speed at the end of each step.
    """

    derived_pose = False

    def __init__(self, model: ErrorModel, slips: ArrayLike, actuator_lag: float = 0.0) -> None:
        self.model = model
        self.slips = np.asarray(slips, dtype=np.float64).reshape(-1, 2)
        lag = check_finite_scalar(actuator_lag, "actuator_lag")
        if lag < 0.0:
            raise ParameterError(f"actuator_lag must be >= 0 s, got {lag}")
        self.actuator_lag = lag
        self.pose = np.zeros(3)
        self.error = np.zeros(3)
        self.time = 0.0
        self.wheels = model.feedforward_along(0, 1)[0]
        self.slip_record: list[FloatArray] = []
        self.wheel_speed_record: list[FloatArray] = []

    @property
    def capacity(self) -> int:
        """Steps this plant can run (one slip each)."""
        return self.slips.shape[0]

    def reset(self, initial_error: ArrayLike, rolling: bool = True) -> FloatArray:
        """Place the robot at the pose whose error is ``initial_error`` at t = 0, its
        wheels at the feedforward (``rolling``) or at rest."""
        self.time = 0.0
        self.error = as_vector(initial_error, "initial error", 3)
        self.pose = pose_from_error(self.model.reference.pose(0.0), self.error)
        self.wheels = self.model.feedforward_along(0, 1)[0] if rolling else np.zeros(2)
        self.slip_record, self.wheel_speed_record = [], []
        return self.error

    def step(self, k: int, wheel_speeds: FloatArray) -> FloatArray:
        if k >= self.slips.shape[0]:
            raise ParameterError(
                f"step {k} is beyond the {self.slips.shape[0]} slips this plant was given; "
                "draw a slip sequence as long as the run")
        slip, ts, robot = self.slips[k], self.model.ts, self.model.robot
        if self.actuator_lag == 0.0:
            self.pose = robot.step(self.pose, wheel_speeds, ts, slip)
            self.wheels = np.asarray(wheel_speeds, dtype=np.float64).copy()
        else:
            command = np.asarray(wheel_speeds, dtype=np.float64)
            tau, h = self.actuator_lag, ts / LAG_SUBSTEPS
            start, pose = self.wheels - command, self.pose
            for j in range(LAG_SUBSTEPS):
                decay = math.exp(-j * h / tau) - math.exp(-(j + 1) * h / tau)
                mean = command + start * (tau * decay / h)
                v, omega = robot.body_velocity(mean, slip)
                pose = arc_step(pose, v, omega, h)
            self.pose = pose
            self.wheels = command + start * math.exp(-ts / tau)
        self.slip_record.append(slip)
        self.wheel_speed_record.append(self.wheels)
        self.time += ts
        self.error = tracking_error(self.pose, self.model.reference.pose(self.time))
        return self.error


class NoisyMeasurement:
    """A plant whose error is measured with Gaussian noise of standard deviation ``std``
    per component (seeded); ``error`` and ``pose`` stay the true ones, for the record."""

    def __init__(self, plant: LinearPlant | NonlinearPlant, std: ArrayLike, seed: int) -> None:
        self.plant = plant
        self.std = as_vector(std, "measurement_noise", 3)
        if np.any(self.std < 0.0):
            raise ParameterError(f"measurement_noise must be >= 0, got {self.std.tolist()}")
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self.derived_pose = getattr(plant, "derived_pose", False)

    def __getattr__(self, name: str) -> object:  # model, slip_record, time, ...
        return getattr(self.plant, name)

    @property
    def pose(self) -> FloatArray:
        return self.plant.pose

    @property
    def error(self) -> FloatArray:
        return self.plant.error

    def _measure(self, error: FloatArray) -> FloatArray:
        return error + self.std * self._rng.standard_normal(3)

    def reset(self, initial_error: ArrayLike) -> FloatArray:
        self._rng = np.random.default_rng(self.seed)
        return self._measure(self.plant.reset(initial_error))

    def step(self, k: int, wheel_speeds: FloatArray) -> FloatArray:
        return self._measure(self.plant.step(k, wheel_speeds))
