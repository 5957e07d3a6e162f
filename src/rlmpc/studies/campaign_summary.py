"""The summary of a campaign: counts, totals and worst-case-first percentiles over its runs.

:func:`summary` is the content of ``summary.json``: per controller (and per grid point in a
grid campaign) the totals of the counts, the worst run, and the max, p99, p95 and median of
each metric over the runs. The per-sample error envelopes of the parts are merged into one
per controller for the figures (:func:`_merged_envelope`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._checks import FloatArray
from . import build
from .campaign_rows import _COMPONENTS
from .campaign_spec import CampaignSpec
from .scenario_value import Scenario

__all__ = ["summary"]

_METRICS = ("max_tube_gauge", "tube_exits", "rms_ex_m", "rms_ey_m", "rms_etheta_rad",
            "max_abs_ex_m", "max_abs_ey_m", "max_abs_etheta_rad", "abs_final_ex_m",
            "abs_final_ey_m", "abs_final_etheta_rad", "step_time_median_s", "step_time_max_s",
            "max_wheel_speed", "saturated", "recoveries", "plant_slip_mean_l", "plant_slip_mean_r",
            "slip_estimate_rms_error_l", "slip_estimate_rms_error_r")


def _steps_summary(scenario: Scenario, points: list[dict[str, Any]]) -> int | list[int]:
    """Samples per run: one number, or one per grid point when the grid moves the reference
    (paths of different lengths)."""
    steps = [build.run_steps(scenario.at(point)) for point in points]
    return steps[0] if len(set(steps)) == 1 else steps


def _statistics(columns: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, Any]:
    exits = columns["tube_exits"][mask]
    samples = columns["samples"][mask]
    out: dict[str, Any] = {
        "rows": int(mask.sum()),
        "totals": {
            "tube_exits": int(exits.sum()),
            "runs_with_tube_exits": int(np.sum(exits > 0)),
            "share_of_samples_outside_tube": float(exits.sum() / samples.sum()),
            "violations": int(columns["violations"][mask].sum()),
            "qp_failures": int(columns["qp_failures"][mask].sum()),
            "fallbacks": int(columns["fallbacks"][mask].sum()),
            "saturated": int(columns["saturated"][mask].sum()),
            "recoveries": int(columns["recoveries"][mask].sum()),
        },
        "worst_run": {
            "max_tube_gauge": int(columns["run"][mask][np.argmax(
                columns["max_tube_gauge"][mask])]),
        },
    }
    metrics = {}
    for metric in _METRICS:
        values = columns[metric][mask].astype(np.float64)
        values = values[np.isfinite(values)]  # a slip column is NaN where nothing is known
        if not values.size:
            continue
        metrics[metric] = {"max": float(values.max()),
                           "p99": float(np.percentile(values, 99)),
                           "p95": float(np.percentile(values, 95)),
                           "median": float(np.median(values))}
    out["metrics"] = metrics
    return out


def summary(spec: CampaignSpec, store: dict[str, list[Any]], halfwidths: list[FloatArray],
            elapsed: float, chunks_run: int, chunks: int) -> dict[str, Any]:
    """The content of summary.json: counts, totals and worst-case-first percentiles."""
    columns = {key: np.asarray(values) for key, values in store.items()}
    for c in _COMPONENTS:
        columns[f"abs_final_{c}"] = np.abs(columns[f"final_{c}"])
    names = columns["controller"]
    points = spec.points()
    scenario = spec.scenario
    content: dict[str, Any] = {
        "units": {"errors": "m, m, rad", "step_time": "s",
                  "percentiles": "max, p99, p95, median over runs"},
        "campaign": {
            "runs_per_point": spec.runs, "points": len(points), "rows": int(names.size),
            "controllers": list(spec.controllers), "seed": spec.campaign_seed,
            "plant": scenario.plant, "steps": _steps_summary(scenario, points),
            "disturbance": scenario.disturbance, "disturbance_set": scenario.disturbance_set,
            "chunks": chunks, "chunks_run_by_last_call": chunks_run,
            "wall_time_of_last_call_s": elapsed, "workers_note":
                "per-run figures do not depend on the executor; timing columns do",
        },
        "tube": [{"point": p, "params": point, "halfwidths": h.tolist()}
                 for p, (point, h) in enumerate(zip(points, halfwidths))],
        "controllers": {name: _statistics(columns, names == name) for name in spec.controllers},
    }
    if len(points) > 1:
        content["points"] = [
            {"point": p, "params": point,
             "controllers": {name: _statistics(columns, (names == name)
                                               & (columns["point"] == p))
                             for name in spec.controllers}}
            for p, point in enumerate(points)]
    return content


def _merged_envelope(first: list[FloatArray], second: list[FloatArray]) -> list[FloatArray]:
    """The min-max envelope of two, sample by sample; grid points whose references differ
    in length (paths of a grid) overlap on their common samples and the longer one goes on
    alone (NaN-padding, ignored by fmin and fmax)."""
    length = max(first[0].shape[0], second[0].shape[0])

    def padded(array: FloatArray) -> FloatArray:
        out = np.full((length, array.shape[1]), np.nan)
        out[:array.shape[0]] = array
        return out

    a, b = [padded(x) for x in first], [padded(x) for x in second]
    return [np.fmin(a[0], b[0]), np.fmax(a[1], b[1]), np.fmin(a[2], b[2]), np.fmax(a[3], b[3])]
