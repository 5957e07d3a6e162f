"""Path files: reading a regular file within bounds, and the trajectory of a CSV path file.

A path file is a CSV of timed (t, x, y, theta) or untimed (x, y) rows, with an optional
header. :func:`read_regular_file` reads only a regular file, without blocking and never
past a size limit; :func:`trajectory_from_csv` bounds the rows before it parses them and
hands the points to the builders of :mod:`rlmpc.model.paths`.
"""

from __future__ import annotations

import csv
import errno
import math
import os
import stat

import numpy as np

from .. import limits as _limits
from .._checks import show
from ..errors import ParameterError, PathError
from .paths import _check_points, _spline_trajectory, _timed
from .profile import SpeedLimits
from .trajectory import Trajectory, _check_ts

__all__ = ["read_regular_file", "trajectory_from_csv"]

_FILE_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
               (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
               (stat.S_ISSOCK, "a socket"))


def _not_regular(mode: int) -> str:
    """"" for a regular file, else what the file is (e.g. "a FIFO (named pipe)")."""
    if stat.S_ISREG(mode):
        return ""
    return next((kind for test, kind in _FILE_KINDS if test(mode)), "not a regular file")


def read_regular_file(path: str | os.PathLike[str], limit: int) -> bytes:
    """At most ``limit + 1`` bytes of the regular file ``path``, read without blocking.

    Only a regular file is read: a FIFO, a device (``/dev/zero``), a directory or a socket
    is refused before anything is read, by ``os.stat`` and again by ``fstat`` on the open
    descriptor (opened with ``O_NONBLOCK``, so that a FIFO swapped in between cannot make
    ``open`` wait for a writer). The caller compares the length with ``limit``.

    Raises:
        OSError: the file cannot be opened or read (a symlink loop is ``ELOOP``), or is not
            a regular file (``strerror`` says what it is).
    """
    kind = _not_regular(os.stat(path).st_mode)
    if kind:
        raise OSError(0, f"it is {kind}, not a regular file")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) \
        | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    descriptor = os.open(path, flags)
    try:
        kind = _not_regular(os.fstat(descriptor).st_mode)
        if kind:
            raise OSError(0, f"it is {kind}, not a regular file")
        chunks: list[bytes] = []
        left = limit + 1  # never more, even if the file grows while it is read
        while left > 0:
            chunk = os.read(descriptor, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        return b"".join(chunks)
    finally:
        os.close(descriptor)


def _os_reason(error: OSError) -> str:
    """Why a file cannot be read, in words (a symlink loop named as such)."""
    if error.errno == errno.ELOOP:
        return "a symlink loop (too many levels of symbolic links)"
    return error.strerror or type(error).__name__


def _read_rows(path: str | os.PathLike[str]) -> tuple[str, list[list[float]], list[int]]:
    """(the file's name, its numeric rows, their 1-based line numbers); header optional.

    Invariant: the work is bounded before anything is parsed: only a regular file is read
    (:func:`read_regular_file`), at most ``MAX_PATH_FILE_BYTES`` bytes, with no NUL byte,
    at most ``MAX_PATH_FILE_ROWS`` lines of at most ``MAX_PATH_LINE_CHARACTERS`` characters
    each, and the CSV reader sees one line at a time (a quote cannot join lines into one
    field). Every refusal is a one-line PathError naming the file and, past the open, the row.
    """
    try:
        text_name = os.fspath(path)
    except TypeError:
        raise PathError(f"path must be a file name, got {show(path)}") from None
    if isinstance(text_name, bytes):
        text_name = os.fsdecode(text_name)
    # a long name is cut so that the message stays one short line
    plain = len(text_name) <= 200 and text_name.isprintable()
    where = f"{text_name if plain else show(text_name, 200)}: "
    try:
        raw = read_regular_file(path, _limits.MAX_PATH_FILE_BYTES)
    except (OSError, ValueError) as e:
        reason = _os_reason(e) if isinstance(e, OSError) else "the name holds a NUL character"
        raise PathError(f"{where}cannot read the path file: {reason}; give a regular CSV file "
                        "of x, y or t, x, y, theta rows") from None
    if len(raw) > _limits.MAX_PATH_FILE_BYTES:
        raise PathError(f"{where}the file has more than "
                        f"{_limits.format_bytes(_limits.MAX_PATH_FILE_BYTES)} "
                        "(rlmpc.limits.MAX_PATH_FILE_BYTES); thin the path out")
    nul = raw.find(b"\0")
    if nul >= 0:
        row = raw.count(b"\n", 0, nul) + 1
        raise PathError(f"{where}row {row} holds a NUL byte (at byte "
                        f"{nul:,}): not a text file; give a UTF-8 CSV of x, y or t, x, y, theta")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        row = raw.count(b"\n", 0, e.start) + 1
        raise PathError(f"{where}row {row} is not UTF-8 (byte "
                        f"{e.start:,}); give a UTF-8 CSV of x, y or t, x, y, theta") from None
    del raw
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    breaks = text.count("\n", 0, len(text) - 1)  # a last line break ends the last line
    if breaks >= _limits.MAX_PATH_FILE_ROWS:
        raise PathError(f"{where}row {_limits.MAX_PATH_FILE_ROWS + 1:,}: the file has "
                        f"{breaks + 1:,} lines, more than {_limits.MAX_PATH_FILE_ROWS:,} "
                        "(rlmpc.limits.MAX_PATH_FILE_ROWS); thin the path out")
    rows: list[list[float]] = []
    lines: list[int] = []
    width = 0
    for line, content in enumerate(text.split("\n"), start=1):
        if len(content) > _limits.MAX_PATH_LINE_CHARACTERS:
            raise PathError(f"{where}row {line} has {len(content):,} characters, more than "
                            f"{_limits.MAX_PATH_LINE_CHARACTERS:,} "
                            "(rlmpc.limits.MAX_PATH_LINE_CHARACTERS); a row holds 2 or 4 "
                            "numbers")
        try:
            cells = [cell.strip() for cell in next(csv.reader([content]), [])]
        except csv.Error as e:
            raise PathError(f"{where}row {line} is not CSV ({show(str(e))}); give numbers "
                            "separated by commas") from None
        if not any(cells) or cells[0].startswith("#"):
            continue
        try:
            numbers = [float(cell) for cell in cells]
        except ValueError:
            if not rows and not lines and width == 0:
                width = -len(cells)  # the header: it sets the column count, once
                continue
            bad = next(c for c in cells if not _is_number(c))
            raise PathError(f"{where}row {line} has the non-numeric cell {show(bad)}; give "
                            "numbers (only the first row may be a header)") from None
        expected = abs(width) if width else len(cells)
        if len(cells) != expected or expected not in (2, 4):
            raise PathError(f"{where}row {line} has {len(cells)} columns; a path file has 2 "
                            "(x, y) or 4 (t, x, y, theta) in every row")
        width = expected
        if not all(math.isfinite(x) for x in numbers):
            raise PathError(f"{where}row {line} is not finite: {show(cells)}; give finite "
                            "numbers")
        rows.append(numbers)
        lines.append(line)
    if len(rows) < 2:
        raise PathError(f"{where}a path file needs at least 2 rows of numbers, got {len(rows)}")
    return where, rows, lines


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def trajectory_from_csv(path: str | os.PathLike[str], ts: float, limits: SpeedLimits,
                        closed: bool = False) -> Trajectory:
    """A trajectory from a CSV file: timed (t, x, y, theta) or untimed (x, y) rows.

    An optional header row comes first. A timed file is resampled at t_0 + k Ts by cubic
    splines of x, y and theta (unwrapped) in t, and the velocities follow by the arc rule;
    its samples must move forwards and respect the limits (a timed file is not re-timed).
    An untimed file is a list of waypoints for
    :func:`~rlmpc.model.paths.waypoint_trajectory`. Only a regular file is read (never a
    FIFO or a device, and without blocking), of at most
    ``rlmpc.limits.MAX_PATH_FILE_BYTES`` bytes and ``MAX_PATH_FILE_ROWS`` lines of at most
    ``MAX_PATH_LINE_CHARACTERS`` characters, with no NUL byte; all checked before parsing.

    Raises:
        PathError: a missing, unreadable or non-regular file, a symlink loop, a file past a
            size limit, a non-numeric cell, a wrong column count, non-increasing times, a
            sample that reverses, or a path that cannot be tracked; one line naming the file
            and the row.
    """
    if not isinstance(limits, SpeedLimits):
        raise ParameterError(f"limits must be a SpeedLimits, got {show(limits)}")
    ts = _check_ts(ts)
    where, rows, lines = _read_rows(path)
    data = np.array(rows)
    label = os.path.splitext(os.path.basename(where[:-2]))[0]

    def row(j: int) -> str:
        return f"row {lines[j]}"

    try:
        if data.shape[1] == 2:
            array = _check_points(data, bool(closed), where, lines)
            return _spline_trajectory(array, ts, limits, bool(closed), where, label)
        return _timed(data[:, 0], data[:, 1:], ts, limits, bool(closed), where, row, label,
                      "slow the file's timing down or give x, y rows to be timed")
    except ParameterError as e:  # e.g. from the speed profile: every refusal names the file
        if str(e).startswith(where):
            raise
        raise PathError(f"{where}{e}") from None
