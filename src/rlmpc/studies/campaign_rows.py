"""What a campaign records of one closed-loop run: its row of figures and its trace.

A row holds the run's error figures (RMS, largest magnitude and final value of each
component), its counts (constraint violations, tube exits, QP failures, fallbacks,
saturated samples, recoveries), its tube gauge, wheel speed, slip figures and step times;
a trace holds the run step by step (errors, nominal errors, poses, reference poses, wheel
speeds, statuses, tube gauge, step time).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._checks import FloatArray
from .simulation import ClosedLoopResult

__all__ = ["TIMING_COLUMNS"]

TIMING_COLUMNS = ("step_time_median_s", "step_time_max_s")  # differ between executions
_COMPONENTS = ("ex_m", "ey_m", "etheta_rad")


def _row_metrics(result: ClosedLoopResult) -> dict[str, Any]:
    """The per-run figures of a campaign row."""
    e = result.error
    row: dict[str, Any] = {}
    for name, values in (("rms", np.sqrt(np.mean(e**2, axis=0))),
                         ("max_abs", np.max(np.abs(e), axis=0)), ("final", e[-1])):
        row.update({f"{name}_{c}": float(v) for c, v in zip(_COMPONENTS, values)})
    row.update({
        "violations": result.violations,
        "tube_exits": result.tube_exits,
        "samples": int(e.shape[0]),
        "max_tube_gauge": result.max_tube_gauge,
        "qp_failures": result.qp_failures,
        "fallbacks": result.fallbacks,
        "max_wheel_speed": result.max_wheel_speed,
        "saturated": result.saturated_samples,
        "recoveries": result.recoveries,
        "step_time_median_s": float(np.median(result.step_time)),
        "step_time_max_s": float(np.max(result.step_time)),
    })
    for name, values in result.slip_figures().items():  # NaN where unknown
        row[f"{name}_l"], row[f"{name}_r"] = (float(v) for v in values)
    return row


def _trace(run: int, name: str, result: ClosedLoopResult, nominal: FloatArray,
           ts: float) -> dict[str, Any]:
    steps = result.steps
    pad = np.full((1, 2), np.nan)
    wheels = np.vstack([result.wheel_speeds, pad])
    columns: dict[str, Any] = {
        "run": np.full(steps + 1, run), "controller": [name] * (steps + 1),
        "k": np.arange(steps + 1), "t_s": ts * np.arange(steps + 1),
    }
    for i, c in enumerate(_COMPONENTS):
        columns[f"e_{c}"] = result.error[:, i]
        columns[f"ebar_{c}"] = nominal[:, i]
    # the pose and the reference pose, so that any path can be drawn from a trace
    for i, c in enumerate(("x_m", "y_m", "theta_rad")):
        columns[f"pose_{c}"] = result.pose[:, i]
        columns[f"reference_{c}"] = result.reference[:, i]
    columns["w_l_rad_s"], columns["w_r_rad_s"] = wheels[:, 0], wheels[:, 1]
    columns["status"] = np.append(result.status, -1).astype(np.int8)
    columns["source"] = np.append(result.source, -1).astype(np.int8)
    columns["tube_gauge"] = result.tube_gauge
    for name in ("saturated", "recovered"):  # per step; the last sample has no step
        flags = getattr(result, name)
        columns[name] = np.append(flags if flags is not None else np.zeros(steps, bool), False)
    columns["step_time_s"] = np.append(result.step_time, np.nan)
    return columns
