"""What ``rlmpc export`` checks before it writes, and the tolerances it writes by precision.

Checked, in this order, each refusal one :class:`~rlmpc.errors.ParameterError` line:

1. the arguments (:func:`check_arguments`): the precision, a prefix that is a lower-case C
   identifier (so two prefixes never share an include guard or a macro, whose names are its
   upper case), the ``--out`` folder (it must not exist; its name must fit the file
   system), the flash budget;
2. the designed controller (:func:`check_design`): every QP within the C step's
   ``RLMPC_MAX_SIZE`` decision variables (:data:`~rlmpc.limits.EXPORT_MAX_VARIABLES`), the
   outputs within ``RLMPC_MAX_OUTPUTS``, the conditioning of every QP's Hessian within
   :data:`~rlmpc.limits.MAX_EXPORT_CONDITION` (where the C and the Python step are measured
   to agree to 1e-12 rad/s), and the estimated flash within the budget.

Tolerances by precision (eps: the precision's machine epsilon, kappa the largest condition
number of the QPs' Hessians, W = max(|w_min|, |w_max|) the wheel box's largest speed):

- ``make check`` (:func:`test_tolerance`): eps kappa W rad/s, the first-order bound on a QP
  solution's error when its data are rounded to relative size eps, in wheel-speed units;
- the command guard's "saturated" (:func:`guard_tolerance`): in double the library's
  :data:`~rlmpc.control.step.GUARD_TOLERANCE`; in float the optimality re-check's slack on
  the command rows, 10 tol (1 + widest row), tol = ``FLOAT_PRIMAL_TOLERANCE``: a plan the
  re-check accepts may sit that far outside the wheel box, and the guard moving it back is
  rounding, not saturation.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .. import limits
from ..control.design import ControllerDesign, QPDesign, WindowSourceDesign, streaming_design
from ..control.layout import layout
from ..control.qp import SLACK_FACTOR
from ..control.sample_model import REFERENCE_WIDTH, sample_model
from ..control.step import GUARD_TOLERANCE
from ..errors import ParameterError

__all__ = ["FLOAT_PRIMAL_TOLERANCE", "ExportSize", "Precision", "check_arguments",
           "check_design", "condition_number", "estimate_size", "guard_tolerance",
           "test_tolerance"]

Precision = Literal["double", "float"]
FLOAT_PRIMAL_TOLERANCE = 1e-5  # DAQP's primal tolerance and the re-check's base in float
_PREFIX = re.compile(r"[a-z][a-z0-9_]{0,30}")
_BYTES = {"double": 8, "float": 4}
_EPS = {"double": float(np.finfo(np.float64).eps), "float": float(np.finfo(np.float32).eps)}
# characters of one constant in the generated .c: a hex literal of up to 24 characters
# (-0x1.fffffffffffffp-1022) and ", "
_CHARACTERS_PER_CONSTANT = 26
_WINDOW_CHUNK = 256  # windows whose Hessians are formed at once (bounded memory)


def test_tolerance(precision: Precision, condition: float, wheel: float) -> float:
    """``make check``'s default tolerance, rad/s: eps kappa W (module docstring)."""
    return _EPS[precision] * condition * wheel


test_tolerance.__test__ = False  # type: ignore[attr-defined]  # not a pytest test


def guard_tolerance(precision: Precision, design: ControllerDesign) -> float:
    """How far the guard may move a command, rad/s, without calling it saturated."""
    if precision == "double":
        return GUARD_TOLERANCE
    span = design.wheel_upper - design.wheel_lower
    widest = max(span, 2.0 * design.wheel_step)
    return SLACK_FACTOR * FLOAT_PRIMAL_TOLERANCE * (1.0 + widest)


def _check_name_fits(out: Path) -> None:
    folder = out.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        longest = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        longest = 255
    if len(os.fsencode(out.name)) > longest:
        raise ParameterError(
            f"--out {str(out)[:80]!r}: its name has {len(os.fsencode(out.name))} bytes, more "
            f"than the {longest} this file system holds; give a shorter folder name")


def check_arguments(out: str | os.PathLike[str], precision: str, prefix: object,
                    max_flash: object) -> Path:
    """Refuse bad export arguments (module docstring, step 1); returns ``out`` as a Path."""
    if precision not in _BYTES:
        raise ParameterError(f"precision must be 'double' or 'float', got {precision!r}")
    if not isinstance(prefix, str) or not _PREFIX.fullmatch(prefix):
        raise ParameterError(
            f"prefix must be a lower-case C identifier of at most 31 characters (a-z first, "
            f"then a-z, 0-9, _: the include guard and the macros are its upper case, so "
            f"prefixes differing only in case would share them), got {str(prefix)[:40]!r}; "
            "e.g. 'robot1_'")
    if (not isinstance(max_flash, int) or isinstance(max_flash, bool)
            or not 1 <= max_flash <= limits.MAX_EXPORT_FLASH):
        raise ParameterError(
            f"max_flash must be a whole number of bytes in [1, {limits.MAX_EXPORT_FLASH:,}] "
            f"(rlmpc.limits.MAX_EXPORT_FLASH), got {str(max_flash)[:40]}")
    path = Path(out)
    if os.path.lexists(path):
        kind = "a folder" if path.is_dir() else "a file"
        raise ParameterError(
            f"--out {str(path)[:80]} exists ({kind}); the export writes a new folder and "
            "replaces nothing: give a path that does not exist")
    if path.parent.exists() and not path.parent.is_dir():
        raise ParameterError(f"--out {str(path)[:80]}: {str(path.parent)[:80]} is a file, "
                             "not a folder")
    _check_name_fits(path)
    return path


def _arrays(value: Any) -> Iterator[np.ndarray]:
    """Every array of a design value, walking its field table (children included)."""
    for f in layout(type(value)):
        got = getattr(value, f.name)
        if f.kind == "array" and got is not None:
            yield got
        elif f.kind in ("pointer", "embedded") and got is not None:
            yield from _arrays(got)


@dataclass(frozen=True)
class ExportSize:
    """The estimated size of an export: constants, their flash and the .c that holds them."""

    constants: int
    constant_bytes: int  # the const tables in flash
    flash_bytes: int     # with the step's and DAQP's code (limits.EXPORT_CODE_BYTES)
    source_bytes: int    # the generated <prefix>controller.c


def estimate_size(design: ControllerDesign, precision: Precision) -> ExportSize:
    """Count the design's constants (every array it holds) and what they take."""
    constants = sum(int(array.size) for array in _arrays(design))
    constant_bytes = constants * _BYTES[precision]
    return ExportSize(constants, constant_bytes, constant_bytes + limits.EXPORT_CODE_BYTES,
                      constants * _CHARACTERS_PER_CONSTANT + 16_384)


def _window_hessians(design: ControllerDesign, source: WindowSourceDesign, size: int,
                     first: int, count: int) -> np.ndarray:
    """H of windows first..first+count-1 of a trajectory's QP, as window.c condenses them:
    G_j = A(w+j) G_{j-1} + B(w+j) L_j, H = sum_j G_j' W_j G_j + L' Rbar L, W_j = Q (P at
    j = Np - 1), A(k), B(k) from the reference samples (rlmpc.control.sample_model)."""
    n, m, horizon = 3, 2, source.horizon
    assert design.model is not None  # a trajectory's design carries its error model
    reference = design.reference.reshape(-1, REFERENCE_WIDTH)
    input_map = source.input_map.reshape(horizon * m, size)
    q = source.q.reshape(n, n)
    p = source.p.reshape(n, n)
    hessian = np.broadcast_to(source.input_cost.reshape(size, size),
                              (count, size, size)).copy()
    response = np.zeros((count, n, size))
    for j in range(horizon):
        rows = reference[first + j:first + j + count]
        a, b = sample_model(design.model, rows[:, 0], rows[:, 1])
        response = a @ response + b @ input_map[j * m:(j + 1) * m]
        weight = p if j == horizon - 1 else q
        hessian += np.swapaxes(response, 1, 2) @ (weight @ response)
    return hessian


def _qp_condition(design: ControllerDesign, qp: QPDesign) -> float:
    size, source = qp.size, qp.source
    if source is None:
        assert qp.hessian is not None  # the design's table: given where there is no source
        hessians = qp.hessian.reshape(-1, size, size)
        return float(np.max(np.linalg.cond(hessians)))
    worst, windows = 1.0, qp.windows
    for first in range(0, windows, _WINDOW_CHUNK):
        count = min(_WINDOW_CHUNK, windows - first)
        worst = max(worst, float(np.max(np.linalg.cond(
            _window_hessians(design, source, size, first, count)))))
    return worst


def condition_number(design: ControllerDesign) -> float:
    """The largest condition number of the Hessians of the design's QPs (every window); a
    relaxed QP shares its QP's Hessian, so it is not formed twice."""
    values = [_qp_condition(design, f.qp) for f in design.followers()]
    return max(values) if np.all(np.isfinite(values)) else float("inf")


def check_design(design: ControllerDesign, precision: Precision, max_flash: int,
                 what: str, streaming: bool = False) -> tuple[ExportSize, float]:
    """Refuse a designed controller the C step cannot carry exactly (module docstring, step
    2); returns its estimated size (``streaming``: without the reference, which the caller
    passes to each step) and the condition number kappa (every window of the reference)."""
    largest = max(qp.size for qp in design.qps() if qp is not None)
    if largest > limits.EXPORT_MAX_VARIABLES:
        raise ParameterError(
            f"{what} has {largest} decision variables; the exported C step holds at most "
            f"{limits.EXPORT_MAX_VARIABLES} (RLMPC_MAX_SIZE, rlmpc.limits."
            "EXPORT_MAX_VARIABLES): lower the Laguerre orders (sum of orders) to export it")
    if design.outputs > limits.EXPORT_MAX_OUTPUTS:
        raise ParameterError(f"{what} has {design.outputs} outputs; the C step holds at most "
                             f"{limits.EXPORT_MAX_OUTPUTS} (RLMPC_MAX_OUTPUTS)")
    size = estimate_size(streaming_design(design) if streaming else design, precision)
    if size.flash_bytes > max_flash:
        raise ParameterError(
            f"{what} would take about {limits.format_bytes(size.flash_bytes)} of flash in "
            f"{precision} ({size.constants:,} constants, {limits.format_bytes(size.constant_bytes)}"
            f", and about {limits.format_bytes(limits.EXPORT_CODE_BYTES)} of code), more than "
            f"--max-flash {max_flash:,} B; shorten the reference (fewer samples or laps), use "
            "--precision float, or raise --max-flash to the target's flash")
    kappa = condition_number(design)
    if not kappa <= limits.MAX_EXPORT_CONDITION:
        raise ParameterError(
            f"{what}: its QP's Hessian has condition number {kappa:.3g}, more than "
            f"{limits.MAX_EXPORT_CONDITION:.0e} (rlmpc.limits.MAX_EXPORT_CONDITION), where the "
            "C step no longer matches the Python step to 1e-12 rad/s; move the Laguerre pole "
            "away from 1, or use fewer Laguerre orders or a shorter horizon")
    return size, kappa
