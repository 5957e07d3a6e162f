/*
 * The per-step mode machine (following.h; rlmpc.control.following_step operation for
 * operation, so the two agree to the last digits: min and max are Python's, which keep the
 * first argument on a tie, and every expression is evaluated in the Python's order).
 *
 * Invariants: every command leaves through the guard (the wheel box and the step limit), the
 * emergency stop's zero excepted; a call that fails leaves the state as it was (each entry
 * point works on a copy and stores it on success).
 */
#include "following.h"

#include <math.h>
#include <string.h>

#define N_INPUTS RLMPC_INPUTS
#define COLUMN_X 0
#define COLUMN_Y 1
#define COLUMN_THETA 2
#define COLUMN_KAPPA 3
#define COLUMN_SPEED 4
#define AT_REST 1e-12 /* rad/s: a command this small is at rest */
#define PI 3.141592653589793
#define TWO_PI 6.283185307179586

/* Python's min and max of two: the first on a tie (and on a NaN second). */
static c_float py_min(c_float a, c_float b) { return b < a ? b : a; }
static c_float py_max(c_float a, c_float b) { return b > a ? b : a; }

/* (a + pi) mod 2 pi - pi, the remainder taking the divisor's sign (Python's, NumPy's). */
static c_float wrap(c_float angle) {
    c_float m = fmod(angle + PI, TWO_PI);
    if (m != 0.0) {
        if (m < 0.0) m += TWO_PI;
    } else {
        m = 0.0;
    }
    return m - PI;
}

/* [w_l, w_r] giving (v, omega) under the nominal slip (Eq. 1 inverted). */
static void feedforward(const rlmpc_following_data *d, c_float v, c_float omega, c_float w[2]) {
    const c_float half = 0.5 * omega * d->track_width;
    w[0] = (v - half) / (d->wheel_radius * (1.0 - d->slip_left));
    w[1] = (v + half) / (d->wheel_radius * (1.0 - d->slip_right));
}

/* A well-formed window: rows given, ds > 0 finite, 2 <= count, first + count <= points. */
static int table_ok(const rlmpc_path_table *t) {
    return t != NULL && t->rows != NULL && isfinite(t->ds) && t->ds > 0.0 && t->points >= 2
           && t->first >= 0 && t->count >= 2 && (long long)t->first + t->count <= t->points;
}

static c_float table_length(const rlmpc_path_table *t) { return (c_float)(t->points - 1) * t->ds; }

/* The table's column at arc length s (0 <= s <= L), linear between grid points i and i + 1,
   i = min(max(floor(s / ds), 0), points - 2) (Python's int() of a u >= 0). */
static int table_value(const rlmpc_path_table *t, c_float s, int column, c_float *out) {
    const c_float u = s / t->ds;
    long long i, j;
    c_float a, b;
    if (!(u >= 0.0)) {
        i = 0;
    } else if (u >= (c_float)(t->points - 2)) { /* also u past the int range */
        i = t->points - 2;
    } else {
        i = (long long)u;
    }
    j = i - t->first;
    if (j < 0 || j + 1 >= t->count) return RLMPC_FOLLOWING_ERROR_TABLE;
    a = t->rows[j * RLMPC_TABLE_WIDTH + column];
    b = t->rows[(j + 1) * RLMPC_TABLE_WIDTH + column];
    if (!isfinite(a) || !isfinite(b)) return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    *out = a + (u - (c_float)i) * (b - a);
    return RLMPC_FOLLOWING_OK;
}

/* The re-timed preview (count rows [v_r, omega_r, w_ff_l, w_ff_r]) from (s0, v0) at sigma,
   and sample 1's progress and speed. */
static int retime(const rlmpc_following_data *d, const rlmpc_path_table *t, c_float s0,
                  c_float v0, c_float sigma, int count, c_float *rows, c_float *s1,
                  c_float *v1) {
    const c_float ts = d->ts, a = d->acceleration, end = table_length(t);
    const c_float cap = py_max(sigma * d->top_speed, d->min_speed);
    c_float s = s0, v = v0;
    int j, code;
    for (j = 0; j < count; ++j) {
        c_float kappa, omega, reach, nominal, brake, after;
        c_float *row = rows + (size_t)j * RLMPC_REFERENCE_WIDTH;
        if ((code = table_value(t, s, COLUMN_KAPPA, &kappa)) != RLMPC_FOLLOWING_OK) return code;
        omega = kappa * v;
        row[0] = v;
        row[1] = omega;
        feedforward(d, v, omega, row + 2);
        if (j == 1) {
            *s1 = s;
            *v1 = v;
        }
        reach = py_min(s + ts * v + 0.5 * a * ts * ts, end);
        if ((code = table_value(t, reach, COLUMN_SPEED, &nominal)) != RLMPC_FOLLOWING_OK)
            return code;
        brake = sqrt(py_max(v0 * v0 - 2.0 * a * (s - s0), 0.0)) - a * ts;
        after = py_max(0.0, py_min(py_min(nominal, py_max(cap, brake)), v + a * ts));
        if (after < d->low_speed && end - s <= 0.5 * a * ts * ts) {
            s = end; /* the end ramp reaches L within a sample: at rest there */
            v = 0.0;
        } else {
            s = py_min(s + 0.5 * ts * (v + after), end);
            v = after;
        }
    }
    return RLMPC_FOLLOWING_OK;
}

/* The speed-scale law (rlmpc.control.time_scaling.SpeedScale.update); 1 if sigma changed. */
static int scale_update(rlmpc_following_state *st, const rlmpc_following_data *d,
                        int left_tube, int saturated, c_float lag, c_float measured,
                        c_float cap, int has_slip, c_float slip) {
    const int slipped = has_slip && d->has_slip && slip > d->slip;
    const int trigger = left_tube || saturated || slipped || (d->has_lag && lag > d->lag);
    c_float sigma = st->sigma;
    st->since_change += 1;
    st->calm = trigger ? 0 : st->calm + 1;
    if (trigger) {
        st->triggers += 1;
        if (st->raised) { /* the raise did not hold: never again up to it (for a while) */
            st->ceiling = py_max(sigma - d->step_up, d->sigma_min);
            if (st->since_change >= d->hold_samples) { /* nor past what was delivered */
                const c_float held =
                    py_max(py_min(py_max(measured, 0.0) / cap, 1.0), d->sigma_min);
                st->ceiling = py_min(st->ceiling, held);
            }
        }
        if (st->since_change >= d->hold_samples) {
            const c_float delivered = d->margin * py_max(measured, 0.0) / cap;
            sigma = py_min(py_max(py_min(sigma - d->step_down, delivered), d->sigma_min), 1.0);
        }
    } else {
        if (st->calm >= d->release_samples) st->ceiling = 1.0;
        if (st->calm >= d->calm_samples && st->since_change >= d->calm_samples)
            sigma = py_max(sigma, py_min(st->ceiling, sigma + d->step_up));
    }
    if (sigma == st->sigma) return 0;
    st->raised = sigma > st->sigma;
    st->sigma = sigma;
    st->since_change = 0;
    st->changes += 1;
    return 1;
}

/* The command guard (rlmpc.control.command_guard.guarded): w into the wheel box and
   last +- Ts a_max; *moved: an entry moved by more than the tolerance. */
static int guard(const rlmpc_following_data *d, const c_float last[2], const c_float w[2],
                 c_float out[2], int *moved) {
    int i;
    *moved = 0;
    if (!isfinite(w[0]) || !isfinite(w[1])) return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    for (i = 0; i < N_INPUTS; ++i) {
        c_float low = d->wheel_lower, high = d->wheel_upper, v = w[i];
        if (d->wheel_step > 0.0) {
            low = py_max(low, last[i] - d->wheel_step);
            high = py_min(high, last[i] + d->wheel_step);
        }
        if (low - v > d->guard_tolerance || v - high > d->guard_tolerance) *moved = 1;
        out[i] = py_min(py_max(v, low), high);
    }
    return RLMPC_FOLLOWING_OK;
}

/* The drive's frame and the robot's: (w_l, w_r) <-> (-w_r, -w_l) when reversed. */
static void flip(const rlmpc_following_state *st, const c_float w[2], c_float out[2]) {
    const c_float left = w[0], right = w[1];
    out[0] = st->reverse ? -right : left;
    out[1] = st->reverse ? -left : right;
}

/* Send w through the guard in mode `mode`: result filled, last updated. */
static int send(rlmpc_following_state *st, const rlmpc_following_data *d, const c_float w[2],
                int mode, rlmpc_following_result *result) {
    c_float out[2];
    int moved, code = guard(d, st->last, w, out, &moved);
    if (code != RLMPC_FOLLOWING_OK) return code;
    memcpy(st->last, out, sizeof(out));
    memcpy(result->wheel_speeds, out, sizeof(out));
    result->mode = mode;
    result->clipped = moved;
    result->sigma = st->sigma;
    result->sigma_changed = 0;
    result->progress = st->progress;
    result->speed = st->speed;
    return RLMPC_FOLLOWING_OK;
}

/* The turn law (rlmpc.control.turn_law): the profile, then (v, omega, done). */
static void turn_profile(const rlmpc_following_data *d, c_float turn, c_float t,
                         c_float *angle, c_float *speed, c_float *duration) {
    const c_float distance = fabs(turn), sign = copysign(1.0, turn);
    c_float rate = d->turn_rate, accel = d->turn_acceleration, ramp, cruise, left, a, w;
    if (distance == 0.0) {
        *angle = *speed = *duration = 0.0;
        return;
    }
    ramp = rate / accel;
    if (distance < rate * ramp) { /* never reaches the top rate */
        ramp = sqrt(distance / accel);
        rate = accel * ramp;
    }
    cruise = (distance - rate * ramp) / rate;
    *duration = 2.0 * ramp + cruise;
    t = py_min(py_max(t, 0.0), *duration);
    if (t < ramp) {
        a = 0.5 * accel * t * t;
        w = accel * t;
    } else if (t < ramp + cruise) {
        a = 0.5 * rate * ramp + rate * (t - ramp);
        w = rate;
    } else {
        left = *duration - t;
        a = distance - 0.5 * accel * left * left;
        w = accel * left;
    }
    *angle = sign * a;
    *speed = sign * w;
}

static int turn_command(const rlmpc_following_state *st, const rlmpc_following_data *d,
                        const c_float pose[3], c_float *v, c_float *omega) {
    c_float angle, rate, duration, error, dx, dy, along, late;
    const c_float elapsed = (c_float)st->turn_samples * d->ts;
    turn_profile(d, st->turn_angle, elapsed, &angle, &rate, &duration);
    error = wrap(st->turn_heading + angle - pose[2]);
    dx = st->turn_point[0] - pose[0];
    dy = st->turn_point[1] - pose[1];
    along = cos(pose[2]) * dx + sin(pose[2]) * dy;
    *v = py_min(py_max(d->position_gain * along, -d->hold_speed), d->hold_speed);
    *omega = rate + d->heading_gain * error;
    late = elapsed - duration;
    return late >= 0.0 && (fabs(error) <= d->turn_done || late >= d->turn_settle);
}

/* The point-ahead law (rlmpc.control.point_ahead.point_ahead_twist): the twist steering the
   point b ahead of the axle of `pose` onto P_r = point + b t(heading), the reference moving
   at `speed` on curvature `curvature`, scaled by one factor into |v| <= v_low,
   |omega| <= turn_rate. */
static void point_ahead_twist(const rlmpc_following_data *d, const c_float pose[3],
                              const c_float point[2], c_float heading, c_float curvature,
                              c_float speed, c_float *v, c_float *omega) {
    const c_float b = d->low_lead;
    const c_float t0 = cos(heading), t1 = sin(heading);
    const c_float n0 = -t1, n1 = t0;
    const c_float target0 = point[0] + b * t0, target1 = point[1] + b * t1; /* P_r */
    const c_float theta = pose[2];
    const c_float ahead0 = pose[0] + b * cos(theta), ahead1 = pose[1] + b * sin(theta); /* P */
    const c_float bk = b * curvature;
    const c_float u0 = speed * (t0 + bk * n0) + d->low_gain * (target0 - ahead0);
    const c_float u1 = speed * (t1 + bk * n1) + d->low_gain * (target1 - ahead1);
    const c_float lin = cos(theta) * u0 + sin(theta) * u1; /* J(theta)^-1 u */
    const c_float ang = (-sin(theta) * u0 + cos(theta) * u1) / b;
    const c_float excess = py_max(py_max(fabs(lin) / d->low_speed, fabs(ang) / d->turn_rate), 1.0);
    *v = lin / excess;
    *omega = ang / excess;
}

/* A low-speed step on the copy `st` (rlmpc.control.following_step, FollowingMachine's
   _low_speed): *arrived = 1 (nothing sent) once the reference is at L and the robot within
   low_done of it along the path; else the guarded feedforward of the point-ahead twist and
   s_r <- max(s_r, min(s_r + Ts v_ls, s_r - e_x + ahead, L)). */
static int low_speed_step(rlmpc_following_state *st, const rlmpc_following_data *d,
                          const c_float pose[3], const rlmpc_path_table *table,
                          rlmpc_following_result *result, int *arrived) {
    c_float reference[4], q[3], w[2], wheels[2], v, omega, lag, end;
    const c_float s = st->progress;
    int code;
    *arrived = 0;
    if (table == NULL || !table_ok(table)) return RLMPC_FOLLOWING_ERROR_TABLE;
    end = table_length(table);
    if ((code = table_value(table, s, COLUMN_X, reference)) != RLMPC_FOLLOWING_OK ||
        (code = table_value(table, s, COLUMN_Y, reference + 1)) != RLMPC_FOLLOWING_OK ||
        (code = table_value(table, s, COLUMN_THETA, reference + 2)) != RLMPC_FOLLOWING_OK ||
        (code = table_value(table, s, COLUMN_KAPPA, reference + 3)) != RLMPC_FOLLOWING_OK)
        return code;
    q[0] = pose[0];
    q[1] = pose[1];
    q[2] = st->reverse ? pose[2] + PI : pose[2];
    lag = cos(q[2]) * (reference[0] - q[0]) + sin(q[2]) * (reference[1] - q[1]); /* e_x */
    if (s >= end && lag <= d->low_done) {
        *arrived = 1;
        return RLMPC_FOLLOWING_OK;
    }
    point_ahead_twist(d, q, reference, reference[2], reference[3], st->speed, &v, &omega);
    feedforward(d, v, omega, wheels);
    flip(st, wheels, w);
    if ((code = send(st, d, w, RLMPC_MODE_LOW_SPEED, result)) != RLMPC_FOLLOWING_OK) return code;
    /* invariant: s_r never decreases and stays in [0, L]; at L the reference rests */
    st->progress = py_max(s, py_min(py_min(s + d->ts * st->speed, (s - lag) + d->low_ahead), end));
    if (end - st->progress <= 1e-9) {
        st->progress = end;
        st->speed = 0.0;
    }
    return RLMPC_FOLLOWING_OK;
}

int RLMPC_NAME(following_init)(rlmpc_following_state *st, const rlmpc_following_data *d) {
    if (st == NULL || d == NULL) return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    memset(st, 0, sizeof(*st));
    st->mode = RLMPC_MODE_IDLE;
    st->sigma = 1.0;
    st->ceiling = 1.0;
    st->raised = 1; /* the start counts as a raise, to 1 */
    st->since_change = d->hold_samples; /* the first trigger may act at once */
    st->reset = 1;
    return RLMPC_FOLLOWING_OK;
}

int RLMPC_NAME(following_begin_drive)(rlmpc_following_state *st, const rlmpc_following_data *d,
                                      int reverse) {
    if (st == NULL || d == NULL) return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    st->mode = RLMPC_MODE_RAMP;
    st->reverse = reverse != 0;
    st->progress = st->speed = 0.0;
    st->sigma = 1.0; /* a new speed scale */
    st->ceiling = 1.0;
    st->since_change = d->hold_samples;
    st->calm = st->triggers = st->changes = 0;
    st->raised = 1;
    st->reset = 1;
    st->pending = 0;
    return RLMPC_FOLLOWING_OK;
}

int RLMPC_NAME(following_begin_turn)(rlmpc_following_state *st, const rlmpc_following_data *d,
                                     const c_float point[2], c_float heading, c_float target) {
    if (st == NULL || d == NULL || point == NULL) return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    if (!isfinite(point[0]) || !isfinite(point[1]) || !isfinite(heading) || !isfinite(target))
        return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    st->mode = RLMPC_MODE_TURN;
    st->reverse = 0;
    st->pending = 0;
    st->turn_point[0] = point[0];
    st->turn_point[1] = point[1];
    st->turn_heading = heading;
    st->turn_angle = wrap(target - heading);
    st->turn_samples = 0;
    return RLMPC_FOLLOWING_OK;
}

/* prepare on the copy `st` of the state (following_prepare stores it on success). */
static int prepare(rlmpc_following_state *st, const rlmpc_following_data *d,
                   const c_float pose[3], int request, const rlmpc_path_table *table,
                   c_float *preview, int count, c_float measured, rlmpc_following_plan *plan,
                   rlmpc_following_result *result) {
    c_float w[2], s1 = 0.0, v1 = 0.0, reference[3], q[3];
    int code, j, ramp;
    plan->needs_controller = 0;
    if (request == RLMPC_REQUEST_EMERGENCY || st->mode == RLMPC_MODE_EMERGENCY) {
        st->mode = RLMPC_MODE_EMERGENCY;
        st->last[0] = st->last[1] = 0.0;
        st->pending = 0;
        w[0] = w[1] = 0.0;
        memcpy(result->wheel_speeds, w, sizeof(w));
        result->mode = st->mode;
        result->clipped = 0;
        result->sigma = st->sigma;
        result->sigma_changed = 0;
        result->progress = st->progress;
        result->speed = st->speed;
        return RLMPC_FOLLOWING_OK;
    }
    if (request == RLMPC_REQUEST_STOP) st->mode = RLMPC_MODE_STOP;
    if (st->mode == RLMPC_MODE_TURN) {
        c_float v, omega;
        const int done = turn_command(st, d, pose, &v, &omega);
        st->turn_samples += 1;
        if (done && py_max(fabs(st->last[0]), fabs(st->last[1])) <= AT_REST) {
            st->mode = RLMPC_MODE_DONE;
            w[0] = w[1] = 0.0;
            return send(st, d, w, st->mode, result);
        }
        if (done) {
            w[0] = w[1] = 0.0;
        } else {
            feedforward(d, v, omega, w);
        }
        return send(st, d, w, RLMPC_MODE_TURN, result);
    }
    if (st->mode == RLMPC_MODE_LOW_SPEED) {
        int arrived;
        if ((code = low_speed_step(st, d, pose, table, result, &arrived)) != RLMPC_FOLLOWING_OK)
            return code;
        if (!arrived) return RLMPC_FOLLOWING_OK;
        st->mode = RLMPC_MODE_STOP; /* at the drive's end: the stop ramp */
    }
    if ((st->mode == RLMPC_MODE_RAMP || st->mode == RLMPC_MODE_TUBE) && table != NULL) {
        if (!table_ok(table)) return RLMPC_FOLLOWING_ERROR_TABLE;
        if (st->speed == 0.0 && st->progress >= table_length(table))
            st->mode = RLMPC_MODE_STOP; /* the drive's end, at rest */
    }
    if (st->mode == RLMPC_MODE_STOP || st->mode == RLMPC_MODE_IDLE || st->mode == RLMPC_MODE_DONE) {
        /* the stop ramp (rlmpc.control.command_guard.stop_command) over one sample */
        const c_float largest = py_max(fabs(st->last[0]), fabs(st->last[1]));
        const c_float reach = d->stop_rate * d->ts;
        if (largest <= reach) {
            w[0] = w[1] = 0.0;
        } else {
            w[0] = st->last[0] * (1.0 - reach / largest);
            w[1] = st->last[1] * (1.0 - reach / largest);
        }
        if (st->mode == RLMPC_MODE_STOP && py_max(fabs(w[0]), fabs(w[1])) <= AT_REST)
            st->mode = RLMPC_MODE_DONE;
        return send(st, d, w, st->mode, result);
    }
    if (table == NULL || !table_ok(table)) return RLMPC_FOLLOWING_ERROR_TABLE;
    code = retime(d, table, st->progress, st->speed, st->sigma, count, preview, &s1, &v1);
    if (code != RLMPC_FOLLOWING_OK) return code;
    q[0] = pose[0];
    q[1] = pose[1];
    q[2] = st->reverse ? pose[2] + PI : pose[2];
    if (st->speed < d->low_speed) { /* a ramp sample: its feedforward, guarded */
        st->mode = RLMPC_MODE_RAMP;
        st->reset = 1;
        flip(st, preview + 2, w);
        if ((code = send(st, d, w, st->mode, result)) != RLMPC_FOLLOWING_OK) return code;
        st->progress = s1;
        st->speed = v1;
        return RLMPC_FOLLOWING_OK;
    }
    if ((code = table_value(table, st->progress, COLUMN_X, reference)) != RLMPC_FOLLOWING_OK ||
        (code = table_value(table, st->progress, COLUMN_Y, reference + 1)) != RLMPC_FOLLOWING_OK ||
        (code = table_value(table, st->progress, COLUMN_THETA, reference + 2)) != RLMPC_FOLLOWING_OK)
        return code;
    {   /* e = R(theta)(q_r - q) (Eq. 4), e_theta wrapped */
        const c_float c = cos(q[2]), s = sin(q[2]);
        const c_float dx = reference[0] - q[0], dy = reference[1] - q[1];
        plan->error[0] = c * dx + s * dy;
        plan->error[1] = -s * dx + c * dy;
        plan->error[2] = wrap(reference[2] - q[2]);
    }
    for (ramp = 0, j = 0; j < count; ++j) { /* past the tube samples: the last of them */
        if (!ramp && preview[(size_t)j * RLMPC_REFERENCE_WIDTH] < d->low_speed) ramp = j;
        if (ramp)
            memcpy(preview + (size_t)j * RLMPC_REFERENCE_WIDTH,
                   preview + (size_t)(ramp - 1) * RLMPC_REFERENCE_WIDTH,
                   RLMPC_REFERENCE_WIDTH * sizeof(c_float));
    }
    plan->reset = st->reset || st->mode != RLMPC_MODE_TUBE;
    st->mode = RLMPC_MODE_TUBE;
    st->reset = 0;
    flip(st, st->last, plan->previous);
    plan->needs_controller = 1;
    st->pending = 1;
    st->pending_after = s1;
    st->pending_speed = v1;
    st->pending_lag = plan->error[0];
    st->pending_measured = measured;
    st->pending_length = table_length(table);
    return RLMPC_FOLLOWING_OK;
}

int RLMPC_NAME(following_prepare)(rlmpc_following_state *st, const rlmpc_following_data *d,
                                  const c_float pose[RLMPC_STATES], int request,
                                  const rlmpc_path_table *table, c_float *preview, int count,
                                  rlmpc_following_plan *plan, rlmpc_following_result *result) {
    rlmpc_following_state next;
    c_float measured = 0.0;
    int code;
    if (st == NULL || d == NULL || pose == NULL || preview == NULL || plan == NULL ||
        result == NULL || count < 2)
        return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    if (!isfinite(pose[0]) || !isfinite(pose[1]) || !isfinite(pose[2]))
        return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    if (request != RLMPC_REQUEST_RUN && request != RLMPC_REQUEST_STOP &&
        request != RLMPC_REQUEST_EMERGENCY)
        return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    next = *st;
    if (next.has_pose)
        measured = hypot(pose[0] - next.pose[0], pose[1] - next.pose[1]) / d->ts;
    if (!isfinite(measured)) return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    code = prepare(&next, d, pose, request, table, preview, count, measured, plan, result);
    if (code != RLMPC_FOLLOWING_OK) return code;
    next.has_pose = 1; /* kept once the step has succeeded */
    memcpy(next.pose, pose, sizeof(next.pose));
    *st = next;
    return RLMPC_FOLLOWING_OK;
}

int RLMPC_NAME(following_finish)(rlmpc_following_state *st, const rlmpc_following_data *d,
                                 const c_float command[RLMPC_INPUTS], int recovered,
                                 int saturated, rlmpc_following_result *result) {
    rlmpc_following_state next;
    c_float sent[2], w[2], out[2], rolling, slip = 0.0;
    int moved, code, changed, has_slip, triggers;
    if (st == NULL || d == NULL || command == NULL || result == NULL)
        return RLMPC_FOLLOWING_ERROR_ARGUMENT;
    if (!st->pending) return RLMPC_FOLLOWING_ERROR_STATE;
    next = *st;
    next.pending = 0;
    flip(&next, next.last, sent); /* the command sent over the last sample:
                                     rlmpc.control.time_scaling.slip_delivered */
    rolling = 0.5 * d->wheel_radius * (sent[0] + sent[1]);
    has_slip = rolling >= d->slip_speed;
    if (has_slip) slip = 1.0 - next.pending_measured / rolling;
    flip(&next, command, w);
    if ((code = guard(d, next.last, w, out, &moved)) != RLMPC_FOLLOWING_OK) return code;
    triggers = next.triggers;
    changed = scale_update(&next, d, recovered != 0, saturated != 0 || moved, next.pending_lag,
                           next.pending_measured, d->top_speed, has_slip, slip);
    memcpy(result->wheel_speeds, out, sizeof(out));
    result->mode = RLMPC_MODE_TUBE;
    result->clipped = moved;
    result->sigma = next.sigma;
    result->sigma_changed = changed;
    result->progress = next.progress;
    result->speed = next.speed;
    memcpy(next.last, out, sizeof(out));
    if (changed) { /* re-timed from where the robot is, the controller reset next */
        /* rlmpc.control.time_scaling.rejoin_point from the robot's progress s_0 - e_x */
        const c_float measured = py_max(next.pending_measured, 0.0);
        next.progress = py_min(py_max((next.progress - next.pending_lag) + d->ts * measured,
                                      0.0), next.pending_length);
        next.speed = py_min(measured, py_max(next.pending_speed, 0.0));
        next.reset = 1;
    } else if (next.triggers > triggers && next.sigma <= d->sigma_min &&
               next.pending_measured < d->low_speed) {
        /* below the envelope (rlmpc.control.low_speed_rule.enters_low_speed): the low-speed
           mode from the robot's progress s_0 - e_x, at clip(rho v_m, v_floor, v_low) */
        next.mode = RLMPC_MODE_LOW_SPEED;
        next.progress = py_min(py_max(next.progress - next.pending_lag, 0.0), next.pending_length);
        next.speed = py_min(py_max(d->low_margin * py_max(next.pending_measured, 0.0),
                                   d->low_floor), d->low_speed);
        if (next.pending_length - next.progress <= 1e-9) {
            next.progress = next.pending_length;
            next.speed = 0.0;
        }
    } else {
        next.progress = next.pending_after;
        next.speed = next.pending_speed;
    }
    *st = next;
    return RLMPC_FOLLOWING_OK;
}
