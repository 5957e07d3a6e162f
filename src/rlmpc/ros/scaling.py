"""The tracker's side of time scaling: the slowed reference and what a run reports.

:func:`slowed` re-times the rest of an untimed path from a progress s_k and speed v_k at
the speed cap ``max(sigma v_hat, v_min)`` of :mod:`rlmpc.control.time_scaling`. The
tracker starts it where the robot is (:func:`rejoined`): at the robot's progress s_r
(:class:`~rlmpc.model.progress.PathProgress`) one sample ahead at its measured speed v_m,

.. math:: s_k = s_r + T_s v_m, \\qquad v_k = \\min(v_m, v_{ref}(k+1)),

so the lag the robot built up while the floor could not deliver is dropped, not chased:
chasing it (the reference's own progress and speed) asks the wheels for more than the
reference's speed exactly where traction has run out, and a sliding wheel has no lateral
grip (:mod:`rlmpc.robots.mujoco_robot`). The controller is reset there from the measured
error, as on a new path, so on the error model with d in D the certificate holds from
there on. The cap is approached, not jumped to: point by point

.. math:: c_i = \\max\\big(\\max(\\sigma \\hat v, v_{min}),\\
                           \\sqrt{\\max(v_k^2 - 2 a_d (s_i - s_k), 0)}\\big),
          \\qquad a_d = a_{path},

so the profile decelerates from v_k at the path acceleration (the profile's own passes
keep the wheel acceleration share), and accelerates back, when sigma rises, within the
same limits. The slowed reference ends at rest, as the path did.

:class:`RunReport` is what a tracked untimed path reports with every command
(``TrackerCommand.status()``): ``progress`` (the robot's share of the path's length,
:class:`~rlmpc.model.progress.PathProgress`), ``contour_error`` (m, now; and its max and
RMS so far), ``speed_scale`` (sigma now; its min and mean so far), ``time_ratio`` (the time
since the path was adopted over its nominal duration) and ``completed``: the path's end
reached, the robot's progress within :data:`COMPLETION_DISTANCE` of the path's length and
the robot within it of the last point (a closed path ends where it starts), whatever the
clock says.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .._checks import FloatArray
from ..control.following_design import SLIP_SPEED
from ..control.time_scaling import SpeedScaleLaw, rejoin_point, slip_delivered
from ..model.paths import PathGeometry, time_geometry
from ..model.profile import SpeedLimits
from ..model.progress import PathProgress
from ..model.reference import SpeedEnvelope
from ..model.trajectory import Trajectory
from ..studies.scenario_value import Scenario

__all__ = ["CHORD_MARGIN", "COMPLETION_DISTANCE", "PROFILE_INSET", "RunReport",
           "delivered_slip", "inside_envelope", "measured_speed", "rejoined", "robot_slip_bound",
           "scenario_law", "slowed"]

COMPLETION_DISTANCE = 0.1  # m: a robot this close to a path's last point has completed it
PROFILE_INSET = 0.98  # an untimed path's profile keeps this fraction inside the envelope
CHORD_MARGIN = 0.01  # slip: above the slip interval's edge, for the odometry's chord


def robot_slip_bound(scenario: Scenario) -> float:
    """The delivered slip the robot's own slip interval rules out: the largest nominal
    wheel slip plus the spread D is built for, plus :data:`CHORD_MARGIN`,

    .. math:: \\imath_b = \\max(i_{l,0}, i_{r,0}) + \\Delta i + 0.01 .

    A robot whose wheels slip within the interval delivers at most max(i_0) + Delta i
    (with both wheels turning forwards the delivered slip is the wheels' slips weighted
    by their speeds); the odometry's chord
    of a sample's arc is shorter than the arc by (omega Ts)^2 / 24 of it (2.7e-4 at
    0.4 rad/s and 0.2 s), which the margin covers."""
    return max(float(s) for s in scenario.nominal_slip) + float(scenario.slip_spread) \
        + CHORD_MARGIN


def scenario_law(scenario: Scenario) -> SpeedScaleLaw:
    """The time-scaling law of the scenario's ``[following]`` keys: ``sigma_min``, the lag
    bound ``lag`` (None: off) and the slip bound ``slip``; without one, on a robot plant
    (nonlinear, MuJoCo) the bound of the robot's own slip interval
    (:func:`robot_slip_bound`), on the linear plant (the error model: no wheels to slip)
    none. The law's defaults for the rest."""
    slip = scenario.scaling_slip
    if slip is None and scenario.plant != "linear":
        slip = robot_slip_bound(scenario)
    return SpeedScaleLaw(sigma_min=scenario.sigma_min, lag=scenario.scaling_lag, slip=slip)


def inside_envelope(limits: SpeedLimits, envelope: SpeedEnvelope) -> SpeedLimits:
    """The profile's limits with their speed and turn-rate caps inside ``envelope`` by
    :data:`PROFILE_INSET`: ``v_min >= v_low / inset``, ``v_hat <= inset v_high`` and
    ``|omega| <= inset min(|omega_low|, |omega_high|)``; ``limits`` as they are when no
    untimed path fits (the tracker's prepare says so)."""
    (v_low, v_high), (w_low, w_high) = envelope.speed, envelope.turn_rate
    turn_cap = PROFILE_INSET * min(abs(w_low), abs(w_high)) if w_low < 0.0 < w_high else 0.0
    max_speed = PROFILE_INSET * v_high
    min_speed = max(limits.min_speed, v_low / PROFILE_INSET)
    if turn_cap <= 0.0 or not min_speed < max_speed:
        return limits
    if limits.max_speed is not None:
        max_speed = min(max_speed, limits.max_speed)
    if limits.max_turn_rate is not None:
        turn_cap = min(turn_cap, limits.max_turn_rate)
    return replace(limits, min_speed=min_speed, max_speed=max(max_speed, min_speed),
                   max_turn_rate=turn_cap, start_speed=None, end_speed=None)


def measured_speed(previous: tuple[FloatArray, float] | None, pose: FloatArray,
                   time: float) -> float:
    """The robot's speed over the last sample (m/s) from the odometry ``previous`` =
    (pose, time) and ``pose`` at ``time``: the distance between them over the time; 0
    without a previous one or with no time between them."""
    if previous is None or not time > previous[1]:
        return 0.0
    return float(np.hypot(*(pose[:2] - previous[0][:2]))) / (time - previous[1])


def delivered_slip(previous: tuple[FloatArray, float] | None, pose: FloatArray, time: float,
                   sent: FloatArray, wheel_radius: float, ts: float) -> float | None:
    """The slip the floor delivered over the last sample, from the odometry ``previous`` =
    (pose, time), ``pose`` at ``time`` and the wheel speeds ``sent`` over that sample
    (rad/s, wheel radius r in m):

    .. math:: \\hat\\imath = 1 - \\frac{v_m}{r (w_l + w_r) / 2},

    v_m from :func:`measured_speed`. It reads the commanded wheel speeds, not the wheels'
    own, so a wheel that cannot reach its command (a torque limit) counts as slip: what
    matters is what the command delivers. None unless ``previous`` is one sample ``ts``
    back (within 1 %) and the commanded rolling speed is at least :data:`SLIP_SPEED`."""
    if previous is None or abs(time - previous[1] - ts) > 0.01 * ts:
        return None
    return slip_delivered(measured_speed(previous, pose, time), (float(sent[0]),
                          float(sent[1])), wheel_radius, SLIP_SPEED)


def rejoined(report: RunReport, measured: float, speed: float, ts: float
             ) -> tuple[float, float]:
    """(s_k m, v_k m/s): where and how fast a slowed reference starts (module docstring),
    from the robot's progress in ``report`` (its last observation), its ``measured``
    speed and the reference's ``speed`` at the next sample (m/s), over a sample ``ts`` (s).
    Invariant: 0 <= v_k <= speed, and s_k >= the robot's progress."""
    return rejoin_point(report.distance, measured, speed, ts)


def slowed(geometry: PathGeometry, start: float, speed: float, ts: float,
           limits: SpeedLimits, sigma: float) -> tuple[Trajectory, FloatArray]:
    """(the rest of the path from arc length ``start`` at ``speed`` (m/s), re-timed at the
    scale ``sigma``, to rest; the arc length of each of its samples) (module docstring).

    Raises:
        PathError, ParameterError: the rest cannot be timed (too short, or past its end).
    """
    top = limits.max_speed if limits.max_speed is not None else float(speed)
    cap = max(sigma * top, limits.min_speed)
    first = min(int(start / geometry.ds + 1e-9), geometry.s_grid.size - 2)
    along = geometry.s_grid[first:] - geometry.s_grid[first]
    braking = np.sqrt(np.maximum(speed * speed - 2.0 * limits.max_acceleration * along, 0.0))
    caps = np.maximum(cap, braking)
    begin = min(max(float(speed), 0.0), float(caps[0]))
    if limits.max_speed is not None:
        begin = min(begin, limits.max_speed)
    return time_geometry(geometry, ts, replace(limits, start_speed=begin, end_speed=0.0),
                         float(geometry.s_grid[first]), caps, name="path")


class RunReport:
    """What a tracked untimed path reports (module docstring); one per adopted path."""

    def __init__(self, nominal: Trajectory, adopted_at: float, first_sample: int) -> None:
        self._progress = PathProgress(nominal)
        self._end = nominal.poses[-1, :2].copy()
        self._start = adopted_at
        self._nominal = max(nominal.steps - first_sample, 1) * nominal.ts
        self._squares = 0.0
        self._largest = 0.0
        self._scales: list[float] = []
        self.completed = False

    @property
    def distance(self) -> float:
        """The robot's progress along the path at the last observation, m."""
        return self._progress.progress

    def observe(self, pose: FloatArray, time: float, sigma: float, ended: bool
                ) -> dict[str, object]:
        """The report's fields after odometry ``pose`` at ``time`` under scale ``sigma``;
        ``ended``: the reference has reached the path's end."""
        progress, contour = self._progress.locate(pose)
        self._squares += contour * contour
        self._largest = max(self._largest, contour)
        self._scales.append(float(sigma))
        near = float(np.hypot(*(np.asarray(pose[:2], dtype=np.float64) - self._end)))
        covered = progress >= self._progress.length - COMPLETION_DISTANCE
        self.completed = self.completed or (ended and covered and near <= COMPLETION_DISTANCE)
        count = len(self._scales)
        return {
            "completed": self.completed,
            "progress": min(progress / self._progress.length, 1.0),
            "time_ratio": (time - self._start) / self._nominal,
            "speed_scale": float(sigma),
            "speed_scale_min": min(self._scales),
            "speed_scale_mean": math.fsum(self._scales) / count,
            "contour_error": contour,
            "contour_error_max": self._largest,
            "contour_error_rms": math.sqrt(self._squares / count),
        }
