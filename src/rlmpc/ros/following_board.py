"""A ``[following]`` scenario's export followed on the emulated Cortex-M4F board.

:func:`follow_on_board` exports the scenario (:mod:`rlmpc.ros.following_export`, double
precision: the board's FPU is single, so double runs in software), builds the program
``board_following.c`` (the export's closed-loop check, writing IEEE-754 bit patterns) for
the board (:mod:`rlmpc.export.board`) and runs it: every segment from rest on the kinematic
robot at the nominal slip, through ``<prefix>following_step`` (the mode machine and the
streaming controller). Every command the board sent is then replayed through the Python
machine on the board's own odometry and controller outputs
(:func:`~rlmpc.ros.following_device.replay`). Measure with::

    python -m rlmpc.ros.following_board [SCENARIO]
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import tempfile
from pathlib import Path

from ..control.following_step import FollowingMode
from ..export import board
from ..export.codegen import CONTROLLER_SOURCES
from ..studies.scenario import load_scenario
from .following_device import device_design, device_segments, replay
from .following_export import export_following, scenario_poses
from .following_templates import BOARD_PROGRAM
from .maneuvers import HEADING_TOLERANCE
from .tracker import PathTracker

__all__ = ["BoardFollowing", "follow_on_board"]

# the parking path shipped with the package (the same file as examples/parking.toml)
_DEFAULT = Path(__file__).resolve().parent.parent / "scenarios" / "parking.toml"
_CORE = (*CONTROLLER_SOURCES, "rlmpc_controller.c", "following.c", "following_step.c",
         "rlmpc_following.c")


@dataclasses.dataclass(frozen=True)
class BoardFollowing:
    """What :func:`follow_on_board` measured: the board's steps, its commands outside the
    wheel box or Ts a_max, the largest difference of its commands from the Python machine's
    (rad/s), the modes seen, the tube steps of reverse drives, the distance of its last pose
    from the path's last pose (m), the program's flash and RAM (bytes) and the emulation's
    wall time (s)."""

    steps: int
    violations: int
    worst_difference: float
    modes: tuple[str, ...]
    reverse_tube_steps: int
    final_distance: float
    flash: int
    ram: int
    wall_time: float


def follow_on_board(scenario_path: Path = _DEFAULT, timeout: float = 900.0,
                    folder: Path | None = None) -> BoardFollowing:
    """Run the scenario's export on the board and replay it (module docstring). Raises
    :class:`~rlmpc.errors.ToolchainError` where the board's tools are missing and
    RuntimeError where the run fails on the board."""
    board.require_toolchain()
    scenario = load_scenario(scenario_path)
    root = Path(tempfile.mkdtemp(prefix="rlmpc-following-board-")) if folder is None else folder
    out = root / "export"
    export_following(scenario, out)
    program = root / "board_following.c"
    program.write_text(BOARD_PROGRAM.replace("PREFIXCONTROLLER", "RLMPC_CONTROLLER")
                       .replace("PREFIX", "rlmpc_")
                       .replace("HEADING_TOLERANCE", repr(HEADING_TOLERANCE)), encoding="ascii")
    sources = [out / "src" / name for name in _CORE]
    sources += [program, *sorted((out / "daqp" / "src").glob("*.c"))]
    elf = board.build_for_board(sources, [out / "include", out / "daqp" / "include",
                                          out / "test"], root / "board",
                                {"RLMPC_BOARD": None, "RLMPC_PREFIX": "rlmpc_core_"},
                                name="following")
    run = board.run_on_board(elf, timeout=timeout, icount_shift=None)
    end = re.search(r"end (\d+) (\d+) (\S+) (\S+) (\S+)", run.stdout)
    if not run.ok or end is None:
        raise RuntimeError(f"the followed path failed on the board: {run.stdout[-500:]}"
                           f"{run.emulator_output[-500:]}")
    events: list[tuple[object, ...]] = []
    for line in run.stdout.splitlines():
        words = line.split()
        if words[:1] == ["turn"]:
            x, y, heading, target = (board.hex_to_double(w) for w in words[1:5])
            events.append(("turn", (x, y), heading, target))
        elif words[:1] == ["drive"]:
            events.append(("drive", words[1] == "1", int(words[2])))
        elif words[:1] == ["step"]:
            pose = [board.hex_to_double(w) for w in words[1:4]]
            numbers = [board.hex_to_double(w) for w in words[5:9]]
            events.append(("step", pose, int(words[4]), numbers[:2], numbers[2:],
                           words[9] == "1", words[10] == "1"))
    tracker = PathTracker(scenario)
    tables = [table for _, table in device_segments(tracker, scenario_poses(scenario))]
    worst, modes, reverse_tube = replay(device_design(tracker), tables, scenario.horizon,
                                        events)
    last = scenario_poses(scenario)[-1]
    x, y = (board.hex_to_double(end.group(i)) for i in (3, 4))
    sizes = board.section_sizes(elf)
    return BoardFollowing(
        steps=int(end.group(1)), violations=int(end.group(2)), worst_difference=worst,
        modes=tuple(sorted(FollowingMode(m).name.lower() for m in modes)),
        reverse_tube_steps=reverse_tube, final_distance=math.hypot(x - last[0], y - last[1]),
        flash=sizes["flash"], ram=sizes["ram"], wall_time=run.wall_time)


if __name__ == "__main__":  # pragma: no cover - the measurement's command
    print(follow_on_board(Path(sys.argv[1]) if len(sys.argv) > 1 else _DEFAULT))
