"""``rlmpc bench``'s defences: every argument and the output folder checked before anything
is measured, a peer's output parsed defensively and quoted in bounded excerpts, and
``--setup-peers``'s handling of folders and of a failing pip.

The peers are FAKE virtual environments: a folder whose ``bin/python`` is a script that
answers the import probe and then writes garbage, a huge stderr or JSON of the wrong shape.
Nothing is installed. "Before anything is measured" is asserted structurally: the
measurement is patched to fail if it is reached.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from rlmpc import limits
from rlmpc.bench import runner
from rlmpc.bench.embedded import cvxpygen_peer, environments, peer_setup, tinympc_peer
from rlmpc.bench.embedded.peer_output import quote, read_excerpt
from rlmpc.bench.embedded.replay import record_replay
from rlmpc.cli import main
from rlmpc.control.robust import RobustLMPC
from rlmpc.errors import ParameterError, PeerSetupError
from rlmpc.model.problem import paper_problem

HUGE = 3_000_000  # bytes of one line a peer writes
QUOTED = limits.MAX_QUOTED_PEER_CHARACTERS + 200  # the most a quote may take, with its note

FAKE = '''#!{python}
import json, os, sys
args = sys.argv[1:]
if args[:1] == ["-c"]:  # the import probe, or the version probe of --setup-peers
    {probe}
    if "importlib.metadata" in args[1]:
        print("0.0.8")
    sys.exit(0)
if args[:2] == ["-m", "pip"]:
    {pip}
    sys.exit(0)
script, job, result = args
{job}
'''

JOBS = {  # what the fake job does, and a word its reason must contain
    "not_json": ("open(result, 'w').write('<html>oops')", "not JSON"),
    "a_list": ("json.dump([1, 2], open(result, 'w'))", "not an object"),
    "no_status": ("json.dump({'replay': 1}, open(result, 'w'))", "status"),
    "status_a_number": ("json.dump({'status': 3}, open(result, 'w'))", "status"),
    "ok_and_nothing_else": ("json.dump({'status': 'ok'}, open(result, 'w'))", "lacks"),
    "wrong_types": (("json.dump({'status': 'ok', 'replay': {'first_inputs': 'abc'}, "
                     "'checks': 5, 'versions': 3, 'generation_s': 'x'}, open(result, 'w'))"),
                    "must be"),
    "deep": ("open(result, 'w').write('[' * 200000)", "not JSON"),
    "huge_stderr": (f"sys.stderr.write('E' * {HUGE} + chr(10)); sys.exit(1)",
                    "bytes in all"),
    "huge_status": (f"json.dump({{'status': 'failed: ' + 'x' * {HUGE}}}, open(result, 'w'))",
                    "bytes in all"),
    "too_large": (f"open(result, 'w').write(' ' * {limits.MAX_PEER_RESULT_BYTES + 10})",
                  "MAX_PEER_RESULT_BYTES"),
}


def fake_environment(folder: Path, job: str = "sys.exit(3)", probe: str = "pass",
                     pip: str = "pass") -> Path:
    python = folder / "bin" / "python"
    python.parent.mkdir(parents=True)
    python.write_text(FAKE.format(python=sys.executable, probe=probe, pip=pip, job=job))
    python.chmod(0o755)
    return folder


@pytest.fixture(scope="module")
def paper() -> tuple:  # type: ignore[type-arg]
    problem = paper_problem()
    return problem, record_replay(problem)


def _one_line(reason: str) -> None:
    assert "\n" not in reason and len(reason) <= QUOTED + 400, len(reason)


@pytest.mark.parametrize("case", sorted(JOBS))
def test_a_tinympc_peer_that_writes_garbage_fails_with_a_bounded_reason(
        tmp_path: Path, paper: tuple, case: str) -> None:  # type: ignore[type-arg]
    problem, replay = paper
    job, word = JOBS[case]
    python = fake_environment(tmp_path / "venv", job) / "bin" / "python"
    result = tinympc_peer.generate_and_time(python, problem, replay, 1, tmp_path / "t", 0)
    assert set(result) == {"status"} and result["status"].startswith("failed"), result
    assert word in result["status"], result["status"][:300]
    _one_line(result["status"])


@pytest.mark.parametrize("case", sorted(JOBS))
def test_a_cvxpygen_peer_that_writes_garbage_fails_with_a_bounded_reason(
        tmp_path: Path, paper: tuple, case: str) -> None:  # type: ignore[type-arg]
    problem, replay = paper
    job, word = JOBS[case]
    python = fake_environment(tmp_path / "venv", job) / "bin" / "python"
    controller = RobustLMPC(problem, native=False)
    result = cvxpygen_peer.generate(python, controller, replay, tmp_path / "c")
    assert set(result) == {"status"} and result["status"].startswith("failed"), result
    assert word in result["status"], result["status"][:300]
    _one_line(result["status"])


def test_a_result_of_the_right_shape_passes_the_checks(tmp_path: Path,
                                                       paper: tuple) -> None:  # type: ignore[type-arg]
    """The checks accept what the job script writes: the fake writes exactly that shape."""
    problem, replay = paper
    steps = replay.steps
    good = {"status": "ok", "versions": {"tinympc": "0.0.8"},
            "replay": {"first_inputs": replay.mpc_feedback.tolist(),
                       "fastest_s": [1e-5] * steps, "iterations": [3] * steps,
                       "solved": [1] * (steps - 2) + [0, 0], "repeats": 1},
            "closed_loop": {"errors": [[0.0, 0.0, 0.0]] * (steps + 1),
                            "inputs": [[0.0, 0.0]] * steps, "solved": [1] * steps},
            "codegen": {"status": 0, "dir": "elsewhere"}}
    code = tmp_path / "t" / "code"
    job = (f"os.makedirs({str(code)!r}, exist_ok=True); "
           f"json.dump({good!r}, open(result, 'w'))")
    python = fake_environment(tmp_path / "venv", job) / "bin" / "python"
    result = tinympc_peer.generate_and_time(python, problem, replay, 1, tmp_path / "t", 0)
    assert result["status"] == "ok", result["status"][:300]
    assert result["replay"]["unsolved"] == 2 and result["replay"]["median_s"] == 1e-5
    assert result["replay"]["max_abs_difference_from_our_mpc"] == 0.0
    assert result["codegen"]["dir"] == str(code)  # ours, not what the peer said


def test_an_import_probe_with_a_huge_stderr_is_quoted_in_bounds(tmp_path: Path) -> None:
    folder = fake_environment(
        tmp_path / "venv", probe=f"sys.stderr.write('I' * {HUGE}); sys.exit(1)")
    python, reason = environments.find_peer("tinympc", folder)
    assert python is None and reason is not None
    assert "cannot import tinympc" in reason and f"{HUGE:,} bytes in all" in reason
    _one_line(reason)


def test_quotes_keep_both_ends_and_the_size(tmp_path: Path) -> None:
    text = "head " + "m" * 10_000 + "\n tail"
    line = quote(text)
    assert line.startswith("head m") and line.endswith("m tail") and "\n" not in line
    assert f"{len(text):,} bytes in all" in line and len(line) <= QUOTED
    assert quote("short\nline") == "short line"
    log = tmp_path / "log"
    log.write_bytes(b"first " + b"z" * HUGE + b" last")
    excerpt = read_excerpt(log)
    assert excerpt.startswith("first z") and excerpt.endswith("z last")
    assert f"{HUGE + 11:,} bytes in all" in excerpt and len(excerpt) <= QUOTED


# --- arguments, checked before anything is measured ------------------------------------

def _no_measurement(*args: object, **kwargs: object) -> None:
    raise AssertionError("the benchmark started before its arguments were checked")


@pytest.fixture
def unmeasured(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(runner, "run_embedded", _no_measurement)
    monkeypatch.setattr(runner, "run_benchmark", _no_measurement)
    monkeypatch.setattr(peer_setup, "setup_peers", _no_measurement)


def _refused(capsys: pytest.CaptureFixture[str], arguments: list[str], *parts: str) -> None:
    assert main(arguments) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlmpc: error: "), captured.err
    for part in parts:
        assert part in lines[0], (part, lines[0])
    assert captured.out == ""


@pytest.mark.parametrize("option", [["--no-board"], ["--tinympc-venv", "v"],
                                    ["--cvxpygen-venv", "v"], ["--setup-peers"],
                                    ["--setup-peers", "folder"]])
def test_embedded_options_without_embedded_are_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], unmeasured: None,
        option: list[str]) -> None:
    _refused(capsys, ["bench", "--out", str(tmp_path / "out"), *option], option[0],
             "--embedded")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("embedded", [[], ["--embedded"]])
def test_an_out_that_is_a_file_is_refused_before_the_benchmark(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], unmeasured: None,
        embedded: list[str]) -> None:
    out = tmp_path / "bench.txt"
    out.write_text("keep me")
    _refused(capsys, ["bench", *embedded, "--out", str(out)], "--out", "not a folder")
    assert out.read_text() == "keep me"


def test_a_fifo_in_the_out_folder_is_refused_before_the_benchmark(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], unmeasured: None) -> None:
    import os

    (tmp_path / "out").mkdir()
    os.mkfifo(tmp_path / "out" / "bench.md")
    _refused(capsys, ["bench", "--embedded", "--out", str(tmp_path / "out")], "bench.md",
             "FIFO")


@pytest.mark.parametrize(("value", "part"), [
    ("v" * 10_000, "bytes"),  # a name no file system holds
    ("a/" * 3000, "bytes"),  # a path past PATH_MAX
    ("file", "is a file"),
    ("", "empty"),
])
def test_a_bad_venv_path_is_refused_naming_its_option(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        unmeasured: None, value: str, part: str) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("not a venv")
    for option in ("--tinympc-venv", "--cvxpygen-venv"):
        _refused(capsys, ["bench", "--embedded", "--out", "out", option, value], option, part)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_the_config_refuses_a_bad_venv_path_too() -> None:
    from rlmpc.bench.embedded.benchmark import EmbeddedConfig

    with pytest.raises(ParameterError, match="tinympc_venv"):
        EmbeddedConfig(tinympc_venv=Path("v" * 10_000))


def test_setup_peers_refuses_a_folder_that_is_not_an_environment_before_making_any(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], unmeasured: None) -> None:
    base = tmp_path / "build"
    (base / "venv-cvxpygen").mkdir(parents=True)
    (base / "venv-cvxpygen" / "notes.txt").write_text("mine")
    _refused(capsys, ["bench", "--embedded", "--setup-peers", str(base), "--out",
                      str(tmp_path / "out")], "venv-cvxpygen", "not a virtual environment")
    assert sorted(p.name for p in base.iterdir()) == ["venv-cvxpygen"]  # tinympc's not made


# --- --setup-peers with a fake Python that makes fake environments -----------------------

def _base_python(tmp_path: Path, pip: str) -> str:
    """A "python" whose ``-m venv FOLDER`` makes a fake environment whose pip runs ``pip``."""
    inner = FAKE.format(python=sys.executable, probe="pass", pip=pip, job="sys.exit(3)")
    maker = tmp_path / "base-python"
    maker.write_text(
        f"#!{sys.executable}\nimport os, sys\nassert sys.argv[1:3] == ['-m', 'venv']\n"
        "folder = sys.argv[3]\nos.makedirs(os.path.join(folder, 'bin'))\n"
        "path = os.path.join(folder, 'bin', 'python')\n"
        f"open(path, 'w').write({inner!r})\nos.chmod(path, 0o755)\n")
    maker.chmod(0o755)
    return str(maker)


def test_setup_peers_makes_the_environments_and_keeps_them_the_second_time(
        tmp_path: Path) -> None:
    python = _base_python(tmp_path, "print('Successfully installed ' + args[-1])")
    lines: list[str] = []
    plans = peer_setup.plan_setup({"tinympc": None, "cvxpygen": None}, tmp_path / "build")
    folders = peer_setup.setup_peers(plans, python=python, echo=lines.append)
    assert folders == {"tinympc": tmp_path / "build" / "venv-tinympc",
                       "cvxpygen": tmp_path / "build" / "venv-cvxpygen"}
    assert any("Successfully installed tinympc==0.0.8" in line for line in lines)
    assert any("Successfully installed cvxpygen==1.0.2" in line for line in lines)
    again = peer_setup.plan_setup({"tinympc": None, "cvxpygen": None}, tmp_path / "build")
    lines.clear()
    peer_setup.setup_peers(again[:1], python="/nonexistent/python", echo=lines.append)
    assert lines == [f"tinympc: tinympc==0.0.8 is installed in {folders['tinympc']}; kept"]


def test_a_failing_pip_is_a_typed_error_and_removes_the_folder_it_made(
        tmp_path: Path) -> None:
    python = _base_python(tmp_path, "print('ERROR: No matching distribution found for ' "
                                    "+ args[-1]); sys.exit(1)")
    plans = peer_setup.plan_setup({"tinympc": tmp_path / "env", "cvxpygen": None},
                                  tmp_path / "build")
    with pytest.raises(PeerSetupError) as caught:
        peer_setup.setup_peers(plans, python=python, echo=lambda line: None)
    message = str(caught.value)
    assert "tinympc==0.0.8" in message and "pip install exited 1" in message
    assert "No matching distribution found for tinympc==0.0.8" in message
    assert "was removed" in message and not (tmp_path / "env").exists()
    assert not (tmp_path / "build").exists()  # the second peer was never started


def test_a_failing_venv_is_a_typed_error(tmp_path: Path) -> None:
    plans = peer_setup.plan_setup({"tinympc": None, "cvxpygen": None}, tmp_path / "build")
    with pytest.raises(PeerSetupError, match="could not be run"):
        peer_setup.setup_peers(plans, python=str(tmp_path / "no-python"),
                               echo=lambda line: None)
    assert not (tmp_path / "build" / "venv-tinympc").exists()


# --- the whole embedded benchmark with garbage peers: bounded files and output ----------

def test_the_embedded_bench_reports_garbage_peers_as_failed_in_bounded_files(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tiny = fake_environment(tmp_path / "tiny", JOBS["huge_stderr"][0])
    cvx = fake_environment(tmp_path / "cvx", JOBS["huge_status"][0])
    out = tmp_path / "out"
    assert main(["bench", "--embedded", "--quick", "--no-board", "--tinympc-venv", str(tiny),
                 "--cvxpygen-venv", str(cvx), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert len(captured.out) < 20_000 and "Traceback" not in captured.err
    for name in ("bench.json", "bench.md"):
        assert (out / name).stat().st_size < 60_000, name
    host = json.loads((out / "bench.json").read_text())["embedded"]["host"]
    for name in ("tinympc_python", "tinympc_c", "cvxpygen_c"):
        reason = host[name]["missing"]
        assert "failed" in reason and "bytes in all" in reason, reason[:300]
        _one_line(reason)
    assert "median_step_s" in host["daqp_inside"]
    assert sorted(p.name for p in out.iterdir()) == ["bench.json", "bench.md"]
