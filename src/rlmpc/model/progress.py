"""How far along a path the robot is, and how far from it: progress and contour error.

The path is the polyline through a trajectory's arcs sampled :data:`DENSITY` times a sample
(at most 1 mm from the arcs for |omega| Ts <= 0.4 rad at 0.6 m/s), with cumulative arc
length ``s_j``. For a position p the robot's progress is the arc length of the nearest
point of the polyline, searched **locally**: within ``[s_prev - BACK, s_prev + AHEAD]`` of
the previous progress, so a path that crosses itself (a figure-eight) is not jumped across;
the contour error is that point's distance to p,

.. math:: c(p) = \\min_{s \\in [s_{prev} - b,\\ s_{prev} + a]} \\| p - \\gamma(s) \\|.

``progress / length`` is the fraction of the path covered; a robot that stays within
``AHEAD`` of its last progress each call is tracked exactly (a sample moves it at most
``v_max Ts``, far below it).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._checks import as_vector, show
from ..errors import ParameterError
from .trajectory import Trajectory

__all__ = ["AHEAD", "BACK", "DENSITY", "PathProgress"]

DENSITY = 10  # polyline points per sample
AHEAD = 2.0  # m searched ahead of the previous progress
BACK = 0.5  # m searched behind it


class PathProgress:
    """Progress and contour error along ``trajectory`` (module docstring).

    Attributes:
        length: the path's arc length, m.
        progress: the last progress located, m (0 at construction).
    """

    def __init__(self, trajectory: Trajectory) -> None:
        if not isinstance(trajectory, Trajectory):
            raise ParameterError(f"trajectory must be a Trajectory, got {show(trajectory)}")
        n = trajectory.steps * DENSITY
        points = trajectory.pose(np.linspace(0.0, trajectory.duration, n + 1))[:, :2]
        points[::DENSITY] = trajectory.poses[:, :2]  # the samples themselves, exactly
        self._points = points
        chords = np.hypot(*np.diff(points, axis=0).T)
        self._arc = np.concatenate(([0.0], np.cumsum(chords)))
        self.length = float(self._arc[-1])
        self.progress = 0.0

    def locate(self, position: ArrayLike) -> tuple[float, float]:
        """(progress s in m, contour error in m) of ``position`` [x, y] (or a pose), searched
        near the previous progress; the progress is kept for the next call."""
        p = as_vector(np.asarray(position, dtype=np.float64).reshape(-1)[:2], "position", 2)
        lo = int(np.searchsorted(self._arc, self.progress - BACK, side="left"))
        hi = int(np.searchsorted(self._arc, self.progress + AHEAD, side="right"))
        lo, hi = max(0, lo - 1), min(self._arc.size - 1, max(hi, lo + 1))
        a, b = self._points[lo:hi], self._points[lo + 1:hi + 1]
        d = b - a
        squared = np.einsum("ij,ij->i", d, d)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.clip(np.where(squared > 0.0, np.einsum("ij,ij->i", p - a, d) / squared,
                                 0.0), 0.0, 1.0)
        nearest = a + t[:, None] * d
        distance = np.hypot(*(p - nearest).T)
        j = int(np.argmin(distance))
        arc = self._arc[lo + j] + t[j] * (self._arc[lo + j + 1] - self._arc[lo + j])
        self.progress = float(arc)
        return self.progress, float(distance[j])
