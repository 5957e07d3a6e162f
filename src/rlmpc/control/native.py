"""The designed controller as plain arrays, for the C step (``rlmpc._native.step``) and the
exported controller (:mod:`rlmpc.export`).

:func:`controller_spec` reads what :class:`~rlmpc.control.controller.LMPC` and
:class:`~rlmpc.control.robust.RobustLMPC` built (their condensed QPs, fallback chains,
output maps, guard and tube membership test) into a dict of float64 arrays and integers, in
the layout ``src/rlmpc/_native/controller/rlmpc.h`` documents. Nothing is designed again:
the C step runs on the very matrices the Python step multiplies, so both give the same
commands (the test suite holds them to 1e-12).

:data:`NATIVE_STEP` says whether the extension was built (it needs a C compiler and DAQP's
sources at install time, see ``setup.py``) and compiled the DAQP that is installed:
:data:`DAQP_VERSION` is the DAQP it compiled in, :data:`INSTALLED_DAQP_VERSION` the ``daqp``
module's; where they differ the Python step is used, with a warning.
"""

from __future__ import annotations

import importlib.metadata
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from .._checks import FloatArray
from .qp import CondensedQP, TimeVaryingQP

if TYPE_CHECKING:  # pragma: no cover - typing only
    from .controller import LMPC
    from .fallback import PlanFollower
    from .robust import RobustLMPC

try:
    from .._native import step as _step

    NATIVE_STEP = True
    DAQP_VERSION: str | None = _step.DAQP_VERSION
    NativeController: Any = _step.Controller
except ImportError:  # pragma: no cover - depends on the build
    NATIVE_STEP = False
    DAQP_VERSION = None
    NativeController = None


def _installed_daqp() -> str | None:
    try:
        return importlib.metadata.version("daqp")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - a broken install
        return None


INSTALLED_DAQP_VERSION = _installed_daqp()
if NATIVE_STEP and DAQP_VERSION != INSTALLED_DAQP_VERSION:  # pragma: no cover - a mixed install
    # The Python step (the reference) solves with the daqp module, the C step with the DAQP it
    # compiled in: with two versions they need not agree, so the C step is not used.
    warnings.warn(f"rlmpc's native step was built with DAQP {DAQP_VERSION} but daqp "
                  f"{INSTALLED_DAQP_VERSION} is installed; the Python step is used (reinstall "
                  "rlmpc to rebuild it)", RuntimeWarning, stacklevel=2)
    NATIVE_STEP = False

__all__ = ["DAQP_VERSION", "INSTALLED_DAQP_VERSION", "NATIVE_STEP", "NativeController",
           "controller_spec", "qp_spec"]

Spec = dict[str, Any]


def _flat(array: object) -> FloatArray:
    return np.ascontiguousarray(np.asarray(array, dtype=np.float64)).reshape(-1)


def qp_spec(qp: CondensedQP) -> Spec:
    """One condensed QP: its arrays (:class:`~rlmpc.control.qp._Layout`, with the bounds at
    p = 0 that DAQP is set up with) or, along a trajectory, what each window is condensed
    from at the step (:class:`~rlmpc.control.qp.WindowSource`)."""
    size, rows = qp.basis.size, int(np.asarray(qp.lower).size)
    spec: Spec = {"size": size, "rows": rows, "params": 5 if qp.steps_limited else 3,
                  "iter_limit": qp.max_iterations, "primal_tol": float(qp.primal_tolerance)}
    if isinstance(qp, TimeVaryingQP):
        source, basis = qp.source, qp.basis
        q, r, p = qp.weights
        input_map = basis.input_map
        spec["windows"] = qp.windows
        spec["source"] = {
            "samples": int(source.a.shape[0]), "horizon": basis.horizon,
            "has_steps": int(qp.step_bounds is not None),
            "has_states": int(qp.state_bounds is not None),
            "a": _flat(source.a), "b": _flat(source.b),
            "input_lower": _flat(source.input_lower), "input_upper": _flat(source.input_upper),
            "input_map": _flat(input_map), "q": _flat(q), "p": _flat(p),
            "input_cost": _flat(input_map.T @ np.kron(np.eye(basis.horizon), r) @ input_map),
        }
        if qp.step_bounds is not None:
            spec["source"].update(jumps=_flat(source.jumps), step_lower=_flat(qp.step_bounds[0]),
                                  step_upper=_flat(qp.step_bounds[1]))
        if qp.state_bounds is not None:
            spec["source"].update(state_lower=_flat(qp.state_bounds[0]),
                                  state_upper=_flat(qp.state_bounds[1]))
        first = qp.first_state
        spec["source"]["first_rows"] = 0 if first is None else int(first[1].size)
        if first is not None:
            spec["source"].update(first_normals=_flat(first[0]), first_lower=_flat(first[1]),
                                  first_upper=_flat(first[2]))
        return spec
    spec.update(
        windows=1, hessian=_flat(qp.hessian), constraints=_flat(qp.constraints),
        lower0=_flat(qp.lower), upper0=_flat(qp.upper),
        moving_map_t=_flat(qp._moving_map.T), moving_base=_flat(qp._moving_base),
        check_map_t=_flat(qp._check_map.T), check_base=_flat(qp._check_base),
        slack=_flat([qp._slack]))
    return spec


def _follower_spec(follower: PlanFollower) -> Spec:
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
    feedforward = (samples.feedforward[:windows] if samples is not None
                   else controller._feedforward)
    if not robust:
        spec.update(outputs=4, input_map_t=_flat(controller._input_map.T),
                    plan_map_t=_flat(controller._plan_map.T), feedforward=_flat(feedforward))
        return spec
    robust_controller: RobustLMPC = controller  # type: ignore[assignment]
    spec.update(outputs=9, feedforward=_flat(feedforward),
                ref_map_t=_flat(robust_controller._ref_map.T), centre=None,
                inner=_flat([]), gauge=_flat([]))
    if samples is not None:  # the output maps are built at each sample from A(k), B(k)
        spec.update(model_a=_flat(samples.a[:windows]), model_b=_flat(samples.b[:windows]))
    else:
        spec.update(input_map_t=_flat(robust_controller._input_map.T),
                    plan_map_t=_flat(robust_controller._plan_map.T))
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
