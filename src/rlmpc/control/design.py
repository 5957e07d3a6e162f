"""The designed controller as one typed value, field for field the structs of ``rlmpc.h``.

:class:`ControllerDesign` is what :class:`~rlmpc.control.controller.LMPC` and
:class:`~rlmpc.control.robust.RobustLMPC` build once (their ``design``); the C step
(``rlmpc._native.step``), ``rlmpc export`` and the tests read this value and nothing else.
Each class owns its part: :meth:`CondensedQP.design <rlmpc.control.qp.CondensedQP.design>`
gives a :class:`QPDesign` (its windows, or with a :class:`WindowSourceDesign` what each
window is condensed from at the step), :meth:`PlanFollower.design
<rlmpc.control.fallback.PlanFollower.design>` a :class:`FollowerDesign`.

Every field is declared once, with its C kind, length and meaning (:mod:`rlmpc.control.layout`);
``__post_init__`` checks the value against that table, so a value that exists is one the C
step can read. Arrays are flat read-only float64 vectors in row-major (C) order, their shapes
written in the field's meaning; ``n`` = 3 states, ``m`` = 2 inputs.
"""

# ruff: noqa: RUF009 - the fields' "defaults" are dataclasses.field declarations (layout.py)
from __future__ import annotations

import dataclasses
from typing import Any

from .._checks import FloatArray
from ..errors import ParameterError
from .following_design import FollowingDesign
from .layout import array, check_fields, embedded, integer, layout, pointer, real

__all__ = ["DESIGN_CLASSES", "ControllerDesign", "ErrorModelDesign", "FollowerDesign",
           "InputBoxDesign", "QPDesign",
           "WindowSourceDesign", "as_mapping", "scaled_tolerances", "streaming_design"]


@dataclasses.dataclass(frozen=True, eq=False)
class ErrorModelDesign:
    """The constants of the error model along a trajectory: A(k), B(k) follow from them and
    the reference's (v_r(k), omega_r(k)) (:func:`~rlmpc.control.sample_model.sample_model`,
    C ``rlmpc_sample_model``: Euler, paper Eq. 6, or the exact ZOH)."""

    C_NAME = "rlmpc_error_model"

    zoh: int = integer("1: the exact zero-order hold, 0: forward Euler (Eq. 6)")
    ts: float = real("s, the sample time Ts")
    input_matrix: FloatArray = array("n * m", "B_c (n x m), the continuous input matrix")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclasses.dataclass(frozen=True, eq=False)
class InputBoxDesign:
    """The feedback's box at a sample from its feedforward w_ff(k)
    (:func:`~rlmpc.control.sample_model.input_box`, C ``rlmpc_input_box``):
    lower = max(w_min - w_ff + lower_margin, clamp_lower) + shrink and
    upper = min(w_max - w_ff - upper_margin, clamp_upper) - shrink, the clamp where
    ``clamped``."""

    C_NAME = "rlmpc_input_rule"

    clamped: int = integer("1: clamp_lower/upper bound the box (a region's input box)")
    lower_margin: FloatArray = array("m", "rad/s raising the lower bound (h_KZ(-e_i))")
    upper_margin: FloatArray = array("m", "rad/s lowering the upper bound (h_KZ(e_i))")
    clamp_lower: FloatArray | None = array("m", "rad/s, the region's lower bound", "clamped")
    clamp_upper: FloatArray | None = array("m", "rad/s, the region's upper bound", "clamped")
    shrink: float = real("rad/s taken off both sides last (the QP's slack; 0: none)")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclasses.dataclass(frozen=True, eq=False)
class WindowSourceDesign:
    """Along a trajectory, what each QP window is condensed from at the step
    (:class:`~rlmpc.control.qp.WindowSource`), besides the reference samples w..w+Np-1 and
    the error model of the controller: window w predicts with A(w+j), B(w+j) of those
    samples, bounds its inputs by ``inputs`` at w_ff(w+j) and its input steps by
    step_lower/upper(j) - (w_ff(w+j) - w_ff(w+j-1)) (j >= 1); state rows bound every
    predicted error by the state box, and first_rows rows bound F e_1 (a terminal set's
    rows)."""

    C_NAME = "rlmpc_window_source"

    horizon: int = integer("Np")
    has_steps: int = integer("1: input-step rows (step_lower/upper given)")
    has_states: int = integer("1: state rows (state_lower/upper given)")
    first_rows: int = integer("rows on e_1 (0: none)")
    size: int = integer("the QP's decision variables (columns of L)")
    inputs: InputBoxDesign = pointer("InputBoxDesign", "the input box of each sample")
    step_lower: FloatArray | None = array("horizon * m", "Np x m", "has_steps")
    step_upper: FloatArray | None = array("horizon * m", "Np x m", "has_steps")
    state_lower: FloatArray | None = array("n", "the state box", "has_states")
    state_upper: FloatArray | None = array("n", "the state box", "has_states")
    first_normals: FloatArray | None = array("first_rows * n", "F: first_rows x n",
                                             "first_rows")
    first_lower: FloatArray | None = array("first_rows", "first_rows", "first_rows")
    first_upper: FloatArray | None = array("first_rows", "first_rows", "first_rows")
    input_map: FloatArray = array("horizon * m * size",
                                  "L ((Np m) x size): u = L eta (Eq. 11)")
    q: FloatArray = array("n * n", "the stage weight Q (n x n)")
    p: FloatArray = array("n * n", "the terminal weight P (n x n)")
    input_cost: FloatArray = array("size * size",
                                   "L' diag(R, ..., R) L (size x size)")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclasses.dataclass(frozen=True, eq=False)
class QPDesign:
    """One condensed QP over ``windows`` windows (:class:`~rlmpc.control.qp.CondensedQP`):
    window w's Hessian, constraint matrix and the maps of p = [e0; u_ref] (params = 3, or 5
    with input-step rows): [f; lower; upper] = moving_base + moving_map p, and eta is
    feasible iff max(check_base + check_map [eta; p]) <= slack. With a ``source`` the windows
    are condensed at the step and these arrays are None."""

    C_NAME = "rlmpc_qp_data"

    size: int = integer("decision variables")
    rows: int = integer("constraint rows (no simple bounds)")
    params: int = integer("3, or 5 with input-step rows")
    windows: int = integer("1 on a constant model")
    iter_limit: int = integer("DAQP's iteration limit")
    primal_tol: float = real("DAQP's primal tolerance")
    source: WindowSourceDesign | None = pointer("WindowSourceDesign",
                                                "NULL: the windows below are given", "?")
    hessian: FloatArray | None = array("windows * size * size", "windows x size x size",
                                       "source is None")
    constraints: FloatArray | None = array("windows * rows * size", "windows x rows x size",
                                           "source is None")
    lower0: FloatArray | None = array("rows", "window 0's lower bounds at p = 0",
                                      "source is None")
    upper0: FloatArray | None = array("rows", "window 0's upper bounds at p = 0",
                                      "source is None")
    moving_map_t: FloatArray | None = array("windows * params * (size + 2 * rows)",
                                            "windows x params x (size + 2 rows)",
                                            "source is None")
    moving_base: FloatArray | None = array("windows * (size + 2 * rows)",
                                           "windows x (size + 2 rows)", "source is None")
    check_map_t: FloatArray | None = array("windows * (size + params) * 2 * rows",
                                           "windows x (size + params) x (2 rows)",
                                           "source is None")
    check_base: FloatArray | None = array("windows * 2 * rows", "windows x 2 rows",
                                          "source is None")
    slack: FloatArray | None = array("windows", "the re-check's slack of each window",
                                     "source is None")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclasses.dataclass(frozen=True, eq=False)
class FollowerDesign:
    """A QP and the fallback chain around it (:class:`~rlmpc.control.fallback.PlanFollower`):
    the shifted plan, the relaxed QP, the emergency law sat(K e0) in its box (along a
    trajectory the box of the sample, from its feedforward)."""

    C_NAME = "rlmpc_follower_data"

    qp: QPDesign = pointer("QPDesign", "the QP")
    relaxed: QPDesign | None = pointer("QPDesign", "the QP without state rows, or NULL", "?")
    gain: FloatArray = array("m * n", "K (inputs x states), the emergency law's gain")
    first: FloatArray = array("m * qp.size", "L_0 (inputs x size): u(0) = L_0 eta")
    shift: FloatArray = array("qp.size * qp.size", "A_l^T (size x size): the shifted plan")
    emergency_box: InputBoxDesign | None = pointer(
        "InputBoxDesign", "along a trajectory: the emergency box of each sample; else NULL", "?")
    emergency_lower: FloatArray | None = array("m", "the emergency box (a constant model)",
                                               "emergency_box is None")
    emergency_upper: FloatArray | None = array("m", "the emergency box (a constant model)",
                                               "emergency_box is None")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclasses.dataclass(frozen=True, eq=False)
class ControllerDesign:
    """A designed controller (``rlmpc_controller_data``). ``outputs`` rows of the output map:
    2 m for LMPC ([w; u]), 3 m + n for robust LMPC ([w; u; u_bar; e_bar+]), its base
    [w_ff(k); 0]; input_map_t and plan_map_t act on [u_bar; e; e_bar] and on the plan
    (Eqs. 14-15); along a trajectory the robust controller builds them at each sample from
    A(k), B(k) of the sample's reference (``model``). Per sample only the reference is
    stored (``reference``: v_r, omega_r, w_ff); a streaming controller
    (:func:`streaming_design`) stores none and reads the next Np samples from the caller at
    each step. Membership: y in Z iff max_f |inner[f] . (e - c - e_bar)| <=
    gauge_limit or max_f |gauge[f] . (e - e_bar - c)| <= gauge_limit; the first test is
    skipped where ``||ellipsoid (e - c - e_bar)||^2 <= ellipsoid_limit`` (an ellipsoid
    inside its set, :func:`rlmpc.sets.tube._inscribed_ellipsoid`) already says inside."""

    C_NAME = "rlmpc_controller_data"

    robust: int = integer("1: robust tube LMPC")
    time_varying: int = integer("1: a sampled trajectory (per-sample reference)")
    streaming: int = integer("1: the caller passes the reference preview to each step")
    windows: int = integer("its samples the step can plan for (1 on a constant model)")
    samples: int = integer("rows of reference: windows + Np - 1 (1 on a constant model)")
    steps_limited: int = integer("1: a wheel acceleration limit (QPs take u_ref)")
    outputs: int = integer("rows of the output map")
    planner: FollowerDesign = embedded("FollowerDesign", "the planner", optional=False)
    outside: FollowerDesign | None = embedded(
        "FollowerDesign", "robust with recovery: LMPC's problem; else qp NULL")
    input_map_t: FloatArray | None = array(
        "(m + 2 * n * robust) * outputs", "(m, or m + 2 n robust) x outputs",
        "not (robust and time_varying)")
    plan_map_t: FloatArray | None = array(
        "(planner.qp.size + 2 * n * robust) * outputs", "(size, or size + 2 n) x outputs",
        "not (robust and time_varying)")
    reference: FloatArray | None = array(
        "samples * reference_width",
        "samples x [v_r m/s, omega_r rad/s, w_ff_l rad/s, w_ff_r rad/s]", "not streaming")
    model: ErrorModelDesign | None = pointer(
        "ErrorModelDesign", "a trajectory's error model (A(k), B(k) from the reference)", "?")
    ref_map: FloatArray | None = array("(m + 2 * n) * m", "robust: (m + 2 n) x m", "robust")
    wheel_lower: float = real("rad/s, on the total wheel speed")
    wheel_upper: float = real("rad/s, on the total wheel speed")
    wheel_step: float = real("rad/s per sample (Ts a_max); <= 0: none")
    guard_tolerance: float = real("rad/s a command may move without counting as saturated")
    inner_count: int = integer("rows of the inner test")
    gauge_count: int = integer("rows of unit-gauge directions")
    inner: FloatArray | None = array("inner_count * n", "inner_count x 3", "inner_count")
    gauge: FloatArray | None = array("gauge_count * n", "gauge_count x 3", "gauge_count")
    centre: FloatArray | None = array("n", "Z's centre, or NULL for 0", "?")
    gauge_limit: float = real("1 + tolerance")
    # The certified fixed law (rlmpc.control.funnel_law): where funnel = 1 it replaces the
    # QP, u(k) = u_bar(k) + K_f (e - e_bar(k)) with the tables' e_bar, u_bar for k < k* and
    # e_bar = u_bar = 0 from the handoff k* on.
    funnel: int = integer("1: the certified funnel law replaces the QP (robust only)")
    funnel_handoff: int = integer("k*: rows of the funnel's nominal tables (0: K_f e always)")
    funnel_gain: FloatArray | None = array("m * n", "K_f (inputs x states)", "funnel")
    funnel_nominal: FloatArray | None = array("funnel_handoff * n", "e_bar(0..k*-1), k* x n",
                                              "funnel_handoff")
    funnel_inputs: FloatArray | None = array("funnel_handoff * m", "u_bar(0..k*-1), k* x m",
                                             "funnel_handoff")
    ellipsoid: FloatArray | None = array(
        "n * n", "W (lower triangular): ||W (e - c - e_bar)||^2 <= ellipsoid_limit decides "
        "inside before the inner test", "inner_count")
    ellipsoid_limit: float = real("rho of the ellipsoid pre-test (0 without one)")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.funnel > 1 or (self.funnel and not self.robust) or (
                self.funnel_handoff and not self.funnel):
            raise ParameterError(
                f"ControllerDesign.funnel = {self.funnel} with robust = {self.robust} and "
                f"funnel_handoff = {self.funnel_handoff}: the funnel law is a flag (0 or 1) of "
                "a robust design, and its tables need it set")

    def followers(self) -> tuple[FollowerDesign, ...]:
        """The planner, then the outside follower where there is one."""
        return (self.planner,) if self.outside is None else (self.planner, self.outside)

    def qps(self) -> tuple[QPDesign | None, ...]:
        """The four QPs in the order ``rlmpc_init`` binds them (None: absent)."""
        qps: list[QPDesign | None] = []
        for follower in self.followers():
            qps += [follower.qp, follower.relaxed]
        return tuple(qps + [None] * (4 - len(qps)))


DESIGN_CLASSES: tuple[type, ...] = (ErrorModelDesign, InputBoxDesign, WindowSourceDesign,
                                    QPDesign, FollowerDesign, ControllerDesign,
                                    FollowingDesign)  # the mode machine's, read on its own


def streaming_design(design: ControllerDesign) -> ControllerDesign:
    """``design`` (along a trajectory) as a streaming controller: no stored reference, the
    caller gives each step the reference preview, samples k..k+Np-1 (LinearMPC.jl's
    convention), so a path of any length runs with the same memory. Raises ParameterError
    on a constant model (its reference is one sample: nothing to stream)."""
    if not design.time_varying:
        raise ParameterError("a streaming controller follows a sampled trajectory; this "
                             "design is for a constant reference (a circle): export it "
                             "without streaming")
    return dataclasses.replace(design, streaming=1, samples=0, reference=None)


def as_mapping(value: Any) -> Any:
    """A design value as nested dicts of its fields (the arrays themselves, not copies)."""
    if value is None or not dataclasses.is_dataclass(value):
        return value
    return {f.name: as_mapping(getattr(value, f.name)) for f in layout(type(value))}


def scaled_tolerances(design: ControllerDesign, primal_tolerance: float,
                      guard_tolerance: float) -> ControllerDesign:
    """``design`` with every QP's primal tolerance set to ``primal_tolerance`` (the re-check
    slack scaled with it: it is a multiple of the tolerance) and the guard's tolerance
    replaced: a single-precision export's controller."""
    def qp(value: QPDesign | None) -> QPDesign | None:
        if value is None:
            return None
        slack = None if value.slack is None else value.slack * (
            primal_tolerance / value.primal_tol)
        return dataclasses.replace(value, primal_tol=primal_tolerance, slack=slack)

    def follower(value: FollowerDesign | None) -> FollowerDesign | None:
        if value is None:
            return None
        return dataclasses.replace(value, qp=qp(value.qp), relaxed=qp(value.relaxed))

    return dataclasses.replace(design, planner=follower(design.planner),
                               outside=follower(design.outside),
                               guard_tolerance=guard_tolerance)
