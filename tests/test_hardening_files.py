"""The files rlmpc writes: only regular files are ever replaced, a name at the file system's
limit still has room for its temporary beside it, and an output folder is checked before
the work that fills it.

Device nodes are /dev/null (a real one, never touched: the tests assert it is still the
same character device afterwards), a character device made with mknod in ``tmp_path`` (as
root only) and a FIFO made with os.mkfifo. "Refused before the work" is asserted
structurally: the work is patched to fail if it is reached.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

import rlmpc.studies.experiment as experiment_module
from rlmpc import files
from rlmpc.cli import main
from rlmpc.errors import OutputPathError
from rlmpc.studies import build, store
from rlmpc.studies.scenario import load_scenario, paper_scenario

ROOT = Path(__file__).resolve().parents[1]


def _one_error_line(capsys: pytest.CaptureFixture[str], *parts: str) -> str:
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlmpc: error: "), captured.err
    for part in parts:
        assert part in lines[0], (part, lines[0])
    assert "wrote" not in captured.out
    return lines[0]


def _identity(path: Path) -> tuple[int, int, int]:
    st = os.lstat(path)
    return st.st_ino, st.st_mode, st.st_rdev


def _special(tmp_path: Path, kind: str) -> Path:
    """A target that is not a regular file, of ``kind``."""
    if kind == "dev_null":
        return Path("/dev/null")
    target = tmp_path / f"target-{kind}"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "char_device":
        if os.geteuid() != 0:
            pytest.skip("mknod of a character device needs root")
        os.mknod(target, 0o600 | stat.S_IFCHR, os.makedev(1, 3))  # the device of /dev/null
    elif kind == "folder":
        target.mkdir()
    elif kind == "link_to_dev_null":
        target.symlink_to("/dev/null")
    elif kind == "link_to_fifo":
        os.mkfifo(tmp_path / "fifo")
        target.symlink_to(tmp_path / "fifo")
    elif kind == "dangling_link":
        target.symlink_to(tmp_path / "nothing-here")
    return target


SPECIAL = {"dev_null": "character device", "fifo": "FIFO", "char_device": "character device",
           "folder": "a folder", "link_to_dev_null": "symbolic link",
           "link_to_fifo": "symbolic link", "dangling_link": "does not exist"}


@pytest.mark.parametrize("kind", sorted(SPECIAL))
def test_schema_out_refuses_a_target_that_is_not_a_regular_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str) -> None:
    target = _special(tmp_path, kind)
    before = {p.name: _identity(p) for p in tmp_path.iterdir()}
    identity = _identity(target)
    assert main(["schema", "--out", str(target)]) == 2
    _one_error_line(capsys, SPECIAL[kind], target.name)
    assert _identity(target) == identity  # the same node, neither replaced nor written
    assert {p.name: _identity(p) for p in tmp_path.iterdir()} == before  # nothing added


@pytest.mark.parametrize("name", ["/dev/stdout", "/dev/stderr", "/dev/full", "/dev/zero"])
def test_schema_out_refuses_the_standard_streams_and_devices(name: str) -> None:
    if not os.path.lexists(name):
        pytest.skip(f"{name} does not exist here")
    identity = _identity(Path(name))
    done = subprocess.run([sys.executable, "-m", "rlmpc", "schema", "--out", name],
                          capture_output=True, text=True, timeout=60, check=False,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert done.returncode == 2, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlmpc: error: --out"), done.stderr
    assert "not a file" in lines[0] or "not a regular file" in lines[0] or \
        "which is a" in lines[0], lines[0]
    assert done.stdout == ""
    assert _identity(Path(name)) == identity


@pytest.mark.parametrize("length", [250, 255])
def test_a_name_at_the_file_system_limit_is_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], length: int) -> None:
    out = tmp_path / ("s" * length)
    assert main(["schema", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000 and out.read_text().startswith("{")
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary left beside it
    assert "wrote" in capsys.readouterr().out


def test_a_name_past_the_limit_is_refused_naming_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["schema", "--out", str(tmp_path / ("s" * 256))]) == 2
    _one_error_line(capsys, "256 bytes", "at most 255")
    assert list(tmp_path.iterdir()) == []


def test_a_link_to_a_regular_file_is_written_through_and_stays_a_link(tmp_path: Path) -> None:
    real = tmp_path / "real.json"
    real.write_text("old")
    real.chmod(0o640)
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert main(["schema", "--out", str(link)]) == 0
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text().startswith("{")
    assert stat.S_IMODE(real.stat().st_mode) == 0o640  # the replaced file keeps its mode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "real.json"]


def test_write_atomically_refuses_before_writing_and_leaves_nothing(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    called = []
    with pytest.raises(OutputPathError, match="FIFO"):
        files.write_atomically(fifo, called.append)
    assert called == [] and sorted(p.name for p in tmp_path.iterdir()) == ["fifo"]

    def failing(temporary: Path) -> None:
        assert files.TEMPORARY.match(temporary.name) and temporary.parent == tmp_path
        temporary.write_text("half")
        raise RuntimeError("disk on fire")

    target = tmp_path / "kept.txt"
    target.write_text("whole")
    with pytest.raises(RuntimeError):
        files.write_atomically(target, failing)
    assert target.read_text() == "whole"  # the old content, never half of the new
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "kept.txt"]


def test_the_store_refuses_a_fifo_and_removes_its_temporaries(tmp_path: Path) -> None:
    fifo = tmp_path / "campaign.json"
    os.mkfifo(fifo)
    with pytest.raises(OutputPathError, match="FIFO"):
        store.replace_into(fifo, lambda p: p.write_text("{}"))
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    strays = [tmp_path / ".rlmpc-0123abcd.tmp", tmp_path / ".summary.json.12.tmp"]
    kept = [tmp_path / ".rlmpc-notours.tmp", tmp_path / "notes.tmp"]
    for path in strays + kept:
        path.write_text("x")
    assert sorted(store.remove_stray_temporaries([tmp_path])) == sorted(strays)
    assert all(p.exists() for p in kept)


def _no_run(*args: object, **kwargs: object) -> None:
    raise AssertionError("the work ran before the output folder was checked")


@pytest.mark.parametrize("kind", ["fifo", "link_to_dev_null", "file_as_folder",
                                  "below_a_file"])
def test_run_checks_its_folder_before_the_run(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        kind: str) -> None:
    monkeypatch.setattr(experiment_module, "run_experiment", _no_run)
    out = tmp_path / "out"
    if kind == "file_as_folder":
        out.write_text("a file")
        expected = "not a folder"
    elif kind == "below_a_file":
        (tmp_path / "file").write_text("a file")
        out = tmp_path / "file" / "out"
        expected = "not a folder"
    else:
        out.mkdir()
        if kind == "fifo":
            os.mkfifo(out / "summary.json")
            expected = "FIFO"
        else:
            (out / "fig2_trajectory.png").symlink_to("/dev/null")
            expected = "symbolic link"
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    assert main(["run", "--out", str(out)]) == 2
    _one_error_line(capsys, "--out", expected)
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before


def test_write_report_refuses_a_device_in_its_folder(tmp_path: Path) -> None:
    from rlmpc.studies.report import write_report

    (tmp_path / "table1.md").symlink_to("/dev/null")
    with pytest.raises(OutputPathError, match="table1.md"):
        write_report(None, tmp_path)  # type: ignore[arg-type]  # refused before it is read
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table1.md"]


# --- the paper's comparison, on the paper's circle only --------------------------------

def _scenario_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return path


PAPER_LINE = "paper's robust LMPC (MATLAB"


@pytest.mark.parametrize(("reference", "paper"), [
    ("", True),  # the paper's circle, from a file not named paper
    ("[reference]\nkind = \"circle\"\nradius = 2.0\n", False),
    ("[reference]\nkind = \"figure_eight\"\n", False),
])
def test_the_paper_comparison_is_printed_only_on_the_paper_circle(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], reference: str,
        paper: bool) -> None:
    import csv

    path = _scenario_file(tmp_path, reference + "[run]\nsteps = 4\n")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert (PAPER_LINE in printed) == paper, printed
    with (tmp_path / "out" / "table1.csv").open(newline="") as stream:
        sources = [row["source"] for row in csv.DictReader(stream)]
    assert sum(s.startswith("paper") for s in sources) == (2 if paper else 0)
    assert len(sources) == (6 if paper else 4)


def test_the_paper_circle_is_recognised_by_its_reference() -> None:
    from rlmpc.model.reference import CircleReference
    from rlmpc.studies.report import _reference_summary

    eight = load_scenario(ROOT / "examples" / "figure_eight_linear.toml")
    assert _reference_summary(build.problem(paper_scenario()))["paper_circle"] is True
    assert _reference_summary(build.problem(eight))["paper_circle"] is False
    assert CircleReference() == build.problem(paper_scenario()).model.reference
    shifted = replace(build.problem(paper_scenario()).model.reference, phase=0.1)
    assert shifted != CircleReference()


# --- ros-demo: refused before any node starts, nothing left behind -----------------------

def _no_node(*args: object, **kwargs: object) -> None:
    raise AssertionError("a node was started before the demo's checks")


@pytest.mark.parametrize(("setting", "expected"), [
    ("[run]\nplant = \"linear\"\n", "plant = \"linear\""),
    ("[run]\nplant = \"nonlinear\"\n[plant]\nmeasurement_noise = [0.001, 0.001, 0.001]\n",
     "measurement_noise"),
])
def test_ros_demo_refuses_a_scenario_the_robot_node_refuses_before_starting(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        setting: str, expected: str) -> None:
    import rlmpc.ros.demo as demo

    monkeypatch.setattr(demo.subprocess, "Popen", _no_node)
    monkeypatch.setattr(demo, "ros", _no_node)
    path = _scenario_file(tmp_path, "[reference]\nkind = \"figure_eight\"\n" + setting)
    try:
        load_scenario(path)
    except Exception as e:  # noqa: BLE001 - the file itself must be valid for this test
        pytest.fail(f"the test's scenario does not load: {e}")
    out = tmp_path / "demo"
    assert main(["ros-demo", "--out", str(out), "--scenario", str(path)]) == 2
    _one_error_line(capsys, expected)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenario.toml"]  # no folder made


def test_ros_demo_refuses_a_fifo_for_a_log_before_starting(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import rlmpc.ros.demo as demo

    monkeypatch.setattr(demo.subprocess, "Popen", _no_node)
    monkeypatch.setattr(demo, "ros", _no_node)
    out = tmp_path / "demo"
    out.mkdir()
    os.mkfifo(out / "controller.log")  # opening it to write would block the demo
    assert main(["ros-demo", "--out", str(out)]) == 2
    _one_error_line(capsys, "controller.log", "FIFO")
    assert [p.name for p in out.iterdir()] == ["controller.log"]


def test_montecarlo_checks_its_folder_before_the_campaign(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import rlmpc.studies.campaign as campaign

    monkeypatch.setattr(campaign, "run_campaign", _no_run)
    out = tmp_path / "mc"
    out.mkdir()
    (out / "summary.json").symlink_to("/dev/null")
    assert main(["montecarlo", "--runs", "2", "--out", str(out)]) == 2
    _one_error_line(capsys, "summary.json", "symbolic link")
    assert [p.name for p in out.iterdir()] == ["summary.json"]


def test_a_ros_record_path_that_is_a_fifo_is_refused_before_the_node_starts(tmp_path):
    """--record names the file written at shutdown: an existing FIFO (or any file that is not
    a regular one) is refused before the node starts, and left as it is."""
    from rlmpc.ros.runtime import check_record_path

    fifo = tmp_path / "record.json"
    os.mkfifo(fifo)
    with pytest.raises(OutputPathError, match="record"):
        check_record_path(fifo)
    assert stat.S_ISFIFO(fifo.lstat().st_mode)
    regular = tmp_path / "kept.json"
    regular.write_text("{}")
    assert check_record_path(regular) == regular
    assert check_record_path(tmp_path / "new.json") == tmp_path / "new.json"


def test_new_files_get_the_ordinary_mode_not_a_temporary_files(tmp_path):
    """A written file is 0666 less the umask, as any new file (mkstemp's 0600 would hide a
    benchmark's or a report's results from the rest of a team)."""
    umask = os.umask(0o022)
    try:
        created = files.create_temporary(tmp_path)
        written = files.write_text(tmp_path / "bench.json", "{}")
    finally:
        os.umask(umask)
    assert created.name.startswith(files.TEMPORARY_PREFIX) and created.stat().st_size == 0
    assert stat.S_IMODE(created.stat().st_mode) == 0o644
    assert stat.S_IMODE(written.stat().st_mode) == 0o644
