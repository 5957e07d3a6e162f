"""Outward-rounded interval arithmetic on numpy arrays, for rigorous enclosures.

An :class:`Interval` holds arrays ``lo <= hi`` (any common shape: one entry per sub-box of
a subdivided domain). Every operation returns an interval that contains every real result
of the operation on real numbers inside the operands (Moore, "Interval Analysis", 1966;
Moore, Kearfott and Cloud, "Introduction to Interval Analysis", SIAM 2009, ch. 2-3).

Rounding. numpy's float64 ``+``, ``-``, ``*`` and ``/`` are IEEE 754 operations rounded to
nearest, so each computed endpoint is within half an ulp of the real one; stepping it one
ulp outwards (``np.nextafter`` towards -inf / +inf) encloses the real value. That is the
"directed rounding by one ulp" of Moore, Kearfott and Cloud (sec. 3.4), slightly wider
than true directed rounding and as rigorous.

Bounds. An interval given by a caller (``Interval(lo, hi)``, :meth:`Interval.point`,
:meth:`Interval.rational`) has finite bounds, not NaN, with ``lo <= hi``; anything else is
refused with a :class:`~rlmpc.errors.ParameterError` naming the entry. Infinite bounds are
refused because IEEE arithmetic on them breaks the enclosure (``0 * inf`` is NaN, and an
interval with a NaN bound encloses nothing), and the enclosures here are of bounded
boxes. The result of an operation is not checked again (a valid operand gives a valid
result); one that overflows float64 gets an infinite bound, which still encloses the real
result, and the caller checks what it keeps (:mod:`rlmpc.sets.remainder` refuses a bound
that is not finite).

Elementary functions are not taken from libm (whose error bound is platform-dependent):
sin, cos and the functions sin(x)/x, (1 - cos x)/x and their derivatives are power
series in ``t = x^2`` evaluated by Horner's rule in interval arithmetic, with
coefficients that are exact rationals enclosed by one-ulp intervals and the series' tail
bounded by a geometric series (:func:`_series`). sin and cos of a wide interval use
monotonicity on [-pi/2, pi/2] (sin) and [0, pi] (|x| for cos), evaluated at the
endpoints; outside those ranges the series form alone is used (still rigorous, wider).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from .._checks import FloatArray, show
from ..errors import ParameterError, SetComputationError, ShapeError

__all__ = ["Interval"]

_NEG, _POS = -np.inf, np.inf
SERIES_TERMS = 12  # terms of each power series in t = x^2 before the tail bound
SERIES_LIMIT = 16.0  # |x|^2 up to which the series are used (tail ratio <= 16/(26*27))


_LARGEST = float(np.finfo(np.float64).max)


def _bound(value: FloatArray | float, which: str) -> FloatArray:
    """``value`` as a float64 array of finite entries, or ParameterError naming the entry."""
    if isinstance(value, (str, bytes, bytearray)):
        raise ParameterError(f"an interval's {which} bound must be numeric, got the text "
                             f"{show(value)}; pass numbers")
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"an interval's {which} bound must be numeric, got "
                             f"{show(value)}") from None
    finite = np.isfinite(array)
    if not np.all(finite):
        where = np.unravel_index(int(np.argmin(finite)), finite.shape)
        entry = f" at entry {tuple(int(i) for i in where)}" if array.ndim else ""
        raise ParameterError(
            f"an interval's {which} bound must be finite, got {float(array[where])!r}{entry}; "
            "NaN and infinite bounds are refused (their products are undefined): give "
            "finite bounds")
    return array


def _down(x: FloatArray) -> FloatArray:
    return np.nextafter(x, _NEG)


def _up(x: FloatArray) -> FloatArray:
    return np.nextafter(x, _POS)


class Interval:
    """``[lo, hi]`` elementwise; build with ``Interval(lo, hi)`` or :meth:`point`.

    Invariant: ``lo <= hi`` entrywise, neither NaN; given bounds are finite (module
    docstring, "Bounds")."""

    __slots__ = ("lo", "hi")
    __array_priority__ = 1000  # numpy scalars on the left defer to our operators

    def __init__(self, lo: FloatArray | float, hi: FloatArray | float) -> None:
        self.lo = _bound(lo, "lower")
        self.hi = _bound(hi, "upper")
        try:
            np.broadcast_shapes(self.lo.shape, self.hi.shape)
        except ValueError:
            raise ShapeError(f"an interval's bounds must have one shape, got lower "
                             f"{self.lo.shape} and upper {self.hi.shape}") from None
        inverted = self.lo > self.hi
        if np.any(inverted):
            where = np.unravel_index(int(np.argmax(inverted)), inverted.shape)
            low = float(np.broadcast_to(self.lo, inverted.shape)[where])
            high = float(np.broadcast_to(self.hi, inverted.shape)[where])
            entry = f" at entry {tuple(int(i) for i in where)}" if inverted.ndim else ""
            raise ParameterError(
                f"an interval needs lower <= upper, got [{low!r}, {high!r}]{entry}; swap the "
                "bounds")

    @classmethod
    def _of(cls, lo: FloatArray, hi: FloatArray) -> Interval:
        """The result of an operation on valid intervals, not checked again (module
        docstring, "Bounds"): outward rounding keeps ``lo <= hi``."""
        interval = object.__new__(cls)
        interval.lo = np.asarray(lo, dtype=np.float64)
        interval.hi = np.asarray(hi, dtype=np.float64)
        return interval

    @classmethod
    def point(cls, x: FloatArray | float) -> Interval:
        """The degenerate interval [x, x] of a float (exact: x is a float)."""
        x = _bound(x, "point")
        return cls._of(x, x.copy())

    @classmethod
    def rational(cls, value: Fraction | int) -> Interval:
        """An enclosure of a rational number (one ulp each way around its rounding).

        ``float(value)`` is the correctly rounded float (Python rounds an exact quotient of
        integers to nearest), so one ulp each way encloses the real value. A value at or past
        the largest float has no finite enclosure and is refused (module docstring)."""
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, Fraction)):
            raise ParameterError(f"Interval.rational takes an int or a Fraction, got "
                                 f"{show(value)} ({type(value).__name__}); use Interval.point "
                                 "for a float")
        try:
            f = float(value)
        except OverflowError:
            f = math.inf
        if not abs(f) < _LARGEST:
            raise ParameterError(
                f"Interval.rational({show(value)}) lies beyond the float64 range (|x| < "
                f"{_LARGEST:.6g}): its outward-rounded enclosure would have an infinite "
                "bound; scale the quantity down")
        return cls._of(_down(np.float64(f)), _up(np.float64(f)))

    def __repr__(self) -> str:
        return f"Interval({self.lo!r}, {self.hi!r})"

    @property
    def mid(self) -> FloatArray:
        return 0.5 * (self.lo + self.hi)

    @property
    def magnitude(self) -> FloatArray:
        """max |x| over the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def _wrap(self, other: Interval | FloatArray | float) -> Interval:
        return other if isinstance(other, Interval) else Interval.point(other)

    def __add__(self, other: Interval | FloatArray | float) -> Interval:
        o = self._wrap(other)
        return Interval._of(_down(self.lo + o.lo), _up(self.hi + o.hi))

    __radd__ = __add__

    def __neg__(self) -> Interval:
        return Interval._of(-self.hi, -self.lo)

    def __sub__(self, other: Interval | FloatArray | float) -> Interval:
        o = self._wrap(other)
        return Interval._of(_down(self.lo - o.hi), _up(self.hi - o.lo))

    def __rsub__(self, other: Interval | FloatArray | float) -> Interval:
        return self._wrap(other) - self

    def __mul__(self, other: Interval | FloatArray | float) -> Interval:
        o = self._wrap(other)
        products = np.stack(np.broadcast_arrays(self.lo * o.lo, self.lo * o.hi,
                                                self.hi * o.lo, self.hi * o.hi))
        return Interval._of(_down(products.min(axis=0)), _up(products.max(axis=0)))

    __rmul__ = __mul__

    def __truediv__(self, other: Interval | FloatArray | float) -> Interval:
        """Division by an interval that does not contain 0."""
        o = self._wrap(other)
        if np.any((o.lo <= 0.0) & (o.hi >= 0.0)):
            raise SetComputationError("interval division by an interval containing 0")
        quotients = np.stack(np.broadcast_arrays(self.lo / o.lo, self.lo / o.hi,
                                                 self.hi / o.lo, self.hi / o.hi))
        return Interval._of(_down(quotients.min(axis=0)), _up(quotients.max(axis=0)))

    def square(self) -> Interval:
        """x^2 (tighter than x * x when the interval holds 0)."""
        low, high = np.abs(self.lo), np.abs(self.hi)
        inside = (self.lo <= 0.0) & (self.hi >= 0.0)
        smallest = np.where(inside, 0.0, np.minimum(low, high))
        return Interval._of(np.where(inside, 0.0, _down(smallest * smallest)),
                        _up(np.maximum(low, high) ** 2))

    def hull(self, other: Interval) -> Interval:
        return Interval._of(np.minimum(self.lo, other.lo), np.maximum(self.hi, other.hi))

    def contains(self, x: FloatArray | float) -> FloatArray:
        return (self.lo <= x) & (x <= self.hi)


def _coefficients(rule: object) -> list[Interval]:
    return [Interval.rational(rule(k)) for k in range(SERIES_TERMS + 2)]  # type: ignore[operator]


# sum_k c_k t^k with t = x^2, each an entire function of t:
_SIN_OVER_X = _coefficients(lambda k: Fraction((-1) ** k, math.factorial(2 * k + 1)))
_ONE_MINUS_COS_OVER_X2 = _coefficients(lambda k: Fraction((-1) ** k, math.factorial(2 * k + 2)))
# d/dx (sin x / x) = x * sum_k (-1)^(k+1) (2k+2) / (2k+3)! t^k
_DSINC_OVER_X = _coefficients(lambda k: Fraction((-1) ** (k + 1) * (2 * k + 2),
                                                 math.factorial(2 * k + 3)))
# d/dx ((1 - cos x) / x) = sum_k (-1)^k (2k+1) / (2k+2)! t^k
_DCOSC = _coefficients(lambda k: Fraction((-1) ** k * (2 * k + 1), math.factorial(2 * k + 2)))


def _series(coefficients: list[Interval], t: Interval) -> Interval:
    """``sum_k c_k t^k`` for ``0 <= t <= SERIES_LIMIT``: Horner on the first SERIES_TERMS
    terms, plus the tail ``|sum_{k>=K} c_k t^k| <= |c_K| T^K / (1 - q)``, where
    ``q = T * |c_{K+1}| / |c_K|`` bounds the ratio of successive terms (for these factorial
    series the ratios |c_{k+1}/c_k| decrease with k, so the one at K bounds them all)."""
    top = float(np.max(t.hi)) if t.hi.size else 0.0
    if not top <= SERIES_LIMIT:
        raise SetComputationError(
            f"an angle of the remainder bound reaches |x| = {math.sqrt(top):.3g} rad, beyond "
            f"the {math.sqrt(SERIES_LIMIT):g} rad its series are used for; use a smaller "
            "region or a shorter sample time")
    k = SERIES_TERMS
    value = coefficients[k - 1]
    for c in reversed(coefficients[: k - 1]):
        value = value * t + c
    c_k = float(coefficients[k].magnitude)
    ratio = top * float(coefficients[k + 1].magnitude) / c_k
    ratio = float(_up(np.float64(ratio)) * (1 + 1e-12))
    if ratio >= 0.5:  # cannot happen below SERIES_LIMIT; kept as a guard
        raise SetComputationError("power-series tail bound does not converge")
    tail = float(_up(np.float64(c_k * top ** k / (1.0 - ratio))) * (1 + 1e-12))
    return value + Interval._of(-tail, tail)


def sinc(x: Interval) -> Interval:
    """sin(x) / x (1 at x = 0)."""
    return _series(_SIN_OVER_X, x.square())


def cosc(x: Interval) -> Interval:
    """(1 - cos x) / x (0 at x = 0)."""
    return x * _series(_ONE_MINUS_COS_OVER_X2, x.square())


def sinc_derivative(x: Interval) -> Interval:
    """d/dx sin(x) / x."""
    return x * _series(_DSINC_OVER_X, x.square())


def cosc_derivative(x: Interval) -> Interval:
    """d/dx (1 - cos x) / x."""
    return _series(_DCOSC, x.square())


def _sin_series(x: Interval) -> Interval:
    return x * sinc(x)


def _cos_series(x: Interval) -> Interval:
    return 1.0 - x * cosc(x)


def sin(x: Interval) -> Interval:
    """sin over the interval: monotone on [-pi/2, pi/2] (endpoints enclosed by series)."""
    series = _sin_series(x)
    half_pi = 1.5707963  # below pi/2
    monotone = (x.lo >= -half_pi) & (x.hi <= half_pi)
    low, high = _sin_series(Interval.point(x.lo)), _sin_series(Interval.point(x.hi))
    return Interval._of(np.where(monotone, np.maximum(low.lo, series.lo), series.lo),
                        np.where(monotone, np.minimum(high.hi, series.hi), series.hi))


def cos(x: Interval) -> Interval:
    """cos over the interval: cos(x) = cos(|x|), decreasing in |x| on [0, pi]."""
    series = _cos_series(x)
    pi_low = 3.1415926  # below pi
    inside = (x.lo <= 0.0) & (x.hi >= 0.0)
    near = np.where(inside, 0.0, np.minimum(np.abs(x.lo), np.abs(x.hi)))
    far = x.magnitude
    monotone = far <= pi_low
    high = _cos_series(Interval.point(near))
    low = _cos_series(Interval.point(far))
    return Interval._of(np.where(monotone, np.maximum(low.lo, series.lo), series.lo),
                        np.where(monotone, np.minimum(np.minimum(high.hi, 1.0), series.hi),
                                 np.minimum(series.hi, 1.0)))
