"""Peer controllers: same QP, same answer; do-mpc's NMPC close to ours near e = 0."""

import dataclasses
import importlib

import numpy as np
import pytest

from rlmpc import (
    LMPC,
    LaguerreBasis,
    LinearPlant,
    NonlinearPlant,
    PlanSource,
    RobustLMPC,
    TrackingProblem,
    draw_disturbances,
    paper_problem,
)
from rlmpc.bench.peers import (
    CvxpyRobustLMPC,
    CvxpyTimeVaryingRobustLMPC,
    DoMpcTracker,
    QpsolversRobustLMPC,
    first_input_agreement,
)
from rlmpc.control.qp import QPStatus
from rlmpc.errors import ParameterError
from rlmpc.model.paths import figure_eight_trajectory

PAPER_E0 = np.array([-0.10, -0.20, -0.20])
AGREEMENT = 1e-6  # rad/s, on u and u_bar
PEERS = {"cvxpy": CvxpyRobustLMPC, "qpsolvers": QpsolversRobustLMPC}


def _stress_problem():
    # 17 rad/s is the tightest integer bound whose U - K Z still contains u = 0
    return TrackingProblem(wheel_speed_bounds=(-17.0, 17.0))


def _scenario(name):
    """(problem, initial error, vertex disturbances?) of a named scenario."""
    if name == "paper":
        return paper_problem(), PAPER_E0, False
    problem = _stress_problem()
    corner = 0.9 * RobustLMPC(problem).tube.error_upper * np.array([1.0, -1.0, 1.0])
    return problem, corner, True


@pytest.fixture(scope="module", params=["paper", "stress"])
def closed_loop(request):
    """A 30-step run of our robust LMPC on the linear plant: errors and its steps."""
    problem, e0, vertices = _scenario(request.param)
    ours = RobustLMPC(problem)
    plant = LinearPlant(problem.model, draw_disturbances(problem.disturbance, 30, 7, vertices))
    e = plant.reset(e0)
    ours.reset(e)
    errors, steps = [], []
    for k in range(30):
        errors.append(e)
        steps.append(ours.step(e))
        e = plant.step(k, steps[-1].wheel_speeds)
    return request.param, problem, ours, errors, steps


@pytest.mark.parametrize("peer_name", sorted(PEERS))
def test_qp_peers_give_our_first_input(closed_loop, peer_name):
    name, problem, ours, errors, steps = closed_loop
    assert all(s.status is QPStatus.OPTIMAL for s in steps)
    if name == "stress":
        # not vacuous: the tightened input box binds at the optimum on some steps
        bound = np.vstack([ours.tube.feedback_lower[0], ours.tube.feedback_upper[0]])
        u_bar = np.array([s.nominal_feedback for s in steps])
        assert np.any(np.isclose(u_bar[:, None, :], bound[None], rtol=0.0, atol=1e-7))
    peer = PEERS[peer_name](problem)
    assert peer.robust and peer.decision_variables == ours.decision_variables
    peer.reset(errors[0])
    for e, mine in zip(errors, steps):
        theirs = peer.step(e)
        assert theirs.status is QPStatus.OPTIMAL and theirs.source is PlanSource.OPTIMAL
        np.testing.assert_allclose(theirs.feedback, mine.feedback, rtol=0.0, atol=AGREEMENT)
        np.testing.assert_allclose(theirs.nominal_feedback, mine.nominal_feedback, rtol=0.0,
                                   atol=AGREEMENT)
        np.testing.assert_allclose(theirs.wheel_speeds, mine.wheel_speeds, rtol=0.0,
                                   atol=AGREEMENT)
    assert first_input_agreement(RobustLMPC(problem), peer, errors) <= AGREEMENT


def test_cvxpy_problem_is_parametrised_and_names_its_solver():
    peer = CvxpyRobustLMPC(paper_problem())
    assert peer.qp.problem.is_dpp()
    assert isinstance(peer.solver_name, str) and peer.solver_name
    peer.reset(PAPER_E0)
    step = peer.step(PAPER_E0)
    assert step.iterations >= 0 and step.solve_time > 0.0


@pytest.mark.parametrize("peer_name", sorted(PEERS))
def test_an_infeasible_nominal_qp_is_not_reported_optimal(peer_name):
    # e_bar = e(0) outside E - Z: no nominal plan exists
    e = np.array([0.49, -0.49, 0.49])
    peer = PEERS[peer_name](_stress_problem())
    peer.reset(e)
    step = peer.step(e)
    assert step.status is not QPStatus.OPTIMAL
    assert step.source is PlanSource.EMERGENCY
    assert np.all(np.isfinite(step.wheel_speeds))


def _figure_eight_problem():
    problem = paper_problem()
    trajectory = figure_eight_trajectory(6.0, 60.0, 0.2)
    return dataclasses.replace(problem,
                               model=dataclasses.replace(problem.model, reference=trajectory))


@pytest.fixture(scope="module")
def figure_eight_loop():
    """80 steps of our robust LMPC (plain tube law) on the figure-eight, linear plant."""
    problem = _figure_eight_problem()
    ours = RobustLMPC(problem, recovery=False)
    plant = LinearPlant(problem.model, draw_disturbances(problem.disturbance, 80, 11))
    e = plant.reset(PAPER_E0)
    ours.reset(e)
    errors, steps = [], []
    for k in range(80):
        errors.append(e)
        steps.append(ours.step(e))
        e = plant.step(k, steps[-1].wheel_speeds)
    return problem, ours, errors, steps


def test_cvxpy_peer_solves_our_time_varying_windows(figure_eight_loop):
    problem, ours, errors, steps = figure_eight_loop
    assert all(s.status is QPStatus.OPTIMAL for s in steps)
    peer = CvxpyTimeVaryingRobustLMPC(problem)
    assert peer.qp.problem.is_dpp() and peer.solver_name
    assert peer.robust and peer.decision_variables == ours.decision_variables
    peer.reset(errors[0])
    for k, (e, mine) in enumerate(zip(errors, steps)):
        assert peer.sample == k
        theirs = peer.step(e)
        assert theirs.status is QPStatus.OPTIMAL and theirs.source is PlanSource.OPTIMAL
        np.testing.assert_allclose(theirs.nominal_feedback, mine.nominal_feedback, rtol=0.0,
                                   atol=AGREEMENT)
        np.testing.assert_allclose(theirs.wheel_speeds, mine.wheel_speeds, rtol=0.0,
                                   atol=AGREEMENT)
    # the windows move: the first steps' feedforwards differ along the eight
    assert not np.allclose(steps[0].wheel_speeds - steps[0].feedback,
                           steps[-1].wheel_speeds - steps[-1].feedback)
    assert first_input_agreement(RobustLMPC(problem, recovery=False), peer, errors) <= AGREEMENT


def test_cvxpy_window_qp_is_the_condensed_window():
    # Same H, F up to the factor 2 of 1/2 eta^T H eta: the optimum of window k's DAQP QP is
    # the optimum of the CVXPY window, from an e_bar where no row binds and where one does.
    problem = _figure_eight_problem()
    peer = CvxpyTimeVaryingRobustLMPC(problem)
    ours = peer.design.qp
    for k, e0 in ((0, np.zeros(3)), (120, np.array([0.05, -0.03, 0.02])),
                  (299, np.array([-0.10, -0.20, -0.20]))):
        ours.select(k)
        peer.qp.select(k)
        mine, theirs = ours.solve(e0), peer.qp.solve(e0)
        assert mine.is_optimal and theirs.is_optimal
        np.testing.assert_allclose(theirs.eta, mine.eta, rtol=0.0, atol=1e-6)
    with pytest.raises(ParameterError, match="outside the 300 windows"):
        peer.qp.select(300)


def test_constant_model_peers_refuse_a_trajectory():
    problem = _figure_eight_problem()
    for peer in (CvxpyRobustLMPC, QpsolversRobustLMPC):
        with pytest.raises(ParameterError, match="use CvxpyTimeVaryingRobustLMPC"):
            peer(problem)
    with pytest.raises(ParameterError, match="on a circle use CvxpyRobustLMPC"):
        CvxpyTimeVaryingRobustLMPC(paper_problem())


def test_missing_package_says_how_to_install(monkeypatch):
    real = importlib.import_module

    def without_cvxpy(name, *args):
        if name == "cvxpy":
            raise ImportError("No module named 'cvxpy'")
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", without_cvxpy)
    with pytest.raises(ImportError, match=r'pip install "rlmpc\[bench\]"'):
        CvxpyRobustLMPC(paper_problem())


@pytest.fixture(scope="module")
def tracker():
    return DoMpcTracker(paper_problem())


def test_do_mpc_tracks_within_the_wheel_limits(tracker):
    problem = paper_problem()
    low, high = problem.wheel_speed_bounds
    horizon = LaguerreBasis().horizon
    assert not tracker.robust
    assert tracker.decision_variables == 3 * (horizon + 1) + 2 * horizon  # poses and inputs
    slips = np.tile(problem.model.robot.nominal_slip, (10, 1))
    plant = NonlinearPlant(problem.model, slips)
    e = plant.reset(PAPER_E0)
    tracker.reset(e)
    for k in range(10):
        step = tracker.step(e)
        assert step.status is QPStatus.OPTIMAL and step.iterations > 0
        assert np.all(step.wheel_speeds <= high + 1e-6) and np.all(step.wheel_speeds >= low - 1e-6)
        np.testing.assert_allclose(step.wheel_speeds - problem.model.feedforward, step.feedback)
        e = plant.step(k, step.wheel_speeds)
    assert np.linalg.norm(e) < 0.1 * np.linalg.norm(PAPER_E0)


def test_do_mpc_agrees_with_standard_mpc_near_the_reference():
    # do-mpc predicts with the exact arc step, whose Jacobian at e = 0 is the ZOH model;
    # with the same Q, R, P and horizon, its NLP near e = 0 is our standard-MPC QP plus
    # terms of second order in e. Both inputs are O(|e|), the difference O(|e|^2): at
    # |e| = 1e-3 a relative difference of 1 % leaves a wide margin (measured: 1e-4).
    problem = paper_problem("zoh")
    ours = LMPC(problem, LaguerreBasis.pulse(2, 15))
    theirs = DoMpcTracker(problem)
    e = np.array([1e-3, 0.0, 0.0])
    ours.reset(e)
    theirs.reset(e)
    mine, other = ours.step(e).feedback, theirs.step(e).feedback
    assert np.max(np.abs(other - mine)) <= 1e-2 * np.max(np.abs(mine))
