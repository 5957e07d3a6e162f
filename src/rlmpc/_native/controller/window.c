/*
 * One window of a time-varying condensed QP, built at the step from the reference along it
 * (rlmpc.control.qp.TimeVaryingQP.window_layout: condense_along of one window, then _layout).
 *
 * With e_{j+1} = A_j e_j + B_j u_j, u_j = L_j eta (j = 0..Np-1, A_j = A(w+j), B_j = B(w+j)
 * computed from reference sample w+j by rlmpc_sample_model):
 *   Phi rows j:      A_j ... A_0                       (e_{j+1} from e_0)
 *   Gamma L rows j:  A_j (Gamma L)_{j-1} + B_j L_j      (e_{j+1} from eta)
 *   H = (Gamma L)' W (Gamma L) + L' Rbar L, symmetrised;  F = (Gamma L)' W Phi,
 * W = diag(Q, ..., Q, P). Rows, in this order: the inputs L eta in U(w+j); with a state box,
 * the predicted errors Gamma L eta + Phi e0 in it; with rows on the first predicted error,
 * F (Gamma L)_0 eta + F Phi_0 e0 in [first_lower, first_upper]; with input-step rows,
 * (L_j - L_{j-1}) eta (L_{-1} eta = u_ref) in the step box less the feedforward's own steps. The maps of
 * p = [e0; u_ref] are the ones rlmpc.control.qp._layout writes:
 *   [f; lower; upper] = [0; c_lo; c_hi] + [F 0; T; T] p,  T = [-offset, select];
 * a plan is feasible iff max(C eta - upper, lower - C eta) <= slack (the step's re-check:
 * no map of its own is condensed).
 *
 * The error model's structure splits a window into what its samples change and what they do
 * not (sample_model.h): every A_j = [[a0, a1, a2], [a3, a4, a5], [0, 0, 1]] and B_j's last
 * row is Ts times B_c's, the same at every sample. So the last row of every Phi_j is
 * [0, 0, 1], the e_theta rows of Gamma L are sums of that constant row times L_i, and the
 * input and input-step rows of C, the state box, the first rows' bounds and the u_ref columns
 * of the moving map do not depend on the reference. rlmpc_prepare_window writes those once
 * into a window's storage; rlmpc_condense_window writes the rest at every window, and
 * nothing else writes the storage (the invariant that keeps the constant parts valid).
 * With a state box, Gamma L is the state rows of C themselves (no copy).
 */
#include "window.h"

#include <stddef.h>

#include "sample_model.h"

#define N_STATES RLMPC_STATES
#define N_INPUTS RLMPC_INPUTS

/* Carve the storage into the window's arrays (the order of RLMPC_WINDOW_REALS); with state
   rows, Gamma L is those rows of C. */
static void carve(const rlmpc_qp_data *d, c_float *r, rlmpc_window *win) {
    const int size = d->size, rows = d->rows, horizon = d->source->horizon;
    win->hessian = r; r += size * size;
    win->constraints = r; r += rows * size;
    win->moving_map_t = r; r += d->params * (size + 2 * rows);
    win->moving_base = r; r += size + 2 * rows;
    win->phi = r; r += horizon * N_STATES * N_STATES;
    win->gamma_l = d->source->state_lower != NULL
                       ? win->constraints + (size_t)horizon * N_INPUTS * size
                       : r;
    r += horizon * N_STATES * size;
    win->weighted_gamma = r; r += N_STATES * size;
    win->linear = r;
}

/* Row counts of a window: inputs, states, first rows, and the rows before the step rows. */
typedef struct {
    int inputs, states, firsts, ahead;
} window_rows;

static window_rows count_rows(const rlmpc_window_source *s) {
    window_rows w;
    w.inputs = s->horizon * N_INPUTS;
    w.states = s->state_lower != NULL ? s->horizon * N_STATES : 0;
    w.firsts = s->first_rows;
    w.ahead = w.inputs + w.states + w.firsts;
    return w;
}

void RLMPC_NAME(prepare_window)(const rlmpc_qp_data *d, const rlmpc_controller_data *controller,
                                c_float *storage) {
    const rlmpc_window_source *s = d->source;
    const int n = N_STATES, m = N_INPUTS, size = d->size, rows = d->rows, horizon = s->horizon;
    const int moving = size + 2 * rows;
    const window_rows w = count_rows(s);
    c_float a[N_STATES * N_STATES], b[N_STATES * N_INPUTS];
    c_float *lower, *upper;
    rlmpc_window win;
    int i, j, r, c;

    carve(d, storage, &win);
    lower = win.moving_base + size;
    upper = win.moving_base + size + rows;
    /* B's last row, the same at every sample (a neutral sample gives it) */
    RLMPC_NAME(sample_model)(controller->model, 0, 0, a, b);
    for (j = 0; j < horizon; ++j) { /* Phi_j's last row; Gamma L's e_theta row */
        const c_float *input = s->input_map + (size_t)j * m * size; /* L_j (m x size) */
        c_float *theta = win.gamma_l + ((size_t)j * n + 2) * size;
        for (c = 0; c < n; ++c) win.phi[(j * n + 2) * n + c] = c == 2 ? 1 : 0;
        for (c = 0; c < size; ++c) {
            const c_float drive = b[2 * m] * input[c] + b[2 * m + 1] * input[size + c];
            theta[c] = j == 0 ? drive : theta[c - n * size] + drive;
        }
    }
    for (r = 0; r < w.inputs; ++r) { /* the inputs' rows L */
        for (c = 0; c < size; ++c) win.constraints[r * size + c] = s->input_map[r * size + c];
    }
    for (r = 0; r < w.states; ++r) {
        lower[w.inputs + r] = s->state_lower[r % n];
        upper[w.inputs + r] = s->state_upper[r % n];
    }
    for (r = 0; r < w.firsts; ++r) {
        lower[w.inputs + w.states + r] = s->first_lower[r];
        upper[w.inputs + w.states + r] = s->first_upper[r];
    }
    for (r = 0; s->has_steps && r < w.inputs; ++r) { /* the steps' rows L_j - L_{j-1} */
        for (c = 0; c < size; ++c) {
            const c_float here = s->input_map[r * size + c];
            win.constraints[(w.ahead + r) * size + c] =
                r < m ? here : here - s->input_map[(r - m) * size + c];
        }
    }
    for (i = 0; i < size; ++i) win.moving_base[i] = 0;
    /* the moving map, stored by parameter: e0_i: [F[:, i]; T[:, i]; T[:, i]], T = -offset
       (-Phi on the state rows: -[0, 0, 1] on the e_theta rows); u_ref_i: [0; select;
       select]. F, the other state rows and the first rows are the window's. */
    for (i = 0; i < d->params; ++i) {
        c_float *column = win.moving_map_t + (size_t)i * moving;
        for (r = 0; r < moving; ++r) column[r] = 0;
        if (i < n) {
            for (r = 2; r < w.states; r += n) {
                column[size + w.inputs + r] = i == 2 ? -1 : 0;
                column[size + rows + w.inputs + r] = i == 2 ? -1 : 0;
            }
        } else {
            const int row = w.ahead + (i - n); /* u_0 - u_ref of that input */
            column[size + row] = 1;
            column[size + rows + row] = 1;
        }
    }
}

/* Whether a weight (n x n, row-major) has zero off-diagonal entries: then V = W (Gamma L)_j
   is formed row by row as W_kk times row k (the zero products of the full sum add nothing). */
static int is_diagonal(const c_float *w) {
    return w[1] == 0 && w[2] == 0 && w[3] == 0 && w[5] == 0 && w[6] == 0 && w[7] == 0;
}

/* Phi, the first two rows of each (Gamma L)_j, H and F of the window whose sample j is at
   reference + j * stride (the last rows are the prepared constants, see the top): with
   Phi_{j-1}'s last row [0, 0, 1] and (Gamma L)_{j-1} = [g0; g1; g2],
     Phi_j[i, :]        = a_i0 Phi_{j-1}[0, :] + a_i1 Phi_{j-1}[1, :] + a_i2 [0, 0, 1],
     (Gamma L)_j[i, :]  = a_i0 g0 + a_i1 g1 + a_i2 g2 + B_j[i, :] L_j         (i = 0, 1).
   H and F are summed block by block as the blocks are formed, H's upper triangle only (it is
   symmetric by construction), from V = W_j (Gamma L)_j (W_j symmetric):
     H += (Gamma L)_j' V,  F += V' Phi_j  (Phi_j's last row adds V's last row to F[:, 2]).
   F is written to win->linear (size x n, row-major). */
static void condense(const rlmpc_window_source *s, const rlmpc_error_model *model,
                     const c_float *reference, int stride, int size, rlmpc_window *win) {
    const int n = N_STATES, m = N_INPUTS, horizon = s->horizon;
    const int diagonal_q = is_diagonal(s->q), diagonal_p = is_diagonal(s->p);
    c_float *hessian = win->hessian, *linear = win->linear;
    c_float v[N_STATES][RLMPC_MAX_SIZE]; /* V of one block (a local: no store aliases it) */
    int i, j, c;
    for (i = 0; i < size; ++i) { /* H starts at L' Rbar L (its upper triangle) */
        for (c = i; c < size; ++c) hessian[i * size + c] = s->input_cost[i * size + c];
    }
    for (i = 0; i < size * n; ++i) linear[i] = 0;
    for (j = 0; j < horizon; ++j) {
        const c_float *sample = reference + (size_t)j * stride;
        const int last = j == horizon - 1, diagonal = last ? diagonal_p : diagonal_q;
        const c_float *weight = last ? s->p : s->q;
        const c_float *l0 = s->input_map + (size_t)j * m * size, *l1 = l0 + size; /* L_j */
        c_float *g0 = win->gamma_l + (size_t)j * n * size, *g1 = g0 + size;
        const c_float *g2 = g1 + size;
        const c_float *p0 = j > 0 ? g0 - n * size : g0, *p1 = p0 + size, *p2 = p1 + size;
        c_float *phi = win->phi + j * n * n;
        c_float a[N_STATES * N_STATES], b[N_STATES * N_INPUTS], w[N_STATES * N_STATES];
        c_float t0, t1, t2, t3, t4, t5; /* Phi_j's first two rows */
        RLMPC_NAME(sample_model)(model, sample[0], sample[1], a, b);
        for (i = 0; i < n * n; ++i) w[i] = weight[i];
        if (j == 0) { /* Phi_0 = A_0 */
            t0 = a[0], t1 = a[1], t2 = a[2], t3 = a[n], t4 = a[n + 1], t5 = a[n + 2];
        } else {
            const c_float *before = phi - n * n;
            t0 = a[0] * before[0] + a[1] * before[n];
            t1 = a[0] * before[1] + a[1] * before[n + 1];
            t2 = a[0] * before[2] + a[1] * before[n + 2] + a[2];
            t3 = a[n] * before[0] + a[n + 1] * before[n];
            t4 = a[n] * before[1] + a[n + 1] * before[n + 1];
            t5 = a[n] * before[2] + a[n + 1] * before[n + 2] + a[n + 2];
        }
        phi[0] = t0, phi[1] = t1, phi[2] = t2, phi[n] = t3, phi[n + 1] = t4, phi[n + 2] = t5;
        for (c = 0; c < size; ++c) { /* (Gamma L)_j's column c, V's and F's row c */
            const c_float x2 = g2[c];
            c_float x0 = b[0] * l0[c] + b[1] * l1[c], x1 = b[m] * l0[c] + b[m + 1] * l1[c];
            c_float y0, y1, y2, *f = linear + c * n;
            if (j > 0) { /* (Gamma L)_{j-1} is p0, p1, p2; (Gamma L)_0 = B_0 L_0 */
                x0 = a[0] * p0[c] + a[1] * p1[c] + a[2] * p2[c] + x0;
                x1 = a[n] * p0[c] + a[n + 1] * p1[c] + a[n + 2] * p2[c] + x1;
            }
            g0[c] = x0;
            g1[c] = x1;
            if (diagonal) {
                y0 = w[0] * x0, y1 = w[4] * x1, y2 = w[8] * x2;
            } else {
                y0 = w[0] * x0 + w[1] * x1 + w[2] * x2;
                y1 = w[3] * x0 + w[4] * x1 + w[5] * x2;
                y2 = w[6] * x0 + w[7] * x1 + w[8] * x2;
            }
            v[0][c] = y0, v[1][c] = y1, v[2][c] = y2;
            f[0] += y0 * t0 + y1 * t3;
            f[1] += y0 * t1 + y1 * t4;
            f[2] += y0 * t2 + y1 * t5 + y2;
        }
        for (i = 0; i < size; ++i) {
            const c_float x0 = g0[i], x1 = g1[i], x2 = g2[i];
            c_float *h = hessian + i * size;
            for (c = i; c < size; ++c) h[c] += x0 * v[0][c] + x1 * v[1][c] + x2 * v[2][c];
        }
    }
    for (i = 0; i < size; ++i) { /* the lower triangle */
        for (c = 0; c < i; ++c) hessian[i * size + c] = hessian[c * size + i];
    }
}

void RLMPC_NAME(condense_window)(const rlmpc_qp_data *d,
                                 const rlmpc_controller_data *controller,
                                 const c_float *reference, int stride, c_float *storage,
                                 rlmpc_window *win) {
    const rlmpc_window_source *s = d->source;
    const int n = N_STATES, m = N_INPUTS, size = d->size, rows = d->rows, horizon = s->horizon;
    const window_rows w = count_rows(s);
    const int moving = size + 2 * rows;
    c_float *lower, *upper, widest;
    int i, j, r, c;

    carve(d, storage, win);
    condense(s, controller->model, reference, stride, size, win);
    lower = win->moving_base + size;
    upper = win->moving_base + size + rows;
    for (j = 0; j < horizon; ++j) /* U(w+j) at the sample's w_ff */
        RLMPC_NAME(input_box)(s->inputs, controller->wheel_lower, controller->wheel_upper,
                              reference + (size_t)j * stride + 2, lower + j * m,
                              upper + j * m);
    for (r = 0; r < w.firsts; ++r) { /* F_r e_1: F_r (Gamma L)_0 eta, offset F_r Phi_0 */
        const c_float *normal = s->first_normals + (size_t)r * n;
        for (c = 0; c < size; ++c) {
            c_float acc = 0;
            for (j = 0; j < n; ++j) acc += normal[j] * win->gamma_l[j * size + c];
            win->constraints[(w.inputs + w.states + r) * size + c] = acc;
        }
    }
    for (r = 0; s->has_steps && r < w.inputs; ++r) {
        /* w_ff(w+j) - w_ff(w+j-1) of input r % m, j = r / m */
        const c_float *now = reference + (size_t)(r / m) * stride + 2;
        const c_float jump = r < m ? 0 : now[r % m] - (now - stride)[r % m];
        lower[w.ahead + r] = s->step_lower[r] - jump;
        upper[w.ahead + r] = s->step_upper[r] - jump;
    }
    /* the window's part of the moving map: F and -Phi's first two rows (rows j n, j n + 1
       of the state rows), -F_r Phi_0 on the first rows */
    for (i = 0; i < n; ++i) {
        c_float *column = win->moving_map_t + (size_t)i * moving;
        for (c = 0; c < size; ++c) column[c] = win->linear[c * n + i]; /* F[:, i] */
        for (r = 0; r < w.states; r += n) {
            const c_float top = -win->phi[r * n + i], middle = -win->phi[(r + 1) * n + i];
            column[size + w.inputs + r] = top;
            column[size + w.inputs + r + 1] = middle;
            column[size + rows + w.inputs + r] = top;
            column[size + rows + w.inputs + r + 1] = middle;
        }
        for (r = 0; r < w.firsts; ++r) {
            const c_float *normal = s->first_normals + (size_t)r * n;
            c_float acc = 0;
            for (j = 0; j < n; ++j) acc += normal[j] * win->phi[j * n + i];
            column[size + w.inputs + w.states + r] = -acc;
            column[size + rows + w.inputs + w.states + r] = -acc;
        }
    }
    /* no re-check map: the step checks C eta against the bounds it forms (rlmpc.c) */
    widest = rows > 0 ? upper[0] - lower[0] : 0;
    for (r = 1; r < rows; ++r) {
        if (upper[r] - lower[r] > widest) widest = upper[r] - lower[r];
    }
    win->slack = RLMPC_SLACK_FACTOR * d->primal_tol * (1 + widest);
}

void RLMPC_NAME(window_first_step)(const rlmpc_qp_data *d, c_float *storage, const c_float **a,
                                   const c_float **response) {
    rlmpc_window win;
    carve(d, storage, &win);
    *a = win.phi;          /* Phi_0 = A_0 */
    *response = win.gamma_l; /* (Gamma L)_0 = B_0 L_0 */
}
