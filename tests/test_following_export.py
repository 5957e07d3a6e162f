"""``rlmpc export`` of a [following] scenario: the exported mode machine and streaming
controller follow the parking path (a turn on the spot, forwards, a cusp, backwards, a last
turn) in C from rest to rest within the wheel box and Ts a_max, and every command the C
program sends is the Python reference machine's, replayed on the same odometry and the same
controller outputs, to 1e-12."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from rlmpc.control.following_step import (
    FollowingMachine,
    FollowingMode,
    FollowingPlan,
    FollowingRequest,
)
from rlmpc.errors import ParameterError
from rlmpc.ros.following_device import device_design, device_segments
from rlmpc.ros.following_export import export_following, scenario_poses
from rlmpc.ros.tracker import PathTracker
from rlmpc.studies.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
pytestmark = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                                reason="no C compiler or make")


@pytest.fixture(scope="module")
def parking(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, str, Path]:
    scenario = load_scenario(EXAMPLES / "parking.toml")
    out = tmp_path_factory.mktemp("export") / "parking"
    export_following(scenario, out)
    done = subprocess.run(["make", "-s", "-C", str(out), "check-following"],
                          capture_output=True, text=True, timeout=600, check=False)
    return scenario, done.stdout + done.stderr, out


def test_the_exported_machine_follows_the_parking_path_within_the_limits(parking) -> None:  # type: ignore[no-untyped-def]
    _, output, _ = parking
    assert output.rstrip().endswith("PASS"), output[-3000:]
    summary = next(line for line in output.splitlines() if line.startswith("samples"))
    fields = summary.split()
    assert int(fields[fields.index("violations") + 1]) == 0
    assert int(fields[fields.index("tube") + 1]) > 0
    # the kinematic robot at the nominal slip is the model: time scaling never triggers
    assert int(fields[fields.index("sigma_changes") + 1]) == 0


def test_every_exported_command_is_the_python_machines(parking) -> None:  # type: ignore[no-untyped-def]
    scenario, output, _ = parking
    tracker = PathTracker(scenario)
    design = device_design(tracker)
    tables = [table for _, table in device_segments(tracker, scenario_poses(scenario))]
    horizon = scenario.horizon
    machine = FollowingMachine(design, horizon)
    table = None
    modes, reversed_tube = set(), 0
    for line in output.splitlines():
        words = line.split()
        if words[:2] == ["begin", "turn"]:
            point, heading, target = np.array(words[2:4], float), float(words[4]), float(words[5])
            machine.begin_turn(point, heading, target)
            table = None
        elif words[:2] == ["begin", "drive"]:
            machine.begin_drive(words[2] == "1")
            table = tables[int(words[3])]
        elif words[:1] == ["step"]:
            numbers = [float(w) for w in words[1:]]
            pose, mode, sent = np.array(numbers[:3]), int(numbers[3]), numbers[4:6]
            planned = machine.prepare(pose, FollowingRequest.RUN, table)
            if isinstance(planned, FollowingPlan):
                result = machine.finish(np.array(numbers[6:8]), bool(numbers[8]),
                                        bool(numbers[9]))
                reversed_tube += machine.reverse
            else:
                result = planned
            assert result.mode == mode
            np.testing.assert_allclose(result.wheel_speeds, sent, rtol=0, atol=1e-12)
            modes.add(FollowingMode(mode))
    assert {FollowingMode.RAMP, FollowingMode.TUBE, FollowingMode.TURN,
            FollowingMode.DONE} <= modes
    assert reversed_tube > 0


def test_a_scenario_without_following_or_in_float_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"\[following\]"):
        export_following(load_scenario(EXAMPLES / "figure_eight.toml"), tmp_path / "a")
    with pytest.raises(ParameterError, match="double precision"):
        export_following(load_scenario(EXAMPLES / "parking.toml"), tmp_path / "b",
                         precision="float")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
