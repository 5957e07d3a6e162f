/* The adversarial slip runs (slip_run.h). */
#include "loop/slip_run.h"

#include <math.h>
#include <string.h>

/* The gauge of e - e_bar in Z about its centre (rlmpc.sets.zonotope.Zonotope.gauge). */
static double deviation_gauge(const rlmpc_slip_problem *p, const double *e,
                              const double *nominal, long long *hint) {
    double y[3];
    int i;
    for (i = 0; i < 3; ++i) y[i] = (e[i] - nominal[i]) - p->centre[i];
    {
        const double g = rlmpc_gauge(p->gauge, y, hint);
        return g > 0.0 ? g : (isnan(g) ? g : 0.0); /* np.maximum(gauge, 0) */
    }
}

static double quadratic(const double *m, const double *x, int n) {
    double total = 0.0;
    int i, j;
    for (j = 0; j < n; ++j) { /* (x' M) x, as NumPy's e @ Q @ e */
        double column = 0.0;
        for (i = 0; i < n; ++i) column += x[i] * m[i * n + j];
        total += column * x[j];
    }
    return total;
}

/* Of `count` candidate slips, the index of the first whose e(k+1) - e_bar(k+1) has the
   largest gauge (np.argmax's tie rule); ws->nominal is e_bar(k+1) when called. */
static int worst_candidate(const rlmpc_slip_problem *p, const rlmpc_workspace *ws,
                           const double *pose, const double *w, const double *reference_next,
                           const double *candidates, int count, long long *hint) {
    double best = -INFINITY;
    int c, chosen = 0;
    for (c = 0; c < count; ++c) {
        double moved[3], e_try[3], value;
        rlmpc_robot_step(&p->robot, pose, w, candidates + c * 2, moved);
        rlmpc_tracking_error(moved, reference_next, e_try);
        value = deviation_gauge(p, e_try, ws->nominal, hint);
        if (value > best) {
            best = value;
            chosen = c;
        }
    }
    return chosen;
}

int rlmpc_slip_run(rlmpc_workspace *ws, const rlmpc_slip_problem *p, const double *pose0,
                   long long steps, double *errors, double *slips, double *gauges,
                   rlmpc_slip_counts *counts, double (*clock)(void)) {
    double pose[3];
    long long k, hint = -1, greedy_hint = -1;
    rlmpc_step_result result;
    int i;
    memcpy(pose, pose0, sizeof(pose));
    for (k = 0; k < steps; ++k) {
        const double *e = errors + k * 3, *reference_next = p->references + (k + 1) * 3;
        double *e_next = errors + (k + 1) * 3, start, g;
        const double *slip, *candidates = p->corners;
        int code, outside = 0, corner = p->choices[k];
        for (i = 0; i < p->terminal_rows; ++i) {
            const double *row = p->terminal_normals + i * 3;
            outside |= !(row[0] * ws->nominal[0] + row[1] * ws->nominal[1] +
                         row[2] * ws->nominal[2] <= p->terminal_offsets[i]);
        }
        counts->terminal_exits += outside;
        g = deviation_gauge(p, e, ws->nominal, &hint);
        gauges[k] = g;
        counts->max_gauge = g > counts->max_gauge ? g : counts->max_gauge;
        counts->exits += g > 1.0 + p->exit_tolerance;
        counts->violations += fabs(e[0]) > p->error_limit[0] || fabs(e[1]) > p->error_limit[1]
            || fabs(e[2]) > p->error_limit[2];
        memset(&result, 0, sizeof(result));
        start = clock();
        code = rlmpc_step(ws, e, &result);
        counts->step_seconds += clock() - start;
        if (code != RLMPC_OK) return code;
        {
            const double *w = result.outputs, *u = result.outputs + 2;
            counts->cost += quadratic(p->q, e, 3) + quadratic(p->r, u, 2);
            counts->qp_failures += result.status != p->optimal_status;
            counts->fallbacks += result.source != p->optimal_source;
            counts->violations += result.saturated || w[0] < p->wheel_low[0] ||
                w[1] < p->wheel_low[1] || w[0] > p->wheel_high[0] || w[1] > p->wheel_high[1];
            if (corner == RLMPC_SLIP_GREEDY) { /* ws->nominal is e_bar(k+1) now */
                corner = worst_candidate(p, ws, pose, w, reference_next, p->corners,
                                         RLMPC_SLIP_CORNERS, &greedy_hint);
            } else if (corner == RLMPC_SLIP_SEARCH) {
                candidates = p->options + k * p->option_count * 2;
                corner = worst_candidate(p, ws, pose, w, reference_next, candidates,
                                         p->option_count, &greedy_hint);
            }
            slip = candidates + corner * 2;
            {
                double moved[3];
                rlmpc_robot_step(&p->robot, pose, w, slip, moved);
                memcpy(pose, moved, sizeof(pose));
            }
        }
        rlmpc_tracking_error(pose, reference_next, e_next);
        slips[k * 2] = slip[0];
        slips[k * 2 + 1] = slip[1];
        counts->steps += 1;
    }
    return RLMPC_OK;
}
