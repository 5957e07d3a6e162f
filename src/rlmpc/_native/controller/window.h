/*
 * One window of a time-varying condensed QP, built at the step (window.c).
 */
#ifndef RLMPC_WINDOW_H
#define RLMPC_WINDOW_H

#include "rlmpc.h"

#ifdef __cplusplus
extern "C" {
#endif

/* A window's arrays, laid out as one window of rlmpc_qp_data, and its condensation. */
typedef struct {
    c_float *hessian, *constraints;
    c_float *moving_base; /* [0; lower; upper]: [f; lower; upper] at p = 0 */
    c_float slack;
    c_float *phi, *gamma_l, *weighted_gamma, *linear; /* Phi, Gamma L, a block's W Gamma L, F' */
    /* sum_j W_j[2, 2] t_j' t_j (size x size) and sum_j W_j[2, 2] t_j (size), t_j the e_theta
       row of (Gamma L)_j: the parts of H and F' no sample changes, prepared once; NULL where
       the storage has no room for them (no state rows: Gamma L fills its own region) */
    c_float *theta_hessian, *theta_linear;
    /* max(upper - lower) of the state and first rows (their bounds are fixed), prepared with
       the e_theta sums (NULL with them) */
    c_float *fixed_widest;
} rlmpc_window;

/* Write the parts of a window that no sample changes (window.c) into storage (RLMPC_WINDOW_REALS
   entries), once, before the storage's first rlmpc_condense_window: the storage keeps them. */
void RLMPC_NAME(prepare_window)(const rlmpc_qp_data *d, const rlmpc_controller_data *c,
                                c_float *storage);

/* Condense the window of d (d->source != NULL) whose reference sample j (j = 0..Np-1, each
   RLMPC_REFERENCE_WIDTH numbers) is at reference + j * stride (stride RLMPC_REFERENCE_WIDTH:
   consecutive rows; 0: one row for the whole horizon), with the error model and wheel box of
   c, into storage prepared by rlmpc_prepare_window. */
void RLMPC_NAME(condense_window)(const rlmpc_qp_data *d, const rlmpc_controller_data *c,
                                 const c_float *reference, int stride, c_float *storage,
                                 rlmpc_window *win);

/* [f; lower; upper] (size + 2 rows) of the window last condensed into storage at
   p = [e0; u_ref] (u_ref read only with input-step rows), into moving: the values of the
   QP's affine map at p (window.c). */
void RLMPC_NAME(window_bounds)(const rlmpc_qp_data *d, c_float *storage, const c_float *e0,
                               const c_float *ref, c_float *moving);

/* A_0 (n x n) and B_0 L_0 (n x size), row-major, of the window last condensed into storage
   (the models of its first sample, what the step's tube maps need). */
void RLMPC_NAME(window_first_step)(const rlmpc_qp_data *d, c_float *storage, const c_float **a,
                                   const c_float **response);

#ifdef __cplusplus
}
#endif

#endif /* RLMPC_WINDOW_H */
