/*
 * DAQP's least-distance form of a window condensed at the step.
 *
 * DAQP solves min 1/2 eta' H eta + f' eta, lower <= C eta <= upper as the least-distance
 * problem min ||u||^2, d_lower <= M u <= d_upper, with H = R' R, M = diag(s) C R^-1,
 * s_r = 1 / ||(C R^-1)_r|| and u = R eta + R^-T f (DAQP's daqp_update_M and
 * daqp_normalize_M). A window switch changes H and C: R^-1 is formed by DAQP's own
 * daqp_update_Rinv (its regularisation and conditioning rules kept), and M and s here, with
 * the loops of one row of M unrolled by the compiler for the default basis' four variables;
 * daqp_update_ldp then forms v and d from the new f and bounds and the working set again.
 * Rows, zero rows and the constraint states are kept as daqp_normalize_M keeps them: a row
 * with ||(C R^-1)_r||^2 < zero_tol keeps s_r = 1 and is marked DAQP_ZERO_ROW (DAQP then
 * checks its bounds and leaves it out), every other row has its zero-row mark cleared.
 * The LDP is DAQP's up to the order of the sums in M's rows.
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

/* M = diag(s) C R^-1 and s: the rows first (the default basis' four variables in a row the
   compiler unrolls), then their scaling, so that no row is read back while its stores are
   still in flight. */
static void ldp_rows(DAQPWorkspace *w, const c_float *constraints) {
    const int n = w->n, m = w->m;
    const c_float zero_tol = w->settings->zero_tol;
    int r;
    for (r = 0; r < m; ++r) { /* s_r holds ||(C R^-1)_r||^2 until the second pass */
        const c_float *c = constraints + (size_t)r * n;
        c_float *row = w->M + (size_t)r * n;
        w->scaling[r] = n == 4 ? ldp_row(4, w->Rinv, c, row) : ldp_row(n, w->Rinv, c, row);
    }
    for (r = 0; r < m; ++r) {
        const c_float norm = w->scaling[r];
        c_float *row = w->M + (size_t)r * n;
        int sense = DAQP_ZERO_ROW_SENSE(w->sense[r]);
        if (norm < zero_tol) { /* left out of the LDP, as daqp_normalize_M leaves it */
            w->scaling[r] = 1;
            if (sense & DAQP_AUTO_EQUALITY) sense &= ~(DAQP_ACTIVE | DAQP_IMMUTABLE);
            sense = DAQP_ZERO_ROW_MARK(sense);
        } else {
            const c_float scaling = 1 / sqrt(norm);
            w->scaling[r] = scaling;
            if (n == 4)
                scale_row(4, scaling, row);
            else
                scale_row(n, scaling, row);
        }
        w->sense[r] = sense;
    }
}

int RLMPC_NAME(window_ldp)(DAQPWorkspace *w, c_float *hessian, const c_float *constraints) {
    const int daqp_own = DAQP_UPDATE_Rinv | DAQP_UPDATE_M | DAQP_UPDATE_sense;
    if (w->ms != 0 || w->avi != NULL || w->bnb != NULL || w->eq != NULL ||
        (w->state & DAQP_STATE_PENDING) != 0)
        return daqp_own; /* not the plain QP the step sets up, or an update left undone */
    if (daqp_update_Rinv(w, hessian, 0) < 0 || w->Rinv == NULL)
        return daqp_own; /* DAQP forms R^-1 again, and M from it */
    ldp_rows(w, constraints);
    reset_daqp_workspace(w); /* the working set is factored again from the new M */
    return DAQP_UPDATE_sense;
}
