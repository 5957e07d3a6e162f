"""Discrete Laguerre functions and the input parametrisation (paper Eqs. 9-11).

For pole a in [0, 1) and order N, with beta = 1 - a^2, the Laguerre vector obeys
``Gamma(k+1) = A_l Gamma(k)`` (Eq. 9) where A_l is lower-triangular Toeplitz (Eq. 10; the
paper prints ``b`` for ``beta`` in its last row):

.. math::

    (A_l)_{ii} = a, \\quad (A_l)_{ij} = (-a)^{i-j-1} \\beta \\; (j < i), \\qquad
    \\Gamma(0) = \\sqrt{\\beta}\\,[1, -a, a^2, \\dots, (-a)^{N-1}]^T.

Over an infinite horizon the functions are orthonormal: ``sum_k Gamma(k) Gamma(k)^T = I``.
Input j over the horizon is ``u_j(k) = Gamma_j(k)^T eta_j`` (Eq. 11), so a plan is the
stacked coefficient vector eta = [eta_1; eta_2; ...]. Shifting a plan by one step is exact:
``u(k+1) = Gamma(k)^T A_l^T eta``, i.e. ``eta <- A_l^T eta``. With a = 0 and N = Np the
basis is the unit-pulse basis, i.e. standard MPC.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg

from .. import limits
from .._checks import FloatArray, check_finite_scalar, check_positive_int, show
from ..errors import ParameterError

__all__ = ["LaguerreBasis", "laguerre_network"]


def laguerre_network(pole: float, order: int) -> tuple[FloatArray, FloatArray]:
    """(A_l, Gamma(0)) of Eq. (10) for one input."""
    beta = 1.0 - pole**2
    powers = (-pole) ** np.arange(order)
    a_l = np.zeros((order, order))
    for lag in range(1, order):
        a_l += np.diag(np.full(order - lag, powers[lag - 1] * beta), -lag)
    a_l += pole * np.eye(order)
    return a_l, np.sqrt(beta) * powers


@dataclass(frozen=True)
class LaguerreBasis:
    """Laguerre parametrisation of an m-input sequence over a horizon of Np steps.

    Attributes:
        pole: a in [0, 1), shared by all inputs (the paper's a = 0.9).
        orders: N_j per input (the paper's [2, 2]).
        horizon: Np (the paper's 15).
    """

    pole: float = 0.9
    orders: Sequence[int] = (2, 2)
    horizon: int = 15

    def __post_init__(self) -> None:
        # Invariant: every size is checked against rlmpc.limits before any matrix is built
        # (the matrices are cached properties, built on first use).
        pole = check_finite_scalar(self.pole, "Laguerre pole")
        if not 0.0 <= pole < 1.0:
            raise ParameterError(f"Laguerre pole must lie in [0, 1), got {pole}")
        object.__setattr__(self, "pole", pole)
        if isinstance(self.orders, (str, bytes, bytearray)):
            raise ParameterError(
                f"Laguerre orders must be a sequence of integers, one per input, got the text "
                f"{show(self.orders)}; e.g. orders=(2, 2)")
        try:
            # At most MAX_INPUTS + 1 items are read: a huge or endless iterable is not walked.
            given = tuple(itertools.islice(self.orders, limits.MAX_INPUTS + 1))
        except TypeError as e:
            raise ParameterError(
                f"Laguerre orders must be a sequence with one order per input, got "
                f"{show(self.orders)}; e.g. orders=(2, 2)"
            ) from e
        if not given:
            raise ParameterError("Laguerre orders must name one order per input, got []")
        if len(given) > limits.MAX_INPUTS:
            raise ParameterError(
                f"Laguerre orders name more than {limits.MAX_INPUTS} inputs (rlmpc.limits), got "
                f"{show(self.orders)}; give one order per input")

        def network(n: int) -> str:
            return f"its network alone would take {limits.format_bytes(8 * n * n)}"

        orders = tuple(check_positive_int(n, f"Laguerre order of input {j}",
                                          limits.MAX_LAGUERRE_ORDER, network)
                       for j, n in enumerate(given))
        object.__setattr__(self, "orders", orders)
        if sum(orders) > limits.MAX_DECISION_VARIABLES:
            raise ParameterError(
                f"Laguerre orders {list(orders)} give {sum(orders)} decision variables, more "
                f"than {limits.MAX_DECISION_VARIABLES:,} (rlmpc.limits); lower the orders")

        def matrices(horizon: int) -> str:
            need = limits.format_bytes(limits.basis_bytes(orders, horizon))
            return f"a controller's matrices would take about {need}"

        horizon = check_positive_int(self.horizon, "horizon Np", limits.MAX_HORIZON, matrices)
        if limits.basis_bytes(orders, horizon) > limits.MAX_MATRIX_BYTES:
            raise ParameterError(
                f"Laguerre orders {list(orders)} over horizon Np = {horizon}: {matrices(horizon)}"
                f", more than {limits.format_bytes(limits.MAX_MATRIX_BYTES)} (rlmpc.limits); "
                "lower the orders or the horizon")
        object.__setattr__(self, "horizon", horizon)

    @classmethod
    def pulse(cls, inputs: int, horizon: int) -> LaguerreBasis:
        """Standard MPC: one free input value per step (a = 0, N = Np)."""
        inputs = check_positive_int(inputs, "inputs", limits.MAX_INPUTS)  # before the tuple
        return cls(pole=0.0, orders=(horizon,) * inputs, horizon=horizon)

    @property
    def inputs(self) -> int:
        """m."""
        return len(self.orders)

    @property
    def size(self) -> int:
        """Number of decision variables, sum_j N_j."""
        return int(sum(self.orders))

    @cached_property
    def shift(self) -> FloatArray:
        """Block-diagonal A_l^T: a plan shifted by one step is ``shift @ eta`` (read-only: one
        array for every basis of this pole and these orders)."""
        return _shift_matrix(float.hex(self.pole), tuple(self.orders))

    def functions(self, steps: int) -> list[FloatArray]:
        """Gamma_j(k) for k < steps, one (steps x N_j) array per input."""
        steps = check_positive_int(steps, "steps", limits.MAX_STEPS)
        out = []
        for n in self.orders:
            a_l, gamma = laguerre_network(self.pole, n)
            rows = np.empty((steps, n))
            for k in range(steps):
                rows[k] = gamma
                gamma = a_l @ gamma
            out.append(rows)
        return out

    @cached_property
    def input_map(self) -> FloatArray:
        """L, shape (Np m, sum N_j): stacked inputs [u(0); ...; u(Np-1)] = L eta (read-only:
        one array for every basis of these parameters)."""
        return _input_map(float.hex(self.pole), tuple(self.orders), self.horizon)

    def first_input_map(self) -> FloatArray:
        """L_0, shape (m, sum N_j): u(0) = L_0 eta."""
        return self.input_map[: self.inputs]


# A re-design (another slip, the same basis) builds its basis anew: its matrices, pure
# functions of the checked (pole, orders, horizon), are made once per parameter set.
# Invariant: the cached arrays are read-only, so no basis can change another's; the key is
# the pole's exact bits (float.hex: -0.0 and 0.0, equal as floats, are two keys).
_BASIS_CACHE = 32  # parameter sets kept


@functools.lru_cache(maxsize=_BASIS_CACHE)
def _shift_matrix(pole_bits: str, orders: tuple[int, ...]) -> FloatArray:
    pole = float.fromhex(pole_bits)
    out = scipy.linalg.block_diag(*(laguerre_network(pole, n)[0].T for n in orders))
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=_BASIS_CACHE)
def _input_map(pole_bits: str, orders: tuple[int, ...], horizon: int) -> FloatArray:
    basis = LaguerreBasis(float.fromhex(pole_bits), orders, horizon)
    m = basis.inputs
    out = np.zeros((horizon * m, basis.size))
    column = 0
    for j, rows in enumerate(basis.functions(horizon)):
        out[j::m, column : column + rows.shape[1]] = rows
        column += rows.shape[1]
    out.setflags(write=False)
    return out
