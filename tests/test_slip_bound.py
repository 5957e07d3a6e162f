"""The default delivered-slip bound is the robot's own slip interval: a robot whose wheels
slip within it (drawn uniformly in nominal +- spread, every sample and wheel) is never
slowed down, while a bound inside the interval slows the same run."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from rlmpc.ros.following import follow
from rlmpc.ros.scaling import CHORD_MARGIN, robot_slip_bound, scenario_law
from rlmpc.studies.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def eight():
    return replace(load_scenario(EXAMPLES / "figure_eight.toml"), plant="nonlinear")


def test_the_bound_is_the_interval_s_edge_on_a_robot_and_none_on_the_error_model(eight):
    edge = max(eight.nominal_slip) + eight.slip_spread
    assert robot_slip_bound(eight) == pytest.approx(edge + CHORD_MARGIN, abs=1e-15)
    assert scenario_law(eight).slip == robot_slip_bound(eight)
    assert scenario_law(replace(eight, plant="linear")).slip is None
    assert scenario_law(replace(eight, scaling_slip=0.3)).slip == 0.3


def test_a_robot_slipping_within_its_interval_is_never_slowed(eight):
    nominal = follow(eight)
    assert nominal.completed and nominal.speed_scale_min == 1.0
    assert nominal.time_ratio == pytest.approx(1.0, abs=0.01)
    inside = follow(replace(eight, scaling_slip=max(eight.nominal_slip)))  # inside it
    assert inside.speed_scale_min < 1.0
