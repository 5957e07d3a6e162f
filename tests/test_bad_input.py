"""Every bad input raises a typed rlmpc error whose message names the offending value.

Each check asserts three things: the error derives from :class:`rlmpc.RlmpcError`, it is the
most specific class the library defines for that mistake, and ``str(error)`` contains the
bad value (``pytest.raises(..., match=...)``). ``test_valid_defaults_do_not_raise`` makes
sure the validation is not so strict that the library's own defaults are refused.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

import rlmpc
from rlmpc import (
    LMPC,
    CircleReference,
    DifferentialDriveRobot,
    EmptyTightenedSetError,
    ErrorModel,
    ExperimentConfig,
    LaguerreBasis,
    LinearQuadraticRegulator,
    MeasurementError,
    NotStabilisableError,
    ParameterError,
    RlmpcError,
    RobustLMPC,
    SetComputationError,
    ShapeError,
    TrackingProblem,
    Zonotope,
    draw_slips,
    paper_problem,
    slip_disturbance_set,
)


def _number(value: float) -> str:
    """Regex matching ``value`` the way the library prints a float (e.g. 1.5, -0.1, nan)."""
    return re.escape(str(float(value)))


def _assert_typed(error: BaseException, cls: type[RlmpcError]) -> None:
    assert isinstance(error, RlmpcError)
    assert isinstance(error, cls)


# --------------------------------------------------------------------------- error classes


def test_error_hierarchy() -> None:
    for cls in (ParameterError, ShapeError, MeasurementError, NotStabilisableError,
                SetComputationError, EmptyTightenedSetError, rlmpc.SolverError):
        assert issubclass(cls, RlmpcError)
    assert issubclass(ShapeError, ParameterError)
    assert issubclass(EmptyTightenedSetError, SetComputationError)
    assert not issubclass(SetComputationError, ParameterError)


# --------------------------------------------------------------------------- robot


@pytest.mark.parametrize("side", ["slip_left", "slip_right"])
@pytest.mark.parametrize("slip", [-0.1, 1.0, 1.5, math.nan, math.inf])
def test_slip_outside_unit_interval(side: str, slip: float) -> None:
    with pytest.raises(ParameterError, match=_number(slip)) as info:
        DifferentialDriveRobot(**{side: slip})
    _assert_typed(info.value, ParameterError)
    assert side in str(info.value)


@pytest.mark.parametrize("side", ["slip_left", "slip_right"])
def test_slip_not_a_number(side: str) -> None:
    with pytest.raises(ParameterError, match="'much'"):
        DifferentialDriveRobot(**{side: "much"})


@pytest.mark.parametrize("name", ["wheel_radius", "track_width"])
@pytest.mark.parametrize("value", [0.0, -0.05, -1.0])
def test_geometry_not_positive(name: str, value: float) -> None:
    with pytest.raises(ParameterError, match=_number(value)) as info:
        DifferentialDriveRobot(**{name: value})
    _assert_typed(info.value, ParameterError)
    assert name in str(info.value)


@pytest.mark.parametrize("name", ["radius", "angular_rate"])
@pytest.mark.parametrize("value", [0.0, -3.0])
def test_reference_not_positive(name: str, value: float) -> None:
    with pytest.raises(ParameterError, match=_number(value)):
        CircleReference(**{name: value})


# --------------------------------------------------------------------------- Laguerre basis


@pytest.mark.parametrize("pole", [-0.1, 1.0, 2, math.nan])
def test_laguerre_pole_outside_unit_interval(pole: float) -> None:
    with pytest.raises(ParameterError, match=_number(pole)) as info:
        LaguerreBasis(pole=pole)
    _assert_typed(info.value, ParameterError)
    assert "pole" in str(info.value)


@pytest.mark.parametrize("order", [0, -1, 1.5, True])
@pytest.mark.parametrize("position", [0, 1])
def test_laguerre_order_not_positive_integer(order: object, position: int) -> None:
    orders = [2, 2]
    orders[position] = order  # type: ignore[call-overload]
    with pytest.raises(ParameterError, match=re.escape(f"got {order!r}")) as info:
        LaguerreBasis(orders=tuple(orders))
    _assert_typed(info.value, ParameterError)
    assert f"input {position}" in str(info.value)


@pytest.mark.parametrize("horizon", [0, -5, 2.5])
def test_laguerre_horizon_below_one(horizon: object) -> None:
    with pytest.raises(ParameterError, match=re.escape(f"got {horizon!r}")) as info:
        LaguerreBasis(horizon=horizon)  # type: ignore[arg-type]
    _assert_typed(info.value, ParameterError)
    assert "horizon" in str(info.value)


@pytest.mark.parametrize("orders", [(), []])
def test_laguerre_empty_orders(orders: object) -> None:
    with pytest.raises(ParameterError, match=re.escape("[]")):
        LaguerreBasis(orders=orders)  # type: ignore[arg-type]


def test_laguerre_orders_not_a_sequence() -> None:
    with pytest.raises(ParameterError, match="2"):
        LaguerreBasis(orders=2)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- error model


@pytest.mark.parametrize("ts", [0.0, -0.2, math.nan])
def test_error_model_sampling_time(ts: float) -> None:
    with pytest.raises(ParameterError, match=_number(ts)) as info:
        ErrorModel(ts=ts)
    _assert_typed(info.value, ParameterError)
    assert "ts" in str(info.value)


@pytest.mark.parametrize("scheme", ["rk4", "Euler", "", "zero-order-hold"])
def test_error_model_discretisation(scheme: str) -> None:
    with pytest.raises(ParameterError, match=re.escape(repr(scheme))) as info:
        ErrorModel(discretisation=scheme)  # type: ignore[arg-type]
    _assert_typed(info.value, ParameterError)


def test_paper_problem_bad_discretisation() -> None:
    with pytest.raises(ParameterError, match="'backward'"):
        paper_problem("backward")


# --------------------------------------------------------------------------- tracking problem


def test_q_not_symmetric() -> None:
    q = np.diag([1.0, 1.0, 1.0])
    q[0, 1] = 0.5
    with pytest.raises(ParameterError, match="symmetric") as info:
        TrackingProblem(q=q)
    _assert_typed(info.value, ParameterError)
    assert not isinstance(info.value, ShapeError)
    assert "Q" in str(info.value) and "0.5" in str(info.value)


def test_q_negative_eigenvalue() -> None:
    with pytest.raises(ParameterError, match="smallest eigenvalue is -2") as info:
        TrackingProblem(q=np.diag([1.0, 1.0, -2.0]))
    _assert_typed(info.value, ParameterError)
    assert "Q" in str(info.value)


def test_r_not_symmetric() -> None:
    with pytest.raises(ParameterError, match=r"R must be symmetric.*0\.3") as info:
        TrackingProblem(r=[[1.0, 0.3], [0.0, 1.0]])
    _assert_typed(info.value, ParameterError)


@pytest.mark.parametrize(
    ("r", "lowest"),
    [(np.diag([1.0, 0.0]), "0"), (-np.eye(2), "-1"), (np.diag([1.0, -0.5]), "-0.5"),
     (np.zeros((2, 2)), "0")],
)
def test_r_not_positive_definite(r: np.ndarray, lowest: str) -> None:
    with pytest.raises(ParameterError, match=f"smallest eigenvalue is {re.escape(lowest)}"
                       r"(;|$)") as info:
        TrackingProblem(r=r)
    _assert_typed(info.value, ParameterError)
    assert "R must be positive definite" in str(info.value)


def test_q_positive_semidefinite_is_accepted() -> None:
    # Q only needs to be PSD (the paper's weight on e_theta is tiny); R must be PD.
    problem = TrackingProblem(q=np.diag([1.0, 1.0, 0.0]))
    assert problem.q[2, 2] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "shape"),
    [
        ({"q": np.eye(2)}, "(2, 2)"),
        ({"q": np.ones(3)}, "(3,)"),
        ({"r": np.eye(3)}, "(3, 3)"),
        ({"error_limit": [0.5, 0.5]}, "(2,)"),
        ({"error_limit": [[0.5, 0.5, 0.5]]}, "(1, 3)"),
    ],
)
def test_problem_wrong_shapes(kwargs: dict, shape: str) -> None:
    with pytest.raises(ShapeError, match=re.escape(f"got shape {shape}")) as info:
        TrackingProblem(**kwargs)
    _assert_typed(info.value, ShapeError)


@pytest.mark.parametrize("limit", [[0.5, 0.0, 0.5], [-0.1, 0.5, 0.5], [0.5, 0.5, -2.0]])
def test_error_limit_not_positive(limit: list[float]) -> None:
    with pytest.raises(ParameterError, match=re.escape(str([float(v) for v in limit]))) as info:
        TrackingProblem(error_limit=limit)
    _assert_typed(info.value, ParameterError)
    assert "error_limit" in str(info.value)


def test_error_limit_not_finite() -> None:
    with pytest.raises(ParameterError, match="nan"):
        TrackingProblem(error_limit=[0.5, math.nan, 0.5])


@pytest.mark.parametrize("bounds", [(20.0, -20.0), (5.0, 5.0), (30.0, 16.0)])
def test_wheel_speed_bounds_min_not_below_max(bounds: tuple[float, float]) -> None:
    with pytest.raises(ParameterError, match=re.escape(str(bounds))) as info:
        TrackingProblem(wheel_speed_bounds=bounds)
    _assert_typed(info.value, ParameterError)
    assert "min < max" in str(info.value)


def test_wheel_speed_bounds_not_finite() -> None:
    with pytest.raises(ParameterError, match="inf"):
        TrackingProblem(wheel_speed_bounds=(-20.0, math.inf))


@pytest.mark.parametrize("bounds", [(-20.0, 0.0, 20.0), (20.0,), 20.0])
def test_wheel_speed_bounds_wrong_length(bounds: object) -> None:
    with pytest.raises(ParameterError, match="wheel_speed_bounds"):
        TrackingProblem(wheel_speed_bounds=bounds)  # type: ignore[arg-type]


@pytest.mark.parametrize("bounds", [(-10.0, 10.0), (-20.0, 13.0), (14.0, 20.0)])
def test_feedforward_outside_wheel_bounds(bounds: tuple[float, float]) -> None:
    # The paper circle needs about [14.2, 13.5] rad/s of feedforward.
    feedforward = paper_problem().model.feedforward
    assert 13.0 < feedforward.min() < 14.0 < feedforward.max() < 15.0
    with pytest.raises(ParameterError, match=re.escape(str(bounds))) as info:
        TrackingProblem(wheel_speed_bounds=bounds)
    _assert_typed(info.value, ParameterError)
    assert "feedforward" in str(info.value)
    assert "14.2065" in str(info.value)


def test_disturbance_not_a_zonotope_in_r3() -> None:
    with pytest.raises(ParameterError, match="R\\^3"):
        TrackingProblem(disturbance=Zonotope.box([-0.1, -0.1], [0.1, 0.1]))


# --------------------------------------------------------------------------- measurements


@pytest.fixture(scope="module", params=["LMPC", "RobustLMPC"])
def controller(request: pytest.FixtureRequest) -> LMPC | RobustLMPC:
    cls = {"LMPC": LMPC, "RobustLMPC": RobustLMPC}[request.param]
    return cls(paper_problem())


@pytest.mark.parametrize(
    ("measured", "shown"),
    [
        ([math.nan, 0.0, 0.0], "nan"),
        ([0.0, math.inf, 0.0], "inf"),
        ([0.0, 0.0, -math.inf], "-inf"),
        (np.array([0.1, math.nan, math.nan]), "nan"),
    ],
)
def test_step_with_non_finite_measurement(
    controller: LMPC | RobustLMPC, measured: list[float], shown: str
) -> None:
    controller.reset([-0.1, -0.2, -0.2])
    with pytest.raises(MeasurementError, match=re.escape(shown)) as info:
        controller.step(measured)
    _assert_typed(info.value, MeasurementError)
    # The controller is still usable after refusing the measurement.
    command = controller.step([-0.1, -0.2, -0.2])
    assert np.all(np.isfinite(command.wheel_speeds))


def test_robust_step_does_not_move_nominal_on_bad_measurement() -> None:
    controller = RobustLMPC(paper_problem())
    controller.reset([-0.1, -0.2, -0.2])
    before = controller.nominal.copy()
    with pytest.raises(MeasurementError):
        controller.step([math.nan, 0.0, 0.0])
    np.testing.assert_array_equal(controller.nominal, before)


def test_reset_with_non_finite_measurement(controller: LMPC | RobustLMPC) -> None:
    with pytest.raises(MeasurementError, match="nan"):
        controller.reset([0.0, math.nan, 0.0])


@pytest.mark.parametrize(
    ("measured", "shape"),
    [([0.1, 0.2], "(2,)"), ([0.1, 0.2, 0.3, 0.4], "(4,)"), ([[0.1, 0.2, 0.3]], "(1, 3)"),
     (0.1, "()")],
)
def test_step_with_wrong_length(
    controller: LMPC | RobustLMPC, measured: object, shape: str
) -> None:
    controller.reset([0.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match=re.escape(f"got shape {shape}")) as info:
        controller.step(measured)  # type: ignore[arg-type]
    _assert_typed(info.value, ShapeError)


@pytest.mark.parametrize("measured", [["a", "b", "c"], [[0.1, 0.2], 0.3, 0.4]])
def test_step_with_non_numeric_measurement(measured: object) -> None:
    controller = LMPC(paper_problem())
    controller.reset([0.0, 0.0, 0.0])
    with pytest.raises(RlmpcError):
        controller.step(measured)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- stabilisability


def test_not_stabilisable() -> None:
    a = np.diag([1.2, 0.5])
    b = np.array([[0.0], [1.0]])
    with pytest.raises(NotStabilisableError, match=r"eigenvalue 1\.2\b") as info:
        LinearQuadraticRegulator(a, b, np.eye(2), np.eye(1))
    _assert_typed(info.value, NotStabilisableError)


def test_not_stabilisable_on_unit_circle() -> None:
    # A mode exactly on the unit circle that no input reaches is not stabilisable either.
    a = np.diag([0.5, 1.0])
    b = np.array([[1.0], [0.0]])
    with pytest.raises(NotStabilisableError, match=r"eigenvalue 1\b"):
        LinearQuadraticRegulator(a, b, np.eye(2), np.eye(1))


def test_stable_uncontrollable_mode_is_fine() -> None:
    # The unreachable mode 0.5 is stable: (A, B) is stabilisable and the DARE solves.
    lqr = LinearQuadraticRegulator(np.diag([1.2, 0.5]), [[1.0], [0.0]], np.eye(2), np.eye(1))
    assert lqr.spectral_radius < 1.0


def test_lqr_shape_mismatch() -> None:
    with pytest.raises(ShapeError, match=re.escape("got shape (3, 1)")):
        LinearQuadraticRegulator(np.eye(2), np.ones((3, 1)), np.eye(2), np.eye(1))


# --------------------------------------------------------------------------- tube sets


@pytest.mark.parametrize(
    ("kwargs", "set_name"),
    [
        ({}, "E - Z"),
        ({"error_limit": [100.0, 100.0, 100.0]}, "U - K Z"),
    ],
)
def test_disturbance_too_large_for_tightening(kwargs: dict, set_name: str) -> None:
    problem = TrackingProblem(
        disturbance=Zonotope.box([-0.3, 0.0, -0.3], [0.3, 0.0, 0.3]), **kwargs
    )
    with pytest.raises(EmptyTightenedSetError, match=re.escape(set_name)) as info:
        RobustLMPC(problem)
    _assert_typed(info.value, SetComputationError)
    assert isinstance(info.value, EmptyTightenedSetError)
    assert "0.3" in str(info.value)  # the half-widths of D


def test_non_robust_lmpc_accepts_large_disturbance() -> None:
    # The same D is only a problem for the tube; plain LMPC does not use it.
    problem = TrackingProblem(disturbance=Zonotope.box([-0.3, 0.0, -0.3], [0.3, 0.0, 0.3]))
    LMPC(problem)


@pytest.mark.parametrize("spread", [[0.2, 0.0], [0.0, 0.9], [-0.01, 0.01], [0.85, 0.85]])
def test_slip_disturbance_set_spread(spread: list[float]) -> None:
    model = paper_problem().model
    with pytest.raises(ParameterError, match=re.escape(str([float(s) for s in spread]))) as info:
        slip_disturbance_set(model, spread, (-20.0, 20.0))
    _assert_typed(info.value, ParameterError)


def test_slip_disturbance_set_wrong_shape() -> None:
    with pytest.raises(ShapeError, match=re.escape("got shape (3,)")):
        slip_disturbance_set(paper_problem().model, [0.01, 0.01, 0.01], (-20.0, 20.0))


# --------------------------------------------------------------------------- experiment


@pytest.mark.parametrize(
    ("kwargs", "shown"),
    [
        ({"plant": "foo"}, "'foo'"),
        ({"plant": "Linear"}, "'Linear'"),
        ({"steps": 0}, "got 0"),
        ({"steps": -3}, "got -3"),
        ({"steps": 2.5}, "got 2.5"),
        ({"seed": -1}, "got -1"),
        ({"seed": 1.5}, "got 1.5"),
        ({"disturbance": "foo"}, "'foo'"),
        ({"disturbance_set": "ellipsoid"}, "'ellipsoid'"),
        ({"epsilon": 0.0}, "got 0.0"),
        ({"epsilon": -1.0}, "got -1.0"),
        ({"slip_spread": 1.5}, "got 1.5"),
        ({"slip_spread": -0.01}, "got -0.01"),
    ],
)
def test_experiment_config(kwargs: dict, shown: str) -> None:
    with pytest.raises(ParameterError, match=re.escape(shown)) as info:
        ExperimentConfig(**kwargs)
    _assert_typed(info.value, ParameterError)
    assert next(iter(kwargs)) in str(info.value)


def test_experiment_config_initial_error_shape() -> None:
    with pytest.raises(ShapeError, match=re.escape("got shape (2,)")):
        ExperimentConfig(initial_error=(0.1, 0.2))  # type: ignore[arg-type]


@pytest.mark.parametrize("spread", [[0.2, 0.0], [0.0, 0.85], [-0.01, 0.0]])
def test_draw_slips_spread(spread: list[float]) -> None:
    with pytest.raises(ParameterError, match=re.escape(str([float(s) for s in spread]))) as info:
        draw_slips([0.15, 0.15], spread, 10, 0)
    _assert_typed(info.value, ParameterError)


def test_run_experiment_nonlinear_spread_too_wide_for_nominal_slip() -> None:
    # 0.5 passes ExperimentConfig (it is in [0, 1)) but pushes the slip 0.15 below zero.
    config = ExperimentConfig(plant="nonlinear", steps=3, slip_spread=0.5)
    with pytest.raises(ParameterError, match=re.escape("[0.5, 0.5]")):
        rlmpc.run_experiment(config)


# --------------------------------------------------------------------------- zonotope


@pytest.mark.parametrize(
    ("lower", "upper"),
    [([1.0], [0.0]), ([0.0, 0.0, 0.0], [1.0, -1.0, 1.0]), ([-0.1, 0.2], [0.1, 0.1])],
)
def test_box_upper_below_lower(lower: list[float], upper: list[float]) -> None:
    with pytest.raises(ParameterError, match=re.escape(str(upper))) as info:
        Zonotope.box(lower, upper)
    _assert_typed(info.value, ParameterError)
    assert str(lower) in str(info.value)


def test_box_bounds_of_different_lengths() -> None:
    with pytest.raises(ParameterError, match=re.escape("(2,) and (1,)")):
        Zonotope.box([0.0, 0.0], [1.0])


def test_zonotope_generators_wrong_rows() -> None:
    with pytest.raises(ShapeError, match=re.escape("got shape (2, 2)")):
        Zonotope(np.zeros(3), np.eye(2))


# --------------------------------------------------------------------------- valid input


def test_valid_defaults_do_not_raise() -> None:
    robot = DifferentialDriveRobot()
    assert (robot.wheel_radius, robot.track_width) == (0.05, 0.15)
    # Boundary values that are allowed: zero slip, slip just below 1, pole 0, order 1, Np 1.
    DifferentialDriveRobot(slip_left=0.0, slip_right=0.999)
    CircleReference()
    model = ErrorModel()
    assert model.discretisation == "zoh"
    ErrorModel(discretisation="euler", ts=0.05)
    basis = LaguerreBasis()
    assert basis.size == 4
    assert LaguerreBasis(pole=0.0, orders=[1], horizon=1).size == 1
    assert LaguerreBasis(orders=(np.int64(3), 2)).orders == (3, 2)
    LaguerreBasis.pulse(2, 15)

    problem = TrackingProblem()
    paper = paper_problem()
    paper_problem("zoh")
    TrackingProblem(wheel_speed_bounds=(-15, 15), error_limit=(1, 1, 1))

    lmpc = LMPC(paper)
    robust = RobustLMPC(problem)
    assert (lmpc.decision_variables, robust.decision_variables) == (4, 4)
    for controller in (lmpc, robust):
        controller.reset((-0.1, -0.2, -0.2))
        command = controller.step(np.array([-0.1, -0.2, -0.2]))
        assert np.all(np.isfinite(command.wheel_speeds))
    assert robust.tube.check.invariant

    a, b = paper.model.matrices
    LinearQuadraticRegulator(a, b, paper.q, paper.r)

    config = ExperimentConfig()
    assert (config.plant, config.steps, config.seed) == ("linear", 160, 0)
    ExperimentConfig(plant="nonlinear", steps=1, seed=0, disturbance="vertex", slip_spread=0.0)

    d = slip_disturbance_set(paper.model, [0.01, 0.01], paper.wheel_speed_bounds)
    assert d.dim == 3 and d.order == 2
    slips = draw_slips([0.15, 0.15], [0.01, 0.01], 5, 0)
    assert slips.shape == (5, 2) and np.all((slips >= 0.14) & (slips <= 0.16))
    flat = Zonotope.box([-0.015, 0.0, -0.015], [0.015, 0.0, 0.015])
    assert flat.order == 2
    assert Zonotope.box([1.0], [1.0]).order == 0
