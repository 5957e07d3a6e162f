"""The sizes of a condensed QP (:mod:`rlmpc.control.qp`), checked before DAQP sees them.

DAQP's Python module derives the sizes of its C problem from the arrays it is given: n from
H, m from the bounds and the count of simple bounds as ms = m - (rows of C). Bounds for
another horizon than C's rows (a tube designed for 15 steps with a basis of 30) so make ms
negative, and DAQP writes past its arrays. Here the sizes come from one place, the basis and
C, and every array is checked against them first: a mismatch is a
:class:`~rlmpc.errors.ParameterError` naming the array and both shapes.
"""

from __future__ import annotations

import numpy as np

from .._checks import FloatArray
from ..errors import ParameterError

__all__ = ["check_boxes", "daqp_sizes"]


def check_boxes(windows: int, steps: int, m: int, n: int,
                state_bounds: tuple[FloatArray, FloatArray] | None,
                input_bounds: tuple[FloatArray, FloatArray],
                input_step_bounds: tuple[FloatArray, FloatArray] | None) -> None:
    """Every box has one bound per row it bounds: (W, Np, m) for the inputs and input steps
    (one row per horizon step and input), (n,) for the state; else ParameterError, before
    the rows are stacked (a box for another horizon would give C and its bounds different
    row counts)."""
    boxes = [("input", input_bounds, (windows, steps, m))]
    if input_step_bounds is not None:
        boxes.append(("input-step", input_step_bounds, (windows, steps, m)))
    if state_bounds is not None:
        boxes.append(("state", state_bounds, (n,)))
    for name, box, shape in boxes:
        for side, bound in zip(("lower", "upper"), box, strict=True):
            if np.shape(bound) != shape:
                raise ParameterError(
                    f"the {name} box's {side} bounds have shape {np.shape(bound)}, but this QP "
                    f"of horizon {steps} needs {shape} (windows, horizon steps, inputs) for "
                    "inputs or (states,) for the state; build the box for the basis' horizon")


def daqp_sizes(hessian: FloatArray, constraints: FloatArray, upper: FloatArray,
               lower: FloatArray, size: int) -> tuple[int, int, int]:
    """(n, m, ms) of the DAQP problem: n = ``size`` decision variables, m = C's rows, no
    simple bounds (ms = 0). DAQP derives its sizes from the arrays it is given (m from the
    bounds, ms = m - C's rows), so every array is checked against these before one reaches
    its C code: H n x n, C m x n, both bounds m, all float64; else ParameterError."""
    rows = int(constraints.shape[0]) if np.ndim(constraints) == 2 else -1
    expected = {"H": (hessian, (size, size)), "C": (constraints, (rows, size)),
                "upper bounds": (upper, (rows,)), "lower bounds": (lower, (rows,))}
    for name, (array, shape) in expected.items():
        if rows < 1 or np.shape(array) != shape or np.asarray(array).dtype != np.float64:
            raise ParameterError(
                f"the QP's {name} has shape {np.shape(array)} ({np.asarray(array).dtype}) but "
                f"a QP of {size} variables and {max(rows, 0)} rows needs float64 {shape}; its "
                "arrays come from one basis and one set of boxes")
    return size, rows, 0
