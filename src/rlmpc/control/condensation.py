"""Condensation of the LMPC prediction (paper Eq. 12): Phi, Gamma L, H and F.

``[e_1; ...; e_Np] = Phi e_0 + Gamma u`` with ``u = L eta`` (Laguerre, Eq. 11), and
``H = L^T (Gamma^T Qbar Gamma + Rbar) L``, ``F = L^T Gamma^T Qbar Phi`` with
``Qbar = diag(Q, ..., Q, P)`` (:mod:`rlmpc.control.qp` states the QP they make), for one model
(:func:`condense`) or along a time-varying model, every horizon window at once
(:func:`condense_along`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._checks import FloatArray
from ..errors import ParameterError
from .laguerre import LaguerreBasis

__all__ = ["Condensation", "condense", "condense_along", "prediction_matrices"]


def prediction_matrices(a: FloatArray, b: FloatArray, horizon: int) -> tuple[FloatArray, FloatArray]:
    """(Phi, Gamma) with [e_1; ...; e_Np] = Phi e_0 + Gamma [u_0; ...; u_{Np-1}]."""
    n, m = b.shape
    powers = [np.eye(n)]
    for _ in range(horizon):
        powers.append(a @ powers[-1])
    phi = np.vstack(powers[1:])
    # Block (j, i) of Gamma is A^(j-1-i) B: column block i is [0; B; A B; ...] shifted by i.
    impulse = phi[: (horizon - 1) * n] @ b if horizon > 1 else np.zeros((0, m))
    column = np.vstack([b, impulse])  # [B; A B; ...; A^(Np-1) B]
    gamma = np.zeros((horizon * n, horizon * m))
    for i in range(horizon):
        gamma[i * n :, i * m : (i + 1) * m] = column[: (horizon - i) * n]
    return phi, gamma


class Condensation(NamedTuple):
    """What the bounds do not change: Phi, Gamma L, H and F (module docstring)."""

    phi: FloatArray
    gamma_l: FloatArray
    hessian: FloatArray
    linear: FloatArray


def condense(a: FloatArray, b: FloatArray, q: FloatArray, r: FloatArray, p: FloatArray,
             basis: LaguerreBasis) -> Condensation:
    """Phi, Gamma L, ``H = L^T (Gamma^T Qbar Gamma + Rbar) L`` and ``F = L^T Gamma^T Qbar Phi``."""
    n = b.shape[0]
    steps = basis.horizon
    phi, gamma = prediction_matrices(a, b, steps)
    weights = np.kron(np.eye(steps), q)  # diag(Q, ..., Q, P)
    weights[-n:, -n:] = p
    input_map = basis.input_map
    gamma_l = gamma @ input_map
    hessian = gamma_l.T @ weights @ gamma_l + input_map.T @ np.kron(np.eye(steps), r) @ input_map
    return Condensation(phi, gamma_l, 0.5 * (hessian + hessian.T), gamma_l.T @ weights @ phi)


def condense_along(a: FloatArray, b: FloatArray, q: FloatArray, r: FloatArray, p: FloatArray,
                   basis: LaguerreBasis, windows: int) -> Condensation:
    """:func:`condense` of the time-varying model along every horizon window at once.

    ``a`` (shape (W + Np - 1, n, n)) and ``b`` (W + Np - 1, n, m) are A(k), B(k) along the
    reference; window w predicts ``e_{j+1} = A(w+j) e_j + B(w+j) u_j``, j = 0..Np-1, so its
    Phi stacks ``A(w+j-1) ... A(w)`` and its Gamma L the responses to the Laguerre inputs
    ``u_j = L_j eta``. Every part of the result has a leading window axis of length W.
    """
    steps, m = basis.horizon, basis.inputs
    n = a.shape[1]
    if a.shape[0] < windows + steps - 1 or b.shape[0] < windows + steps - 1:
        raise ParameterError(
            f"{windows} windows of horizon {steps} need {windows + steps - 1} model samples, "
            f"got {min(a.shape[0], b.shape[0])}")
    input_map = basis.input_map
    response = np.zeros((windows, n, basis.size))
    transition = np.broadcast_to(np.eye(n), (windows, n, n))
    gamma_l = np.empty((windows, steps * n, basis.size))
    phi = np.empty((windows, steps * n, n))
    for j in range(steps):  # one batched product per horizon step, over all windows
        a_j, b_j = a[j: j + windows], b[j: j + windows]
        response = a_j @ response + b_j @ input_map[j * m: (j + 1) * m]
        transition = a_j @ transition
        gamma_l[:, j * n: (j + 1) * n] = response
        phi[:, j * n: (j + 1) * n] = transition
    weights = np.kron(np.eye(steps), q)  # diag(Q, ..., Q, P)
    weights[-n:, -n:] = p
    weighted = np.einsum("ij,wjk->wik", weights, gamma_l)
    gamma_t = gamma_l.transpose(0, 2, 1)
    hessian = gamma_t @ weighted + input_map.T @ np.kron(np.eye(steps), r) @ input_map
    linear = gamma_t @ np.einsum("ij,wjk->wik", weights, phi)
    return Condensation(phi, gamma_l, 0.5 * (hessian + hessian.transpose(0, 2, 1)), linear)
