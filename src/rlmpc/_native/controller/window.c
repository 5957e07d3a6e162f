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
 * they are not stored: rlmpc_window_bounds forms [f; lower; upper] at p from F, Phi and the
 * base [0; c_lo; c_hi], the map's nonzero terms in its order. A plan is feasible iff
 * max(C eta - upper, lower - C eta) <= slack (the step's re-check: no map of its own is
 * condensed).
 *
 * The error model's structure splits a window into what its samples change and what they do
 * not (sample_model.h): every A_j = [[a0, a1, a2], [a3, a4, a5], [0, 0, 1]] and B_j's last
 * row is Ts times B_c's, the same at every sample. So the last row of every Phi_j is
 * [0, 0, 1], the e_theta rows of Gamma L are sums of that constant row times L_i, and the
 * input and input-step rows of C, the state box and the first rows' bounds do not depend on
 * the reference. rlmpc_prepare_window writes those once
 * into a window's storage; rlmpc_condense_window writes the rest at every window, and
 * nothing else writes the storage (the invariant that keeps the constant parts valid).
 * With a state box, Gamma L is the state rows of C themselves (no copy), and Gamma L's own
 * region holds the sums over the blocks of the e_theta rows t_j, which no sample changes:
 * sum_j W_j[2, 2] t_j' t_j, H's part from them, and sum_j W_j[2, 2] t_j, F's column 2
 * part; each block then adds only what its rows 0 and 1 change (for a diagonal W, V's
 * third row is not formed at all).
 */
#include "window.h"

#include <stddef.h>

#include "sample_model.h"

#define N_STATES RLMPC_STATES
#define N_INPUTS RLMPC_INPUTS

/* The default basis' four variables as two pairs of doubles (SSE2, part of every x86-64):
   the kernels below then sum each entry as their scalar loops do, in the same order. */
#if (defined(__SSE2__) || defined(_M_X64)) && !defined(DAQP_SINGLE_PRECISION)
#include <emmintrin.h>
#define WINDOW_PAIRS 1
#else
#define WINDOW_PAIRS 0
#endif

/* Carve the storage into the window's arrays (the order of RLMPC_WINDOW_REALS); with state
   rows, Gamma L is those rows of C. */
static void carve(const rlmpc_qp_data *d, c_float *r, rlmpc_window *win) {
    const int size = d->size, rows = d->rows, horizon = d->source->horizon;
    win->hessian = r; r += size * size;
    win->constraints = r; r += rows * size;
    win->moving_base = r; r += size + 2 * rows;
    win->phi = r; r += horizon * N_STATES * N_STATES;
    win->gamma_l = d->source->state_lower != NULL
                       ? win->constraints + (size_t)horizon * N_INPUTS * size
                       : r;
    /* with Gamma L in C, its own region holds the e_theta rows' constant sums if they fit */
    win->theta_hessian = win->theta_linear = win->fixed_widest = NULL;
    if (win->gamma_l != r && size * (size + 1) + 1 <= horizon * N_STATES * size) {
        win->theta_hessian = r;
        win->theta_linear = r + size * size;
        win->fixed_widest = r + size * (size + 1);
    }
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

/* max(widest, upper[r] - lower[r] for r in [from, to)), a NaN width left out. */
static c_float wider(const c_float *lower, const c_float *upper, int from, int to,
                     c_float widest) {
    int r;
    for (r = from; r < to; ++r) {
        if (upper[r] - lower[r] > widest) widest = upper[r] - lower[r];
    }
    return widest;
}

void RLMPC_NAME(prepare_window)(const rlmpc_qp_data *d, const rlmpc_controller_data *controller,
                                c_float *storage) {
    const rlmpc_window_source *s = d->source;
    const int n = N_STATES, m = N_INPUTS, size = d->size, rows = d->rows, horizon = s->horizon;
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
    if (win.theta_hessian != NULL) { /* sum_j W_j[2, 2] t_j' t_j and sum_j W_j[2, 2] t_j */
        for (i = 0; i < size * size; ++i) win.theta_hessian[i] = 0;
        for (c = 0; c < size; ++c) win.theta_linear[c] = 0;
        for (j = 0; j < horizon; ++j) {
            const c_float *theta = win.gamma_l + ((size_t)j * n + 2) * size;
            const c_float weight = (j == horizon - 1 ? s->p : s->q)[2 * n + 2];
            for (i = 0; i < size; ++i) {
                for (c = 0; c < size; ++c)
                    win.theta_hessian[i * size + c] += theta[i] * (weight * theta[c]);
                win.theta_linear[i] += weight * theta[i];
            }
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
    if (win.fixed_widest != NULL) { /* the state rows come first: w.states > 0 */
        *win.fixed_widest = wider(lower, upper, w.inputs + 1, w.ahead,
                                  upper[w.inputs] - lower[w.inputs]);
    }
    for (r = 0; s->has_steps && r < w.inputs; ++r) { /* the steps' rows L_j - L_{j-1} */
        for (c = 0; c < size; ++c) {
            const c_float here = s->input_map[r * size + c];
            win.constraints[(w.ahead + r) * size + c] =
                r < m ? here : here - s->input_map[(r - m) * size + c];
        }
    }
    for (i = 0; i < size; ++i) win.moving_base[i] = 0; /* f's base: f = F e0 */
}

/* Whether a weight (n x n, row-major) has zero off-diagonal entries: then V = W (Gamma L)_j
   is formed row by row as W_kk times row k (the zero products of the full sum add nothing). */
static int is_diagonal(const c_float *w) {
    return w[1] == 0 && w[2] == 0 && w[3] == 0 && w[5] == 0 && w[6] == 0 && w[7] == 0;
}

/* rows 0 and 1 of (Gamma L)_j = A_j (Gamma L)_{j-1} + B_j L_j (previous: (Gamma L)_{j-1}'s
   three rows, NULL for j = 0; input: L_j's two rows), into g (two rows of size). */
static void next_response(int size, const c_float *a, const c_float *b,
                          const c_float *restrict previous, const c_float *restrict input,
                          c_float *restrict g) {
    const int n = N_STATES, m = N_INPUTS;
    const c_float *l0 = input, *l1 = input + size;
    int c;
    if (previous == NULL) {
        for (c = 0; c < size; ++c) {
            g[c] = b[0] * l0[c] + b[1] * l1[c];
            g[size + c] = b[m] * l0[c] + b[m + 1] * l1[c];
        }
        return;
    }
#if WINDOW_PAIRS
    if (size == 4) {
        const __m128d a0 = _mm_set1_pd(a[0]), a1 = _mm_set1_pd(a[1]), a2 = _mm_set1_pd(a[2]);
        const __m128d a3 = _mm_set1_pd(a[n]), a4 = _mm_set1_pd(a[n + 1]);
        const __m128d a5 = _mm_set1_pd(a[n + 2]);
        const __m128d b0 = _mm_set1_pd(b[0]), b1 = _mm_set1_pd(b[1]);
        const __m128d b2 = _mm_set1_pd(b[m]), b3 = _mm_set1_pd(b[m + 1]);
        for (c = 0; c < 4; c += 2) {
            const __m128d p0 = _mm_loadu_pd(previous + c), p1 = _mm_loadu_pd(previous + 4 + c);
            const __m128d p2 = _mm_loadu_pd(previous + 8 + c);
            const __m128d u0 = _mm_loadu_pd(l0 + c), u1 = _mm_loadu_pd(l1 + c);
            __m128d top = _mm_add_pd(_mm_mul_pd(a0, p0), _mm_mul_pd(a1, p1));
            __m128d middle = _mm_add_pd(_mm_mul_pd(a3, p0), _mm_mul_pd(a4, p1));
            top = _mm_add_pd(_mm_add_pd(top, _mm_mul_pd(a2, p2)),
                             _mm_add_pd(_mm_mul_pd(b0, u0), _mm_mul_pd(b1, u1)));
            middle = _mm_add_pd(_mm_add_pd(middle, _mm_mul_pd(a5, p2)),
                                _mm_add_pd(_mm_mul_pd(b2, u0), _mm_mul_pd(b3, u1)));
            _mm_storeu_pd(g + c, top);
            _mm_storeu_pd(g + 4 + c, middle);
        }
        return;
    }
#endif
    {
        const c_float *p0 = previous, *p1 = p0 + size, *p2 = p1 + size;
        const c_float a0 = a[0], a1 = a[1], a2 = a[2], a3 = a[n], a4 = a[n + 1], a5 = a[n + 2];
        const c_float b0 = b[0], b1 = b[1], b2 = b[m], b3 = b[m + 1];
        for (c = 0; c < size; ++c) {
            g[c] = a0 * p0[c] + a1 * p1[c] + a2 * p2[c] + (b0 * l0[c] + b1 * l1[c]);
            g[size + c] = a3 * p0[c] + a4 * p1[c] + a5 * p2[c] + (b2 * l0[c] + b3 * l1[c]);
        }
    }
}

/* V = W (Gamma L)_j (three rows of size) from the block's rows g (three rows of size); with
   the e_theta terms prepared (theta_known), V's last row leaves out W[2, 2] g2 (prepared), so
   that it is zero for a diagonal W and is not formed (accumulate is told). */
static void weigh(int size, const c_float *w, int diagonal, int theta_known,
                  const c_float *restrict g, c_float *restrict v) {
    const c_float *g0 = g, *g1 = g + size, *g2 = g + 2 * size;
    const c_float last = theta_known ? 0 : w[8];
    int c;
    if (diagonal) {
        const c_float w0 = w[0], w4 = w[4];
        for (c = 0; c < size; ++c) {
            v[c] = w0 * g0[c];
            v[size + c] = w4 * g1[c];
        }
        for (c = 0; !theta_known && c < size; ++c) v[2 * size + c] = last * g2[c];
        return;
    }
    for (c = 0; c < size; ++c) {
        v[c] = w[0] * g0[c] + w[1] * g1[c] + w[2] * g2[c];
        v[size + c] = w[3] * g0[c] + w[4] * g1[c] + w[5] * g2[c];
        v[2 * size + c] = w[6] * g0[c] + w[7] * g1[c] + last * g2[c];
    }
}

/* H's upper triangle += (Gamma L)_j' V and F' += Phi_j' V (F' stored n x size), with
   Phi_j's last row [0, 0, 1]: F'[k, :] += phi_0k V[0, :] + phi_1k V[1, :] (+ V[2, :], k = 2);
   V's last row is left out where it is zero (third = 0: a diagonal W, its e_theta term
   prepared). */
static void accumulate(int size, const c_float *phi, const c_float *restrict g,
                       const c_float *restrict v, int third, c_float *restrict hessian,
                       c_float *restrict linear_t) {
    const int n = N_STATES;
    const c_float *v0 = v, *v1 = v + size, *v2 = v + 2 * size;
    int i, c, k;
#if WINDOW_PAIRS
    if (size == 4) { /* H's rows 0, 1 whole, rows 2, 3 from column 2: the entries below the
                        diagonal this adds to are written from the upper triangle after */
        const __m128d v0_lo = _mm_loadu_pd(v0), v0_hi = _mm_loadu_pd(v0 + 2);
        const __m128d v1_lo = _mm_loadu_pd(v1), v1_hi = _mm_loadu_pd(v1 + 2);
        const __m128d v2_lo = _mm_loadu_pd(v2), v2_hi = _mm_loadu_pd(v2 + 2);
        for (k = 0; k < n; ++k) {
            const __m128d top = _mm_set1_pd(phi[k]), middle = _mm_set1_pd(phi[n + k]);
            c_float *f = linear_t + k * 4;
            __m128d lo = _mm_add_pd(_mm_mul_pd(top, v0_lo), _mm_mul_pd(middle, v1_lo));
            __m128d hi = _mm_add_pd(_mm_mul_pd(top, v0_hi), _mm_mul_pd(middle, v1_hi));
            if (k == 2 && third) {
                lo = _mm_add_pd(lo, v2_lo);
                hi = _mm_add_pd(hi, v2_hi);
            }
            _mm_storeu_pd(f, _mm_add_pd(_mm_loadu_pd(f), lo));
            _mm_storeu_pd(f + 2, _mm_add_pd(_mm_loadu_pd(f + 2), hi));
        }
        for (i = 0; i < 4; ++i) {
            const __m128d x0 = _mm_set1_pd(g[i]), x1 = _mm_set1_pd(g[4 + i]);
            const __m128d x2 = _mm_set1_pd(third ? g[8 + i] : 0);
            c_float *h = hessian + i * 4;
            for (c = i < 2 ? 0 : 2; c < 4; c += 2) {
                const __m128d w0 = c == 0 ? v0_lo : v0_hi, w1 = c == 0 ? v1_lo : v1_hi;
                __m128d sum = _mm_add_pd(_mm_mul_pd(x0, w0), _mm_mul_pd(x1, w1));
                if (third) sum = _mm_add_pd(sum, _mm_mul_pd(x2, c == 0 ? v2_lo : v2_hi));
                _mm_storeu_pd(h + c, _mm_add_pd(_mm_loadu_pd(h + c), sum));
            }
        }
        return;
    }
#endif
    for (k = 0; k < n; ++k) {
        const c_float top = phi[k], middle = phi[n + k];
        c_float *f = linear_t + k * size;
        if (k < 2 || !third) {
            for (c = 0; c < size; ++c) f[c] += top * v0[c] + middle * v1[c];
        } else {
            for (c = 0; c < size; ++c) f[c] += top * v0[c] + middle * v1[c] + v2[c];
        }
    }
    if (!third) {
        for (i = 0; i < size; ++i) {
            const c_float x0 = g[i], x1 = g[size + i];
            c_float *h = hessian + i * size;
            for (c = i; c < size; ++c) h[c] += x0 * v0[c] + x1 * v1[c];
        }
        return;
    }
    for (i = 0; i < size; ++i) {
        const c_float x0 = g[i], x1 = g[size + i], x2 = g[2 * size + i];
        c_float *h = hessian + i * size;
        for (c = i; c < size; ++c) h[c] += x0 * v0[c] + x1 * v1[c] + x2 * v2[c];
    }
}

/* Rows 0 and 1 of Phi_j = A_j Phi_{j-1} (before: Phi_{j-1}, NULL for j = 0: Phi_0 = A_0),
   with Phi_{j-1}'s last row [0, 0, 1]:
     Phi_j[i, :] = a_i0 Phi_{j-1}[0, :] + a_i1 Phi_{j-1}[1, :] + a_i2 [0, 0, 1]. */
static inline void next_phi(const c_float *a, const c_float *before, c_float *phi) {
    const int n = N_STATES;
    int i, c;
    if (before == NULL) {
        for (c = 0; c < 2 * n; ++c) phi[c] = a[c];
        return;
    }
    for (i = 0; i < 2; ++i) {
        const c_float left = a[i * n], right = a[i * n + 1];
        phi[i * n] = left * before[0] + right * before[n];
        phi[i * n + 1] = left * before[1] + right * before[n + 1];
        phi[i * n + 2] = left * before[2] + right * before[n + 2] + a[i * n + 2];
    }
}

/* Block j of a window as both block loops see it: its rows in the storage, its inputs' rows
   and weight, and its error model (a, b) with Phi_j's rows 0 and 1 formed (next_phi). */
typedef struct {
    c_float *g, *phi;                         /* (Gamma L)_j's rows, Phi_j's */
    const c_float *previous, *input, *weight; /* (Gamma L)_{j-1} (NULL for j = 0), L_j, W_j */
    int diagonal;                             /* W_j has no off-diagonal entry */
} window_block;

static inline void open_block(const rlmpc_window_source *s, const rlmpc_error_model *model,
                              const c_float *reference, int stride, int size, int j,
                              int diagonal_q, int diagonal_p, rlmpc_window *win,
                              c_float a[RLMPC_STATES * RLMPC_STATES],
                              c_float b[RLMPC_STATES * RLMPC_INPUTS], window_block *block) {
    const int n = N_STATES, last = j == s->horizon - 1;
    const c_float *sample = reference + (size_t)j * stride;
    block->g = win->gamma_l + (size_t)j * n * size;
    block->phi = win->phi + j * n * n;
    block->previous = j > 0 ? block->g - n * size : NULL;
    block->input = s->input_map + (size_t)j * N_INPUTS * size;
    block->weight = last ? s->p : s->q;
    block->diagonal = last ? diagonal_p : diagonal_q;
    RLMPC_NAME(sample_model)(model, sample[0], sample[1], a, b);
    next_phi(a, j > 0 ? block->phi - n * n : NULL, block->phi);
}

#if WINDOW_PAIRS && defined(RLMPC_DISPATCH_AVX) && defined(__x86_64__) && \
    (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#include "window_ldp.h" /* whether the processor runs AVX: rlmpc_window_ldp_use_avx */
#define WINDOW_AVX 1

/* next_response, weigh and accumulate of one block of the default basis' four variables
   in 256-bit registers (one row of Gamma L, V, F' or H in each): each entry the same
   products summed in the same order as the SSE2 pairs and the scalar loops, so the window is
   the same bit for bit (a zero's sign aside) where the compiler keeps that order (see
   window_ldp.c). H's rows 2 and 3 are summed whole: their
   entries below the diagonal are written from the upper triangle after (condense). */
__attribute__((target("avx"))) static inline void block4_avx(const c_float *a, const c_float *b,
                                                     const c_float *restrict previous,
                                                     const c_float *restrict input,
                                                     const c_float *w, int diagonal,
                                                     int theta_known, const c_float *phi,
                                                     c_float *restrict g,
                                                     c_float *restrict hessian,
                                                     c_float *restrict linear_t) {
    const int n = N_STATES, m = N_INPUTS;
    const __m256d l0 = _mm256_loadu_pd(input), l1 = _mm256_loadu_pd(input + 4);
    const __m256d g2 = _mm256_loadu_pd(g + 8); /* the prepared e_theta row */
    const __m256d drive0 = _mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(b[0]), l0),
                                         _mm256_mul_pd(_mm256_set1_pd(b[1]), l1));
    const __m256d drive1 = _mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(b[m]), l0),
                                         _mm256_mul_pd(_mm256_set1_pd(b[m + 1]), l1));
    const int third = !(diagonal && theta_known);
    __m256d g0 = drive0, g1 = drive1, v0, v1, v2 = _mm256_setzero_pd();
    int i, k;
    if (previous != NULL) { /* ((a_i0 g0 + a_i1 g1) + a_i2 g2) + (b_i0 L0 + b_i1 L1) */
        const __m256d p0 = _mm256_loadu_pd(previous), p1 = _mm256_loadu_pd(previous + 4);
        const __m256d p2 = _mm256_loadu_pd(previous + 8);
        g0 = _mm256_add_pd(_mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(a[0]), p0),
                                                       _mm256_mul_pd(_mm256_set1_pd(a[1]), p1)),
                                         _mm256_mul_pd(_mm256_set1_pd(a[2]), p2)),
                           drive0);
        g1 = _mm256_add_pd(_mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(a[n]), p0),
                                                       _mm256_mul_pd(_mm256_set1_pd(a[n + 1]), p1)),
                                         _mm256_mul_pd(_mm256_set1_pd(a[n + 2]), p2)),
                           drive1);
    }
    _mm256_storeu_pd(g, g0);
    _mm256_storeu_pd(g + 4, g1);
    if (diagonal) { /* weigh: W_kk times row k, the last row left out where it is known */
        v0 = _mm256_mul_pd(_mm256_set1_pd(w[0]), g0);
        v1 = _mm256_mul_pd(_mm256_set1_pd(w[4]), g1);
        if (!theta_known) v2 = _mm256_mul_pd(_mm256_set1_pd(w[8]), g2);
    } else {
        const __m256d last = _mm256_set1_pd(theta_known ? 0 : w[8]);
        v0 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(w[0]), g0),
                                         _mm256_mul_pd(_mm256_set1_pd(w[1]), g1)),
                           _mm256_mul_pd(_mm256_set1_pd(w[2]), g2));
        v1 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(w[3]), g0),
                                         _mm256_mul_pd(_mm256_set1_pd(w[4]), g1)),
                           _mm256_mul_pd(_mm256_set1_pd(w[5]), g2));
        v2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(w[6]), g0),
                                         _mm256_mul_pd(_mm256_set1_pd(w[7]), g1)),
                           _mm256_mul_pd(last, g2));
    }
    for (k = 0; k < n; ++k) { /* F'[k, :] += (phi_0k V0 + phi_1k V1) (+ V2, k = 2) */
        __m256d sum = _mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(phi[k]), v0),
                                    _mm256_mul_pd(_mm256_set1_pd(phi[n + k]), v1));
        if (k == 2 && third) sum = _mm256_add_pd(sum, v2);
        _mm256_storeu_pd(linear_t + k * 4, _mm256_add_pd(_mm256_loadu_pd(linear_t + k * 4), sum));
    }
    for (i = 0; i < 4; ++i) { /* H[i, :] += (g0_i V0 + g1_i V1) (+ g2_i V2) */
        __m256d sum = _mm256_add_pd(_mm256_mul_pd(_mm256_broadcast_sd(g + i), v0),
                                    _mm256_mul_pd(_mm256_broadcast_sd(g + 4 + i), v1));
        if (third) sum = _mm256_add_pd(sum, _mm256_mul_pd(_mm256_broadcast_sd(g + 8 + i), v2));
        _mm256_storeu_pd(hessian + i * 4, _mm256_add_pd(_mm256_loadu_pd(hessian + i * 4), sum));
    }
}

/* condense's blocks (its loop over j) with block4_avx for the default basis. */
__attribute__((target("avx"))) static void blocks4_avx(const rlmpc_window_source *s,
                                                      const rlmpc_error_model *model,
                                                      const c_float *reference, int stride,
                                                      int diagonal_q, int diagonal_p,
                                                      int theta_known, rlmpc_window *win) {
    int j;
    for (j = 0; j < s->horizon; ++j) {
        c_float a[N_STATES * N_STATES], b[N_STATES * N_INPUTS];
        window_block block;
        open_block(s, model, reference, stride, 4, j, diagonal_q, diagonal_p, win, a, b, &block);
        block4_avx(a, b, block.previous, block.input, block.weight, block.diagonal, theta_known,
                   block.phi, block.g, win->hessian, win->linear);
    }
}
#else
#define WINDOW_AVX 0
#endif

/* Phi, the first two rows of each (Gamma L)_j, H and F of the window whose sample j is at
   reference + j * stride (the last rows are the prepared constants, see the top): with
   Phi_{j-1}'s last row [0, 0, 1] and (Gamma L)_{j-1} = [g0; g1; g2],
     Phi_j[i, :]        = a_i0 Phi_{j-1}[0, :] + a_i1 Phi_{j-1}[1, :] + a_i2 [0, 0, 1],
     (Gamma L)_j[i, :]  = a_i0 g0 + a_i1 g1 + a_i2 g2 + B_j[i, :] L_j         (i = 0, 1).
   H and F are summed block by block as the blocks are formed, H's upper triangle only (it is
   symmetric by construction), from V = W_j (Gamma L)_j (W_j symmetric):
     H += (Gamma L)_j' V,  F += V' Phi_j  (Phi_j's last row adds V's last row to F[:, 2]).
   F is written to win->linear transposed (n x size, row-major). */
static void condense(const rlmpc_window_source *s, const rlmpc_error_model *model,
                     const c_float *reference, int stride, int size, rlmpc_window *win) {
    const int n = N_STATES, horizon = s->horizon;
    const int diagonal_q = is_diagonal(s->q), diagonal_p = is_diagonal(s->p);
    c_float *hessian = win->hessian, *v = win->weighted_gamma; /* V of one block */
    int i, j, c;
    const int theta_known = win->theta_hessian != NULL;
#if WINDOW_AVX
    const int avx = size == 4 && RLMPC_NAME(window_avx)();
#endif
    /* H starts at L' Rbar L (its upper triangle), plus the prepared e_theta sum; F' at zero,
       plus the prepared e_theta sum in its last row */
    for (i = 0; i < size; ++i) {
        for (c = 0; c < size; ++c) /* the entries below the diagonal are written at the end */
            hessian[i * size + c] = s->input_cost[i * size + c] +
                                    (theta_known ? win->theta_hessian[i * size + c] : 0);
    }
    for (i = 0; i < size * n; ++i) win->linear[i] = 0;
    for (c = 0; theta_known && c < size; ++c) win->linear[2 * size + c] = win->theta_linear[c];
#if WINDOW_AVX
    if (avx)
        blocks4_avx(s, model, reference, stride, diagonal_q, diagonal_p, theta_known, win);
    else
#endif
    for (j = 0; j < horizon; ++j) {
        c_float a[N_STATES * N_STATES], b[N_STATES * N_INPUTS];
        window_block block;
        open_block(s, model, reference, stride, size, j, diagonal_q, diagonal_p, win, a, b,
                   &block);
        next_response(size, a, b, block.previous, block.input, block.g);
        weigh(size, block.weight, block.diagonal, theta_known, block.g, v);
        accumulate(size, block.phi, block.g, v, !(block.diagonal && theta_known), hessian,
                   win->linear);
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
    c_float *lower, *upper, widest;
    int j, r, c;

    carve(d, storage, win);
    if (size == 4) /* the default basis: the compiler unrolls the loops of this size */
        condense(s, controller->model, reference, stride, 4, win);
    else
        condense(s, controller->model, reference, stride, size, win);
    lower = win->moving_base + size;
    upper = win->moving_base + size + rows;
    /* U(w+j) at the sample's w_ff */
    RLMPC_NAME(input_boxes)(s->inputs, controller->wheel_lower, controller->wheel_upper,
                            reference + 2, stride, horizon, lower, upper);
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
    /* no re-check map: the step checks C eta against the bounds it forms (rlmpc.c) */
    /* max(upper - lower) over the rows in their order, the fixed rows' max prepared where it
       is (a max of numbers is the same in any order: those bounds are design numbers) */
    widest = rows > 0 ? upper[0] - lower[0] : 0;
    if (win->fixed_widest != NULL) {
        widest = wider(lower, upper, 1, w.inputs, widest);
        if (*win->fixed_widest > widest) widest = *win->fixed_widest;
        widest = wider(lower, upper, w.ahead, rows, widest);
    } else {
        widest = wider(lower, upper, 1, rows, widest);
    }
    win->slack = RLMPC_SLACK_FACTOR * d->primal_tol * (1 + widest);
}

/* [f; lower; upper] of the window in storage at p = [e0; u_ref], each entry the sum of the
   dense map's (rlmpc.control.qp._layout: base + sum_i map[:, i] p_i, e0's terms first, from
   the base) with the terms whose map entry is zero left out: a zero product adds nothing to
   a sum, p being finite (the step takes finite errors and inputs only). Nonzero terms:
     f = F e0;  state rows j n + i (i = 0, 1): -Phi_j[i, :] e0, j n + 2: -e0_2;
     first rows r: -(F_r Phi_0) e0;  the first m step rows: u_ref;  input rows: none. */
void RLMPC_NAME(window_bounds)(const rlmpc_qp_data *d, c_float *storage, const c_float *e0,
                               const c_float *ref, c_float *moving) {
    const rlmpc_window_source *s = d->source;
    const int n = N_STATES, m = N_INPUTS, size = d->size, rows = d->rows;
    const window_rows w = count_rows(s);
    rlmpc_window win;
    int i, j, r, c;

    carve(d, storage, &win);
    for (c = 0; c < size; ++c) {
        c_float acc = win.moving_base[c];
        for (i = 0; i < n; ++i) acc += win.linear[i * size + c] * e0[i]; /* F[c, i] e0_i */
        moving[c] = acc;
    }
    { /* lower and upper: the same terms, each product formed once */
        const c_float *base_lower = win.moving_base + size, *base_upper = base_lower + rows;
        c_float *lower = moving + size, *upper = moving + size + rows;
        for (r = 0; r < w.inputs; ++r) {
            lower[r] = base_lower[r];
            upper[r] = base_upper[r];
        }
        for (r = w.inputs; r < w.inputs + w.states; r += n) { /* Phi_j's rows at phi + j n n */
            const c_float *phi = win.phi + (size_t)(r - w.inputs) * n;
            for (i = 0; i < 2; ++i, phi += n) {
                const c_float t0 = -phi[0] * e0[0], t1 = -phi[1] * e0[1], t2 = -phi[2] * e0[2];
                lower[r + i] = ((base_lower[r + i] + t0) + t1) + t2;
                upper[r + i] = ((base_upper[r + i] + t0) + t1) + t2;
            }
            lower[r + 2] = base_lower[r + 2] + -e0[2];
            upper[r + 2] = base_upper[r + 2] + -e0[2];
        }
        for (r = w.inputs + w.states; r < w.ahead; ++r) {
            const c_float *normal = s->first_normals + (size_t)(r - w.inputs - w.states) * n;
            c_float low = base_lower[r], high = base_upper[r];
            for (i = 0; i < n; ++i) { /* (F_r Phi_0)_i summed from 0, as it was condensed */
                c_float first = 0;
                for (j = 0; j < n; ++j) first += normal[j] * win.phi[j * n + i];
                low += -first * e0[i];
                high += -first * e0[i];
            }
            lower[r] = low;
            upper[r] = high;
        }
        for (r = w.ahead; r < rows; ++r) { /* the first m: u_0 - u_ref, u_ref's term */
            const int first = r - w.ahead < m;
            lower[r] = first ? base_lower[r] + ref[r - w.ahead] : base_lower[r];
            upper[r] = first ? base_upper[r] + ref[r - w.ahead] : base_upper[r];
        }
    }
}

void RLMPC_NAME(window_first_step)(const rlmpc_qp_data *d, c_float *storage, const c_float **a,
                                   const c_float **response) {
    rlmpc_window win;
    carve(d, storage, &win);
    *a = win.phi;          /* Phi_0 = A_0 */
    *response = win.gamma_l; /* (Gamma L)_0 = B_0 L_0 */
}
