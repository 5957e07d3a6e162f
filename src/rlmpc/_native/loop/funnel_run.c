/* Attacks on a slip certificate's funnel (funnel_run.h). */
#include "loop/funnel_run.h"

#include <math.h>
#include <string.h>

/* The gauge of e in the tube of sample k (rlmpc.studies.slip_attack's gauge). */
static double tube_gauge(const rlmpc_funnel_problem *p, long long k, const double *e,
                         long long *hint) {
    const long long s = p->set_of[k];
    const double *centre = p->tube_centres + k * 3, *c = p->set_centres + s * 3;
    double y[3], best = -INFINITY;
    long long f;
    int i;
    if (p->set_offsets[s + 1] == p->set_offsets[s]) { /* Z = {c}: e(0) = e_bar(0) + c */
        for (i = 0; i < 3; ++i)
            if (!(e[i] == centre[i] + c[i])) return INFINITY;
        return 0.0;
    }
    for (i = 0; i < 3; ++i) y[i] = (e[i] - centre[i]) - c[i];
    for (i = 0; i < 3; ++i)
        if (isnan(y[i])) return NAN;
    if (s == p->climbed_set) {
        best = rlmpc_gauge(p->table, y, hint);
        return best > 0.0 ? best : 0.0;
    }
    for (f = p->set_offsets[s]; f < p->set_offsets[s + 1]; ++f) {
        const double *d = p->directions + f * 3;
        const double v = fabs(d[0] * y[0] + d[1] * y[1] + d[2] * y[2]);
        best = v > best ? v : best;
    }
    return best > 0.0 ? best : 0.0; /* np.maximum(gauge, 0) */
}

/* The slip among `count` candidates whose next error has the largest gauge (the first). */
static const double *worst_slip(const rlmpc_funnel_problem *p, long long k,
                                const double *pose, const double *w, const double *reference,
                                const double *candidates, int count, long long *hint) {
    const double *chosen = candidates;
    double best = -INFINITY;
    int c;
    for (c = 0; c < count; ++c) {
        double moved[3], e[3], value;
        rlmpc_robot_step(&p->robot, pose, w, candidates + c * 2, moved);
        rlmpc_tracking_error(moved, reference, e);
        value = tube_gauge(p, k + 1, e, hint);
        if (value > best) {
            best = value;
            chosen = candidates + c * 2;
        }
    }
    return chosen;
}

void rlmpc_funnel_run(const rlmpc_funnel_problem *p, const double *pose0, long long steps,
                      double *errors, double *slips, double *gauges,
                      rlmpc_funnel_counts *counts) {
    double pose[3];
    long long k, hint = -1, next_hint = -1; /* where the last climbs ended */
    int i;
    memcpy(pose, pose0, sizeof(pose));
    for (k = 0; k < steps; ++k) {
        const double *e = errors + k * 3, *reference = p->references + (k + 1) * 3;
        const double *ebar = p->nominal + k * 3, *ubar = p->nominal_inputs + k * 2;
        const double *ff = p->feedforward + k * 2, *slip;
        const int choice = p->choices[k];
        double d[3], w[2], moved[3];
        const double g = tube_gauge(p, k, e, &hint);
        gauges[k] = g;
        counts->max_gauge = g > counts->max_gauge ? g : counts->max_gauge;
        counts->exits += g > 1.0 + p->exit_tolerance;
        counts->violations += fabs(e[0]) > p->error_limit[0] ||
            fabs(e[1]) > p->error_limit[1] || fabs(e[2]) > p->error_limit[2];
        for (i = 0; i < 3; ++i) d[i] = e[i] - ebar[i];
        for (i = 0; i < 2; ++i) { /* w = w_ff + (u_bar + K (e - e_bar)) */
            const double *row = p->gain + i * 3;
            w[i] = ff[i] + (ubar[i] + (row[0] * d[0] + row[1] * d[1] + row[2] * d[2]));
        }
        counts->violations += fabs(w[0]) > p->wheel_limit || fabs(w[1]) > p->wheel_limit;
        if (choice >= 0)
            slip = p->corners + choice * 2;
        else if (choice == RLMPC_FUNNEL_GREEDY)
            slip = worst_slip(p, k, pose, w, reference, p->corners, 4, &next_hint);
        else
            slip = worst_slip(p, k, pose, w, reference, p->options + k * p->option_count * 2,
                              p->option_count, &next_hint);
        rlmpc_robot_step(&p->robot, pose, w, slip, moved);
        memcpy(pose, moved, sizeof(pose));
        rlmpc_tracking_error(pose, reference, errors + (k + 1) * 3);
        slips[k * 2] = slip[0];
        slips[k * 2 + 1] = slip[1];
        counts->steps += 1;
    }
}
