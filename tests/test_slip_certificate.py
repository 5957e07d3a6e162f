"""The funnel certificate on the exact slipping robot: the one-step enclosure holds every
error the robot reaches (stepped in floating point, not through the enclosure's own
formulas), the Jacobian agrees with finite differences, the invariant tube at nominal 0 is
invariant under worst-case slips sampled on its vertices, a certificate from the paper's
start keeps every adversarial run inside its tubes and E, and what cannot be certified is
refused with a typed one-line error."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rlmpc.errors import ParameterError, SetComputationError
from rlmpc.model.error_model import pose_from_error, tracking_error
from rlmpc.model.problem import paper_problem
from rlmpc.sets.funnel import (
    ClosedLoop,
    SampleStep,
    contained_in,
    invariant_tube,
    jacobian_at,
    step_enclosure,
)
from rlmpc.sets.zonotope import Zonotope
from rlmpc.studies.slip_attack import attack
from rlmpc.studies.slip_certificate import PAPER_START, certify_circle, paper_gain

PROBLEM = paper_problem("zoh")
MODEL = PROBLEM.model
GAIN = paper_gain(PROBLEM)
REST = SampleStep.at_rest(MODEL.reference.speed, MODEL.reference.turn_rate, MODEL.feedforward)
CORNERS = [np.array(s) for s in itertools.product((-1.0, 1.0), repeat=2)]


def _loop(spread: float) -> ClosedLoop:
    return ClosedLoop(MODEL.robot, MODEL.ts, GAIN, [spread, spread], 20.0, PROBLEM.error_limit)


def _robot_next(step: SampleStep, e: np.ndarray, slip_deviation: np.ndarray) -> np.ndarray:
    """The error after one sample of the robot itself (arc_step in floats) under
    w = w_ff + u_bar + K (e - e_bar)."""
    reference = MODEL.reference.pose(0.0)
    wheels = step.feedforward + step.nominal_input + GAIN @ (e - step.nominal_error)
    pose = MODEL.robot.step(pose_from_error(reference, e), wheels, MODEL.ts,
                            MODEL.robot.nominal_slip + slip_deviation)
    return tracking_error(pose, MODEL.reference.pose(MODEL.ts))


def _nominal_step(e_bar: np.ndarray) -> SampleStep:
    u_bar = paper_gain(PROBLEM, 4.0) @ e_bar
    return SampleStep(MODEL.reference.speed, MODEL.reference.turn_rate, MODEL.feedforward,
                      e_bar, u_bar, MODEL.sampled_error(e_bar, u_bar))


@pytest.mark.parametrize("e_bar", [np.zeros(3), np.array(PAPER_START)])
def test_the_enclosure_holds_every_error_the_robot_reaches(e_bar: np.ndarray) -> None:
    spread = 0.02
    loop = _loop(spread)
    step = _nominal_step(e_bar)
    z = Zonotope.box([-0.01, -0.02, -0.08], [0.01, 0.02, 0.08])
    successor = step_enclosure(loop, step, z, None, (4, 4, 4, 2, 2))
    rng = np.random.default_rng(1)
    ys = np.vstack([z.sample(rng, 300, True), z.sample(rng, 300, False)])
    slips = [spread * c for c in CORNERS] + [rng.uniform(-spread, spread, 2) for _ in range(4)]
    gauges = [successor.gauge(_robot_next(step, e_bar + y, s) - step.next_nominal_error)
              for y in ys for s in slips]
    assert max(gauges) <= 1.0
    # and it is not vacuous: the reached errors fill a good part of it
    assert max(gauges) > 0.5


def test_the_jacobian_agrees_with_finite_differences_of_the_robot() -> None:
    loop = _loop(0.02)
    e_bar = np.array([0.03, -0.05, 0.1])
    step = _nominal_step(e_bar)
    x = np.array([0.002, -0.001, 0.01, 0.004, -0.003])
    jacobian = jacobian_at(loop, step, x)

    def g(point: np.ndarray) -> np.ndarray:
        return _robot_next(step, e_bar + point[:3], point[3:])

    h = 1e-6
    numeric = np.column_stack([(g(x + h * np.eye(5)[j]) - g(x - h * np.eye(5)[j])) / (2 * h)
                               for j in range(5)])
    assert np.allclose(jacobian, numeric, rtol=1e-6, atol=1e-7)
    # at the nominal 0 the y-block is the ZOH model's closed loop A + B K
    a, b = MODEL.matrices
    assert np.allclose(jacobian_at(loop, REST, np.zeros(5))[:, :3], a + b @ GAIN, atol=1e-12)


def test_the_invariant_tube_holds_under_worst_case_slips_on_its_vertices() -> None:
    loop = _loop(0.005)
    tube = invariant_tube(loop, REST, epsilon=1e-4, subdivisions=(4, 4, 4, 2, 2))
    assert tube.slack > 0.0 and tube.margins.holds
    assert contained_in(tube.successor, tube.set) > 0.0
    rng = np.random.default_rng(2)
    vertices = tube.set.sample(rng, 400, True)
    gauges = [tube.set.gauge(_robot_next(REST, y, 0.005 * c)) for y in vertices for c in CORNERS]
    assert max(gauges) <= 1.0


def test_a_certificate_from_the_paper_start_holds_under_adversarial_slip() -> None:
    certificate = certify_circle(PROBLEM, 0.02, PAPER_START)
    assert 0 < certificate.handoff < 40 and certificate.handoff_slack > 0.0
    assert all(m.holds for m in certificate.funnel.margins[: certificate.handoff])
    # e_bar(0) + Z_0 is the start itself, and the nominal ends inside Z_inf
    assert certificate.funnel.sets[0].order == 0
    assert np.array_equal(certificate.nominal[0], np.array(PAPER_START))
    for adversary in ("bang_bang", "greedy", "random_search"):
        counts = attack(PROBLEM, certificate, adversary, 3, 60, seed=3)
        assert counts.exits == 0 and counts.violations == 0
        assert 0.3 < counts.max_gauge <= 1.0


def test_what_cannot_be_certified_is_refused_with_a_typed_error() -> None:
    with pytest.raises(SetComputationError, match="slip"):
        invariant_tube(_loop(0.05), REST, epsilon=1e-4, subdivisions=(4, 4, 4, 2, 2))
    with pytest.raises(SetComputationError, match="sample 0"):  # e_theta 0.6 is outside E
        certify_circle(PROBLEM, 0.005, [0.0, 0.0, 0.6])
    with pytest.raises(ParameterError, match="slip_spread"):
        _loop(0.2)
    with pytest.raises(ParameterError, match="nominal at 0"):
        invariant_tube(_loop(0.005), _nominal_step(np.array(PAPER_START)))


def test_a_periodic_certificate_returns_inside_its_start_box_and_holds_on_a_lap() -> None:
    from rlmpc.model.paths import circle_trajectory
    from rlmpc.studies import build
    from rlmpc.studies.scenario import paper_scenario
    from rlmpc.studies.slip_certificate import certify_periodic

    scenario = paper_scenario()
    problem = build.problem_on(scenario, circle_trajectory(MODEL.reference, MODEL.ts, 20))
    half = np.array([0.01, 0.01, 0.05])
    certificate = certify_periodic(problem, 0.005, half, subdivisions=(4, 4, 4, 2, 2))
    last = certificate.funnel.sets[-1]
    assert np.all(np.abs(last.center) + last.halfwidths() < half)  # Z_20 inside Z_0
    assert certificate.return_slack > 0.0
    for adversary in ("bang_bang", "greedy"):
        counts = attack(problem, certificate, adversary, 9, 20, seed=4)  # 8 box corners first
        assert counts.exits == 0 and counts.violations == 0
    # a start box that the tube cannot return into is refused, naming the box
    with pytest.raises(SetComputationError, match="start box"):
        certify_periodic(problem, 0.005, [0.01, 0.01, 0.005], subdivisions=(4, 4, 4, 2, 2))


def test_the_certify_command_writes_nothing_when_nothing_certifies(tmp_path) -> None:
    from rlmpc.studies.certify_command import certify_scenario
    from rlmpc.studies.scenario import load_scenario

    scenario = load_scenario("examples/certified_paper.toml")
    with pytest.raises(SetComputationError, match="sample 0"):
        certify_scenario(scenario, tmp_path / "out", start_box=(0.3, 0.3, 0.3))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("arguments, expected", [
    (["--runs", "-5"], "--runs must be 0"),
    (["--runs", "100000000000"], "MAX_RUNS"),
    (["--largest", "-1"], "must exceed the scenario's slip_spread"),
    (["--start-box", "nan", "0", "0"], "finite"),
])
def test_the_certify_command_refuses_bad_arguments_in_one_line_before_any_work(
        tmp_path, capsys, arguments, expected) -> None:  # type: ignore[no-untyped-def]
    from rlmpc.cli import main

    out = tmp_path / "out"
    assert main(["certify", "examples/certified_paper.toml", "--out", str(out),
                 *arguments]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlmpc: error: ") and expected in lines[0]
    assert not out.exists()


def test_the_certify_command_refuses_a_device_as_its_folder(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from rlmpc.cli import main

    assert main(["certify", "examples/certified_paper.toml", "--out", "/dev/null"]) == 2
    assert "character device, not a folder" in capsys.readouterr().err
