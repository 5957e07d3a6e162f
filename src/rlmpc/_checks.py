"""Validation helpers shared by the parameter objects.

Each helper returns a float64 array (or float) that satisfies its check, or raises a
:class:`~rlmpc.errors.ParameterError` naming the parameter, the value and the fix. Values are
echoed through :func:`show`, so a message stays one short line whatever the value.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError, ShapeError
from .limits import SHOWN_CHARACTERS

FloatArray = NDArray[np.float64]

_TEXT, _VALUE, _ITEMS = 0, 1, 2


def _scalar(value: Any, limit: int, style: str) -> str:
    """A value that is not a container, as at most about ``limit`` characters."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool) or value is None:
        return json.dumps(value) if style == "json" else repr(value)
    if isinstance(value, int):
        # str() of an int is quadratic in its digits and refused past 4300 of them: count.
        if value.bit_length() > 4 * limit:
            digits = int(value.bit_length() * 0.30103) + 1
            return f"{'-' if value < 0 else ''}<an integer of about {digits} digits>"
        return str(int(value))
    if isinstance(value, float):
        return json.dumps(value) if style == "json" else repr(value)
    if isinstance(value, (str, bytes, bytearray)):
        head = value[:limit]
        text = json.dumps(head) if style == "json" and isinstance(head, str) else repr(head)
        if len(value) <= limit:
            return text
        return f"{text[:-1]}...{text[-1]} ({len(value)} characters)"
    if isinstance(value, np.ndarray):
        return f"<{value.dtype} array of shape {value.shape}>"
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


def show(value: Any, limit: int = SHOWN_CHARACTERS,
         style: Literal["repr", "json"] = "repr") -> str:
    """``value`` as at most about ``limit`` characters for an error message.

    ``style`` "repr" writes Python literals, "json" JSON (true, null, NaN: the spelling of
    scenario files). Invariant: the work is bounded by ``limit``, not by the value: containers
    are walked with an explicit stack of iterators (no recursion) that stops once ``limit``
    characters are out, so a deep, huge, self-referencing or alias-shared (YAML) structure
    costs O(limit). A cut value ends in "..." and says how many elements it has.
    """
    if isinstance(value, np.ndarray) and value.size <= 4 * limit:
        value = value.tolist()
    parts: list[str] = []
    size = 0
    stack: list[tuple[int, Any]] = [(_VALUE, value)]
    while stack and size <= limit:
        kind, item = stack.pop()
        if kind == _TEXT:
            piece = item
        elif kind == _ITEMS:
            iterator, close, first, pairs = item
            try:
                element = next(iterator)
            except StopIteration:
                piece = close
            else:
                stack.append((_ITEMS, (iterator, close, False, pairs)))
                piece = "" if first else ", "
                if pairs:
                    stack += [(_VALUE, element[1]), (_TEXT, ": "), (_VALUE, element[0])]
                else:
                    stack.append((_VALUE, element))
        elif isinstance(item, np.ndarray) and item.size <= 4 * limit:
            stack.append((_VALUE, item.tolist()))
            continue
        elif isinstance(item, (list, tuple, dict, set, frozenset)):
            pairs = isinstance(item, dict)
            if style == "json" or isinstance(item, list):
                piece, close = ("{", "}") if pairs else ("[", "]")
            elif isinstance(item, tuple):
                piece, close = "(", ",)" if len(item) == 1 else ")"
            else:
                piece, close = "{", "}"
            stack.append((_ITEMS, (iter(item.items() if pairs else item), close, True, pairs)))
        else:
            piece = _scalar(item, limit, style)
        parts.append(piece)
        size += len(piece)
    text = "".join(parts)
    if not stack:
        return text
    count = ""
    if isinstance(value, (list, tuple, dict, set, frozenset)):
        noun = "entr" if isinstance(value, dict) else "element"
        plural = ("ies" if noun == "entr" else "s") if len(value) != 1 else (
            "y" if noun == "entr" else "")
        count = f" ({len(value)} {noun}{plural})"
    return text[:limit] + "..." + count


def as_matrix(value: ArrayLike, name: str, shape: tuple[int, ...]) -> FloatArray:
    """Return ``value`` as a finite float array of exactly ``shape``.

    A dimension given as -1 accepts any size.
    """
    if isinstance(value, (str, bytes, bytearray)):
        raise ShapeError(f"{name} must be numeric, got the text {show(value)}; pass numbers")
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ShapeError(f"{name} must be numeric, got {show(value)}") from None
    if array.ndim != len(shape) or any(
        want not in (-1, got) for want, got in zip(shape, array.shape)
    ):
        expected = "x".join("any" if s == -1 else str(s) for s in shape)
        raise ShapeError(
            f"{name} must have shape ({expected}), got shape {array.shape}; "
            f"pass a {len(shape)}-D array of that shape"
        )
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"{name} must be finite, got {show(array)}")
    return array


def as_vector(value: ArrayLike, name: str, size: int) -> FloatArray:
    """Return ``value`` as a finite float vector of length ``size``."""
    return as_matrix(value, name, (size,))


def check_finite_scalar(value: Any, name: str) -> float:
    """Return ``value`` as a finite float.

    Text is refused although ``float("0.9")`` would read it: a number given as a string is
    a mistake upstream (a quoted value in a file, an unparsed argument), not a number.
    """
    if isinstance(value, (str, bytes, bytearray)):
        raise ParameterError(f"{name} must be a number, got the text {show(value)}; "
                             "pass the number without quotes")
    try:
        number = float(value)
    except OverflowError:
        raise ParameterError(f"{name} must be finite, got {show(value)}") from None
    except (TypeError, ValueError) as e:
        raise ParameterError(f"{name} must be a number, got {show(value)}") from e
    if not np.isfinite(number):
        raise ParameterError(f"{name} must be finite, got {number}")
    return number


def check_positive(value: Any, name: str, unit: str = "") -> float:
    """Return ``value`` as a float > 0."""
    number = check_finite_scalar(value, name)
    if number <= 0.0:
        raise ParameterError(f"{name} must be > 0{unit and ' ' + unit}, got {number}")
    return number


def check_in_unit_interval(value: Any, name: str) -> float:
    """Return ``value`` as a float in [0, 1) (slip ratios, Laguerre poles)."""
    number = check_finite_scalar(value, name)
    if not 0.0 <= number < 1.0:
        raise ParameterError(f"{name} must lie in [0, 1), got {number}")
    return number


def check_positive_int(value: Any, name: str, high: int | None = None,
                       cost: Callable[[int], str] | None = None) -> int:
    """Return ``value`` as an int >= 1 (orders, horizons), and <= ``high`` if given.

    ``cost(value)`` says what a value past ``high`` would take (e.g. its memory); it is
    called only on such a value, which is never built.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer >= 1, got {show(value)}")
    if value < 1:
        raise ParameterError(f"{name} must be an integer >= 1, got {show(value)}")
    if high is not None and value > high:
        reason = f" ({cost(int(value))})" if cost is not None else ""
        raise ParameterError(f"{name} must be an integer in [1, {high:,}] (rlmpc.limits), got "
                             f"{show(value)}{reason}")
    return int(value)


def check_symmetric_psd(value: ArrayLike, name: str, size: int, definite: bool) -> FloatArray:
    """Return a symmetric positive semi-definite (or definite) ``size`` x ``size`` matrix,
    read-only.

    Evaluated under ``np.errstate``: entries too large for float64 arithmetic (M + M.T or the
    eigenvalues overflowing) are refused with one error instead of RuntimeWarnings. A
    matrix accepted once is not checked again (a problem, its LQR and every re-design check
    the same weights): the result is kept for the exact bytes of the matrix (the last
    ``_CHECKED_WEIGHTS``), so the same input always gives the same array.
    """
    matrix = as_matrix(value, name, (size, size))
    return _checked_weight(matrix.tobytes(), size, definite, name)


_CHECKED_WEIGHTS = 32


@functools.lru_cache(maxsize=_CHECKED_WEIGHTS)  # a refusal raises and is not kept
def _checked_weight(entries: bytes, size: int, definite: bool, name: str) -> FloatArray:
    """:func:`check_symmetric_psd` of the float64 matrix with these C-order bytes."""
    matrix = np.frombuffer(entries, dtype=np.float64).reshape(size, size).copy()
    largest = float(np.max(np.abs(matrix)))
    with np.errstate(all="ignore"):
        symmetric = 0.5 * (matrix + matrix.T)
        lowest = float(np.min(np.linalg.eigvalsh(symmetric))) if np.all(
            np.isfinite(symmetric)) else float("nan")
    if not np.isfinite(lowest):
        raise ParameterError(f"{name} has entries up to {largest:.3g}, too large for float64 "
                             "arithmetic; scale the weights down")
    scale = max(1.0, largest)
    if not np.allclose(matrix, matrix.T, rtol=0.0, atol=1e-12 * scale):
        raise ParameterError(f"{name} must be symmetric, got {show(matrix)}; use (M + M.T)/2")
    with np.errstate(all="ignore"):
        lowest = float(np.min(np.linalg.eigvalsh(matrix)))
    if definite and lowest <= 1e-12 * scale:
        raise ParameterError(
            f"{name} must be positive definite, its smallest eigenvalue is {lowest:.3g}; "
            "add a positive multiple of the identity"
        )
    if not definite and lowest < -1e-12 * scale:
        raise ParameterError(
            f"{name} must be positive semi-definite, its smallest eigenvalue is {lowest:.3g}"
        )
    symmetric.setflags(write=False)
    return symmetric
