/*
 * One sample of a followed path on the device (following_step.h).
 *
 * Invariant: the command sent is the machine's (through its guard), whatever the mode; in
 * the tube mode the controller's own guard acts first, on the drive's frame.
 */
#include "following_step.h"

#include <string.h>

int RLMPC_NAME(following_step)(rlmpc_following_state *st, const rlmpc_following_data *d,
                               rlmpc_workspace *ws, const c_float pose[RLMPC_STATES],
                               int request, const rlmpc_path_table *table, c_float *preview,
                               int count, rlmpc_following_result *result,
                               rlmpc_step_result *step, int *controller_code) {
    rlmpc_following_plan plan;
    rlmpc_step_result own;
    rlmpc_step_result *out = step != NULL ? step : &own;
    int code, outcome;
    if (ws == NULL || controller_code == NULL) return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    *controller_code = RLMPC_OK;
    memset(out, 0, sizeof(*out));
    code = RLMPC_NAME(following_prepare)(st, d, pose, request, table, preview, count, &plan,
                                         result);
    if (code != RLMPC_FOLLOWING_OK || !plan.needs_controller) return code;
    outcome = plan.reset ? RLMPC_NAME(reset)(ws, plan.error, plan.previous, 0) : RLMPC_OK;
    if (outcome == RLMPC_OK) outcome = RLMPC_NAME(step_preview)(ws, plan.error, preview, count, out);
    if (outcome != RLMPC_OK) {
        *controller_code = outcome;
        st->pending = 0;
        st->reset = 1; /* the controller starts again from the measured error */
        return RLMPC_FOLLOWING_ERROR_CONTROLLER;
    }
    return RLMPC_NAME(following_finish)(st, d, out->outputs, out->recovered, out->saturated,
                                        result);
}
