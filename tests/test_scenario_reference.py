"""The [reference], [profile] and [envelope] tables: every kind builds its trajectory, a
[reference] table alone makes a runnable file, and bad paths are one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import rlmpc
from rlmpc.cli import main
from rlmpc.errors import ScenarioError
from rlmpc.model.paths import figure_eight_trajectory
from rlmpc.model.trajectory import Trajectory
from rlmpc.studies import build
from rlmpc.studies.scenario import load_scenario, to_toml

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("table, kind", [
    ('kind = "line"\nlength = 4.0\nspeed = 0.3', "line"),
    ('kind = "figure_eight"\nsize = 4.0\nperiod = 40.0', "figure_eight"),
    ('kind = "waypoints"\npoints = [[0, 0], [2, 0.5], [4, 0]]', "waypoints"),
    ('kind = "random"\nseed = 3', "random"),
])
def test_each_kind_builds_a_sampled_trajectory(tmp_path: Path, table: str, kind: str) -> None:
    scenario = load_scenario(_write(tmp_path, f"[reference]\n{table}\n"))
    reference = build.reference(scenario)
    assert isinstance(reference, Trajectory)
    problem = build.problem(scenario)
    assert problem.model.time_varying
    assert build.run_steps(scenario) == reference.steps  # a run lasts its trajectory
    assert load_scenario(_write(tmp_path, to_toml(scenario), "again.toml")) == scenario


def test_a_reference_table_alone_is_a_runnable_file(tmp_path: Path) -> None:
    path = _write(tmp_path, '[reference]\nkind = "line"\nlength = 3.0\n')
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 0
    assert (out / "fig2_trajectory.png").is_file()
    summary = (out / "summary.json").read_text()
    assert '"kind": "line"' in summary and '"envelope"' in summary


def test_figure_eight_scenario_matches_the_builder(tmp_path: Path) -> None:
    scenario = load_scenario(_write(
        tmp_path, '[reference]\nkind = "figure_eight"\nsize = 6.0\nperiod = 60.0\n'))
    built = figure_eight_trajectory(6.0, 60.0, 0.2)
    assert np.array_equal(build.reference(scenario).poses, built.poses)


def test_a_path_file_is_read_relative_to_the_scenario(tmp_path: Path) -> None:
    folder = tmp_path / "paths"
    folder.mkdir()
    (folder / "p.csv").write_text("x,y\n0,0\n2,0.5\n4,0\n6,1\n")
    path = _write(folder, '[reference]\nkind = "file"\npath = "p.csv"\n')
    scenario = load_scenario(path)
    assert scenario.path_file == str((folder / "p.csv").resolve())
    assert build.reference(scenario).steps > 10


def test_the_declared_envelope_reaches_the_tube(tmp_path: Path) -> None:
    scenario = load_scenario(_write(
        tmp_path, '[reference]\nkind = "figure_eight"\n[envelope]\nspeed = [0.2, 0.5]\n'
                  'turn_rate = [-0.4, 0.4]\n'))
    controller = rlmpc.RobustLMPC(build.problem(scenario))
    assert controller.tube.envelope.speed == (0.2, 0.5)
    assert controller.tube.envelope.turn_rate == (-0.4, 0.4)


@pytest.mark.parametrize("table, words", [
    ('kind = "waypoints"', ["points"]),
    ('kind = "waypoints"\npoints = [[0, 0]]', ["2"]),
    ('kind = "waypoints"\npoints = [[0, 0], [0, 0], [1, 0]]', ["same point"]),
    ('kind = "waypoints"\npoints = [[0, 0], [2, 0], [0, 0.01]]', ["point"]),
    ('kind = "file"\npath = "missing.csv"', ["missing.csv"]),
    ('kind = "spiral"', ["reference.kind", "spiral"]),
    ('kind = "line"\nspeed = 0.0', ["reference.speed"]),
])
def test_bad_paths_are_one_line_errors(tmp_path: Path, table: str, words: list[str]) -> None:
    with pytest.raises(ScenarioError) as error:
        load_scenario(_write(tmp_path, f"[reference]\n{table}\n"))
    message = str(error.value)
    assert "\n" not in message and len(message) <= 400, message
    for word in words:
        assert word in message, message


def test_steps_longer_than_the_trajectory_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="longer than the reference"):
        load_scenario(_write(tmp_path, '[reference]\nkind = "line"\nlength = 2.0\n'
                                       '[run]\nsteps = 1000\n'))


@pytest.mark.parametrize("name", ["figure_eight.toml", "waypoints.toml",
                                  "figure_eight_linear.toml", "random_paths.toml",
                                  "figure_eight_slip.toml", "figure_eight_slip_zero_start.toml",
                                  "lane_change.toml"])
def test_shipped_trajectory_examples_load(name: str) -> None:
    scenario = load_scenario(EXAMPLES / name)
    for point in scenario.grid_points()[:2]:
        assert build.problem(scenario.at(point)).model.time_varying


def test_a_trajectory_longer_than_a_run_is_refused_before_anything_is_built(tmp_path: Path) -> None:
    """5 million samples: more than rlmpc.limits.MAX_STEPS (a controller's windows are
    condensed at the step, so it is the run's length, not their memory, that bounds it)."""
    path = _write(tmp_path, '[reference]\nkind = "figure_eight"\nperiod = 10000.0\nlaps = 100\n')
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    message = str(error.value)
    assert "MAX_STEPS" in message and "rlmpc.limits" in message and "\n" not in message


def test_an_untimed_path_is_retimed_until_its_feedforward_leaves_the_tubes_margin(
        tmp_path: Path) -> None:
    from dataclasses import replace as replaced

    from rlmpc.errors import EmptyTightenedSetError

    scenario = load_scenario(_write(
        tmp_path, '[reference]\nkind = "waypoints"\npoints = [[0, 0], [6, 0], [12, 1]]\n'
                  '[profile]\nwheel_margin = 0.5\nmax_speed = 0.9\nmax_turn_rate = 0.4\n'))
    as_profiled = build.reference(scenario)  # timed with the 0.5 rad/s asked for
    problem = build.problem(scenario)
    with pytest.raises(EmptyTightenedSetError, match="slower profile"):
        rlmpc.RobustLMPC(replaced(problem, model=replaced(problem.model, reference=as_profiled)))
    robust = rlmpc.RobustLMPC(problem)  # re-timed for the margin its tube needs
    feedforward = problem.model.feedforward_along(0, problem.model.reference.steps)
    low, high = problem.wheel_speed_bounds
    margin = robust.tube.feedback_margin
    assert np.all(feedforward < high - margin) and np.all(feedforward > low + margin)
    assert problem.model.reference.duration > as_profiled.duration
