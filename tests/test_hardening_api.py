"""Hostile arguments to the nonlinear-tube, envelope, set and interval APIs: each is refused
with a typed rlmpc error, in one line naming the argument, before any of the work starts.

"Before the work" is asserted, not timed: the functions that do the work (the remainder
bound, the mRPI approximation, the envelope's model enclosures, the linear programs of the
terminal sets, the projections of the invariant feasible set) are replaced by ones that fail
the test if they are ever called."""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from rlmpc import limits
from rlmpc.control import envelope as envelope_module
from rlmpc.control import nonlinear_tube as nonlinear_module
from rlmpc.control.envelope import centre_regulator, design_envelope_tube
from rlmpc.control.lqr import LinearQuadraticRegulator
from rlmpc.control.nonlinear_tube import (
    CERTIFIED_REGION,
    CERTIFIED_SLIP_SPREAD,
    certified_circle_problem,
    design_nonlinear_envelope_tube,
    design_nonlinear_tube,
)
from rlmpc.errors import ParameterError, RlmpcError, SetComputationError, ShapeError
from rlmpc.model import interval_model
from rlmpc.model.reference import SpeedEnvelope
from rlmpc.sets import remainder as remainder_module
from rlmpc.sets import robust_terminal as robust_terminal_module
from rlmpc.sets import terminal as terminal_module
from rlmpc.sets.arguments import check_feasible_set_size, check_subdivisions
from rlmpc.sets.interval import Interval
from rlmpc.sets.remainder import (
    RemainderRegion,
    envelope_cells,
    envelope_remainder_bound,
    remainder_bound,
)
from rlmpc.sets.robust_terminal import robust_admissible_set
from rlmpc.sets.terminal import invariant_feasible_set, maximal_admissible_set
from rlmpc.sets.zonotope import Zonotope
from rlmpc.studies import build
from rlmpc.studies.scenario import load_scenario

NAN, INF = math.nan, math.inf
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _never(what: str) -> Any:
    def called(*_: object, **__: object) -> None:
        raise AssertionError(f"{what} started before the arguments were refused")
    return called


def _refused(error: pytest.ExceptionInfo[BaseException], *parts: str) -> str:
    """The message, once it is one line that names every part."""
    message = str(error.value)
    assert "\n" not in message and len(message) <= 600, message
    for part in parts:
        assert part in message, (part, message)
    return message


@pytest.fixture(scope="module")
def circle() -> SimpleNamespace:
    problem = certified_circle_problem()
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    return SimpleNamespace(problem=problem, lqr=lqr, region=RemainderRegion(*CERTIFIED_REGION))


@pytest.fixture(scope="module")
def eight() -> SimpleNamespace:
    scenario = load_scenario(EXAMPLES / "certified_nonlinear_eight.toml")
    problem = build.problem(scenario)
    reference = problem.model.reference
    envelope = SpeedEnvelope.of(reference, reference.steps + scenario.horizon)
    return SimpleNamespace(problem=problem, envelope=envelope,
                           lqr=centre_regulator(problem, envelope),
                           region=build.experiment_config(scenario).region())


@pytest.fixture
def no_design_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every piece of work of the two nonlinear designs fails the test if it starts."""
    monkeypatch.setattr(nonlinear_module, "remainder_bound", _never("a remainder bound"))
    monkeypatch.setattr(nonlinear_module, "minimal_rpi_approximation", _never("an mRPI"))
    monkeypatch.setattr(interval_model, "interval_enclosure", _never("an enclosure"))
    monkeypatch.setattr(remainder_module, "interval_enclosure", _never("an enclosure"))
    monkeypatch.setattr(remainder_module, "envelope_remainder_bound", _never("a bound"))
    monkeypatch.setattr(envelope_module, "interval_enclosure", _never("an enclosure"))
    monkeypatch.setattr(envelope_module, "minimal_rpi_approximation", _never("an mRPI"))


# ------------------------------------------------------------------ the two nonlinear designs

# (keyword, value, what the message names)
SHARED_CASES = [
    ("max_iterations", 0, "MAX_SET_ITERATIONS"),
    ("max_iterations", -1, "MAX_SET_ITERATIONS"),
    ("max_iterations", 1.5, "max_iterations"),
    ("max_iterations", True, "bool"),
    ("max_iterations", "60", "max_iterations"),
    ("max_iterations", 10**30, "MAX_SET_ITERATIONS"),
    ("horizon", 10**9, "MAX_HORIZON"),
    ("horizon", -1, "MAX_HORIZON"),
    ("horizon", 0, "MAX_HORIZON"),
    ("horizon", 1.5, "float"),
    ("horizon", "15", "str"),
    ("horizon", None, "NoneType"),
    ("horizon", True, "bool"),
    ("horizon", np.float64(15.0), "float64"),
    ("epsilon", NAN, "epsilon"),
    ("epsilon", INF, "epsilon"),
    ("epsilon", -1e-5, "epsilon"),
    ("epsilon", 0.0, "MIN_EPSILON"),
    ("epsilon", 1e-300, "MIN_EPSILON"),
    ("epsilon", "1e-5", "text"),
    ("epsilon", True, "truth value"),
    ("epsilon", None, "epsilon"),
    ("margin", NAN, "margin"),
    ("margin", INF, "margin"),
    ("margin", -0.1, "[0, 1)"),
    ("margin", 1.0, "[0, 1)"),
    ("margin", "0.1", "text"),
    ("margin", True, "truth value"),
    ("margin", [0.1], "margin"),
    ("slip_spread", (NAN, 0.005), "slip_spread"),
    ("slip_spread", (INF, 0.005), "slip_spread"),
    ("slip_spread", (True, False), "truth value"),
    ("slip_spread", "ab", "slip_spread"),
    ("slip_spread", (0.005,), "slip_spread"),
    ("slip_spread", None, "slip_spread"),
    ("region", None, "RemainderRegion"),
    ("region", CERTIFIED_REGION, "RemainderRegion"),
    ("lqr", None, "LinearQuadraticRegulator"),
    ("problem", None, "TrackingProblem"),
]
CIRCLE_CASES = SHARED_CASES + [
    ("subdivisions", 10, "MAX_REMAINDER_BOXES"),
    ("subdivisions", 4, "MAX_REMAINDER_BOXES"),
    ("subdivisions", 0, "subdivisions"),
    ("subdivisions", True, "subdivisions"),
    ("subdivisions", 1.5, "subdivisions"),
    ("subdivisions", "12", "subdivisions"),
    ("subdivisions", (1,) * 9, "subdivisions"),
    ("subdivisions", (1,) * 9 + (NAN,), "subdivisions[9]"),
    ("horizon", 500, "MAX_FEASIBLE_SET_ENTRIES"),
]
ENVELOPE_CASES = SHARED_CASES + [
    ("cells", (1000, 1000), "MAX_ENVELOPE_CELLS"),
    ("cells", (16, 17), "MAX_ENVELOPE_CELLS"),
    ("cells", (4,), "cells"),
    ("cells", "48", "cells"),
    ("cells", (True, 2), "bool"),
    ("cells", (4.0, 8), "float"),
    ("cells", 32, "cells"),
    ("subdivisions", (4,) * 10, "MAX_REMAINDER_BOXES"),
    ("subdivisions", (1, 1, 1, 1, 1, 20, 20, 20, 1, 1), "32 cells"),
    ("samples", -3, "samples"),
    ("samples", 0, "samples"),
    ("samples", True, "bool"),
    ("samples", 2.5, "float"),
    ("samples", 10**12, "MAX_STEPS"),
    ("envelope", None, "SpeedEnvelope"),
    ("envelope", ((0.1, 0.2), (0.0, 0.0)), "SpeedEnvelope"),
]


@pytest.mark.usefixtures("no_design_work")
@pytest.mark.parametrize(("key", "value", "named"), CIRCLE_CASES,
                         ids=[f"{k}={v!r}" for k, v, _ in CIRCLE_CASES])
def test_the_circle_design_refuses_before_any_set_is_computed(
        circle: SimpleNamespace, key: str, value: object, named: str) -> None:
    arguments = {"problem": circle.problem, "lqr": circle.lqr, "region": circle.region,
                 "slip_spread": CERTIFIED_SLIP_SPREAD, "horizon": 15}
    arguments[key] = value
    with pytest.raises(ParameterError) as error:
        design_nonlinear_tube(**arguments)  # type: ignore[arg-type]
    _refused(error, named, key)


@pytest.mark.usefixtures("no_design_work")
@pytest.mark.parametrize(("key", "value", "named"), ENVELOPE_CASES,
                         ids=[f"{k}={v!r}" for k, v, _ in ENVELOPE_CASES])
def test_the_envelope_design_refuses_before_any_set_is_computed(
        eight: SimpleNamespace, key: str, value: object, named: str) -> None:
    arguments = {"problem": eight.problem, "envelope": eight.envelope, "lqr": eight.lqr,
                 "region": eight.region, "slip_spread": (0.001, 0.001), "horizon": 15,
                 "epsilon": 5e-4}
    arguments[key] = value
    with pytest.raises(ParameterError) as error:
        design_nonlinear_envelope_tube(**arguments)  # type: ignore[arg-type]
    _refused(error, named)


def test_horizon_500_is_refused_with_the_size_that_would_take_minutes(
        circle: SimpleNamespace, no_design_work: None) -> None:
    with pytest.raises(ParameterError) as error:
        design_nonlinear_tube(circle.problem, circle.lqr, circle.region,
                              CERTIFIED_SLIP_SPREAD, 500)
    entries = limits.feasible_set_entries(5 * 500, 2)
    assert entries == 25_030 > limits.MAX_FEASIBLE_SET_ENTRIES
    _refused(error, f"{entries:,} entries", "MAX_FEASIBLE_SET_ENTRIES", "horizon 500")


def test_the_feasible_set_limit_keeps_the_shipped_problems_and_refuses_just_past_it() -> None:
    """The paper's QP (83 rows, 4 variables) and MPC's pulse basis on it (30 variables) are
    inside; the design's lower bound (5 Np rows, one variable per input) admits Np = 499 and
    refuses Np = 500."""
    assert limits.feasible_set_entries(83, 4) == 1_204 <= limits.MAX_FEASIBLE_SET_ENTRIES
    assert limits.feasible_set_entries(83, 30) == 5_676 <= limits.MAX_FEASIBLE_SET_ENTRIES
    check_feasible_set_size(5 * 499, 2, 3, "Np = 499", "")
    with pytest.raises(ParameterError):
        check_feasible_set_size(5 * 500, 2, 3, "Np = 500", "")


def test_the_invariant_feasible_set_stops_when_its_linear_programs_are_spent(
        circle: SimpleNamespace, monkeypatch: pytest.MonkeyPatch) -> None:
    """The projections' count is not known in advance: the budget bounds the LPs solved."""
    import scipy.optimize

    from rlmpc.control.robust import RobustLMPC

    tube = design_nonlinear_tube(circle.problem, circle.lqr, circle.region,
                                 CERTIFIED_SLIP_SPREAD, 15)
    solved: list[int] = []
    real = scipy.optimize.linprog

    def counted(*args: object, **kwargs: object) -> object:
        solved.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(limits, "MAX_FEASIBLE_SET_LPS", 50)
    monkeypatch.setattr(terminal_module.scipy.optimize, "linprog", counted)
    with pytest.raises(SetComputationError) as error:
        RobustLMPC(circle.problem, tube=tube, native=False)
    _refused(error, "50 linear programs", "MAX_FEASIBLE_SET_LPS")
    assert len(solved) == 50  # the 51st was refused, not solved


def test_a_controller_of_horizon_60_and_orders_30_30_is_refused_before_its_projections(
        circle: SimpleNamespace, monkeypatch: pytest.MonkeyPatch) -> None:
    from rlmpc.control.laguerre import LaguerreBasis
    from rlmpc.control.robust import RobustLMPC

    tube = design_nonlinear_tube(circle.problem, circle.lqr, circle.region,
                                 CERTIFIED_SLIP_SPREAD, 60)
    monkeypatch.setattr(terminal_module, "support_hull", _never("a projection"))
    with pytest.raises(RlmpcError) as error:
        RobustLMPC(circle.problem, LaguerreBasis(0.9, (30, 30), 60), tube=tube, native=False)
    assert isinstance(error.value, ParameterError)
    _refused(error, "MAX_FEASIBLE_SET_ENTRIES", "60 variables")


def _fake_qp(rows: int, variables: int, states: int = 3) -> SimpleNamespace:
    return SimpleNamespace(constraints=np.zeros((rows, variables)),
                           offset=np.zeros((rows, states)), lower=-np.ones(rows),
                           upper=np.ones(rows))


@pytest.mark.parametrize(("qp", "named"), [
    (_fake_qp(2_508, 4), "MAX_FEASIBLE_SET_ENTRIES"),  # Np = 500
    (_fake_qp(308, 60), "MAX_FEASIBLE_SET_ENTRIES"),  # Np = 60, N = [30, 30]
    (None, "CondensedQP"),
    (SimpleNamespace(constraints=[[1.0]], offset=None, lower=None, upper=None), "CondensedQP"),
    (SimpleNamespace(constraints=np.zeros((4, 2)), offset=np.zeros((3, 3)),
                     lower=np.zeros(4), upper=np.zeros(4)), "disagree"),
])
def test_the_invariant_feasible_set_refuses_before_its_projections(
        monkeypatch: pytest.MonkeyPatch, qp: object, named: str) -> None:
    monkeypatch.setattr(terminal_module, "support_hull", _never("a projection"))
    box = (-np.ones(3), np.ones(3))
    with pytest.raises(ParameterError) as error:
        invariant_feasible_set(qp, np.eye(3) * 0.5, np.ones((3, 2)), np.ones((2, 4)), box)
    _refused(error, named)


# ----------------------------------------------------------------- the remainder bound

REMAINDER_CASES = [
    ("subdivisions", 10, "10,000,000,000 sub-boxes"),
    ("subdivisions", 4, "1,048,576 sub-boxes"),
    ("subdivisions", (1, 1, 1, 1, 1, 47, 47, 47, 1, 1), "MAX_REMAINDER_BOXES"),
    ("subdivisions", True, "subdivisions"),
    ("subdivisions", 1.5, "subdivisions"),
    ("subdivisions", None, "subdivisions"),
    ("subdivisions", "12", "subdivisions"),
    ("subdivisions", iter(int, 1), "subdivisions"),  # endless: not walked
    ("gain", np.full((2, 3), NAN), "gain K"),
    ("gain", np.ones((3, 2)), "gain K"),
    ("gain", "K", "gain K"),
    ("z", None, "Zonotope"),
    ("z", Zonotope.box([-1.0, -1.0], [1.0, 1.0]), "R^3"),
    ("region", None, "RemainderRegion"),
    ("model", None, "ErrorModel"),
    ("slip_spread", (NAN, 0.0), "slip_spread"),
    ("slip_spread", np.array([True, False]), "slip_spread"),
]


@pytest.mark.parametrize(("key", "value", "named"), REMAINDER_CASES,
                         ids=[f"{k}={v!r}"[:40] for k, v, _ in REMAINDER_CASES])
def test_the_remainder_bound_refuses_before_any_sub_box_is_made(
        circle: SimpleNamespace, monkeypatch: pytest.MonkeyPatch, key: str, value: object,
        named: str) -> None:
    monkeypatch.setattr(remainder_module, "_outward", _never("the bound"))
    arguments = {"model": circle.problem.model, "gain": circle.lqr.k,
                 "z": Zonotope.box([-0.005, -0.01, -0.03], [0.005, 0.01, 0.03]),
                 "region": circle.region, "slip_spread": CERTIFIED_SLIP_SPREAD}
    arguments[key] = value
    with pytest.raises(ParameterError) as error:
        remainder_bound(**arguments)  # type: ignore[arg-type]
    message = _refused(error, named)
    if "sub-boxes" in message:
        assert "MAX_REMAINDER_BOXES" in message and "estimated" in message


def test_the_sub_box_limit_is_inclusive() -> None:
    pieces = (1, 1, 1, 1, 1, 10, 10, 10, 10, 10)
    assert math.prod(pieces) == limits.MAX_REMAINDER_BOXES
    assert check_subdivisions(pieces) == pieces
    with pytest.raises(ParameterError, match="100,001 sub-boxes"):
        check_subdivisions((1, 1, 1, 1, 1, 1, 1, 1, 11, 9_091))


@pytest.mark.parametrize("cells", [(1000, 1000), (0, 4), (4, -1), (True, 4), "48", None])
def test_envelope_cells_are_counted_before_any_model_is_enclosed(
        eight: SimpleNamespace, monkeypatch: pytest.MonkeyPatch, cells: object) -> None:
    monkeypatch.setattr(remainder_module, "interval_enclosure", _never("an enclosure"))
    with pytest.raises(ParameterError) as error:
        envelope_cells(eight.problem.model, eight.envelope, cells)  # type: ignore[arg-type]
    _refused(error, "cells")


def test_the_envelope_bound_counts_sub_boxes_times_cells(
        eight: SimpleNamespace, monkeypatch: pytest.MonkeyPatch) -> None:
    grid = envelope_cells(eight.problem.model, eight.envelope, (2, 2))
    monkeypatch.setattr(remainder_module, "_outward", _never("the bound"))
    point = Zonotope(np.zeros(3), np.zeros((3, 0)))
    pieces = (1, 1, 1, 1, 1, 30, 30, 30, 1, 1)  # 27,000 per cell: 108,000 in all
    with pytest.raises(ParameterError) as error:
        envelope_remainder_bound(eight.problem.model, eight.lqr.k, point, eight.region, grid,
                                 (0.001, 0.001), pieces)
    _refused(error, "108,000 sub-boxes", "4 cells", "MAX_REMAINDER_BOXES")
    with pytest.raises(ParameterError, match="EnvelopeCells"):
        envelope_remainder_bound(eight.problem.model, eight.lqr.k, point, eight.region,
                                 (2, 2), (0.001, 0.001))  # type: ignore[arg-type]


# ------------------------------------------------------------------ the linear envelope tube

LINEAR_ENVELOPE_CASES = [
    ("horizon", 0, "MAX_HORIZON"), ("horizon", 10**9, "MAX_HORIZON"), ("horizon", "15", "str"),
    ("max_iterations", 0, "MAX_SET_ITERATIONS"), ("epsilon", NAN, "epsilon"),
    ("epsilon", True, "truth value"), ("flat_inflation", -1.0, "flat_inflation"),
    ("flat_inflation", INF, "flat_inflation"), ("growth", 1.0, "growth"),
    ("growth", NAN, "growth"), ("samples", 1.5, "samples"), ("samples", -1, "samples"),
    ("check_feedforward", "yes", "check_feedforward"), ("verification", None, "verification"),
    ("envelope", None, "SpeedEnvelope"), ("lqr", None, "LinearQuadraticRegulator"),
    ("problem", None, "TrackingProblem"),
]


@pytest.mark.usefixtures("no_design_work")
@pytest.mark.parametrize(("key", "value", "named"), LINEAR_ENVELOPE_CASES,
                         ids=[f"{k}={v!r}" for k, v, _ in LINEAR_ENVELOPE_CASES])
def test_the_linear_envelope_design_refuses_before_any_set_is_computed(
        eight: SimpleNamespace, key: str, value: object, named: str) -> None:
    arguments = {"problem": eight.problem, "envelope": eight.envelope, "lqr": eight.lqr,
                 "horizon": 15}
    arguments[key] = value
    with pytest.raises(ParameterError) as error:
        design_envelope_tube(**arguments)  # type: ignore[arg-type]
    _refused(error, named)


# --------------------------------------------------------------------------- terminal sets

def _terminal_case(circle: SimpleNamespace) -> dict[str, Any]:
    region = circle.region
    return {"closed_loop": circle.lqr.closed_loop, "gain": circle.lqr.k,
            "error_box": (region.error_lower, region.error_upper),
            "input_box": (region.input_lower, region.input_upper)}


TERMINAL_CASES = [
    ("closed_loop", "nan", "A_K"), ("closed_loop", "inf", "A_K"),
    ("closed_loop", "unstable", "spectral radius"), ("closed_loop", np.eye(2), "shape"),
    ("gain", "nan", "gain K"), ("error_box", "nan", "error_box"),
    ("error_box", "inf", "error_box"), ("input_box", "swap", "lower <= upper"),
    ("error_box", None, "error_box"), ("max_steps", 0, "MAX_SET_ITERATIONS"),
    ("max_steps", True, "bool"), ("tolerance", NAN, "tolerance"),
    ("tolerance", -1.0, "tolerance"),
]


def _spoil(value: Any, how: object) -> Any:
    if not isinstance(how, str):
        return how
    if isinstance(value, tuple):
        lower, upper = value
        if how == "swap":
            return upper, lower
        return lower, upper * (NAN if how == "nan" else INF)
    spoiled = np.array(value, dtype=np.float64)
    if how == "unstable":
        return 3.0 * spoiled
    spoiled[0, 0] = NAN if how == "nan" else INF
    return spoiled


@pytest.mark.parametrize(("key", "how", "named"), TERMINAL_CASES,
                         ids=[f"{k}-{h!r}"[:30] for k, h, _ in TERMINAL_CASES])
def test_the_maximal_admissible_set_refuses_before_any_lp(
        circle: SimpleNamespace, monkeypatch: pytest.MonkeyPatch, key: str, how: object,
        named: str) -> None:
    monkeypatch.setattr(terminal_module, "_lp_max", _never("a linear program"))
    arguments = _terminal_case(circle)
    arguments[key] = _spoil(arguments.get(key), how)
    with pytest.raises(RlmpcError) as error:
        maximal_admissible_set(**arguments)
    assert isinstance(error.value, (ParameterError, SetComputationError))
    _refused(error, named)


ROBUST_CASES = [
    ("closed_loop_radius", np.full((3, 3), NAN), "closed_loop_radius"),
    ("closed_loop_radius", np.full((3, 3), -1e-3), ">= 0"),
    ("closed_loop_radius", np.full((3, 3), INF), "closed_loop_radius"),
    ("closed_loop_radius", np.zeros((2, 2)), "closed_loop_radius"),
    ("closed_loop_mid", "nan", "closed_loop_mid"),
    ("closed_loop_mid", "unstable", "spectral radius"),
    ("gain", "nan", "gain K"),
    ("error_box", "inf", "error_box"),
    ("input_box", "nan", "input_box"),
    ("max_iterations", 0, "MAX_SET_ITERATIONS"),
    ("max_iterations", 2.5, "max_iterations"),
]


@pytest.mark.parametrize(("key", "how", "named"), ROBUST_CASES,
                         ids=[f"{k}-{h!r}"[:40] for k, h, _ in ROBUST_CASES])
def test_the_robust_terminal_set_refuses_before_any_lp(
        circle: SimpleNamespace, monkeypatch: pytest.MonkeyPatch, key: str, how: object,
        named: str) -> None:
    monkeypatch.setattr(robust_terminal_module, "_lp_max", _never("a linear program"))
    base = _terminal_case(circle)
    arguments = {"closed_loop_mid": base["closed_loop"], "closed_loop_radius": np.zeros((3, 3)),
                 "gain": base["gain"], "error_box": base["error_box"],
                 "input_box": base["input_box"]}
    arguments[key] = _spoil(arguments.get(key), how)
    with pytest.raises(RlmpcError) as error:
        robust_admissible_set(**arguments)
    assert isinstance(error.value, (ParameterError, SetComputationError))
    _refused(error, named)


def test_a_zero_radius_is_still_certified(circle: SimpleNamespace) -> None:
    """The refusals above leave the valid case alone: a point interval (radius 0) of the
    circle's own closed loop gives a certified O inside the region."""
    base = _terminal_case(circle)
    terminal = robust_admissible_set(base["closed_loop"], np.zeros((3, 3)), base["gain"],
                                     base["error_box"], base["input_box"])
    assert terminal.certified and terminal.certificate < 0.0


# -------------------------------------------------------------------------------- intervals

@pytest.mark.parametrize(("lower", "upper", "named"), [
    (1.0, 0.0, "lower <= upper"),
    (NAN, 1.0, "finite"),
    (0.0, NAN, "finite"),
    (-INF, 1.0, "finite"),
    (0.0, INF, "finite"),
    ([0.0, 2.0], [1.0, 1.0], "entry (1,)"),
    ([[0.0, 0.0]], [[1.0, NAN]], "entry (0, 1)"),
    ("a", 1.0, "numeric"),
    (None, 1.0, "finite"),
])
def test_an_interval_refuses_bounds_it_cannot_enclose_with(lower: object, upper: object,
                                                          named: str) -> None:
    with pytest.raises(ParameterError) as error:
        Interval(lower, upper)  # type: ignore[arg-type]
    _refused(error, named)


def test_an_interval_refuses_bounds_of_two_shapes() -> None:
    with pytest.raises(ShapeError, match=r"\(2,\) and upper \(3,\)"):
        Interval([0.0, 1.0], [1.0, 2.0, 3.0])


@pytest.mark.parametrize("value", [Fraction(10**400, 3), -Fraction(10**400, 3), 10**309,
                                   Fraction(np.finfo(np.float64).max), 0.5, True, "1/3", None])
def test_rational_refuses_what_it_cannot_enclose_finitely(value: object) -> None:
    with pytest.raises(ParameterError) as error:
        Interval.rational(value)  # type: ignore[arg-type]
    _refused(error, "Interval.rational")


@pytest.mark.parametrize("value", [Fraction(1, 3), Fraction(-2, 7), Fraction(10**300, 3),
                                   Fraction(1, 10**400), 10**308, 0])
def test_rational_encloses_the_exact_value(value: Fraction | int) -> None:
    """Outward rounding kept: the enclosure's bounds, as exact rationals, lie either side."""
    interval = Interval.rational(value)
    lo, hi = float(interval.lo), float(interval.hi)
    assert math.isfinite(lo) and math.isfinite(hi)
    assert Fraction(lo) < Fraction(value) < Fraction(hi)


def test_operations_on_valid_intervals_are_not_refused() -> None:
    """Results of the arithmetic stay intervals (lo <= hi), also where an operand is a
    point: the checks sit on what callers give, not inside the operations."""
    x = Interval([-1.0, 0.5], [2.0, 0.5])
    y = x * x - x / Interval(1.0, 2.0) + 0.5
    assert np.all(y.lo <= y.hi)
    assert np.all(y.contains(np.array([1.0, 0.5]) ** 2 - np.array([1.0, 0.5]) / 1.5 + 0.5))


# ------------------------------------------- the other public functions of the set layer

def _other_cases() -> list[tuple[str, Any, str]]:
    from rlmpc.control.adaptive import SlipAdaptiveController
    from rlmpc.control.controller import LMPC
    from rlmpc.control.envelope import (
        check_envelope_vertices,
        check_tube_feedforward,
        profile_limits,
    )
    from rlmpc.control.laguerre import LaguerreBasis
    from rlmpc.model.interval_model import interval_enclosure
    from rlmpc.model.problem import paper_problem
    from rlmpc.sets.mrpi import minimal_rpi_approximation, rakovic_m
    from rlmpc.sets.tube import TubeMembership, check_invariance, step_tightening

    problem = paper_problem("zoh")
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    a_k, d = lqr.closed_loop, problem.disturbance
    z = Zonotope.box(-0.05 * np.ones(3), 0.05 * np.ones(3))
    envelope = SpeedEnvelope((0.5, 0.6), (-0.2, -0.1))
    return [
        ("enclosure grid 0", lambda: interval_enclosure(problem.model, envelope, 0),
         "MAX_ENCLOSURE_GRID"),
        ("enclosure grid 1", lambda: interval_enclosure(problem.model, envelope, 1),
         "MAX_ENCLOSURE_GRID"),
        ("enclosure grid True", lambda: interval_enclosure(problem.model, envelope, True),
         "MAX_ENCLOSURE_GRID"),
        ("enclosure grid 10**6", lambda: interval_enclosure(problem.model, envelope, 10**6),
         "MAX_ENCLOSURE_GRID"),
        ("enclosure model", lambda: interval_enclosure(None, envelope), "ErrorModel"),
        ("enclosure envelope", lambda: interval_enclosure(problem.model, (0.5, 0.6)),
         "SpeedEnvelope"),
        ("closed loop gain", lambda: interval_enclosure(problem.model, envelope, 2
                                                         ).closed_loop(np.ones((3, 2))),
         "gain K"),
        ("mrpi nan A_K", lambda: minimal_rpi_approximation(a_k * NAN, d), "A_K"),
        ("mrpi W None", lambda: minimal_rpi_approximation(a_k, None), "Zonotope"),
        ("mrpi W in R^2", lambda: minimal_rpi_approximation(
            a_k, Zonotope.box([-1.0, -1.0], [1.0, 1.0])), "R^3"),
        ("mrpi max_terms 0", lambda: minimal_rpi_approximation(a_k, d, max_terms=0),
         "MAX_SET_ITERATIONS"),
        ("mrpi max_terms True", lambda: minimal_rpi_approximation(a_k, d, max_terms=True),
         "bool"),
        ("mrpi epsilon True", lambda: minimal_rpi_approximation(a_k, d, epsilon=True),
         "truth value"),
        ("rakovic_m s 1.5", lambda: rakovic_m(a_k, d, 1.5), "float"),
        ("invariance nan A_K", lambda: check_invariance(a_k * NAN, z, d), "A_K"),
        ("invariance tolerance", lambda: check_invariance(a_k, z, d, NAN), "tolerance"),
        ("invariance D None", lambda: check_invariance(a_k, z, None), "Zonotope"),
        ("step tightening horizon", lambda: step_tightening(np.ones(2), lqr.k, a_k, z, d, -1),
         "MAX_HORIZON"),
        ("membership tolerance", lambda: TubeMembership(z, tolerance=NAN), "tolerance"),
        ("membership inner 0", lambda: TubeMembership(z, inner_generators=0),
         "inner_generators"),
        ("box text", lambda: Zonotope.box("ab", "cd"), "box lower bound"),
        ("linear map shape", lambda: z.linear_map(np.eye(2)), "linear map"),
        ("sum of dimensions", lambda: z + Zonotope.box([-1.0, -1.0], [1.0, 1.0]), "R^3"),
        ("sample count", lambda: z.sample(np.random.default_rng(0), -1, False), "count"),
        ("pulse inputs", lambda: LaguerreBasis.pulse(10**9, 15), "inputs"),
        ("functions steps", lambda: LaguerreBasis().functions(-1), "steps"),
        ("adaptive build", lambda: SlipAdaptiveController(problem, 3), "build"),
        ("adaptive estimator", lambda: SlipAdaptiveController(problem, LMPC, estimator=3),
         "estimator"),
        ("adaptive step", lambda: SlipAdaptiveController(problem, LMPC, redesign_step=True),
         "redesign_step"),
        ("profile limits", lambda: profile_limits(None, None, 0.2), "SpeedLimits"),
        ("tube feedforward", lambda: check_tube_feedforward(problem, None), "EnvelopeTube"),
        ("envelope vertices Z", lambda: check_envelope_vertices(
            lqr.k, None, d, problem.model, envelope), "Zonotope"),
        ("envelope vertices tolerance", lambda: check_envelope_vertices(
            lqr.k, z, d, problem.model, envelope, NAN), "tolerance"),
        ("envelope vertices gain", lambda: check_envelope_vertices(
            np.ones((2, 2)), z, d, problem.model, envelope), "gain K"),
    ]


OTHER_CASES = _other_cases()


@pytest.mark.parametrize(("call", "named"), [(c, n) for _, c, n in OTHER_CASES],
                         ids=[name for name, _, _ in OTHER_CASES])
def test_other_set_functions_refuse_with_a_typed_error(call: Any, named: str) -> None:
    with pytest.raises(ParameterError) as error:
        call()
    _refused(error, named)
