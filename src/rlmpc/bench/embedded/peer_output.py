"""Reading what a peer's job wrote, trusting none of it: the JSON result's shape is checked
field by field, and whatever is quoted from a peer is cut to a bounded excerpt.

A peer's Python is someone else's program in someone else's environment: it may write
anything, of any size, to its result file, its stdout and its stderr. The rules here:

- :func:`quote`: one line of at most :data:`~rlmpc.limits.MAX_QUOTED_PEER_CHARACTERS`
  characters (its first and last halves) and, when cut, the size of the whole;
- :func:`read_result`: the result file read only up to
  :data:`~rlmpc.limits.MAX_PEER_RESULT_BYTES`, parsed as a JSON object with a text
  ``status``;
- :func:`numbers`, :func:`flags`, :func:`number`, :func:`texts`: a field of the expected
  type and shape, or :class:`PeerOutputError` naming the field and what it should be.

A :class:`PeerOutputError` never reaches the user as a traceback: the benchmark records the
peer as failed with its one-line reason.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ... import limits
from ..._checks import FloatArray

__all__ = ["PeerOutputError", "field", "flags", "number", "numbers", "quote", "read_excerpt",
           "read_result", "texts"]


class PeerOutputError(ValueError):
    """A peer's result is not what its job script writes; the message is the reason."""


def quote(text: str | bytes, limit: int = limits.MAX_QUOTED_PEER_CHARACTERS) -> str:
    """``text`` as one line of at most about ``limit`` characters: whitespace runs (line
    breaks among them) become one space, control characters their escapes, and a longer
    text keeps its first and last ``limit // 2`` characters around ``[... N bytes in all
    ...]``."""
    if isinstance(text, bytes):
        size = len(text)
        text = text.decode("utf-8", errors="replace")
    else:
        size = len(text.encode("utf-8", errors="replace"))
    line = " ".join(text.split())
    line = "".join(c if c.isprintable() else repr(c)[1:-1] for c in line)
    if len(line) <= limit:
        return line
    half = limit // 2
    return f"{line[:half]} [... {size:,} bytes in all ...] {line[-half:]}"


def read_excerpt(path: Path, limit: int = limits.MAX_QUOTED_PEER_CHARACTERS) -> str:
    """:func:`quote` of a file a peer wrote (its stdout or stderr), reading only its first
    and last ``limit`` bytes whatever its size ("" if it is not there)."""
    try:
        with open(path, "rb") as stream:
            size = stream.seek(0, 2)
            stream.seek(0)
            if size <= 2 * limit:
                return quote(stream.read())
            head = stream.read(limit)
            stream.seek(size - limit)
            tail = stream.read(limit)
    except OSError:
        return ""
    half = limit // 2
    return (f"{quote(head, limit)[:half]} [... {size:,} bytes in all ...] "
            f"{quote(tail, limit)[-half:]}")


def read_result(path: Path) -> dict[str, Any]:
    """The job's JSON result: an object whose ``status`` is a text.

    Raises:
        PeerOutputError: the file is missing, larger than MAX_PEER_RESULT_BYTES, not JSON
            (or nested too deep for the parser), not an object, or without a text status.
    """
    try:
        with open(path, "rb") as stream:
            data = stream.read(limits.MAX_PEER_RESULT_BYTES + 1)
    except OSError as e:
        raise PeerOutputError(f"its result file cannot be read ({quote(str(e), 200)})") from None
    if len(data) > limits.MAX_PEER_RESULT_BYTES:
        raise PeerOutputError(f"its result file is larger than "
                              f"{limits.MAX_PEER_RESULT_BYTES:,} bytes "
                              "(rlmpc.limits.MAX_PEER_RESULT_BYTES)")
    try:
        result = json.loads(data)
    except (ValueError, RecursionError) as e:  # UnicodeDecodeError is a ValueError
        raise PeerOutputError(f"its result is not JSON ({quote(str(e), 200)}): "
                              f"{quote(data, 200)}") from None
    if not isinstance(result, dict):
        raise PeerOutputError(f"its result is a JSON {type(result).__name__}, not an object: "
                              f"{quote(data, 200)}")
    if not isinstance(result.get("status"), str):
        raise PeerOutputError(f"its result has no text 'status': {quote(data, 200)}")
    return result


def field(data: Any, name: str) -> Any:
    """``data[a][b]...`` for ``name`` = ``"a.b"``, each level an object with that key."""
    value = data
    for key in name.split("."):
        if not isinstance(value, dict) or key not in value:
            raise PeerOutputError(f"its result lacks {name!r}")
        value = value[key]
    return value


def _describe(value: Any) -> str:
    return quote(json.dumps(value)[:200], 200) if _jsonable(value) else type(value).__name__


def _jsonable(value: Any) -> bool:
    try:
        json.dumps(value)
    except (TypeError, ValueError, RecursionError):
        return False
    return True


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def numbers(data: Any, name: str, shape: tuple[int, ...], finite: bool = False) -> FloatArray:
    """The field ``name`` as a float64 array of ``shape`` (nested lists of numbers; with
    ``finite``, finite ones)."""
    value = field(data, name)
    what = f"{name!r} must be {' x '.join(map(str, shape))} {'finite ' if finite else ''}numbers"
    rows: list[Any] = [value]
    for size in shape:  # level by level: every element a list of the expected length
        if not all(isinstance(row, list) and len(row) == size for row in rows):
            raise PeerOutputError(f"{what}, got {_describe(value)}")
        rows = [item for row in rows for item in row]
    if not all(_is_number(item) and (not finite or math.isfinite(item)) for item in rows):
        raise PeerOutputError(f"{what}, got {_describe(value)}")
    return np.array(value, dtype=np.float64).reshape(shape)


def flags(data: Any, name: str, length: int) -> list[bool]:
    """The field ``name`` as a list of ``length`` booleans (true/false or 1/0)."""
    value = field(data, name)
    if not (isinstance(value, list) and len(value) == length
            and all(isinstance(item, (bool, int)) and item in (0, 1) for item in value)):
        raise PeerOutputError(f"{name!r} must be {length} true/false values, got "
                              f"{_describe(value)}")
    return [bool(item) for item in value]


def number(data: Any, name: str, low: float = -math.inf) -> float:
    """The field ``name`` as a finite number of at least ``low``."""
    value = field(data, name)
    if not (_is_number(value) and math.isfinite(value) and value >= low):
        raise PeerOutputError(f"{name!r} must be a finite number >= {low:g}, got "
                              f"{_describe(value)}")
    return float(value)


def texts(data: Any, name: str, limit: int = 100) -> dict[str, str]:
    """The field ``name`` as an object of short texts (e.g. the peer's versions), each
    cut to ``limit`` characters; at most 50 of them."""
    value = field(data, name)
    if not (isinstance(value, dict) and len(value) <= 50
            and all(isinstance(v, str) for v in value.values())):
        raise PeerOutputError(f"{name!r} must be an object of texts, got {_describe(value)}")
    return {quote(k, limit): quote(v, limit) for k, v in value.items()}
