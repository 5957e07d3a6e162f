"""The certified nonlinear tube along a trajectory (the figure-eight's speed envelope)."""

from pathlib import Path

import numpy as np
import pytest

from rlmpc.control.envelope import centre_regulator
from rlmpc.control.nonlinear_tube import design_nonlinear_envelope_tube
from rlmpc.errors import SetComputationError
from rlmpc.model.reference import SpeedEnvelope
from rlmpc.sets.remainder import (
    RemainderRegion,
    envelope_cells,
    envelope_remainder_bound,
    remainder_bound,
)
from rlmpc.sets.zonotope import Zonotope
from rlmpc.studies import build
from rlmpc.studies.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _eight():
    """examples/figure_eight.toml (Euler, the paper's weights)."""
    return build.problem(load_scenario(EXAMPLES / "figure_eight.toml").at({}))


def test_point_envelope_matches_the_circle_bound():
    from rlmpc.control.lqr import LinearQuadraticRegulator
    from rlmpc.model.problem import paper_problem
    problem = paper_problem("zoh")
    model = problem.model
    a, b = model.matrices
    gain = LinearQuadraticRegulator(a, b, problem.q, problem.r).k
    region = RemainderRegion.symmetric((0.01, 0.01, 0.05), (0.2, 0.2))
    z = Zonotope.box(-np.array([0.004, 0.004, 0.01]), np.array([0.004, 0.004, 0.01]))
    circle = remainder_bound(model, gain, z, region, (0.005, 0.005))
    v, w = model.reference.speed, model.reference.turn_rate
    point = SpeedEnvelope((v - 1e-9, v + 1e-9), (w - 1e-9, w + 1e-9))
    bound = envelope_remainder_bound(model, gain, z, region, envelope_cells(model, point, (1, 1)),
                                     (0.005, 0.005), (1, 1, 1, 1, 1, 12, 12, 12, 1, 1))
    assert np.all(bound.lower <= circle.lower + 1e-9)
    assert np.all(bound.upper >= circle.upper - 1e-9)
    np.testing.assert_allclose(bound.upper[:2], circle.upper[:2], rtol=1e-4)


def test_envelope_bound_covers_sampled_remainders():
    """rho = F(e, u_eff; p) - A(p) e - B(p) u_eff sampled over the envelope stays inside."""
    problem = _eight()
    model = problem.model
    envelope = SpeedEnvelope.of(model.reference, model.reference.steps)
    gain = centre_regulator(problem, envelope).k
    region = RemainderRegion.symmetric((0.005, 0.005, 0.02), (0.1, 0.1))
    h = np.array([0.002, 0.002, 0.005])
    z = Zonotope.box(-h, h)
    bound = envelope_remainder_bound(model, gain, z, region, envelope_cells(model, envelope,
                                                                            (2, 4)))
    rng = np.random.default_rng(3)
    robot = model.robot
    (v0, v1), (w0, w1) = envelope.speed, envelope.turn_rate
    worst_lo, worst_hi = np.zeros(3), np.zeros(3)
    for _ in range(400):
        v_r, w_r = rng.uniform(v0, v1), rng.uniform(w0, w1)
        y = rng.uniform(-h, h)
        e = rng.uniform(region.error_lower, region.error_upper) + y
        u = rng.uniform(region.input_lower, region.input_upper) + gain @ y
        a, b = model.discrete_matrices([v_r], [w_r])
        wheels = robot.wheel_speeds(np.array([v_r]), np.array([w_r]))[0] + u
        sbar = 1.0 - robot.nominal_slip
        r, track = robot.wheel_radius, robot.track_width
        v = r * (sbar[0] * wheels[0] + sbar[1] * wheels[1]) / 2
        omega = r * (sbar[1] * wheels[1] - sbar[0] * wheels[0]) / track
        ts = model.ts
        phi, phi_r = omega * ts, w_r * ts
        alpha = e[2] + phi_r / 2 - phi
        chord_r = v_r * ts * np.sinc(phi_r / 2 / np.pi)
        sinc_phi = np.sinc(phi / np.pi)
        cosc_phi = (1 - np.cos(phi)) / phi if phi != 0 else 0.0
        f = np.array([np.cos(phi) * e[0] + np.sin(phi) * e[1] + chord_r * np.cos(alpha)
                      - v * ts * sinc_phi,
                      -np.sin(phi) * e[0] + np.cos(phi) * e[1] + chord_r * np.sin(alpha)
                      + v * ts * cosc_phi,
                      e[2] + phi_r - phi])
        rho = f - a[0] @ e - b[0] @ u
        worst_lo, worst_hi = np.minimum(worst_lo, rho), np.maximum(worst_hi, rho)
    assert np.all(worst_lo >= bound.lower - 1e-12) and np.all(worst_hi <= bound.upper + 1e-12)


def test_default_eight_refuses_with_one_line():
    problem = _eight()
    model = problem.model
    envelope = SpeedEnvelope.of(model.reference, model.reference.steps + 20)
    lqr = centre_regulator(problem, envelope)
    region = RemainderRegion.symmetric((0.005, 0.005, 0.02), (0.1, 0.1))
    with pytest.raises(SetComputationError) as raised:
        design_nonlinear_envelope_tube(problem, envelope, lqr, region, (0.002, 0.002), 20,
                                       cells=(2, 4))
    message = str(raised.value)
    assert "\n" not in message
    assert message.startswith("no certified nonlinear tube fits the envelope")
    assert "room" in message and "slower" not in message


def test_slow_eight_is_certified_on_the_robot():
    """examples/certified_nonlinear_eight.toml: the fixed point exists and holds everywhere."""
    scenario = load_scenario(EXAMPLES / "certified_nonlinear_eight.toml").at({})
    problem = build.problem(scenario)
    model = problem.model
    envelope = SpeedEnvelope.of(model.reference, model.reference.steps + scenario.horizon)
    lqr = centre_regulator(problem, envelope)
    error, inputs = np.array(scenario.tube_region[:3]), scenario.tube_region[3]
    region = RemainderRegion.symmetric(error, (inputs, inputs))
    spread = (scenario.slip_spread, scenario.slip_spread)
    tube = design_nonlinear_envelope_tube(problem, envelope, lqr, region, spread,
                                          scenario.horizon, epsilon=5e-4, cells=(2, 4))
    assert tube.tube.check.invariant and tube.tube.check.max_violation <= 0.0
    assert len(tube.tube.vertex_checks) == 4
    assert all(v.invariant and v.max_violation <= 0.0 for v in tube.tube.vertex_checks)
    assert tube.room > 0.0
    assert np.all(tube.z.halfwidths() < [0.001, 0.005, 0.05])
