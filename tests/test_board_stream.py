"""A streamed path on the emulated Cortex-M4F runs in fixed memory (rlmpc.export.board_stream).

The figure-eight's streaming robust LMPC, each step given the preview of a path that repeats
the lap, closes the loop on the linear error model on the board: every step returns
RLMPC_OK, the commands at the checkpoints agree with the host's native step to float's
accuracy with the same statuses, and the program's RAM is the same for a path three times
as long (``python -m rlmpc.export.board_stream 100000 float`` runs the 100,000-step path).
"""

from __future__ import annotations

import pytest

from rlmpc.export import board
from rlmpc.export.board_stream import stream_on_board

FLOAT_BOUND = 1e-3  # rad/s: float's epsilon times the wheel speeds, amplified by the QP


def test_a_streamed_path_runs_on_the_board_in_fixed_ram(tmp_path) -> None:  # type: ignore[no-untyped-def]
    missing = board.missing_tools()
    if missing:
        pytest.skip(f"the Cortex-M4F test needs {', '.join(missing)}")
    short = stream_on_board(500, "float", checkpoints=20, folder=tmp_path / "short")
    long = stream_on_board(1500, "float", checkpoints=20, folder=tmp_path / "long")
    for run in (short, long):
        assert run.failed_steps == 0 and run.status_differs == 0
        assert run.worst_difference <= FLOAT_BOUND
    assert long.steps == 3 * short.steps > long.lap  # past the end of the lap, repeated
    assert long.ram == short.ram
