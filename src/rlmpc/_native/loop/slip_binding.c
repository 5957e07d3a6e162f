/*
 * Controller.run_slip: the adversarial slip runs of slip_run.h from Python
 * (rlmpc.studies.slip_runs). Arguments, all C-contiguous buffers with exactly these counts
 * of entries (float64 unless said):
 *   pose 3; references (steps + 1) x 3; steps an int in [0, MAX_SLIP_STEPS]; corners 4 x 2;
 *   choices steps int32 (a corner 0-3, -1: greedy, -2: the worst option); robot [r, h, Ts] > 0; bounds
 *   [error limit 3, wheel low 2, wheel high 2]; weights [Q 9, R 4]; the gauge table
 *   (gauge_binding.h) of 3 coordinates; centre 3; terminal normals m x 3 and offsets m
 *   (m = 0: none); optimal_status, optimal_source ints; written: errors (steps + 1) x 3 (row
 *   0 read: e(0)), slips steps x 2, gauges steps, counts 6 int64 [steps, exits,
 *   violations, QP failures, fallbacks, terminal exits] and sums 3 [max gauge, cost, step
 *   seconds], added to; options steps x n x 2 (the random search's candidate slips, n >= 1
 *   if a choice is -2; n = 0 allowed otherwise).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>
#include <time.h>

#include "loop/buffers.h"
#include "loop/gauge_binding.h"
#include "loop/slip_binding.h"
#include "loop/slip_run.h"

#define MAX_SLIP_STEPS 100000000LL /* samples of one run_slip call */
#define SLIP_ARGS 24
#define MAX_SLIP_OPTIONS 1000000 /* candidates per sample */

static double seconds(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int small_int(PyObject *obj, int *out, const char *name) {
    const long v = PyLong_AsLong(obj);
    if (v == -1 && PyErr_Occurred()) return 0;
    if (v < 0 || v > 255) {
        PyErr_Format(PyExc_ValueError, "%s must be a code 0 to 255, got %ld", name, v);
        return 0;
    }
    *out = (int)v;
    return 1;
}

PyObject *rlmpc_run_slip(rlmpc_workspace *ws, PyObject *const *args, Py_ssize_t nargs) {
    rlmpc_held h;
    Py_buffer *pose, *refs, *corners, *choices, *robot, *bounds, *weights, *points, *offsets,
        *neighbours, *seeds, *extras, *centre, *normals, *terminal, *errors, *slips, *gauges,
        *counts, *sums, *options;
    rlmpc_gauge_table table;
    rlmpc_slip_problem p;
    rlmpc_slip_counts tally;
    long long steps, m, k, *count_of;
    double *sum_of;
    const double *b, *wt, *rb;
    int code, i;
    h.held = 0;
    if (nargs != SLIP_ARGS) {
        PyErr_SetString(PyExc_TypeError, "run_slip(pose, references, steps, corners, choices, "
                        "robot, bounds, weights, points, offsets, neighbours, seeds, extras, "
                        "centre, terminal_normals, terminal_offsets, optimal_status, "
                        "optimal_source, errors, slips, gauges, counts, sums, options)");
        return NULL;
    }
    steps = PyLong_AsLongLong(args[2]);
    if (steps == -1 && PyErr_Occurred()) return NULL;
    if (steps < 0 || steps > MAX_SLIP_STEPS) {
        PyErr_Format(PyExc_ValueError, "steps must be 0 to %lld, got %lld", MAX_SLIP_STEPS,
                     steps);
        return NULL;
    }
    if (!small_int(args[16], &p.optimal_status, "optimal_status") ||
        !small_int(args[17], &p.optimal_source, "optimal_source"))
        return NULL;
    if ((pose = rlmpc_take_exact(&h, args[0], "d", 3, 0, 0, "pose")) == NULL ||
        (refs = rlmpc_take_exact(&h, args[1], "d", steps + 1, 3, 0, "references")) == NULL ||
        (corners = rlmpc_take_exact(&h, args[3], "d", 4, 2, 0, "corners")) == NULL ||
        (choices = rlmpc_take_exact(&h, args[4], "i", steps, 0, 0, "choices")) == NULL ||
        (robot = rlmpc_take_exact(&h, args[5], "d", 3, 0, 0, "robot")) == NULL ||
        (bounds = rlmpc_take_exact(&h, args[6], "d", 7, 0, 0, "bounds")) == NULL ||
        (weights = rlmpc_take_exact(&h, args[7], "d", 13, 0, 0, "weights")) == NULL)
        goto fail;
    if ((points = rlmpc_take_any(&h, args[8], "d", 2, "points")) == NULL ||
        (offsets = rlmpc_take_any(&h, args[9], "q", 1, "offsets")) == NULL ||
        (neighbours = rlmpc_take_any(&h, args[10], "q", 1, "neighbours")) == NULL ||
        (seeds = rlmpc_take_any(&h, args[11], "q", 1, "seeds")) == NULL ||
        (extras = rlmpc_take_any(&h, args[12], "q", 1, "extras")) == NULL ||
        (normals = rlmpc_take_any(&h, args[14], "d", 2, "terminal_normals")) == NULL ||
        (options = rlmpc_take_any(&h, args[23], "d", 3, "options")) == NULL)
        goto fail;
    if (options->shape[0] != steps || options->shape[2] != 2 ||
        options->shape[1] > MAX_SLIP_OPTIONS) {
        PyErr_Format(PyExc_ValueError, "options must be steps x n x 2 (steps %lld, n up to "
                     "%d), got %zd x %zd x %zd", steps, MAX_SLIP_OPTIONS, options->shape[0],
                     options->shape[1], options->shape[2]);
        goto fail;
    }
    m = normals->shape[0];
    if (normals->shape[1] != 3 || m > 1000000) {
        PyErr_Format(PyExc_ValueError, "terminal_normals must be m x 3 (m up to 10^6), got "
                     "%zd x %zd", normals->shape[0], normals->shape[1]);
        goto fail;
    }
    if ((centre = rlmpc_take_exact(&h, args[13], "d", 3, 0, 0, "centre")) == NULL ||
        (terminal = rlmpc_take_exact(&h, args[15], "d", m, 0, 0, "terminal_offsets")) == NULL ||
        (errors = rlmpc_take_exact(&h, args[18], "d", steps + 1, 3, 1, "errors")) == NULL ||
        (slips = rlmpc_take_exact(&h, args[19], "d", steps, 2, 1, "slips")) == NULL ||
        (gauges = rlmpc_take_exact(&h, args[20], "d", steps, 0, 1, "gauges")) == NULL ||
        (counts = rlmpc_take_exact(&h, args[21], "q", 6, 0, 1, "counts")) == NULL ||
        (sums = rlmpc_take_exact(&h, args[22], "d", 3, 0, 1, "sums")) == NULL)
        goto fail;
    if (!rlmpc_finite_entries(pose, -1, "pose") || !rlmpc_finite_entries(refs, -1, "references") ||
        !rlmpc_finite_entries(corners, -1, "corners") || !rlmpc_finite_entries(robot, -1, "robot") ||
        !rlmpc_finite_entries(bounds, -1, "bounds") || !rlmpc_finite_entries(weights, -1, "weights") ||
        !rlmpc_finite_entries(centre, -1, "centre") ||
        !rlmpc_finite_entries(normals, -1, "terminal_normals") ||
        !rlmpc_finite_entries(terminal, -1, "terminal_offsets") ||
        !rlmpc_finite_entries(options, -1, "options") ||
        !rlmpc_finite_entries(errors, 3, "errors' first row, e(0),"))
        goto fail;
    rb = (const double *)robot->buf;
    if (!(rb[0] > 0.0 && rb[1] > 0.0 && rb[2] > 0.0)) {
        char message[160];
        snprintf(message, sizeof(message), "robot [r, h, Ts] must be positive, got [%g, %g, "
                 "%g]", rb[0], rb[1], rb[2]);
        PyErr_SetString(PyExc_ValueError, message);
        goto fail;
    }
    for (k = 0; k < steps; ++k) {
        const int c = ((const int *)choices->buf)[k];
        if (c < RLMPC_SLIP_SEARCH || c >= RLMPC_SLIP_CORNERS) {
            PyErr_Format(PyExc_ValueError, "choices[%lld] must be a corner 0 to 3, -1 "
                         "(greedy) or -2 (the worst option), got %d", k, c);
            goto fail;
        }
        if (c == RLMPC_SLIP_SEARCH && options->shape[1] < 1) {
            PyErr_Format(PyExc_ValueError, "choices[%lld] is -2 (the worst option) but "
                         "options holds no candidates (n = 0); pass steps x n x 2 with n >= 1",
                         k);
            goto fail;
        }
    }
    if (rlmpc_check_no_aliasing(&h, "run_slip's written arrays (errors, slips, gauges, "
                                "counts, sums)") < 0)
        goto fail;
    if (rlmpc_gauge_table_from(&table, points, offsets, neighbours, seeds, extras) < 0)
        goto fail;
    if (table.dim != 3) {
        PyErr_SetString(PyExc_ValueError, "the gauge table must be of 3 coordinates");
        goto fail;
    }
    b = (const double *)bounds->buf;
    wt = (const double *)weights->buf;
    p.robot.wheel_radius = rb[0];
    p.robot.track_width = rb[1];
    p.robot.ts = rb[2];
    p.references = (const double *)refs->buf;
    p.corners = (const double *)corners->buf;
    p.choices = (const int *)choices->buf;
    p.options = (const double *)options->buf;
    p.option_count = (int)options->shape[1];
    p.gauge = &table;
    p.centre = (const double *)centre->buf;
    for (i = 0; i < 3; ++i) p.error_limit[i] = b[i];
    for (i = 0; i < 2; ++i) {
        p.wheel_low[i] = b[3 + i];
        p.wheel_high[i] = b[5 + i];
    }
    memcpy(p.q, wt, 9 * sizeof(double));
    memcpy(p.r, wt + 9, 4 * sizeof(double));
    p.terminal_rows = (int)m;
    p.terminal_normals = (const double *)normals->buf;
    p.terminal_offsets = (const double *)terminal->buf;
    p.exit_tolerance = 1e-9;
    memset(&tally, 0, sizeof(tally));
    sum_of = (double *)sums->buf;
    count_of = (long long *)counts->buf;
    tally.max_gauge = sum_of[0];
    {
        double *e = (double *)errors->buf, *s = (double *)slips->buf, *g = (double *)gauges->buf;
        const double *q0 = (const double *)pose->buf;
        Py_BEGIN_ALLOW_THREADS
        code = rlmpc_slip_run(ws, &p, q0, steps, e, s, g, &tally, seconds);
        Py_END_ALLOW_THREADS
    }
    count_of[0] += tally.steps;
    count_of[1] += tally.exits;
    count_of[2] += tally.violations;
    count_of[3] += tally.qp_failures;
    count_of[4] += tally.fallbacks;
    count_of[5] += tally.terminal_exits;
    sum_of[0] = tally.max_gauge;
    sum_of[1] += tally.cost;
    sum_of[2] += tally.step_seconds;
    rlmpc_release_held(&h);
    return PyLong_FromLong(code);
fail:
    rlmpc_release_held(&h);
    return NULL;
}
