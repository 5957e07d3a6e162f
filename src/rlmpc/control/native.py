"""The designed controller as plain arrays, for the C step (``rlmpc._native.step``) and the
exported controller (:mod:`rlmpc.export`).

:func:`controller_spec` reads what :class:`~rlmpc.control.controller.LMPC` and
:class:`~rlmpc.control.controller.RobustLMPC` built (their condensed QPs, fallback chains,
output maps, guard and tube membership test) into a dict of float64 arrays and integers, in
the layout ``src/rlmpc/_native/controller/rlmpc.h`` documents. Nothing is designed again:
the C step runs on the very matrices the Python step multiplies, so both give the same
commands (the test suite holds them to 1e-12).

:data:`NATIVE_STEP` says whether the extension was built (it needs a C compiler and DAQP's
sources at install time, see ``setup.py``); :data:`DAQP_VERSION` is the DAQP it compiled in.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .._checks import FloatArray
from .qp import CondensedQP, TimeVaryingQP

if TYPE_CHECKING:  # pragma: no cover - typing only
    from .controller import LMPC, RobustLMPC, _PlanFollower

try:
    from .._native import step as _step

    NATIVE_STEP = True
    DAQP_VERSION: str | None = _step.DAQP_VERSION
    NativeController: Any = _step.Controller
except ImportError:  # pragma: no cover - depends on the build
    NATIVE_STEP = False
    DAQP_VERSION = None
    NativeController = None

__all__ = ["DAQP_VERSION", "NATIVE_STEP", "NativeController", "controller_spec", "qp_spec"]

Spec = dict[str, Any]


def _flat(array: object) -> FloatArray:
    return np.ascontiguousarray(np.asarray(array, dtype=np.float64)).reshape(-1)


def qp_spec(qp: CondensedQP) -> Spec:
    """One condensed QP (all its windows): the arrays of :class:`~rlmpc.control.qp._Layout`,
    with window 0's bounds at p = 0 (the data DAQP is set up with)."""
    if isinstance(qp, TimeVaryingQP):
        layout = qp._layout
        windows = qp.windows
        hessian, constraints = layout.hessian, layout.constraints
        moving_map_t, moving_base = layout.moving_map_t, layout.moving_base
        check_map_t, check_base, slack = layout.check_map_t, layout.check_base, layout.slack
        lower0, upper0 = layout.lower[0], layout.upper[0]
    else:
        windows = 1
        hessian, constraints = qp.hessian, qp.constraints
        moving_map_t, moving_base = qp._moving_map.T, qp._moving_base
        check_map_t, check_base, slack = qp._check_map.T, qp._check_base, [qp._slack]
        lower0, upper0 = qp.lower, qp.upper
    size, rows = qp.basis.size, int(np.asarray(lower0).size)
    return {
        "size": size, "rows": rows, "params": 5 if qp.steps_limited else 3,
        "windows": windows, "iter_limit": qp.max_iterations,
        "primal_tol": float(qp.primal_tolerance),
        "hessian": _flat(hessian), "constraints": _flat(constraints),
        "lower0": _flat(lower0), "upper0": _flat(upper0),
        "moving_map_t": _flat(moving_map_t), "moving_base": _flat(moving_base),
        "check_map_t": _flat(check_map_t), "check_base": _flat(check_base),
        "slack": _flat(slack),
    }


def _follower_spec(follower: _PlanFollower) -> Spec:
    return {
        "qp": qp_spec(follower.qp),  # type: ignore[arg-type]
        "relaxed": None if follower.relaxed is None else qp_spec(
            follower.relaxed),  # type: ignore[arg-type]
        "gain": _flat(follower.gain), "first": _flat(follower.first),
        "shift": _flat(follower._shift),
        "emergency_lower": _flat(follower._emergency_lower),
        "emergency_upper": _flat(follower._emergency_upper),
    }


def controller_spec(controller: LMPC | RobustLMPC, guard_tolerance: float) -> Spec:
    """The arrays and sizes of ``controller`` in the layout of ``rlmpc.h`` (module docstring);
    ``guard_tolerance`` (rad/s) is how far the command guard may move a command without
    calling it saturated."""
    robust = bool(controller.robust)
    samples = controller._samples
    time_varying = samples is not None
    windows = samples.windows if samples is not None else 1
    problem = controller.problem
    low, high = problem.wheel_speed_bounds
    step = problem.wheel_step_limit
    if step is not None and not np.all(np.asarray(step) == np.asarray(step).flat[0]):
        raise ValueError("the native step takes one wheel step limit for both wheels")
    spec: Spec = {
        "robust": int(robust), "time_varying": int(time_varying), "windows": windows,
        "steps_limited": int(not controller._steps_free),
        "wheel_lower": float(low), "wheel_upper": float(high),
        "wheel_step": 0.0 if step is None else float(np.asarray(step).flat[0]),
        "guard_tolerance": float(guard_tolerance),
        "planner": _follower_spec(controller._planner),
        "outside": None, "inner_count": 0, "gauge_count": 0, "gauge_limit": 1.0,
    }
    if not robust:
        spec.update(
            outputs=4, maps_per_sample=0,
            input_map_t=_flat(controller._input_map.T), plan_map_t=_flat(controller._plan_map.T),
            output_base=_flat(controller._output_bases if time_varying
                              else controller._output_base),
            feedforward=_flat(samples.feedforward[:windows] if samples is not None
                              else controller._feedforward))
        return spec
    robust_controller: RobustLMPC = controller  # type: ignore[assignment]
    if samples is not None:
        per_sample = robust_controller._per_sample
        input_maps = np.array([entry[3].T for entry in per_sample])
        plan_maps = np.array([entry[4].T for entry in per_sample])
        output_base = np.array([entry[2] for entry in per_sample])
        feedforward = samples.feedforward[:windows]
    else:
        input_maps, plan_maps = robust_controller._input_map.T, robust_controller._plan_map.T
        output_base, feedforward = robust_controller._output_base, robust_controller._feedforward
    spec.update(
        outputs=9, maps_per_sample=int(time_varying),
        input_map_t=_flat(input_maps), plan_map_t=_flat(plan_maps),
        output_base=_flat(output_base), feedforward=_flat(feedforward),
        ref_map_t=_flat(robust_controller._ref_map.T), centre=None,
        inner=_flat([]), gauge=_flat([]))
    membership = robust_controller.membership
    if robust_controller._outside is not None and membership is not None:
        spec["outside"] = _follower_spec(robust_controller._outside)
        inner = membership._inner
        gauge = membership.z._half_gauge_directions.T  # rows: one facet of each pair
        spec.update(inner_count=0 if inner is None else inner.shape[0], gauge_count=gauge.shape[0],
                    inner=_flat([] if inner is None else inner), gauge=_flat(gauge),
                    gauge_limit=float(membership._limit),
                    centre=None if membership._centre is None else _flat(membership._centre))
    return spec

