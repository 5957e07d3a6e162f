"""Following an untimed path through PathTracker on a simulated plant (rlmpc.ros.following):
on a MuJoCo floor that cannot deliver the path's speed the robot is slowed down, not lost;
the slowed reference starts where the robot is; on the linear model with d in D nothing
triggers."""

import dataclasses

import numpy as np
import pytest

from rlmpc.errors import ParameterError
from rlmpc.model.paths import time_geometry, waypoint_geometry
from rlmpc.model.profile import SpeedLimits
from rlmpc.ros.following import follow, scenario_path
from rlmpc.ros.scaling import RunReport, rejoined
from rlmpc.ros.tracker import PathTracker
from rlmpc.studies.scenario import paper_scenario


@pytest.fixture(scope="module")
def circle():
    return dataclasses.replace(paper_scenario(), envelope_speed=(0.2, 0.6),
                               envelope_turn_rate=(-0.4, 0.4), wheel_acceleration=25.0)


def test_the_scenario_path_is_the_reference_lap(circle):
    poses = scenario_path(circle)
    radii = np.hypot(poses[:, 0], poses[:, 1])
    np.testing.assert_allclose(radii, 3.0, atol=1e-9)  # the paper's 3 m circle
    np.testing.assert_allclose(poses[0, :2], poses[-1, :2], atol=1e-6)  # one whole lap
    assert 50 <= poses.shape[0] <= 200


def test_rejoined_starts_at_the_robot_not_at_the_reference():
    geometry = waypoint_geometry(np.column_stack([np.linspace(0, 10, 11), np.zeros(11)]))
    limits = SpeedLimits(min_speed=0.2, max_speed=0.5, max_turn_rate=0.4)
    trajectory, _ = time_geometry(geometry, 0.2, limits)
    report = RunReport(trajectory, 0.0, 0)
    report.observe(np.array([1.0, 0.02, 0.0]), 5.0, 1.0, False)  # the robot is at s = 1 m
    start, speed = rejoined(report, 0.25, 0.5, 0.2)
    assert start == pytest.approx(1.0 + 0.2 * 0.25, abs=1e-3)
    assert speed == 0.25  # the measured speed, below the reference's
    assert rejoined(report, 0.7, 0.5, 0.2)[1] == 0.5  # never above the reference's
    assert rejoined(report, -0.1, 0.5, 0.2) == (report.distance, 0.0)


@pytest.mark.parametrize("friction, drag", [(0.3, 25.0)])
def test_on_a_floor_that_cannot_deliver_the_robot_is_slowed_not_lost(circle, friction, drag):
    """MuJoCo, 3.7 kg: the floor carries about 0.3 m/s at friction 0.3 with drag 25 N s/m,
    the circle's profile asks 0.57 m/s. At the nominal timing the robot is lost; slowed
    down it completes the circle within 5 cm, every command within the wheel bounds and
    Ts a_max of the one before."""
    floor = dataclasses.replace(circle, plant="mujoco", floor_friction=friction,
                                ground_drag=drag, chassis_mass=3.5)
    slowed = follow(floor)
    assert slowed.completed and slowed.progress == pytest.approx(1.0, abs=0.01)
    assert slowed.contour_error_max <= 0.05
    assert slowed.wheel_limit_violations == 0 and slowed.acceleration_violations == 0
    assert slowed.max_wheel_step <= 25.0 * 0.2 + 1e-9
    assert slowed.e_violations == 0
    assert slowed.speed_scale_min < 0.6 and slowed.time_ratio > 1.5
    assert slowed.final_position_error <= 0.1  # at rest at the end (the report's bound)
    assert slowed.samples["ramp"] > 0 and slowed.samples["tube"] > 0
    nominal = follow(floor, tracker=PathTracker(floor, time_scaling=None))
    assert not nominal.completed and nominal.contour_error_max > 0.2
    assert nominal.tube_exits > 100


def test_on_the_linear_model_with_d_in_d_nothing_triggers(circle):
    linear = dataclasses.replace(circle, plant="linear", disturbance="vertex")
    result = follow(linear, initial_error=(-0.05, -0.05, -0.05))
    assert result.completed and result.speed_scale_min == 1.0
    assert result.tube_exits == 0 and result.e_violations == 0
    assert result.time_ratio == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize("arguments, words", [
    ((None,), "scenario must be a Scenario"),
    ((paper_scenario(), np.zeros((3, 2))), "path must be (n >= 2, 3) poses"),
    ((paper_scenario(), np.zeros((1, 3))), "path must be (n >= 2, 3) poses"),
])
def test_bad_arguments_are_refused(arguments, words):
    with pytest.raises(ParameterError) as refused:
        follow(*arguments)
    assert words in str(refused.value)


# --- the scenario keys and rlmpc run ---------------------------------------------------------

def _scenario_file(tmp_path, body):
    path = tmp_path / "s.toml"
    path.write_text(body)
    return path


@pytest.mark.parametrize("line, words", [
    ("untimed = 1", "following.untimed = 1 has the wrong type"),
    ('untimed = "yes"', "following.untimed"),
    ("sigma_min = 0", "following.sigma_min = 0 is out of range"),
    ("sigma_min = 1.5", "following.sigma_min = 1.5 is out of range"),
    ("sigma_min = nan", "following.sigma_min"),
    ("lag = 0", "following.lag = 0 is out of range"),
    ("lag = -0.1", "following.lag"),
    ("lag = 1e300", "following.lag"),
    ("slip = 0", "following.slip = 0 is out of range"),
    ("slip = 1.0", "following.slip = 1.0 is out of range"),
    ("slip = true", "following.slip = true has the wrong type"),
    ("speed = 0.3", "following.speed"),  # no such key
])
def test_hostile_following_keys_are_refused_in_one_line(tmp_path, line, words):
    from rlmpc.errors import ScenarioError
    from rlmpc.studies.scenario import load_scenario

    with pytest.raises(ScenarioError) as refused:
        load_scenario(_scenario_file(tmp_path, f"[following]\n{line}\n"))
    message = str(refused.value)
    assert words in message and "\n" not in message and "allowed" in message


def test_the_following_keys_make_the_tracker_s_law(tmp_path):
    from rlmpc.ros.scaling import scenario_law
    from rlmpc.studies.scenario import load_scenario, to_toml

    scenario = load_scenario(_scenario_file(
        tmp_path, "[following]\nuntimed = true\nsigma_min = 0.4\nlag = 0.2\nslip = 0.25\n"))
    law = scenario_law(scenario)
    assert (law.sigma_min, law.lag, law.slip) == (0.4, 0.2, 0.25)
    again = load_scenario(_scenario_file(tmp_path, to_toml(scenario)))
    assert again == scenario  # the keys are written back as they were read


_UNTIMED = """
[reference]
kind = "waypoints"
points = [[0, 0], [1.5, 0.2], [3, 0.8], [4.5, 0.8]]

[envelope]
speed = [0.15, 0.6]
turn_rate = [-0.4, 0.4]

[limits]
wheel_acceleration = 25.0

[run]
plant = "nonlinear"
initial_error = [0.0, 0.0, 0.0]

[following]
untimed = true
"""


def test_rlmpc_run_follows_an_untimed_path_and_reports_each_controller(tmp_path, capsys):
    import json

    from rlmpc.cli import main

    out = tmp_path / "out"
    assert main(["run", str(_scenario_file(tmp_path, _UNTIMED)), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert (out / "fig_speed_scale.png").stat().st_size > 1000
    assert set(summary["controllers"]) == {"lmpc", "robust_lmpc", "mpc", "tube_mpc"}
    for row in summary["controllers"].values():
        assert row["completed"] and row["progress"] == pytest.approx(1.0, abs=0.01)
        assert row["contour_error"]["max"] >= row["contour_error"]["rms"] >= 0.0
        assert 0.3 <= row["speed_scale"]["min"] <= row["speed_scale"]["mean"] <= 1.0
        assert row["acceleration_violations"] == 0 and row["wheel_limit_violations"] == 0
        assert row["e_violations"] == 0
        assert row["samples"]["ramp"] > 0 and row["samples"]["tube"] > 0
        assert row["final_position_error"] <= 0.1
    assert "robust_lmpc" in capsys.readouterr().out


def test_rlmpc_run_refuses_a_path_outside_the_envelope_without_writing(tmp_path, capsys):
    from rlmpc.cli import main

    narrow = _UNTIMED.replace("turn_rate = [-0.4, 0.4]", "turn_rate = [-0.01, 0.01]")
    out = tmp_path / "out"
    assert main(["run", str(_scenario_file(tmp_path, narrow)), "--out", str(out)]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("rlmpc: error: path refused") and "\n" not in error
    assert not out.exists()


def test_rlmpc_montecarlo_runs_a_grid_of_a_followed_path(tmp_path, capsys):
    import json

    from rlmpc.cli import main

    grid = _UNTIMED + "\n[campaign.grid]\nslip_spread = [0.0, 0.01]\n"
    out = tmp_path / "mc"
    assert main(["montecarlo", str(_scenario_file(tmp_path, grid)), "--runs", "2",
                 "--controllers", "robust_lmpc,lmpc", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["campaign"]["points"] == 2 and summary["campaign"]["runs"] == 2
    assert [p["point"] for p in summary["points"]] == [{"slip_spread": 0.0},
                                                       {"slip_spread": 0.01}]
    for point in summary["points"]:
        for name in ("robust_lmpc", "lmpc"):
            row = point["controllers"][name]
            assert row["completed"] == 2 and len(row["runs"]) == 2
            assert row["acceleration_violations"] == 0 and row["e_violations"] == 0
            assert row["contour_error_max"] == max(r["contour_error"]["max"]
                                                   for r in row["runs"])
    assert "slip_spread 0.01" in capsys.readouterr().out


@pytest.mark.parametrize("line, words", [
    ("poses = [[0, 0], [1, 0]]", "following.poses"),
    ("poses = [[0, 0, 0]]", "following.poses"),
    ('poses = [[0, 0, "a"], [1, 0, 0]]', "following.poses"),
    ("poses = [[0, 0, nan], [1, 0, 0]]", "following.poses"),
])
def test_hostile_poses_are_refused_in_one_line(tmp_path, line, words):
    from rlmpc.errors import ScenarioError
    from rlmpc.studies.scenario import load_scenario

    with pytest.raises(ScenarioError) as refused:
        load_scenario(_scenario_file(tmp_path, f"[following]\n{line}\n"))
    assert words in str(refused.value) and "\n" not in str(refused.value)


@pytest.mark.parametrize("name", ["traction_loss.toml", "figure_eight_traction.toml"])
def test_the_traction_examples_complete_within_5_cm(name):
    """The shipped examples on friction 0.3, drag 25: completed from rest to rest within
    5 cm of the path, every command within the wheel bounds and Ts a_max, never outside E
    in the tube mode."""
    pytest.importorskip("mujoco")
    from pathlib import Path

    from rlmpc.studies.scenario import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "examples" / name)
    result = follow(scenario, initial_error=scenario.initial_error)
    assert result.completed and result.contour_error_max <= 0.05
    assert result.wheel_limit_violations == 0 and result.acceleration_violations == 0
    assert result.e_violations == 0 and result.speed_scale_min < 1.0


def test_from_rest_at_the_paper_s_e0_the_linear_model_never_leaves_e(circle):
    """At rest at the paper's e(0) = (-0.1, -0.2, -0.2), d at D's vertices: the ramp mode
    starts, the tube mode takes over from the measured error, and e never leaves E nor the
    tube: nothing triggers."""
    linear = dataclasses.replace(circle, plant="linear", disturbance="vertex")
    result = follow(linear, initial_error=(-0.10, -0.20, -0.20))
    assert result.completed and result.e_violations == 0 and result.tube_exits == 0
    assert result.speed_scale_min == 1.0 and result.samples["ramp"] > 0


def test_the_lag_and_slip_triggers_are_refused_on_the_linear_plant(circle):
    for keys in ({"scaling_slip": 0.2}, {"scaling_lag": 0.1}):
        with pytest.raises(ParameterError, match="linear plant is the error model"):
            follow(dataclasses.replace(circle, plant="linear", **keys))


@pytest.mark.parametrize("name, friction, drag, tracked", [
    ("traction_loss.toml", 0.6, 25.0, False),  # the servos' torque limit, not slip
    ("figure_eight_traction.toml", 0.6, 25.0, True),  # tracked at the nominal timing
])
def test_the_delivered_slip_bound_slows_only_where_the_floor_cannot_deliver(
        name, friction, drag, tracked):
    pytest.importorskip("mujoco")
    from pathlib import Path

    from rlmpc.studies.scenario import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "examples" / name)
    floor = dataclasses.replace(scenario, floor_friction=friction, ground_drag=drag)
    result = follow(floor, initial_error=floor.initial_error)
    assert result.completed and result.contour_error_max <= 0.05
    assert result.tube_exits == 0 and result.e_violations == 0
    assert result.acceleration_violations == 0 and result.wheel_limit_violations == 0
    if tracked:
        assert result.time_ratio <= 1.02 and result.speed_scale_min == 1.0
    else:
        assert result.speed_scale_min < 1.0
