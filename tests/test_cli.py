"""The ``rlmpc`` command line: in process through ``rlmpc.cli.main`` and as ``python -m rlmpc``.

Runs are kept short (30 steps or fewer) so the whole file takes a few seconds.
"""

from __future__ import annotations

import csv
import json
import math
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path
from typing import Any

import pytest

import rlmpc
from rlmpc.cli import main

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TEXT_FILES = ("table1.md", "table1.csv", "summary.json")
FIGURES = ("fig2_trajectory.png", "fig3_wheel_speeds.png", "fig4_error_x_theta.png",
           "fig5_error_x_y.png")
ALL_FILES = (*TEXT_FILES, *FIGURES)
CONTROLLERS = {"lmpc": 4, "robust_lmpc": 4, "mpc": 30, "tube_mpc": 30}
STEPS = 30


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _run_subprocess(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rlmpc", *args], check=False,
                          capture_output=True,
                          text=True, timeout=120, cwd=cwd)


def _files_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*")) if folder.exists() else []


def _assert_one_error_line(err: str) -> None:
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("rlmpc: error:"), err
    assert "Traceback" not in err


def _check_outputs(out: Path, steps: int) -> dict[str, Any]:
    """Check every result file in ``out``; return summary.json."""
    assert sorted(p.name for p in out.iterdir()) == sorted(ALL_FILES)
    for name in TEXT_FILES:
        assert (out / name).stat().st_size > 100, name
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(PNG_SIGNATURE), name
        assert len(data) > 10_000, (name, len(data))
    # No staging folder is left next to the output folder.
    assert [p.name for p in out.parent.iterdir()] == [out.name]

    content = json.loads((out / "summary.json").read_text())
    assert content["config"]["steps"] == steps

    tube = content["tube"]
    assert isinstance(tube["s"], int) and tube["s"] >= 1
    assert 0.0 < tube["alpha"] < 1.0
    assert tube["epsilon"] == pytest.approx(1e-5)
    assert tube["epsilon_bound"] <= tube["epsilon"]
    halfwidths = tube["halfwidths"]
    assert len(halfwidths) == 3
    assert all(isinstance(h, float) and math.isfinite(h) and h > 0.0 for h in halfwidths)
    assert tube["invariant"] is True

    controllers = content["controllers"]
    assert set(controllers) == set(CONTROLLERS)
    for name, variables in CONTROLLERS.items():
        c = controllers[name]
        assert c["decision_variables"] == variables, name
        times = c["step_time_s"]
        assert set(times) == {"mean", "median", "p99", "max", "min"}
        assert 0.0 < times["min"] <= times["median"] <= times["max"], (name, times)
        assert times["min"] <= times["mean"] <= times["max"], (name, times)
        assert times["p99"] <= times["max"], (name, times)
        final = c["final_error"]
        assert len(final) == 3 and all(isinstance(v, (int, float)) and math.isfinite(v)
                                       for v in final), (name, final)
        for key in ("violations", "tube_exits", "qp_failures", "fallbacks"):
            assert isinstance(c[key], int) and 0 <= c[key] <= steps + 1, (name, key, c[key])
    return content


def _check_table(out: Path, content: dict[str, Any]) -> None:
    with (out / "table1.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6
    ours = [r for r in rows if not r["source"].startswith("paper")]
    paper = [r for r in rows if r["source"].startswith("paper")]
    assert len(ours) == 4 and len(paper) == 2
    assert [r["controller"] for r in ours] == ["LMPC", "Robust LMPC", "MPC", "Tube MPC"]
    assert [int(r["decision_variables"]) for r in ours] == [4, 4, 30, 30]
    for row, name in zip(ours, CONTROLLERS):
        assert float(row["mean_s"]) == pytest.approx(
            content["controllers"][name]["step_time_s"]["mean"])
    robust_paper = [r for r in paper if r["controller"] == "Robust LMPC"]
    assert len(robust_paper) == 1
    assert float(robust_paper[0]["mean_s"]) == 0.052
    assert [r["controller"] for r in paper] == ["LMPC", "Robust LMPC"]
    markdown = (out / "table1.md").read_text()
    assert markdown.count("| Robust LMPC |") == 2
    assert "0.052" in markdown


# --------------------------------------------------------------------------- successful runs


@pytest.fixture(scope="module")
def linear_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Path]:
    out = tmp_path_factory.mktemp("linear") / "res"
    return main(["paper", "--out", str(out), "--steps", str(STEPS)]), out


def test_paper_linear_returns_zero(linear_run: tuple[int, Path]) -> None:
    code, _ = linear_run
    assert code == 0


def test_paper_linear_writes_every_file(linear_run: tuple[int, Path]) -> None:
    _, out = linear_run
    content = _check_outputs(out, STEPS)
    assert content["config"]["plant"] == "linear"
    # On the linear plant the tube guarantee holds exactly: no robust controller leaves Z.
    assert content["controllers"]["robust_lmpc"]["tube_exits"] == 0
    assert content["controllers"]["tube_mpc"]["tube_exits"] == 0
    _check_table(out, content)


def test_paper_prints_table_and_written_paths(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res"
    code, stdout, err = _run(["paper", "--out", str(out), "--steps", "5", "--seed", "3"], capsys)
    assert code == 0
    assert "Traceback" not in err
    assert re.search(r"^Robust LMPC +4 ", stdout, re.MULTILINE)
    assert "invariant = True" in stdout
    for name in ALL_FILES:
        assert str(out / name) in stdout
    assert json.loads((out / "summary.json").read_text())["config"]["seed"] == 3


def test_paper_nonlinear(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res"
    code, _, err = _run(["paper", "--out", str(out), "--plant", "nonlinear",
                         "--steps", str(STEPS)], capsys)
    assert code == 0, err
    content = _check_outputs(out, STEPS)
    assert content["config"]["plant"] == "nonlinear"
    _check_table(out, content)


def test_paper_overwrites_previous_results(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res"
    assert _run(["paper", "--out", str(out), "--steps", "3"], capsys)[0] == 0
    assert _run(["paper", "--out", str(out), "--steps", "4"], capsys)[0] == 0
    assert json.loads((out / "summary.json").read_text())["config"]["steps"] == 4
    assert sorted(p.name for p in out.iterdir()) == sorted(ALL_FILES)


def test_subprocess_entry_point(tmp_path: Path) -> None:
    out = tmp_path / "res"
    done = _run_subprocess("paper", "--out", str(out), "--steps", "10", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    assert re.search(r"^Robust LMPC +4 ", done.stdout, re.MULTILINE)
    assert sorted(p.name for p in out.iterdir()) == sorted(ALL_FILES)
    assert json.loads((out / "summary.json").read_text())["config"]["steps"] == 10


# --------------------------------------------------------------------------- bad input


BAD_INPUT = [
    pytest.param(["--steps", "0"], r"steps .*got 0\b", id="steps-0"),
    pytest.param(["--steps", "-4"], r"steps .*got -4\b", id="steps-negative"),
    pytest.param(["--epsilon", "-1"], r"epsilon .*got -1\.0\b", id="epsilon-negative"),
    pytest.param(["--epsilon", "0"], r"epsilon .*got 0\.0\b", id="epsilon-0"),
    pytest.param(["--seed", "-1"], r"seed .*got -1\b", id="seed-negative"),
    pytest.param(["--slip-spread", "1.5", "--plant", "nonlinear"], r"slip_spread .*1\.5",
                 id="slip-spread-1.5"),
    # In [0, 1), so the configuration accepts it, but 0.15 - 0.5 < 0: refused at run time,
    # before anything is written.
    pytest.param(["--slip-spread", "0.5", "--plant", "nonlinear"], r"0\.5", id="slip-spread-0.5"),
]


@pytest.mark.parametrize(("args", "message"), BAD_INPUT)
def test_bad_input_in_process(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                              args: list[str], message: str) -> None:
    out = tmp_path / "res"
    # A later --steps overrides the default 5 (argparse keeps the last value).
    code, stdout, err = _run(["paper", "--out", str(out), "--steps", "5", *args], capsys)
    assert code == 2
    _assert_one_error_line(err)
    assert re.search(message, err), err
    assert stdout == ""
    assert _files_in(out) == []
    assert _files_in(tmp_path) in ([], [out])  # no staging folder either


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--steps", "0"], "got 0"),
        (["--epsilon", "-1"], "got -1.0"),
        (["--slip-spread", "1.5", "--plant", "nonlinear", "--steps", "5"], "got 1.5"),
    ],
    ids=["steps-0", "epsilon-negative", "slip-spread-1.5"],
)
def test_bad_input_subprocess(tmp_path: Path, args: list[str], message: str) -> None:
    out = tmp_path / "res"
    done = _run_subprocess("paper", "--out", str(out), *args, cwd=tmp_path)
    assert done.returncode == 2
    _assert_one_error_line(done.stderr)
    assert message in done.stderr
    assert done.stdout == ""
    assert _files_in(out) == []


def test_output_path_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "res"
    blocker.write_text("not a folder")
    code, _, err = _run(["paper", "--out", str(blocker), "--steps", "3"], capsys)
    assert code == 2
    _assert_one_error_line(err)
    assert "cannot write results" in err
    assert blocker.read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


# --------------------------------------------------------------------------- argparse


@pytest.mark.parametrize(
    "argv",
    [
        ["paper", "--out", "x", "--plant", "foo"],
        ["paper", "--out", "x", "--disturbance", "gaussian"],
        ["paper", "--out", "x", "--discretisation", "rk4"],
        ["paper", "--out", "x", "--steps", "ten"],
        ["paper"],  # --out is required
        [],  # a command is required
        ["lap"],
    ],
    ids=["plant", "disturbance", "discretisation", "steps-not-int", "no-out", "no-command",
         "unknown-command"],
)
def test_argparse_errors_exit_nonzero(argv: list[str], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str],
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    _assert_one_error_line(err)  # one line, no usage block
    assert "--help" in err
    assert list(tmp_path.iterdir()) == []


def test_unknown_plant_subprocess(tmp_path: Path) -> None:
    done = _run_subprocess("paper", "--out", str(tmp_path / "res"), "--plant", "foo",
                           cwd=tmp_path)
    assert done.returncode != 0
    assert "invalid choice: 'foo'" in done.stderr
    assert "Traceback" not in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_version_subprocess(tmp_path: Path) -> None:
    done = _run_subprocess("--version", cwd=tmp_path)
    assert done.returncode == 0
    assert done.stdout.strip() == f"rlmpc {rlmpc.__version__}"
    assert rlmpc.__version__ == version("rlmpc")


def test_version_in_process(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"rlmpc {rlmpc.__version__}"


def test_paper_with_slip_derived_disturbance_set(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res"
    code, _, err = _run(["paper", "--out", str(out), "--plant", "nonlinear", "--steps", "10",
                         "--disturbance-set", "slip", "--slip-spread", "0.02"], capsys)
    assert code == 0, err
    content = json.loads((out / "summary.json").read_text())
    assert content["config"]["disturbance_set"] == "slip"
    halfwidths = content["config"]["disturbance_halfwidths"]
    # D from slip: d_2 = 0, and |d_1| = Ts r (|di| w_max)/2 per wheel, summed over both wheels
    assert halfwidths[1] == 0.0
    assert halfwidths[0] == pytest.approx(0.2 * 0.05 * 0.02 * 20.0, rel=1e-12)
    assert content["tube"]["invariant"] is True
