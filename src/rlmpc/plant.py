"""Plants the controllers are closed around.

- :class:`LinearPlant`: the paper's Eq. (8) model, ``e+ = A e + B u + d`` with a drawn
  disturbance sequence in D; the guarantee of the tube holds exactly here.
- :class:`NonlinearPlant`: the robot of :mod:`rlmpc.robot`, stepped exactly (circular arcs)
  with a drawn slip sequence; linearisation error and slip acting on the total wheel speed
  make a disturbance that need not lie in D, so tube exits are measured.

Realisations are drawn up front so that several controllers see the same sequence.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._checks import FloatArray, as_vector
from .affine import affine_into
from .error_model import ErrorModel, pose_from_error, tracking_error
from .errors import ParameterError
from .zonotope import Zonotope

__all__ = ["LinearPlant", "NonlinearPlant", "draw_disturbances", "draw_slips"]


def draw_disturbances(d: Zonotope, steps: int, seed: int, vertices: bool = False) -> FloatArray:
    """(steps, 3) disturbances in D: uniform in its generator cube, or at its vertices."""
    return d.sample(np.random.default_rng(seed), steps, vertices)


def draw_slips(nominal: ArrayLike, spread: ArrayLike, steps: int, seed: int) -> FloatArray:
    """(steps, 2) slips drawn uniformly and independently in [nominal - spread, nominal + spread]."""
    centre = as_vector(nominal, "nominal slip", 2)
    width = as_vector(spread, "slip_spread", 2)
    if np.any(width < 0.0) or np.any(centre - width < 0.0) or np.any(centre + width >= 1.0):
        raise ParameterError(
            f"slip interval {centre.tolist()} +- {width.tolist()} must lie in [0, 1); "
            "reduce slip_spread"
        )
    return np.random.default_rng(seed).uniform(centre - width, centre + width, size=(steps, 2))


class LinearPlant:
    """``e(k+1) = A e(k) + B (w(k) - w_ff) + d(k)`` with d(k) = ``disturbances[k]``.

    Its pose is derived from the error and the reference (``derived_pose``), so a
    simulation can compute all poses after the run.
    """

    derived_pose = True

    def __init__(self, model: ErrorModel, disturbances: ArrayLike) -> None:
        self.model = model
        self.disturbances = np.asarray(disturbances, dtype=np.float64).reshape(-1, 3)
        a, b = model.matrices
        # e+ = [A B] [e; w] + (d(k) - B w_ff): one affine map per step
        self._map = np.asfortranarray(np.hstack([a, b]))
        self._offsets = np.ascontiguousarray(self.disturbances - b @ model.feedforward)
        self.error = np.zeros(3)
        self.time = 0.0

    def reset(self, initial_error: ArrayLike) -> FloatArray:
        self.error = np.ascontiguousarray(as_vector(initial_error, "initial error", 3))
        self.time = 0.0
        return self.error

    @property
    def pose(self) -> FloatArray:
        """The pose whose tracking error is the current error (for plots)."""
        return pose_from_error(self.model.reference.pose(self.time), self.error)

    def step(self, k: int, wheel_speeds: FloatArray) -> FloatArray:
        """The next error (a new array) after applying ``wheel_speeds`` during step k."""
        error = np.empty(3)
        affine_into(error, self._map, self._offsets[k], self.error,
                    np.ascontiguousarray(wheel_speeds, dtype=np.float64))
        self.error = error
        self.time += self.model.ts
        return error


class NonlinearPlant:
    """The slipping robot, with slip [i_l, i_r] = ``slips[k]`` during step k."""

    derived_pose = False

    def __init__(self, model: ErrorModel, slips: ArrayLike) -> None:
        self.model = model
        self.slips = np.asarray(slips, dtype=np.float64).reshape(-1, 2)
        self.pose = np.zeros(3)
        self.error = np.zeros(3)
        self.time = 0.0

    def reset(self, initial_error: ArrayLike) -> FloatArray:
        self.time = 0.0
        self.error = as_vector(initial_error, "initial error", 3)
        self.pose = pose_from_error(self.model.reference.pose(0.0), self.error)
        return self.error

    def step(self, k: int, wheel_speeds: FloatArray) -> FloatArray:
        self.pose = self.model.robot.step(self.pose, wheel_speeds, self.model.ts, self.slips[k])
        self.time += self.model.ts
        self.error = tracking_error(self.pose, self.model.reference.pose(self.time))
        return self.error
