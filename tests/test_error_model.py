"""Error model (Eqs. 4-8): the sign convention checked against the nonlinear robot."""

import numpy as np
import pytest

from rlmpc import (
    CircleReference,
    DifferentialDriveRobot,
    ErrorModel,
    paper_problem,
    pose_from_error,
    slip_disturbance_set,
    tracking_error,
    wrap_angle,
)
from rlmpc.model.error_model import continuous_error_dynamics
from rlmpc.model.robot import arc_step


def _central_jacobian(function, x, step):
    columns = []
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = step
        columns.append((function(x + dx) - function(x - dx)) / (2 * step))
    return np.stack(columns, axis=1)


@pytest.mark.parametrize("clockwise", [True, False])
def test_continuous_model_is_the_jacobian_of_the_error_dynamics(clockwise):
    model = ErrorModel(reference=CircleReference(clockwise=clockwise))
    robot, ref = model.robot, model.reference
    a_c, b_c = model.continuous
    ff = model.feedforward

    def in_error(e):
        return continuous_error_dynamics(e, ref.speed, ref.turn_rate, ref.speed, ref.turn_rate)

    def in_feedback(u):
        v, w = robot.body_velocity(ff + u)
        return continuous_error_dynamics(np.zeros(3), v, w, ref.speed, ref.turn_rate)

    np.testing.assert_allclose(_central_jacobian(in_error, np.zeros(3), 1e-6), a_c, atol=1e-8)
    np.testing.assert_allclose(_central_jacobian(in_feedback, np.zeros(2), 1e-4), b_c, atol=1e-9)
    # the sign convention: more speed on both wheels REDUCES e_x (the robot catches up)
    assert b_c[0, 0] < 0 and b_c[0, 1] < 0
    # e_theta = theta_r - theta: speeding up the right wheel turns left, reducing e_theta
    assert b_c[2, 1] < 0 < b_c[2, 0]


@pytest.mark.parametrize("t0", [0.0, 7.3])
def test_zoh_model_is_the_jacobian_of_the_sampled_robot(t0):
    model = ErrorModel(discretisation="zoh")
    a, b = model.matrices
    jac_e = _central_jacobian(lambda e: model.sampled_error(e, np.zeros(2), t0), np.zeros(3), 1e-6)
    jac_u = _central_jacobian(lambda u: model.sampled_error(np.zeros(3), u, t0), np.zeros(2), 1e-4)
    np.testing.assert_allclose(jac_e, a, atol=1e-8)
    np.testing.assert_allclose(jac_u, b, atol=1e-9)
    # at zero error and zero feedback the robot stays on the reference
    np.testing.assert_allclose(model.sampled_error(np.zeros(3), np.zeros(2), t0), 0, atol=1e-12)


def test_euler_model_is_paper_eq_6_with_our_sign():
    model = ErrorModel(discretisation="euler")
    a, b = model.matrices
    ts, ref, r, h = model.ts, model.reference, model.robot.wheel_radius, model.robot.track_width
    expected_a = np.array([[1, ts * ref.turn_rate, 0], [-ts * ref.turn_rate, 1, ts * ref.speed],
                           [0, 0, 1]])
    gain = 0.85
    expected_b = -ts * r * np.array([[gain / 2, gain / 2], [0, 0], [-gain / h, gain / h]])
    np.testing.assert_allclose(a, expected_a)
    np.testing.assert_allclose(b, expected_b)


def test_paper_feedforward_and_feedback_limits():
    problem = paper_problem()
    np.testing.assert_allclose(problem.model.feedforward, [14.2065, 13.5135], atol=1e-3)
    low, high = problem.feedback_bounds
    np.testing.assert_allclose(low, [-34.2065, -33.5135], atol=1e-3)
    np.testing.assert_allclose(high, [5.7935, 6.4865], atol=1e-3)


def test_paper_reference():
    ref = CircleReference()
    np.testing.assert_allclose(ref.pose(0.0), [3.0, 0.0, -np.pi / 2], atol=1e-15)
    t = 4.0
    np.testing.assert_allclose(ref.pose(t)[:2], [3 * np.cos(np.pi * t / 16), -3 * np.sin(np.pi * t / 16)])
    assert ref.speed == pytest.approx(3 * np.pi / 16)
    assert ref.turn_rate == pytest.approx(-np.pi / 16)
    # heading is the direction of the velocity (finite difference)
    dp = (ref.pose(t + 1e-6) - ref.pose(t - 1e-6))[:2]
    assert wrap_angle(np.arctan2(dp[1], dp[0]) - ref.pose(t)[2]) == pytest.approx(0, abs=1e-8)


def test_error_transform_round_trip_and_wrapping():
    rng = np.random.default_rng(3)
    for _ in range(20):
        ref = rng.uniform(-5, 5, 3)
        e = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-3, 3)])
        np.testing.assert_allclose(tracking_error(pose_from_error(ref, e), ref), e, atol=1e-12)
    assert tracking_error([0, 0, 3.0], [0, 0, -3.0])[2] == pytest.approx(2 * np.pi - 6.0)


def test_arc_step_is_exact():
    # a quarter circle of radius 1 at unit speed; and a straight line at omega = 0
    np.testing.assert_allclose(arc_step(np.zeros(3), 1.0, 1.0, np.pi / 2), [1, 1, np.pi / 2],
                               atol=1e-15)
    np.testing.assert_allclose(arc_step(np.array([1.0, 2.0, 0.3]), 2.0, 0.0, 0.5),
                               [1 + np.cos(0.3), 2 + np.sin(0.3), 0.3], atol=1e-15)
    # many small steps of the ODE converge to one arc step
    pose, fine = np.array([0.2, -0.1, 0.4]), np.array([0.2, -0.1, 0.4])
    for _ in range(20000):
        fine = fine + 1e-4 * np.array([0.7 * np.cos(fine[2]), 0.7 * np.sin(fine[2]), -1.3])
    np.testing.assert_allclose(arc_step(pose, 0.7, -1.3, 2.0), fine, atol=1e-4)


def test_robot_wheel_map_inverts_under_nominal_slip():
    robot = DifferentialDriveRobot(slip_left=0.1, slip_right=0.2)
    v, w = robot.body_velocity(robot.wheel_speeds(0.4, -0.3))
    assert (v, w) == pytest.approx((0.4, -0.3))


def test_slip_disturbance_equals_the_nonlinear_slip_effect():
    # Euler: one step of the robot with slip i + di vs nominal, mapped to d, lies in D
    model = ErrorModel(discretisation="euler")
    _a, _b = model.matrices
    g = model.slip_disturbance_map()
    wheels = np.array([14.0, -3.0])
    dslip = np.array([0.02, -0.01])
    v0, w0 = model.robot.body_velocity(wheels)
    v1, w1 = model.robot.body_velocity(wheels, model.robot.nominal_slip + dslip)
    # continuous error rate difference, times Ts, is the Euler disturbance
    rate = continuous_error_dynamics(np.zeros(3), v1, w1, 0.5, -0.1) - \
        continuous_error_dynamics(np.zeros(3), v0, w0, 0.5, -0.1)
    np.testing.assert_allclose(model.ts * rate, g @ (dslip * wheels), atol=1e-15)
    d_set = slip_disturbance_set(model, [0.02, 0.02], (-20.0, 20.0))
    assert d_set.affine_rank() == 2  # flat: no e_y component (Euler)
    point = g @ (dslip * wheels)
    # support-function containment of the point in D (D is flat, so no facet form)
    directions = np.random.default_rng(0).standard_normal((200, 3))
    assert np.all(directions @ point <= d_set.support(directions) + 1e-15)
