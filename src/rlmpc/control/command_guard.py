"""The command guard and the stop ramp: the two laws every mode's command leaves through.

:func:`guarded` clips a command into the wheel bounds and, with a step limit, into
``w(k-1) +- Ts a_max`` (:func:`~rlmpc.affine.limit_command`); :func:`stop_command` brings
the last command to rest by scaling both wheels together, each moving by at most
``rate dt`` a sample (:mod:`rlmpc.ros.rest`: where they are used on the host,
:mod:`rlmpc.control.following_step`: the per-step mode machine, C ``following.c``).
"""

from __future__ import annotations

import numpy as np

from .._checks import FloatArray
from ..affine import limit_command

__all__ = ["GUARD_TOLERANCE", "guarded", "stop_command"]

GUARD_TOLERANCE = 1e-9  # rad/s: a guard move larger than this counts as clipping


def stop_command(previous: FloatArray, rate: float, elapsed: float, ts: float) -> FloatArray:
    """The next command of the stop ramp from ``previous`` (rad/s): both wheels scaled by
    ``max(0, 1 - rate dt / max|w|)``, ``dt = min(Ts, elapsed)``, and ``dt = Ts`` for an
    ``elapsed`` below 0 (a clock that went back: the time is unknown, the stop goes on);
    zero once within reach. Invariant: ``|w_new - w| <= rate dt`` per wheel and w_new has
    w's signs."""
    previous = np.asarray(previous, dtype=np.float64)
    largest = float(np.max(np.abs(previous)))
    elapsed = float(elapsed)
    reach = rate * (ts if elapsed < 0.0 else min(ts, elapsed))
    if largest <= reach:
        return np.zeros(2)
    return previous * (1.0 - reach / largest)


def guarded(command: FloatArray, previous: FloatArray, bounds: tuple[float, float],
            step_limit: FloatArray | None) -> tuple[FloatArray, bool]:
    """``command`` through the command guard: clipped into ``bounds`` and, with a step
    limit, into ``previous +- step_limit``; (the guarded command, whether it moved)."""
    out = np.array(command, dtype=np.float64)
    low, high = bounds
    step = np.full(2, np.inf) if step_limit is None else np.asarray(step_limit, np.float64)
    last = np.array(previous, dtype=np.float64)
    moved = limit_command(out, np.full(2, float(low)), np.full(2, float(high)), last, step,
                          GUARD_TOLERANCE)
    return out, moved > 0
