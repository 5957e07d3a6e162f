"""Hostile input to the controllers and their C binding: tubes for another horizon or a
larger E, the private and public closed loop in C, atomic resets, complex and strided arrays,
and the enums' names. Every refusal is typed and leaves the controller as it was."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from rlmpc import LMPC, LaguerreBasis, RobustLMPC, paper_problem
from rlmpc.control.lqr import LinearQuadraticRegulator
from rlmpc.control.native import NATIVE_STEP, NativeController, controller_spec
from rlmpc.control.nonlinear_tube import (
    CERTIFIED_REGION,
    CERTIFIED_SLIP_SPREAD,
    certified_circle_problem,
    design_nonlinear_tube,
)
from rlmpc.control.qp import CondensedQP, QPStatus
from rlmpc.control.step import GUARD_TOLERANCE, PlanSource
from rlmpc.errors import (
    ControllerStateError,
    MeasurementError,
    ParameterError,
    SetComputationError,
    ShapeError,
)
from rlmpc.model.paths import figure_eight_trajectory
from rlmpc.sets.remainder import RemainderRegion

native_only = pytest.mark.skipif(not NATIVE_STEP, reason="the C step (rlmpc._native.step) "
                                 "was not built")
NATIVE_MODES = [False, pytest.param(True, marks=native_only)]

PAPER = paper_problem()
EIGHT = dataclasses.replace(PAPER, model=dataclasses.replace(
    PAPER.model, reference=figure_eight_trajectory(6.0, 60.0, PAPER.model.ts)))
E0 = np.array([-0.1, -0.2, -0.2])


@pytest.fixture(scope="module")
def certified() -> tuple:
    """The shipped certified circle's problem, regulator, region and its tube for 15 steps."""
    problem = certified_circle_problem()
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    region = RemainderRegion(*(np.array(part) for part in CERTIFIED_REGION))
    return problem, lqr, region, design_nonlinear_tube(problem, lqr, region,
                                                       CERTIFIED_SLIP_SPREAD, 15)


# --- a tube for another horizon, or for a larger E ------------------------------------------

@pytest.mark.parametrize("native", NATIVE_MODES)
def test_a_tube_for_another_horizon_is_refused_naming_both(certified, native) -> None:
    problem, _, _, tube = certified
    with pytest.raises(ParameterError) as info:
        RobustLMPC(problem, LaguerreBasis(0.9, (2, 2), 30), tube=tube, native=native)
    message = str(info.value)
    assert "horizon 15" in message and "horizon 30" in message and "\n" not in message


def test_the_qp_refuses_boxes_for_another_horizon_before_daqp() -> None:
    problem = paper_problem()
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    basis = LaguerreBasis(0.9, (2, 2), 30)
    lower, upper = problem.feedback_bounds
    box = (np.tile(lower, (15, 1)), np.tile(upper, (15, 1)))
    with pytest.raises(ParameterError, match=r"\(1, 30, 2\)"):
        CondensedQP(a, b, problem.q, problem.r, lqr.p, basis,
                    (-problem.error_limit, problem.error_limit), box)
    with pytest.raises(ParameterError, match="input-step"):
        CondensedQP(a, b, problem.q, problem.r, lqr.p, basis, None,
                    (np.tile(lower, (30, 1)), np.tile(upper, (30, 1))), input_step_bounds=box)
    good = CondensedQP(a, b, problem.q, problem.r, lqr.p, basis, None,
                       (np.tile(lower, (30, 1)), np.tile(upper, (30, 1))))
    assert good.solve(np.array([0.01, 0.0, 0.0])).status is QPStatus.OPTIMAL


@pytest.mark.parametrize("native", NATIVE_MODES)
def test_a_tube_certified_for_a_larger_error_box_is_refused_as_a_design_would(
        certified, native) -> None:
    problem, lqr, region, tube = certified
    # E just wider than R_e, narrower than R_e + Z in every component
    reach = region.error_upper + 0.5 * tube.z.support(np.eye(3))
    smaller = dataclasses.replace(problem, error_limit=reach)
    with pytest.raises(ParameterError) as info:
        RobustLMPC(smaller, tube=tube, native=native)
    message = str(info.value)
    assert "\n" not in message and "problem's E [" in message
    assert any(f"in {name}," in message for name in ("e_x", "e_y", "e_theta"))
    with pytest.raises(SetComputationError, match="room"):  # the design in place refuses too
        design_nonlinear_tube(smaller, lqr, region, CERTIFIED_SLIP_SPREAD, 15)
    # the problem it was certified for is accepted, and its first step is on the plan
    controller = RobustLMPC(problem, tube=tube, native=native)
    controller.reset(np.zeros(3))
    assert controller.step(np.zeros(3)).status is QPStatus.OPTIMAL


def test_an_envelope_tube_for_a_larger_error_box_is_refused() -> None:
    tube = RobustLMPC(EIGHT, native=False).tube
    half = dataclasses.replace(EIGHT, error_limit=EIGHT.error_limit * 0.5)
    with pytest.raises(ParameterError, match="E - Z") as info:
        RobustLMPC(half, tube=tube, native=False)
    assert "\n" not in str(info.value)
    own = RobustLMPC(half, native=False).tube  # designed for it: E - Z of the smaller E
    assert np.all(own.error_upper < tube.error_upper)
    RobustLMPC(EIGHT, tube=tube, native=False)  # the problem it was designed for


# --- the enums print their names --------------------------------------------------------------

def test_status_and_source_print_their_names_and_keep_their_values() -> None:
    assert str(QPStatus.OPTIMAL) == "OPTIMAL" and f"{QPStatus.INFEASIBLE}" == "INFEASIBLE"
    assert str(PlanSource.EMERGENCY) == "EMERGENCY" and f"{PlanSource.RELAXED}" == "RELAXED"
    assert [int(s) for s in QPStatus] == [0, 1, 2, 3]
    assert [int(s) for s in PlanSource] == [0, 1, 2, 3, 4]
    controller = LMPC(paper_problem(), native=False)
    controller.reset(np.zeros(3))
    command = controller.step(np.zeros(3))
    assert str(command.status) == "OPTIMAL" and str(command.source) == "OPTIMAL"


# --- the closed loop in C: private binding and public method ---------------------------------



def _run_buffers(steps: int, outputs: int) -> list:
    return [np.zeros((steps + 1, 3)), np.zeros((steps + 1, 3)), np.zeros((steps, outputs)),
            np.zeros((steps, 5), dtype=np.int32), np.zeros(steps), np.zeros(steps)]


@native_only
def test_the_binding_refuses_sizes_that_would_overflow_before_touching_a_buffer() -> None:
    binding = NativeController(controller_spec(LMPC(PAPER, native=False), GUARD_TOLERANCE))
    assert binding.reset(E0, None, 0) == 0
    maps = np.zeros(15)
    empty = [np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int32), np.zeros(0),
             np.zeros(0)]
    for steps in (2**62, 2**61 + 1, 2**63 - 1, 10**8 + 1):
        with pytest.raises(ValueError, match="steps must be"):
            binding.run_linear(maps, np.zeros(0), steps, *empty)
    with pytest.raises(OverflowError):
        binding.run_linear(maps, np.zeros(0), 2**64, *empty)
    # the sizes must hold exactly: one buffer short, or of another dtype, or read-only
    steps = 4
    good = _run_buffers(steps, 4)
    offsets = np.zeros((steps, 3))
    for i, bad in enumerate([np.zeros((steps, 3)), np.zeros((steps + 2, 3)), np.zeros((steps, 3)),
                             np.zeros((steps, 5)), np.zeros(steps - 1), np.zeros(steps + 1)]):
        buffers = list(good)
        buffers[i] = bad
        with pytest.raises(ValueError, match="must be"):
            binding.run_linear(maps, offsets, steps, *buffers)
    read_only = _run_buffers(steps, 4)
    read_only[0].flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):  # NumPy's refusal to export it
        binding.run_linear(maps, offsets, steps, *read_only)
    with pytest.raises(ValueError, match="maps_t"):
        binding.run_linear(np.zeros(14), offsets, steps, *good)
    with pytest.raises(ValueError, match="out must"):
        binding.step(E0, np.zeros(4, dtype=np.int64))  # 32 bytes, but not float64
    assert binding.run_linear(maps, offsets, steps, *good) == (steps, 0)


@pytest.mark.parametrize("robust", [False, True], ids=["lmpc", "robust"])
@native_only
def test_public_run_linear_refuses_bad_arguments_before_calling_c(robust) -> None:
    controller = (RobustLMPC if robust else LMPC)(PAPER, native=True)
    maps = np.zeros((1, 5, 3))
    with pytest.raises(ControllerStateError):
        controller.run_linear(maps, np.zeros((3, 3)), E0, 3)  # before reset
    controller.reset(E0)
    for steps in (-1, 0, 2.5, "3", True, None, 10**30, np.float64(3.0)):
        with pytest.raises(ParameterError, match="steps must be an integer"):
            controller.run_linear(maps, np.zeros((3, 3)), E0, steps)  # type: ignore[arg-type]
    for bad_maps in (np.zeros((4, 3)), np.zeros((3, 5, 2)), np.zeros((2, 5, 3)),
                     np.zeros((1, 5, 3), dtype=complex), "maps", np.full((5, 3), np.nan)):
        with pytest.raises(ShapeError, match="maps must be"):
            controller.run_linear(bad_maps, np.zeros((3, 3)), E0, 3)
    for bad_offsets in (np.zeros((2, 3)), np.zeros(9), np.zeros((3, 3), dtype=complex)):
        with pytest.raises(ShapeError, match="offsets must be"):
            controller.run_linear(maps, bad_offsets, E0, 3)
    with pytest.raises(MeasurementError):
        controller.run_linear(maps, np.zeros((3, 3)), np.array([np.inf, 0.0, 0.0]), 3)
    assert controller.sample == 0  # nothing ran
    # a strided map is copied, and the run is the one of the contiguous map
    a, b = PAPER.model.matrices
    plant_map = np.ascontiguousarray(np.hstack([a, b]).T)  # e+ = [A B] [e; w], no offset
    strided = np.repeat(plant_map[np.newaxis], 2, axis=0)[::2]
    run = controller.run_linear(strided, np.zeros((3, 3)), E0, 3)
    again = (RobustLMPC if robust else LMPC)(PAPER, native=True)
    again.reset(E0)
    reference = again.run_linear(plant_map, np.zeros((3, 3)), E0, 3)
    np.testing.assert_array_equal(run.outputs, reference.outputs)


# --- reset is atomic; complex and strided arrays ----------------------------------------------

BAD_RESETS = [
    {"wheel_speeds": [1.0, 2.0, 3.0]}, {"wheel_speeds": [np.nan, 0.0]},
    {"wheel_speeds": np.array([1.0 + 1.0j, 2.0])}, {"wheel_speeds": "fast"},
    {"error": np.array([0.1 + 0.0j, 0.0, 0.0])}, {"error": [0.1, np.inf, 0.0]},
    {"start": -1}, {"start": "3"}, {"start": 2.5},
]


@pytest.mark.parametrize("native", NATIVE_MODES)
@pytest.mark.parametrize("robust", [False, True], ids=["lmpc", "robust"])
@pytest.mark.parametrize("problem", [PAPER, EIGHT], ids=["circle", "eight"])
def test_a_refused_reset_changes_nothing(problem, robust, native) -> None:
    kind = RobustLMPC if robust else LMPC
    seen, fresh = kind(problem, native=native), kind(problem, native=native)
    errors = [E0, np.array([-0.05, -0.15, -0.1]), np.array([0.02, -0.1, 0.05])]
    for controller in (seen, fresh):
        controller.reset(E0, wheel_speeds=[5.0, 5.0], start=3 if problem is EIGHT else 0)
        controller.step(errors[0])
    for bad in BAD_RESETS:
        arguments = {"error": errors[1], **bad}
        with pytest.raises((ParameterError, MeasurementError)):
            seen.reset(arguments.pop("error"), **arguments)
    assert seen.sample == fresh.sample
    for e in errors[1:]:
        left, right = seen.step(e), fresh.step(e)
        np.testing.assert_array_equal(left.wheel_speeds, right.wheel_speeds)
        np.testing.assert_array_equal(left.nominal_feedback, right.nominal_feedback)
        if robust:
            np.testing.assert_array_equal(seen.nominal, fresh.nominal)


def test_a_refused_first_reset_leaves_the_controller_not_ready() -> None:
    controller = LMPC(PAPER, native=False)
    with pytest.raises(ShapeError):
        controller.reset(E0, wheel_speeds=[1.0])
    with pytest.raises(ControllerStateError):
        controller.step(E0)


@pytest.mark.parametrize("native", NATIVE_MODES)
@pytest.mark.parametrize("robust", [False, True], ids=["lmpc", "robust"])
def test_complex_errors_are_refused_without_a_warning(robust, native) -> None:
    controller = (RobustLMPC if robust else LMPC)(PAPER, native=native)
    controller.reset(E0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning: refused before any conversion
        for value in (E0.astype(complex), E0.astype(np.complex64), [0.1, 0.0, 1j]):
            with pytest.raises(ShapeError, match="3 real numbers"):
                controller.step(value)
            with pytest.raises(ShapeError, match="3 real numbers"):
                controller.reset(value)
    assert controller.sample == 0


@pytest.mark.parametrize("native", NATIVE_MODES)
@pytest.mark.parametrize("robust", [False, True], ids=["lmpc", "robust"])
def test_strided_arrays_are_copied_and_act_as_their_contiguous_copy(robust, native) -> None:
    kind = RobustLMPC if robust else LMPC
    strided, plain = kind(PAPER, native=native), kind(PAPER, native=native)
    wide = np.zeros(6)
    wide[::2] = E0
    view = wide[::2]
    assert not view.flags.c_contiguous
    speeds = np.array([14.0, 0.0, 13.0, 0.0])[::2]
    strided.reset(view, wheel_speeds=speeds)
    plain.reset(E0.copy(), wheel_speeds=np.array([14.0, 13.0]))
    np.testing.assert_array_equal(strided.previous_wheel_speeds, plain.previous_wheel_speeds)
    left, right = strided.step(view), plain.step(E0.copy())
    np.testing.assert_array_equal(left.wheel_speeds, right.wheel_speeds)
    assert view.base is wide and np.array_equal(view, E0)  # the caller's array is untouched
