/*
 * Attacks on a slip certificate's funnel on the exact slipping robot, the loop of
 * rlmpc.studies.slip_attack.attack in C.
 *
 * The certificate's law is affine per sample: u(k) = u_bar(k) + K (e(k) - e_bar(k)) (u_bar,
 * e_bar zero where the law is K e), the command w(k) = w_ff(k) + u(k). Its tube at sample k
 * is e_bar_t(k) + Z_k, each Z_k a zonotope given by its centre and the directions
 * d_f = f / ||G^T f||_1 of one facet of each pair, so the gauge is
 * max(0, max_f |d_f . (e - e_bar_t(k) - c_k)|); a Z_k without directions is the point c_k
 * (gauge 0 at it, infinite elsewhere); one set (the largest: the invariant tube of many
 * generators) may be given as a climbing table instead (gauge.h), the same maximum to
 * rounding. Per sample: the gauge (an exit above 1 + 1e-9), e
 * outside E, a wheel command beyond the limit, then the slip: a corner given by the caller
 * (bang-bang, the greedy adversary's exploring samples), the corner that maximises the
 * gauge of e(k+1) in the tube of k+1 (greedy), or the best of the caller's options
 * (random search), the first of equal ones; then the robot's exact arc.
 */
#ifndef RLMPC_LOOP_FUNNEL_RUN_H
#define RLMPC_LOOP_FUNNEL_RUN_H

#include "loop/gauge.h"
#include "loop/robot.h"

#define RLMPC_FUNNEL_GREEDY (-1) /* a choice: the greedy corner */
#define RLMPC_FUNNEL_SEARCH (-2) /* a choice: the best of the sample's options */

typedef struct {
    rlmpc_robot robot;
    const double *references;    /* (steps + 1) x 3 */
    const double *corners;       /* 4 x 2 */
    const int *choices;          /* steps: a corner, GREEDY or SEARCH */
    int option_count;            /* options per sample */
    const double *options;       /* steps x option_count x 2 slips */
    double error_limit[3], wheel_limit;
    double gain[6];              /* K, 2 x 3 row-major */
    const double *feedforward;   /* steps x 2 */
    const double *nominal_inputs; /* steps x 2: u_bar(k) */
    const double *nominal;       /* steps x 3: e_bar(k) of the law */
    const double *tube_centres;  /* (steps + 1) x 3: e_bar_t(k) of the tube */
    const long long *set_of;     /* steps + 1: the set of each sample */
    const long long *set_offsets; /* sets + 1: set s has directions rows offsets[s] .. */
    const double *directions;    /* rows of 3 */
    const double *set_centres;   /* sets x 3 */
    long long climbed_set;       /* the set whose gauge climbs `table` (gauge.h), or -1 */
    const rlmpc_gauge_table *table;
    double exit_tolerance;
} rlmpc_funnel_problem;

typedef struct {
    long long steps, exits, violations;
    double max_gauge;
} rlmpc_funnel_counts;

/* `steps` samples from pose and errors[0]; errors (steps + 1) x 3, slips steps x 2, gauges
   steps written; counts added to (max_gauge: the larger). */
void rlmpc_funnel_run(const rlmpc_funnel_problem *problem, const double *pose,
                      long long steps, double *errors, double *slips, double *gauges,
                      rlmpc_funnel_counts *counts);

#endif
