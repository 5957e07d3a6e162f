/*
 * A sample's error model and input box from the reference (rlmpc.control.sample_model,
 * operation for operation: the Python and the C step round alike), and the robust output
 * maps built from that model.
 *
 * Sign convention (rlmpc.model.error_model): e = R(theta)(q_r - q) in the robot frame and
 * the feedback u ADDED to the feedforward, so the paper's Eqs. 5-6 linearise to
 *   de/dt = A_c e + B_c u,  A_c = [[0, w, 0], [-w, 0, v], [0, 0, 0]],
 *   B_c = -r [[(1-i_l)/2, (1-i_r)/2], [0, 0], [-(1-i_l)/h, (1-i_r)/h]]  (model->input_matrix).
 * Euler (Eq. 6): A = I + Ts A_c, B = Ts B_c.
 * ZOH: with x = w Ts, f1 = sin(x)/x, f2 = (1 - cos x)/x, f3 = (x - sin x)/x^2,
 * f4 = (1 - cos x)/x^2 (Taylor series below RLMPC_SERIES_LIMIT, no cancellation near 0):
 *   A = [[c, s, v Ts f2], [-s, c, v Ts f1], [0, 0, 1]],  c = 1 - x f2, s = x f1,
 *   B column [b_x, b_y, b_t] -> [Ts (f1 b_x + f2 b_y) + v Ts^2 f3 b_t,
 *                                Ts (f1 b_y - f2 b_x) + v Ts^2 f4 b_t, Ts b_t].
 */
#include "sample_model.h"

#include <math.h>
#include <stddef.h>

#define N_STATES RLMPC_STATES
#define N_INPUTS RLMPC_INPUTS
#ifdef DAQP_SINGLE_PRECISION
#define RLMPC_SIN sinf /* a float build stays in single precision (the FPU's) */
#else
#define RLMPC_SIN sin
#endif

static const c_float sinc_series[RLMPC_SERIES_TERMS] = RLMPC_SINC_SERIES;
static const c_float versine_series[RLMPC_SERIES_TERMS] = RLMPC_VERSINE_SERIES;
static const c_float remainder_series[RLMPC_SERIES_TERMS] = RLMPC_REMAINDER_SERIES;

/* sum_k c[k] x2^k by Horner, from the last coefficient. */
static c_float horner(const c_float *c, c_float x2) {
    c_float total = c[RLMPC_SERIES_TERMS - 1];
    int k;
    for (k = RLMPC_SERIES_TERMS - 2; k >= 0; --k) total = total * x2 + c[k];
    return total;
}

void RLMPC_NAME(sample_model)(const rlmpc_error_model *model, c_float speed, c_float turn_rate,
                              c_float a[RLMPC_STATES * RLMPC_STATES],
                              c_float b[RLMPC_STATES * RLMPC_INPUTS]) {
    const c_float ts = model->ts, v = speed, w = turn_rate;
    const c_float *b_c = model->input_matrix;
    int i, j;
    for (i = 0; i < N_STATES * N_STATES; ++i) a[i] = 0;
    if (!model->zoh) {
        a[0] = a[4] = a[8] = 1;
        a[1] = ts * w;
        a[3] = ts * -w;
        a[5] = ts * v;
        for (i = 0; i < N_STATES * N_INPUTS; ++i) b[i] = ts * b_c[i];
        return;
    }
    {
        const c_float x = w * ts, x2 = x * x, tt = ts * ts;
        c_float f1, f2, f3, f4, cosine, sine;
        if ((x < 0 ? -x : x) < RLMPC_SERIES_LIMIT) {
            f1 = horner(sinc_series, x2);
            f2 = x * horner(versine_series, x2);
            f3 = x * horner(remainder_series, x2);
            f4 = horner(versine_series, x2);
        } else {
            const c_float s = RLMPC_SIN(x), half = RLMPC_SIN((c_float)0.5 * x);
            const c_float versine = 2 * half * half; /* 1 - cos x */
            f1 = s / x;
            f2 = versine / x;
            f3 = (x - s) / (x * x);
            f4 = versine / (x * x);
        }
        cosine = 1 - x * f2;
        sine = x * f1;
        a[0] = a[4] = cosine;
        a[1] = sine;
        a[3] = -sine;
        a[2] = v * ts * f2;
        a[5] = v * ts * f1;
        a[8] = 1;
        for (j = 0; j < N_INPUTS; ++j) {
            const c_float bx = b_c[j], by = b_c[N_INPUTS + j], bt = b_c[2 * N_INPUTS + j];
            b[j] = ts * (f1 * bx + f2 * by) + v * tt * f3 * bt;
            b[N_INPUTS + j] = ts * (f1 * by - f2 * bx) + v * tt * f4 * bt;
            b[2 * N_INPUTS + j] = ts * bt;
        }
    }
}

/* lower = max(w_min - w_ff + lower_margin, clamp_lower) + shrink,
   upper = min(w_max - w_ff - upper_margin, clamp_upper) - shrink (clamp where clamped). */
void RLMPC_NAME(input_boxes)(const rlmpc_input_rule *box, c_float wheel_lower,
                             c_float wheel_upper, const c_float *feedforward, int stride,
                             int count, c_float *lower, c_float *upper) {
    const int clamped = box->clamped;
    const c_float shrink = box->shrink;
    int i, j;
    for (j = 0; j < count; ++j, feedforward += stride, lower += N_INPUTS, upper += N_INPUTS) {
        for (i = 0; i < N_INPUTS; ++i) {
            c_float low = (wheel_lower - feedforward[i]) + box->lower_margin[i];
            c_float high = (wheel_upper - feedforward[i]) - box->upper_margin[i];
            if (clamped) {
                low = low > box->clamp_lower[i] ? low : box->clamp_lower[i];
                high = high < box->clamp_upper[i] ? high : box->clamp_upper[i];
            }
            lower[i] = low + shrink;
            upper[i] = high - shrink;
        }
    }
}

void RLMPC_NAME(input_box)(const rlmpc_input_rule *box, c_float wheel_lower, c_float wheel_upper,
                           const c_float *feedforward, c_float *lower, c_float *upper) {
    RLMPC_NAME(input_boxes)(box, wheel_lower, wheel_upper, feedforward, 0, 1, lower, upper);
}

/* The e and e_bar columns of the robust output maps (rows [w - w_ff; u; u_bar; e_bar+]):
   [K; K; 0; 0] and [-K; -K; 0; A], from `column` on (2 n columns of `rows`). */
static void state_columns(c_float *column, int rows, const c_float *gain, const c_float *a) {
    const int n = N_STATES, m = N_INPUTS;
    int r, c;
    for (c = 0; c < 2 * n; ++c, column += rows) {
        const int j = c % n; /* the state the column multiplies */
        for (r = 0; r < rows; ++r) {
            c_float v = 0;
            if (r < 2 * m) v = c < n ? gain[(r % m) * n + j] : -gain[(r % m) * n + j];
            else if (r >= 3 * m && c >= n) v = a[(r - 3 * m) * n + j];
            column[r] = v;
        }
    }
}

void RLMPC_NAME(sample_output_maps)(const rlmpc_follower_data *planner, const c_float *a,
                                    const c_float *b, const c_float *response,
                                    c_float *plan_map_t, c_float *input_map_t) {
    const int m = N_INPUTS, rows = 3 * N_INPUTS + N_STATES, size = planner->qp->size;
    const c_float *first = planner->first;
    int r, c;
    for (c = 0; c < size; ++c) { /* the plan map's first columns: [L_0; L_0; L_0; B L_0] */
        c_float *column = plan_map_t + c * rows;
        for (r = 0; r < rows; ++r) {
            if (r < 3 * m) {
                column[r] = first[(r % m) * size + c];
            } else if (response != NULL) {
                column[r] = response[(r - 3 * m) * size + c];
            } else {
                const c_float *row = b + (r - 3 * m) * m;
                column[r] = row[0] * first[c] + row[1] * first[size + c];
            }
        }
    }
    state_columns(plan_map_t + size * rows, rows, planner->gain, a);
    if (input_map_t == NULL) return;
    for (c = 0; c < m; ++c) { /* the input map's u_bar columns: [I; I; I; B] */
        c_float *column = input_map_t + c * rows;
        for (r = 0; r < rows; ++r)
            column[r] = r < 3 * m ? ((r % m) == c ? 1 : 0) : b[(r - 3 * m) * m + c];
    }
    state_columns(input_map_t + m * rows, rows, planner->gain, a);
}
