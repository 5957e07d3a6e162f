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

/* M = C R^-1 by rows, each normalised, R^-1 packed upper triangular by rows (row k holds
   (R^-1)_kk .. (R^-1)_k,n-1): (C R^-1)_r = sum_k c_rk (R^-1)_k, row k of R^-1. */
static void ldp_rows(int n, int m, DAQPWorkspace *w, const c_float *constraints) {
    const c_float zero_tol = w->settings->zero_tol;
    int r, j, k;
    for (r = 0; r < m; ++r) {
        const c_float *c = constraints + (size_t)r * n, *rinv = w->Rinv;
        c_float *row = w->M + (size_t)r * n, norm = 0;
        int sense = DAQP_ZERO_ROW_SENSE(w->sense[r]);
        for (j = 0; j < n; ++j) row[j] = 0;
        for (k = 0; k < n; ++k) {
            const c_float ck = c[k];
            for (j = k; j < n; ++j) row[j] += ck * *rinv++;
        }
        for (j = 0; j < n; ++j) norm += row[j] * row[j];
        if (norm < zero_tol) { /* left out of the LDP, as daqp_normalize_M leaves it */
            w->scaling[r] = 1;
            if (sense & DAQP_AUTO_EQUALITY) sense &= ~(DAQP_ACTIVE | DAQP_IMMUTABLE);
            w->sense[r] = DAQP_ZERO_ROW_MARK(sense);
        } else {
            const c_float scaling = 1 / sqrt(norm);
            w->scaling[r] = scaling;
            for (j = 0; j < n; ++j) row[j] *= scaling;
            w->sense[r] = sense;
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
    if (w->n == 4) /* the default basis */
        ldp_rows(4, w->m, w, constraints);
    else
        ldp_rows(w->n, w->m, w, constraints);
    reset_daqp_workspace(w); /* the working set is factored again from the new M */
    return DAQP_UPDATE_sense;
}
