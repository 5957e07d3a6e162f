"""A drive's path table: what the host sends the device's mode machine for one drive.

One row per point of the drive's arc-length grid s_i = i ds (``points`` rows,
L = (points - 1) ds): ``[x_i, y_i, theta_i, kappa_i, v_i]`` (m, m, rad unwrapped, 1/m,
m/s), v_i the nominal profile from rest to rest (:func:`~rlmpc.model.profile.speed_profile`
within the tracker's limits). A value at s between grid points is linear between its
neighbours (:func:`table_value`). The host may send it in windows (rows ``first ..
first + count - 1``): the device reads only the rows around its progress and its preview
(:mod:`rlmpc.control.following_step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .._checks import FloatArray
from ..model.paths import PathGeometry
from ..model.profile import SpeedLimits, speed_profile

__all__ = ["TABLE_WIDTH", "PathTable", "drive_table", "table_value"]

TABLE_WIDTH = 5  # numbers per row: [x, y, theta, kappa, v_nominal]
X, Y, THETA, KAPPA, SPEED = range(TABLE_WIDTH)


@dataclass(frozen=True)
class PathTable:
    """A window of a drive's path table (module docstring): ``rows`` (count x 5) are grid
    points ``first .. first + count - 1`` of a grid of ``points`` rows ``ds`` m apart."""

    rows: FloatArray
    first: int
    points: int
    ds: float

    @property
    def length(self) -> float:
        """L = (points - 1) ds, m."""
        return (self.points - 1) * self.ds


def table_value(table: PathTable, s: float, column: int) -> float | None:
    """The table's ``column`` at arc length s, linear between grid points (None: the rows
    needed are outside the window; ValueError: they are not finite)."""
    u = s / table.ds
    i = min(max(int(u), 0), table.points - 2)
    t = u - i
    j = i - table.first
    if j < 0 or j + 1 >= table.rows.shape[0]:
        return None
    a, b = float(table.rows[j, column]), float(table.rows[j + 1, column])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"the path table's rows {i} and {i + 1} must be finite numbers")
    return a + t * (b - a)


def drive_table(geometry: PathGeometry, limits: SpeedLimits) -> PathTable:
    """The whole table of a drive along ``geometry`` (an open path) from rest to rest within
    ``limits`` (module docstring). Raises PathError where the profile cannot be timed."""
    profile = speed_profile(geometry.kappa, geometry.ds,
                            replace(limits, start_speed=0.0, end_speed=0.0), False)
    positions = geometry.spline(geometry.u_grid)
    rows = np.column_stack([positions, geometry.heading, geometry.kappa, profile])
    rows.setflags(write=False)
    return PathTable(rows, 0, rows.shape[0], float(geometry.ds))
