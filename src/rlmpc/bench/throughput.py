"""Closed-loop throughput: robust LMPC on the linear plant, plant and recording included."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..control.robust import RobustLMPC
from ..model.plant import LinearPlant, draw_disturbances
from ..model.problem import TrackingProblem
from ..studies.simulation import simulate

__all__ = ["throughput"]


def throughput(problem: TrackingProblem, steps: int, seed: int) -> dict[str, Any]:
    """Closed-loop robust LMPC on the linear plant, plant and recording included."""
    controller = RobustLMPC(problem)
    facets = controller.tube.z.facets()
    _ = controller.tube.z.gauge_table  # the polar graph the gauge climbs, built once like the facets
    e0 = np.array([-0.10, -0.20, -0.20])
    rates: dict[bool, list[float]] = {True: [], False: []}
    for repeat in range(3):
        for analysed in (True, False):
            plant = LinearPlant(problem.model, draw_disturbances(problem.disturbance, steps,
                                                                 seed + repeat))
            start = time.perf_counter()
            result = simulate(controller, plant, problem, e0, steps,
                              tube=(controller.tube.z, facets) if analysed else None)
            rates[analysed].append(steps / (time.perf_counter() - start))
            if result.tube_exits or result.violations or result.qp_failures:
                raise RuntimeError("the throughput run left the tube or failed a QP")
    return {"steps": steps, "runs": 3,
            "steps_per_s_median": float(np.median(rates[True])),
            "steps_per_s_best": float(np.max(rates[True])),
            "steps_per_s_median_without_tube_gauge": float(np.median(rates[False])),
            "note": "plant, per-step record and (unless 'without') the tube gauge of every "
                    "sample against the 8,010 facets of Z (by climbing the polar polytope, "
                    "rlmpc.sets.gauge_table; the table built before timing)"}
