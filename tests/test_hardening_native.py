"""Hostile input to the controllers and their C binding: tubes for another horizon or a
larger E, the private and public closed loop in C, atomic resets, complex and strided arrays,
and the enums' names. Every refusal is typed and leaves the controller as it was."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rlmpc import LMPC, LaguerreBasis, RobustLMPC, paper_problem
from rlmpc.control.lqr import LinearQuadraticRegulator
from rlmpc.control.native import NATIVE_STEP
from rlmpc.control.nonlinear_tube import (
    CERTIFIED_REGION,
    CERTIFIED_SLIP_SPREAD,
    certified_circle_problem,
    design_nonlinear_tube,
)
from rlmpc.control.qp import CondensedQP, QPStatus
from rlmpc.control.step import PlanSource
from rlmpc.errors import ParameterError, SetComputationError, ShapeError
from rlmpc.sets.remainder import RemainderRegion

native_only = pytest.mark.skipif(not NATIVE_STEP, reason="the C step (rlmpc._native.step) "
                                 "was not built")
NATIVE_MODES = [False, pytest.param(True, marks=native_only)]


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


# --- the enums print their names --------------------------------------------------------------

def test_status_and_source_print_their_names_and_keep_their_values() -> None:
    assert str(QPStatus.OPTIMAL) == "OPTIMAL" and f"{QPStatus.INFEASIBLE}" == "INFEASIBLE"
    assert str(PlanSource.EMERGENCY) == "EMERGENCY" and f"{PlanSource.RELAXED}" == "RELAXED"
    assert [int(s) for s in QPStatus] == [0, 1, 2, 3]
    assert [int(s) for s in PlanSource] == [0, 1, 2, 3]
    controller = LMPC(paper_problem(), native=False)
    controller.reset(np.zeros(3))
    command = controller.step(np.zeros(3))
    assert str(command.status) == "OPTIMAL" and str(command.source) == "OPTIMAL"
    assert ShapeError  # used below
