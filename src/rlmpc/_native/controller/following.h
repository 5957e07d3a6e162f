/*
 * The per-step mode machine of a followed path (rlmpc.control.following_step, operation for
 * operation): ramp, tube, turn, stop, emergency, low speed (below the envelope at the speed
 * scale's floor: the point-ahead law to the drive's end); reverse as the flipped robot; the speed
 * scale sigma lowered on the tube step's own flags (re-anchored, saturated, the lag, the
 * delivered slip) and raised after calm samples; the re-timing of the controller's preview
 * from the sample's progress and speed at sigma (cap max(sigma v_hat, v_min), braking within
 * the path acceleration).
 *
 * What stays on the host: parsing the path, splitting it into drives and turns, and each
 * drive's path table (rows [x, y, theta, kappa, v_nominal] on its arc-length grid, the
 * nominal profile from rest to rest). What runs here every sample: everything else.
 *
 * A step is rlmpc_following_prepare, then, when the plan asks for the controller (the tube
 * mode), the controller's step on plan.error with the preview the prepare wrote (after
 * rlmpc_reset from plan.error and plan.previous where plan.reset), then
 * rlmpc_following_finish with its command and flags (following_step.h does the three).
 *
 * Memory: the caller owns every array; nothing is allocated. A call that fails returns a
 * code and leaves the state as it was (the preview buffer may have been written).
 */
#ifndef RLMPC_FOLLOWING_H
#define RLMPC_FOLLOWING_H

#include "rlmpc.h"

#ifdef __cplusplus
extern "C" {
#endif

#define RLMPC_TABLE_WIDTH 5 /* a path-table row: [x m, y m, theta rad, kappa 1/m, v m/s] */

typedef struct rlmpc_following_data {
    RLMPC_DECLARE(RLMPC_FOLLOWING_DATA_FIELDS)
} rlmpc_following_data;

/* A window of a drive's path table: rows (count x RLMPC_TABLE_WIDTH, row-major) are grid
   points first .. first + count - 1 of a grid of `points` rows ds m apart. */
typedef struct {
    const c_float *rows;
    int first, count, points;
    c_float ds;
} rlmpc_path_table;

/* The machine's state; plain data (it may be copied). Initialise with
   rlmpc_following_init. */
typedef struct {
    int mode;            /* enum rlmpc_following_mode */
    int reverse;         /* the drive is followed backwards (the flipped robot) */
    c_float progress;    /* s_0 of the next sample, m */
    c_float speed;       /* v_0 of the next sample, m/s */
    c_float sigma;       /* the speed scale */
    int since_change, calm, triggers, changes; /* the speed-scale law's counters */
    c_float ceiling;     /* sigma_bar, the highest scale a raise may reach */
    int raised;          /* sigma's last change was a raise */
    c_float last[RLMPC_INPUTS]; /* the command sent last, rad/s, robot frame */
    int has_pose;
    c_float pose[RLMPC_STATES]; /* the last step's odometry */
    int reset;           /* the controller is reset at the next tube step */
    c_float turn_point[2], turn_heading, turn_angle;
    int turn_samples;
    int pending;         /* a tube plan awaits rlmpc_following_finish */
    c_float pending_after, pending_speed, pending_lag, pending_measured, pending_length;
} rlmpc_following_state;

/* What prepare asks of the controller in the tube mode. */
typedef struct {
    int needs_controller; /* 1: step the controller, then finish; 0: the result is the step */
    c_float error[RLMPC_STATES];    /* e = R(theta_r)(q_r - q), in the drive's frame */
    int reset;                      /* 1: rlmpc_reset(error, previous) before the step */
    c_float previous[RLMPC_INPUTS]; /* the command sent last, in the drive's frame */
} rlmpc_following_plan;

/* One step's outcome (rlmpc.control.following_step.FollowingResult). */
typedef struct {
    c_float wheel_speeds[RLMPC_INPUTS]; /* the command, rad/s, guarded */
    int mode;           /* enum rlmpc_following_mode */
    int clipped;        /* the machine's guard moved the command */
    c_float sigma;      /* the speed scale after the step */
    int sigma_changed;
    c_float progress, speed; /* the sample's s_0 (m) and v_0 (m/s) */
} rlmpc_following_result;

/* The state before any segment: idle, at rest, sigma 1. RLMPC_FOLLOWING_ERROR_ARGUMENT for
   NULL. */
int RLMPC_NAME(following_init)(rlmpc_following_state *st, const rlmpc_following_data *d);

/* Start a drive at its table's start, at rest, sigma back to 1 (reverse: backwards). */
int RLMPC_NAME(following_begin_drive)(rlmpc_following_state *st, const rlmpc_following_data *d,
                                      int reverse);

/* Start a turn on the spot about point [x, y] from heading by wrap(target - heading). */
int RLMPC_NAME(following_begin_turn)(rlmpc_following_state *st, const rlmpc_following_data *d,
                                     const c_float point[2], c_float heading, c_float target);

/* The step for odometry pose [x, y, theta] under request (enum rlmpc_following_request),
   with the drive's table window (NULL outside a drive) and a preview buffer of count >= 2
   rows (count x RLMPC_REFERENCE_WIDTH; the controller's horizon). Returns RLMPC_FOLLOWING_OK
   with plan filled and, where !plan->needs_controller, result; ERROR_ARGUMENT for a NULL
   pointer, count < 2, an unknown request or a value that is not finite; ERROR_TABLE for a
   drive without a table, a malformed window or one that misses a row the step needs. */
int RLMPC_NAME(following_prepare)(rlmpc_following_state *st, const rlmpc_following_data *d,
                                  const c_float pose[RLMPC_STATES], int request,
                                  const rlmpc_path_table *table, c_float *preview, int count,
                                  rlmpc_following_plan *plan, rlmpc_following_result *result);

/* The tube step's end from the controller's command (the drive's frame) and its flags.
   ERROR_STATE without a pending tube plan, ERROR_ARGUMENT for NULL or a command that is not
   finite. */
int RLMPC_NAME(following_finish)(rlmpc_following_state *st, const rlmpc_following_data *d,
                                 const c_float command[RLMPC_INPUTS], int recovered,
                                 int saturated, rlmpc_following_result *result);

#ifdef __cplusplus
}
#endif

#endif /* RLMPC_FOLLOWING_H */
