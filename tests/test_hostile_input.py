"""Hostile input: each becomes one short typed error line fast, with bounded memory, or runs.

One test (or a few) per class of attack a hostile user found. The files are generated in
``tmp_path``. "Fast by construction" is asserted structurally, never by wall-clock: what
would be expensive (building a problem, a basis's matrices, a run) is patched to fail if it
is reached. The last test fuzzes :func:`rlmpc.load_scenario` with Hypothesis; its example
count is ``RLMPC_FUZZ_EXAMPLES`` (default 150), e.g. for a long run::

    RLMPC_FUZZ_EXAMPLES=20000 PYTHONPATH=src python -m pytest tests/test_hostile_input.py -k fuzz
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import rlmpc
from rlmpc import (
    CampaignSpec,
    ExperimentConfig,
    LaguerreBasis,
    ParameterError,
    ScenarioError,
    TrackingProblem,
    limits,
    load_scenario,
    paper_scenario,
)
from rlmpc._checks import check_finite_scalar, show
from rlmpc.cli import main
from rlmpc.errors import PathError
from rlmpc.model.path_files import trajectory_from_csv
from rlmpc.model.trajectory import Trajectory
from rlmpc.studies import build
from rlmpc.studies.scenario import GRID_KEYS, Scenario

MAX_MESSAGE = 600  # characters of a message, beside the file's name


def _one_line(message: str, source: str = "") -> str:
    assert "\n" not in message and "\r" not in message, message[:300]
    assert len(message) <= MAX_MESSAGE + len(source), (len(message), message[:300])
    return message


def _file_error(path: Path, *parts: str) -> str:
    """load_scenario(path) raises a one-line ScenarioError naming ``parts``, and no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ScenarioError) as caught:
            load_scenario(path)
    message = _one_line(str(caught.value), str(path))
    assert message.startswith(str(path)), message
    for part in parts:
        assert part in message, (part, message)
    return message


def _cli_error(argv: list[str], capsys: pytest.CaptureFixture[str], *parts: str) -> str:
    """The command refuses with exactly one line 'rlmpc: error: ...' and exit code 2."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        code = main(argv)
    captured = capsys.readouterr()
    assert code == 2, captured
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err[:1000]
    assert lines[0].startswith("rlmpc: error: "), lines[0]
    assert len(lines[0]) <= 460, len(lines[0])
    assert captured.out == ""
    for part in parts:
        assert part in lines[0], (part, lines[0])
    return lines[0]


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture
def nothing_is_built(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a problem, a basis's matrices or a run is built."""
    def refuse(*_: Any, **__: Any) -> None:
        raise AssertionError("built something that the checks should have refused first")

    monkeypatch.setattr(rlmpc.control.laguerre, "laguerre_network", refuse)
    monkeypatch.setattr(rlmpc.studies.experiment, "build_controller", refuse)
    monkeypatch.setattr(rlmpc.studies.experiment, "run_experiment", refuse)
    monkeypatch.setattr(rlmpc.studies.campaign, "run_campaign", refuse)


# --------------------------------------------------------------------------- deep nesting


NESTED = [
    pytest.param("a.toml", "[run]\ninitial_error = " + "[" * 50_000 + "\n", id="toml-50000-open"),
    pytest.param("a.toml", "[run]\ninitial_error = " + "[" * 900 + "]" * 900 + "\n",
                 id="toml-900"),
    pytest.param("a.toml", "[run]\ninitial_error = " + "[" * 300 + "]" * 300 + "\n",
                 id="toml-300-parses"),
    pytest.param("a.toml", "[run]\ninitial_error = " + "{a = " * 900 + "1" + "}" * 900 + "\n",
                 id="toml-inline-tables"),
    pytest.param("a.yaml", "run:\n  initial_error: " + "[" * 50_000 + "\n", id="yaml-50000-open"),
    pytest.param("a.yaml", "run:\n  initial_error: " + "[" * 900 + "]" * 900 + "\n",
                 id="yaml-900"),
]


@pytest.mark.parametrize(("name", "text"), NESTED)
def test_deep_nesting_is_one_line(tmp_path: Path, name: str, text: str) -> None:
    _file_error(_write(tmp_path, name, text), "nested deeper than 32 levels", "line 2",
                "(initial_error")


def test_deep_block_nesting_is_one_line(tmp_path: Path) -> None:
    path = _write(tmp_path, "a.yaml", "run:\n  initial_error:\n" + "  - " * 900 + "1\n")
    _file_error(path, "nested deeper than 32 levels", "line 3", "(- - - -")


def test_deep_nesting_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, "a.toml", "[run]\ninitial_error = " + "[" * 50_000 + "\n")
    _cli_error(["run", str(path), "--out", str(tmp_path / "res")], capsys, "nested deeper")
    assert not (tmp_path / "res").exists()


def test_nesting_inside_the_limit_is_a_type_error(tmp_path: Path) -> None:
    path = _write(tmp_path, "a.yaml", "run:\n  initial_error: " + "[" * 20 + "]" * 20 + "\n")
    _file_error(path, "run.initial_error = [[[[", "1 element")


# --------------------------------------------------------------------------- huge integers


@pytest.mark.parametrize(
    ("name", "text", "parts"),
    [
        ("a.toml", "[reference]\nradius = 1" + "0" * 400 + "\n",
         ["reference.radius", "integer of about 401 digits", "out of range", "at most 10000"]),
        ("a.yaml", "reference:\n  radius: 1" + "0" * 5000 + "\n",
         ["line 2", "radius:", "more than 4300 digits"]),
        ("a.toml", "[reference]\nradius = 1" + "0" * 5000 + "\n",
         ["line 2", "radius =", "more than 4300 digits"]),
        ("a.toml", f"[laguerre]\nhorizon = {10**30}\n",
         ["laguerre.horizon", str(10**30), "out of range", "at most 500"]),
        ("a.yaml", f"run:\n  seed: {10**30}\n", ["run.seed", "out of range"]),
        ("a.yaml", f"campaign:\n  grid:\n    horizon: [{-10**300}]\n",
         ["campaign.grid.horizon[0]", "out of range"]),
        # found by the fuzz test: the memory estimate printed the integer in full
        ("a.yaml", f"campaign:\n  grid:\n    horizon: [{10**393}]\n",
         ["campaign.grid.horizon[0] = <an integer of about 394 digits>", "2 x <an integer"]),
        ("a.toml", f"[laguerre]\norders = [{10**600}, 2]\n",
         ["laguerre.orders[0] = <an integer of about 601 digits>"]),
    ],
    ids=["toml-400-digits", "yaml-5000-digits", "toml-5000-digits", "horizon-1e30", "seed-1e30",
         "grid-horizon-1e300", "grid-horizon-1e393", "orders-1e600"],
)
def test_huge_integers(tmp_path: Path, name: str, text: str, parts: list[str]) -> None:
    _file_error(_write(tmp_path, name, text), *parts)


def test_huge_integers_in_the_api() -> None:
    for make in (lambda: LaguerreBasis(horizon=10**5000), lambda: LaguerreBasis(10**400),
                 lambda: ExperimentConfig(steps=-10**5000),
                 lambda: ExperimentConfig(horizon=10**400), lambda: ExperimentConfig(steps=10**400),
                 lambda: LaguerreBasis(orders=(2, 10**400))):
        with pytest.raises(ParameterError) as caught:
            make()
        _one_line(str(caught.value))
        assert "digits" in str(caught.value)


def test_huge_integers_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _cli_error(["paper", "--out", str(tmp_path / "r"), "--steps", "9" * 5000], capsys,
               "--steps", "invalid integer", "5000 characters")


# --------------------------------------------------------------------------- sizes


MEMORY = re.compile(r"\d(\.\d+)?(e\+\d+)? [kMGTPE]?B\b")


@pytest.mark.parametrize(
    ("text", "parts", "memory"),
    [
        ("[laguerre]\nhorizon = 100000\n", ["laguerre.horizon = 100000", "at most 500"], True),
        ("[laguerre]\norders = [2000000, 2]\n", ["laguerre.orders[0] = 2000000", "at most 500"],
         True),
        ("[run]\nsteps = 1e9\n", ["run.steps = 1000000000.0", "wrong type"], False),
        ("[run]\nsteps = 1000000000\n", ["run.steps = 1000000000", "at most 250,000"], True),
        ("[tube]\nepsilon = 1e-300\n", ["tube.epsilon = 1e-300", ">= 1e-12"], False),
        ("[campaign.grid]\nepsilon = [1e-5, 1e-300]\n", ["campaign.grid.epsilon[1]"], False),
    ],
    ids=["horizon", "orders", "steps-float", "steps", "epsilon", "grid-epsilon"],
)
def test_sizes_that_cannot_be_built(tmp_path: Path, nothing_is_built: None, text: str,
                                    parts: list[str], memory: bool) -> None:
    message = _file_error(_write(tmp_path, "a.toml", text), *parts)
    assert bool(MEMORY.search(message)) == memory, message


@pytest.mark.parametrize(
    ("build", "parts"),
    [
        (lambda: LaguerreBasis(horizon=100_000), ["horizon Np", "5,000", "B)"]),
        (lambda: LaguerreBasis(orders=(2_000_000, 2)), ["order of input 0", "32 TB"]),
        (lambda: LaguerreBasis(orders=(62,) * 16, horizon=5000), ["more than 1 GB"]),
        (lambda: LaguerreBasis(orders=range(10**12)), ["more than 16 inputs"]),
        (lambda: LaguerreBasis(orders=[1] * 100_000), ["more than 16 inputs", "100000 elements"]),
        (lambda: ExperimentConfig(horizon=100_000), ["horizon Np", "standard MPC", "TB"]),
        (lambda: ExperimentConfig(steps=10**9), ["steps", "2.5 TB"]),
        (lambda: ExperimentConfig(epsilon=1e-300), ["epsilon", "1e-12"]),
        (lambda: ExperimentConfig(seed=2**64), ["seed", str(2**64)]),
        (lambda: CampaignSpec(paper_scenario(), runs=10**20), ["runs", "1,000,000"]),
        (lambda: CampaignSpec(paper_scenario(), runs=1_000_000, chunk_size=1), ["tasks"]),
        (lambda: CampaignSpec(paper_scenario(), runs=10, trace=range(10**9)), ["trace names"]),
        (lambda: CampaignSpec(Scenario(steps=10**9), runs=10), ["scenario", "steps"]),
    ],
    ids=["basis-horizon", "basis-order", "basis-memory", "basis-endless-orders",
         "basis-many-orders", "config-horizon", "config-steps", "config-epsilon", "config-seed",
         "campaign-runs", "campaign-chunks", "campaign-trace", "campaign-scenario"],
)
def test_sizes_that_cannot_be_built_in_the_api(nothing_is_built: None, build: Any,
                                               parts: list[str]) -> None:
    with pytest.raises(ParameterError) as caught:
        build()
    message = _one_line(str(caught.value))
    for part in parts:
        assert part in message, (part, message)


@pytest.mark.parametrize(
    ("argv", "parts"),
    [
        (["montecarlo", "--runs", str(10**20)], ["runs must be at most 1,000,000"]),
        (["paper", "--steps", str(10**20)], ["steps", "EB"]),
        (["paper", "--epsilon", "1e-300"], ["epsilon", "1e-12"]),
        (["montecarlo", "--runs", "5", "--workers", "100000"], ["--workers", "256"]),
        (["bench", "--steps", str(10**20)], ["--steps", "2,000,000"]),
    ],
    ids=["runs", "paper-steps", "epsilon", "workers", "bench-steps"],
)
def test_sizes_that_cannot_be_built_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        nothing_is_built: None, argv: list[str],
                                        parts: list[str]) -> None:
    out = tmp_path / "res"
    _cli_error([*argv, "--out", str(out)], capsys, *parts)
    assert not out.exists()


def test_generous_sizes_are_accepted() -> None:
    assert LaguerreBasis(0.9, (50, 50), 300).size == 100
    ExperimentConfig(steps=250_000, horizon=500, orders=(50, 50), epsilon=1e-12)
    CampaignSpec(paper_scenario(), runs=1_000_000, chunk_size=100)


# --------------------------------------------------------------------------- grid bomb


_BOMB_KEYS = ("slip_spread", "pole", "horizon", "epsilon")  # 4 lists of 40: 2.56 million points


def _grid_file(tmp_path: Path, lengths: dict[str, int]) -> Path:
    values = {
        "slip_spread": lambda i: f"{0.001 * (i + 1):.3f}",
        "pole": lambda i: f"{0.2 + 0.01 * i:.2f}",
        "horizon": lambda i: str(i + 2),
        "epsilon": lambda i: f"1e-{3 + i % 9}",
    }
    lines = ["[disturbance]", 'set = "slip"', "[campaign.grid]"]
    lines += [f"{key} = [{', '.join(values[key](i) for i in range(n))}]"
              for key, n in lengths.items()]
    return _write(tmp_path, "grid.toml", "\n".join(lines) + "\n")


def test_grid_bomb_is_refused_from_the_lengths(tmp_path: Path, nothing_is_built: None,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(Scenario, "grid_points", lambda self: pytest.fail("listed the points"))
    monkeypatch.setattr(build, "problem", lambda scenario: pytest.fail("built a problem"))
    path = _grid_file(tmp_path, dict.fromkeys(_BOMB_KEYS, 40))
    assert path.stat().st_size < 1600
    _file_error(path, "campaign.grid", "2,560,000 points", "at most 1,000")


def test_grid_bomb_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                       nothing_is_built: None) -> None:
    path = _grid_file(tmp_path, dict.fromkeys(_BOMB_KEYS, 40))
    _cli_error(["montecarlo", str(path), "--runs", "2", "--out", str(tmp_path / "r")], capsys,
               "2,560,000 points")


def test_grid_check_builds_one_scenario_per_axis_value(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """The check is the sum of the axis lengths, not their product (10 x 10 x 10 here)."""
    built = {"problem": 0, "config": 0}
    problem, config = build.problem, build.experiment_config

    def count(name: str, function: Any) -> Any:
        def counted(scenario: Scenario) -> Any:
            built[name] += 1
            return function(scenario)
        return counted

    monkeypatch.setattr(build, "problem", count("problem", problem))
    monkeypatch.setattr(build, "experiment_config", count("config", config))
    scenario = load_scenario(_grid_file(tmp_path, {"slip_spread": 10, "pole": 10,
                                                   "horizon": 10}))
    assert len(scenario.grid_points()) == 1000
    assert built["config"] == 1 + 3 * 9
    assert built["problem"] == 10  # D from slip: one per spread


def test_grid_check_still_finds_the_bad_point(tmp_path: Path) -> None:
    path = _write(tmp_path, "g.toml", '[disturbance]\nset = "slip"\n[campaign.grid]\n'
                                      "pole = [0.5, 0.9]\nslip_spread = [0.01, 0.15, 0.2]\n")
    _file_error(path, "campaign.grid.slip_spread = 0.2", "allowed: a spread <= 0.15")


# --------------------------------------------------------------------------- echoing input


def _alias_bomb(levels: int = 9) -> str:
    """~1 KB of YAML anchors whose last list expands to 10**(levels+1) numbers."""
    names = [chr(ord("a") + i) for i in range(levels + 1)]
    parts = ["&a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    parts += [f"&{name} [{', '.join(['*' + previous] * 10)}]"
              for previous, name in zip(names, names[1:])]
    return "[" + ", ".join(parts) + "]"


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        ("run:\n  initial_error: BOMB\n", ["run.initial_error = [[1, 1", "(10 elements)"]),
        ("bomb: BOMB\n", ["unknown key bomb = [[1, 1", "(10 elements)"]),
        ("campaign:\n  grid:\n    pole: [BOMB]\n", ["campaign.grid.pole[0] = [[1, 1"]),
        ("weights:\n  q: [BOMB, 1, 1]\n", ["weights.q[0] = [[1, 1"]),
    ],
    ids=["key", "unknown-key", "grid", "weights"],
)
def test_yaml_alias_bomb_is_abbreviated(tmp_path: Path, text: str, parts: list[str]) -> None:
    path = _write(tmp_path, "bomb.yaml", text.replace("BOMB", _alias_bomb()))
    assert path.stat().st_size < 1500
    message = _file_error(path, *parts)
    assert "..." in message


def test_long_list_is_abbreviated(tmp_path: Path) -> None:
    path = _write(tmp_path, "a.toml", "[run]\ninitial_error = [" + ", ".join(["0"] * 30_000)
                  + "]\n")
    _file_error(path, "run.initial_error = [0, 0, 0", "...", "(30000 elements)",
                "has 30000 elements")


def test_long_grid_list_is_refused_from_its_length(tmp_path: Path) -> None:
    path = _write(tmp_path, "a.toml", "[campaign.grid]\npole = [" + ", ".join(["0"] * 30_000)
                  + "]\n")
    _file_error(path, "campaign.grid.pole", "30,000 elements, more than 1,000")


def test_file_past_the_size_limit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, "a.toml", "[run]\ninitial_error = [" + ", ".join(["0"] * 100_000)
                  + "]\n")
    _file_error(path, "larger than 100,000 bytes")
    _cli_error(["run", str(path), "--out", str(tmp_path / "r")], capsys, "100,000 bytes")


@pytest.mark.parametrize(
    ("name", "text", "parts"),
    [
        ("a.toml", "[robot]\n" + "k" * 50_000 + " = 1\n", ["unknown key robot.\"kkk", "..."]),
        ("a.toml", "[robot]\nwheel_radius = \"" + "x" * 50_000 + "\"\n",
         ["robot.wheel_radius = \"xxx", "(50000 characters)"]),
        ("a.toml", "[robot]\nwheel_radius = 0.05.3" + "x" * 50_000 + "\n",
         ["line 2", "wheel_radius = 0.05.3xxx", "..."]),
        ("a.yaml", "run:\n  plant: " + "y" * 50_000 + "\n", ["run.plant = \"yyy", "..."]),
        ("a.yaml", "run: &r [*r]\n", ["run = [[[[", "has the wrong type (list)"]),
        ("a.yaml", "a: &a {x: 1, y: 2}\n" + "".join(f"b{i}: {{<<: *a}}\n" for i in range(6000)),
         ["merge keys (<<)", "10,000 entries"]),
        ("a.yaml", "run:\n  seed: 2001-13-01\n", ["line 2", "seed: 2001-13-01", "month"]),
    ],
    ids=["long-key", "long-string", "long-line", "long-yaml-string", "self-reference",
         "merge-bomb", "bad-date"],
)
def test_echoed_text_is_abbreviated(tmp_path: Path, name: str, text: str,
                                    parts: list[str]) -> None:
    _file_error(_write(tmp_path, name, text), *parts)


def test_show_work_is_bounded_by_its_output() -> None:
    """An alias-bomb-like structure with 10**31 leaves, a deep chain and a cycle: by
    construction show() stops after about 80 characters (a full walk would never end)."""
    bomb: Any = [1] * 10
    for _ in range(30):
        bomb = [bomb] * 10
    deep: Any = 0
    for _ in range(100_000):
        deep = [deep]
    cycle: list[Any] = []
    cycle.append(cycle)
    for value in (bomb, deep, cycle, {"k": bomb}, (bomb,), 10**5000, "x" * 10**6,
                  np.zeros((1000, 1000))):
        for style in ("repr", "json"):
            text = show(value, style=style)  # type: ignore[arg-type]
            assert len(text) <= limits.SHOWN_CHARACTERS + 40, text


def test_show_matches_json_and_repr_for_small_values() -> None:
    for value in ([0.5, -20.0], {"a": [1, 2.5, "x"], "b": None}, True, "big", [], {}):
        assert show(value, style="json") == json.dumps(value)
    for value in ((1,), (1, 2), [True, None, "x"], {"a": 1.5}, 2.5):
        assert show(value) == repr(value)
    assert show(float("nan"), style="json") == "NaN"


# --------------------------------------------------------------------------- warnings


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        ("[weights]\nq = [1e308, 1e308, 1e308]\n", ["weights.q[0] = 1e+308", "at most 1e+09"]),
        ("[weights]\nq = [[1e308, 1e308, 0], [1e308, 1e308, 0], [0, 0, 1]]\n",
         ["weights.q[0][0] = 1e+308"]),
        ("[run]\ninitial_error = [1e308, 1e308, 1e308]\n", ["run.initial_error[0] = 1e+308"]),
        ("[disturbance]\nbox = [1e308, 0, 1e308]\n", ["disturbance.box[0]"]),
        ("[limits]\nwheel_speed = [-1e308, 1e308]\n", ["limits.wheel_speed[0]"]),
        ("[model]\nts = 1e308\n", ["model.ts"]),
        ("[reference]\nangular_rate = 1e300\n", ["reference.angular_rate"]),
    ],
    ids=["q-diagonal", "q-matrix", "initial-error", "box", "wheel-speed", "ts", "rate"],
)
def test_huge_magnitudes_warn_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      text: str, parts: list[str]) -> None:
    path = _write(tmp_path, "a.toml", text)
    _file_error(path, *parts)  # warnings are errors in there
    _cli_error(["run", str(path), "--out", str(tmp_path / "r")], capsys, *parts)


def test_huge_magnitudes_in_the_api_warn_nothing() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ParameterError, match="too large for float64"):
            TrackingProblem(q=np.full((3, 3), 1e308))
        with pytest.raises(ParameterError, match="initial_error"):
            ExperimentConfig(initial_error=(1e308, 0.0, 0.0))


# --------------------------------------------------------------------------- argparse


@pytest.mark.parametrize(
    ("argv", "parts"),
    [
        (["montecarlo", "--runs", "abc", "--out", "r"],
         ["montecarlo: argument --runs: invalid integer 'abc'", "rlmpc montecarlo --help"]),
        (["montecarlo", "--runs", "5"], ["required: --out"]),
        (["paper"], ["paper: the following arguments are required: --out"]),
        (["lap"], ["invalid choice: 'lap'", "'rlmpc --help'"]),
        ([], ["required: command"]),
        (["paper", "--out", "r", "--plant", "p" * 5000], ["invalid choice: 'ppp", "...'"]),
        (["paper", "--out", "r", "--epsilon", "tiny"], ["invalid number 'tiny'"]),
        (["paper", "--out", "r", *["extra"] * 2000], ["unrecognized arguments", "characters)"]),
    ],
    ids=["runs-abc", "no-out", "paper-no-out", "unknown-command", "no-command", "long-choice",
         "bad-number", "many-extras"],
)
def test_argparse_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      monkeypatch: pytest.MonkeyPatch, argv: list[str],
                                      parts: list[str]) -> None:
    monkeypatch.chdir(tmp_path)
    message = _cli_error(argv, capsys, *parts)
    assert "usage:" not in message
    assert list(tmp_path.iterdir()) == []


def test_argparse_error_subprocess(tmp_path: Path) -> None:
    # The rlmpc under test (this checkout's, also when another is installed).
    env = {**os.environ, "PYTHONPATH": str(Path(rlmpc.__file__).parents[1])}
    done = subprocess.run([sys.executable, "-m", "rlmpc", "montecarlo", "--runs", "abc",
                           "--out", "r"], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path, check=False, env=env)
    assert done.returncode == 2
    assert done.stderr.splitlines() == [done.stderr.strip()]
    assert done.stderr.startswith("rlmpc: error: montecarlo: argument --runs")


@pytest.mark.parametrize("argv", [["--help"], ["montecarlo", "--help"], ["paper", "-h"]])
def test_help_still_prints_and_exits_zero(capsys: pytest.CaptureFixture[str],
                                          argv: list[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0
    assert capsys.readouterr().out.startswith("usage: rlmpc")


# --------------------------------------------------------------------------- empty output path


@pytest.mark.parametrize("command", [["paper"], ["run"], ["montecarlo", "--runs", "2"],
                                     ["bench", "--quick"]])
@pytest.mark.parametrize("out", ["", "   "])
def test_empty_output_path_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      monkeypatch: pytest.MonkeyPatch, nothing_is_built: None,
                                      command: list[str], out: str) -> None:
    monkeypatch.chdir(tmp_path)
    _cli_error([*command, "--out", out], capsys, "--out", "empty output folder")
    assert list(tmp_path.iterdir()) == []


def test_empty_scenario_path_is_refused(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    _cli_error(["run", "", "--out", str(tmp_path / "r")], capsys, "empty scenario path")


# --------------------------------------------------------------------------- untyped API errors


@pytest.mark.parametrize("path", [None, 3, b"a.toml", ["a.toml"], "a\0b.toml"])
def test_load_scenario_bad_path_is_typed(path: Any) -> None:
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    _one_line(str(caught.value))


def test_load_scenario_unreadable_is_typed(tmp_path: Path) -> None:
    (tmp_path / "dir.toml").mkdir()
    _file_error(tmp_path / "dir.toml", "cannot read")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00")
    _file_error(tmp_path / "bin.yaml", "cannot read")


# --------------------------------------------------------------------------- silently accepted


@pytest.mark.parametrize("pole", ["0.9", b"0.9", bytearray(b"0.9")])
def test_pole_given_as_text_is_refused(pole: Any) -> None:
    with pytest.raises(ParameterError, match="pole must be a number, got the text"):
        LaguerreBasis(pole)


@pytest.mark.parametrize("value", ["1", b"1", "nan"])
def test_scalar_checks_refuse_text(value: Any) -> None:
    with pytest.raises(ParameterError, match="the text"):
        check_finite_scalar(value, "x")
    with pytest.raises(ParameterError, match="the text"):
        rlmpc.DifferentialDriveRobot(wheel_radius=value)


def test_scalar_checks_still_take_numbers() -> None:
    assert check_finite_scalar(np.float32(0.5), "x") == 0.5
    assert check_finite_scalar(2, "x") == 2.0


def test_orders_given_as_text_are_refused() -> None:
    with pytest.raises(ParameterError, match="orders must be a sequence of integers"):
        LaguerreBasis(orders="22")  # type: ignore[arg-type]


@pytest.mark.parametrize("controllers", ["robust_lmpc", b"lmpc"])
def test_controllers_given_as_one_name_are_refused(controllers: Any) -> None:
    with pytest.raises(ParameterError, match="sequence of names, got the text") as caught:
        CampaignSpec(paper_scenario(), runs=2, controllers=controllers)
    _one_line(str(caught.value))


@pytest.mark.parametrize("trace", ["12", (0, "1"), (0, 1.0), 5])
def test_trace_not_run_indices_is_refused(trace: Any) -> None:
    with pytest.raises(ParameterError, match="trace"):
        CampaignSpec(paper_scenario(), runs=20, trace=trace)


def test_campaign_spec_still_takes_lists() -> None:
    spec = CampaignSpec(paper_scenario(), runs=3, controllers=["lmpc"], trace=[2, 0])
    assert spec.controllers == ("lmpc",) and spec.trace == (0, 2)


# --------------------------------------------------------------------------- what held


def test_yaml_tags_execute_nothing(tmp_path: Path) -> None:
    marker = tmp_path / "made_by_yaml"
    path = _write(tmp_path, "a.yaml",
                  f"run: !!python/object/apply:os.mkdir [{json.dumps(str(marker))}]\n")
    _file_error(path, "malformed YAML", "constructor")
    assert not marker.exists()


# --------------------------------------------------------------------------- fuzz


FUZZ_EXAMPLES = int(os.environ.get("RLMPC_FUZZ_EXAMPLES", "150"))
_PATH_LIMITS = build.speed_limits(Scenario())
_SCHEMA_KEYS = {section: list(table) for section, table in Scenario().as_dict().items()}
_SCHEMA_KEYS["campaign"] = ["seed", "initial_error_low", "initial_error_high", "grid"]
_SCHEMA_KEYS.setdefault("campaign.grid", list(GRID_KEYS))
_PAPER = (Path(rlmpc.__file__).parent / "scenarios" / "paper.toml").read_text()
_EXAMPLES = [p.read_text() for p in sorted((Path(__file__).parents[1] / "examples").iterdir())]

_huge = st.sampled_from([10**400, -(10**30), 2**63, 2**64, 10**4299, 1e308, -1e308, 5e-324,
                         1e-300])
_numeric_text = st.sampled_from(["1e-5", "0.9", "nan", "inf", "1_000", "0x10", "[1, 2]"])
_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(-3, 600), _huge,
    st.floats(allow_nan=True, allow_infinity=True), st.floats(0, 1),
    st.text(max_size=20), _numeric_text,
    st.sampled_from(["linear", "nonlinear", "box", "slip", "euler", "zoh", "uniform"]),
)


def _deep(depth: int, leaf: Any) -> Any:
    for _ in range(depth):
        leaf = [leaf]
    return leaf


_values = st.recursive(
    _scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5),
        st.dictionaries(st.sampled_from(sorted({k for ks in _SCHEMA_KEYS.values() for k in ks}))
                        | st.text(max_size=8), inner, max_size=4),
    ),
    max_leaves=12,
) | st.builds(_deep, st.integers(0, 80), _scalars)


@st.composite
def _scenario_data(draw: st.DrawFn) -> dict[str, Any]:
    sections = draw(st.lists(st.sampled_from([*_SCHEMA_KEYS, "robots", "grid"]), max_size=6,
                             unique=True))
    data: dict[str, Any] = {}
    for section in sections:
        known = _SCHEMA_KEYS.get(section, ["x"])
        keys = draw(st.lists(st.sampled_from(known) | st.text(min_size=1, max_size=6),
                             max_size=5, unique=True))
        table = {key: draw(_values) for key in keys}
        if section == "campaign.grid":
            if not isinstance(data.get("campaign"), dict):
                data["campaign"] = {}
            data["campaign"]["grid"] = table
        else:
            data[section] = table if draw(st.integers(0, 9)) else draw(_values)
    return data


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(
            value) else repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(v)}"
                               for k, v in value.items()) + "}"
    return json.dumps("" if value is None else str(value))


def _to_toml(data: dict[str, Any]) -> str:
    lines = []
    for section, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{json.dumps(section)}]")
            lines += [f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in table.items()]
        else:
            lines.insert(0, f"{json.dumps(section)} = {_toml_value(table)}")
    return "\n".join(lines) + "\n"


@st.composite
def _mutated(draw: st.DrawFn) -> str:
    text = draw(st.sampled_from([_PAPER, *_EXAMPLES]))
    for _ in range(draw(st.integers(1, 6))):
        at = draw(st.integers(0, len(text)))
        kind = draw(st.integers(0, 3))
        if kind == 0:
            text = text[:at] + text[at + draw(st.integers(1, 20)):]
        elif kind == 1:
            insert = draw(st.sampled_from(["[", "]", "{", "\"", "'", "\n", "=", ",", "#", "1e999",
                                           "9" * 400, "[" * 60, "- ", ": ", "&a ", "*a", "<<: "])
                          | st.text(max_size=5))
            text = text[:at] + insert + text[at:]
        elif kind == 2:
            text = text.replace("0.", draw(st.sampled_from(["1e308", "-0.", "\"0.", "10**"])), 1)
        else:
            lines = text.splitlines()
            if lines:
                line = draw(st.sampled_from(lines))
                text += "\n" + line * draw(st.integers(1, 3))
    return text


_PAPER_VALUES = Scenario().as_dict()
_edge_floats = st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.15, 0.999, 1e-12, 1e-13, 1e4, 1e4 + 1,
                                1e5, 1e9, 1e10, 1e308, float("inf"), float("nan")])
_near_floats = st.floats(-1e3, 1e3) | st.floats(0, 1) | _edge_floats


_FACTORS = st.sampled_from([1.0, 1.0, 0.5, 2.0, 0.1, 10.0, 100.0, 0.0, -1.0])


def _like(value: Any) -> st.SearchStrategy[Any]:
    """Values of the type and shape of a paper value: mostly the value scaled by a factor
    (valid, or inconsistent with the other keys), sometimes at the limits or wild."""
    if isinstance(value, bool):
        near: st.SearchStrategy[Any] = st.booleans()
    elif isinstance(value, int):
        near = _FACTORS.map(lambda f: int(value * f)) | st.sampled_from([2_000_000, 2_000_001])
    elif isinstance(value, float):
        near = _FACTORS.map(lambda f: value * f) | _near_floats
    elif isinstance(value, str):
        near = st.sampled_from(["linear", "nonlinear", "box", "slip", "euler", "zoh",
                                "uniform", "vertex"])
    elif isinstance(value, list):
        size = len(value)
        near = st.tuples(*(_like(v) for v in value)).map(list) | st.lists(
            _like(value[0]) if value else _scalars, min_size=max(size - 1, 0),
            max_size=size + 1)
    else:
        near = _scalars
    return st.integers(0, 9).flatmap(lambda i: near if i < 8 else _scalars)


@st.composite
def _typed_data(draw: st.DrawFn) -> dict[str, Any]:
    data: dict[str, Any] = {}
    for section, table in _PAPER_VALUES.items():
        keys = draw(st.lists(st.sampled_from(sorted(table)), max_size=3, unique=True))
        if keys:
            data[section] = {key: draw(_like(table[key])) for key in keys}
    if draw(st.booleans()):
        grid = {key: draw(st.lists(_like({"horizon": 15}.get(key, 0.5)), min_size=1,
                                   max_size=12))
                for key in draw(st.lists(st.sampled_from(GRID_KEYS), max_size=4, unique=True))}
        data.setdefault("campaign", {})["grid"] = grid
    if draw(st.booleans()):
        low = draw(st.lists(_near_floats, min_size=3, max_size=3))
        data.setdefault("campaign", {}).update(
            initial_error_low=low, initial_error_high=[v + draw(st.floats(-1, 1)) for v in low])
    return data


@settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize="CI" in os.environ,
          suppress_health_check=list(HealthCheck))
@given(st.one_of(
    st.tuples(st.sampled_from([".toml", ".yaml"]), _typed_data().map(lambda d: ("data", d))),
    st.tuples(st.sampled_from([".toml", ".yaml"]), _scenario_data().map(lambda d: ("data", d))),
    st.tuples(st.sampled_from([".toml", ".yaml", ".yml"]), _mutated().map(lambda t: ("text", t))),
))
def test_fuzz_load_scenario(tmp_path_factory: pytest.TempPathFactory,
                            case: tuple[str, tuple[str, Any]]) -> None:
    """load_scenario returns a Scenario or raises a one-line bounded ScenarioError: nothing
    else (no other exception, no warning) whatever the file holds."""
    import yaml

    suffix, (kind, content) = case
    if kind == "data":
        text = _to_toml(content) if suffix == ".toml" else yaml.safe_dump(content)
    else:
        text = content
    path = tmp_path_factory.mktemp("fuzz") / f"s{suffix}"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            scenario = load_scenario(path)
        except ScenarioError as e:
            _one_line(str(e), str(path))
            kinds = ("inconsistent", "malformed", "unknown key", "wrong type", "out of range",
                     "elements", "cannot read", "must hold tables", "choice", "grid", "spread")
            event("refused: " + next((k for k in kinds if k in str(e)), "other"))
        else:
            assert isinstance(scenario, Scenario)
            event("accepted")


# --------------------------------------------------------------------------- path files


_PATH_TEXTS = ["x,y\n0,0\n2,0.5\n4,0\n6,1\n", "t,x,y,theta\n0,0,0,0\n1,0.3,0,0\n2,0.6,0,0\n",
               "0,0\n1,0\n1,1\n0,1\n"]
_PATH_INSERTS = st.sampled_from(["\0", "\"", ",", "\n", "\r", "#", "nan", "inf", "1e308", "-1e308",
                                 "1" * 200, "x", "\ufeff", "\u2028", "\x0c", ";", "1e4",
                                 "9" * 400, ",,,,", "\"\n\"", "0,0\n" * 30])


@st.composite
def _path_bytes(draw: st.DrawFn) -> bytes:
    """A path file: a valid CSV mutated (cuts, inserts, repeated lines), or random bytes."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=200))
    text = draw(st.sampled_from(_PATH_TEXTS))
    for _ in range(draw(st.integers(0, 6))):
        at = draw(st.integers(0, len(text)))
        kind = draw(st.integers(0, 2))
        if kind == 0:
            text = text[:at] + text[at + draw(st.integers(1, 10)):]
        elif kind == 1:
            text = text[:at] + draw(_PATH_INSERTS | st.text(max_size=4)) + text[at:]
        else:
            text = text * draw(st.integers(1, 3))
    return text.encode("utf-8", errors="surrogatepass")


@settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize="CI" in os.environ,
          suppress_health_check=list(HealthCheck))
@given(_path_bytes(), st.booleans())
def test_fuzz_path_files(tmp_path_factory: pytest.TempPathFactory, content: bytes,
                         closed: bool) -> None:
    """trajectory_from_csv returns a Trajectory or raises a one-line PathError that starts
    with the file's name: nothing else (no other exception, no warning), whatever it holds."""
    path = tmp_path_factory.mktemp("path") / "p.csv"
    path.write_bytes(content)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            trajectory = trajectory_from_csv(path, 0.2, _PATH_LIMITS, closed)
        except PathError as e:
            message = _one_line(str(e), str(path))
            assert message.startswith(f"{path}: "), message
            event("refused")
        else:
            assert isinstance(trajectory, Trajectory)
            event("accepted")


_T0 = 100.0  # s: the fuzzed tracker's clock starts here
_STAMP_EDGES = [math.nan, math.inf, -math.inf, 1.7e308, -1.7e308, _T0 + 1e6, -1e6,
                limits.MAX_STAMP, limits.MAX_STAMP * 1.5, "100.0", None, [1.0], True]


def _offset_or_edge(low: float, high: float) -> st.SearchStrategy[tuple[str, Any]]:
    """Mostly ("offset", a float in [low, high]), one in five ("edge", a hostile value)."""
    offset = st.floats(low, high).map(lambda v: ("offset", v))
    return st.one_of(offset, offset, offset, offset,
                     st.sampled_from(_STAMP_EDGES).map(lambda v: ("edge", v)))


@settings(max_examples=max(20, FUZZ_EXAMPLES // 3), deadline=None,
          derandomize="CI" in os.environ, suppress_health_check=list(HealthCheck),
          phases=[p for p in settings.default.phases if p.name != "explain"])
@given(st.lists(st.tuples(
    st.sampled_from(["control"] * 6 + ["stale", "offer"]),
    st.one_of(st.integers(-2, 3), st.sampled_from(["nan", "text", "short", "huge"])),
    _offset_or_edge(-0.3, 1.0),  # the stamp: the clock's advance, or an edge
    st.one_of(st.none(), _offset_or_edge(-0.5, 1.5), _offset_or_edge(0.0, 0.1)),  # now
    st.sampled_from(["timed", "late", "untimed", "bad_times", "text", "few"]),
), min_size=1, max_size=40))
def test_fuzz_path_tracker(calls: list[tuple[str, Any, tuple[str, Any],
                                             tuple[str, Any] | None, str]]) -> None:
    """PathTracker under random stamps, poses, clocks and paths: every call returns None, a
    command that is finite and within the wheel limits, or raises a ParameterError (a
    refused stamp or path among them); and the watchdog still answers afterwards.

    Stamps mostly advance a running clock (by -0.3 to 1 s, so some go back, skip samples
    or lead the clock by more than the 1 s tolerance); poses lie near the path's sample
    of the clock (a few samples either side); edges are non-finite, huge, text or typed
    wrongly."""
    from rlmpc.ros.tracker import PathPoses, PathTracker, TrackerCommand

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "examples"
                             / "figure_eight.toml")
    tracker = PathTracker(scenario)
    lap = tracker.problem.model.reference
    ts = tracker.ts
    low, high = tracker.problem.wheel_speed_bounds
    clock = _T0

    def pose(drawn: Any, at: float) -> Any:
        if isinstance(drawn, int):
            k = int(np.clip(round((at - _T0) / ts) + drawn, 0, lap.steps))
            return lap.poses[k] + 0.01
        return {"nan": [math.nan, 0.0, 0.0], "text": "pose", "short": [0.0, 0.0],
                "huge": [1e300, 0.0, 0.0]}[drawn]

    def path(kind: str, at: float) -> Any:
        poses = lap.poses[:61]
        times = {"timed": _T0 + ts * np.arange(61), "late": at + 1.0 + ts * np.arange(61),
                 "bad_times": np.full(61, math.nan)}
        if kind in times:
            return PathPoses(poses, times[kind])
        return {"untimed": lambda: PathPoses(poses), "text": lambda: PathPoses("path"),
                "few": lambda: PathPoses(poses[:1])}[kind]()

    outcomes = []
    # a timed path from the clock's start, so that most sequences track for a while
    for action, where, advance, lead, kind in [("offer", 0, ("offset", 0.0), None, "timed"),
                                               *calls]:
        stamp: Any = advance[1]
        if advance[0] == "offset":
            stamp = clock + advance[1]
            clock = max(clock, stamp)
        now = None if lead is None else clock + lead[1] if lead[0] == "offset" else lead[1]
        at = stamp if isinstance(stamp, float) and abs(stamp) < 1e9 else clock
        try:
            if action == "control":
                result = tracker.control(pose(where, at), stamp, now=now)
            elif action == "stale":
                result = tracker.stale(clock if now is None else now,
                                       None if where in (0, 1) else stamp)
            else:
                prepared = tracker.prepare(path(kind, clock))
                result = tracker.offer(prepared, None if where == "short" else pose(where, at),
                                       stamp)
        except ParameterError as e:
            assert "\n" not in str(e) and len(str(e)) <= MAX_MESSAGE, str(e)
            outcomes.append("refused")
            continue
        if isinstance(result, TrackerCommand):
            w = result.wheel_speeds
            assert w.shape == (2,) and np.isfinite(w).all(), result
            assert np.all(w >= low - 1e-9) and np.all(w <= high + 1e-9), result
            assert math.isfinite(result.speed) and math.isfinite(result.turn_rate)
            outcomes.append(result.state.value)
        else:
            assert result is None or isinstance(result, str), result
            outcomes.append("none" if result is None else "offered")
    tracking = outcomes.count("tracking")
    event("tracking commands: " + ("0" if not tracking else "1-9" if tracking < 10 else "10+"))
    # the watchdog answers whatever happened: long after every stamp near the clock the
    # robot is stopped (odometry old, or believed from a stamp far ahead of the clock)
    # (by the stop ramp: within 20 calls a sample apart from any wheel speed in +-20 rad/s)
    for j in range(20):
        stopped = tracker.stale(clock + 60.0 + j * tracker.ts)
        assert isinstance(stopped, TrackerCommand), outcomes
    np.testing.assert_array_equal(stopped.wheel_speeds, np.zeros(2))
