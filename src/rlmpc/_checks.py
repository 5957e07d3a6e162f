"""Validation helpers shared by the parameter objects.

Each helper returns a float64 array (or float) that satisfies its check, or raises a
:class:`~rlmpc.errors.ParameterError` naming the parameter, the value and the fix.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError, ShapeError

FloatArray = NDArray[np.float64]


def as_matrix(value: ArrayLike, name: str, shape: tuple[int, ...]) -> FloatArray:
    """Return ``value`` as a finite float array of exactly ``shape``.

    A dimension given as -1 accepts any size.
    """
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"{name} must be numeric, got {value!r}") from e
    if array.ndim != len(shape) or any(
        want not in (-1, got) for want, got in zip(shape, array.shape)
    ):
        expected = "x".join("any" if s == -1 else str(s) for s in shape)
        raise ShapeError(
            f"{name} must have shape ({expected}), got shape {array.shape}; "
            f"pass a {len(shape)}-D array of that shape"
        )
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"{name} must be finite, got {array.tolist()}")
    return array


def as_vector(value: ArrayLike, name: str, size: int) -> FloatArray:
    """Return ``value`` as a finite float vector of length ``size``."""
    return as_matrix(value, name, (size,))


def check_finite_scalar(value: Any, name: str) -> float:
    """Return ``value`` as a finite float."""
    try:
        number = float(value)
    except (TypeError, ValueError) as e:
        raise ParameterError(f"{name} must be a number, got {value!r}") from e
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


def check_positive_int(value: Any, name: str) -> int:
    """Return ``value`` as an int >= 1 (orders, horizons)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer >= 1, got {value!r}")
    if value < 1:
        raise ParameterError(f"{name} must be an integer >= 1, got {value}")
    return int(value)


def check_symmetric_psd(value: ArrayLike, name: str, size: int, definite: bool) -> FloatArray:
    """Return a symmetric positive semi-definite (or definite) ``size`` x ``size`` matrix."""
    matrix = as_matrix(value, name, (size, size))
    scale = max(1.0, float(np.max(np.abs(matrix))))
    if not np.allclose(matrix, matrix.T, rtol=0.0, atol=1e-12 * scale):
        raise ParameterError(f"{name} must be symmetric, got {matrix.tolist()}; use (M + M.T)/2")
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
    return 0.5 * (matrix + matrix.T)
