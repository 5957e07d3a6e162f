"""The offline design's wall time: on the circle (LQR, tube, condensing) and on a sampled
trajectory (the envelope tube, one window, the whole construction)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..control.controller import untightened_follower
from ..control.envelope import design_envelope_tube
from ..control.fallback import plan_follower
from ..control.laguerre import LaguerreBasis
from ..control.lqr import LinearQuadraticRegulator
from ..control.qp import CondensedQP, TimeVaryingQP, condense
from ..control.robust import RobustLMPC, design_tube
from ..model.problem import TrackingProblem
from ..sets import facet_normals
from ..sets.mrpi import minimal_rpi_approximation
from ..sets.tube import TubeMembership
from ..sets.zonotope import Zonotope, facet_rows
from .scenarios import reference_samples

__all__ = ["design_times", "envelope_design_times", "median_time"]


def median_time(function: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def design_times(problem: TrackingProblem, repeats: int) -> dict[str, float]:
    """Median wall time of the offline design and of its parts, in ms.

    The parts are the calls ``RobustLMPC(problem)`` makes, each timed alone on the same
    inputs: the LQR (DARE and its checks), the tube (mRPI with its certificate and the
    tightening; ``mrpi_ms`` the mRPI alone), the condensing alone and with a DAQP model
    (``condensing_ms``: one ``CondensedQP``), the two plan followers (four QPs and their DAQP
    models), Z's facet pairs for the exact gauge (``facet_normals_ms``: their unit normals
    alone, by the C kernel where it was built), the tube-membership test, the design value
    (every field checked against the layout; it includes Z's gauge directions) and the C
    step built from it. Every part makes
    its objects afresh (nothing computed once for a design is reused by the next), so each is
    what a re-design with another slip pays for it.
    """
    basis = LaguerreBasis()
    a, b = problem.model.matrices
    controller = RobustLMPC(problem)  # imports and caches outside the timing
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    tube = design_tube(problem, lqr, basis.horizon)
    condensation = condense(a, b, problem.q, problem.r, lqr.p, basis)
    error_box = tube.error_lower, tube.error_upper
    input_box = tube.feedback_lower, tube.feedback_upper

    def condense_qp() -> CondensedQP:
        return CondensedQP(a, b, problem.q, problem.r, lqr.p, basis, error_box, input_box)

    def followers() -> None:
        fresh = LaguerreBasis()
        plan_follower(problem, fresh, lqr, error_box, input_box, None, 1000, condensation)
        untightened_follower(problem, fresh, lqr, None, 1000, condensation)

    def fresh_z() -> Zonotope:
        return Zonotope(tube.z.center, tube.z.generators)

    def normals() -> object:  # what Z's gauge directions enumerate: its facet normals
        generators = tube.z.generators
        return (facet_normals.facet_rows_native(generators) if facet_normals.NATIVE
                else facet_rows(generators))

    # controllers with the Python step have not built their design value yet: each timed
    # call builds one (and Z's gauge directions in it), as the C step's set-up does
    unbuilt = iter([RobustLMPC(problem, native=False) for _ in range(repeats)])

    def native() -> object:
        from ..control.native import NativeController  # the C step, where it was built

        return NativeController(controller.design) if controller.native else None

    return {
        "total_ms": 1e3 * median_time(lambda: RobustLMPC(problem), repeats),
        "total_python_step_ms": 1e3 * median_time(lambda: RobustLMPC(problem, native=False),
                                                  repeats),
        "lqr_ms": 1e3 * median_time(
            lambda: LinearQuadraticRegulator(a, b, problem.q, problem.r), repeats),
        "tube_ms": 1e3 * median_time(lambda: design_tube(problem, lqr, basis.horizon),
                                      repeats),
        "mrpi_ms": 1e3 * median_time(lambda: minimal_rpi_approximation(
            lqr.closed_loop, problem.disturbance), repeats),
        "condensing_ms": 1e3 * median_time(condense_qp, repeats),
        "condensation_alone_ms": 1e3 * median_time(
            lambda: condense(a, b, problem.q, problem.r, lqr.p, LaguerreBasis()), repeats),
        "followers_ms": 1e3 * median_time(followers, repeats),
        "gauge_directions_ms": 1e3 * median_time(lambda: fresh_z().half_gauge_directions,
                                                 repeats),
        "facet_normals_ms": 1e3 * median_time(normals, repeats),
        "membership_ms": 1e3 * median_time(lambda: TubeMembership(fresh_z()), repeats),
        "design_value_ms": 1e3 * median_time(lambda: next(unbuilt).design, repeats),
        "native_build_ms": 1e3 * median_time(native, repeats),
        "total_with_facet_verification_ms": 1e3 * median_time(
            lambda: RobustLMPC(problem, verification="facets"), repeats),
    }


def envelope_design_times(problem: TrackingProblem, repeats: int) -> dict[str, Any]:
    """Median wall time, in ms, of the offline design on a sampled trajectory: the envelope
    tube alone (K at the envelope's centre, Z for every reference inside it, the
    tightening), one QP window's condensing, and the whole ``RobustLMPC(problem)`` (which
    condenses the first window of its four QPs: tightened and untightened, each with its
    relaxed twin; the others are condensed when their sample is planned for)."""
    basis = LaguerreBasis()
    steps = basis.horizon
    controller = RobustLMPC(problem)  # imports and caches outside the timing
    tube, lqr = controller.tube, controller.lqr
    windows = reference_samples(problem)
    # Invariant: a time-varying problem's tube is an envelope tube over the reference and
    # its horizon extension (what RobustLMPC designs).
    envelope = tube.envelope  # type: ignore[union-attr]
    a, b = problem.model.matrices_along(0, windows + steps)

    def envelope_tube() -> Any:
        return design_envelope_tube(problem, envelope, lqr, steps, samples=windows + steps)

    qp = controller.qp
    assert isinstance(qp, TimeVaryingQP)  # a time-varying problem's planner
    return {
        "envelope_tube_ms": 1e3 * median_time(envelope_tube, repeats),
        "window_condensing_us": 1e6 * median_time(lambda: qp.window_layout(windows // 2),
                                                   repeats),
        "controller_ms": 1e3 * median_time(lambda: RobustLMPC(problem), repeats),
        "windows": windows,
        "envelope": {"speed": list(envelope.speed), "turn_rate": list(envelope.turn_rate)},
        "note": "envelope_tube_ms is design_envelope_tube alone; controller_ms is the whole "
                "RobustLMPC construction (sampled model, envelope tube, the first window of "
                "each of its 4 QPs); window_condensing_us is one window's condensing and "
                "layout in Python (the native step does it in C at the step)",
    }
