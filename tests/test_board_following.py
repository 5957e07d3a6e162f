"""The parking path's export followed on the emulated Cortex-M4F (rlmpc.ros.following_board):
every segment from rest to rest (turns on the spot, forwards, backwards) in double precision
on the board, every command within the wheel box and Ts a_max, the robot ending on the last
pose, and every command the board sent equal to the Python machine's to 1e-12 when replayed
on the board's own odometry and controller outputs."""

from __future__ import annotations

import pytest

from rlmpc.export import board
from rlmpc.ros.following_board import follow_on_board


def test_the_exported_mode_machine_follows_the_parking_path_on_the_board(tmp_path) -> None:  # type: ignore[no-untyped-def]
    missing = board.missing_tools()
    if missing:
        pytest.skip(f"the Cortex-M4F test needs {', '.join(missing)}")
    run = follow_on_board(folder=tmp_path)
    assert run.violations == 0 and run.steps > 100
    assert run.worst_difference <= 1e-12
    assert {"ramp", "tube", "turn", "done"} <= set(run.modes)
    assert run.reverse_tube_steps > 0
    assert run.final_distance < 0.05
