"""Argument checks of the set computations, made before any of their work starts.

The set computations (:mod:`rlmpc.sets`) and the tube designs built on them
(:mod:`rlmpc.control.envelope`, :mod:`rlmpc.control.nonlinear_tube`) take numbers, counts
and subdivisions from callers. Each helper here returns the value as the computation uses it
or raises a one-line :class:`~rlmpc.errors.ParameterError` naming the argument, the value,
the allowed range and the fix (a :class:`~rlmpc.errors.SetComputationError` for a closed
loop that is not strictly stable, :func:`check_stable`). A truth value is refused where a number or a count is
expected (``True`` would silently read as 1), and so is text (``"15"``). Sizes are estimated
from the arguments alone and checked against :mod:`rlmpc.limits` before anything is built:
the sub-boxes of a remainder bound (:func:`check_subdivisions`), the cells of an envelope
(:func:`check_cells`) and the linear programs of an invariant feasible set
(:func:`check_feasible_set_size`).
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from .. import limits
from .._checks import FloatArray, as_matrix, as_vector, show
from ..errors import ParameterError, SetComputationError, ShapeError
from .zonotope import Zonotope

__all__ = ["REMAINDER_VARIABLES", "check_box", "check_cells", "check_count",
           "check_feasible_set_size", "check_instance", "check_real", "check_square",
           "check_stable", "check_subdivisions", "check_vector", "check_zonotope"]

# The variables a remainder bound subdivides: e_bar (3), u_bar (2), y (3) and Delta i (2).
REMAINDER_VARIABLES = 10


def check_instance(value: Any, kind: type | tuple[type, ...], name: str, hint: str) -> Any:
    """``value`` if it is a ``kind``; else ParameterError naming what it is and ``hint``."""
    if not isinstance(value, kind):
        kinds = kind if isinstance(kind, tuple) else (kind,)
        wanted = " or ".join(k.__name__ for k in kinds)
        article = "an" if wanted[0] in "AEIOU" else "a"
        raise ParameterError(f"{name} must be {article} {wanted}, got {show(value)} "
                             f"({type(value).__name__}); {hint}")
    return value


def check_zonotope(value: Any, name: str, dimension: int | None = None) -> Zonotope:
    """``value`` if it is a :class:`~rlmpc.sets.zonotope.Zonotope` (in R^``dimension`` if
    given); else ParameterError, or ShapeError for the wrong dimension."""
    check_instance(value, Zonotope, name, "pass a Zonotope, e.g. Zonotope.box(lower, upper)")
    if dimension is not None and value.dim != dimension:
        raise ShapeError(f"{name} must be a zonotope in R^{dimension}, got one in "
                         f"R^{value.dim}; give it in the state's dimension")
    return value


def check_real(value: Any, name: str, low: float = -math.inf, high: float = math.inf,
               low_open: bool = False, high_open: bool = False, hint: str = "") -> float:
    """``value`` as a finite float in the interval from ``low`` to ``high`` (open at a side
    whose flag is set, or that is infinite); a truth value, text, NaN and infinity are
    refused, each with the allowed range and ``hint``."""
    allowed = (f"{'(' if low_open or not math.isfinite(low) else '['}{low:g}, {high:g}"
               f"{')' if high_open or not math.isfinite(high) else ']'}")
    advice = f"; {hint}" if hint else ""
    if isinstance(value, (bool, np.bool_)):
        raise ParameterError(f"{name} must be a number in {allowed}, got the truth value "
                             f"{value!r}{advice}")
    if isinstance(value, (str, bytes, bytearray)):
        raise ParameterError(f"{name} must be a number in {allowed}, got the text "
                             f"{show(value)}; pass the number without quotes{advice}")
    try:
        number = float(value)
    except OverflowError:  # an int past float64
        number = math.inf
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number in {allowed}, got {show(value)} "
                             f"({type(value).__name__}){advice}") from None
    below = number <= low if low_open else number < low
    above = number >= high if high_open else number > high
    if not math.isfinite(number) or below or above:
        raise ParameterError(f"{name} must be a finite number in {allowed}, got "
                             f"{show(value)}{advice}")
    return number


def check_count(value: Any, name: str, high: int, limit: str, low: int = 1,
                hint: str = "") -> int:
    """``value`` as an int in [low, high]; ``limit`` names the constant of
    :mod:`rlmpc.limits` that ``high`` is (or "" for a bound of the argument itself)."""
    where = f" ({limit}, rlmpc.limits)" if limit else ""
    advice = f"; {hint}" if hint else ""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer in [{low:,}, {high:,}]{where}, got "
                             f"{show(value)} ({type(value).__name__}){advice}")
    if not low <= value <= high:
        raise ParameterError(f"{name} must be an integer in [{low:,}, {high:,}]{where}, got "
                             f"{show(value)}{advice}")
    return int(value)


def check_vector(value: Any, name: str, size: int) -> FloatArray:
    """``value`` as a finite float vector of length ``size``; truth values are refused."""
    truth = (bool, np.bool_)
    if isinstance(value, truth) or (isinstance(value, np.ndarray) and value.dtype == np.bool_) or (
            isinstance(value, (list, tuple)) and len(value) == size
            and any(isinstance(v, truth) for v in value)):
        raise ParameterError(f"{name} must be {size} numbers, got the truth value(s) "
                             f"{show(value)}")
    return as_vector(value, name, size)


def check_box(value: Any, name: str, size: int) -> tuple[FloatArray, FloatArray]:
    """``value`` = (lower, upper) as two finite vectors of length ``size``, lower <= upper."""
    if isinstance(value, (str, bytes, bytearray)) or not hasattr(value, "__len__") or len(
            value) != 2:
        raise ParameterError(f"{name} must be a pair (lower, upper) of {size}-vectors, got "
                             f"{show(value)}")
    lower = check_vector(value[0], f"{name} lower", size)
    upper = check_vector(value[1], f"{name} upper", size)
    if np.any(lower > upper):
        raise ParameterError(f"{name} needs lower <= upper, got [{show(lower)}, "
                             f"{show(upper)}]; swap the bounds")
    return lower, upper


def check_square(value: Any, name: str, size: int | None = None) -> FloatArray:
    """``value`` as a finite square matrix (``size`` x ``size`` if given)."""
    matrix = as_matrix(value, name, (-1, -1) if size is None else (size, size))
    if matrix.shape[0] != matrix.shape[1] or matrix.shape[0] == 0:
        raise ShapeError(f"{name} must be a non-empty square matrix, got shape "
                         f"{matrix.shape}")
    return matrix


def check_stable(closed_loop: FloatArray, what: str) -> None:
    """Refuse a closed loop that is not strictly stable: a terminal set's determinedness
    (Gilbert and Tan 1991, Theorem 4.1) needs it, and without it the iteration would only
    run out after all its linear programs. SetComputationError, naming the spectral radius."""
    rho = float(np.max(np.abs(np.linalg.eigvals(closed_loop))))
    if not rho < 1.0:
        raise SetComputationError(
            f"{what} needs a strictly stable A_K, its spectral radius is {rho:.6g} >= 1; use "
            "a stabilising gain K (e.g. the LQR's)")


def _pieces(value: Any, name: str, size: int) -> tuple[int, ...]:
    """One count for all ``size`` variables, or ``size`` counts; at most ``size + 1`` items
    of an iterable are read (an endless one is not walked)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        return (check_count(value, name, limits.MAX_REMAINDER_BOXES, "MAX_REMAINDER_BOXES"),
                ) * size
    if isinstance(value, (str, bytes, bytearray, bool, np.bool_)):
        given: tuple[Any, ...] | None = None
    else:
        try:
            given = tuple(itertools.islice(value, size + 1))
        except TypeError:
            given = None
    if given is None or len(given) != size:
        raise ParameterError(f"{name} must be an integer >= 1 or {size} of them, got "
                             f"{show(value)}")
    return tuple(check_count(p, f"{name}[{j}]", limits.MAX_REMAINDER_BOXES,
                             "MAX_REMAINDER_BOXES") for j, p in enumerate(given))


def _box_cost(boxes: int) -> str:
    seconds = boxes * limits.REMAINDER_SECONDS_PER_BOX
    return (f"about {limits.format_bytes(boxes * limits.REMAINDER_BYTES_PER_BOX)} and "
            f"{seconds:.3g} s of interval arithmetic, estimated")


def check_subdivisions(value: Any, name: str = "subdivisions", cells: int = 1
                       ) -> tuple[int, ...]:
    """The pieces per variable of a remainder bound [e_bar (3), u_bar (2), y (3), Delta i
    (2)], from one int or ten; their product times ``cells`` (the envelope's cells) is the
    number of sub-boxes, checked against ``rlmpc.limits.MAX_REMAINDER_BOXES`` before any is
    made."""
    pieces = _pieces(value, name, REMAINDER_VARIABLES)
    boxes = math.prod(pieces) * cells
    if boxes > limits.MAX_REMAINDER_BOXES:
        per_cell = f" ({math.prod(pieces):,} per cell x {cells:,} cells)" if cells > 1 else ""
        raise ParameterError(
            f"{name} {list(pieces)} give {boxes:,} sub-boxes{per_cell} of the remainder "
            f"bound, more than {limits.MAX_REMAINDER_BOXES:,} (rlmpc.limits."
            f"MAX_REMAINDER_BOXES; {_box_cost(boxes)}); use fewer pieces: the default "
            "subdivides only y, 12 pieces per component on a circle")
    return pieces


def check_cells(value: Any, name: str = "cells") -> tuple[int, int]:
    """Two counts (v_r, omega_r) of envelope cells whose product is at most
    ``rlmpc.limits.MAX_ENVELOPE_CELLS``."""
    if isinstance(value, (str, bytes, bytearray)) or not hasattr(value, "__iter__"):
        raise ParameterError(f"{name} must be two integers >= 1 (cells in v_r and omega_r), "
                             f"got {show(value)}; e.g. cells=(4, 8)")
    given = tuple(itertools.islice(value, 3))
    if len(given) != 2:
        raise ParameterError(f"{name} must be two integers >= 1 (cells in v_r and omega_r), "
                             f"got {show(value)}; e.g. cells=(4, 8)")
    counts = tuple(check_count(c, f"{name}[{j}]", limits.MAX_ENVELOPE_CELLS,
                               "MAX_ENVELOPE_CELLS") for j, c in enumerate(given))
    total = counts[0] * counts[1]
    if total > limits.MAX_ENVELOPE_CELLS:
        seconds = total * limits.ENVELOPE_SECONDS_PER_CELL
        raise ParameterError(
            f"{name} {list(counts)} make {total:,} cells of the envelope, more than "
            f"{limits.MAX_ENVELOPE_CELLS:,} (rlmpc.limits.MAX_ENVELOPE_CELLS; each encloses "
            f"the model on its own grid: about {seconds:.3g} s, estimated); use fewer cells, "
            "e.g. the default (4, 8)")
    return counts[0], counts[1]


def check_feasible_set_size(rows: int, variables: int, states: int, what: str, fix: str,
                            at_least: bool = False) -> None:
    """Refuse an invariant feasible set whose linear programs would each hold more than
    ``rlmpc.limits.MAX_FEASIBLE_SET_ENTRIES`` entries (:func:`rlmpc.limits.
    feasible_set_entries` of the QP's ``rows`` and ``variables``; ``at_least`` when they are
    a lower bound), before any is solved. ``what`` names the QP."""
    entries = limits.feasible_set_entries(rows, variables, states)
    if entries > limits.MAX_FEASIBLE_SET_ENTRIES:
        bound = "at least " if at_least else ""
        raise ParameterError(
            f"{what} needs an invariant feasible set (rlmpc.sets.terminal) whose linear "
            f"programs hold {bound}{entries:,} entries ({2 * (rows + states):,} rows x "
            f"{states + variables} columns), more than {limits.MAX_FEASIBLE_SET_ENTRIES:,} "
            "(rlmpc.limits.MAX_FEASIBLE_SET_ENTRIES; some hundred of them per projection, up "
            f"to 20 projections: minutes of work); {fix}")
