"""The certified nonlinear tube: its fixed point and facet certificate, the refusal where none
fits, the terminal set's invariance, and adversarial-slip runs on the exact robot."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from rlmpc.control.lqr import LinearQuadraticRegulator
from rlmpc.control.nonlinear_tube import design_nonlinear_tube
from rlmpc.errors import SetComputationError
from rlmpc.model.problem import paper_problem
from rlmpc.sets.remainder import RemainderRegion, remainder_bound
from rlmpc.sets.terminal import recursive_feasibility
from rlmpc.sets.tube import check_invariance
from rlmpc.studies.certified import (
    CampaignCounts,
    certified_controller,
    initial_errors,
    run_adversarial,
)

PROBLEM, TUBE, CONTROLLER = certified_controller(native=False)


def test_z_is_certified_against_the_bound_recomputed_for_it() -> None:
    a, b = PROBLEM.model.matrices
    lqr = LinearQuadraticRegulator(a, b, PROBLEM.q, PROBLEM.r)
    bound = remainder_bound(PROBLEM.model, lqr.k, TUBE.z, TUBE.region, TUBE.slip_spread)
    check = check_invariance(lqr.closed_loop, TUBE.z, bound.slip_set + bound.set, tolerance=0.0)
    assert check.invariant and check.max_violation < 0.0
    assert check.facets > 1000  # every facet of Z, not a sufficient condition
    # the region plus Z lies in E, the region's inputs plus K Z in U
    assert np.all(TUBE.region.error_upper + TUBE.z.support(np.eye(3)) < PROBLEM.error_limit)
    assert np.all(TUBE.region.error_lower - TUBE.z.support(-np.eye(3)) > -PROBLEM.error_limit)
    low, high = PROBLEM.feedback_bounds
    kz = TUBE.z.linear_map(lqr.k)
    assert np.all(TUBE.region.input_upper + kz.support(np.eye(2)) < high)
    assert np.all(TUBE.region.input_lower - kz.support(-np.eye(2)) > low)


def test_no_fixed_point_is_a_one_line_error_naming_the_component() -> None:
    problem = paper_problem("euler")
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    region = RemainderRegion.symmetric([0.1, 0.1, 0.1], [2.0, 2.0])
    with pytest.raises(SetComputationError) as info:
        design_nonlinear_tube(problem, lqr, region, (0.01, 0.01), 15)
    message = str(info.value)
    assert "\n" not in message and "ZOH" in message and "room" in message
    assert any(name in message for name in ("e_x", "e_y", "e_theta", "u_l", "u_r"))


def test_the_terminal_set_is_invariant_under_the_terminal_law_and_inside_the_region() -> None:
    terminal, k, a_k = TUBE.terminal, TUBE.gain, TUBE.tightening.closed_loop
    rows, offsets = terminal.normals, terminal.offsets
    region = TUBE.region

    def most(c: np.ndarray) -> float:
        result = scipy.optimize.linprog(-c, A_ub=rows, b_ub=offsets,
                                        bounds=[(None, None)] * 3, method="highs")
        assert result.status == 0
        return float(-result.fun)

    for row, level in zip(rows, offsets, strict=True):  # A_K O subseteq O
        assert most(row @ a_k) <= level + 1e-9
    for j in range(3):  # O subseteq R_e
        assert most(np.eye(3)[j]) <= region.error_upper[j] + 1e-12
        assert most(-np.eye(3)[j]) <= -region.error_lower[j] + 1e-12
    for j in range(2):  # K O subseteq R_u
        assert most(k[j]) <= region.input_upper[j] + 1e-12
        assert most(-k[j]) <= -region.input_lower[j] + 1e-12


def test_the_shifted_laguerre_plan_is_not_a_valid_terminal_candidate() -> None:
    """The fact that keeps Mayne, Seron and Rakovic's argument from carrying over (module
    docstring of rlmpc.sets.terminal): at most vertices of the feasible polytope the shifted
    plan is infeasible at the successor; the vertex test counts how many successors are
    feasible at all."""
    a, b = PROBLEM.model.matrices
    report = recursive_feasibility(CONTROLLER.qp, a, b, CONTROLLER._planner.first,
                                   CONTROLLER.basis.shift,
                                   (TUBE.region.error_lower, TUBE.region.error_upper),
                                   directions=120)
    print(f"\n{report}")
    assert report.vertices > 20
    assert report.shifted_feasible < report.vertices


@pytest.mark.parametrize("mode", ["bang_bang", "greedy"])
def test_adversarial_slip_never_leaves_the_tube(mode: str) -> None:
    rng = np.random.default_rng(3)
    counts = CampaignCounts()
    for e0 in initial_errors(TUBE, 6, rng):
        run_adversarial(PROBLEM, TUBE, CONTROLLER, e0, 160, mode, rng, counts)
    print(f"\n{mode}: {counts}")
    assert counts.steps == 6 * 160
    assert (counts.exits, counts.violations, counts.qp_failures, counts.fallbacks) == (0, 0, 0, 0)
    assert counts.max_gauge <= 1.0
