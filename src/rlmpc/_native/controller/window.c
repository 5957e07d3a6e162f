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
 */
#include "window.h"

#include <stddef.h>

#include "sample_model.h"

#define N_STATES RLMPC_STATES
#define N_INPUTS RLMPC_INPUTS

/* Carve the storage into the window's arrays (the order of RLMPC_WINDOW_REALS). */
static void carve(rlmpc_window *win, c_float *r, int size, int rows, int params, int horizon) {
    win->hessian = r; r += size * size;
    win->constraints = r; r += rows * size;
    win->moving_map_t = r; r += params * (size + 2 * rows);
    win->moving_base = r; r += size + 2 * rows;
    win->phi = r; r += horizon * N_STATES * N_STATES;
    win->gamma_l = r; r += horizon * N_STATES * size;
    win->weighted_gamma = r; r += N_STATES * size;
    win->linear = r;
}

/* Phi, Gamma L, H and F of the window whose sample j is at reference + j * stride, with the
   error model's structure used: every A_j = [[a0, a1, a2], [a3, a4, a5], [0, 0, 1]] (the
   reference enters only a0..a5, sample_model.h), so Phi_j keeps the last row [0, 0, 1] and
   the last row of Gamma L grows by B_j's last row alone; H and F are summed block by block
   as the blocks are formed, H's upper triangle only (it is symmetric by construction):
     H += (Gamma L)_j' (W_j (Gamma L)_j),  F += (W_j (Gamma L)_j)' Phi_j  (W_j symmetric).
   F is written to win->linear (size x n, row-major). */
static void condense(const rlmpc_window_source *s, const rlmpc_error_model *model,
                     const c_float *reference, int stride, int size, rlmpc_window *win) {
    const int n = N_STATES, m = N_INPUTS, horizon = s->horizon;
    c_float *hessian = win->hessian, *weighted = win->weighted_gamma, *linear = win->linear;
    const c_float *previous = NULL, *before = NULL; /* (Gamma L)_{j-1}, Phi_{j-1} */
    int i, j, c, k;
    for (i = 0; i < size * size; ++i) hessian[i] = 0;
    for (i = 0; i < size * n; ++i) linear[i] = 0;
    for (j = 0; j < horizon; ++j) {
        const c_float *sample = reference + (size_t)j * stride;
        const c_float *weight = j == horizon - 1 ? s->p : s->q;
        const c_float *input = s->input_map + (size_t)j * m * size; /* L_j (m x size) */
        c_float *response = win->gamma_l + (size_t)j * n * size, *phi = win->phi + j * n * n;
        c_float a[N_STATES * N_STATES], b[N_STATES * N_INPUTS];
        RLMPC_NAME(sample_model)(model, sample[0], sample[1], a, b);
        for (c = 0; c < size; ++c) { /* (Gamma L)_j = A_j (Gamma L)_{j-1} + B_j L_j */
            const c_float l0 = input[c], l1 = input[size + c];
            for (i = 0; i < n; ++i) {
                const c_float drive = b[i * m] * l0 + b[i * m + 1] * l1;
                c_float v = drive;
                if (previous != NULL) {
                    const c_float *r = previous + c;
                    v = i < 2 ? a[i * n] * r[0] + a[i * n + 1] * r[size] + a[i * n + 2] * r[2 * size]
                                + drive
                              : r[2 * size] + drive;
                }
                response[i * size + c] = v;
            }
        }
        for (c = 0; c < n; ++c) { /* Phi_j = A_j Phi_{j-1}, Phi_{-1} = I */
            for (i = 0; i < 2; ++i) {
                phi[i * n + c] = before == NULL ? a[i * n + c]
                                                : a[i * n] * before[c] + a[i * n + 1] * before[n + c] +
                                                      a[i * n + 2] * before[2 * n + c];
            }
            phi[2 * n + c] = c == 2 ? 1 : 0;
        }
        for (i = 0; i < n; ++i) { /* W_j (Gamma L)_j */
            for (c = 0; c < size; ++c) {
                c_float acc = 0;
                for (k = 0; k < n; ++k) acc += weight[i * n + k] * response[k * size + c];
                weighted[i * size + c] = acc;
            }
        }
        for (i = 0; i < size; ++i) {
            for (c = i; c < size; ++c) {
                for (k = 0; k < n; ++k)
                    hessian[i * size + c] += response[k * size + i] * weighted[k * size + c];
            }
            for (c = 0; c < n; ++c) {
                for (k = 0; k < n; ++k) linear[i * n + c] += weighted[k * size + i] * phi[k * n + c];
            }
        }
        previous = response;
        before = phi;
    }
    for (i = 0; i < size; ++i) { /* + L' Rbar L, then the lower triangle */
        for (c = i; c < size; ++c) hessian[i * size + c] += s->input_cost[i * size + c];
        for (c = 0; c < i; ++c) hessian[i * size + c] = hessian[c * size + i];
    }
}

void RLMPC_NAME(condense_window)(const rlmpc_qp_data *d,
                                 const rlmpc_controller_data *controller,
                                 const c_float *reference, int stride, c_float *storage,
                                 rlmpc_window *win) {
    const rlmpc_window_source *s = d->source;
    const int n = N_STATES, m = N_INPUTS, size = d->size, rows = d->rows, horizon = s->horizon;
    const int inputs = horizon * m, states = s->state_lower != NULL ? horizon * n : 0;
    const int firsts = s->first_rows, ahead = inputs + states + firsts; /* rows before steps */
    const int moving = size + 2 * rows;
    c_float *lower, *upper, widest = 0;
    int i, j, r, c;

    carve(win, storage, size, rows, d->params, horizon);
    condense(s, controller->model, reference, stride, size, win);
    lower = win->moving_base + size;
    upper = win->moving_base + size + rows;
    for (i = 0; i < size; ++i) win->moving_base[i] = 0;
    /* rows: inputs, then states, then input steps */
    for (j = 0; j < horizon; ++j) /* U(w+j) at the sample's w_ff */
        RLMPC_NAME(input_box)(s->inputs, controller->wheel_lower, controller->wheel_upper,
                              reference + (size_t)j * stride + 2, lower + j * m,
                              upper + j * m);
    for (r = 0; r < inputs; ++r) {
        for (c = 0; c < size; ++c) win->constraints[r * size + c] = s->input_map[r * size + c];
    }
    for (r = 0; r < states; ++r) {
        for (c = 0; c < size; ++c)
            win->constraints[(inputs + r) * size + c] = win->gamma_l[r * size + c];
        lower[inputs + r] = s->state_lower[r % n];
        upper[inputs + r] = s->state_upper[r % n];
    }
    for (r = 0; r < firsts; ++r) { /* F_r e_1: F_r (Gamma L)_0 eta, offset F_r Phi_0 */
        const c_float *normal = s->first_normals + (size_t)r * n;
        for (c = 0; c < size; ++c) {
            c_float acc = 0;
            for (j = 0; j < n; ++j) acc += normal[j] * win->gamma_l[j * size + c];
            win->constraints[(inputs + states + r) * size + c] = acc;
        }
        lower[inputs + states + r] = s->first_lower[r];
        upper[inputs + states + r] = s->first_upper[r];
    }
    if (s->has_steps) {
        const int first = ahead;
        for (r = 0; r < inputs; ++r) { /* w_ff(w+j) - w_ff(w+j-1) of input r % m, j = r / m */
            const c_float *now = reference + (size_t)(r / m) * stride + 2;
            const c_float jump = r < m ? 0 : now[r % m] - (now - stride)[r % m];
            for (c = 0; c < size; ++c) {
                const c_float here = s->input_map[r * size + c];
                win->constraints[(first + r) * size + c] =
                    r < m ? here : here - s->input_map[(r - m) * size + c];
            }
            lower[first + r] = s->step_lower[r] - jump;
            upper[first + r] = s->step_upper[r] - jump;
        }
    }
    /* the moving map, stored by parameter: e0_i: [F[:, i]; T[:, i]; T[:, i]], T = -offset
       (-Phi on the state rows); u_ref_i: [0; select; select] */
    for (i = 0; i < d->params; ++i) {
        c_float *column = win->moving_map_t + (size_t)i * moving;
        for (r = 0; r < moving; ++r) column[r] = 0;
        if (i < n) {
            for (c = 0; c < size; ++c) column[c] = win->linear[c * n + i]; /* F[:, i] */
            for (r = 0; r < states; ++r) {
                column[size + inputs + r] = -win->phi[r * n + i];
                column[size + rows + inputs + r] = -win->phi[r * n + i];
            }
            for (r = 0; r < firsts; ++r) {
                const c_float *normal = s->first_normals + (size_t)r * n;
                c_float acc = 0;
                for (j = 0; j < n; ++j) acc += normal[j] * win->phi[j * n + i];
                column[size + inputs + states + r] = -acc;
                column[size + rows + inputs + states + r] = -acc;
            }
        } else {
            const int row = ahead + (i - n); /* u_0 - u_ref of that input */
            column[size + row] = 1;
            column[size + rows + row] = 1;
        }
    }
    /* no re-check map: the step checks C eta against the bounds it forms (rlmpc.c) */
    for (r = 0; r < rows; ++r) {
        if (upper[r] - lower[r] > widest || r == 0) widest = upper[r] - lower[r];
    }
    win->slack = RLMPC_SLACK_FACTOR * d->primal_tol * (1 + widest);
}

void RLMPC_NAME(window_first_step)(const rlmpc_qp_data *d, c_float *storage, const c_float **a,
                                   const c_float **response) {
    rlmpc_window win;
    carve(&win, storage, d->size, d->rows, d->params, d->source->horizon);
    *a = win.phi;          /* Phi_0 = A_0 */
    *response = win.gamma_l; /* (Gamma L)_0 = B_0 L_0 */
}
