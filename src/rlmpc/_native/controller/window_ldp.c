/*
 * DAQP's least-distance form of a window condensed at the step.
 *
 * DAQP solves min 1/2 eta' H eta + f' eta, lower <= C eta <= upper as the least-distance
 * problem min ||u||^2, d_lower <= M u <= d_upper, with H = R' R, M = diag(s) C R^-1,
 * s_r = 1 / ||(C R^-1)_r|| and u = R eta + R^-T f (DAQP's daqp_update_M and
 * daqp_normalize_M). A window switch changes H and C: R^-1 is formed by DAQP's own
 * daqp_update_Rinv (its regularisation and conditioning rules kept), and M and s here (the
 * default basis' four variables in one pass, R^-1 in registers);
 * daqp_update_ldp then forms v and d from the new f and bounds and the working set again.
 * Rows, zero rows and the constraint states are kept as daqp_normalize_M keeps them: a row
 * with ||(C R^-1)_r||^2 < zero_tol keeps s_r = 1 and is marked DAQP_ZERO_ROW (DAQP then
 * checks its bounds and leaves it out), every other row has its zero-row mark cleared.
 * The LDP is DAQP's up to the order of the sums in M's rows.
 *
 * Where the native build asks for it (RLMPC_DISPATCH_AVX, setup.py: gcc or clang on x86-64)
 * and the processor and system run AVX, the four-variable rows are formed four at a time in
 * 256-bit registers (ldp_rows4_avx): the same products summed in the same order as the SSE2
 * pairs, so M and s are the same numbers bit for bit (a zero's sign aside) where the compiler
 * keeps that order (not under DAQP's -fassociative-math, which the shipped native build
 * uses: there the two agree to rounding); the export never asks for it (plain C99, SSE2). RLMPC_NATIVE_NO_AVX in the environment when the native
 * step is imported keeps the SSE2 pairs (rlmpc_window_ldp_use_avx), to compare the two.
 */
#include "window_ldp.h"

#include <math.h>

#include "constants.h" /* DAQP_UPDATE_*, DAQP_R_OFFSET, the zero-row marks */
#include "daqp.h"      /* reset_daqp_workspace */
#include "utils.h"     /* daqp_update_Rinv */

/* Row c R^-1 (n entries) of M before its scaling, R^-1 packed upper triangular by rows
   ((R^-1)_kj at DAQP_R_OFFSET(k, n) + j, k <= j): (c R^-1)_j = sum_{k <= j} c_k (R^-1)_kj,
   each sum in a register and stored once; returns ||c R^-1||^2. */
static c_float ldp_row(int n, const c_float *restrict rinv, const c_float *restrict c,
                       c_float *restrict row) {
    c_float norm = 0;
    int j, k;
    for (j = 0; j < n; ++j) {
        const c_float *entry = rinv + j; /* (R^-1)_0j */
        c_float sum = 0;
        for (k = 0; k <= j; entry += n - k - 1, ++k) sum += c[k] * *entry;
        row[j] = sum;
        norm += sum * sum;
    }
    return norm;
}

static void scale_row(int n, c_float scaling, c_float *restrict row) {
    int j;
    for (j = 0; j < n; ++j) row[j] *= scaling;
}

/* The row's constraint state with its zero-row mark after its squared norm (daqp_normalize_M's
   rule): below zero_tol the row is left out (s_r = 1); returns whether the row is kept. */
static int mark_row(int *restrict sense_r, c_float norm, c_float zero_tol) {
    int sense = DAQP_ZERO_ROW_SENSE(*sense_r);
    const int kept = !(norm < zero_tol);
    if (!kept) {
        if (sense & DAQP_AUTO_EQUALITY) sense &= ~(DAQP_ACTIVE | DAQP_IMMUTABLE);
        sense = DAQP_ZERO_ROW_MARK(sense);
    }
    *sense_r = sense;
    return kept;
}

#if (defined(__SSE2__) || defined(_M_X64)) && !defined(DAQP_SINGLE_PRECISION)
#include <emmintrin.h> /* SSE2, part of every x86-64 */
#define RLMPC_LDP_PAIRS 1
#else
#define RLMPC_LDP_PAIRS 0
#endif

#if RLMPC_LDP_PAIRS
/* R^-1 (four variables) as pairs: row k's entries (k..3) zero-padded on the left, split
   into columns [0 1] and [2 3] (rows 2 and 3 have nothing in [0 1]). */
typedef struct {
    __m128d r0_lo, r0_hi, r1_lo, r1_hi, r2_hi, r3_hi;
} rinv_pairs;

/* Row c R^-1 as [m0 m1], [m2 m3]: sum_k c_k (R^-1)_k, each entry the sum of ldp_row in its
   order (a zero product adds nothing). */
static void pair_row(const rinv_pairs *p, const c_float *c, __m128d *lo, __m128d *hi) {
    const __m128d c01 = _mm_loadu_pd(c), c23 = _mm_loadu_pd(c + 2);
    const __m128d c0 = _mm_unpacklo_pd(c01, c01), c1 = _mm_unpackhi_pd(c01, c01);
    const __m128d c2 = _mm_unpacklo_pd(c23, c23), c3 = _mm_unpackhi_pd(c23, c23);
    __m128d h = _mm_add_pd(_mm_mul_pd(c0, p->r0_hi), _mm_mul_pd(c1, p->r1_hi));
    *lo = _mm_add_pd(_mm_mul_pd(c0, p->r0_lo), _mm_mul_pd(c1, p->r1_lo));
    *hi = _mm_add_pd(_mm_add_pd(h, _mm_mul_pd(c2, p->r2_hi)), _mm_mul_pd(c3, p->r3_hi));
}

/* M's row scaled by s_r, stored once, and s_r. */
static void store_row(c_float *restrict row, c_float *restrict scaling_r, __m128d lo,
                      __m128d hi, c_float scaling) {
    const __m128d pair = _mm_set1_pd(scaling);
    *scaling_r = scaling;
    _mm_storeu_pd(row, _mm_mul_pd(lo, pair));
    _mm_storeu_pd(row + 2, _mm_mul_pd(hi, pair));
}
#endif

/* M = diag(s) C R^-1 and s for the default basis' four variables in one pass: R^-1's ten
   entries stay in registers, each row is summed (the sums of ldp_row, in its order), its
   norm taken and the row scaled in registers, and stored once (nothing is read back).
   With SSE2 a row is two pairs (pair_row), only ||row||^2 summed as (m0^2 + m2^2) +
   (m1^2 + m3^2), and two rows at a time share one square root and one division. */
static void ldp_rows4(DAQPWorkspace *w, const c_float *restrict constraints) {
    const c_float *rinv = w->Rinv; /* packed by rows: 00 01 02 03 11 12 13 22 23 33 */
    c_float *restrict out = w->M, *restrict scalings = w->scaling;
    int *restrict senses = w->sense;
    const c_float zero_tol = w->settings->zero_tol;
    const int m = w->m;
    int r;
#if RLMPC_LDP_PAIRS
    const rinv_pairs p = {_mm_loadu_pd(rinv), _mm_loadu_pd(rinv + 2), _mm_set_pd(rinv[4], 0),
                          _mm_loadu_pd(rinv + 5), _mm_loadu_pd(rinv + 7),
                          _mm_set_pd(rinv[9], 0)};
    const __m128d one = _mm_set1_pd(1);
    for (r = 0; r < m; r += 2) { /* rows r and r + 1 (r again for an odd last row) */
        const int next = r + 1 < m ? r + 1 : r;
        __m128d lo_a, hi_a, lo_b, hi_b, squares_a, squares_b, norms, inverse;
        c_float scaling_a = 1, scaling_b = 1;
        pair_row(&p, constraints + (size_t)r * 4, &lo_a, &hi_a);
        pair_row(&p, constraints + (size_t)next * 4, &lo_b, &hi_b);
        squares_a = _mm_add_pd(_mm_mul_pd(lo_a, lo_a), _mm_mul_pd(hi_a, hi_a));
        squares_b = _mm_add_pd(_mm_mul_pd(lo_b, lo_b), _mm_mul_pd(hi_b, hi_b));
        /* [||row r||^2, ||row r + 1||^2], then both 1 / sqrt at once (a norm is >= 0 or
           NaN: no check; a row left out keeps s_r = 1 whatever its quotient) */
        norms = _mm_add_pd(_mm_unpacklo_pd(squares_a, squares_b),
                           _mm_unpackhi_pd(squares_a, squares_b));
        inverse = _mm_div_pd(one, _mm_sqrt_pd(norms));
        if (mark_row(senses + r, _mm_cvtsd_f64(norms), zero_tol))
            scaling_a = _mm_cvtsd_f64(inverse);
        store_row(out + (size_t)r * 4, scalings + r, lo_a, hi_a, scaling_a);
        if (next == r) break;
        if (mark_row(senses + next, _mm_cvtsd_f64(_mm_unpackhi_pd(norms, norms)), zero_tol))
            scaling_b = _mm_cvtsd_f64(_mm_unpackhi_pd(inverse, inverse));
        store_row(out + (size_t)next * 4, scalings + next, lo_b, hi_b, scaling_b);
    }
#else
    const c_float r00 = rinv[0], r01 = rinv[1], r02 = rinv[2], r03 = rinv[3];
    const c_float r11 = rinv[4], r12 = rinv[5], r13 = rinv[6];
    const c_float r22 = rinv[7], r23 = rinv[8], r33 = rinv[9];
    for (r = 0; r < m; ++r, constraints += 4, out += 4) {
        const c_float c0 = constraints[0], c1 = constraints[1];
        const c_float c2 = constraints[2], c3 = constraints[3];
        c_float m0 = c0 * r00;
        c_float m1 = c0 * r01 + c1 * r11;
        c_float m2 = c0 * r02 + c1 * r12 + c2 * r22;
        c_float m3 = c0 * r03 + c1 * r13 + c2 * r23 + c3 * r33;
        const c_float norm = m0 * m0 + m1 * m1 + m2 * m2 + m3 * m3;
        c_float scaling = 1;
        if (mark_row(senses + r, norm, zero_tol)) {
            scaling = 1 / sqrt(norm);
            m0 *= scaling;
            m1 *= scaling;
            m2 *= scaling;
            m3 *= scaling;
        }
        scalings[r] = scaling;
        out[0] = m0;
        out[1] = m1;
        out[2] = m2;
        out[3] = m3;
    }
#endif
}

#if RLMPC_LDP_PAIRS && defined(RLMPC_DISPATCH_AVX) && defined(__x86_64__) && \
    (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define RLMPC_LDP_AVX 1

static int use_avx = 0; /* set once, before any step (rlmpc_window_ldp_use_avx) */

/* Row c R^-1 of four variables in one register: ((c0 R_0 + c1 R_1) + c2 R_2) + c3 R_3, R_k
   row k of R^-1 zero-padded on the left, each entry the pairs' sum (pair_row) with zero
   products added (they add nothing); its squares as (m0^2 + m2^2, m1^2 + m3^2). */
__attribute__((target("avx"))) static __m256d avx_row(const __m256d *rows,
                                                      const c_float *c, __m128d *squares) {
    __m256d sum = _mm256_add_pd(_mm256_mul_pd(_mm256_broadcast_sd(c), rows[0]),
                                _mm256_mul_pd(_mm256_broadcast_sd(c + 1), rows[1]));
    __m256d square;
    sum = _mm256_add_pd(sum, _mm256_mul_pd(_mm256_broadcast_sd(c + 2), rows[2]));
    sum = _mm256_add_pd(sum, _mm256_mul_pd(_mm256_broadcast_sd(c + 3), rows[3]));
    square = _mm256_mul_pd(sum, sum);
    *squares = _mm_add_pd(_mm256_castpd256_pd128(square), _mm256_extractf128_pd(square, 1));
    return sum;
}

/* ldp_rows4 four rows at a time: their norms (m0^2 + m2^2) + (m1^2 + m3^2) in one register,
   their four 1 / sqrt at once, each row marked, scaled and stored once. */
__attribute__((target("avx"))) static void ldp_rows4_avx(DAQPWorkspace *w,
                                                        const c_float *restrict constraints) {
    const c_float *rinv = w->Rinv; /* packed by rows: 00 01 02 03 11 12 13 22 23 33 */
    c_float *restrict out = w->M, *restrict scalings = w->scaling;
    int *restrict senses = w->sense;
    const c_float zero_tol = w->settings->zero_tol;
    const int m = w->m;
    const __m256d rows[4] = {_mm256_loadu_pd(rinv),
                             _mm256_set_pd(rinv[6], rinv[5], rinv[4], 0),
                             _mm256_set_pd(rinv[8], rinv[7], 0, 0),
                             _mm256_set_pd(rinv[9], 0, 0, 0)};
    int r, k;
    for (r = 0; r + 4 <= m; r += 4) {
        __m256d row[4];
        __m128d squares[4];
        c_float norms[4], inverses[4];
        __m256d norm4;
        for (k = 0; k < 4; ++k) row[k] = avx_row(rows, constraints + (size_t)(r + k) * 4,
                                                 squares + k);
        norm4 = _mm256_insertf128_pd(
            _mm256_castpd128_pd256(_mm_add_pd(_mm_unpacklo_pd(squares[0], squares[1]),
                                              _mm_unpackhi_pd(squares[0], squares[1]))),
            _mm_add_pd(_mm_unpacklo_pd(squares[2], squares[3]),
                       _mm_unpackhi_pd(squares[2], squares[3])), 1);
        _mm256_storeu_pd(norms, norm4);
        _mm256_storeu_pd(inverses, _mm256_div_pd(_mm256_set1_pd(1), _mm256_sqrt_pd(norm4)));
        if (_mm256_movemask_pd(_mm256_cmp_pd(norm4, _mm256_set1_pd(zero_tol), _CMP_LT_OQ)) == 0 &&
            ((senses[r] | senses[r + 1] | senses[r + 2] | senses[r + 3]) & DAQP_ZERO_ROW) == 0) {
            /* every row kept and none marked: mark_row would leave each state as it is */
            for (k = 0; k < 4; ++k) {
                scalings[r + k] = inverses[k];
                _mm256_storeu_pd(out + (size_t)(r + k) * 4,
                                 _mm256_mul_pd(row[k], _mm256_set1_pd(inverses[k])));
            }
            continue;
        }
        for (k = 0; k < 4; ++k) { /* a row left out keeps s_r = 1 whatever its quotient */
            const c_float scaling = mark_row(senses + r + k, norms[k], zero_tol) ? inverses[k] : 1;
            scalings[r + k] = scaling;
            _mm256_storeu_pd(out + (size_t)(r + k) * 4,
                             _mm256_mul_pd(row[k], _mm256_set1_pd(scaling)));
        }
    }
    for (; r < m; ++r) { /* the last rows, one at a time */
        __m128d squares;
        const __m256d row = avx_row(rows, constraints + (size_t)r * 4, &squares);
        const c_float norm = _mm_cvtsd_f64(_mm_add_sd(squares, _mm_unpackhi_pd(squares, squares)));
        const c_float scaling = mark_row(senses + r, norm, zero_tol) ? 1 / sqrt(norm) : 1;
        scalings[r] = scaling;
        _mm256_storeu_pd(out + (size_t)r * 4, _mm256_mul_pd(row, _mm256_set1_pd(scaling)));
    }
}
#else
#define RLMPC_LDP_AVX 0
#endif

#if defined(RLMPC_DISPATCH_AVX)
int RLMPC_NAME(window_avx)(void) {
#if RLMPC_LDP_AVX
    return use_avx;
#else
    return 0;
#endif
}

int RLMPC_NAME(window_ldp_use_avx)(int wanted) {
#if RLMPC_LDP_AVX
    use_avx = wanted && __builtin_cpu_supports("avx");
    return use_avx;
#else
    (void)wanted;
    return 0; /* not x86-64, or no compiler that builds AVX beside plain code */
#endif
}
#endif

/* M = diag(s) C R^-1 and s for any number of variables: the rows first, then their scaling,
   so that no row is read back while its stores are still in flight. */
static void ldp_rows(DAQPWorkspace *w, const c_float *constraints) {
    const int n = w->n, m = w->m;
    int r;
    for (r = 0; r < m; ++r) /* s_r holds ||(C R^-1)_r||^2 until the second pass */
        w->scaling[r] = ldp_row(n, w->Rinv, constraints + (size_t)r * n, w->M + (size_t)r * n);
    for (r = 0; r < m; ++r) {
        const c_float norm = w->scaling[r];
        w->scaling[r] = 1; /* a row left out of the LDP keeps s_r = 1 */
        if (mark_row(w->sense + r, norm, w->settings->zero_tol)) {
            w->scaling[r] = 1 / sqrt(norm);
            scale_row(n, w->scaling[r], w->M + (size_t)r * n);
        }
    }
}

int RLMPC_NAME(window_ldp)(DAQPWorkspace *w, c_float *hessian, const c_float *constraints) {
    const int daqp_own = DAQP_UPDATE_Rinv | DAQP_UPDATE_M | DAQP_UPDATE_sense;
    if (w->ms != 0 || w->avi != NULL || w->bnb != NULL || w->eq != NULL ||
        (w->state & DAQP_STATE_PENDING) != 0)
        return daqp_own; /* not the plain QP the step sets up, or an update left undone */
    if (daqp_update_Rinv(w, hessian, 0) < 0 || w->Rinv == NULL)
        return daqp_own; /* DAQP forms R^-1 again, and M from it */
#if RLMPC_LDP_AVX
    if (w->n == 4 && use_avx)
        ldp_rows4_avx(w, constraints);
    else
#endif
    if (w->n == 4)
        ldp_rows4(w, constraints);
    else
        ldp_rows(w, constraints);
    /* the working set is factored again from the new M: daqp_update_ldp reactivates an empty
       working set from the constraint states in place (DAQP 0.11.0's update: "an empty
       working set can be one that a reset left out"), so the states need no copy onto
       themselves (what DAQP_UPDATE_sense would do: the caller installed them in w->sense) */
    reset_daqp_workspace(w);
    return 0;
}
