"""Every controller off its model: wheel limits that always hold, a tube that recovers, slip
estimated online, wheel acceleration limits, and no false solver failures.

The robots here differ from the controllers' model (slip that is not the configured one,
slip that jumps, lag, noise); the facts asserted are physical ones (limits, convergence)
and agreement with a second solver.
"""

from __future__ import annotations

import os
import re
from dataclasses import replace

import numpy as np
import pytest
import quadprog
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rlmpc
from rlmpc import (
    LMPC,
    LaguerreBasis,
    LinearPlant,
    MeasurementError,
    NonlinearPlant,
    QPStatus,
    RobustLMPC,
    paper_problem,
    simulate,
)
from rlmpc.control.adaptive import SlipAdaptiveController
from rlmpc.errors import ControllerStateError
from rlmpc.model.estimation import SlipEstimator, body_velocity_from_poses
from rlmpc.model.plant import NoisyMeasurement, PlantSpec, SlipEvent, slip_schedule
from rlmpc.model.robot import arc_step
from rlmpc.studies import build

PAPER_E0 = np.array([-0.10, -0.20, -0.20])
STEPS = 160
PROBLEM = paper_problem()
LOW, HIGH = PROBLEM.wheel_speed_bounds
MUD = {"mud 0.5": 0.5, "mud 0.6": 0.6}


def _slips(base: float, patch: float | None = None, start: int = 40, stop: int = 60) -> np.ndarray:
    slips = np.full((STEPS, 2), base)
    if patch is not None:
        slips[start:stop] = patch
    return slips


def _controllers(problem: rlmpc.TrackingProblem = PROBLEM) -> dict[str, LMPC | RobustLMPC]:
    pulse = LaguerreBasis.pulse(2, 15)
    return {"lmpc": LMPC(problem), "robust_lmpc": RobustLMPC(problem),
            "mpc": LMPC(problem, pulse), "tube_mpc": RobustLMPC(problem, pulse)}


def _run(controller: object, slips: np.ndarray, problem: rlmpc.TrackingProblem = PROBLEM,
         e0: np.ndarray = PAPER_E0) -> rlmpc.ClosedLoopResult:
    return simulate(controller, NonlinearPlant(problem.model, slips), problem, e0, STEPS)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- wheel limits


@pytest.mark.parametrize("patch", MUD.values(), ids=MUD.keys())
def test_no_controller_leaves_the_wheel_limits_in_a_patch_of_mud(patch: float) -> None:
    for name, controller in _controllers().items():
        result = _run(controller, _slips(0.15, patch))
        assert np.all(result.wheel_speeds >= LOW) and np.all(result.wheel_speeds <= HIGH), name
        assert result.input_violation.max() == 0.0, name
        assert np.all(np.isfinite(result.error)), name


def test_the_plain_tube_law_is_what_breaks_the_limits_and_the_guard_reports_it() -> None:
    """Without re-anchoring, u = u_bar + K (e - e_bar) asks for more than 20 rad/s in the
    mud; the guard clips it into the limits and counts each clipped step."""
    plain = RobustLMPC(PROBLEM, recovery=False)
    result = _run(plain, _slips(0.15, 0.6))
    assert result.saturated_samples > 0
    assert result.max_wheel_speed <= HIGH
    clipped = result.saturated
    at_limit = np.isclose(np.abs(result.wheel_speeds), HIGH).any(axis=1)
    assert np.all(at_limit[clipped])  # a clipped command sits on a limit


@pytest.mark.parametrize("patch", MUD.values(), ids=MUD.keys())
def test_robust_lmpc_tracks_at_least_as_well_as_lmpc_and_its_tube_recovers(patch: float) -> None:
    """In the patch robust LMPC is LMPC (it plans from e with LMPC's QP), so its worst error
    is LMPC's; after it, the tube keeps U - K Z in reserve (3.8 instead of 5.8 rad/s above
    the feedforward) and catches up more slowly: its RMS error over the lap is up to 4 %
    above LMPC's (measured 3.3 % in e_x for slip 0.5), never more than 10 %."""
    slips = _slips(0.15, patch)
    lmpc = _run(LMPC(PROBLEM), slips)
    robust = _run(RobustLMPC(PROBLEM), slips)
    assert robust.recoveries > 0
    tolerance = 1e-3  # m, rad
    assert np.all(np.abs(robust.error).max(axis=0) <= np.abs(lmpc.error).max(axis=0) + tolerance)
    assert robust.violations <= lmpc.violations
    rms = lambda r: np.sqrt(np.mean(r.error**2, axis=0))  # noqa: E731
    assert np.all(rms(robust) <= 1.10 * rms(lmpc))
    # after the patch the robot is brought back and stays in its re-anchored tube
    assert np.all(np.abs(robust.error[-1]) < 1e-3)
    assert not robust.recovered[100:].any()
    assert robust.saturated_samples == 0


def test_relaxed_plan_brings_lmpc_back_when_its_qp_is_infeasible() -> None:
    """Slip 0.6 needs 30 rad/s of feedforward: the robot is pushed out of E, the QP is
    infeasible, and the QP without state rows drives it back."""
    result = _run(LMPC(PROBLEM), _slips(0.15, 0.6))
    relaxed = result.source == rlmpc.PlanSource.RELAXED
    assert relaxed.any()
    assert np.all(result.status[relaxed] != QPStatus.OPTIMAL)
    assert np.all(np.abs(result.error[-1]) < 1e-3)


# --------------------------------------------------------------------------- any measurement

_MEASUREMENTS = st.lists(
    st.one_of(st.floats(-1e6, 1e6, allow_nan=False), st.floats(-0.6, 0.6, allow_nan=False)),
    min_size=3, max_size=3)
_LIMITED = replace(PROBLEM, wheel_acceleration_limit=25.0)
_EIGHT = replace(_LIMITED, model=replace(PROBLEM.model, reference=rlmpc.figure_eight_trajectory(
    6.0, 60.0, PROBLEM.model.ts)))
_CONTROLLERS = {**_controllers(), **{f"{k}+accel": v for k, v in _controllers(_LIMITED).items()},
                "robust_lmpc+estimation": SlipAdaptiveController(PROBLEM, RobustLMPC),
                "lmpc+figure_eight+accel": LMPC(_EIGHT),
                "robust_lmpc+figure_eight+accel": RobustLMPC(_EIGHT)}


@settings(max_examples=int(os.environ.get("RLMPC_FUZZ_EXAMPLES", "60")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(_CONTROLLERS)), st.lists(_MEASUREMENTS, min_size=1, max_size=6))
def test_no_command_leaves_the_limits_for_any_measurement(name: str, sequence: list) -> None:
    controller = _CONTROLLERS[name]
    problem = controller.problem
    controller.reset(sequence[0])
    previous = problem.model.feedforward_along(0, 1)[0]
    step = problem.wheel_step_limit
    for k, measured in enumerate(sequence):
        command = controller.step(measured)
        w = command.wheel_speeds
        assert np.all(np.isfinite(w)) and np.all(np.isfinite(command.feedback))
        assert np.all(w >= LOW) and np.all(w <= HIGH)
        if step is not None:
            assert np.all(np.abs(w - previous) <= step + 1e-9)
        # u and w come from one affine map of [plan; e; e_bar]: equal up to the rounding of
        # K e - K e_bar, whose terms grow with the measurement
        gain = getattr(controller, "inner", controller).lqr.k
        rounding = 1e-9 + 1e-13 * np.abs(gain).max() * np.abs(measured).max()
        model = getattr(controller, "inner", controller).problem.model
        feedforward = model.feedforward_along(k, 1)[0]  # of the sample this step is for
        np.testing.assert_allclose(command.feedback, w - feedforward, atol=rounding)
        previous = w


@pytest.mark.parametrize("name", ["lmpc", "robust_lmpc"])
def test_overflowing_measurement_is_a_measurement_error_and_changes_nothing(name: str) -> None:
    controller = _controllers()[name]
    controller.reset(PAPER_E0)
    before = getattr(controller, "nominal", np.zeros(3)).copy()
    for measured in ([1e307] * 3, [10**400, 0, 0], [-1e308, 1e308, 0.0]):
        with pytest.raises(MeasurementError):
            controller.step(measured)
    np.testing.assert_array_equal(getattr(controller, "nominal", np.zeros(3)), before)
    assert np.all(np.isfinite(controller.step(PAPER_E0).wheel_speeds))


def test_a_non_finite_measurement_leaves_the_estimating_controller_as_it_was() -> None:
    """The estimating step checks e before the estimator sees it: a NaN or inf, as an array
    or a list, is a MeasurementError, and the run then goes on as a twin's that never saw it."""
    hit, twin = (SlipAdaptiveController(PROBLEM, RobustLMPC) for _ in range(2))
    for controller in (hit, twin):
        controller.reset(PAPER_E0)
        controller.step(PAPER_E0)
    for measured in (np.array([np.nan, 0.0, 0.0]), np.array([0.0, np.inf, 0.0]),
                     [0.0, 0.0, -np.inf], np.array([0.1, np.nan, 0.2, 0.3])[:3]):
        with pytest.raises(MeasurementError):
            hit.step(measured)
    np.testing.assert_array_equal(hit.slip_estimate, twin.slip_estimate)
    for e in (PAPER_E0 * 0.5, np.array([0.02, -0.01, 0.03])[::-1].copy()[::-1]):
        a, b = hit.step(e), twin.step(e)
        np.testing.assert_array_equal(a.wheel_speeds, b.wheel_speeds)
        np.testing.assert_array_equal(hit.slip_estimate, twin.slip_estimate)


def test_step_before_reset_is_refused() -> None:
    for controller in _controllers().values():
        with pytest.raises(ControllerStateError, match="reset"):
            controller.step(PAPER_E0)


def test_bad_controller_arguments_are_typed_errors() -> None:
    with pytest.raises(rlmpc.ParameterError, match="TrackingProblem"):
        RobustLMPC(None)  # type: ignore[arg-type]
    with pytest.raises(rlmpc.ParameterError, match="max_iterations"):
        LMPC(PROBLEM, max_iterations=0)
    for orders in ((2,), (2, 2, 2)):
        with pytest.raises(rlmpc.ParameterError, match="2 inputs"):
            LMPC(PROBLEM, LaguerreBasis(0.9, orders, 15))


# --------------------------------------------------------------------------- on the model


def test_on_the_model_recovery_never_fires_and_changes_nothing() -> None:
    """With d in D the tube is never left, so re-anchoring is inert: the same commands."""
    for seed, vertices in ((0, False), (1, True), (2, True)):
        d = rlmpc.draw_disturbances(PROBLEM.disturbance, STEPS, seed, vertices)
        on = simulate(RobustLMPC(PROBLEM), LinearPlant(PROBLEM.model, d), PROBLEM, PAPER_E0, STEPS)
        off = simulate(RobustLMPC(PROBLEM, recovery=False), LinearPlant(PROBLEM.model, d),
                       PROBLEM, PAPER_E0, STEPS)
        assert on.recoveries == 0 and on.saturated_samples == 0
        np.testing.assert_array_equal(on.wheel_speeds, off.wheel_speeds)


@pytest.mark.parametrize("centre", [(0.0, 0.0, 0.0), (0.01, -0.004, 0.02)])
def test_membership_test_agrees_with_the_exact_gauge(centre: tuple[float, ...]) -> None:
    tube_set = RobustLMPC(PROBLEM).tube.z
    z = rlmpc.Zonotope(np.asarray(centre), tube_set.generators)
    membership = rlmpc.sets.tube.TubeMembership(z)
    rng = np.random.default_rng(3)
    halfwidths = z.halfwidths()
    for _ in range(2000):
        e_bar = rng.uniform(-0.3, 0.3, 3)
        y = z.center + rng.uniform(-1.3, 1.3, 3) * halfwidths
        exact = float(z.gauge(y))
        fast = membership.gauge(e_bar + y, e_bar)
        if exact <= 1.0 - 1e-9:
            assert fast == 0.0
        elif exact > 1.0 + 1e-6:
            assert fast == pytest.approx(exact, rel=1e-9)


# --------------------------------------------------------------------------- acceleration


def test_acceleration_limit_holds_and_the_tube_still_holds_on_the_model() -> None:
    """|w(k) - w(k-1)| <= Ts a_max at every step, and the tightened step rows keep the
    tube guarantee: d at the vertices of D, no exit, violation, clip or failure."""
    problem = replace(PROBLEM, wheel_acceleration_limit=10.0)
    limit = problem.wheel_step_limit
    assert limit is not None
    controllers = _controllers(problem)
    for name, controller in controllers.items():
        tube = controllers["robust_lmpc"].tube  # type: ignore[union-attr]
        for seed in range(6):
            d = rlmpc.draw_disturbances(problem.disturbance, STEPS, seed, vertices=seed % 2 == 0)
            result = simulate(controller, LinearPlant(problem.model, d), problem, PAPER_E0, STEPS,
                              tube=(tube.z, tube.z.facets()) if controller.robust else None)
            w = np.vstack([problem.model.feedforward, result.wheel_speeds])
            assert np.all(np.abs(np.diff(w, axis=0)) <= limit + 1e-9), name
            assert result.saturated_samples == 0, name
            if controller.robust:  # the guarantee is the tube's; LMPC and MPC have none
                assert result.tube_exits == 0 and result.violations == 0, name
                assert result.qp_failures == 0, name


def test_step_tightening_is_the_support_of_k_times_the_deviation_step() -> None:
    problem = replace(PROBLEM, wheel_acceleration_limit=10.0)
    tube = RobustLMPC(problem).tube
    assert tube.step_lower is not None and tube.step_upper is not None
    limit = problem.wheel_step_limit
    np.testing.assert_allclose(tube.step_upper[0], limit)
    # sample y in Z, d in D: K ((A_K - I) y + d) never exceeds the margin
    rng = np.random.default_rng(0)
    y = tube.z.sample(rng, 4000, vertices=True)
    d = problem.disturbance.sample(rng, 4000, vertices=True)
    steps = ((tube.closed_loop - np.eye(3)) @ y.T + d.T).T @ tube.gain.T
    assert np.all(steps.max(axis=0) <= limit - tube.step_upper[1] + 1e-12)
    assert np.all(steps.min(axis=0) >= -limit - tube.step_lower[1] - 1e-12)


def test_qp_with_input_step_rows_agrees_with_quadprog() -> None:
    problem = replace(PROBLEM, wheel_acceleration_limit=10.0)
    qp = LMPC(problem).qp
    rng = np.random.default_rng(5)
    compared = 0
    for _ in range(200):
        e0, ref = rng.uniform(-0.3, 0.3, 3), rng.uniform(-5.0, 5.0, 2)
        ours = qp.solve(e0, ref)
        f, lower, upper = qp.data(e0, ref)
        constraints = np.vstack([qp.constraints, -qp.constraints]).T
        try:
            theirs = quadprog.solve_qp(qp.hessian, -f, constraints, np.concatenate([lower, -upper]))[0]
        except ValueError:  # quadprog: infeasible
            assert ours.status is QPStatus.INFEASIBLE
            continue
        assert ours.status is QPStatus.OPTIMAL
        np.testing.assert_allclose(ours.eta, theirs, atol=1e-6)
        compared += 1
    assert compared > 50


# --------------------------------------------------------------------------- DAQP


def _quadprog_feasible(qp: rlmpc.CondensedQP, e0: np.ndarray) -> bool:
    f, lower, upper = qp.data(e0)
    constraints = np.vstack([qp.constraints, -qp.constraints]).T
    try:
        quadprog.solve_qp(qp.hessian, -f, constraints, np.concatenate([lower, -upper]))
    except ValueError:
        return False
    return True


def test_no_false_failures_after_an_infeasible_qp() -> None:
    """After an infeasible solve DAQP's kept working set can give exit flag 1 with violated
    rows; the cold retry solves every feasible QP, and an infeasible one is INFEASIBLE."""
    qp = RobustLMPC(PROBLEM).qp
    infeasible = np.array([-0.1363, 0.4600, 0.3561])
    assert not _quadprog_feasible(qp, infeasible)
    rng = np.random.default_rng(1)
    feasible, others = [], []
    while len(feasible) < 300 or len(others) < 100:
        e0 = infeasible + 0.1 * rng.standard_normal(3)
        (feasible if _quadprog_feasible(qp, e0) else others).append(e0)
    assert qp.solve(infeasible).status is QPStatus.INFEASIBLE
    assert sum(qp.solve(e0).status is not QPStatus.OPTIMAL for e0 in feasible[:300]) == 0
    statuses = {qp.solve(e0).status for e0 in others[:100]}
    assert statuses == {QPStatus.INFEASIBLE}


def test_random_sequence_agrees_with_quadprog() -> None:
    """Statuses and solutions against a second solver on a random walk that crosses in
    and out of feasibility, with the persistent model."""
    qp = RobustLMPC(PROBLEM).qp
    rng = np.random.default_rng(7)
    e0 = np.zeros(3)
    for _ in range(400):
        e0 = np.clip(e0 + rng.normal(0.0, 0.08, 3), -0.55, 0.55)
        ours = qp.solve(e0)
        f, lower, upper = qp.data(e0)
        constraints = np.vstack([qp.constraints, -qp.constraints]).T
        try:
            theirs = quadprog.solve_qp(qp.hessian, -f, constraints,
                                       np.concatenate([lower, -upper]))[0]
        except ValueError:
            assert ours.status is QPStatus.INFEASIBLE
            continue
        assert ours.status is QPStatus.OPTIMAL
        np.testing.assert_allclose(ours.eta, theirs, atol=1e-6)


# --------------------------------------------------------------------------- estimation


def _poses(slips: np.ndarray, wheels: np.ndarray, ts: float = 0.2) -> np.ndarray:
    robot = PROBLEM.model.robot
    poses = [np.array([0.0, 0.0, 0.3])]
    for slip, w in zip(slips, wheels):
        v, omega = robot.body_velocity(w, slip)
        poses.append(arc_step(poses[-1], v, omega, ts))
    return np.array(poses)


def test_arc_inversion_recovers_the_body_velocity() -> None:
    for v, omega in ((0.5, 0.0), (0.3, -1.2), (-0.2, 2.5), (0.0, 0.7)):
        pose1 = arc_step(np.array([1.0, -2.0, 3.0]), v, omega, 0.2)
        assert body_velocity_from_poses([1.0, -2.0, 3.0], pose1, 0.2) == pytest.approx(
            (v, omega), abs=1e-12)


def test_estimator_converges_on_a_constant_and_follows_a_stepped_slip() -> None:
    rng = np.random.default_rng(0)
    n = 80
    wheels = 12.0 + rng.uniform(-3.0, 3.0, (n, 2))
    slips = np.tile([0.05, 0.3], (n, 1))
    slips[40:] = [0.4, 0.1]
    poses = _poses(slips, wheels)
    estimator = SlipEstimator(PROBLEM.model.robot, 0.2, forgetting=0.8)
    estimates = []
    for k in range(n):
        estimates.append(estimator.update(poses[k], poses[k + 1], wheels[k]).slip)
    estimates = np.array(estimates)
    np.testing.assert_allclose(estimates[35], [0.05, 0.3], atol=1e-3)  # constant: converged
    np.testing.assert_allclose(estimates[75], [0.4, 0.1], atol=1e-3)  # after the step
    # 1 - lambda^k of the jump is forgotten k samples after it: most of it within 10
    assert np.all(np.abs(estimates[50] - [0.4, 0.1]) < 0.15 * np.abs([0.35, 0.2]))


def test_estimator_under_pose_noise_is_unbiased_within_its_noise() -> None:
    rng = np.random.default_rng(2)
    n = 400
    wheels = 12.0 + rng.uniform(-2.0, 2.0, (n, 2))
    poses = _poses(np.tile([0.2, 0.1], (n, 1)), wheels)
    noisy = poses + rng.normal(0.0, [0.002, 0.002, 0.002], poses.shape)
    estimator = SlipEstimator(PROBLEM.model.robot, 0.2, forgetting=0.98)
    estimates = np.array([estimator.update(noisy[k], noisy[k + 1], wheels[k]).slip
                          for k in range(n)])
    assert np.all(np.abs(estimates[100:].mean(axis=0) - [0.2, 0.1]) < 0.01)


def test_estimate_is_held_in_the_physical_range_and_says_so() -> None:
    estimator = SlipEstimator(PROBLEM.model.robot, 0.2, forgetting=0.5)
    wheels = np.array([10.0, 10.0])
    for _ in range(10):  # the robot moves faster than its wheels allow: negative slip
        v = 1.5 * PROBLEM.model.robot.wheel_radius * 10.0
        estimate = estimator.update([0, 0, 0], [v * 0.2, 0.0, 0.0], wheels)
    assert estimate.bounded and np.all(estimate.slip == 0.0)


def test_estimation_removes_the_offset_when_the_robot_does_not_slip() -> None:
    """Model says 0.15, the robot does not slip: without estimation a steady offset of
    centimetres; with it, below 0.5 cm (and 0.005 rad) by the end of one lap."""
    slips = _slips(0.0)
    for make in (RobustLMPC, LMPC):
        plain = _run(make(PROBLEM), slips)
        assert abs(plain.error[-1, 0]) > 0.03
        adaptive = SlipAdaptiveController(PROBLEM, make)
        result = _run(adaptive, slips)
        assert np.all(np.abs(result.error[-1, :2]) < 0.005)
        assert abs(result.error[-1, 2]) < 0.005
        assert adaptive.redesigns > 0
        np.testing.assert_allclose(result.slip_estimate[-1], [0.0, 0.0], atol=1e-3)
        assert result.max_wheel_speed <= HIGH


def test_estimation_through_a_slip_jump_with_noise_and_lag() -> None:
    spec = PlantSpec(slip=(0.1, 0.2), slip_events=(SlipEvent(16.0, 40.0, (0.25, 0.3)),),
                     actuator_lag=0.05, measurement_noise=(0.001, 0.001, 0.001))
    slips = slip_schedule(PROBLEM.model.robot.nominal_slip, spec, [0.0, 0.0], 0.2, STEPS, 0)
    plant = NoisyMeasurement(NonlinearPlant(PROBLEM.model, slips, spec.actuator_lag),
                             spec.measurement_noise, seed=4)
    adaptive = SlipAdaptiveController(PROBLEM, RobustLMPC)
    result = simulate(adaptive, plant, PROBLEM, PAPER_E0, STEPS)
    assert result.max_wheel_speed <= HIGH
    assert result.plant_slip is not None
    np.testing.assert_allclose(result.slip_estimate[-1], [0.25, 0.3], atol=0.03)
    assert np.all(np.abs(result.error[-20:, :2]) < 0.02)


# --------------------------------------------------------------------------- plants


def test_slip_schedule_places_events_and_keeps_the_draws() -> None:
    spec = PlantSpec(slip=(0.15, 0.15), slip_events=(SlipEvent(8.0, 12.0, (0.6, 0.6)),))
    slips = slip_schedule([0.15, 0.15], spec, [0.01, 0.01], 0.2, STEPS, 3)
    plain = rlmpc.draw_slips([0.15, 0.15], [0.01, 0.01], STEPS, 3)
    window = slice(40, 60)
    np.testing.assert_allclose(slips[window] - 0.45, plain[window])
    np.testing.assert_array_equal(np.delete(slips, np.s_[40:60], 0),
                                  np.delete(plain, np.s_[40:60], 0))
    with pytest.raises(rlmpc.ParameterError, match="leaves"):
        slip_schedule([0.15, 0.15], PlantSpec(slip_events=(SlipEvent(0, 1, (0.995, 0.5)),)),
                      [0.01, 0.01], 0.2, 10, 0)


def test_actuator_lag_follows_the_first_order_response() -> None:
    model = PROBLEM.model
    tau = 0.1
    plant = NonlinearPlant(model, np.full((5, 2), 0.15), actuator_lag=tau)
    plant.reset([0.0, 0.0, 0.0])
    command = model.feedforward + np.array([2.0, -1.0])
    plant.step(0, command)
    expected = command + (model.feedforward - command) * np.exp(-model.ts / tau)
    np.testing.assert_allclose(plant.wheel_speed_record[-1], expected, rtol=1e-12)
    # a lag far below Ts is the plant without lag
    fast, instant = NonlinearPlant(model, np.full((5, 2), 0.15), 1e-6), \
        NonlinearPlant(model, np.full((5, 2), 0.15))
    for p in (fast, instant):
        p.reset([0.01, 0.02, 0.03])
        p.step(0, command)
    np.testing.assert_allclose(fast.error, instant.error, atol=1e-6)


def test_noisy_measurement_keeps_the_true_error_in_the_record() -> None:
    model = PROBLEM.model
    std = np.array([0.005, 0.005, 0.005])
    plant = NoisyMeasurement(NonlinearPlant(model, np.full((STEPS, 2), 0.15)), std, seed=0)
    seen: list[np.ndarray] = []
    controller = LMPC(PROBLEM)
    original = controller.step
    controller.step = lambda e: (seen.append(np.array(e)), original(e))[1]  # type: ignore[method-assign]
    result = simulate(controller, plant, PROBLEM, PAPER_E0, STEPS)
    # the controller saw the true error plus noise of the given spread
    noise = np.array(seen) - result.error[:-1]
    assert np.all(np.abs(noise.std(axis=0) / std - 1.0) < 0.25)
    assert np.all(np.abs(result.error[-40:]).max(axis=0) < 0.03)  # the true error stays small


# --------------------------------------------------------------------------- scenario files


def test_scenario_tables_for_the_plant_estimation_and_limits(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "s.toml"
    path.write_text(
        "[run]\nplant = \"nonlinear\"\nsteps = 40\n[limits]\nwheel_acceleration = 30.0\n"
        "[disturbance]\nslip_spread = 0.0\n"
        "[plant]\nslip = [0.0, 0.05]\nactuator_lag = 0.05\nmeasurement_noise = [0.001, 0.001, 0.002]\n"
        "[[plant.slip_events]]\nstart = 2.0\nend = 4.0\nslip = [0.3, 0.3]\n"
        "[estimation]\nslip = true\nforgetting = 0.85\n")
    scenario = rlmpc.load_scenario(path)
    spec = build.plant_spec(scenario)
    assert spec.slip == (0.0, 0.05) and spec.actuator_lag == 0.05
    assert spec.slip_events == (SlipEvent(2.0, 4.0, (0.3, 0.3)),)
    assert build.problem(scenario).wheel_acceleration_limit == 30.0
    config = build.experiment_config(scenario)
    assert config.estimate_slip and config.forgetting == 0.85
    # the file written back reads back to the same scenario
    again = tmp_path / "again.toml"
    again.write_text(rlmpc.studies.scenario.to_toml(scenario))
    assert rlmpc.load_scenario(again) == scenario
    result = rlmpc.run_experiment(config, build.problem(scenario))
    for name, run in result.results.items():
        assert run.max_wheel_speed <= 20.0, name
        w = np.vstack([build.problem(scenario).model.feedforward, run.wheel_speeds])
        assert np.all(np.abs(np.diff(w, axis=0)) <= 30.0 * 0.2 + 1e-9), name
        assert run.slip_estimate is not None and run.plant_slip is not None


@pytest.mark.parametrize(("text", "key"), [
    ("[[plant.slip_events]]\nstart = 4.0\nend = 2.0\nslip = [0.3, 0.3]\n", "slip_events[0].end"),
    ("[[plant.slip_events]]\nstart = 1.0\nslip = [0.3, 0.3]\n", "slip_events[0]"),
    ("[plant]\nslip = [1.2, 0.1]\n", "plant.slip[0]"),
    ("[plant]\nactuator_lag = -1.0\n", "plant.actuator_lag"),
    ("[estimation]\nforgetting = 0.0\n", "estimation.forgetting"),
    ("[limits]\nwheel_acceleration = 0\n", "limits.wheel_acceleration"),
    ("[run]\nplant = \"mujoco\"\n[mujoco]\ntimestep = 0.003\n", "timestep"),
    ("[mujoco]\nfloor_friction = -1.0\n", "mujoco.floor_friction"),
])
def test_bad_off_model_keys_are_one_line_errors(tmp_path, text: str, key: str) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(rlmpc.ScenarioError, match=re.escape(key)) as info:
        rlmpc.load_scenario(path)
    assert "\n" not in str(info.value)


def test_mujoco_line_alone_runs_in_an_experiment_and_a_campaign(tmp_path) -> None:  # type: ignore[no-untyped-def]
    pytest.importorskip("mujoco", reason='the MuJoCo plant needs: pip install "rlmpc[mujoco]"')
    pytest.importorskip("pyarrow", reason='campaigns need: pip install "rlmpc[campaign]"')
    path = tmp_path / "mj.toml"
    path.write_text("[run]\nplant = \"mujoco\"\nsteps = 30\n")
    scenario = rlmpc.load_scenario(path)
    result = rlmpc.run_experiment(build.experiment_config(scenario), build.problem(scenario))
    for name, run in result.results.items():
        assert run.plant_slip is not None and run.plant_slip.shape == (30, 2), name
        # a grippy floor: the wheels roll (MPC's first jump of 11 rad/s spins one briefly)
        assert np.median(np.abs(run.plant_slip)) < 0.01, name
        assert run.max_wheel_speed <= 20.0
    spec = rlmpc.CampaignSpec(scenario, runs=2, controllers=("robust_lmpc", "lmpc"))
    campaign = rlmpc.run_campaign(spec, tmp_path / "mc", workers=1, progress=False)
    assert campaign.complete
    import pandas as pd

    rows = pd.read_parquet(tmp_path / "mc" / "runs.parquet")
    assert len(rows) == 4 and np.all(rows["max_wheel_speed"] <= 20.0)
    assert np.all(np.isfinite(rows["plant_slip_mean_l"]))


def test_simulation_and_draws_refuse_what_they_cannot_run() -> None:
    with pytest.raises(rlmpc.ParameterError, match="10 steps.*sequence of 5"):
        simulate(LMPC(PROBLEM), LinearPlant(PROBLEM.model, np.zeros((5, 3))), PROBLEM,
                 [0.0, 0.0, 0.0], 10)
    with pytest.raises(rlmpc.ParameterError, match="sequence of 5"):
        simulate(LMPC(PROBLEM), NonlinearPlant(PROBLEM.model, np.full((5, 2), 0.15)), PROBLEM,
                 [0.0, 0.0, 0.0], 6)
    with pytest.raises(rlmpc.ParameterError, match=r"seed must be an integer in \[0, .*got -1"):
        rlmpc.draw_slips([0.15, 0.15], [0.01, 0.01], 5, seed=-1)
    with pytest.raises(rlmpc.ParameterError, match="steps"):
        rlmpc.draw_disturbances(PROBLEM.disturbance, -3, seed=0)
    with pytest.raises(rlmpc.ParameterError, match="about 5001 digits"):
        rlmpc.draw_slips([0.15, 0.15], [0.01, 0.01], 10**5000, seed=0)
    with pytest.raises(rlmpc.ParameterError, match="steps must be an integer in"):
        simulate(LMPC(PROBLEM), LinearPlant(PROBLEM.model, np.zeros((5, 3))), PROBLEM,
                 [0.0, 0.0, 0.0], 10**30)
