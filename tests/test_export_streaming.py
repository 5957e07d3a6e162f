"""The streaming export: the caller passes the reference preview to each step.

A streaming controller stores no reference; through its shared library, with each step's
preview taken from the reference, it follows the Python controller to 1e-12 rad/s with the
same statuses and sources on a run it has not seen (the slipping robot, tube left and
re-entered); hostile previews and pointers return an error code and change nothing; its
constants and workspace do not grow with the path.
"""

from __future__ import annotations

import ctypes
import dataclasses
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from rlmpc import LMPC, RobustLMPC, paper_problem
from rlmpc.bench.scenarios import figure_eight_problem
from rlmpc.control.step import StepCode
from rlmpc.errors import ParameterError
from rlmpc.export.codegen import export_controller
from rlmpc.model.paths import figure_eight_trajectory
from rlmpc.model.plant import NonlinearPlant

needs_cc = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                              reason="the host tests of the export need cc and make")
DOUBLE_BOUND = 1e-12  # rad/s
E0 = np.array([-0.05, 0.04, -0.05])


class StepResult(ctypes.Structure):
    _fields_ = [("outputs", ctypes.c_double * 16), ("status", ctypes.c_int),
                ("source", ctypes.c_int), ("iterations", ctypes.c_int),
                ("solve_time", ctypes.c_double), ("saturated", ctypes.c_int),
                ("recovered", ctypes.c_int)]


def _vector(*values: float) -> ctypes.Array:  # type: ignore[type-arg]
    return (ctypes.c_double * len(values))(*values)


def _library(out: Path, prefix: str) -> ctypes.CDLL:
    run = subprocess.run(["make", "-s", "-C", str(out), "shared"], capture_output=True,
                         text=True, timeout=300, check=False)
    assert run.returncode == 0, run.stderr
    library = ctypes.CDLL(str(out / "build" / f"lib{prefix}controller.so"))
    library.__getattr__(f"{prefix}controller_workspace_size").restype = ctypes.c_size_t
    return library


@pytest.fixture(scope="module")
def streamed(tmp_path_factory: pytest.TempPathFactory) -> tuple:  # type: ignore[type-arg]
    problem = figure_eight_problem()
    out = tmp_path_factory.mktemp("streaming") / "eight"
    summary = export_controller(RobustLMPC(problem, native=False), out, prefix="bot_",
                                test_steps=120, streaming=True)
    return problem, out, summary, _library(out, "bot_")


def _preview(controller: RobustLMPC, k: int) -> ctypes.Array:  # type: ignore[type-arg]
    """Samples k..k+Np-1 of the reference, [v_r, omega_r, w_ff_l, w_ff_r] each."""
    samples = controller.trajectory_samples
    assert samples is not None
    rows = samples.reference[k:k + controller.basis.horizon]
    return _vector(*rows.reshape(-1))


@needs_cc
def test_the_streamed_step_follows_the_python_controller_off_the_model(streamed) -> None:  # type: ignore[no-untyped-def]
    problem, out, summary, library = streamed
    assert summary["streaming"] and "#define BOT_CONTROLLER_PREVIEW 15" in (
        out / "include" / "bot_controller.h").read_text()
    run = subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True,
                         text=True, timeout=300, check=False)
    assert run.returncode == 0, run.stdout + run.stderr  # the vectors, through previews
    workspace = ctypes.create_string_buffer(library.bot_controller_workspace_size())
    assert library.bot_controller_init(workspace) == 0
    reference = RobustLMPC(problem, native=False)
    slips = np.full((200, 2), 0.15)
    slips[60:75, 0] = 0.6  # off the model: the tube is left, the relaxed QP runs
    plant = NonlinearPlant(problem.model, slips)
    e = plant.reset(E0)
    reference.reset(e)
    assert library.bot_controller_reset(workspace, _vector(*e), None, 0) == 0
    result, recovered, sources = StepResult(), 0, set()
    for k in range(200):
        expected = reference.step(e)
        assert library.bot_controller_step_preview(
            workspace, _vector(*e), _preview(reference, k), 15, ctypes.byref(result)) == 0
        np.testing.assert_allclose(result.outputs[:6], np.concatenate(
            [expected.wheel_speeds, expected.feedback, expected.nominal_feedback]), rtol=0,
            atol=DOUBLE_BOUND)
        assert (result.status, result.source, result.recovered) == (
            int(expected.status), int(expected.source), int(expected.recovered))
        recovered += result.recovered
        sources.add(result.source)
        e = plant.step(k, expected.wheel_speeds)
    assert recovered > 0 and len(sources) > 1


@needs_cc
def test_hostile_previews_and_pointers_return_a_code_and_change_nothing(streamed) -> None:  # type: ignore[no-untyped-def]
    problem, _, _, library = streamed
    preview_error, argument = int(StepCode.ERROR_PREVIEW), int(StepCode.ERROR_ARGUMENT)
    workspace = ctypes.create_string_buffer(library.bot_controller_workspace_size())
    zeroed = ctypes.create_string_buffer(library.bot_controller_workspace_size())
    result = StepResult()
    reference = RobustLMPC(problem, native=False)
    e = E0.copy()
    good = _preview(reference, 0)
    # never initialised (zero-filled): not ready, on every call
    assert library.bot_controller_step_preview(zeroed, _vector(*e), good, 15,
                                               ctypes.byref(result)) == int(
        StepCode.ERROR_NOT_READY)
    assert library.bot_controller_init(workspace) == 0
    assert library.bot_controller_reset(workspace, _vector(*e), None, 1) == int(
        StepCode.ERROR_SAMPLE)  # a streamed run starts at its first preview's sample
    assert library.bot_controller_reset(workspace, None, None, 0) == argument
    assert library.bot_controller_reset(workspace, _vector(*e), None, 0) == 0
    reference.reset(e)
    step = library.bot_controller_step_preview
    assert library.bot_controller_step(workspace, _vector(*e), ctypes.byref(result)) == \
        preview_error  # the stored-reference step has no reference here
    assert step(workspace, _vector(*e), None, 15, ctypes.byref(result)) == preview_error
    assert step(workspace, _vector(*e), good, 14, ctypes.byref(result)) == preview_error
    assert step(workspace, _vector(*e), good, -1, ctypes.byref(result)) == preview_error
    for row, column, bad in ((0, 0, float("nan")), (14, 3, float("nan")),
                             (7, 1, float("inf")), (0, 2, -float("inf"))):
        values = np.array(good[:], dtype=np.float64).reshape(15, 4)
        values[row, column] = bad
        assert step(workspace, _vector(*e), _vector(*values.reshape(-1)), 15,
                    ctypes.byref(result)) == preview_error
    assert step(workspace, None, good, 15, ctypes.byref(result)) == argument
    assert step(workspace, _vector(*e), good, 15, None) == argument
    assert step(workspace, _vector(float("nan"), 0.0, 0.0), good, 15,
                ctypes.byref(result)) == int(StepCode.ERROR_MEASUREMENT)
    # nothing changed: the first real step is the Python controller's first step
    expected = reference.step(e)
    assert step(workspace, _vector(*e), good, 15, ctypes.byref(result)) == 0
    np.testing.assert_allclose(result.outputs[:2], expected.wheel_speeds, rtol=0,
                               atol=DOUBLE_BOUND)


def test_a_streamed_path_of_any_length_has_the_same_constants(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """One lap and ten laps of the figure-eight: the streamed export's constants and
    workspace are the same (no per-sample data); the stored one grows by 32 B a sample."""
    paper = paper_problem()
    summaries = {}
    for laps in (1, 10):
        problem = dataclasses.replace(paper, model=dataclasses.replace(
            paper.model, reference=figure_eight_trajectory(6.0, 40.0, paper.model.ts, laps)))
        for streaming in (True, False):
            out = tmp_path / f"{laps}_{streaming}"
            summaries[laps, streaming] = export_controller(
                LMPC(problem, native=False), out, test_steps=20, streaming=streaming)
            header = (out / "include" / "rlmpc_controller.h").read_text()
            summaries[laps, streaming]["workspace"] = header[header.index("typedef struct"):]
    assert summaries[1, True]["constant_bytes"] == summaries[10, True]["constant_bytes"]
    assert summaries[1, True]["workspace"] == summaries[10, True]["workspace"]
    added = summaries[10, False]["windows"] - summaries[1, False]["windows"]
    assert (summaries[10, False]["constant_bytes"] - summaries[1, False]["constant_bytes"]
            == 32 * added)


def test_streaming_a_constant_reference_is_refused_and_writes_nothing(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from rlmpc.cli import main

    with pytest.raises(ParameterError, match="streaming"):
        export_controller(LMPC(paper_problem(), native=False), tmp_path / "circle",
                          streaming=True)
    assert main(["export", "--out", str(tmp_path / "paper"), "--streaming"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--streaming" in lines[0], lines
    assert list(tmp_path.iterdir()) == []
