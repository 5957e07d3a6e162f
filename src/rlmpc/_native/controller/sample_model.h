/*
 * What a sample of the reference gives the step (rlmpc.control.sample_model): its error
 * model A(k), B(k) and its input box, from [v_r, omega_r, w_ff_l, w_ff_r] and the design's
 * constants.
 */
#ifndef RLMPC_SAMPLE_MODEL_H
#define RLMPC_SAMPLE_MODEL_H

#include "rlmpc.h"

#ifdef __cplusplus
extern "C" {
#endif

/* A (n x n) and B (n x m), row-major, of the error model at (v_r, omega_r) = (speed,
   turn_rate): Euler or the exact ZOH (sample_model.c). */
void RLMPC_NAME(sample_model)(const rlmpc_error_model *model, c_float speed, c_float turn_rate,
                              c_float a[RLMPC_STATES * RLMPC_STATES],
                              c_float b[RLMPC_STATES * RLMPC_INPUTS]);

/* The feedback's box at a sample whose feedforward is `feedforward` (m entries). */
void RLMPC_NAME(input_box)(const rlmpc_input_rule *box, c_float wheel_lower, c_float wheel_upper,
                           const c_float *feedforward, c_float *lower, c_float *upper);

/* The boxes of `count` samples at once: sample j's feedforward at feedforward + j stride,
   its box at lower + j m and upper + j m (each rlmpc_input_box's). */
void RLMPC_NAME(input_boxes)(const rlmpc_input_rule *box, c_float wheel_lower,
                             c_float wheel_upper, const c_float *feedforward, int stride,
                             int count, c_float *lower, c_float *upper);

/* The robust output maps of a sample (Eqs. 14-15 with A(k), B(k)), stored by column, to the
   rows [w - w_ff; u; u_bar; e_bar+] = [[I, K, -K]; [I, K, -K]; [I, 0, 0]; [B, 0, A]]: the plan
   map of [eta; e; e_bar] (u_bar = L_0 eta) from a = A(k) and response = B(k) L_0 (or, NULL,
   from b = B(k)), and, where input_map_t is not NULL, the input map of [u_bar; e; e_bar]
   (needs b). K, L_0 and the plan's size are the planner's. */
void RLMPC_NAME(sample_output_maps)(const rlmpc_follower_data *planner, const c_float *a,
                                    const c_float *b, const c_float *response,
                                    c_float *plan_map_t, c_float *input_map_t);

#ifdef __cplusplus
}
#endif

#endif /* RLMPC_SAMPLE_MODEL_H */
