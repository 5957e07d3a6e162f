"""``rlmpc export`` on every shipped example and on hostile input.

- The exported controller is the one ``rlmpc run`` builds for the file (same constants,
  the certified tube's rows included), and its C, built on the host as a shared library,
  follows that controller's commands to 1e-12 rad/s on a closed loop.
- Float exports pass their own ``make check`` and flag no saturation the Python controller
  does not; a never-initialised workspace is refused on every call; each command of the
  generated README runs as written.
- What the C step cannot carry exactly is refused before anything is written: more than its
  64 decision variables, a Hessian past the measured conditioning bound, a flash budget
  exceeded; a prefix, an --out or a signal cannot break or leave behind a folder.

Building DAQP dominates a host build, and every export holds the same DAQP sources, so the
shared libraries here reuse one build of DAQP's position-independent objects per precision
(the sources are checked identical first); the step and the constants are built by each
export's own ``make shared``.
"""

from __future__ import annotations

import ctypes
import filecmp
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rlmpc import NonlinearPlant, limits, paper_problem
from rlmpc.control.controller import LMPC
from rlmpc.control.laguerre import LaguerreBasis
from rlmpc.control.native import controller_spec
from rlmpc.control.robust import RobustLMPC
from rlmpc.control.step import GUARD_TOLERANCE
from rlmpc.errors import ParameterError
from rlmpc.export import checks, codegen
from rlmpc.export.codegen import export_controller
from rlmpc.export.design import scenario_controller
from rlmpc.studies import build, experiment
from rlmpc.studies.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCENARIOS = sorted([*EXAMPLES.glob("*.toml"), *EXAMPLES.glob("*.yaml")])
PAPER = paper_problem()
E0 = np.array([-0.10, -0.20, -0.20])
BOUND = 1e-12  # rad/s: the C step against the Python step, wherever the export accepts
needs_cc = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                              reason="the host builds of the export need cc and make")


def _result_type(real: type) -> type:
    class StepResult(ctypes.Structure):
        _fields_ = [("outputs", real * 16), ("status", ctypes.c_int),
                    ("source", ctypes.c_int), ("iterations", ctypes.c_int),
                    ("solve_time", real), ("saturated", ctypes.c_int),
                    ("recovered", ctypes.c_int)]
    return StepResult


class _DaqpObjects:
    """One build of DAQP's PIC objects per precision, copied into each export's build."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.built: dict[str, Path] = {}

    def seed(self, out: Path, precision: str) -> None:
        if precision not in self.built:
            return  # the first export of this precision builds DAQP itself
        first = self.built[precision]
        same = filecmp.dircmp(first / "daqp", out / "daqp")
        assert not (same.diff_files or same.left_only or same.right_only)
        (out / "build" / "pic").mkdir(parents=True)
        for obj in (first / "build" / "pic").glob("daqp_*.o"):
            shutil.copy(obj, out / "build" / "pic" / obj.name)  # newer than the sources

    def keep(self, out: Path, precision: str) -> None:
        self.built.setdefault(precision, out)


@pytest.fixture(scope="module")
def daqp_objects(tmp_path_factory: pytest.TempPathFactory) -> _DaqpObjects:
    return _DaqpObjects(tmp_path_factory.mktemp("daqp"))


class Exported:
    """An export's shared library through ctypes (``make shared``)."""

    def __init__(self, out: Path, prefix: str, precision: str, daqp: _DaqpObjects) -> None:
        daqp.seed(out, precision)
        run = subprocess.run(["make", "-s", "-C", str(out), "shared"], capture_output=True,
                             text=True, timeout=600, check=False)
        assert run.returncode == 0, run.stderr
        daqp.keep(out, precision)
        self.real = ctypes.c_double if precision == "double" else ctypes.c_float
        self.result = _result_type(self.real)()
        self.lib = ctypes.CDLL(str(out / "build" / f"lib{prefix}controller.so"))
        self.prefix = prefix
        self.function("workspace_size").restype = ctypes.c_size_t
        self.workspace = ctypes.create_string_buffer(self.function("workspace_size")())

    def function(self, name: str):  # type: ignore[no-untyped-def]
        return getattr(self.lib, f"{self.prefix}controller_{name}")

    def vector(self, values) -> ctypes.Array:  # type: ignore[no-untyped-def,type-arg]
        return (self.real * len(values))(*[float(v) for v in values])

    def init(self) -> int:
        return int(self.function("init")(self.workspace))

    def reset(self, e0) -> int:  # type: ignore[no-untyped-def]
        return int(self.function("reset")(self.workspace, self.vector(e0), None, 0))

    def step(self, e) -> int:  # type: ignore[no-untyped-def]
        return int(self.function("step")(self.workspace, self.vector(e),
                                         ctypes.byref(self.result)))


def _follow(exported: Exported, controller, plant, e0, steps: int) -> tuple[float, int]:  # type: ignore[no-untyped-def]
    """Step the export and ``controller`` side by side on ``plant`` (driven by the
    controller's commands): the worst command difference and the steps whose status,
    source, recovery or saturation differ."""
    assert exported.init() == 0
    e = plant.reset(e0)
    controller.reset(e)
    assert exported.reset(e) == 0
    worst, differ = 0.0, 0
    for k in range(steps):
        expected = controller.step(e)
        assert exported.step(e) == 0
        got = exported.result
        worst = max(worst, float(np.max(np.abs(np.array(got.outputs[:2])
                                               - expected.wheel_speeds))))
        differ += (got.status, got.source, bool(got.recovered), bool(got.saturated)) != (
            int(expected.status), int(expected.source), bool(expected.recovered),
            bool(expected.saturated))
        e = plant.step(k, expected.wheel_speeds)
    return worst, differ


def _run_controller(scenario, monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    """robust LMPC exactly as ``rlmpc run`` builds it: run_experiment's own
    ``_controllers``, with only robust LMPC built (the others are not needed here)."""
    real = experiment.build_controller

    def only_robust(name, *args, **kwargs):  # type: ignore[no-untyped-def]
        return real(name, *args, **kwargs) if name == "robust_lmpc" else None

    with monkeypatch.context() as patch:
        patch.setattr(experiment, "build_controller", only_robust)
        controllers, _, _ = experiment._controllers(build.problem(scenario),
                                                    build.experiment_config(scenario))
    return controllers["robust_lmpc"]


def _equal_specs(left, right, path: str = "spec") -> None:  # type: ignore[no-untyped-def]
    assert type(left) is type(right) or (np.isscalar(left) and np.isscalar(right)), path
    if isinstance(left, dict):
        assert left.keys() == right.keys(), path
        for key in left:
            _equal_specs(left[key], right[key], f"{path}.{key}")
    elif isinstance(left, np.ndarray):
        np.testing.assert_array_equal(left, right, err_msg=path)
    else:
        assert left == right, path


@needs_cc
@pytest.mark.parametrize("path", SCENARIOS, ids=[p.name for p in SCENARIOS])
def test_the_export_of_each_example_is_the_controller_rlmpc_run_builds(
        tmp_path, path, monkeypatch, daqp_objects) -> None:  # type: ignore[no-untyped-def]
    scenario = load_scenario(path)
    if scenario.estimate_slip:  # re-designs itself while it runs: refused in one line
        with pytest.raises(ParameterError, match="estimate_slip"):
            scenario_controller(scenario)
        return
    exported = scenario_controller(scenario)
    run = _run_controller(scenario, monkeypatch)
    mine, theirs = (controller_spec(c, GUARD_TOLERANCE) for c in (exported, run))
    _equal_specs(mine, theirs)  # every constant: the same controller
    planner = mine["planner"]["qp"]
    if scenario.tube_model == "nonlinear":  # the certified tube: no relaxed QP, its rows
        assert mine["planner"]["relaxed"] is None
        if planner.get("source") is not None:
            assert planner["source"]["first_rows"] > 0
    out = tmp_path / "c"
    options = {"test_steps": 5, "on_warning": lambda _: None,
               "e0": np.array(scenario.initial_error)}
    try:
        export_controller(exported, out, **options)
    except ParameterError as refusal:  # the certified eight in double: 9,600 samples
        assert "--max-flash" in str(refusal) and not out.exists()
        export_controller(exported, out, max_flash=16_000_000, **options)
    model = run.problem.model
    steps = min(30, mine["windows"]) if mine["time_varying"] else 30
    plant = NonlinearPlant(model, np.tile(model.robot.nominal_slip, (steps, 1)))
    worst, differ = _follow(Exported(out, "rlmpc_", "double", daqp_objects), run, plant,
                            np.array(scenario.initial_error), steps)
    assert worst <= BOUND and differ == 0, (worst, differ)


def test_the_cli_exports_the_certified_circle_with_its_rows(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from rlmpc.cli import main

    out = tmp_path / "circle"
    assert main(["export", str(EXAMPLES / "certified_nonlinear.toml"), "--out", str(out)]) == 0
    source = (out / "src" / "rlmpc_controller.c").read_text()
    assert ".rows = 149" in source and "planner_relaxed" not in source
    assert ".gauge_count = 5995" in source


@needs_cc
def test_a_float_export_flags_no_saturation_the_python_step_does_not(tmp_path, daqp_objects) -> None:  # type: ignore[no-untyped-def]
    """3,000 steps on the slipping robot, a slip patch every 300 steps: the guard moves float
    commands by rounding only, which must not count as saturation (with the guard's double
    tolerance, 1e-9 rad/s, 50 of these steps were flagged, every one an optimal plan)."""
    controller = RobustLMPC(PAPER, native=False)
    out = tmp_path / "float"
    summary = export_controller(controller, out, precision="float", test_steps=5)
    assert summary["guard_tolerance"] == pytest.approx(10 * 1e-5 * (1 + 40.0))
    steps = 3000
    slips = np.full((steps, 2), 0.15)
    for start in range(100, steps, 300):
        slips[start:start + 15] = 0.5
    plant = NonlinearPlant(PAPER.model, slips)
    exported = Exported(out, "rlmpc_", "float", daqp_objects)
    assert exported.init() == 0
    e = plant.reset(E0)
    controller.reset(e)
    assert exported.reset(e) == 0
    spurious = 0
    for k in range(steps):
        expected = controller.step(e)
        assert exported.step(e) == 0
        spurious += bool(exported.result.saturated) and not expected.saturated
        e = plant.step(k, expected.wheel_speeds)
    assert spurious == 0, f"{spurious} of {steps} steps flagged saturated in float only"


@needs_cc
def test_a_workspace_never_initialised_is_not_ready_on_every_call(tmp_path, daqp_objects) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "lib"
    export_controller(LMPC(PAPER, native=False), out, test_steps=5)
    exported = Exported(out, "rlmpc_", "double", daqp_objects)  # zero-filled, no init
    for _ in range(2):
        assert exported.step(E0) == -4
        assert exported.reset(E0) == -4
        assert exported.step(E0) == -4
    assert exported.init() == 0 and exported.reset(E0) == 0 and exported.step(E0) == 0
    header = (out / "include" / "rlmpc_controller.h").read_text()
    assert "R(theta) (q_r - q)" in header and "robot's frame" in header
    assert "reference's frame" not in header
    assert "do not copy it" in header and "must not be\n   copied" in (
        out / "include" / "rlmpc.h").read_text()


def _readme_commands(out: Path) -> list[str]:
    text = (out / "README.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, re.DOTALL)
    return [line for block in blocks for line in block.splitlines() if line.strip()]


@needs_cc
@pytest.mark.parametrize("prefix", ["rlmpc_", "test_"])
def test_every_readme_command_runs_as_written(tmp_path, prefix) -> None:  # type: ignore[no-untyped-def]
    """``test_`` once made the CMake library target the test program's name."""
    out = tmp_path / "export"
    export_controller(RobustLMPC(PAPER, native=False), out, precision="float", prefix=prefix,
                      test_steps=40)
    commands = _readme_commands(out)
    assert any(c == "make check" for c in commands) and any("arm-none-eabi" in c
                                                            for c in commands)
    skipped = []
    for command in commands:
        tool = command.split()[0] if "arm-none-eabi-gcc" not in command else "arm-none-eabi-gcc"
        if tool.startswith("./"):
            tool = "cmake" if "cmake" in command else tool
        if tool in ("cmake", "arm-none-eabi-gcc") and shutil.which(tool) is None:
            skipped.append(f"{command!r} (no {tool})")
            continue
        done = subprocess.run(command, shell=True, cwd=out, capture_output=True, text=True,
                              timeout=600, check=False)
        assert done.returncode == 0, (command, done.stdout[-2000:], done.stderr[-2000:])
    # make shared built its own position-independent objects, not make check's
    dry = subprocess.run(["make", "-n", "-B", "-C", str(out), "shared"], capture_output=True,
                         text=True, check=True).stdout
    compiles = [line for line in dry.splitlines() if " -c " in line]
    assert compiles and all("-fPIC" in line and "build/pic/" in line for line in compiles)
    assert (out / "build" / f"lib{prefix}controller.so").is_file()
    if shutil.which("arm-none-eabi-readelf"):
        objects = sorted((out / "build" / "cortex-m4").glob("core_*.o"))
        header = subprocess.run(["arm-none-eabi-readelf", "-h", str(objects[0])],
                                capture_output=True, text=True, check=True).stdout
        assert re.search(r"Machine:\s+ARM", header)
    if skipped:
        pytest.skip(f"ran the other README commands; not run: {', '.join(skipped)}")


def test_the_c_steps_limits_are_the_checked_ones() -> None:
    header = (Path(codegen.__file__).parent.parent / "_native" / "controller"
              / "rlmpc.h").read_text()
    size = re.search(r"#define RLMPC_MAX_SIZE (\d+)", header)
    outputs = re.search(r"#define RLMPC_MAX_OUTPUTS (\d+)", header)
    assert size and int(size.group(1)) == limits.EXPORT_MAX_VARIABLES
    assert outputs and int(outputs.group(1)) == limits.EXPORT_MAX_OUTPUTS


def test_more_decision_variables_than_the_c_step_holds_are_refused_before_writing(tmp_path) -> None:  # type: ignore[no-untyped-def]
    controller = LMPC(PAPER, LaguerreBasis(0.6, [33, 32], 40), native=False)
    with pytest.raises(ParameterError, match=r"65 decision variables.*at most 64"):
        export_controller(controller, tmp_path / "x")
    assert list(tmp_path.iterdir()) == []


@needs_cc
@pytest.mark.parametrize(("pole", "orders", "horizon"), [
    (0.999999, 2, 15), (0.6, 32, 64), (0.9, 4, 30), (0.6, 8, 20), (0.3, 32, 64), (0.999, 2, 15),
    (0.6, 2, 15), (0.2, 10, 20), (0.4, 6, 15), (0.8, 3, 20), (0.7, 4, 25)])
def test_the_c_step_equals_the_python_step_wherever_the_export_accepts(
        tmp_path, pole, orders, horizon, daqp_objects) -> None:  # type: ignore[no-untyped-def]
    """Near-singular poles and 64 variables: refused by the conditioning bound, or equal."""
    basis = LaguerreBasis(pole, [orders, orders], horizon)
    controller = RobustLMPC(PAPER, basis, native=False)
    condition = checks.condition_number(controller.design)
    out = tmp_path / "c"
    if condition > limits.MAX_EXPORT_CONDITION:
        with pytest.raises(ParameterError, match="condition number"):
            export_controller(controller, out)
        assert not out.exists()
        return
    export_controller(controller, out, test_steps=5, on_warning=lambda _: None)
    slips = np.full((120, 2), 0.15)
    slips[30:45] = 0.5  # off the model: the tube is left, fallbacks and re-anchoring
    worst, differ = _follow(Exported(out, "rlmpc_", "double", daqp_objects),
                            RobustLMPC(PAPER, basis, native=False),
                            NonlinearPlant(PAPER.model, slips), E0, 120)
    assert worst <= BOUND and differ == 0, (worst, differ)


def test_a_reference_past_the_flash_budget_is_refused_before_it_is_designed(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from rlmpc.cli import main

    scenario = tmp_path / "laps.toml"
    scenario.write_text('[reference]\nkind = "figure_eight"\nlaps = 500\n')
    started = time.monotonic()
    assert main(["export", str(scenario), "--out", str(tmp_path / "x")]) == 2
    assert time.monotonic() - started < 60
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--max-flash" in lines[0] and "samples" in lines[0], lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["laps.toml"]
    # a budget below a small design's estimate is refused too, with the estimate
    with pytest.raises(ParameterError, match=r"about .* of flash .* more than --max-flash 1,000"):
        export_controller(LMPC(PAPER, native=False), tmp_path / "y", max_flash=1000)
    assert not (tmp_path / "y").exists()


def test_large_constant_tables_are_reported_with_their_size(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from rlmpc.cli import main

    # 30 laps: 9,000 samples of the reference, 32 bytes each, past LARGE_EXPORT_BYTES
    scenario = tmp_path / "laps.toml"
    scenario.write_text('[reference]\nkind = "figure_eight"\nlaps = 30\n')
    assert main(["export", str(scenario), "--out", str(tmp_path / "eight")]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines()
              if line.startswith("rlmpc: warning:")]
    assert len(warned) == 1 and re.search(r"\d+ kB of flash", warned[0]), warned


@pytest.mark.parametrize("prefix", ["BOT_", "Bot_", "_x", "9lives", "a" * 32, "a-b"])
def test_prefixes_that_could_clash_are_refused(tmp_path, prefix) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ParameterError, match="lower-case C identifier"):
        export_controller(LMPC(PAPER, native=False), tmp_path / "x", prefix=prefix)
    assert list(tmp_path.iterdir()) == []


def test_long_out_names_fit_and_too_long_ones_are_refused_in_one_line(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from rlmpc.cli import main

    longest = os.pathconf(tmp_path, "PC_NAME_MAX")
    fits = tmp_path / ("n" * longest)
    export_controller(LMPC(PAPER, native=False), fits, test_steps=5)
    assert (fits / "Makefile").is_file()
    too_long = tmp_path / ("n" * (longest + 1))
    assert main(["export", "--out", str(too_long), "--controller", "lmpc"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"more than the {longest}" in lines[0], lines
    assert sorted(p.name for p in tmp_path.iterdir()) == [fits.name]


def test_the_result_has_ordinary_modes(tmp_path) -> None:  # type: ignore[no-untyped-def]
    previous = os.umask(0o022)
    try:
        out = tmp_path / "modes"
        export_controller(LMPC(PAPER, native=False), out, test_steps=5)
    finally:
        os.umask(previous)
    assert out.stat().st_mode & 0o777 == 0o755
    assert (out / "include").stat().st_mode & 0o777 == 0o755
    assert (out / "README.md").stat().st_mode & 0o777 == 0o644


def test_sigterm_while_writing_removes_the_staging_folder(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    if sys.platform == "win32":
        pytest.skip("POSIX signals")
    real = codegen._write_folder

    def terminated(staging: Path, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        real(staging, *args, **kwargs)
        assert any(staging.iterdir())  # half the work is on disk when the signal comes
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler interrupts this

    monkeypatch.setattr(codegen, "_write_folder", terminated)
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(SystemExit) as stopped:
        export_controller(LMPC(PAPER, native=False), tmp_path / "x", test_steps=5)
    assert stopped.value.code == 128 + signal.SIGTERM
    assert list(tmp_path.iterdir()) == []  # neither --out nor a staging folder
    assert signal.getsignal(signal.SIGTERM) == before
