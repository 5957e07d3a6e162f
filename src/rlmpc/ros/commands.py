"""What the path tracker answers: its state and one command with what produced it.

A :class:`TrackerCommand` carries the wheel speeds and the twist they give without slip, the
:class:`TrackerState`, and, when a controller stepped, its QP status, plan source,
saturation, re-anchoring, the tube gauge (robust controllers), the slip estimate, the mode
(:mod:`rlmpc.ros.rest`) and the run's report (:class:`~rlmpc.ros.scaling.RunReport`);
:meth:`TrackerCommand.status` is the status topic's JSON-ready fields.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from .._checks import FloatArray
from ..control.qp import QPStatus
from ..control.step import ControlStep, PlanSource
from ..sets.zonotope import Zonotope

__all__ = ["REPORT_KEYS", "STOPPED", "TrackerCommand", "TrackerState"]


class TrackerState(str, enum.Enum):
    """What the node is doing; the value is what the status topic says."""

    NO_PATH = "no_path"  # no path yet (or the last one is done): zero command
    WAITING = "waiting"  # a timed path starts later: zero command until then
    TRACKING = "tracking"
    PATH_COMPLETE = "path_complete"  # the path has ended: the stop ramp, then zero
    STALE_ODOMETRY = "stale_odometry"  # odometry older than two samples: stop ramp
    EMERGENCY_STOP = "emergency_stop"  # PathTracker.emergency_stop: zero, the path dropped
    # a status only, never the tracker's state: an odometry stamp refused, nothing changed
    BAD_STAMP = "bad_stamp"


STOPPED = (TrackerState.PATH_COMPLETE, TrackerState.EMERGENCY_STOP)  # kept with no path
REPORT_KEYS = ("completed", "progress", "time_ratio", "speed_scale", "speed_scale_min",
                "speed_scale_mean", "contour_error", "contour_error_max", "contour_error_rms")


@dataclass(frozen=True, eq=False)
class TrackerCommand:
    """One command and what produced it.

    Attributes:
        wheel_speeds: [w_l, w_r], rad/s (zeros when not tracking).
        speed, turn_rate: the twist of those wheel speeds without slip, m/s and rad/s.
        state: what the tracker is doing.
        sample: the sample of the path this command is for (None when not tracking).
        step: the controller's step (None when not tracking).
        deviation: e - e_bar before the step, and tube: Z (robust controllers; else None):
            :attr:`tube_gauge` is computed from them when read, after the command is out.
        slip_estimate: [i_l, i_r] the step used, when slip is estimated.
        dropped: samples skipped before this step (odometry that did not arrive).
        message: a line for the status (why not tracking, a rejected path, ...).
        mode: "tube" (the controller stepped, certified on the model with d in D), "ramp"
            (a start or end ramp's guarded feedforward, not certified), "low" (the
            low-speed mode below the envelope, guarded, not certified:
            :mod:`rlmpc.ros.low_speed`) or None (:mod:`rlmpc.ros.rest`).
        report: progress, contour error, speed scale, time ratio and completion of the
            tracked path (:class:`~rlmpc.ros.scaling.RunReport`), or None.
    """

    wheel_speeds: FloatArray
    speed: float
    turn_rate: float
    state: TrackerState
    sample: int | None = None
    step: ControlStep | None = None
    deviation: FloatArray | None = None
    tube: Zonotope | None = None
    slip_estimate: FloatArray | None = None
    dropped: int = 0
    message: str = ""
    mode: str | None = None
    report: dict[str, object] | None = None

    @property
    def tube_gauge(self) -> float | None:
        """The gauge of e - e_bar in Z before the step (<= 1 inside), robust controllers."""
        if self.tube is None or self.deviation is None:
            return None
        return float(self.tube.gauge(self.deviation))

    def status(self) -> dict[str, object]:
        """The status topic's fields (JSON-ready)."""
        step = self.step
        return {
            "state": self.state.value,
            "sample": self.sample,
            "qp_status": None if step is None else QPStatus(step.status).name.lower(),
            "plan_source": None if step is None else PlanSource(step.source).name.lower(),
            "saturated": None if step is None else bool(step.saturated),
            "recovered": None if step is None else bool(step.recovered),
            "tube_gauge": self.tube_gauge,
            "slip_estimate": None if self.slip_estimate is None
            else [float(v) for v in self.slip_estimate],
            "dropped": self.dropped,
            "wheel_speeds": [float(v) for v in self.wheel_speeds],
            "message": self.message,
            "mode": self.mode,
        } | {key: None for key in REPORT_KEYS} | (self.report or {})
