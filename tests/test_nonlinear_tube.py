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


def _polytope(qp: object, box: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The QP's rows as G [e; eta] <= g with e in R_e, read from its arrays."""
    c, s, lower, upper = qp.constraints, qp.offset, qp.lower, qp.upper  # type: ignore
    block = np.hstack([s, c])
    eye = np.hstack([np.eye(3), np.zeros((3, c.shape[1]))])
    return np.vstack([block, -block, eye, -eye]), np.concatenate([upper, -lower, box[1],
                                                                  -box[0]])


def _violation(g: np.ndarray, h: np.ndarray, e: np.ndarray) -> float:
    """min over eta of the largest row violation at e (an LP with a slack)."""
    size = g.shape[1] - 3
    result = scipy.optimize.linprog(np.r_[np.zeros(size), 1.0],
                                    A_ub=np.hstack([g[:, 3:], -np.ones((g.shape[0], 1))]),
                                    b_ub=h - g[:, :3] @ e, bounds=[(None, None)] * (size + 1),
                                    method="highs")
    assert result.status == 0
    return float(result.x[-1])


def test_every_vertex_of_the_invariant_set_has_a_witness_plan_in_the_controllers_qp() -> None:
    """The certificate of recursive feasibility (rlmpc.sets.terminal): for each vertex v of
    C an eta feasible for the very QP the controller solves (with its rows e_bar_1 in C)
    whose first predicted state is in C, checked here by multiplying the rows out."""
    invariant = CONTROLLER.invariant
    assert invariant is not None and invariant.vertices.shape[0] >= 8
    box = (TUBE.region.error_lower, TUBE.region.error_upper)
    g, h = _polytope(CONTROLLER.qp, box)
    a, b = PROBLEM.model.matrices
    first = CONTROLLER._planner.first
    for v, eta in zip(invariant.vertices, invariant.witnesses, strict=True):
        assert np.max(g @ np.r_[v, eta] - h) <= 1e-12
        assert invariant.contains(a @ v + b @ (first @ eta), tol=1e-12)
    # C lies in R_e and contains the terminal set's centre
    assert np.all(invariant.vertices <= box[1] + 1e-12)
    assert np.all(invariant.vertices >= box[0] - 1e-12)
    assert invariant.contains(np.zeros(3), tol=0.0)


def test_the_qp_with_the_invariant_rows_is_recursively_feasible_over_its_feasible_region() -> None:
    """Vertices of the feasible polytope and sampled feasible states with the controller's
    optimal plan: every successor A e + B L_0 eta is again feasible."""
    a, b = PROBLEM.model.matrices
    box = (TUBE.region.error_lower, TUBE.region.error_upper)
    report = recursive_feasibility(CONTROLLER.qp, a, b, CONTROLLER._planner.first,
                                   CONTROLLER.basis.shift, box, directions=150, seed=4)
    print(f"\n{report}")
    assert report.vertices > 40 and report.holds and report.worst_violation <= 1e-9
    g, h = _polytope(CONTROLLER.qp, box)
    rng = np.random.default_rng(5)
    tested = 0
    while tested < 60:
        e = rng.uniform(*box)
        if _violation(g, h, e) > 0.0:
            continue
        solution = CONTROLLER.qp.solve(e)
        assert solution.is_optimal
        successor = a @ e + b @ (CONTROLLER._planner.first @ solution.eta)
        assert _violation(g, h, successor) <= 1e-9
        tested += 1


def test_without_the_invariant_rows_some_successor_is_infeasible() -> None:
    """The rows are needed: the same QP without them fails the vertex test."""
    from rlmpc.control.qp import CondensedQP

    a, b = PROBLEM.model.matrices
    tube = CONTROLLER.tube
    qp = CondensedQP(a, b, PROBLEM.q, PROBLEM.r, CONTROLLER.lqr.p, CONTROLLER.basis,
                     (tube.error_lower, tube.error_upper),
                     (tube.feedback_lower, tube.feedback_upper), terminal=TUBE.terminal_rows)
    report = recursive_feasibility(qp, a, b, CONTROLLER._planner.first, CONTROLLER.basis.shift,
                                   (TUBE.region.error_lower, TUBE.region.error_upper),
                                   directions=120)
    assert report.successors_feasible < report.vertices and report.worst_violation > 1e-6


def test_the_comparison_runs_both_tubes_on_the_same_scenario() -> None:
    from rlmpc.studies.certified import comparison

    rows = comparison(runs=2, steps=40, seed=2)
    nonlinear, linear = rows["nonlinear"], rows["linear"]
    assert nonlinear["error_bounds"] == TUBE.region.error_upper.tolist()
    assert nonlinear["z_halfwidths"] == TUBE.z.halfwidths().tolist()
    # the linear tube tightens E by its own (smaller, uncertified on the robot) Z
    assert np.all(np.array(linear["error_bounds"]) + np.array(linear["z_halfwidths"])
                  <= PROBLEM.error_limit + 1e-12)
    for mode in ("bang_bang", "greedy"):
        counts = nonlinear[mode]
        assert counts.steps == 80 and counts.step_seconds > 0.0 and counts.cost > 0.0
        assert (counts.exits, counts.violations, counts.qp_failures, counts.fallbacks) == (
            0, 0, 0, 0)
