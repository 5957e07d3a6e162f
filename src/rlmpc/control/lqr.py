"""Unconstrained optimal control of (A, B, Q, R): terminal weight P and ancillary gain K.

P solves the discrete algebraic Riccati equation (DARE)

.. math:: P = A^T P A - A^T P B (R + B^T P B)^{-1} B^T P A + Q,

and ``u = K e`` with ``K = -(R + B^T P B)^{-1} B^T P A`` is the optimal unconstrained law
(paper Eq. 14: "u = K x is the optimal controller for the unconstrained problem"). P is also
the terminal weight of Eq. (12), which the paper leaves unspecified.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .._checks import FloatArray, as_matrix, check_symmetric_psd
from ..errors import NotStabilisableError

__all__ = ["LinearQuadraticRegulator", "check_stabilisable"]


def check_stabilisable(a: FloatArray, b: FloatArray) -> None:
    """Raise unless rank [A - lambda I, B] = n for every eigenvalue |lambda| >= 1 (PBH test).

    A and B are real, so a complex lambda's conjugate has the conjugate pencil, of the same
    rank: one of each pair (the one with Im lambda >= 0) is tested, all in one batched SVD."""
    n = a.shape[0]
    eigenvalues = np.linalg.eigvals(a)
    tested = eigenvalues[(np.abs(eigenvalues) >= 1.0 - 1e-9) & (eigenvalues.imag >= 0.0)]
    if tested.size == 0:
        return
    pencils = np.concatenate([a - tested[:, None, None] * np.eye(n),
                              np.broadcast_to(b, (tested.size, *b.shape))], axis=2)
    singular = np.linalg.svd(pencils, compute_uv=False)
    tolerance = 1e-9 * np.maximum(1.0, np.abs(pencils).max(axis=(1, 2)))
    ranks = np.count_nonzero(singular > tolerance[:, None], axis=1)  # np.linalg.matrix_rank's
    for eigenvalue, rank in zip(tested, ranks):
        if rank < n:
            raise NotStabilisableError(
                f"(A, B) is not stabilisable: the mode with eigenvalue {eigenvalue:.6g} "
                "cannot be moved by any input; check the model (a zero wheel radius or "
                "a slip of 1 removes an input)"
            )


@dataclass(frozen=True, eq=False)
class LinearQuadraticRegulator:
    """DARE solution for (A, B, Q, R).

    Attributes:
        a, b: the model, shapes (n, n), (n, m).
        q: state weight, symmetric PSD; r: input weight, symmetric PD.
    """

    a: FloatArray
    b: FloatArray
    q: FloatArray
    r: FloatArray
    p: FloatArray = field(init=False)
    """P, the stabilising DARE solution."""
    k: FloatArray = field(init=False)
    """K with u = K e."""

    def __post_init__(self) -> None:
        a = as_matrix(self.a, "A", (-1, -1))
        n = a.shape[0]
        a = as_matrix(a, "A", (n, n))
        b = as_matrix(self.b, "B", (n, -1))
        m = b.shape[1]
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "q", check_symmetric_psd(self.q, "Q", n, definite=False))
        object.__setattr__(self, "r", check_symmetric_psd(self.r, "R", m, definite=True))
        check_stabilisable(a, b)
        try:
            p = scipy.linalg.solve_discrete_are(a, b, self.q, self.r)
        except (np.linalg.LinAlgError, ValueError) as e:
            raise NotStabilisableError(
                f"the DARE for (A, B, Q, R) has no stabilising solution ({e}); "
                "make (Q^1/2, A) detectable, e.g. with a positive definite Q"
            ) from e
        p = 0.5 * (p + p.T)
        bp = b.T @ p
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "k", -np.linalg.solve(self.r + bp @ b, bp @ a))

    @property
    def closed_loop(self) -> FloatArray:
        """A_K = A + B K."""
        return np.asarray(self.a + self.b @ self.k, dtype=np.float64)

    @property
    def spectral_radius(self) -> float:
        """rho(A + B K)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.closed_loop))))

    def riccati_residual(self) -> float:
        """max |DARE(P)|, for checks."""
        a, b, p = self.a, self.b, self.p
        bpa = b.T @ p @ a
        rhs = a.T @ p @ a - bpa.T @ np.linalg.solve(self.r + b.T @ p @ b, bpa) + self.q
        return float(np.max(np.abs(rhs - p)))
