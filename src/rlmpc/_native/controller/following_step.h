/*
 * One sample of a followed path on the device: the mode machine (following.h) and, in the
 * tube mode, the streaming controller's step (rlmpc_step_preview) on the machine's re-timed
 * preview, in one call.
 */
#ifndef RLMPC_FOLLOWING_STEP_H
#define RLMPC_FOLLOWING_STEP_H

#include "following.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The controller's step failed (its code in *controller_code): no command was produced this
   sample. The machine holds no pending plan afterwards; step again with RLMPC_REQUEST_STOP
   to bring the robot to rest through the stop ramp. */
#define RLMPC_FOLLOWING_ERROR_CONTROLLER (-4)

/* The step for odometry pose under request: rlmpc_following_prepare; in the tube mode
   rlmpc_reset (where the plan asks) and rlmpc_step_preview of ws (a streaming controller,
   count >= its RLMPC_PREVIEW) on the plan's error and the preview buffer (count rows), then
   rlmpc_following_finish with its command and flags. result is the sample's command and
   mode; step (may be NULL) the controller's outcome in the tube mode (zero-filled otherwise).
   Returns the machine's code, or RLMPC_FOLLOWING_ERROR_CONTROLLER. */
int RLMPC_NAME(following_step)(rlmpc_following_state *st, const rlmpc_following_data *d,
                               rlmpc_workspace *ws, const c_float pose[RLMPC_STATES],
                               int request, const rlmpc_path_table *table, c_float *preview,
                               int count, rlmpc_following_result *result,
                               rlmpc_step_result *step, int *controller_code);

#ifdef __cplusplus
}
#endif

#endif /* RLMPC_FOLLOWING_STEP_H */
