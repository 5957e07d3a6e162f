/*
 * rlmpc._native.funnel: attacks on a slip certificate's funnel in C (funnel_run.h), for
 * rlmpc.studies.slip_attack.
 *
 *   attack(pose, references, steps, corners, choices, options, robot, limits, gain,
 *          feedforward, nominal_inputs, nominal, tube_centres, set_of, set_offsets,
 *          directions, set_centres, climbed_set, points, offsets, neighbours, seeds, extras,
 *          errors, slips, gauges, counts, sums) -> None
 *
 * Buffers (float64 unless said, C-contiguous, exactly these counts): pose 3; references
 * (steps + 1) x 3; steps an int in [0, 10^8]; corners 4 x 2; choices steps int32 (a corner
 * 0-3, -1 greedy, -2 the best option); options steps x n x 2 (n >= 1 if a choice is -2);
 * robot [r, h, Ts] > 0; limits [error limit 3, wheel limit]; gain 2 x 3; feedforward,
 * nominal_inputs steps x 2; nominal steps x 3; tube_centres (steps + 1) x 3; set_of
 * steps + 1 int64 in [0, sets); set_offsets sets + 1 int64 from 0 to the directions' rows,
 * not going back; directions m x 3; set_centres sets x 3; climbed_set -1 or the set whose
 * gauge climbs the table (points .. extras, gauge_binding.h, of 3 coordinates); written: errors (steps + 1) x 3
 * (row 0 read, e(0)), slips steps x 2, gauges steps, counts 3 int64 [steps, exits,
 * violations] added to, sums [max gauge] raised. Every input finite; a bad argument is a
 * TypeError or ValueError naming it, nothing run.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdio.h>
#include <string.h>

#include "loop/buffers.h"
#include "loop/gauge_binding.h"
#include "loop/funnel_run.h"

#define MAX_FUNNEL_STEPS 100000000LL
#define FUNNEL_ARGS 28

static int indices_within(const Py_buffer *view, long long limit, const char *name) {
    const long long *x = (const long long *)view->buf;
    Py_ssize_t i;
    for (i = 0; i < view->len / 8; ++i)
        if (x[i] < 0 || x[i] >= limit) {
            PyErr_Format(PyExc_ValueError, "%s[%zd] must be 0 to %lld, got %lld", name, i,
                         limit - 1, x[i]);
            return 0;
        }
    return 1;
}

static PyObject *attack(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    rlmpc_held h;
    Py_buffer *pose, *refs, *corners, *choices, *options, *robot, *limits, *gain, *ff, *ubar,
        *ebar, *centres, *set_of, *offsets, *directions, *set_centres, *errors, *slips,
        *gauges, *counts, *sums, *points, *table_offsets, *neighbours, *seeds, *extras;
    rlmpc_gauge_table table;
    rlmpc_funnel_problem p;
    rlmpc_funnel_counts tally;
    long long steps, sets, rows, k, climbed;
    const double *rb, *lim;
    const long long *o;
    int i, searched = 0;
    (void)module;
    h.held = 0;
    if (nargs != FUNNEL_ARGS) {
        PyErr_SetString(PyExc_TypeError, "attack(pose, references, steps, corners, choices, "
                        "options, robot, limits, gain, feedforward, nominal_inputs, nominal, "
                        "tube_centres, set_of, set_offsets, directions, set_centres, "
                        "climbed_set, points, offsets, neighbours, seeds, extras, errors, "
                        "slips, gauges, counts, sums)");
        return NULL;
    }
    steps = PyLong_AsLongLong(args[2]);
    if (steps == -1 && PyErr_Occurred()) return NULL;
    if (steps < 0 || steps > MAX_FUNNEL_STEPS) {
        PyErr_Format(PyExc_ValueError, "steps must be 0 to %lld, got %lld", MAX_FUNNEL_STEPS,
                     steps);
        return NULL;
    }
    if ((pose = rlmpc_take_exact(&h, args[0], "d", 3, 0, 0, "pose")) == NULL ||
        (refs = rlmpc_take_exact(&h, args[1], "d", steps + 1, 3, 0, "references")) == NULL ||
        (corners = rlmpc_take_exact(&h, args[3], "d", 4, 2, 0, "corners")) == NULL ||
        (choices = rlmpc_take_exact(&h, args[4], "i", steps, 0, 0, "choices")) == NULL ||
        (options = rlmpc_take_any(&h, args[5], "d", 3, "options")) == NULL ||
        (robot = rlmpc_take_exact(&h, args[6], "d", 3, 0, 0, "robot")) == NULL ||
        (limits = rlmpc_take_exact(&h, args[7], "d", 4, 0, 0, "limits")) == NULL ||
        (gain = rlmpc_take_exact(&h, args[8], "d", 2, 3, 0, "gain")) == NULL ||
        (ff = rlmpc_take_exact(&h, args[9], "d", steps, 2, 0, "feedforward")) == NULL ||
        (ubar = rlmpc_take_exact(&h, args[10], "d", steps, 2, 0, "nominal_inputs")) == NULL ||
        (ebar = rlmpc_take_exact(&h, args[11], "d", steps, 3, 0, "nominal")) == NULL ||
        (centres = rlmpc_take_exact(&h, args[12], "d", steps + 1, 3, 0, "tube_centres")) == NULL ||
        (set_of = rlmpc_take_exact(&h, args[13], "q", steps + 1, 0, 0, "set_of")) == NULL ||
        (offsets = rlmpc_take_any(&h, args[14], "q", 1, "set_offsets")) == NULL ||
        (directions = rlmpc_take_any(&h, args[15], "d", 2, "directions")) == NULL)
        goto fail;
    sets = offsets->shape[0] - 1;
    rows = directions->shape[0];
    if (sets < 1 || directions->shape[1] != 3 || options->shape[0] != steps ||
        options->shape[2] != 2 || options->shape[1] > 1000000) {
        PyErr_Format(PyExc_ValueError, "set_offsets must hold sets + 1 >= 2 entries, "
                     "directions rows of 3 and options steps x n x 2 (n up to 10^6); got "
                     "%zd, %zd x %zd, %zd x %zd x %zd", offsets->shape[0], rows,
                     directions->shape[1], options->shape[0], options->shape[1],
                     options->shape[2]);
        goto fail;
    }
    climbed = PyLong_AsLongLong(args[17]);
    if (climbed == -1 && PyErr_Occurred()) goto fail;
    if (climbed < -1 || climbed >= sets) {
        PyErr_Format(PyExc_ValueError, "climbed_set must be -1 or a set 0 to %lld, got %lld",
                     sets - 1, climbed);
        goto fail;
    }
    if ((set_centres = rlmpc_take_exact(&h, args[16], "d", sets, 3, 0, "set_centres")) == NULL ||
        (points = rlmpc_take_any(&h, args[18], "d", 2, "points")) == NULL ||
        (table_offsets = rlmpc_take_any(&h, args[19], "q", 1, "offsets")) == NULL ||
        (neighbours = rlmpc_take_any(&h, args[20], "q", 1, "neighbours")) == NULL ||
        (seeds = rlmpc_take_any(&h, args[21], "q", 1, "seeds")) == NULL ||
        (extras = rlmpc_take_any(&h, args[22], "q", 1, "extras")) == NULL ||
        (errors = rlmpc_take_exact(&h, args[23], "d", steps + 1, 3, 1, "errors")) == NULL ||
        (slips = rlmpc_take_exact(&h, args[24], "d", steps, 2, 1, "slips")) == NULL ||
        (gauges = rlmpc_take_exact(&h, args[25], "d", steps, 0, 1, "gauges")) == NULL ||
        (counts = rlmpc_take_exact(&h, args[26], "q", 3, 0, 1, "counts")) == NULL ||
        (sums = rlmpc_take_exact(&h, args[27], "d", 1, 0, 1, "sums")) == NULL)
        goto fail;
    if (rlmpc_gauge_table_from(&table, points, table_offsets, neighbours, seeds, extras) < 0)
        goto fail;
    if (table.dim != 3) {
        PyErr_SetString(PyExc_ValueError, "the gauge table must be of 3 coordinates");
        goto fail;
    }
    o = (const long long *)offsets->buf;
    if (o[0] != 0 || o[sets] != rows) {
        PyErr_Format(PyExc_ValueError, "set_offsets must run from 0 to the %lld directions, "
                     "got %lld to %lld", rows, o[0], o[sets]);
        goto fail;
    }
    for (k = 0; k < sets; ++k)
        if (o[k + 1] < o[k]) {
            PyErr_Format(PyExc_ValueError, "set_offsets must not decrease (entry %lld)", k + 1);
            goto fail;
        }
    if (!indices_within(set_of, sets, "set_of")) goto fail;
    for (k = 0; k < steps; ++k) {
        const int c = ((const int *)choices->buf)[k];
        if (c < RLMPC_FUNNEL_SEARCH || c > 3) {
            PyErr_Format(PyExc_ValueError, "choices[%lld] must be a corner 0 to 3, -1 (greedy) "
                         "or -2 (search), got %d", k, c);
            goto fail;
        }
        searched |= c == RLMPC_FUNNEL_SEARCH;
    }
    if (searched && options->shape[1] < 1) {
        PyErr_SetString(PyExc_ValueError, "a search sample needs at least one option");
        goto fail;
    }
    if (!rlmpc_finite_entries(pose, -1, "pose") || !rlmpc_finite_entries(refs, -1, "references") ||
        !rlmpc_finite_entries(corners, -1, "corners") ||
        !rlmpc_finite_entries(options, -1, "options") ||
        !rlmpc_finite_entries(robot, -1, "robot") || !rlmpc_finite_entries(limits, -1, "limits") ||
        !rlmpc_finite_entries(gain, -1, "gain") || !rlmpc_finite_entries(ff, -1, "feedforward") ||
        !rlmpc_finite_entries(ubar, -1, "nominal_inputs") ||
        !rlmpc_finite_entries(ebar, -1, "nominal") ||
        !rlmpc_finite_entries(centres, -1, "tube_centres") ||
        !rlmpc_finite_entries(directions, -1, "directions") ||
        !rlmpc_finite_entries(set_centres, -1, "set_centres") ||
        !rlmpc_finite_entries(errors, 3, "errors' first row, e(0),"))
        goto fail;
    rb = (const double *)robot->buf;
    if (!(rb[0] > 0.0 && rb[1] > 0.0 && rb[2] > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "robot [r, h, Ts] must be positive");
        goto fail;
    }
    if (rlmpc_check_no_aliasing(&h, "attack's written arrays (errors, slips, gauges, counts, "
                                "sums)") < 0)
        goto fail;
    lim = (const double *)limits->buf;
    p.robot.wheel_radius = rb[0];
    p.robot.track_width = rb[1];
    p.robot.ts = rb[2];
    p.references = (const double *)refs->buf;
    p.corners = (const double *)corners->buf;
    p.choices = (const int *)choices->buf;
    p.option_count = (int)options->shape[1];
    p.options = (const double *)options->buf;
    for (i = 0; i < 3; ++i) p.error_limit[i] = lim[i];
    p.wheel_limit = lim[3];
    memcpy(p.gain, gain->buf, 6 * sizeof(double));
    p.feedforward = (const double *)ff->buf;
    p.nominal_inputs = (const double *)ubar->buf;
    p.nominal = (const double *)ebar->buf;
    p.tube_centres = (const double *)centres->buf;
    p.set_of = (const long long *)set_of->buf;
    p.set_offsets = o;
    p.directions = (const double *)directions->buf;
    p.set_centres = (const double *)set_centres->buf;
    p.climbed_set = climbed;
    p.table = &table;
    p.exit_tolerance = 1e-9;
    memset(&tally, 0, sizeof(tally));
    tally.max_gauge = ((double *)sums->buf)[0];
    {
        double *e = (double *)errors->buf, *s = (double *)slips->buf, *g = (double *)gauges->buf;
        const double *q0 = (const double *)pose->buf;
        Py_BEGIN_ALLOW_THREADS
        rlmpc_funnel_run(&p, q0, steps, e, s, g, &tally);
        Py_END_ALLOW_THREADS
    }
    ((long long *)counts->buf)[0] += tally.steps;
    ((long long *)counts->buf)[1] += tally.exits;
    ((long long *)counts->buf)[2] += tally.violations;
    ((double *)sums->buf)[0] = tally.max_gauge;
    rlmpc_release_held(&h);
    Py_RETURN_NONE;
fail:
    rlmpc_release_held(&h);
    return NULL;
}

static PyMethodDef methods[] = {
    {"attack", (PyCFunction)(void (*)(void))attack, METH_FASTCALL,
     "attack(...): runs on the exact robot under a slip certificate's law, adversarial slip "
     "(loop/funnel_run.h)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "rlmpc._native.funnel",
    "Attacks on a slip certificate's funnel in C.", -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_funnel(void) { return PyModule_Create(&module); }
