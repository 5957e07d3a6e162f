"""Hostile path files and campaign sizing: every case is one typed error naming the file (and
the row), refused before anything is parsed or built, with nothing left behind."""

from __future__ import annotations

import csv
import math
import os
import signal
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import rlmpc
from rlmpc import limits
from rlmpc.cli import main
from rlmpc.errors import ParameterError, PathError, ScenarioError
from rlmpc.model import path_files as trajectory_module
from rlmpc.model.path_files import trajectory_from_csv
from rlmpc.model.trajectory import Trajectory
from rlmpc.studies import build
from rlmpc.studies.campaign_spec import CampaignSpec
from rlmpc.studies.scenario import Scenario, load_scenario

LIMITS = build.speed_limits(Scenario())
TS = 0.2
POSIX = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="FIFOs and symlinks need POSIX")


@pytest.fixture
def never_blocks() -> Iterator[None]:
    """A test that would block (a FIFO opened for reading) fails instead of hanging."""
    if not hasattr(signal, "SIGALRM"):
        yield
        return

    def hung(*_: Any) -> None:
        raise AssertionError("blocked: the path file was opened as if it were a regular file")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(60)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture
def nothing_is_parsed(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The lines the CSV reader is given: each one within the line limit (else the test fails)."""
    seen: list[str] = []
    reader = csv.reader

    def bounded(lines: Any, *args: Any, **kwargs: Any) -> Any:
        lines = list(lines)
        for line in lines:
            assert len(line) <= limits.MAX_PATH_LINE_CHARACTERS, "parsed a line past the limit"
        seen.extend(lines)
        return reader(lines, *args, **kwargs)

    monkeypatch.setattr(trajectory_module.csv, "reader", bounded)
    return seen


def _one_line(message: str) -> str:
    assert "\n" not in message and "\r" not in message, message[:300]
    assert len(message) <= 600, len(message)
    return message


def _path_error(path: Path | str, *parts: str) -> str:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(PathError) as caught:
            trajectory_from_csv(path, TS, LIMITS, closed=True)
    message = _one_line(str(caught.value))
    assert message.startswith(f"{path}: "), message
    for part in parts:
        assert part in message, (part, message)
    return message


def _circle_rows(count: int) -> str:
    return "".join(f"{2 * math.cos(2 * math.pi * k / count):.9f},"
                   f"{2 * math.sin(2 * math.pi * k / count):.9f}\n" for k in range(count))


# ------------------------------------------------------------------------ the hostile files


def test_a_field_past_csvs_limit_is_refused_naming_the_row(tmp_path: Path,
                                                           nothing_is_parsed: list[str]) -> None:
    path = tmp_path / "field.csv"
    path.write_text("x,y\n0," + "1" * 131_073 + "\n1,1\n")
    _path_error(path, "row 2", "131,075 characters", "MAX_PATH_LINE_CHARACTERS")
    assert nothing_is_parsed == ["x,y"]  # row 2 was refused before the CSV reader saw it


def test_a_quote_cannot_join_lines_into_one_field(tmp_path: Path,
                                                  nothing_is_parsed: list[str]) -> None:
    path = tmp_path / "quote.csv"
    path.write_text("x,y\n\"0" + ",1\n" * 50_000 + "\"\n")
    _path_error(path, "MAX_PATH_FILE_ROWS")
    path.write_text("x,y\n\"0" + ",1\n" * 100 + "\"\n")
    _path_error(path, "row 2", "non-numeric cell")


def test_nul_bytes_are_refused_before_parsing(tmp_path: Path,
                                              nothing_is_parsed: list[str]) -> None:
    path = tmp_path / "nul.csv"
    path.write_bytes(b"\0" * 300_000)
    _path_error(path, "row 1", "NUL byte")
    path.write_bytes(b"x,y\n0,0\n1,\0\n")
    _path_error(path, "row 3", "NUL byte")
    assert nothing_is_parsed == []


def test_bad_utf8_names_the_row(tmp_path: Path) -> None:
    path = tmp_path / "latin.csv"
    path.write_bytes(b"x,y\n0,0\n1,1\n\xe9,2\n")
    _path_error(path, "row 4", "not UTF-8")


def test_too_many_rows_are_refused_before_parsing(tmp_path: Path,
                                                  nothing_is_parsed: list[str]) -> None:
    path = tmp_path / "rows.csv"
    path.write_text(_circle_rows(99_999))
    _path_error(path, "row 10,001", "99,999 lines", "MAX_PATH_FILE_ROWS")
    assert nothing_is_parsed == []
    # comments and blank lines count too: they cost as much to split as rows
    path.write_text("0,0\n1,1\n" + "#\n" * limits.MAX_PATH_FILE_ROWS)
    _path_error(path, "MAX_PATH_FILE_ROWS")


def test_a_file_at_the_row_limit_is_read(tmp_path: Path) -> None:
    path = tmp_path / "edge.csv"
    path.write_text("x,y\n" + _circle_rows(limits.MAX_PATH_FILE_ROWS - 1))
    trajectory = trajectory_from_csv(path, TS, LIMITS, closed=True)
    assert isinstance(trajectory, Trajectory) and trajectory.closed


@POSIX
def test_a_fifo_is_refused_without_blocking(tmp_path: Path, never_blocks: None) -> None:
    path = tmp_path / "pipe.csv"
    os.mkfifo(path)
    _path_error(path, "FIFO", "not a regular file")


@POSIX
def test_a_fifo_swapped_in_after_the_stat_is_refused_without_blocking(
        tmp_path: Path, never_blocks: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """The descriptor is opened with O_NONBLOCK and checked again with fstat."""
    path = tmp_path / "pipe.csv"
    os.mkfifo(path)
    real_stat = os.stat

    def regular(target: Any, *args: Any, **kwargs: Any) -> Any:
        result = real_stat(target, *args, **kwargs)
        if os.fspath(target) == str(path):  # what a regular file's stat would say
            return os.stat_result((0o100644, *tuple(result)[1:]))
        return result

    monkeypatch.setattr(trajectory_module.os, "stat", regular)
    _path_error(path, "FIFO", "not a regular file")


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_a_device_is_refused_before_reading(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_read(*_: Any) -> bytes:
        raise AssertionError("read from a device")

    monkeypatch.setattr(trajectory_module.os, "read", no_read)
    _path_error("/dev/zero", "character device", "not a regular file")


def test_a_directory_is_refused(tmp_path: Path) -> None:
    _path_error(tmp_path, "directory", "not a regular file")


@POSIX
def test_a_symlink_loop_is_a_path_error(tmp_path: Path) -> None:
    os.symlink(tmp_path / "b.csv", tmp_path / "a.csv")
    os.symlink(tmp_path / "a.csv", tmp_path / "b.csv")
    _path_error(tmp_path / "a.csv", "symlink loop")


def test_the_reader_reads_at_most_one_byte_past_the_limit(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "big.csv"
    path.write_text(_circle_rows(200))
    monkeypatch.setattr(limits, "MAX_PATH_FILE_BYTES", 100)
    read: list[int] = []
    real = os.read

    def counted(descriptor: int, size: int) -> bytes:
        chunk = real(descriptor, size)
        read.append(len(chunk))
        return chunk

    monkeypatch.setattr(trajectory_module.os, "read", counted)
    _path_error(path, "MAX_PATH_FILE_BYTES")
    assert sum(read) == 101


# ---------------------------------------------------------- the same files through a scenario


def _scenario(tmp_path: Path, csv_path: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(f'[reference]\nkind = "file"\npath = "{csv_path}"\nclosed = true\n')
    return path


def _hostile(tmp_path: Path, case: str) -> str:
    """Make the hostile path file ``case`` next to the scenario; its name in the scenario."""
    if case == "field":
        (tmp_path / "p.csv").write_text("x,y\n0," + "1" * 140_000 + "\n1,1\n")
    elif case == "nul":
        (tmp_path / "p.csv").write_bytes(b"\0" * 300_000)
    elif case == "rows":
        (tmp_path / "p.csv").write_text(_circle_rows(99_999))
    elif case == "fifo":
        os.mkfifo(tmp_path / "p.csv")
    elif case == "loop":
        os.symlink(tmp_path / "p.csv", tmp_path / "p.csv")
    elif case == "zero":
        return "/dev/zero"
    return "p.csv"


CASES = {"field": "row 2", "nul": "row 1", "rows": "row 10,001", "fifo": "FIFO",
         "loop": "symlink loop", "zero": "character device"}


@POSIX
@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_path_files_in_a_scenario(tmp_path: Path, never_blocks: None,
                                          case: str) -> None:
    name = _hostile(tmp_path, case)
    path = _scenario(tmp_path, name)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = _one_line(str(caught.value))
    assert message.startswith(str(path)), message
    assert CASES[case] in message and os.path.basename(name) in message, message


@POSIX
@pytest.mark.parametrize("command", ["run", "montecarlo"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_path_files_on_the_command_line(tmp_path: Path, never_blocks: None,
                                                capsys: pytest.CaptureFixture[str],
                                                command: str, case: str) -> None:
    name = _hostile(tmp_path, case)
    path = _scenario(tmp_path, name)
    out = tmp_path / "out"
    argv = [command, str(path), "--out", str(out)] + (["--runs", "2"] if command ==
                                                      "montecarlo" else [])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        code = main(argv)
    captured = capsys.readouterr()
    assert code == 2, captured
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlmpc: error: "), captured.err[:1000]
    assert str(path) in lines[0] and CASES[case] in lines[0], lines[0]
    assert captured.out == ""
    assert not out.exists()


# ---------------------------------------------------------------------------- campaign sizing


EIGHT_LAPS = '[reference]\nkind = "figure_eight"\nlaps = 8\n'


def test_eight_laps_fit_every_controller_now_that_windows_are_condensed_at_the_step() -> None:
    """8 laps (2,400 samples) once needed 14 kB per window and QP for standard MPC; a
    controller now holds a few numbers per sample and one window per QP."""
    scenario = Scenario(reference_kind="figure_eight", laps=8)
    samples = build.reference(scenario).steps
    for variables in (sum(scenario.orders), len(scenario.orders) * scenario.horizon):
        need = limits.trajectory_bytes(samples, scenario.horizon, variables,
                                       len(scenario.orders))
        assert need < 0.01 * limits.MAX_MATRIX_BYTES
    assert limits.trajectory_bytes(100_000, 15, 30) < limits.MAX_MATRIX_BYTES


def test_a_campaign_is_sized_for_its_controllers(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """With a memory bound the standard-MPC windows pass but the Laguerre ones do not, a
    campaign of standard MPC is refused before anything is built, naming the file."""
    path = tmp_path / "eight.toml"
    path.write_text(EIGHT_LAPS)
    scenario = load_scenario(path)
    samples = build.reference(scenario).steps
    laguerre = limits.trajectory_bytes(samples, scenario.horizon, sum(scenario.orders), 2)
    mpc = limits.trajectory_bytes(samples, scenario.horizon, 2 * scenario.horizon, 2)
    assert laguerre < mpc
    monkeypatch.setattr(limits, "MAX_MATRIX_BYTES", (laguerre + mpc) // 2)

    def refuse(*_: Any, **__: Any) -> None:
        raise AssertionError("built something that the checks should have refused first")

    monkeypatch.setattr(rlmpc.studies.campaign, "build_controller", refuse)
    for controllers in (("mpc",), ("robust_lmpc", "tube_mpc")):
        with pytest.raises(ScenarioError) as caught:
            CampaignSpec(scenario, runs=2, controllers=controllers)
        message = _one_line(str(caught.value))
        assert message.startswith(str(path)), message
        assert "30 decision variables" in message, message
    CampaignSpec(scenario, runs=2, controllers=("robust_lmpc", "lmpc"))  # 4 variables: fits


def test_the_check_covers_the_grid_horizons(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "grid.toml"
    path.write_text(EIGHT_LAPS.replace("laps = 8", "laps = 4")
                    + "[campaign.grid]\nhorizon = [5, 15, 30]\n")
    scenario = load_scenario(path)
    samples = build.reference(scenario).steps
    need = {h: limits.trajectory_bytes(samples, h, 2 * h, 2) for h in (15, 30)}
    assert limits.trajectory_bytes(samples, 30, 4, 2) < need[15] < need[30]
    monkeypatch.setattr(limits, "MAX_MATRIX_BYTES", (need[15] + need[30]) // 2)
    with pytest.raises(ScenarioError, match=r"campaign\.grid\.horizon = 30"):
        CampaignSpec(scenario, runs=1, controllers=("mpc",))
    CampaignSpec(scenario, runs=1, controllers=("lmpc",))


def test_a_file_no_controller_can_run_is_refused_at_load(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "long.toml"
    path.write_text(EIGHT_LAPS.replace("laps = 8", "laps = 40"))
    monkeypatch.setattr(limits, "MAX_MATRIX_BYTES", 1_000_000)  # below 12,000 samples' need
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = _one_line(str(caught.value))
    assert message.startswith(str(path)) and "model samples" in message, message


def _bound_between_laguerre_and_mpc(monkeypatch: pytest.MonkeyPatch) -> None:
    """A memory bound that 8 laps fit for the Laguerre controllers and not for standard MPC."""
    samples = build.reference(Scenario(reference_kind="figure_eight", laps=8)).steps
    laguerre = limits.trajectory_bytes(samples, 15, 4, 2)
    mpc = limits.trajectory_bytes(samples, 15, 30, 2)
    monkeypatch.setattr(limits, "MAX_MATRIX_BYTES", (laguerre + mpc) // 2)


def test_montecarlo_refuses_before_writing_anything(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str],
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    _bound_between_laguerre_and_mpc(monkeypatch)
    path = tmp_path / "eight.toml"
    path.write_text(EIGHT_LAPS)
    out = tmp_path / "out"
    code = main(["montecarlo", str(path), "--runs", "2", "--controllers", "mpc",
                 "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2, captured
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlmpc: error: "), captured.err[:1000]
    assert str(path) in lines[0] and "mpc" in lines[0], lines[0]
    assert captured.out == ""
    assert not out.exists()  # no campaign.json, no parts/, no folder


def test_a_scenario_built_in_code_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    _bound_between_laguerre_and_mpc(monkeypatch)
    scenario = Scenario(reference_kind="figure_eight", laps=8)
    with pytest.raises(ParameterError, match=r"^the scenario: .*standard MPC"):
        build.check_sizes(scenario, ("mpc",))
    build.check_sizes(scenario, ("lmpc", "robust_lmpc"))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
