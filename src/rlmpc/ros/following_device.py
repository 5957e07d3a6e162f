"""The host's half of following a path on the device: the mode machine's constants and the
drives' path tables, from a :class:`~rlmpc.ros.tracker.PathTracker`.

The split: the host parses the poses, splits them into drives and turns on the spot
(:func:`~rlmpc.ros.maneuvers.split_poses`) and times each drive's nominal profile from
rest to rest (:func:`~rlmpc.control.path_table.drive_table`); the device runs, every
sample, the mode machine (:mod:`rlmpc.control.following_step`, C ``following.c``): the
modes, the guard, the turn law, the speed scale and the re-timing of the controller's
preview. :func:`device_design` is the machine's :class:`~rlmpc.control.following_design.
FollowingDesign` for the tracker's robot, limits, envelope and time-scaling law (the
default law where the tracker's is off: the device's law is always on, and on the error
model with d in D it never triggers).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ..control.following_design import FollowingDesign, following_design
from ..control.following_step import (
    FollowingMachine,
    FollowingMode,
    FollowingPlan,
    FollowingRequest,
)
from ..control.path_table import PathTable, drive_table
from ..control.time_scaling import DEFAULT_LAW
from ..control.turn_law import TurnLaw
from ..errors import ParameterError
from ..model.paths import waypoint_geometry
from .maneuvers import Segment, split_poses, tracker_turn_law
from .rest import stop_rate
from .tracker import PathTracker

__all__ = ["device_design", "device_segments", "replay"]


def device_design(tracker: PathTracker, law: TurnLaw | None = None) -> FollowingDesign:
    """The mode machine's constants for ``tracker`` (module docstring); ``law`` the turn
    law (default :func:`~rlmpc.ros.maneuvers.tracker_turn_law`)."""
    if not isinstance(tracker, PathTracker):
        raise ParameterError(f"tracker must be a PathTracker, got {type(tracker).__name__}")
    robot, problem, limits = tracker.robot, tracker.problem, tracker.limits
    step = problem.wheel_step_limit
    top = limits.max_speed if limits.max_speed is not None else tracker.envelope.speed[1]
    return following_design(
        ts=tracker.ts, wheel_radius=robot.wheel_radius, track_width=robot.track_width,
        nominal_slip=(robot.slip_left, robot.slip_right),
        wheel_bounds=problem.wheel_speed_bounds,
        wheel_step=None if step is None else float(np.min(step)),
        stop_rate=stop_rate(limits, step, tracker.ts), low_speed=tracker.envelope.speed[0],
        top_speed=float(top), min_speed=limits.min_speed,
        acceleration=limits.max_acceleration,
        speed_law=tracker.time_scaling or DEFAULT_LAW, turn_law=law or tracker_turn_law(tracker))


def device_segments(tracker: PathTracker, poses: ArrayLike
                    ) -> list[tuple[Segment, PathTable | None]]:
    """``poses`` split into segments (:func:`~rlmpc.ros.maneuvers.split_poses`), each drive
    with its path table within ``tracker``'s profile limits (a turn: None).

    Raises:
        ParameterError, PathError: poses that cannot be split, or a drive that cannot be
            timed.
    """
    return [(segment, None if segment.kind == "turn" else drive_table(
        waypoint_geometry(segment.points), tracker.limits)) for segment in split_poses(poses)]


def replay(design: FollowingDesign, tables: list[PathTable | None], horizon: int,
           events: list[tuple[object, ...]]) -> tuple[float, set[FollowingMode], int]:
    """A device's run stepped again through the Python machine: ``events`` are
    ``("turn", point, heading, target)``, ``("drive", reverse, segment)`` and ``("step",
    pose, mode, sent, controller command, recovered, saturated)`` in the device's order;
    each step is prepared on the device's pose and, in the tube mode, finished with the
    device controller's command and flags. Returns (the largest difference between a
    command sent and the Python machine's, rad/s; the modes seen; the tube steps of reverse
    drives). A mode that differs counts as an infinite difference."""
    machine = FollowingMachine(design, horizon)
    table: PathTable | None = None
    worst, modes, reverse_tube = 0.0, set(), 0
    for event in events:
        if event[0] == "turn":
            machine.begin_turn(np.asarray(event[1]), float(event[2]), float(event[3]))  # type: ignore[arg-type]
            table = None
        elif event[0] == "drive":
            machine.begin_drive(bool(event[1]))
            table = tables[int(event[2])]  # type: ignore[call-overload]
        else:
            _, pose, mode, sent, command, recovered, saturated = event
            planned = machine.prepare(np.asarray(pose), FollowingRequest.RUN, table)
            if isinstance(planned, FollowingPlan):
                result = machine.finish(np.asarray(command), bool(recovered), bool(saturated))
                reverse_tube += machine.reverse
            else:
                result = planned
            if result.mode != mode:
                return math.inf, modes, reverse_tube
            worst = max(worst, float(np.max(np.abs(result.wheel_speeds - np.asarray(sent)))))
            modes.add(result.mode)
    return worst, modes, reverse_tube
