"""``rlmpc export --controller mpc``: standard MPC (the pulse basis, 2 Np = 30 decision
variables on the paper's horizon), exported as ``rlmpc run`` builds it, replays the Python
controller's closed loop in C to 1e-12 rad/s on the host and to 1e-9 on the emulated
Cortex-M4F, fallbacks included (the test vectors' loop leaves the model for five steps)."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from rlmpc.export import board
from rlmpc.export.codegen import CONTROLLER_SOURCES, export_controller
from rlmpc.export.design import scenario_controller
from rlmpc.studies.scenario import paper_scenario

DOUBLE_BOUND = 1e-12  # rad/s, as for the Laguerre controllers' exports
BOARD_DOUBLE_BOUND = 1e-9  # rad/s: the board's double arithmetic and libm against the host's


def test_the_exported_controller_is_the_runs_standard_mpc() -> None:
    """The exported constants are those of ``build_controller("mpc", ...)``: one free input
    value per horizon step (pole 0, N = Np for each wheel)."""
    controller = scenario_controller(paper_scenario(), "mpc")
    basis = controller.basis
    assert basis.pole == 0.0 and basis.orders == (basis.horizon, basis.horizon)
    assert controller.design.planner.qp.size == 2 * basis.horizon == 30
    assert not controller.robust


@pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                    reason="the host test of the export needs cc and make")
def test_the_exported_standard_mpc_replays_its_vectors(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from rlmpc.cli import main

    out = tmp_path / "mpc"
    assert main(["export", "--out", str(out), "--controller", "mpc"]) == 0
    assert "standard MPC (pulse basis), 30 decision variables" in capsys.readouterr().out
    run = subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True,
                         text=True, timeout=300, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    found = re.search(r"worst (\S+) status_differs (\d+) source_differs (\d+)", run.stdout)
    assert found, run.stdout
    assert float(found.group(1)) <= DOUBLE_BOUND
    assert found.group(2) == "0" and found.group(3) == "0"


def test_the_exported_standard_mpc_runs_on_an_emulated_cortex_m4f(tmp_path) -> None:  # type: ignore[no-untyped-def]
    missing = board.missing_tools()
    if missing:
        pytest.skip(f"the Cortex-M4F test needs {', '.join(missing)} (apt-get install "
                    "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    scenario = paper_scenario()
    out = tmp_path / "mpc"
    export_controller(scenario_controller(scenario, "mpc"), out,
                      e0=np.array(scenario.initial_error))
    defines = {"RLMPC_BOARD": None, "RLMPC_PREFIX": "rlmpc_core_",
               "TEST_TOLERANCE": BOARD_DOUBLE_BOUND}
    sources = [*(out / "src" / name for name in CONTROLLER_SOURCES),
               out / "src" / "rlmpc_controller.c", out / "test" / "test_controller.c",
               *sorted((out / "daqp" / "src").glob("*.c"))]
    elf = board.build_for_board(sources, [out / "include", out / "daqp" / "include",
                                          out / "test"], tmp_path / "board", defines,
                                name="controller")
    run = board.run_on_board(elf, timeout=120.0)
    assert run.ok, run.stdout + run.emulator_output
    found = re.search(r"worst (\S+) status_differs (\d+) source_differs (\d+)", run.stdout)
    assert found, run.stdout
    assert board.hex_to_double(found.group(1)) <= BOARD_DOUBLE_BOUND
    assert found.group(2) == "0" and found.group(3) == "0"
