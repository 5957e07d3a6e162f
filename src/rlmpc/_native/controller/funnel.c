/*
 * The certified funnel law (funnel.h), operation for operation the Python step of
 * rlmpc.control.funnel_law.FunnelLaw.outputs: y = e - e_bar, then
 * u_i = u_bar_i + ((K_i0 y_0 + K_i1 y_1) + K_i2 y_2), w_i = w_ff_i + u_i.
 */
#include "funnel.h"

#include <stddef.h>

/* Row k of a table of `width` numbers per sample, or NULL from the handoff on. */
static const c_float *funnel_row(const rlmpc_controller_data *d, const c_float *table, int k,
                                 int width) {
    if (k < 0 || k >= d->funnel_handoff || table == NULL) return NULL;
    return table + (size_t)k * (size_t)width;
}

void RLMPC_NAME(funnel_nominal)(const rlmpc_controller_data *d, int k,
                                c_float e_bar[RLMPC_STATES]) {
    const c_float *row = funnel_row(d, d->funnel_nominal, k, RLMPC_STATES);
    int i;
    for (i = 0; i < RLMPC_STATES; ++i) e_bar[i] = row == NULL ? 0 : row[i];
}

void RLMPC_NAME(funnel_outputs)(const rlmpc_controller_data *d, int k,
                                const c_float e[RLMPC_STATES],
                                const c_float feedforward[RLMPC_INPUTS], c_float *outputs) {
    const c_float *u_bar = funnel_row(d, d->funnel_inputs, k, RLMPC_INPUTS);
    const c_float *gain = d->funnel_gain; /* K_f, inputs x states, row-major */
    c_float e_bar[RLMPC_STATES], y[RLMPC_STATES];
    int i;
    RLMPC_NAME(funnel_nominal)(d, k, e_bar);
    for (i = 0; i < RLMPC_STATES; ++i) y[i] = e[i] - e_bar[i];
    for (i = 0; i < RLMPC_INPUTS; ++i) {
        const c_float *row = gain + i * RLMPC_STATES;
        const c_float nominal = u_bar == NULL ? 0 : u_bar[i];
        const c_float u = nominal + ((row[0] * y[0] + row[1] * y[1]) + row[2] * y[2]);
        outputs[i] = feedforward[i] + u;                 /* w */
        outputs[RLMPC_INPUTS + i] = u;                   /* u */
        outputs[2 * RLMPC_INPUTS + i] = nominal;         /* u_bar */
    }
    /* e_bar(k + 1): the next row, 0 from the handoff on (k + 1 < k* <= INT_MAX) */
    RLMPC_NAME(funnel_nominal)(d, k < d->funnel_handoff ? k + 1 : k, outputs + 3 * RLMPC_INPUTS);
}
