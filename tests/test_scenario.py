"""Scenario files: the paper's file is the built-in problem, and every bad file is one clear line."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

import rlmpc
from rlmpc.cli import main
from rlmpc.errors import ParameterError, ScenarioError
from rlmpc.studies import build
from rlmpc.studies.scenario import Scenario, load_scenario, paper_scenario, to_toml

PAPER_FILE = Path(rlmpc.__file__).parent / "scenarios" / "paper.toml"


def test_paper_file_is_the_default_scenario() -> None:
    assert PAPER_FILE.is_file()
    assert paper_scenario() == Scenario()


@pytest.mark.parametrize("suffix", [".toml", ".yaml"])
def test_scenario_round_trips_through_a_file(tmp_path: Path, suffix: str) -> None:
    scenario = replace(paper_scenario(), q=((3000.0, 1.0, 0.0), (1.0, 400.0, 0.0),
                                            (0.0, 0.0, 1.0)), clockwise=False,
                       initial_error_low=(-0.1, -0.1, -0.1), initial_error_high=(0.1, 0.1, 0.1),
                       grid=(("slip_spread", (0.01, 0.03)), ("pole", (0.8, 0.9))))
    path = tmp_path / f"s{suffix}"
    text = to_toml(scenario) if suffix == ".toml" else yaml.safe_dump(scenario.as_dict(), sort_keys=False)
    path.write_text(text)
    assert load_scenario(path) == scenario


def _same_controller(a: rlmpc.RobustLMPC | rlmpc.LMPC, b: rlmpc.RobustLMPC | rlmpc.LMPC) -> None:
    for x, y in zip(a.problem.model.matrices, b.problem.model.matrices):
        assert np.array_equal(x, y)
    assert np.array_equal(a.problem.q, b.problem.q)
    assert np.array_equal(a.problem.r, b.problem.r)
    assert np.array_equal(a.lqr.k, b.lqr.k)
    assert np.array_equal(a.lqr.p, b.lqr.p)
    for name in ("hessian", "linear", "constraints", "offset", "lower", "upper"):
        assert np.array_equal(getattr(a.qp, name), getattr(b.qp, name)), name


@pytest.mark.parametrize("discretisation", ["euler", "zoh"])
def test_paper_file_gives_the_built_in_controllers(discretisation: str) -> None:
    scenario = replace(paper_scenario(), discretisation=discretisation)
    built_in = rlmpc.paper_problem(discretisation)  # type: ignore[arg-type]
    problem, basis = build.problem(scenario), build.basis(scenario)
    robust = rlmpc.RobustLMPC(problem, basis, epsilon=scenario.epsilon)
    reference = rlmpc.RobustLMPC(built_in)
    _same_controller(robust, reference)
    assert np.array_equal(robust.tube.z.halfwidths(), reference.tube.z.halfwidths())
    for name in ("error_lower", "error_upper", "feedback_lower", "feedback_upper"):
        assert np.array_equal(getattr(robust.tube, name), getattr(reference.tube, name)), name
    _same_controller(rlmpc.LMPC(build.problem(scenario), basis), rlmpc.LMPC(built_in))
    config = build.experiment_config(scenario)
    assert config == rlmpc.ExperimentConfig(discretisation=discretisation)


def test_slip_disturbance_set_from_the_file() -> None:
    scenario = replace(paper_scenario(), disturbance_set="slip", slip_spread=0.03)
    expected = rlmpc.slip_disturbance_set(rlmpc.paper_problem().model, [0.03, 0.03],
                                          (-20.0, 20.0))
    assert np.array_equal(build.problem(scenario).disturbance.generators, expected.generators)


def _error(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert isinstance(caught.value, ParameterError)
    return message


BAD_FILES = [
    # kind, file name, content, what the message must contain
    ("unknown key", "a.toml", "[robot]\nwheel_radios = 0.05\n",
     ["robot.wheel_radios", "0.05", "unknown key", "allowed: wheel_radius, track_width"]),
    ("unknown table", "a.toml", "[robots]\nwheel_radius = 0.05\n",
     ["unknown key robots", "wheel_radius", "allowed: robot, reference"]),
    ("unknown grid key", "a.toml", "[campaign.grid]\nslip = [0.1]\n",
     ["campaign.grid.slip", "[0.1]", "allowed: slip_spread, pole"]),
    ("wrong type", "a.toml", "[robot]\nwheel_radius = \"big\"\n",
     ["robot.wheel_radius", '"big"', "wrong type (string)", "allowed: a number > 0 (m)"]),
    ("quoted number", "a.toml", "[tube]\nepsilon = \"1e-5\"\n",
     ["tube.epsilon", '"1e-5"', "wrong type (string)", "without quotes"]),
    ("wrong type (bool for int)", "a.toml", "[run]\nsteps = true\n",
     ["run.steps", "true", "wrong type (boolean)", "an integer >= 1"]),
    ("wrong type (table)", "a.toml", "robot = 3\n",
     ["robot = 3", "wrong type (integer)", "a table of wheel_radius"]),
    ("wrong length", "a.toml", "[limits]\nerror = [0.5, 0.5]\n",
     ["limits.error", "[0.5, 0.5]", "2 elements", "a list of 3 numbers > 0"]),
    ("out of range", "a.toml", "[robot]\nwheel_radius = -0.05\n",
     ["robot.wheel_radius", "-0.05", "out of range", "> 0 (m)"]),
    ("out of range in a list", "a.toml", "[laguerre]\norders = [2, 0]\n",
     ["laguerre.orders[1]", "= 0", "out of range", "an integer >= 1"]),
    ("out of range in the grid", "a.toml", "[campaign.grid]\npole = [0.5, 1.2]\n",
     ["campaign.grid.pole[1]", "1.2", "out of range", "in [0, 1)"]),
    ("unknown choice", "a.toml", "[run]\nplant = \"bicycle\"\n",
     ["run.plant", '"bicycle"', 'one of "linear", "nonlinear"']),
    ("bounds in the wrong order", "a.toml", "[limits]\nwheel_speed = [20.0, -20.0]\n",
     ["limits.wheel_speed", "[20.0, -20.0]", "min < max"]),
    ("slip spread too wide", "a.toml", "[disturbance]\nslip_spread = 0.2\n",
     ["disturbance.slip_spread", "0.2", "allowed: a spread <= 0.15"]),
    ("inconsistent", "a.toml", "[reference]\nangular_rate = 3.0\n",
     ["inconsistent scenario", "feedforward wheel speeds", "wheel_speed_bounds"]),
    ("box the wrong way round", "a.toml",
     "[campaign]\ninitial_error_low = [0.1, 0, 0]\ninitial_error_high = [0, 0, 0]\n",
     ["campaign.initial_error_low", "[0.1, 0.0, 0.0]", "low <= high"]),
    ("malformed TOML", "a.toml", "[robot]\nwheel_radius = 0.05.3\n",
     ["malformed TOML", "line 2", "wheel_radius = 0.05.3"]),
    ("malformed TOML table", "a.toml", "[robot\nwheel_radius = 0.05\n",
     ["malformed TOML", "line 1", "[robot"]),
    ("malformed YAML", "a.yaml", "robot:\n  wheel_radius: 0.05\n   track_width: 0.1\n",
     ["malformed YAML", "line 3", "track_width: 0.1"]),
    ("YAML that is not a mapping", "a.yaml", "- 1\n- 2\n",
     ["must hold tables", "[1, 2]", "allowed: robot"]),
    ("YAML 1.1 number as text", "a.yaml", "tube:\n  epsilon: 1e-5\n",
     ["tube.epsilon", '"1e-5"', "wrong type (string)", "write 1.0e-5"]),
    ("YAML out of range", "a.yml", "laguerre:\n  pole: 1.5\n",
     ["laguerre.pole", "1.5", "out of range", "in [0, 1)"]),
    ("unknown suffix", "a.json", "{}", ["unknown scenario file type", ".json", ".toml"]),
]


@pytest.mark.parametrize(("kind", "name", "text", "expected"), BAD_FILES,
                         ids=[case[0] for case in BAD_FILES])
def test_bad_file_names_key_value_and_range(tmp_path: Path, kind: str, name: str, text: str,
                                            expected: list[str]) -> None:
    message = _error(tmp_path, name, text)
    for part in expected:
        assert part in message, (kind, message)


@pytest.mark.parametrize("path", sorted(
    p for p in (Path(__file__).parents[1] / "examples").iterdir()
    if p.suffix in (".toml", ".yaml", ".yml")), ids=lambda p: p.name)
def test_example_files_load(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.grid_points() and build.problem(scenario.at(scenario.grid_points()[0]))


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "none.toml")


def test_partial_file_takes_the_paper_values(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text("run:\n  plant: nonlinear\n  steps: 20\nweights:\n  r: [[0.5, 0.0], [0.0, 0.5]]\n")
    scenario = load_scenario(path)
    assert scenario == replace(Scenario(), plant="nonlinear", steps=20,
                               r=((0.5, 0.0), (0.0, 0.5)))


def test_run_command_writes_the_paper_files(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "short.toml"
    path.write_text("[run]\nsteps = 12\nplant = \"nonlinear\"\n[model]\ndiscretisation = \"zoh\"\n")
    out = tmp_path / "res"
    assert main(["run", str(path), "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["table1.md", "table1.csv", "summary.json", "fig2_trajectory.png",
                            "fig3_wheel_speeds.png", "fig4_error_x_theta.png",
                            "fig5_error_x_y.png"])
    summary = (out / "summary.json").read_text()
    assert '"steps": 12' in summary and '"discretisation": "zoh"' in summary
    assert "Robust LMPC" in capsys.readouterr().out


def test_run_command_bad_file_is_one_line(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[laguerre]\npole = 2\n")
    assert main(["run", str(path), "--out", str(tmp_path / "res")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rlmpc: error: ")
    assert "laguerre.pole = 2" in err[0]
    assert not (tmp_path / "res").exists()
