"""The slip estimator's recursion in C gives the Python reference's numbers to the last bit.

Fed the same samples (arcs of every turn, the near-zero-turn branch of the sinc, headings
that wrap, estimates held at the bounds, NaN), the C recursion (``native=True``) and the
Python one (``native=False``) give the same estimates and flags; the pose it reconstructs
from an error is :func:`~rlmpc.model.error_model.pose_from_error`'s; the estimating
controller runs the same closed loop with either, through slip changes that make it
re-design; and the C type refuses every bad argument with a typed error.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rlmpc import RobustLMPC, paper_problem
from rlmpc.control.adaptive import SlipAdaptiveController
from rlmpc.errors import ParameterError
from rlmpc.model.error_model import pose_from_error
from rlmpc.model.estimation import NATIVE_RECURSION, SlipEstimator
from rlmpc.model.plant import NonlinearPlant
from rlmpc.studies.simulation import simulate

pytestmark = pytest.mark.skipif(not NATIVE_RECURSION,
                                reason="the C recursion (rlmpc._native.slip) was not built")

PROBLEM = paper_problem()
ROBOT, TS = PROBLEM.model.robot, PROBLEM.model.ts


def _pair(**settings: float) -> tuple[SlipEstimator, SlipEstimator]:
    return (SlipEstimator(ROBOT, TS, native=True, **settings),
            SlipEstimator(ROBOT, TS, native=False, **settings))


def _samples(rng: np.random.Generator, count: int) -> list[tuple[float, ...]]:
    """(x0, y0, t0, x1, y1, t1, w_l, w_r): arcs driven by wheels that slip in [0, 0.3],
    and hostile samples (wheels too slow for the motion: held at 0; NaN, inf, huge)."""
    r, half_track = ROBOT.wheel_radius, 0.5 * ROBOT.track_width
    out = []
    for k in range(count):
        x0, y0 = rng.uniform(-5.0, 5.0, 2)
        t0 = rng.uniform(-20.0, 20.0)  # far outside [-pi, pi): the turn wraps
        kind = k % 6
        turn = (rng.uniform(-1e-9, 1e-9) if kind == 0 else  # the sinc's series branch
                rng.uniform(-3.0, 3.0) if kind == 1 else rng.uniform(-0.3, 0.3))
        speed = rng.uniform(0.1, 1.0)
        half = 0.5 * turn
        sinc = math.sin(half) / half if abs(half) > 1e-9 else 1.0
        mid = t0 + half
        x1 = x0 + TS * speed * sinc * math.cos(mid)
        y1 = y0 + TS * speed * sinc * math.sin(mid)
        omega = turn / TS
        traction = 1.0 - rng.uniform(0.0, 0.3, 2)
        wheels = np.array([speed - omega * half_track, speed + omega * half_track])
        wheels = wheels / (r * traction) / (3.0 if kind == 2 else 1.0)
        sample = [x0, y0, t0, x1, y1, t0 + turn + 2 * math.pi * rng.integers(-2, 3),
                  *wheels]
        if kind == 3 and k % 500 > 450:  # a NaN stays in the sums until the next reset
            sample[int(rng.integers(8))] = [math.nan, math.inf, 1e300][int(rng.integers(3))]
        out.append(tuple(float(v) for v in sample))
    return out


@pytest.mark.parametrize("forgetting, max_slip", [(0.9, 0.9), (1.0, 0.5), (0.3, 0.2)])
def test_the_c_recursion_gives_the_python_estimates_to_the_last_bit(
        forgetting: float, max_slip: float) -> None:
    native, python = _pair(forgetting=forgetting, max_slip=max_slip)
    assert native.native and not python.native
    bounded = 0
    for k, sample in enumerate(_samples(np.random.default_rng(7), 3000)):
        if k % 500 == 0:
            prior = [0.03 * (k // 500), 0.03]
            native.reset(prior)
            python.reset(prior)
        native.update_scalars(*sample)
        python.update_scalars(*sample)
        left, right = native.slip_pair
        assert (float.hex(left), float.hex(right)) == tuple(
            float.hex(v) for v in python.slip_pair), (k, sample)
        assert native.bounded == python.bounded
        bounded += native.bounded
    assert 100 < bounded < 2500  # both branches taken


def test_observe_reconstructs_the_pose_and_updates_from_the_last_one() -> None:
    native, python = _pair()
    rng = np.random.default_rng(3)
    for run in range(3):
        native.reset(ROBOT.nominal_slip)
        python.reset(ROBOT.nominal_slip)
        poses = []
        for k in range(60):
            reference = rng.uniform([-3, -3, -4], [3, 3, 4])
            error = rng.uniform(-0.5, 0.5, 3)
            wheels = rng.uniform(5.0, 15.0, 2)
            got = native.observe(*error, *reference, *wheels)
            assert got == python.observe(*error, *reference, *wheels)
            poses.append((pose_from_error(reference, error), wheels))
            if k == 0:  # nothing to estimate from after a reset
                assert got == tuple(ROBOT.nominal_slip)
        # the same estimates (to 1e-12: NumPy's cos may round apart from libm's) through
        # update_scalars on pose_from_error's poses, each sample under its wheel speeds
        direct = SlipEstimator(ROBOT, TS, native=False)
        for (start, _), (end, wheels) in itertools.pairwise(poses):
            direct.update_scalars(*start, *end, *wheels)
        np.testing.assert_allclose(direct.slip_pair, python.slip_pair, rtol=0, atol=1e-12)


def test_the_estimating_controller_runs_the_same_loop_with_either_recursion() -> None:
    slips = np.full((160, 2), 0.15)
    slips[30:], slips[90:] = [0.05, 0.1], [0.2, 0.25]  # two changes: re-designs
    results = {}
    for native in (True, False):
        controller = SlipAdaptiveController(
            PROBLEM, RobustLMPC, SlipEstimator(ROBOT, TS, native=native))
        results[native] = simulate(controller, NonlinearPlant(PROBLEM.model, slips),
                                   PROBLEM, np.array([-0.10, -0.20, -0.20]), 160)
        assert controller.redesigns >= 2
    for field in ("wheel_speeds", "error", "slip_estimate"):
        assert np.array_equal(getattr(results[True], field), getattr(results[False], field))


def test_the_command_the_estimator_is_fed_is_the_one_applied() -> None:
    controller = SlipAdaptiveController(PROBLEM, RobustLMPC)
    plant = NonlinearPlant(PROBLEM.model, np.full((80, 2), 0.05))
    e = plant.reset(np.array([-0.10, -0.20, -0.20]))
    controller.reset(e)
    for k in range(80):
        step = controller.step(e)
        assert np.array_equal(step.wheel_speeds, controller.previous_wheel_speeds)
        e = plant.step(k, step.wheel_speeds)


def test_the_c_type_refuses_bad_arguments_with_typed_errors() -> None:
    from rlmpc._native.slip import Recursion

    for bad in ((0.0, 0.075, 0.2, 0.9, 0.9), (0.05, math.nan, 0.2, 0.9, 0.9),
                (0.05, 0.075, -0.2, 0.9, 0.9), (0.05, 0.075, 0.2, 1.5, 0.9),
                (0.05, 0.075, 0.2, 0.9, 1.0), (0.05, 0.075, 0.2, math.nan, 0.9)):
        with pytest.raises(ValueError):
            Recursion(*bad)
    with pytest.raises(TypeError):
        Recursion(0.05, 0.075, 0.2, 0.9)
    recursion = Recursion(0.05, 0.075, 0.2, 0.9, 0.9)
    recursion.reset(1.0, 1.0, 0.85, 0.85, 0.15, 0.15)
    before = recursion.state()
    for args in ((0.0,) * 7, (0.0,) * 9, ("1",) + (0.0,) * 7, (None,) + (0.0,) * 7,
                 (10**400,) + (0.0,) * 7):
        for method in (recursion.update, recursion.observe):
            with pytest.raises((TypeError, OverflowError)):
                method(*args)
    for args in ((0.0, 1.0, 1.0, 1.0, 0.1, 0.1), (1.0, 1.0, math.inf, 1.0, 0.1, 0.1),
                 (1.0, 1.0, 1.0, 1.0, math.nan, 0.1)):
        with pytest.raises(ValueError):
            recursion.reset(*args)
    assert recursion.state() == before  # a refused call changes nothing
    with pytest.raises(ParameterError, match="native must be None, True or False"):
        SlipEstimator(ROBOT, TS, native="yes")  # type: ignore[arg-type]
