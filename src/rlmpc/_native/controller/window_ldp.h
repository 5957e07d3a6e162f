/*
 * DAQP's least-distance form of a window condensed at the step (window_ldp.c).
 */
#ifndef RLMPC_WINDOW_LDP_H
#define RLMPC_WINDOW_LDP_H

#include "rlmpc.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Form in DAQP's workspace w (bound to a QP of w->n variables, w->m general rows and no simple
   bounds) the parts of the least-distance problem that a new H and C change: R^-1 (DAQP's own
   daqp_update_Rinv) and M = C R^-1 with its rows normalised (window_ldp.c), with the working
   set emptied, to be formed again by the next daqp_update_ldp from the constraint states in
   w->sense (the caller installs them there first). Returns the DAQP_UPDATE_* mask that
   daqp_update_ldp must still be given with the new bounds: 0, or, where DAQP's own update is
   the one to use (an H that DAQP keeps as a diagonal or could not factor), DAQP_UPDATE_Rinv |
   DAQP_UPDATE_M | DAQP_UPDATE_sense. */
int RLMPC_NAME(window_ldp)(DAQPWorkspace *w, c_float *hessian, const c_float *constraints);

#if defined(RLMPC_DISPATCH_AVX)
/* Whether rlmpc_window_ldp forms M's four-variable rows with AVX: where `wanted` and the
   processor and system run it (returned). Called once, before any step, by the native
   module's import (single-threaded); until then the SSE2 pairs. Only in a build that
   defines RLMPC_DISPATCH_AVX (the native step's, not the export's). */
int RLMPC_NAME(window_ldp_use_avx)(int wanted);

/* What rlmpc_window_ldp_use_avx chose last (0 before it is called): the window's
   condensation (window.c) takes its AVX blocks where this is 1. */
int RLMPC_NAME(window_avx)(void);
#endif

#ifdef __cplusplus
}
#endif

#endif /* RLMPC_WINDOW_LDP_H */
