/*
 * The certified funnel law (rlmpc.control.funnel_law), the step's branch for a design with
 * funnel = 1 (funnel.c): no QP, the law the slip certificate proves things about,
 *
 *   u(k) = u_bar(k) + K_f (e(k) - e_bar(k)),   w(k) = w_ff(k) + u(k),
 *
 * with e_bar(k), u_bar(k) the rows of funnel_nominal, funnel_inputs for k < k* (the handoff,
 * funnel_handoff) and e_bar = u_bar = 0 from k* on (u = K_f e).
 */
#ifndef RLMPC_FUNNEL_H
#define RLMPC_FUNNEL_H

#include "rlmpc.h"

#ifdef __cplusplus
extern "C" {
#endif

/* e_bar(k) of the funnel law of d (0 from the handoff on). */
void RLMPC_NAME(funnel_nominal)(const rlmpc_controller_data *d, int k,
                                c_float e_bar[RLMPC_STATES]);

/* The outputs [w; u; u_bar; e_bar(k+1)] of the law at sample k from e, with the sample's
   feedforward w_ff(k); before the command guard. */
void RLMPC_NAME(funnel_outputs)(const rlmpc_controller_data *d, int k,
                                const c_float e[RLMPC_STATES],
                                const c_float feedforward[RLMPC_INPUTS], c_float *outputs);

#ifdef __cplusplus
}
#endif

#endif /* RLMPC_FUNNEL_H */
