"""Condensed LMPC quadratic program (paper Eq. 12) and its DAQP solver.

With the stacked predictions ``e_j = A^j e_0 + sum_{i<j} A^{j-1-i} B u_i`` (j = 1..Np),
i.e. ``[e_1; ...; e_Np] = Phi e_0 + Gamma u`` and ``u = L eta`` (Laguerre, Eq. 11), the cost

.. math::

    J = \\sum_{j=0}^{N_p-1} \\|e_j\\|_Q^2 + \\|u_j\\|_R^2 + \\|e_{N_p}\\|_P^2

is, up to terms in e_0 only, twice ``1/2 eta^T H eta + (F e_0)^T eta`` with

.. math::

    H = L^T (\\Gamma^T \\bar Q \\Gamma + \\bar R) L, \\qquad
    F = L^T \\Gamma^T \\bar Q \\Phi, \\qquad \\bar Q = \\mathrm{diag}(Q, \\dots, Q, P).

Every step j = 0..Np-1 of the input and every predicted state j = 1..Np is constrained:

.. math::

    \\underline{c} - S e_0 \\le C \\eta \\le \\bar c - S e_0, \\qquad
    C = \\begin{bmatrix} L \\\\ \\Gamma L \\end{bmatrix}, \\;
    S = \\begin{bmatrix} 0 \\\\ \\Phi \\end{bmatrix}.

H and C are fixed; a solve changes only the linear term ``F e_0`` and the bounds, so one
persistent ``daqp.Model`` is set up once and updated in place (it keeps its working set,
which warm-starts the next solve).

Around DAQP a solve is two affine maps (:mod:`rlmpc.affine`): everything that depends on
e_0 is ``[F e_0; c_lower - S e_0; c_upper - S e_0]``, and the optimality re-check is
``max([C S; -C -S] [eta; e_0] + [-c_upper; c_lower]) <= slack``.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import daqp
import numpy as np

from ._checks import FloatArray
from .affine import affine_into, max_affine
from .errors import SolverError
from .laguerre import LaguerreBasis

__all__ = ["CondensedQP", "QPSolution", "QPStatus", "prediction_matrices"]


class QPStatus(enum.IntEnum):
    """Outcome of one QP solve. Only OPTIMAL is success."""

    OPTIMAL = 0
    INFEASIBLE = 1
    ITERATION_LIMIT = 2
    NUMERICAL_FAILURE = 3


_DAQP_STATUS = {1: QPStatus.OPTIMAL, -1: QPStatus.INFEASIBLE, -4: QPStatus.ITERATION_LIMIT}
_OPTIMAL = QPStatus.OPTIMAL


class QPSolution(NamedTuple):
    """Result of :meth:`CondensedQP.solve`.

    Attributes:
        status: the typed outcome; ``eta`` is meaningful only when OPTIMAL.
        eta: Laguerre coefficients (NaN unless OPTIMAL).
        iterations: active-set iterations DAQP used.
        solve_time: time inside DAQP as it reports it, in s.
        exitflag: DAQP's raw exit flag.
    """

    status: QPStatus
    eta: FloatArray
    iterations: int
    solve_time: float
    exitflag: int

    @property
    def is_optimal(self) -> bool:
        return self.status is QPStatus.OPTIMAL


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


class CondensedQP:
    """The condensed QP of Eq. (12) for one model, basis and constraint boxes.

    Args:
        a, b: model matrices (n x n, n x m).
        q, r, p: stage, input and terminal weights.
        basis: Laguerre basis (horizon and decision variables).
        state_bounds: (lower, upper), shape (n,) each: the box every predicted e_j obeys.
        input_bounds: (lower, upper), shape (Np, m) each: the box u_j obeys.
        max_iterations: DAQP's iteration cap; reaching it is ITERATION_LIMIT, never success.
        primal_tolerance: DAQP's primal feasibility tolerance.
    """

    def __init__(
        self,
        a: FloatArray,
        b: FloatArray,
        q: FloatArray,
        r: FloatArray,
        p: FloatArray,
        basis: LaguerreBasis,
        state_bounds: tuple[FloatArray, FloatArray],
        input_bounds: tuple[FloatArray, FloatArray],
        max_iterations: int = 1000,
        primal_tolerance: float = 1e-9,
    ) -> None:
        n, m = b.shape
        steps = basis.horizon
        self.basis = basis
        phi, gamma = prediction_matrices(a, b, steps)
        weights = np.kron(np.eye(steps), q)  # diag(Q, ..., Q, P)
        weights[-n:, -n:] = p
        input_map = basis.input_map
        gamma_l = gamma @ input_map
        hessian = gamma_l.T @ weights @ gamma_l + input_map.T @ np.kron(np.eye(steps), r) @ input_map
        self.hessian = 0.5 * (hessian + hessian.T)
        self.linear = gamma_l.T @ weights @ phi  # f = linear @ e0
        self.constraints = np.vstack([input_map, gamma_l])
        self.offset = np.vstack([np.zeros((steps * m, n)), phi])  # bounds shift by -offset @ e0
        self.lower = np.concatenate(
            [np.asarray(input_bounds[0]).reshape(-1), np.tile(state_bounds[0], steps)]
        )
        self.upper = np.concatenate(
            [np.asarray(input_bounds[1]).reshape(-1), np.tile(state_bounds[1], steps)]
        )
        self.primal_tolerance = primal_tolerance
        self._slack = self.feasibility_slack
        # One product gives everything that depends on e0: [f; lower; upper] =
        # [0; c_lower; c_upper] + [F; -S; -S] e0. _f, _lower, _upper are views of it that
        # DAQP reads at each update.
        rows = self.lower.size
        self._moving_map = np.asfortranarray(np.vstack([self.linear, -self.offset, -self.offset]))
        self._moving_base = np.concatenate([np.zeros(basis.size), self.lower, self.upper])
        self._moving = self._moving_base.copy()
        self._f = self._moving[: basis.size]
        self._lower = self._moving[basis.size : basis.size + rows]
        self._upper = self._moving[basis.size + rows :]
        # max([C S; -C -S] [eta; e0] + [-c_upper; c_lower]) <= slack  <=>  eta is feasible.
        self._check_map = np.asfortranarray(np.block([[self.constraints, self.offset],
                                                       [-self.constraints, -self.offset]]))
        self._check_base = np.concatenate([-self.upper, self.lower])
        self.max_iterations = int(max_iterations)
        # Invariant: the model holds H and C from here on; solve() updates f and bounds only.
        self._model = self.new_daqp_model()

    def new_daqp_model(self) -> daqp.Model:
        """A ``daqp.Model`` set up with H, C and the bounds for e0 = 0, and this QP's
        settings (the one :meth:`solve` uses is made so; a benchmark can make another)."""
        model = daqp.Model()
        try:
            exitflag, _ = model.setup(
                self.hessian, np.zeros(self.basis.size), self.constraints, self.upper.copy(),
                self.lower.copy(),
            )
        except Exception as e:  # DAQP raises plain exceptions on bad data
            raise SolverError(f"DAQP could not set up the QP: {e}") from e
        if exitflag < 0:
            raise SolverError(
                f"DAQP setup failed with exit flag {exitflag}; the Hessian must be positive "
                "definite (check R > 0 and the Laguerre orders)"
            )
        model.settings = {"iter_limit": self.max_iterations, "primal_tol": self.primal_tolerance}
        return model

    @property
    def size(self) -> int:
        return self.basis.size

    def data(self, e0: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(f, lower, upper) for the initial state e0."""
        shift = self.offset @ e0
        return self.linear @ e0, self.lower - shift, self.upper - shift

    def solve(self, e0: FloatArray) -> QPSolution:
        """Solve for initial state e0 (shape (n,), float64) and return a typed, self-checked
        solution: OPTIMAL only if DAQP says so AND eta is finite and satisfies every
        constraint to :attr:`feasibility_slack`."""
        affine_into(self._moving, self._moving_map, self._moving_base, e0)
        model = self._model
        model.update(f=self._f, bupper=self._upper, blower=self._lower)
        eta, _, exitflag, info = model.solve()
        if exitflag == 1:
            if max_affine(self._check_map, self._check_base, eta, e0) <= self._slack:
                return QPSolution(_OPTIMAL, eta, info["iterations"], info["solve_time"], 1)
            status = QPStatus.NUMERICAL_FAILURE  # includes a NaN in eta
        else:
            status = _DAQP_STATUS.get(exitflag, QPStatus.NUMERICAL_FAILURE)
        return QPSolution(status, np.full(self.basis.size, np.nan), info["iterations"],
                          info["solve_time"], exitflag)

    def is_feasible(self, eta: FloatArray, e0: FloatArray) -> bool:
        """Whether plan eta satisfies every constraint from e0, to the feasibility slack (the
        test :meth:`solve` applies to DAQP's answer; False for a NaN in eta)."""
        eta, e0 = (np.ascontiguousarray(v, dtype=np.float64) for v in (eta, e0))
        return bool(max_affine(self._check_map, self._check_base, eta, e0) <= self._slack)

    @property
    def feasibility_slack(self) -> float:
        """Absolute slack accepted on a constraint row: 10 primal tolerances of the widest row."""
        return 10.0 * self.primal_tolerance * (1.0 + float(np.max(self.upper - self.lower)))

    def cost(self, eta: FloatArray, e0: FloatArray) -> float:
        """1/2 eta^T H eta + (F e0)^T eta."""
        return float(0.5 * eta @ self.hessian @ eta + (self.linear @ e0) @ eta)
