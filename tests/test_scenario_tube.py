"""The [tube] model and region keys: read, checked, and carried into the run's summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rlmpc.cli import main
from rlmpc.control.nonlinear_tube import CERTIFIED_REGION
from rlmpc.errors import ScenarioError
from rlmpc.studies import build
from rlmpc.studies.scenario import load_scenario, to_toml

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "certified_nonlinear.toml"
EIGHT = EXAMPLE.with_name("certified_nonlinear_eight.toml")


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_the_default_is_the_linear_tube_and_the_region_the_certified_one(tmp_path: Path) -> None:
    scenario = load_scenario(_write(tmp_path, "[run]\nsteps = 5\n"))
    assert scenario.tube_model == "linear"
    region = build.experiment_config(scenario).region()
    assert np.array_equal(region.error_upper, CERTIFIED_REGION[1])
    assert np.array_equal(region.error_lower, CERTIFIED_REGION[0])
    assert np.array_equal(region.input_upper, CERTIFIED_REGION[3])
    assert np.array_equal(region.input_lower, CERTIFIED_REGION[2])


def test_the_keys_reach_the_experiment_and_round_trip(tmp_path: Path) -> None:
    text = ("[model]\ndiscretisation = \"zoh\"\n[tube]\nmodel = \"nonlinear\"\n"
            "[tube.region]\nerror = [0.008, 0.009, 0.04]\ninput = 0.15\n")
    scenario = load_scenario(_write(tmp_path, text))
    config = build.experiment_config(scenario)
    assert config.tube_model == "nonlinear"
    assert config.tube_region == (0.008, 0.009, 0.04, 0.15)
    region = config.region()
    assert np.array_equal(region.error_lower, [-0.008, -0.009, -0.04])
    assert np.array_equal(region.input_upper, [0.15, 0.15])
    again = tmp_path / "again.toml"
    again.write_text(to_toml(scenario))
    assert load_scenario(again) == scenario
    # a region table may give one of its two keys; the other keeps its default
    partial = load_scenario(_write(tmp_path, "[tube]\nmodel = \"nonlinear\"\n"
                                             "region = {input = 0.1}\n"))
    assert partial.tube_region == (*CERTIFIED_REGION[1], 0.1)


@pytest.mark.parametrize(("text", "words"), [
    ('model = "quadratic"', ['tube.model = "quadratic"', "linear", "nonlinear"]),
    ("model = 1", ["tube.model = 1", "wrong type"]),
    ("region = {error = [nan, 0.01, 0.05]}", ["tube.region.error[0]", "out of range"]),
    ("region = {error = [-0.01, 0.01, 0.05]}", ["tube.region.error[0] = -0.01", ">= 1e-06"]),
    ("region = {error = [0.01, 0.01]}", ["tube.region.error", "2 elements"]),
    ("region = {input = 1e300}", ["tube.region.input = 1e+300", "out of range"]),
    ("region = {input = 0}", ["tube.region.input = 0", "out of range"]),
    ("region = {input = inf}", ["tube.region.input", "out of range"]),
    ("region = {inputs = 0.1}", ["tube.region", "unknown key inputs"]),
    ("region = [0.01, 0.01, 0.05, 0.2]", ["tube.region", "wrong type", "a table with error"]),
    ('model = "nonlinear"\nregion = {error = [0.6, 0.01, 0.05]}',
     ["tube.region", "no room", "e_x (upper)"]),
    ('model = "nonlinear"\nregion = {input = 40.0}', ["tube.region", "no room", "u_"]),
])
def test_bad_tube_keys_are_one_line_errors(tmp_path: Path, text: str,
                                           words: list[str]) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, f"[tube]\n{text}\n"))
    message = str(info.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message


@pytest.mark.parametrize(("text", "word"), [
    ("[limits]\nwheel_acceleration = 20.0\n", "limits.wheel_acceleration"),
    ("[estimation]\nslip = true\n", "estimation.slip"),
])
def test_the_nonlinear_tube_refuses_what_it_is_not_certified_for(tmp_path: Path, text: str,
                                                                  word: str) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, f'[tube]\nmodel = "nonlinear"\n{text}'))
    message = str(info.value)
    assert "\n" not in message and 'tube.model = "nonlinear"' in message and word in message


def test_the_example_runs_certified_on_the_robot(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res"
    assert main(["run", str(EXAMPLE), "--out", str(out)]) == 0
    tube = json.loads((out / "summary.json").read_text())["tube"]
    assert tube["certified_on"] == "nonlinear"
    assert tube["invariant"] is True and tube["fixed_point_certificate"]["max_violation"] < 0.0
    assert tube["region"]["error_upper"] == list(CERTIFIED_REGION[1])
    assert tube["tightened_error_bounds"] == list(CERTIFIED_REGION[1])
    assert len(tube["remainder_halfwidths"]) == 3 and tube["remainder_halfwidths"][0] > 0.0
    terminal = tube["terminal_set"]
    assert terminal["rows"] >= 6 and terminal["invariance_max_violation"] <= 1e-9
    invariant = tube["invariant_feasible_set"]
    assert invariant["rows"] >= 4 and invariant["witness_residual"] <= 1e-12
    assert "certified on the slipping robot" in capsys.readouterr().out


def test_the_eight_example_runs_certified_on_the_robot_with_its_terminal_set(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """examples/certified_nonlinear_eight.toml (a short run of it): the envelope tube, O's
    rows and certificate in summary.json, and robust LMPC never leaves its tube."""
    text = EIGHT.read_text().replace("[run]\n", "[run]\nsteps = 120\n")
    out = tmp_path / "res"
    assert main(["run", str(_write(tmp_path, text)), "--out", str(out)]) == 0
    content = json.loads((out / "summary.json").read_text())
    tube = content["tube"]
    assert tube["certified_on"] == "nonlinear"
    assert tube["fixed_point_certificate"]["max_violation"] <= 0.0
    assert tube["fixed_point_certificate"]["vertex_margin"] <= 0.0
    assert tube["region"]["error_upper"] == [0.0005, 0.0005, 0.001]
    assert tube["tightened_error_bounds"] == [0.0005, 0.0005, 0.001]
    assert len(tube["remainder_halfwidths"]) == 3 and tube["remainder_halfwidths"][1] > 0.0
    terminal = tube["terminal_set"]
    assert terminal["certified"] is True and terminal["invariance_certificate"] < 0.0
    assert terminal["rows"] == len(terminal["normals"]) == len(terminal["offsets"])
    assert set(tube["envelope"]) == {"speed", "turn_rate"}
    assert "certified on the slipping robot" in capsys.readouterr().out
    robust = content["controllers"]["robust_lmpc"]
    assert (robust["tube_exits"], robust["violations"], robust["qp_failures"],
            robust["fallbacks"]) == (0, 0, 0, 0)


def test_the_shipped_certified_eight_is_the_example() -> None:
    from importlib import resources

    shipped = (resources.files("rlmpc") / "scenarios"
               / "certified_nonlinear_eight.toml").read_bytes()
    assert shipped == EIGHT.read_bytes()


def test_a_run_of_the_linear_tube_says_so(tmp_path: Path) -> None:
    out = tmp_path / "res"
    assert main(["run", str(_write(tmp_path, "[run]\nsteps = 5\n")), "--out", str(out)]) == 0
    tube = json.loads((out / "summary.json").read_text())["tube"]
    assert tube["certified_on"] == "linear" and "remainder_halfwidths" not in tube


def test_a_bad_tube_key_on_the_command_line_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, '[tube]\nmodel = "nonlinear"\nregion = {error = [1.0, 0.01, 0.05]}\n')
    assert main(["run", str(path), "--out", str(tmp_path / "res")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rlmpc: error: ") and "tube.region" in err[0]
    assert not (tmp_path / "res").exists()


def test_the_shipped_certified_scenario_is_the_example() -> None:
    """The package ships the certified scenario its studies load (rlmpc.studies.certified);
    it is the example file, byte for byte."""
    from importlib import resources

    shipped = (resources.files("rlmpc") / "scenarios" / "certified_nonlinear.toml").read_bytes()
    assert shipped == EXAMPLE.read_bytes()
