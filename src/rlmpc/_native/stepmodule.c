/*
 * rlmpc._native.step: the C controller step (controller/rlmpc.c) as a Python object.
 *
 *   Controller(spec) builds a controller from a dict of the designed controller's arrays
 *   (written by rlmpc.control.native.controller_spec; every length is checked here, so a
 *   malformed spec is a ValueError, never a read out of bounds). The object keeps a
 *   reference to every array it reads, and owns its state and DAQP's arrays.
 *   reset(e0, previous, start) -> int code; step(e, out) -> (code, status, source,
 *   iterations, solve_time, saturated, recovered) with the step's outputs written into out;
 *   nominal(), previous(), plan() read the state; sample is the next step's sample.
 *   run_linear(...) runs a closed loop on the linear plant e+ = [A B] [e; w] + offset(k)
 *   (rlmpc.model.plant.LinearPlant) in C, recording every step (rlmpc.studies.simulation).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>
#include <time.h>

#include "controller/rlmpc.h"

typedef struct {
    rlmpc_qp_data qp[4];          /* planner QP, planner relaxed, outside QP, outside relaxed */
    rlmpc_window_source source[4]; /* theirs, along a trajectory */
    rlmpc_controller_data data;
    rlmpc_qp_storage storage[4];
} Design;

typedef struct {
    PyObject_HEAD
    Design *design;
    rlmpc_workspace ws;
    PyObject *kept;   /* list: every array the design points into */
    void *memory;     /* the QPs' real and integer arrays, one block */
} Controller;

/* ---- reading the spec --------------------------------------------------------------------- */

static int get_int(PyObject *spec, const char *key, int *out) {
    PyObject *v = PyDict_GetItemString(spec, key);
    long value;
    if (v == NULL) {
        PyErr_Format(PyExc_ValueError, "controller spec lacks '%s'", key);
        return -1;
    }
    value = PyLong_AsLong(v);
    if (value == -1 && PyErr_Occurred()) return -1;
    if (value < 0 || value > 100000000L) {
        PyErr_Format(PyExc_ValueError, "controller spec '%s' = %ld is out of range", key, value);
        return -1;
    }
    *out = (int)value;
    return 0;
}

static int get_real(PyObject *spec, const char *key, double *out) {
    PyObject *v = PyDict_GetItemString(spec, key);
    if (v == NULL) {
        PyErr_Format(PyExc_ValueError, "controller spec lacks '%s'", key);
        return -1;
    }
    *out = PyFloat_AsDouble(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

/* A float64 array of exactly `length` entries (C-contiguous), kept alive by `kept`. */
static const double *get_array(PyObject *spec, const char *key, Py_ssize_t length,
                               PyObject *kept) {
    PyObject *v = PyDict_GetItemString(spec, key);
    Py_buffer view;
    const double *data;
    if (v == NULL) {
        PyErr_Format(PyExc_ValueError, "controller spec lacks '%s'", key);
        return NULL;
    }
    if (PyObject_GetBuffer(v, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (view.itemsize != 8 || view.format == NULL || strcmp(view.format, "d") != 0 ||
        view.len != length * 8) {
        PyErr_Format(PyExc_ValueError, "controller spec '%s' must be %zd float64 entries, "
                     "got %zd bytes", key, length, view.len);
        PyBuffer_Release(&view);
        return NULL;
    }
    data = (const double *)view.buf;
    /* The list holds the exporter; numpy arrays do not move their data while referenced. */
    if (PyList_Append(kept, v) < 0) data = NULL;
    PyBuffer_Release(&view);
    return data;
}

/* A trajectory QP's per-sample data (rlmpc.control.qp.WindowSource). */
static int read_source(PyObject *spec, rlmpc_qp_data *qp, rlmpc_window_source *w,
                       PyObject *kept) {
    const Py_ssize_t n = RLMPC_STATES, m = RLMPC_INPUTS, size = qp->size;
    Py_ssize_t samples, horizon;
    int has_steps, has_states;
    if (get_int(spec, "samples", &w->samples) || get_int(spec, "horizon", &w->horizon) ||
        get_int(spec, "has_steps", &has_steps) || get_int(spec, "has_states", &has_states) ||
        get_int(spec, "first_rows", &w->first_rows))
        return -1;
    samples = w->samples, horizon = w->horizon;
    if (horizon < 1 || samples < qp->windows + horizon - 1 ||
        qp->rows != horizon * (m + (has_states ? n : 0) + (has_steps ? m : 0)) + w->first_rows ||
        (qp->params == RLMPC_STATES) == (has_steps != 0)) {
        PyErr_SetString(PyExc_ValueError, "the window source's sizes do not agree");
        return -1;
    }
    w->a = get_array(spec, "a", samples * n * n, kept);
    w->b = w->a ? get_array(spec, "b", samples * n * m, kept) : NULL;
    w->input_lower = w->b ? get_array(spec, "input_lower", samples * m, kept) : NULL;
    w->input_upper = w->input_lower ? get_array(spec, "input_upper", samples * m, kept) : NULL;
    w->input_map = w->input_upper ? get_array(spec, "input_map", horizon * m * size, kept)
        : NULL;
    w->q = w->input_map ? get_array(spec, "q", n * n, kept) : NULL;
    w->p = w->q ? get_array(spec, "p", n * n, kept) : NULL;
    w->input_cost = w->p ? get_array(spec, "input_cost", size * size, kept) : NULL;
    if (w->input_cost == NULL) return -1;
    if (has_steps) {
        w->jumps = get_array(spec, "jumps", samples * m, kept);
        w->step_lower = w->jumps ? get_array(spec, "step_lower", horizon * m, kept) : NULL;
        w->step_upper = w->step_lower ? get_array(spec, "step_upper", horizon * m, kept) : NULL;
        if (w->step_upper == NULL) return -1;
    }
    if (has_states) {
        w->state_lower = get_array(spec, "state_lower", n, kept);
        w->state_upper = w->state_lower ? get_array(spec, "state_upper", n, kept) : NULL;
        if (w->state_upper == NULL) return -1;
    }
    if (w->first_rows > 0) {
        const Py_ssize_t rows = w->first_rows;
        w->first_normals = get_array(spec, "first_normals", rows * n, kept);
        w->first_lower = w->first_normals ? get_array(spec, "first_lower", rows, kept) : NULL;
        w->first_upper = w->first_lower ? get_array(spec, "first_upper", rows, kept) : NULL;
        if (w->first_upper == NULL) return -1;
    }
    qp->source = w;
    return 0;
}

static int read_qp(PyObject *spec, rlmpc_qp_data *qp, rlmpc_window_source *source,
                   PyObject *kept) {
    double tol;
    Py_ssize_t w, n, m, p, moving;
    PyObject *window_source;
    if (get_int(spec, "size", &qp->size) || get_int(spec, "rows", &qp->rows) ||
        get_int(spec, "params", &qp->params) || get_int(spec, "windows", &qp->windows) ||
        get_int(spec, "iter_limit", &qp->iter_limit) || get_real(spec, "primal_tol", &tol))
        return -1;
    if (qp->size < 1 || qp->size > RLMPC_MAX_SIZE || qp->rows < 1 || qp->windows < 1 ||
        (qp->params != RLMPC_STATES && qp->params != RLMPC_STATES + RLMPC_INPUTS)) {
        PyErr_Format(PyExc_ValueError, "QP of %d variables, %d rows, %d parameters, %d "
                     "windows is not supported", qp->size, qp->rows, qp->params, qp->windows);
        return -1;
    }
    qp->primal_tol = tol;
    window_source = PyDict_GetItemString(spec, "source");
    if (window_source != NULL && window_source != Py_None) {
        if (!PyDict_Check(window_source)) {
            PyErr_SetString(PyExc_ValueError, "a QP's source must be a dict");
            return -1;
        }
        return read_source(window_source, qp, source, kept);
    }
    w = qp->windows, n = qp->size, m = qp->rows, p = qp->params, moving = n + 2 * m;
    qp->hessian = get_array(spec, "hessian", w * n * n, kept);
    qp->constraints = qp->hessian ? get_array(spec, "constraints", w * m * n, kept) : NULL;
    qp->lower0 = qp->constraints ? get_array(spec, "lower0", m, kept) : NULL;
    qp->upper0 = qp->lower0 ? get_array(spec, "upper0", m, kept) : NULL;
    qp->moving_map_t = qp->upper0 ? get_array(spec, "moving_map_t", w * p * moving, kept) : NULL;
    qp->moving_base = qp->moving_map_t ? get_array(spec, "moving_base", w * moving, kept) : NULL;
    qp->check_map_t = qp->moving_base
        ? get_array(spec, "check_map_t", w * (n + p) * 2 * m, kept) : NULL;
    qp->check_base = qp->check_map_t ? get_array(spec, "check_base", w * 2 * m, kept) : NULL;
    qp->slack = qp->check_base ? get_array(spec, "slack", w, kept) : NULL;
    return qp->slack == NULL ? -1 : 0;
}

/* A follower: its QP (and relaxed QP) and its arrays; `windows` rows of emergency boxes. */
static int read_follower(PyObject *spec, rlmpc_follower_data *f, rlmpc_qp_data *qps,
                         rlmpc_window_source *sources, PyObject *kept) {
    PyObject *qp = PyDict_GetItemString(spec, "qp");
    PyObject *relaxed = PyDict_GetItemString(spec, "relaxed");
    Py_ssize_t size, windows;
    if (qp == NULL || !PyDict_Check(qp) || read_qp(qp, &qps[0], &sources[0], kept)) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "follower spec lacks 'qp'");
        return -1;
    }
    f->qp = &qps[0];
    f->relaxed = NULL;
    if (relaxed != NULL && relaxed != Py_None) {
        if (!PyDict_Check(relaxed) || read_qp(relaxed, &qps[1], &sources[1], kept)) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "bad relaxed QP spec");
            return -1;
        }
        if (qps[1].size != qps[0].size || qps[1].params != qps[0].params) {
            PyErr_SetString(PyExc_ValueError, "the relaxed QP differs in size or parameters");
            return -1;
        }
        f->relaxed = &qps[1];
    }
    size = qps[0].size, windows = qps[0].windows;
    f->gain = get_array(spec, "gain", RLMPC_INPUTS * RLMPC_STATES, kept);
    f->first = f->gain ? get_array(spec, "first", RLMPC_INPUTS * size, kept) : NULL;
    f->shift = f->first ? get_array(spec, "shift", size * size, kept) : NULL;
    f->emergency_lower = f->shift
        ? get_array(spec, "emergency_lower", windows * RLMPC_INPUTS, kept) : NULL;
    f->emergency_upper = f->emergency_lower
        ? get_array(spec, "emergency_upper", windows * RLMPC_INPUTS, kept) : NULL;
    return f->emergency_upper == NULL ? -1 : 0;
}

static int read_design(PyObject *spec, Design *d, PyObject *kept) {
    rlmpc_controller_data *c = &d->data;
    PyObject *planner = PyDict_GetItemString(spec, "planner");
    PyObject *outside = PyDict_GetItemString(spec, "outside");
    double lower, upper, step, tolerance, limit;
    Py_ssize_t at, size, plan_columns, input_columns;
    memset(d, 0, sizeof(*d));
    if (!PyDict_Check(spec)) {
        PyErr_SetString(PyExc_TypeError, "controller spec must be a dict");
        return -1;
    }
    if (get_int(spec, "robust", &c->robust) || get_int(spec, "time_varying", &c->time_varying) ||
        get_int(spec, "windows", &c->windows) ||
        get_int(spec, "steps_limited", &c->steps_limited) ||
        get_int(spec, "outputs", &c->outputs) || get_int(spec, "inner_count", &c->inner_count) ||
        get_int(spec, "gauge_count", &c->gauge_count) ||
        get_real(spec, "wheel_lower", &lower) || get_real(spec, "wheel_upper", &upper) ||
        get_real(spec, "wheel_step", &step) || get_real(spec, "guard_tolerance", &tolerance) ||
        get_real(spec, "gauge_limit", &limit))
        return -1;
    c->wheel_lower = lower, c->wheel_upper = upper, c->wheel_step = step;
    c->guard_tolerance = tolerance, c->gauge_limit = limit;
    if (planner == NULL || !PyDict_Check(planner) ||
        read_follower(planner, &c->planner, &d->qp[0], &d->source[0], kept)) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "spec lacks 'planner'");
        return -1;
    }
    if (outside != NULL && outside != Py_None) {
        if (!PyDict_Check(outside) ||
            read_follower(outside, &c->outside, &d->qp[2], &d->source[2], kept)) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "bad 'outside' spec");
            return -1;
        }
        if (d->qp[2].size != d->qp[0].size) {
            PyErr_SetString(PyExc_ValueError, "the outside QP differs in size");
            return -1;
        }
    }
    size = d->qp[0].size;
    if (c->windows < 1 || (c->time_varying && d->qp[0].windows != c->windows) ||
        c->outputs != (c->robust ? 3 * RLMPC_INPUTS + RLMPC_STATES : 2 * RLMPC_INPUTS) ||
        d->qp[0].params != (c->steps_limited ? RLMPC_STATES + RLMPC_INPUTS : RLMPC_STATES)) {
        PyErr_SetString(PyExc_ValueError, "the controller spec's dimensions do not agree");
        return -1;
    }
    at = c->time_varying ? c->windows : 1;
    plan_columns = size + (c->robust ? 2 * RLMPC_STATES : 0);
    input_columns = RLMPC_INPUTS + (c->robust ? 2 * RLMPC_STATES : 0);
    c->feedforward = get_array(spec, "feedforward", at * RLMPC_INPUTS, kept);
    if (c->feedforward == NULL) return -1;
    if (c->robust && c->time_varying) { /* the output maps are built at each sample */
        c->model_a = get_array(spec, "model_a", at * RLMPC_STATES * RLMPC_STATES, kept);
        c->model_b = c->model_a
            ? get_array(spec, "model_b", at * RLMPC_STATES * RLMPC_INPUTS, kept) : NULL;
        if (c->model_b == NULL) return -1;
    } else {
        c->input_map_t = get_array(spec, "input_map_t", input_columns * c->outputs, kept);
        c->plan_map_t = c->input_map_t
            ? get_array(spec, "plan_map_t", plan_columns * c->outputs, kept) : NULL;
        if (c->plan_map_t == NULL) return -1;
    }
    if (c->robust) {
        c->ref_map = get_array(spec, "ref_map_t",
                               (RLMPC_INPUTS + 2 * RLMPC_STATES) * RLMPC_INPUTS, kept);
        c->inner = c->ref_map ? get_array(spec, "inner", 3 * (Py_ssize_t)c->inner_count, kept)
            : NULL;
        c->gauge = c->inner ? get_array(spec, "gauge", 3 * (Py_ssize_t)c->gauge_count, kept)
            : NULL;
        if (c->gauge == NULL) return -1;
        if (PyDict_GetItemString(spec, "centre") != Py_None) {
            c->centre = get_array(spec, "centre", RLMPC_STATES, kept);
            if (c->centre == NULL) return -1;
        }
    }
    return 0;
}

/* ---- the object --------------------------------------------------------------------------- */

static size_t window_reals(const rlmpc_qp_data *q) {
    if (q->source == NULL) return 0;
    return (size_t)RLMPC_WINDOW_REALS(q->size, q->rows, q->params, q->source->horizon);
}

static void Controller_dealloc(Controller *self) {
    Py_XDECREF(self->kept);
    PyMem_Free(self->memory);
    PyMem_Free(self->design);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Controller_new(PyTypeObject *type, PyObject *args, PyObject *kwargs) {
    PyObject *spec;
    Controller *self;
    rlmpc_qp_storage *storage[4];
    size_t reals = 0, ints = 0, offset_reals = 0, offset_ints = 0;
    int i, code;
    (void)kwargs;
    if (!PyArg_ParseTuple(args, "O", &spec)) return NULL;
    self = (Controller *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    self->kept = PyList_New(0);
    self->design = PyMem_Calloc(1, sizeof(Design));
    if (self->kept == NULL || self->design == NULL) {
        Py_DECREF(self);
        return PyErr_NoMemory();
    }
    if (read_design(spec, self->design, self->kept) < 0) {
        Py_DECREF(self);
        return NULL;
    }
    for (i = 0; i < 4; ++i) {
        const rlmpc_qp_data *q = &self->design->qp[i];
        if (q->size == 0) continue;
        reals += (size_t)RLMPC_QP_REALS(q->size, q->rows) + window_reals(q);
        ints += (size_t)RLMPC_QP_INTS(q->size, q->rows);
    }
    self->memory = PyMem_Calloc(1, reals * sizeof(c_float) + ints * sizeof(int));
    if (self->memory == NULL) {
        Py_DECREF(self);
        return PyErr_NoMemory();
    }
    for (i = 0; i < 4; ++i) {
        const rlmpc_qp_data *q = &self->design->qp[i];
        storage[i] = &self->design->storage[i];
        if (q->size == 0) continue;
        storage[i]->reals = (c_float *)self->memory + offset_reals;
        storage[i]->ints = (int *)((c_float *)self->memory + reals) + offset_ints;
        offset_reals += (size_t)RLMPC_QP_REALS(q->size, q->rows);
        storage[i]->window = q->source != NULL ? (c_float *)self->memory + offset_reals : NULL;
        offset_reals += window_reals(q);
        offset_ints += (size_t)RLMPC_QP_INTS(q->size, q->rows);
    }
    code = rlmpc_init(&self->ws, &self->design->data, storage);
    if (code != RLMPC_OK) {
        Py_DECREF(self);
        PyErr_SetString(PyExc_ValueError, "DAQP could not set up the controller's QPs (the "
                        "Hessian must be positive definite)");
        return NULL;
    }
    return (PyObject *)self;
}

/* n doubles from a buffer (a contiguous float64 array of exactly n entries). */
static int read_vector(PyObject *obj, double *out, Py_ssize_t n, const char *name) {
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    if (view.itemsize != 8 || view.format == NULL || strcmp(view.format, "d") != 0 ||
        view.len != n * 8) {
        PyBuffer_Release(&view);
        PyErr_Format(PyExc_ValueError, "%s must be %zd float64 entries", name, n);
        return -1;
    }
    memcpy(out, view.buf, (size_t)n * 8);
    PyBuffer_Release(&view);
    return 0;
}

static PyObject *Controller_reset(Controller *self, PyObject *const *args, Py_ssize_t nargs) {
    double e0[RLMPC_STATES], previous[RLMPC_INPUTS];
    long start;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "reset(e0, previous or None, start)");
        return NULL;
    }
    if (read_vector(args[0], e0, RLMPC_STATES, "e0") < 0) return NULL;
    if (args[1] != Py_None && read_vector(args[1], previous, RLMPC_INPUTS, "previous") < 0)
        return NULL;
    start = PyLong_AsLong(args[2]);
    if (start == -1 && PyErr_Occurred()) return NULL;
    if (start < 0 || start > 2000000000L) return PyLong_FromLong(RLMPC_ERROR_SAMPLE);
    return PyLong_FromLong(rlmpc_reset(&self->ws, e0, args[1] == Py_None ? NULL : previous,
                                       (int)start));
}

static PyObject *Controller_step(Controller *self, PyObject *const *args, Py_ssize_t nargs) {
    double e[RLMPC_STATES];
    rlmpc_step_result result;
    Py_buffer out;
    int code;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step(e, out)");
        return NULL;
    }
    if (read_vector(args[0], e, RLMPC_STATES, "e") < 0) return NULL;
    if (PyObject_GetBuffer(args[1], &out, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) return NULL;
    if (out.len != (Py_ssize_t)self->design->data.outputs * 8) {
        PyBuffer_Release(&out);
        PyErr_Format(PyExc_ValueError, "out must hold %d float64 entries",
                     self->design->data.outputs);
        return NULL;
    }
    memset(&result, 0, sizeof(result));
    code = rlmpc_step(&self->ws, e, &result);
    if (code == RLMPC_OK)
        memcpy(out.buf, result.outputs, (size_t)self->design->data.outputs * 8);
    PyBuffer_Release(&out);
    return Py_BuildValue("(iiiidii)", code, result.status, result.source, result.iterations,
                         (double)result.solve_time, result.saturated, result.recovered);
}

/* A writable C-contiguous float64 (or int32, when integer) buffer of exactly n entries. */
static int writable(PyObject *obj, Py_buffer *view, Py_ssize_t n, int integer, const char *name) {
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return -1;
    if (view->len != n * (integer ? 4 : 8) || view->format == NULL ||
        strcmp(view->format, integer ? "i" : "d") != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s must be %zd %s entries", name, n,
                     integer ? "int32" : "float64");
        return -1;
    }
    return 0;
}

static double seconds_now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* run_linear(maps_t, offsets, steps, errors, nominal, outputs, codes, solve_time, step_time)
 *   maps_t: (1 or steps) x 5 x 3, the transposed [A(k) B(k)]; offsets: steps x 3;
 *   errors: (steps + 1) x 3 with errors[0] the measured e(0); nominal: (steps + 1) x 3
 *   (robust: e_bar; written from row 1); outputs: steps x outputs; codes: steps x 5 int32
 *   (status, source, iterations, saturated, recovered); solve_time, step_time: steps.
 * Returns (done, code): the steps completed and the code of the step that stopped the loop
 * (0 when all ran). Each step is timed around the step call alone. */
static PyObject *Controller_run_linear(Controller *self, PyObject *const *args,
                                       Py_ssize_t nargs) {
    Py_buffer maps, offsets, errors, nominal, outputs, codes, solve, wall;
    Py_ssize_t steps, k = 0;
    const int rows = self->design->data.outputs;
    int per_step, code = RLMPC_OK, i;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "run_linear(maps_t, offsets, steps, errors, nominal, "
                        "outputs, codes, solve_time, step_time)");
        return NULL;
    }
    steps = PyLong_AsSsize_t(args[2]);
    if (steps < 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "steps must be >= 0");
        return NULL;
    }
    if (PyObject_GetBuffer(args[0], &maps, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    per_step = maps.len == steps * 15 * 8 && steps > 1;
    if ((maps.len != 15 * 8 && !per_step) || strcmp(maps.format, "d") != 0) {
        PyBuffer_Release(&maps);
        PyErr_SetString(PyExc_ValueError, "maps_t must be 15 or steps x 15 float64 entries");
        return NULL;
    }
    if (PyObject_GetBuffer(args[1], &offsets, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&maps);
        return NULL;
    }
    if (offsets.len != steps * 3 * 8 || strcmp(offsets.format, "d") != 0) {
        PyBuffer_Release(&maps);
        PyBuffer_Release(&offsets);
        PyErr_SetString(PyExc_ValueError, "offsets must be steps x 3 float64 entries");
        return NULL;
    }
    if (writable(args[3], &errors, (steps + 1) * 3, 0, "errors") < 0) goto fail2;
    if (writable(args[4], &nominal, (steps + 1) * 3, 0, "nominal") < 0) goto fail3;
    if (writable(args[5], &outputs, steps * rows, 0, "outputs") < 0) goto fail4;
    if (writable(args[6], &codes, steps * 5, 1, "codes") < 0) goto fail5;
    if (writable(args[7], &solve, steps, 0, "solve_time") < 0) goto fail6;
    if (writable(args[8], &wall, steps, 0, "step_time") < 0) goto fail7;
    {
        double *e = (double *)errors.buf, *e_bar = (double *)nominal.buf;
        double *out = (double *)outputs.buf, *solve_time = (double *)solve.buf;
        double *step_time = (double *)wall.buf;
        int *code_of = (int *)codes.buf;
        const double *map_of = (const double *)maps.buf, *offset_of = (const double *)offsets.buf;
        rlmpc_step_result result;
        Py_BEGIN_ALLOW_THREADS
        for (k = 0; k < steps; ++k) {
            const double *map_t = map_of + (per_step ? k * 15 : 0), *offset = offset_of + k * 3;
            const double *now = e + k * 3;
            double *next = e + (k + 1) * 3, start;
            memset(&result, 0, sizeof(result));
            start = seconds_now();
            code = rlmpc_step(&self->ws, now, &result);
            step_time[k] = seconds_now() - start;
            if (code != RLMPC_OK) break;
            for (i = 0; i < rows; ++i) out[k * rows + i] = result.outputs[i];
            code_of[k * 5] = result.status;
            code_of[k * 5 + 1] = result.source;
            code_of[k * 5 + 2] = result.iterations;
            code_of[k * 5 + 3] = result.saturated;
            code_of[k * 5 + 4] = result.recovered;
            solve_time[k] = result.solve_time;
            /* e+ = offset + [A B] [e; w], column by column as rlmpc.affine */
            for (i = 0; i < 3; ++i) next[i] = offset[i];
            for (i = 0; i < 5; ++i) {
                const double x = i < 3 ? now[i] : result.outputs[i - 3];
                next[0] += map_t[i * 3] * x;
                next[1] += map_t[i * 3 + 1] * x;
                next[2] += map_t[i * 3 + 2] * x;
            }
            for (i = 0; i < 3; ++i) e_bar[(k + 1) * 3 + i] = self->ws.nominal[i];
        }
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&wall);
fail7:
    PyBuffer_Release(&solve);
fail6:
    PyBuffer_Release(&codes);
fail5:
    PyBuffer_Release(&outputs);
fail4:
    PyBuffer_Release(&nominal);
fail3:
    PyBuffer_Release(&errors);
fail2:
    PyBuffer_Release(&maps);
    PyBuffer_Release(&offsets);
    if (PyErr_Occurred()) return NULL;
    return Py_BuildValue("(ni)", k, code);
}

static PyObject *vector_tuple(const double *v, int n) {
    PyObject *t = PyTuple_New(n);
    int i;
    if (t == NULL) return NULL;
    for (i = 0; i < n; ++i) PyTuple_SET_ITEM(t, i, PyFloat_FromDouble(v[i]));
    return t;
}

static PyObject *Controller_nominal(Controller *self, PyObject *unused) {
    (void)unused;
    return vector_tuple(self->ws.nominal, RLMPC_STATES);
}

static PyObject *Controller_previous(Controller *self, PyObject *unused) {
    (void)unused;
    return vector_tuple(self->ws.previous, RLMPC_INPUTS);
}

static PyObject *Controller_plan(Controller *self, PyObject *unused) {
    (void)unused;
    if (!self->ws.planner.has_plan) Py_RETURN_NONE;
    return vector_tuple(self->ws.planner.plan, self->design->qp[0].size);
}

static PyObject *Controller_sample(Controller *self, void *closure) {
    (void)closure;
    return PyLong_FromLong(self->ws.sample);
}

static PyMethodDef Controller_methods[] = {
    {"reset", (PyCFunction)(void (*)(void))Controller_reset, METH_FASTCALL,
     "reset(e0, previous or None, start) -> int code (0: ready)"},
    {"step", (PyCFunction)(void (*)(void))Controller_step, METH_FASTCALL,
     "step(e, out) -> (code, status, source, iterations, solve_time, saturated, recovered)"},
    {"run_linear", (PyCFunction)(void (*)(void))Controller_run_linear, METH_FASTCALL,
     "run_linear(maps_t, offsets, steps, errors, nominal, outputs, codes, solve_time, "
     "step_time) -> (steps done, code)"},
    {"nominal", (PyCFunction)Controller_nominal, METH_NOARGS, "e_bar as a tuple"},
    {"previous", (PyCFunction)Controller_previous, METH_NOARGS, "the last command (rad/s)"},
    {"plan", (PyCFunction)Controller_plan, METH_NOARGS, "the plan applied last, or None"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Controller_getset[] = {
    {"sample", (getter)Controller_sample, NULL, "the sample the next step is for", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject ControllerType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "rlmpc._native.step.Controller",
    .tp_basicsize = sizeof(Controller),
    .tp_dealloc = (destructor)Controller_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The C controller step over a designed controller's arrays.",
    .tp_methods = Controller_methods,
    .tp_getset = Controller_getset,
    .tp_new = Controller_new,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "step", "The whole controller step in one C call.", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_step(void) {
    PyObject *m;
    if (PyType_Ready(&ControllerType) < 0) return NULL;
    m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&ControllerType);
    if (PyModule_AddObject(m, "Controller", (PyObject *)&ControllerType) < 0) {
        Py_DECREF(&ControllerType);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddStringConstant(m, "DAQP_VERSION", RLMPC_DAQP_VERSION) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
