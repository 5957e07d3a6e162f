"""Attacks on a slip certificate in C (rlmpc.studies.slip_attack.attack_native) against the
Python reference (attack): from the same seed the same slips, the same states and gauges to
1e-12 and identical counts, for the three adversaries, on a periodic certificate along a
20-sample circle and on the paper circle's funnel with its hand-off to the invariant tube
(whose gauge climbs the polar graph), also beyond the certified slip where runs leave the
tube; and the C entry point's refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rlmpc.model.problem import paper_problem
from rlmpc.studies.slip_attack import ADVERSARIES, NATIVE, attack, attack_native
from rlmpc.studies.slip_certificate import PAPER_START, certify_circle

pytestmark = pytest.mark.skipif(not NATIVE, reason="the C attack is not built")
PROBLEM = paper_problem("zoh")


def compare(problem, certificate, adversary: str, runs: int, steps: int, seed: int):
    python_trace: list = []
    native_trace: list = []
    python = attack(problem, certificate, adversary, runs, steps, seed, trace=python_trace)
    native = attack_native(problem, certificate, adversary, runs, steps, seed,
                           trace=native_trace)
    assert native is not None
    np.testing.assert_array_equal(np.vstack([t[1] for t in native_trace]),
                                  np.array([t[1] for t in python_trace]))
    np.testing.assert_allclose(np.vstack([t[0][:-1] for t in native_trace]),
                               np.array([t[0] for t in python_trace]), rtol=0.0, atol=1e-12)
    expected = np.array([t[2] for t in python_trace])
    got = np.concatenate([t[2] for t in native_trace])
    finite = np.isfinite(expected)
    np.testing.assert_array_equal(np.isfinite(got), finite)
    np.testing.assert_allclose(got[finite], expected[finite], rtol=1e-12, atol=1e-15)
    assert (native.runs, native.steps, native.exits, native.violations) == (
        python.runs, python.steps, python.exits, python.violations)
    assert native.max_gauge == pytest.approx(python.max_gauge, rel=1e-12, abs=0.0)
    return native


@pytest.fixture(scope="module")
def periodic():
    from rlmpc.model.paths import circle_trajectory
    from rlmpc.studies import build
    from rlmpc.studies.scenario import paper_scenario
    from rlmpc.studies.slip_certificate import certify_periodic

    model = PROBLEM.model
    problem = build.problem_on(paper_scenario(), circle_trajectory(model.reference, model.ts, 20))
    certificate = certify_periodic(problem, 0.005, np.array([0.01, 0.01, 0.05]),
                                   subdivisions=(4, 4, 4, 2, 2))
    return problem, certificate


@pytest.mark.parametrize("adversary", ADVERSARIES)
def test_a_periodic_certificate_attacked_in_c_is_the_python_attack(periodic,
                                                                   adversary: str) -> None:
    problem, certificate = periodic
    counts = compare(problem, certificate, adversary, 12, 20, seed=4)  # 8 corners, 4 drawn
    assert counts.exits == 0 and counts.max_gauge > 0.1


@pytest.fixture(scope="module")
def circle():
    return certify_circle(PROBLEM, 0.02, PAPER_START)


@pytest.mark.parametrize("adversary", ADVERSARIES)
def test_the_paper_circles_funnel_and_hand_off(circle, adversary: str) -> None:
    counts = compare(PROBLEM, circle, adversary, 3, 40, seed=3)  # the hand-off is at 11
    assert circle.handoff < 40 and counts.exits == 0


@pytest.mark.parametrize("adversary", ADVERSARIES)
def test_beyond_the_certified_slip_the_same_exits(periodic, adversary: str) -> None:
    problem, certificate = periodic
    wider = dataclasses.replace(certificate, slip_spread=0.08)  # 16x the certified interval
    counts = compare(problem, wider, adversary, 10, 20, seed=6)
    assert counts.exits > 0


def test_the_entry_point_refuses_bad_arguments(periodic) -> None:
    from rlmpc._native.funnel import attack as attack_in_c

    problem, certificate = periodic
    from rlmpc.studies.slip_attack import _affine_law, _draws, _tube_table

    steps = 5
    model = problem.model
    references = np.ascontiguousarray(model.reference.pose(model.ts * np.arange(steps + 1)))
    choices, options = _draws("random_search", np.random.default_rng(0), steps, 0.005,
                              model.robot.nominal_slip)

    def arguments() -> list:
        return [references[0].copy(), references, steps, np.full((4, 2), 0.15), choices.copy(),
                options, np.array([0.05, 0.15, model.ts]), np.array([0.5, 0.5, 0.5, 20.0]),
                *_affine_law(model, certificate, steps), *_tube_table(certificate, steps),
                np.zeros((steps + 1, 3)), np.zeros((steps, 2)), np.zeros(steps),
                np.zeros(3, np.int64), np.zeros(1)]

    attack_in_c(*arguments())
    good = arguments()
    for index, value in [(0, np.array([np.nan, 0.0, 0.0])), (2, -1), (2, 10**9),
                         (4, np.full(steps, 4, np.int32)), (4, np.full(steps, -3, np.int32)),
                         (5, np.zeros((steps, 0, 2))), (6, np.array([0.05, -0.15, 0.2])),
                         (13, np.full(steps + 1, 10**6, np.int64)),
                         (14, good[14][::-1].copy()), (17, 10**6), (17, -2),
                         (19, np.array([0, 10**7], np.int64)), (26, np.zeros(2, np.int64))]:
        changed = arguments()
        changed[index] = value
        with pytest.raises(ValueError):
            attack_in_c(*changed)
    aliased = arguments()
    aliased[25] = aliased[23].reshape(-1)[:steps]  # gauges written inside the errors
    with pytest.raises(ValueError):
        attack_in_c(*aliased)
    for index, value in [(1, references.astype(np.float32)), (4, choices.astype(np.int64)),
                         (23, np.zeros((3, steps + 1)).T)]:
        changed = arguments()
        changed[index] = value
        with pytest.raises(TypeError):
            attack_in_c(*changed)
    with pytest.raises(TypeError):
        attack_in_c(*good[:-1])
