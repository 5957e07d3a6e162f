/*
 * Runs of the robust controller on the exact slipping robot with adversarial slip, the loop
 * of rlmpc.studies.certified.run_adversarial in C.
 *
 * Per sample k, from the measured error e(k) and the pose q(k):
 *   - count e_bar(k) outside the terminal set O (G e_bar <= g, exactly; rows given only on a
 *     trajectory), the gauge of e(k) - e_bar(k) in Z (an exit above 1 + 1e-9) and e(k)
 *     outside E (|e_i| > the error limit);
 *   - step the controller (rlmpc_step, timed); add e' Q e + u' R u with u the applied
 *     feedback, count a QP not OPTIMAL, a plan not OPTIMAL, and a command the guard moved or
 *     outside the wheel box;
 *   - choose the slip: the given corner (bang-bang, drawn by the caller), or of the corners
 *     (greedy) or of the sample's candidates drawn by the caller (random search) the first
 *     that maximises the gauge of e(k+1) - e_bar(k+1) (the robot stepped exactly for each);
 *   - q(k+1) = the robot's arc under that slip, e(k+1) = its tracking error.
 */
#ifndef RLMPC_LOOP_SLIP_RUN_H
#define RLMPC_LOOP_SLIP_RUN_H

#include "controller/rlmpc.h"
#include "loop/gauge.h"
#include "loop/robot.h"

#define RLMPC_SLIP_CORNERS 4
#define RLMPC_SLIP_GREEDY (-1) /* a choice that asks for the greedy corner */
#define RLMPC_SLIP_SEARCH (-2) /* a choice that asks for the worst of the sample's options */

typedef struct {
    rlmpc_robot robot;
    const double *references; /* (steps + 1) x 3: the reference pose at each sample */
    const double *corners;    /* 4 x 2 slips [i_l, i_r] */
    const int *choices;       /* steps: a corner, RLMPC_SLIP_GREEDY or RLMPC_SLIP_SEARCH */
    const double *options;    /* steps x option_count x 2 candidate slips (random search) */
    int option_count;         /* >= 1 where a choice is RLMPC_SLIP_SEARCH */
    const rlmpc_gauge_table *gauge; /* Z's directions about its centre */
    const double *centre;     /* Z's centre (3) */
    double error_limit[3];    /* E: |e_i| <= limit_i */
    double wheel_low[2], wheel_high[2]; /* the wheel box, rad/s */
    double q[9], r[4];        /* the cost's weights, row-major */
    int terminal_rows;        /* 0: no terminal test */
    const double *terminal_normals; /* terminal_rows x 3 */
    const double *terminal_offsets; /* terminal_rows */
    int optimal_status, optimal_source; /* the codes of OPTIMAL */
    double exit_tolerance;    /* a gauge above 1 + this is an exit */
} rlmpc_slip_problem;

typedef struct {
    long long steps, exits, violations, qp_failures, fallbacks, terminal_exits;
    double max_gauge, cost, step_seconds;
} rlmpc_slip_counts;

/* `steps` samples from pose (3) and errors[0]: errors (steps + 1) x 3, slips steps x 2 and
   gauges steps (of e(k) - e_bar(k)) are written as the run goes; counts are added to.
   `clock` returns seconds. Returns RLMPC_OK, or the code of the step that failed (the
   records hold the samples before it; counts->steps says how many ran). */
int rlmpc_slip_run(rlmpc_workspace *ws, const rlmpc_slip_problem *problem, const double *pose,
                   long long steps, double *errors, double *slips, double *gauges,
                   rlmpc_slip_counts *counts, double (*clock)(void));

#endif
