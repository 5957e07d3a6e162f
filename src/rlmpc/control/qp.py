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

Optional input-step (wheel acceleration) rows bound the change of the input along the
horizon, ``s_lo_j <= u_j - u_{j-1} <= s_hi_j`` for j = 1..Np-1, and at j = 0 the change
from a reference ``u_ref`` given at solve time (the previous input, or for the tube the
previous input less ``K (e - e_bar)``): ``s_lo_0 <= u_0 - u_ref <= s_hi_0``. So the bounds
are affine in the parameter ``p = [e_0; u_ref]``, ``c_lo + T p <= C eta <= c_hi + T p``.

H and C are fixed; a solve changes only the linear term ``F e_0`` and the bounds, so one
persistent ``daqp.Model`` is set up once and updated in place (it keeps its working set,
which warm-starts the next solve). A warm solve that does not end OPTIMAL is repeated once
from an empty working set before its status is reported: after an infeasible problem DAQP's
kept working set can make it report exit flag 1 with violated constraints on later feasible
problems (compare darnstrom/daqp issue 82), which the re-check below catches.

Around DAQP a solve is an affine map and a re-check (:mod:`rlmpc.affine`): everything that
depends on p is ``[F e_0; lower; upper] = [0; c_lower; c_upper] + [F 0; T; T] p`` (without
input-step rows, ``T = -S`` and p = e_0), and the optimality re-check tests DAQP's answer
against the very bounds DAQP was given, ``max(C eta - upper, lower - C eta) <= slack``: one
product C eta, no second map of p.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import daqp
import numpy as np

from .._checks import FloatArray
from ..affine import affine_into, max_bound_violation
from ..errors import ParameterError, SolverError
from .condensation import Condensation, condense, condense_along, prediction_matrices
from .design import ErrorModelDesign, InputBoxDesign, QPDesign, WindowSourceDesign
from .laguerre import LaguerreBasis
from .qp_sizes import check_boxes, daqp_sizes
from .sample_model import input_box, sample_model

__all__ = ["SLACK_FACTOR", "Condensation", "CondensedQP", "QPSolution", "QPStatus",
           "TimeVaryingQP", "WindowQP", "WindowSource", "condense", "condense_along",
           "feasibility_slack", "prediction_matrices"]


class QPStatus(enum.IntEnum):
    """Outcome of one QP solve. Only OPTIMAL is success."""

    OPTIMAL = 0
    INFEASIBLE = 1
    ITERATION_LIMIT = 2
    NUMERICAL_FAILURE = 3

    def __str__(self) -> str:  # the name, not IntEnum's value; the values are the C step's
        return self.name


_DAQP_STATUS = {1: QPStatus.OPTIMAL, -1: QPStatus.INFEASIBLE, -4: QPStatus.ITERATION_LIMIT}
_OPTIMAL = QPStatus.OPTIMAL


class QPSolution(NamedTuple):
    """Result of :meth:`WindowQP.solve` (a CondensedQP's or a TimeVaryingQP's).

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


class _Layout(NamedTuple):
    """The arrays of a condensed QP, one per window on the leading axis (module docstring):
    C, its bounds, the moving map and base of ``[f; lower; upper]`` and the re-check map and
    base. The maps are stored transposed, so ``map[w].T`` is the Fortran-ordered matrix the
    kernels of :mod:`rlmpc.affine` read fastest."""

    hessian: FloatArray
    linear: FloatArray
    constraints: FloatArray
    lower: FloatArray
    upper: FloatArray
    offset: FloatArray
    moving_map_t: FloatArray
    moving_base: FloatArray
    check_map_t: FloatArray
    check_base: FloatArray
    slack: FloatArray



SLACK_FACTOR = 10.0  # primal tolerances of the widest row a plan may exceed a row by


def feasibility_slack(primal_tolerance: float, widest: FloatArray | float) -> FloatArray | float:
    """The absolute slack a plan may exceed a row by and still count as feasible:
    :data:`SLACK_FACTOR` primal tolerances of the widest row,
    ``10 tol (1 + max(upper - lower))`` (the C step's RLMPC_SLACK_FACTOR, generated)."""
    return SLACK_FACTOR * primal_tolerance * (1.0 + widest)


def _layout(condensed: Condensation, basis: LaguerreBasis,
            state_bounds: tuple[FloatArray, FloatArray] | None,
            input_bounds: tuple[FloatArray, FloatArray],
            input_step_bounds: tuple[FloatArray, FloatArray] | None,
            primal_tolerance: float,
            terminal: tuple[FloatArray, FloatArray, FloatArray] | None = None,
            first_state: tuple[FloatArray, FloatArray, FloatArray] | None = None) -> _Layout:
    """:class:`_Layout` for windows w = 0..W-1: ``condensed`` has a leading window axis, the
    input (and input-step) boxes have shape (W, Np, m), the state box is shared.

    ``terminal`` = (F_t, lower, upper) adds rows ``lower <= F_t e_Np <= upper`` on the last
    predicted state (a terminal set), after the state rows and before the input-step rows;
    ``first_state`` = (F_1, lower, upper) rows ``lower <= F_1 e_1 <= upper`` on the first
    predicted state (an invariant set of the QP, :mod:`rlmpc.sets.terminal`), after them."""
    windows, _, n = condensed.phi.shape
    steps, m = basis.horizon, basis.inputs
    input_map = basis.input_map
    check_boxes(windows, steps, m, n, state_bounds, input_bounds, input_step_bounds)

    def each(matrix: FloatArray) -> FloatArray:  # the same matrix in every window
        if windows == 1:  # a constant model's one window: a view, cheaper than broadcasting
            return matrix[np.newaxis]
        return np.broadcast_to(matrix, (windows, *matrix.shape))

    constraints = [each(input_map)]
    lower = [np.asarray(input_bounds[0], dtype=np.float64).reshape(windows, -1)]
    upper = [np.asarray(input_bounds[1], dtype=np.float64).reshape(windows, -1)]
    offset = [np.zeros((windows, steps * m, n))]  # bounds shift by -offset @ e0
    if state_bounds is not None:
        constraints.append(condensed.gamma_l)
        lower.append(each(np.tile(state_bounds[0], steps)))
        upper.append(each(np.tile(state_bounds[1], steps)))
        offset.append(condensed.phi)
    if terminal is not None:
        normals = np.asarray(terminal[0], dtype=np.float64)
        constraints.append(np.einsum("ij,wjk->wik", normals, condensed.gamma_l[:, -n:]))
        lower.append(each(np.asarray(terminal[1], dtype=np.float64)))
        upper.append(each(np.asarray(terminal[2], dtype=np.float64)))
        offset.append(np.einsum("ij,wjk->wik", normals, condensed.phi[:, -n:]))
    if first_state is not None:
        normals = np.asarray(first_state[0], dtype=np.float64)
        constraints.append(np.einsum("ij,wjk->wik", normals, condensed.gamma_l[:, :n]))
        lower.append(each(np.asarray(first_state[1], dtype=np.float64)))
        upper.append(each(np.asarray(first_state[2], dtype=np.float64)))
        offset.append(np.einsum("ij,wjk->wik", normals, condensed.phi[:, :n]))
    steps_limited = input_step_bounds is not None
    if input_step_bounds is not None:
        # Row block j: u_j - u_{j-1} (u_{-1} = u_ref), i.e. (L_j - L_{j-1}) eta.
        difference = input_map.copy()
        difference[m:] -= input_map[:-m]
        constraints.append(each(difference))
        lower.append(np.asarray(input_step_bounds[0], dtype=np.float64).reshape(windows, -1))
        upper.append(np.asarray(input_step_bounds[1], dtype=np.float64).reshape(windows, -1))
        offset.append(np.zeros((windows, steps * m, n)))
    constraint_matrix = np.ascontiguousarray(np.concatenate(constraints, axis=1))
    lower_bounds = np.ascontiguousarray(np.concatenate(lower, axis=1))
    upper_bounds = np.ascontiguousarray(np.concatenate(upper, axis=1))
    offsets = np.concatenate(offset, axis=1)
    rows = lower_bounds.shape[1]
    # T p with p = [e0; u_ref]: -S e0, plus u_ref on the rows of u_0 - u_ref.
    shift = -offsets
    linear = condensed.linear
    if steps_limited:
        select = np.zeros((rows, m))
        select[rows - steps * m: rows - (steps - 1) * m] = np.eye(m)
        shift = np.concatenate([shift, each(select)], axis=2)
        linear = np.concatenate([linear, np.zeros((windows, basis.size, m))], axis=2)
    # One product gives everything that depends on p: [f; lower; upper] =
    # [0; c_lower; c_upper] + [F 0; T; T] p.
    moving_map = np.concatenate([linear, shift, shift], axis=1)
    moving_base = np.concatenate([np.zeros((windows, basis.size)), lower_bounds, upper_bounds],
                                 axis=1)
    # max([C -T; -C T] [eta; p] + [-c_upper; c_lower]) <= slack  <=>  eta is feasible.
    check_map = np.concatenate([np.concatenate([constraint_matrix, -shift], axis=2),
                                np.concatenate([-constraint_matrix, shift], axis=2)], axis=1)
    check_base = np.concatenate([-upper_bounds, lower_bounds], axis=1)
    slack = feasibility_slack(primal_tolerance, np.max(upper_bounds - lower_bounds, axis=1))
    return _Layout(np.ascontiguousarray(condensed.hessian),
                   np.ascontiguousarray(condensed.linear),
                   constraint_matrix, lower_bounds, upper_bounds, offsets,
                   np.ascontiguousarray(moving_map.transpose(0, 2, 1)), moving_base,
                   np.ascontiguousarray(check_map.transpose(0, 2, 1)), check_base, slack)


def _window_views(layout: _Layout, w: int) -> tuple:  # type: ignore[type-arg]
    return (layout.hessian[w], layout.linear[w], layout.constraints[w], layout.offset[w],
            layout.lower[w], layout.upper[w], layout.moving_map_t[w].T, layout.moving_base[w],
            layout.check_map_t[w].T, layout.check_base[w], float(layout.slack[w]))


def _one_window(condensed: Condensation) -> Condensation:
    return Condensation(*(np.asarray(part)[np.newaxis] for part in condensed))


def _box_of_one_window(box: tuple[FloatArray, FloatArray] | None
                       ) -> tuple[FloatArray, FloatArray] | None:
    if box is None:
        return None
    return (np.asarray(box[0], dtype=np.float64)[np.newaxis],
            np.asarray(box[1], dtype=np.float64)[np.newaxis])


class WindowQP:
    """The condensed QP of Eq. (12) over the arrays of one window (:func:`_layout`, window 0
    of ``layout``): DAQP holds H and C, :meth:`solve` moves f and the bounds with e0 (and
    u_ref) and checks DAQP's answer on every row, :meth:`is_feasible` tests a plan on the
    same rows. What :class:`CondensedQP` (one model) and :class:`TimeVaryingQP` (a window
    per sample) share; each builds its window's arrays, then calls this constructor.

    Args:
        basis: the Laguerre basis (decision variables, horizon).
        layout: the arrays of the window.
        steps_limited: whether the rows bound input steps (every solve then takes u_ref).
        max_iterations, primal_tolerance: DAQP's iteration cap and primal tolerance, as
            :class:`CondensedQP`'s.
    """

    def __init__(self, basis: LaguerreBasis, layout: _Layout, steps_limited: bool,
                 max_iterations: int, primal_tolerance: float) -> None:
        self.basis = basis
        self.steps_limited = steps_limited
        self.primal_tolerance = primal_tolerance
        self._take(layout, 0)
        size, rows = basis.size, self.lower.size
        # _f, _lower, _upper are views of the buffer the moving map is written into; DAQP
        # reads them at each update.
        self._moving = self._moving_base.copy()
        self._f = self._moving[:size]
        self._lower = self._moving[size: size + rows]
        self._upper = self._moving[size + rows:]
        self._cold = np.zeros(rows, dtype=np.int32)  # an empty working set for DAQP
        self._cold_next = False  # the last solve failed: start the next one cold
        self.max_iterations = int(max_iterations)
        # Invariant: the model holds H and C from here on; solve() updates f and bounds, and
        # a window's new H and C with them where _structure_pending (one update of DAQP).
        self._model = self.new_daqp_model()
        self._structure_pending = False

    def _take(self, layout: _Layout, w: int) -> None:
        """Make window w's arrays the QP's (views, no copies)."""
        self._adopt(_window_views(layout, w))

    def _adopt(self, views: tuple) -> None:  # type: ignore[type-arg]
        (self.hessian, self.linear, self.constraints, self.offset, self.lower, self.upper,
         self._moving_map, self._moving_base, self._check_map, self._check_base,
         self._slack) = views  # f = linear @ e0

    def new_daqp_model(self) -> daqp.Model:
        """A ``daqp.Model`` set up with H, C and the bounds for e0 = 0, and this QP's
        settings (the one :meth:`solve` uses is made so; a benchmark can make another)."""
        n, m, _ = daqp_sizes(self.hessian, self.constraints, self.upper, self.lower,
                             self.basis.size)
        if self._moving.shape != (n + 2 * m,) or self._cold.shape != (m,):
            raise ParameterError(
                f"the QP's moving data ({self._moving.shape}) and working set "
                f"({self._cold.shape}) do not fit {n} variables and {m} rows")
        model = daqp.Model()
        try:
            exitflag, _ = model.setup(
                self.hessian, np.zeros(n), self.constraints, self.upper.copy(),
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

    def _parameters(self, e0: FloatArray, ref: FloatArray | None) -> tuple[FloatArray, ...]:
        if not self.steps_limited:
            return (e0,)
        if ref is None:
            raise ParameterError(
                "this QP bounds the input steps: pass u_ref, the input the first step is "
                "measured from")
        return e0, ref

    def data(self, e0: FloatArray,
             ref: FloatArray | None = None) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(f, lower, upper) for the initial state e0 (and u_ref if input steps are bounded)."""
        moving = np.empty_like(self._moving)
        parameters = tuple(np.ascontiguousarray(v, dtype=np.float64)
                           for v in self._parameters(e0, ref))
        affine_into(moving, self._moving_map, self._moving_base, *parameters)
        size, rows = self.basis.size, self.lower.size
        return moving[:size], moving[size:size + rows], moving[size + rows:]

    def solve(self, e0: FloatArray, ref: FloatArray | None = None) -> QPSolution:
        """Solve for initial state e0 (shape (n,), float64; and u_ref, shape (m,), if input
        steps are bounded) and return a typed, self-checked solution: OPTIMAL only if DAQP
        says so AND eta is finite and satisfies every constraint to
        :attr:`feasibility_slack`. A warm solve that is not OPTIMAL is repeated once from an
        empty working set, and that outcome is reported (iterations and time add up)."""
        if ref is None and not self.steps_limited:  # e0 alone, the common case
            affine_into(self._moving, self._moving_map, self._moving_base, e0)
        else:
            affine_into(self._moving, self._moving_map, self._moving_base,
                        *self._parameters(e0, ref))
        model = self._model
        structure = {"H": self.hessian, "A": self.constraints} if self._structure_pending else {}
        self._structure_pending = False
        if self._cold_next:
            model.update(f=self._f, bupper=self._upper, blower=self._lower, sense=self._cold,
                         **structure)
        else:
            model.update(f=self._f, bupper=self._upper, blower=self._lower, **structure)
        eta, _, exitflag, info = model.solve()
        if exitflag == 1 and max_bound_violation(self.constraints, eta, self._lower,
                                                 self._upper) <= self._slack:
            self._cold_next = False
            return QPSolution(_OPTIMAL, eta, info["iterations"], info["solve_time"], 1)
        return self._not_optimal(exitflag, info)

    def _not_optimal(self, exitflag: int, info: dict) -> QPSolution:  # type: ignore[type-arg]
        """The outcome of a solve that did not end OPTIMAL: retried cold once if it started
        warm (the data of this solve are still in the model), then typed."""
        model = self._model
        iterations, solve_time = info["iterations"], info["solve_time"]
        if not self._cold_next:  # the kept working set may be stale: retry cold once
            model.update(sense=self._cold)
            eta, _, exitflag, info = model.solve()
            iterations += info["iterations"]
            solve_time += info["solve_time"]
            if exitflag == 1 and max_bound_violation(self.constraints, eta, self._lower,
                                                     self._upper) <= self._slack:
                return QPSolution(_OPTIMAL, eta, iterations, solve_time, 1)
        self._cold_next = True
        if exitflag == 1:
            status = QPStatus.NUMERICAL_FAILURE  # DAQP's point violates a row, or is NaN
        else:
            status = _DAQP_STATUS.get(exitflag, QPStatus.NUMERICAL_FAILURE)
        return QPSolution(status, np.full(self.basis.size, np.nan), iterations, solve_time,
                          exitflag)

    def is_feasible(self, eta: FloatArray, e0: FloatArray, ref: FloatArray | None = None) -> bool:
        """Whether plan eta satisfies every constraint from e0 (and u_ref), to the
        feasibility slack (the test :meth:`solve` applies to DAQP's answer; False for a NaN
        in eta)."""
        _, lower, upper = self.data(e0, ref)  # the bounds solve() gives DAQP for e0, u_ref
        plan = np.ascontiguousarray(eta, dtype=np.float64)
        return bool(max_bound_violation(self.constraints, plan, lower, upper) <= self._slack)

    @property
    def feasibility_slack(self) -> float:
        """Absolute slack accepted on a constraint row: 10 primal tolerances of the widest row."""
        return self._slack

    def cost(self, eta: FloatArray, e0: FloatArray) -> float:
        """1/2 eta^T H eta + (F e0)^T eta."""
        return float(0.5 * eta @ self.hessian @ eta + (self.linear @ e0) @ eta)


class CondensedQP(WindowQP):
    """The condensed QP of Eq. (12) for one model, basis and constraint boxes.

    Args:
        a, b: model matrices (n x n, n x m).
        q, r, p: stage, input and terminal weights.
        basis: Laguerre basis (horizon and decision variables).
        state_bounds: (lower, upper), shape (n,) each: the box every predicted e_j obeys; or
            None for a QP with input rows only (always feasible when u = 0 is allowed).
        input_bounds: (lower, upper), shape (Np, m) each: the box u_j obeys.
        max_iterations: DAQP's iteration cap; reaching it is ITERATION_LIMIT, never success.
        primal_tolerance: DAQP's primal feasibility tolerance.
        input_step_bounds: (lower, upper), shape (Np, m) each, or None: the box of
            ``u_0 - u_ref`` (row 0) and of ``u_j - u_{j-1}`` (row j >= 1). With it, every
            solve and feasibility test takes ``u_ref``.
        condensation: :func:`condense` of the same (A, B, Q, R, P, basis), to share it
            between QPs that differ only in their bounds.
        terminal: (F_t, lower, upper) or None: rows ``lower <= F_t e_Np <= upper`` on the
            last predicted state (a terminal set, :mod:`rlmpc.sets.terminal`).
        first_state: (F_1, lower, upper) or None: rows ``lower <= F_1 e_1 <= upper`` on the
            first predicted state (the QP's invariant feasible set, same module).
    """

    def __init__(
        self,
        a: FloatArray,
        b: FloatArray,
        q: FloatArray,
        r: FloatArray,
        p: FloatArray,
        basis: LaguerreBasis,
        state_bounds: tuple[FloatArray, FloatArray] | None,
        input_bounds: tuple[FloatArray, FloatArray],
        max_iterations: int = 1000,
        primal_tolerance: float = 1e-9,
        input_step_bounds: tuple[FloatArray, FloatArray] | None = None,
        condensation: Condensation | None = None,
        terminal: tuple[FloatArray, FloatArray, FloatArray] | None = None,
        first_state: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    ) -> None:
        condensed = condense(a, b, q, r, p, basis) if condensation is None else condensation
        layout = _layout(_one_window(condensed), basis, state_bounds,
                         _box_of_one_window(input_bounds),  # type: ignore[arg-type]
                         _box_of_one_window(input_step_bounds), primal_tolerance, terminal,
                         first_state)
        super().__init__(basis, layout, input_step_bounds is not None, max_iterations,
                         primal_tolerance)

    def design(self) -> QPDesign:
        """This QP as part of the designed controller (:class:`~rlmpc.control.design.QPDesign`):
        its one window's arrays, with the bounds at p = 0 DAQP is set up with."""
        return QPDesign(
            size=self.basis.size, rows=int(self.lower.size), params=5 if self.steps_limited
            else 3, windows=1, iter_limit=self.max_iterations,
            primal_tol=float(self.primal_tolerance), source=None, hessian=self.hessian,
            constraints=self.constraints, lower0=self.lower, upper0=self.upper,
            moving_map_t=self._moving_map.T, moving_base=self._moving_base,
            check_map_t=self._check_map.T, check_base=self._check_base, slack=[self._slack])


class WindowSource(NamedTuple):
    """What the windows of a time-varying QP are made of, sample by sample: the reference
    and the constants that turn it into a window (:mod:`rlmpc.control.sample_model`).

    Window w predicts with A(w+j), B(w+j) = ``sample_model(model, v_r(w+j), omega_r(w+j))``;
    its input box is ``input_box(inputs, *wheel_bounds, w_ff(w+j))`` (U(k+j), tightened or
    not) and, with input-step rows, its step box is the step bounds less the feedforward's
    own steps w_ff(w+j) - w_ff(w+j-1) for j >= 1 (row 0 is measured from u_ref, which
    carries w_ff(w) itself). So memory grows by the reference's numbers per sample, not by
    a window.

    Attributes:
        reference: (S, 4): [v_r, omega_r, w_ff_l, w_ff_r] per sample, S >= W + Np - 1.
        model: the error model's constants.
        wheel_bounds: (w_min, w_max), rad/s on the total wheel speed.
        inputs: the input box rule.
    """

    reference: FloatArray
    model: ErrorModelDesign
    wheel_bounds: tuple[float, float]
    inputs: InputBoxDesign

    def input_boxes(self, start: int = 0,
                    count: int | None = None) -> tuple[FloatArray, FloatArray]:
        """(lower, upper), (count, m) each: the input boxes of samples start..start+count-1
        (default: to the end)."""
        stop = self.reference.shape[0] if count is None else start + count
        return input_box(self.inputs, *self.wheel_bounds, self.reference[start:stop, 2:])

    def models(self, start: int, count: int) -> tuple[FloatArray, FloatArray]:
        """(A(k), B(k)) for k = start..start+count-1, shapes (count, n, n), (count, n, m)."""
        rows = self.reference[start:start + count]
        return sample_model(self.model, rows[:, 0], rows[:, 1])


class TimeVaryingQP(WindowQP):
    """The condensed QP of Eq. (12) along a time-varying model: one window per sample.

    Window w is the QP of the horizon that starts at sample w (:func:`condense_along` of
    A(w..w+Np-1), B(w..w+Np-1) computed from the reference samples, with its own input box U(w+j) and input-step box, and the
    state box shared), condensed when it is first needed (:class:`WindowSource`): the QP
    holds one window at a time, so its memory does not grow with the path. :meth:`select`
    makes window k the one :meth:`solve` and :meth:`is_feasible` use. One DAQP model
    receives each window's H and C when the window changes and keeps its working set (the
    previous sample's, a good start), as the native step does.

    Args:
        source: the per-sample data of the windows.
        windows: W, the windows (samples that can be planned for).
        q, r, p: stage, input and terminal weights.
        basis, state_bounds, max_iterations, primal_tolerance: as :class:`CondensedQP`.
        input_step_bounds: (lower, upper), shape (Np, m) each, on the total wheel steps, or
            None.
        first_state: (F_1, lower, upper) or None: rows ``lower <= F_1 e_1 <= upper`` on the
            first predicted state of every window, ``e_1 = A(w) e_0 + B(w) L_0 eta``
            condensed with the window (a robust terminal set,
            :mod:`rlmpc.sets.robust_terminal`); after the state rows, before the input steps.
    """

    def __init__(
        self,
        source: WindowSource,
        windows: int,
        q: FloatArray,
        r: FloatArray,
        p: FloatArray,
        basis: LaguerreBasis,
        state_bounds: tuple[FloatArray, FloatArray] | None,
        max_iterations: int = 1000,
        primal_tolerance: float = 1e-9,
        input_step_bounds: tuple[FloatArray, FloatArray] | None = None,
        first_state: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    ) -> None:
        steps = basis.horizon
        needed = windows + steps - 1
        if source.reference.shape[0] < needed:
            raise ParameterError(
                f"{windows} windows of horizon {steps} need {needed} reference samples, got "
                f"{source.reference.shape[0]}")
        self.source, self.windows = source, int(windows)
        self.weights = (q, r, p)
        self.state_bounds = state_bounds
        self.step_bounds = input_step_bounds
        self.first_state = None if first_state is None else tuple(
            np.ascontiguousarray(part, dtype=np.float64) for part in first_state)
        self.window = 0  # the window the arrays and the DAQP model hold
        self._wanted = 0  # the window selected for the next solve or test
        self.basis, self.primal_tolerance = basis, primal_tolerance  # what window_layout reads
        super().__init__(basis, self.window_layout(0), input_step_bounds is not None,
                         max_iterations, primal_tolerance)

    def window_layout(self, w: int) -> _Layout:
        """Window w's arrays (:func:`_layout` of one window), condensed now."""
        source, steps = self.source, self.basis.horizon
        q, r, p = self.weights
        a, b = source.models(w, steps)
        condensed = condense_along(a, b, q, r, p, self.basis, 1)
        lower, upper = source.input_boxes(w, steps)
        inputs = (lower[np.newaxis], upper[np.newaxis])
        step_box = None
        if self.step_bounds is not None:
            feedforward = source.reference[w:w + steps, 2:]
            jump = np.zeros_like(feedforward)  # row 0: u_ref carries w_ff(w) itself
            jump[1:] = feedforward[1:] - feedforward[:-1]
            step_box = ((self.step_bounds[0] - jump)[np.newaxis],
                        (self.step_bounds[1] - jump)[np.newaxis])
        return _layout(condensed, self.basis, self.state_bounds, inputs, step_box,
                       self.primal_tolerance, first_state=self.first_state)

    def design(self) -> QPDesign:
        """This QP as part of the designed controller: no window's arrays, but what each
        window is condensed from at the step (:class:`~rlmpc.control.design.WindowSourceDesign`)."""
        source, basis, first = self.source, self.basis, self.first_state
        q, r, p = self.weights
        input_map = basis.input_map
        steps, states = self.step_bounds, self.state_bounds
        window_source = WindowSourceDesign(
            horizon=basis.horizon, has_steps=int(steps is not None),
            has_states=int(states is not None),
            first_rows=0 if first is None else int(first[1].size), size=basis.size,
            inputs=source.inputs, step_lower=None if steps is None else steps[0],
            step_upper=None if steps is None else steps[1],
            state_lower=None if states is None else states[0],
            state_upper=None if states is None else states[1],
            first_normals=None if first is None else first[0],
            first_lower=None if first is None else first[1],
            first_upper=None if first is None else first[2], input_map=input_map, q=q, p=p,
            input_cost=input_map.T @ np.kron(np.eye(basis.horizon), r) @ input_map)
        return QPDesign(
            size=basis.size, rows=int(self.lower.size), params=5 if self.steps_limited else 3,
            windows=self.windows, iter_limit=self.max_iterations,
            primal_tol=float(self.primal_tolerance), source=window_source, hessian=None,
            constraints=None, lower0=None, upper0=None, moving_map_t=None, moving_base=None,
            check_map_t=None, check_base=None, slack=None)

    def select(self, k: int) -> None:
        """Use window k (0 <= k < windows) from the next solve or feasibility test on; the
        arrays and DAQP's H and C are switched only when one is asked for."""
        if not 0 <= k < self.windows:
            raise ParameterError(
                f"sample {k} is outside the {self.windows} windows of this QP (the reference's "
                "samples); a run cannot go past the end of its reference")
        self._wanted = k

    def _switch(self) -> None:
        layout = self.window_layout(self._wanted)
        # the DAQP model was set up for (n, m): every window must keep them
        size, rows = self.basis.size, self._cold.size
        if daqp_sizes(layout.hessian[0], layout.constraints[0], layout.upper[0],
                      layout.lower[0], size)[:2] != (size, rows):
            raise ParameterError(
                f"window {self._wanted} has {layout.constraints.shape[1]} rows but the QP was "
                f"set up with {rows}")
        self._take(layout, 0)
        self.window = self._wanted
        self._structure_pending = True  # DAQP gets H and C with the next solve's bounds

    def solve(self, e0: FloatArray, ref: FloatArray | None = None) -> QPSolution:
        """:meth:`WindowQP.solve` on the selected window."""
        if self._wanted != self.window:
            self._switch()
        return super().solve(e0, ref)

    def is_feasible(self, eta: FloatArray, e0: FloatArray, ref: FloatArray | None = None) -> bool:
        """:meth:`WindowQP.is_feasible` on the selected window."""
        if self._wanted != self.window:
            self._switch()
        return super().is_feasible(eta, e0, ref)

    def data(self, e0: FloatArray,
             ref: FloatArray | None = None) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`WindowQP.data` on the selected window."""
        if self._wanted != self.window:
            self._switch()
        return super().data(e0, ref)
