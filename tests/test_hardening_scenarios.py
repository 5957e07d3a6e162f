"""Scenario files refused in one line before any expensive work: ranges that mean something
physically (the nonlinear tube's region, the re-design resolution), a run's memory and a
design's size estimated first, keys that nothing would read; and progress on long work."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from rlmpc import limits
from rlmpc.errors import ParameterError, ScenarioError
from rlmpc.studies import build
from rlmpc.studies.experiment import ExperimentConfig, design_certified_tube
from rlmpc.studies.messages import ScenarioRuleError
from rlmpc.studies.scenario import Scenario, load_scenario, to_toml

ROOT = Path(__file__).resolve().parents[1]
CERTIFIED = ROOT / "examples" / "certified_nonlinear.toml"


def _refusal(tmp_path: Path, text: str, seconds: float = 5.0) -> str:
    """load_scenario's one-line refusal of ``text``, within ``seconds``."""
    path = tmp_path / "s.toml"
    path.write_text(text)
    start = time.perf_counter()
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert time.perf_counter() - start < seconds
    message = str(caught.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    return message


def _nonlinear(region: str) -> str:
    """The shipped certified circle with another tube.region."""
    text = CERTIFIED.read_text()
    shipped = "region = {error = [0.01, 0.01, 0.05], input = 0.2}"
    assert shipped in text
    return text.replace(shipped, f"region = {region}")


# --- 1. the nonlinear tube's region: at least a micrometre, named by its key ---------------


@pytest.mark.parametrize(("region", "key", "value"), [
    ("{error = [1e-300, 0.01, 0.05], input = 0.2}", "tube.region.error[0]", "1e-300"),
    ("{error = [0.01, 1e-12, 0.05], input = 0.2}", "tube.region.error[1]", "1e-12"),
    ("{error = [0.01, 0.01, 5e-7], input = 0.2}", "tube.region.error[2]", "5e-07"),
    ("{error = [0.01, 0.01, 0.05], input = 1e-300}", "tube.region.input", "1e-300"),
])
def test_a_region_below_a_micrometre_is_refused_by_its_key(tmp_path: Path, region: str,
                                                           key: str, value: str) -> None:
    message = _refusal(tmp_path, _nonlinear(region))
    assert f"{key} = {value} is out of range" in message
    assert f">= {limits.MIN_TUBE_REGION:g}" in message


def test_the_region_bound_is_published_and_the_shipped_regions_pass_it() -> None:
    from rlmpc.studies.schema import scenario_json_schema

    region = scenario_json_schema()["$defs"]["RegionTable"]["properties"]
    assert region["error"]["items"]["minimum"] == limits.MIN_TUBE_REGION
    assert region["input"]["minimum"] == limits.MIN_TUBE_REGION
    assert "1e-6" in region["error"]["description"]
    for name in ("certified_nonlinear.toml", "certified_nonlinear_eight.toml"):
        scenario = load_scenario(ROOT / "examples" / name)
        assert min(scenario.tube_region) >= limits.MIN_TUBE_REGION


# --- 2. the re-design resolution --------------------------------------------------------


@pytest.mark.parametrize("step", ["5e-324", "1e-300", "9.9e-05"])
def test_a_redesign_step_finer_than_the_estimator_resolves_is_refused(tmp_path: Path,
                                                                      step: str) -> None:
    message = _refusal(tmp_path, f"[estimation]\nslip = true\nredesign_step = {step}\n")
    assert f"estimation.redesign_step = {step} is out of range" in message
    assert "[0.0001, 0.5]" in message


def test_the_smallest_redesign_step_loads(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(f"[estimation]\nslip = true\nredesign_step = {limits.MIN_REDESIGN_STEP}\n")
    assert load_scenario(path).redesign_step == limits.MIN_REDESIGN_STEP


# --- 3. a run's memory, estimated before anything is allocated ---------------------------


@pytest.mark.parametrize("steps", [2_000_000, limits.MAX_RUN_STEPS + 1])
def test_a_run_past_its_byte_budget_is_refused_with_the_estimate(tmp_path: Path,
                                                                 steps: int) -> None:
    message = _refusal(tmp_path, f"[run]\nsteps = {steps}\n", seconds=2.0)
    assert f"run.steps = {steps} is out of range" in message
    assert limits.format_bytes(limits.run_bytes(steps)) in message
    assert "rlmpc.limits.MAX_RUN_BYTES" in message
    assert f"at most {limits.MAX_RUN_STEPS:,}" in message


def test_the_schema_maximum_of_steps_fits_the_budget() -> None:
    """The file's maximum is a run the budget holds (measured: 32,000 steps of the slipping
    robot with estimation peak at 3.0 kB a step, below RUN_BYTES_PER_STEP)."""
    from rlmpc.studies.schema import scenario_json_schema

    steps = scenario_json_schema()["$defs"]["RunTable"]["properties"]["steps"]
    assert steps["maximum"] == limits.MAX_RUN_STEPS
    assert limits.run_bytes(limits.MAX_RUN_STEPS) <= limits.MAX_RUN_BYTES
    assert limits.run_bytes(limits.MAX_RUN_STEPS + 1_000) > limits.run_bytes(
        limits.MAX_RUN_STEPS)


def test_the_python_api_refuses_a_run_past_the_budget() -> None:
    with pytest.raises(ParameterError) as caught:
        ExperimentConfig(steps=limits.MAX_RUN_STEPS + 1)
    message = str(caught.value)
    assert "MAX_RUN_BYTES" in message and limits.format_bytes(
        limits.run_bytes(limits.MAX_RUN_STEPS + 1)) in message
    assert ExperimentConfig(steps=limits.MAX_RUN_STEPS).steps == limits.MAX_RUN_STEPS


# --- 4. [tube] keys are read, or refused -------------------------------------------------


def test_a_region_with_the_linear_tube_is_refused_by_its_rule(tmp_path: Path) -> None:
    for text in ("[tube]\nregion = {input = 0.1}\n",
                 '[tube]\nmodel = "linear"\nregion = {error = [0.01, 0.01, 0.05]}\n'):
        path = tmp_path / "s.toml"
        path.write_text(text)
        with pytest.raises(ScenarioRuleError) as caught:
            load_scenario(path)
        assert caught.value.rule == "tube_region"
        message = str(caught.value)
        assert "tube.region = {" in message and 'tube.model = "nonlinear"' in message
        assert "leave tube.region out" in message and "\n" not in message


def test_a_linear_scenario_round_trips_without_a_region(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(to_toml(Scenario()))
    assert "region" not in path.read_text()
    assert load_scenario(path) == Scenario()
    nonlinear = load_scenario(CERTIFIED)
    path.write_text(to_toml(nonlinear))
    assert load_scenario(path) == nonlinear


def test_the_circle_nonlinear_tube_is_designed_for_the_files_epsilon() -> None:
    scenario = load_scenario(CERTIFIED)
    problem = build.problem(scenario)
    tubes = {epsilon: design_certified_tube(
        problem, ExperimentConfig(**{**_config(scenario), "epsilon": epsilon}))
        for epsilon in (1e-5, 1e-3)}
    for epsilon, tube in tubes.items():
        assert tube.tightening.rpi.epsilon == epsilon
        assert tube.tightening.rpi.epsilon_bound <= epsilon
    coarse, fine = tubes[1e-3].z.halfwidths(), tubes[1e-5].z.halfwidths()
    assert not np.allclose(coarse, fine, rtol=1e-9, atol=0.0)


def _config(scenario: Scenario) -> dict[str, object]:
    config = build.experiment_config(scenario)
    return {name: getattr(config, name) for name in config.__dataclass_fields__}


def test_the_documented_region_defaults_are_the_certified_ones(tmp_path: Path) -> None:
    from rlmpc.studies.experiment import DEFAULT_TUBE_REGION
    from rlmpc.studies.schema import scenario_json_schema

    node = scenario_json_schema()["$defs"]["RegionTable"]["properties"]
    region = {key: fragment["default"] for key, fragment in node.items()}
    path = tmp_path / "s.toml"
    path.write_text(f'[tube]\nmodel = "nonlinear"\nregion = {{error = {region["error"]}, '
                    f'input = {region["input"]}}}\n')
    assert load_scenario(path).tube_region == DEFAULT_TUBE_REGION


@pytest.mark.parametrize(("text", "steps"), [
    ("[reference]\nangular_rate = 1e-5\n", "one lap of the circle) = 3,141,593"),
    ('[reference]\nkind = "figure_eight"\nlaps = 1000\n', "the whole trajectory) = 300,000"),
])
def test_a_default_run_past_the_budget_is_refused_before_it_starts(tmp_path: Path, text: str,
                                                                   steps: str) -> None:
    """Without run.steps the run is the circle's lap or the whole trajectory: its size is
    estimated from the reference's length, before any controller is built."""
    message = _refusal(tmp_path, text)
    assert f"run.steps (left out: {steps}" in message
    assert "rlmpc.limits.MAX_RUN_BYTES" in message and "set run.steps to at most" in message
    most = int(message.split("set run.steps to at most ")[1].split(", or")[0].replace(",", ""))
    assert 0 < most <= limits.MAX_RUN_STEPS
    path = tmp_path / "s.toml"
    path.write_text(text + f"[run]\nsteps = {most}\n")
    assert load_scenario(path).steps == most  # the advice loads


# --- 5. a nonlinear tube's design: its size estimated from the keys ----------------------


@pytest.mark.parametrize(("laguerre", "key", "entries"), [
    ("horizon = 500", "laguerre.horizon = 500 with laguerre.orders = [2, 2]", 35_042),
    ("horizon = 60\norders = [30, 30]", "laguerre.horizon = 60 with laguerre.orders = [30, 30]",
     38_178),
    ("horizon = 15\n[campaign.grid]\nhorizon = [15, 20, 500]",
     "campaign.grid.horizon = 500 with laguerre.orders = [2, 2]", 35_042),
])
def test_a_nonlinear_design_past_its_size_is_refused_before_it_starts(
        tmp_path: Path, laguerre: str, key: str, entries: int) -> None:
    """Robust LMPC on the circle's certified tube computes the invariant feasible set of its
    QP: the size of its linear programs comes from the horizon and the orders alone (the
    horizon of 500 ran for minutes, printing nothing)."""
    message = _refusal(tmp_path, CERTIFIED.read_text() + f"\n[laguerre]\n{laguerre}\n")
    assert message.split(": ", 1)[1].startswith(key), message
    assert f"at least {entries:,} entries" in message
    assert f"more than {limits.MAX_FEASIBLE_SET_ENTRIES:,}" in message
    assert "rlmpc.limits.MAX_FEASIBLE_SET_ENTRIES" in message
    assert entries == limits.feasible_set_entries(5 * int(key.split(" = ")[1].split()[0]),
                                                  sum(map(int, key.split("[")[1][:-1].split(
                                                      ", "))))


def test_the_advised_horizon_fits_and_one_more_does_not(tmp_path: Path) -> None:
    message = _refusal(tmp_path, CERTIFIED.read_text() + "\n[laguerre]\nhorizon = 60\n"
                                                          "orders = [30, 30]\n")
    longest = int(message.split("a horizon of at most ")[1].split()[0])
    assert limits.feasible_set_entries(5 * longest, 60) <= limits.MAX_FEASIBLE_SET_ENTRIES
    assert limits.feasible_set_entries(5 * (longest + 1), 60) > limits.MAX_FEASIBLE_SET_ENTRIES
    path = tmp_path / "fits.toml"
    path.write_text(CERTIFIED.read_text() + f"\n[laguerre]\nhorizon = {longest}\n"
                                            "orders = [30, 30]\n")
    assert load_scenario(path).horizon == longest


def test_the_linear_tube_takes_any_horizon(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text("[laguerre]\nhorizon = 500\n[run]\nsteps = 5\n")
    assert load_scenario(path).horizon == 500


# --- 5, 6. progress bars: on stderr, when asked or on a terminal, never otherwise ---------


@pytest.fixture
def immediate(monkeypatch: pytest.MonkeyPatch) -> None:
    """Bars shown at once (by default only after a second of work)."""
    from rlmpc.studies import progress

    monkeypatch.setattr(progress, "DELAY", 0.0)


GRID = '[reference]\nkind = "random"\n[campaign.grid]\npath_seed = [0, 1, 2]\n'


@pytest.mark.usefixtures("immediate")
@pytest.mark.parametrize(("progress", "shown"), [(True, True), (False, False), (None, False)])
def test_load_scenario_shows_the_designs_of_a_grid_when_asked(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], progress: bool | None,
        shown: bool) -> None:
    """None: a bar only when stderr is a terminal (pytest's capture is not one)."""
    path = tmp_path / "s.toml"
    path.write_text(GRID)
    scenario = load_scenario(path, progress=progress)
    assert [values for _, values in scenario.grid] == [(0, 1, 2)]
    out, err = capsys.readouterr()
    assert out == ""
    if shown:
        assert "checking the scenario" in err and "/3 [" in err
    else:
        assert err == ""


def test_progress_on_a_terminal_by_default(monkeypatch: pytest.MonkeyPatch) -> None:
    from rlmpc.studies.progress import wants_progress

    class Terminal:
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr("sys.stderr", Terminal())
    assert wants_progress(None) is True and wants_progress(False) is False


@pytest.mark.parametrize("bad", ["yes", 1, 0.0, [True]])
def test_a_bad_progress_argument_is_refused_before_any_work(tmp_path: Path, bad: object) -> None:
    from rlmpc.studies import certified
    from rlmpc.studies.experiment import run_experiment

    missing = tmp_path / "missing.toml"
    for call in (lambda: load_scenario(missing, progress=bad),  # type: ignore[arg-type]
                 lambda: run_experiment(design_progress=bad),  # type: ignore[arg-type]
                 lambda: certified.campaign(1, 1, progress=bad),  # type: ignore[arg-type]
                 lambda: certified.eight_campaign(1, 1, progress=bad)):  # type: ignore[arg-type]
        start = time.perf_counter()
        with pytest.raises(ParameterError, match="progress must be True, False or None"):
            call()
        assert time.perf_counter() - start < 0.5


@pytest.mark.parametrize(("arguments", "words"), [
    ({"runs": 0}, "runs must be an integer >= 1"),
    ({"runs": limits.MAX_RUNS + 1}, "runs must be an integer in [1, 1,000,000]"),
    ({"steps": 2.5}, "steps must be an integer >= 1"),
    ({"seed": -1}, "seed must be an integer in [0, 2**64 - 1]"),
])
def test_a_certified_campaign_checks_its_arguments_first(arguments: dict[str, object],
                                                        words: str) -> None:
    from rlmpc.studies import certified

    start = time.perf_counter()
    with pytest.raises(ParameterError) as caught:
        certified.campaign(**arguments)  # type: ignore[arg-type]
    assert words in str(caught.value) and time.perf_counter() - start < 0.5


@pytest.mark.usefixtures("immediate")
def test_a_run_shows_its_designs_and_a_certified_campaign_its_runs(
        capsys: pytest.CaptureFixture[str]) -> None:
    from rlmpc.studies import certified
    from rlmpc.studies.experiment import run_experiment

    result = run_experiment(ExperimentConfig(steps=2), design_progress=True)
    assert set(result.results) == {"lmpc", "robust_lmpc", "mpc", "tube_mpc"}
    err = capsys.readouterr().err
    assert "designing the controllers" in err and "/4 [" in err
    run_experiment(ExperimentConfig(steps=2), design_progress=False)
    assert capsys.readouterr().err == ""
    counts = certified.campaign(2, 3, progress=True)
    assert {mode: (c.runs, c.steps) for mode, c in counts.items()} == {
        "bang_bang": (2, 6), "greedy": (2, 6), "random_search": (2, 6)}
    err = capsys.readouterr().err
    assert "certified campaign" in err and "/6 [" in err and "run/s" in err


# --- on the command line: one whole line, exit 2, nothing written ------------------------


@pytest.mark.parametrize("text", [
    '[tube]\nmodel = "nonlinear"\nregion = {error = [1e-300, 0.01, 0.05]}\n',
    "[estimation]\nslip = true\nredesign_step = 5e-324\n",
    "[run]\nsteps = 2000000\n",
    "[tube]\nregion = {input = 0.1}\n",
    '[tube]\nmodel = "nonlinear"\n[laguerre]\nhorizon = 500\n',
    '[tube]\nmodel = "nonlinear"\n[laguerre]\nhorizon = 60\norders = [30, 30]\n',
], ids=["region", "redesign-step", "steps", "region-linear", "horizon", "orders"])
def test_rlmpc_run_refuses_in_one_whole_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             text: str) -> None:
    from rlmpc.cli import main

    path = tmp_path / "s.toml"
    path.write_text(text)
    start = time.perf_counter()
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert time.perf_counter() - start < 5.0
    captured = capsys.readouterr()
    line = captured.err.strip()
    assert captured.out == "" and line.startswith("rlmpc: error: ") and "\n" not in line
    assert "characters)" not in line  # whole, not abbreviated
    assert not (tmp_path / "out").exists()
