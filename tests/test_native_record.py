"""The ControlStep the C step builds itself (``_native/step_record.c``) against the Python
step's: every field of the same type and value (commands to 1e-12 rad/s), each step's arrays
its own after hundreds of later steps (the vectors live in blocks of 256 steps), and every
measurement the C step does not read (lists, other shapes, strides, byte orders, dtypes)
taken through the Python checks with the same result or the same typed error."""

from __future__ import annotations

import numpy as np
import pytest

from rlmpc import LaguerreBasis, paper_problem
from rlmpc.bench.scenarios import bench_scenarios
from rlmpc.control.controller import LMPC
from rlmpc.control.native import NATIVE_STEP
from rlmpc.control.qp import QPStatus
from rlmpc.control.robust import RobustLMPC
from rlmpc.control.step import ControlStep, PlanSource
from rlmpc.errors import MeasurementError, ShapeError

pytestmark = pytest.mark.skipif(not NATIVE_STEP, reason="rlmpc._native.step was not built")

STRESS = bench_scenarios()["stress"]
TOLERANCE = 1e-12  # rad/s
BUILDS = {
    "lmpc": lambda native: LMPC(STRESS.problem, native=native),
    "mpc": lambda native: LMPC(STRESS.problem, LaguerreBasis.pulse(2, 15), native=native),
    "robust_lmpc": lambda native: RobustLMPC(STRESS.problem, native=native),
}
FIELD_TYPES = (np.ndarray, np.ndarray, np.ndarray, QPStatus, PlanSource, int, float, bool, bool)


def _same(a: ControlStep, b: ControlStep) -> None:
    """b (the C step's) as a (the Python step's): the type of every field, and its value."""
    assert type(b) is ControlStep and len(b) == len(a) == 9
    for field, kind, x, y in zip(ControlStep._fields, FIELD_TYPES, a, b, strict=True):
        assert type(y) is type(x) or kind is np.ndarray, (field, type(x), type(y))
        assert isinstance(y, kind), (field, type(y))
        if kind is np.ndarray:
            assert y.dtype == np.float64 and y.shape == (2,), (field, y.dtype, y.shape)
            assert float(np.max(np.abs(x - y))) <= TOLERANCE, (field, x, y)
        elif field != "solve_time":  # DAQP's own clock
            assert x == y, (field, x, y)


@pytest.mark.parametrize("name", list(BUILDS))
def test_every_field_matches_the_python_step_and_stays_its_own(name: str) -> None:
    """Six episodes from the corners of E - Z off the model (disturbances of four times D
    now and then, so the fallbacks, the guard and the re-anchoring are reached): 300 steps,
    past a block of 256, each step's arrays unchanged at the end."""
    python, native = BUILDS[name](False), BUILDS[name](True)
    assert native.native and not python.native
    rng = np.random.default_rng(3)
    a, b = python.problem.model.matrices
    half = python.problem.disturbance.halfwidths()
    kept: list[tuple[ControlStep, list[np.ndarray]]] = []
    sources = set()
    for episode in range(6):
        e = np.array(STRESS.initial_errors[episode % len(STRESS.initial_errors)])
        python.reset(e)
        native.reset(e)
        for k in range(50):
            x, y = python.step(e), native.step(e)
            _same(x, y)
            kept.append((y, [np.array(v) for v in y[:3]]))
            sources.add(y.source)
            scale = 4.0 if k % 9 == 4 else 1.0
            e = a @ e + b @ x.feedback + scale * rng.choice([-1.0, 1.0], size=3) * half
        assert python.sample == native.sample
    assert len(kept) == 300 and PlanSource.OPTIMAL in sources
    for step, copies in kept:  # no later step wrote into an earlier step's arrays
        for vector, copy in zip(step[:3], copies, strict=True):
            assert np.array_equal(vector, copy)


@pytest.mark.parametrize("name", ["lmpc", "robust_lmpc"])
def test_measurements_the_c_step_does_not_read_go_through_the_python_checks(name: str) -> None:
    """A list, a big-endian array, a strided view and a float32 array step as the same
    float64 (3,) array does; other shapes are a ShapeError, a NaN a MeasurementError, each
    leaving the controller where it was."""
    e = np.array(STRESS.initial_errors[1])
    forms = [list(e), np.ascontiguousarray(e, dtype=">f8"), np.repeat(e, 2)[::2]]
    reference = BUILDS[name](True)
    reference.reset(e)
    expected = reference.step(e)
    for form in forms:
        controller = BUILDS[name](True)
        controller.reset(e)
        _same(expected, controller.step(form))
        assert controller.sample == reference.sample
    single = BUILDS[name](True)
    single.reset(e)
    assert single.step(e.astype(np.float32)).status is expected.status
    controller = BUILDS[name](True)
    controller.reset(e)
    for bad, error in ((e.reshape(1, 3), ShapeError), (np.zeros(4), ShapeError),
                       (np.array([np.nan, 0.0, 0.0]), MeasurementError),
                       (np.array([0.0, np.inf, 0.0], dtype=">f8"), MeasurementError)):
        with pytest.raises(error):
            controller.step(bad)
        assert controller.sample == 0
    _same(expected, controller.step(e))  # nothing the refused calls did is left


def test_the_paper_controller_records_through_the_c_step() -> None:
    """The default controller (native=None) steps through the C record where it was built:
    its step is the Python step's."""
    paper = paper_problem()
    python, native = RobustLMPC(paper, native=False), RobustLMPC(paper)
    assert native.native
    e = np.array([-0.10, -0.20, -0.20])
    python.reset(e)
    native.reset(e)
    _same(python.step(e), native.step(e))
