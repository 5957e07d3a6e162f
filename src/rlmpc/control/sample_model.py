"""What a sample of the reference gives the step: its error model and its input box.

Along a trajectory the designed controller stores per sample only the reference,
``[v_r(k), omega_r(k), w_ff_l(k), w_ff_r(k)]`` (:data:`REFERENCE_WIDTH` numbers), and the step
computes from it, with the constants of the design, the two things that vary:

* :func:`sample_model`: A(k), B(k) of the linearised error model (paper Eqs. 5-6, with the
  sign convention of :mod:`rlmpc.model.error_model`: e = R(theta)(q_r - q) in the robot
  frame and the feedback ADDED to the feedforward, so B_c = -r [[(1-i_l)/2, (1-i_r)/2],
  [0, 0], [-(1-i_l)/h, (1-i_r)/h]]);
* :func:`input_box`: the feedback's box U(k) = [w_min, w_max] - w_ff(k), tightened
  (robust: by K Z) and possibly clamped to a region (certified tubes).

The C step has functions of the same names (``_native/controller/sample_model.c``), operation
for operation the same, so the Python and the C step agree to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray
from .design import ErrorModelDesign, InputBoxDesign
from .layout import CONSTANTS

__all__ = ["REFERENCE_WIDTH", "REMAINDER_SERIES", "SERIES_LIMIT", "SINC_SERIES",
           "VERSINE_SERIES", "input_box", "sample_model", "turn_integrals"]

REFERENCE_WIDTH = CONSTANTS["reference_width"][0]  # v_r m/s, omega_r rad/s, w_ff_l, w_ff_r rad/s
SERIES_LIMIT = 0.5  # |omega_r Ts| below this: the integrals by their Taylor series


def _factorial(n: int) -> float:
    return float(math.factorial(n))  # exact: every factorial used here is a double


# Taylor coefficients in x^2 (Horner from the last) of, with x = omega_r Ts,
#   sin(x)/x, (1 - cos x)/x^2 and (x - sin x)/x^3; nine terms each: below |x| = 0.5 the
#   first term left out is under 1e-22. rlmpc_fields.h carries them to the C step.
SINC_SERIES = tuple((-1.0) ** k / _factorial(2 * k + 1) for k in range(9))
VERSINE_SERIES = tuple((-1.0) ** k / _factorial(2 * k + 2) for k in range(9))
REMAINDER_SERIES = tuple((-1.0) ** k / _factorial(2 * k + 3) for k in range(9))


def _horner(coefficients: tuple[float, ...], x2: FloatArray) -> FloatArray:
    total = np.full_like(x2, coefficients[-1])
    for c in coefficients[-2::-1]:
        total = total * x2 + c
    return total


def turn_integrals(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(f1, f2, f3, f4) of x = omega_r Ts (module constants): sin(x)/x, (1 - cos x)/x,
    (x - sin x)/x^2, (1 - cos x)/x^2, by their Taylor series for |x| < :data:`SERIES_LIMIT`
    (no cancellation near x = 0) and directly elsewhere (1 - cos x as 2 sin^2(x/2))."""
    x = np.asarray(x, dtype=np.float64)
    x2 = x * x
    series = np.abs(x) < SERIES_LIMIT
    f1, f2 = _horner(SINC_SERIES, x2), x * _horner(VERSINE_SERIES, x2)
    f3, f4 = x * _horner(REMAINDER_SERIES, x2), _horner(VERSINE_SERIES, x2)
    if not series.all():
        far = ~series
        y = x[far]
        s = np.sin(y)
        half = np.sin(0.5 * y)
        versine = 2.0 * half * half  # 1 - cos y
        f1[far] = s / y
        f2[far] = versine / y
        f3[far] = (y - s) / (y * y)
        f4[far] = versine / (y * y)
    return f1, f2, f3, f4


def sample_model(model: ErrorModelDesign, speeds: ArrayLike,
                 turn_rates: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(A(k), B(k)), shapes (k, 3, 3) and (k, 3, 2), of the error model at the reference's
    (v_r(k), omega_r(k)) (C: ``rlmpc_sample_model``).

    The continuous model (paper Eq. 5 with the sign of B fixed, :mod:`rlmpc.model.error_model`)
    is ``de/dt = A_c e + B_c u``, ``A_c = [[0, w, 0], [-w, 0, v], [0, 0, 0]]``.

    Euler (paper Eq. 6): ``A = I + Ts A_c``, ``B = Ts B_c``.

    ZOH (exact, what ``expm(Ts [[A_c, B_c], [0, 0]])`` gives): with x = w Ts, c = cos x,
    s = sin x and the integrals f1..f4 of :func:`turn_integrals`,

        A = [[c, s, v Ts f2], [-s, c, v Ts f1], [0, 0, 1]],

    and each column b = [b_x, b_y, b_theta] of B_c becomes

        [Ts (f1 b_x + f2 b_y) + v Ts^2 f3 b_theta,
         Ts (f1 b_y - f2 b_x) + v Ts^2 f4 b_theta,
         Ts b_theta].

    Here ``c = 1 - x f2`` and ``s = x f1``, so near x = 0 nothing is computed by a difference
    of nearly equal numbers.
    """
    v = np.asarray(speeds, dtype=np.float64).reshape(-1)
    w = np.asarray(turn_rates, dtype=np.float64).reshape(-1)
    ts = model.ts
    b_c = model.input_matrix.reshape(3, 2)
    count = v.size
    a = np.zeros((count, 3, 3))
    b = np.empty((count, 3, 2))
    if not model.zoh:
        a[:, 0, 0] = a[:, 1, 1] = a[:, 2, 2] = 1.0
        a[:, 0, 1] = ts * w
        a[:, 1, 0] = ts * -w
        a[:, 1, 2] = ts * v
        b[:] = ts * b_c
        return a, b
    x = w * ts
    f1, f2, f3, f4 = turn_integrals(x)
    cos, sin = 1.0 - x * f2, x * f1
    a[:, 0, 0] = a[:, 1, 1] = cos
    a[:, 0, 1], a[:, 1, 0] = sin, -sin
    a[:, 0, 2] = v * ts * f2
    a[:, 1, 2] = v * ts * f1
    a[:, 2, 2] = 1.0
    tt = ts * ts
    for j in range(2):
        bx, by, bt = b_c[0, j], b_c[1, j], b_c[2, j]
        b[:, 0, j] = ts * (f1 * bx + f2 * by) + v * tt * f3 * bt
        b[:, 1, j] = ts * (f1 * by - f2 * bx) + v * tt * f4 * bt
        b[:, 2, j] = ts * bt
    return a, b


def input_box(box: InputBoxDesign, wheel_lower: float, wheel_upper: float,
              feedforward: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(lower, upper), each shaped like ``feedforward`` ((m,) or (k, m)): the feedback's box
    of the samples whose feedforward is ``feedforward`` (C: ``rlmpc_input_box``),

        lower = max(w_min - w_ff + lower_margin, clamp_lower) + shrink,
        upper = min(w_max - w_ff - upper_margin, clamp_upper) - shrink,

    the clamp only where ``box.clamped``: U(k) = [w_min, w_max] - w_ff(k) on the total wheel
    speed, tightened by the margins (robust: h_KZ(-e_i), h_KZ(e_i)), intersected with a
    region's input box and shrunk by the QP's slack (certified tubes)."""
    ff = np.asarray(feedforward, dtype=np.float64)
    lower = (wheel_lower - ff) + box.lower_margin
    upper = (wheel_upper - ff) - box.upper_margin
    if box.clamped:
        lower = np.maximum(lower, box.clamp_lower)
        upper = np.minimum(upper, box.clamp_upper)
    return lower + box.shrink, upper - box.shrink
