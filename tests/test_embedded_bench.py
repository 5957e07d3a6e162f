"""``rlmpc bench --embedded`` without its peers: each missing peer is an entry with the
reason, never dropped, and our own entries are measured and agree with the Python step.

The peers themselves (TinyMPC and CVXPYgen, each in its own virtual environment) are not
installed in CI; their agreement with ours is checked inside the benchmark run and recorded
in bench.json (README, "Embedded"). Nothing here checks a time.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
from pathlib import Path

import pytest

from rlmpc.bench.embedded.benchmark import (
    EMBEDDED_DESCRIPTIONS,
    EmbeddedConfig,
    embedded_markdown,
    run_embedded_benchmark,
)
from rlmpc.bench.embedded.environments import find_peer
from rlmpc.bench.embedded.programs import parse_report
from rlmpc.cli import main
from rlmpc.errors import ParameterError
from rlmpc.export.board import double_to_hex

PEER_ENTRIES = ("tinympc_python", "tinympc_c", "cvxpygen_c")
HAS_MAKE = shutil.which("cc") is not None and shutil.which("make") is not None


@pytest.fixture(scope="module")
def without_peers(tmp_path_factory):  # type: ignore[no-untyped-def]
    nowhere = tmp_path_factory.mktemp("nowhere")
    config = EmbeddedConfig(c_repeats=1, python_repeats=1, board=False,
                            tinympc_venv=nowhere / "tinympc", cvxpygen_venv=nowhere / "cvxpygen")
    return run_embedded_benchmark(config)


def test_a_missing_peer_is_reported_with_the_reason_and_how_to_install_it(without_peers
                                                                          ) -> None:  # type: ignore[no-untyped-def]
    host = without_peers["host"]
    assert set(host) == set(EMBEDDED_DESCRIPTIONS)
    for name in PEER_ENTRIES:
        reason = host[name]["missing"]
        assert "no virtual environment at" in reason and "pip install" in reason
        assert "median_step_s" not in host[name]
    assert "tinympc==0.0.8" in host["tinympc_c"]["missing"]
    assert "cvxpygen==" in host["cvxpygen_c"]["missing"]
    assert "missing" in without_peers["tracking"]["tinympc"]
    for target in without_peers["targets"]:  # a ratio with a missing peer is not a verdict
        if "TinyMPC" in target["target"] or "CVXPYgen" in target["target"]:
            assert target["measured"] is None and target["met"] is None
    text = embedded_markdown(without_peers)
    assert text.count("no virtual environment at") >= len(PEER_ENTRIES)


def test_our_entries_are_measured_and_agree_with_the_python_step(without_peers) -> None:  # type: ignore[no-untyped-def]
    host = without_peers["host"]
    native = host["rlmpc_python"]
    if "missing" not in native:
        assert native["median_step_s"] > 0
        # the native step is the Python step evaluated in C, in the same order
        assert native["max_abs_difference_from_python_step"] <= 1e-12
    exported = host["rlmpc_c"]
    if HAS_MAKE:
        assert exported["median_step_s"] > 0
        assert exported["worst_difference"] <= 1e-9 and exported["failures"] == 0
    else:
        assert "cc" in exported["missing"]
    assert host["daqp_inside"]["failures"] == 0
    # on the linear model robust LMPC keeps e in E and u in U (tightened constraints hold)
    ours = without_peers["tracking"]["robust_lmpc"]
    assert ours["error_violations"] == 0 and ours["input_violations"] == 0
    assert all(math.isfinite(v) for v in ours["rms_error_cm_cm_deg"])
    assert without_peers["board"]["programs"] == {}
    json.dumps(without_peers)  # bench.json can hold it


def test_an_environment_without_the_peer_is_missing_with_the_import_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    folder = tmp_path / "venv"
    (folder / "bin").mkdir(parents=True)
    os.symlink(sys.executable, folder / "bin" / "python")  # a Python without tinympc
    python, reason = find_peer("tinympc", folder)
    if python is not None:
        pytest.skip("this Python has tinympc installed")
    assert reason is not None and "cannot import tinympc" in reason and str(folder) in reason


@pytest.mark.parametrize("worst", [0.0, 5.95e-6, 1.0 / 3.0])
def test_a_program_report_reads_back_exactly_in_decimal_and_in_hex(worst: float) -> None:
    line = "worst {} failures 2 iterations 1043 ticks 123456789012 median_ticks 9354\n"
    for text, hexadecimal in ((repr(worst), False), (double_to_hex(worst), True)):
        report = parse_report(line.format(text), hexadecimal)
        assert report is not None and report.worst == worst
        assert (report.failures, report.iterations, report.ticks, report.median_ticks) == (
            2, 1043, 123456789012, 9354)
    assert parse_report("init failed\n", False) is None


def test_the_embedded_bench_refuses_arguments_that_do_not_apply(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="c_repeats"):
        EmbeddedConfig(c_repeats=0)
    assert main(["bench", "--embedded", "--steps", "5", "--out", str(tmp_path / "x")]) != 0
    assert not (tmp_path / "x").exists()
