/*
 * rlmpc._native.step: the C controller step (controller/rlmpc.c) as a Python object.
 *
 *   Controller(spec) builds a controller from a dict of the designed controller's arrays
 *   (written by rlmpc.control.native.controller_spec; every length is checked here, so a
 *   malformed spec is a ValueError, never a read out of bounds). The object copies every
 *   array it reads (so a caller that resizes or frees one cannot pull memory from under the
 *   step), and owns its state and DAQP's arrays.
 *   reset(e0, previous, start) -> int code; step(e, out) -> (code, status, source,
 *   iterations, solve_time, saturated, recovered) with the step's outputs written into out;
 *   nominal(), previous(), plan() read the state; sample is the next step's sample.
 *   run_linear(...) runs a closed loop on the linear plant e+ = [A B] [e; w] + offset(k)
 *   (rlmpc.model.plant.LinearPlant) in C, recording every step (rlmpc.studies.simulation).
 *
 * Sizes: every count read from Python is checked against a limit before it is multiplied
 * (SPEC_MAX_COUNT, SPEC_MAX_ROWS, MAX_RUN_STEPS), and a buffer's length is compared with
 * a count by division (holds), so no product can overflow; every buffer is checked for its
 * dtype (float64 "d" or int32 "i"), C-contiguity, writability where written, and length.
 * While run_linear runs without the GIL the object is busy: another thread's reset, step or
 * run_linear on it is a RuntimeError, not a data race.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <limits.h>
#include <string.h>
#include <time.h>

#include "controller/rlmpc.h"

#define SPEC_MAX_COUNT 100000000L /* any count of a spec: windows, samples, horizon, rows */
#define SPEC_MAX_ROWS 1000000     /* constraint rows of one QP (DAQP indexes them by int) */
#define MAX_RUN_STEPS 100000000   /* steps of one run_linear call */

/* The blocks the object copied the spec's arrays into, freed with it. */
typedef struct {
    void **blocks;
    Py_ssize_t count, capacity;
} Kept;

static void kept_free(Kept *k) {
    Py_ssize_t i;
    for (i = 0; i < k->count; ++i) PyMem_Free(k->blocks[i]);
    PyMem_Free(k->blocks);
    k->blocks = NULL;
    k->count = k->capacity = 0;
}

/* A new block of `bytes` (at least 1), owned by k; NULL with MemoryError set. */
static void *kept_add(Kept *k, size_t bytes) {
    void *block;
    if (k->count == k->capacity) {
        const Py_ssize_t capacity = k->capacity ? 2 * k->capacity : 64;
        void **grown = PyMem_Realloc(k->blocks, (size_t)capacity * sizeof(void *));
        if (grown == NULL) {
            PyErr_NoMemory();
            return NULL;
        }
        k->blocks = grown;
        k->capacity = capacity;
    }
    block = PyMem_Malloc(bytes ? bytes : 1);
    if (block == NULL) {
        PyErr_NoMemory();
        return NULL;
    }
    k->blocks[k->count++] = block;
    return block;
}

/* Whether `view` holds exactly count x per entries of `itemsize` bytes; by division, so a
   huge or negative count cannot wrap around (count, per >= 0). */
static int holds(const Py_buffer *view, Py_ssize_t count, Py_ssize_t per, Py_ssize_t itemsize) {
    if (count < 0 || per < 0) return 0;
    if (count == 0 || per == 0) return view->len == 0;
    if (per > PY_SSIZE_T_MAX / itemsize || count > PY_SSIZE_T_MAX / (per * itemsize)) return 0;
    return view->len == count * per * itemsize;
}

/* A buffer's format is exactly `format` (native byte order and size) with that item size. */
static int has_format(const Py_buffer *view, const char *format, Py_ssize_t itemsize) {
    return view->itemsize == itemsize && view->format != NULL &&
        strcmp(view->format, format) == 0;
}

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
    Kept kept;        /* copies of every array the design points into */
    void *memory;     /* the QPs' real and integer arrays, one block */
    int busy;         /* run_linear runs without the GIL */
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
    if (value < 0 || value > SPEC_MAX_COUNT) {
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

/* A copy of a float64 array of exactly `length` entries (C-contiguous), owned by `kept`.
   length is a product of counts checked against SPEC_MAX_COUNT and SPEC_MAX_ROWS, so it
   does not overflow; holds() checks it against the buffer without multiplying past it. */
static const double *get_array(PyObject *spec, const char *key, Py_ssize_t length,
                               Kept *kept) {
    PyObject *v = PyDict_GetItemString(spec, key);
    Py_buffer view;
    double *data;
    if (v == NULL) {
        PyErr_Format(PyExc_ValueError, "controller spec lacks '%s'", key);
        return NULL;
    }
    if (PyObject_GetBuffer(v, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (!has_format(&view, "d", 8) || !holds(&view, length, 1, 8)) {
        PyErr_Format(PyExc_ValueError, "controller spec '%s' must be %zd float64 entries, "
                     "got %zd bytes", key, length, view.len);
        PyBuffer_Release(&view);
        return NULL;
    }
    data = kept_add(kept, (size_t)view.len);
    if (data != NULL) memcpy(data, view.buf, (size_t)view.len);
    PyBuffer_Release(&view);
    return data;
}

/* A trajectory QP's per-sample data (rlmpc.control.qp.WindowSource). */
static int read_source(PyObject *spec, rlmpc_qp_data *qp, rlmpc_window_source *w,
                       Kept *kept) {
    const Py_ssize_t n = RLMPC_STATES, m = RLMPC_INPUTS, size = qp->size;
    Py_ssize_t samples, horizon;
    int has_steps, has_states;
    if (get_int(spec, "samples", &w->samples) || get_int(spec, "horizon", &w->horizon) ||
        get_int(spec, "has_steps", &has_steps) || get_int(spec, "has_states", &has_states) ||
        get_int(spec, "first_rows", &w->first_rows))
        return -1;
    samples = w->samples, horizon = w->horizon;
    if (horizon < 1 || samples < qp->windows + horizon - 1 || w->first_rows > qp->rows ||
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
                   Kept *kept) {
    double tol;
    Py_ssize_t w, n, m, p, moving;
    PyObject *window_source;
    if (get_int(spec, "size", &qp->size) || get_int(spec, "rows", &qp->rows) ||
        get_int(spec, "params", &qp->params) || get_int(spec, "windows", &qp->windows) ||
        get_int(spec, "iter_limit", &qp->iter_limit) || get_real(spec, "primal_tol", &tol))
        return -1;
    if (qp->size < 1 || qp->size > RLMPC_MAX_SIZE || qp->rows < 1 ||
        qp->rows > SPEC_MAX_ROWS || qp->windows < 1 ||
        (qp->params != RLMPC_STATES && qp->params != RLMPC_STATES + RLMPC_INPUTS)) {
        PyErr_Format(PyExc_ValueError, "QP of %d variables, %d rows, %d parameters, %d "
                     "windows is not supported (1 to %d variables, 1 to %d rows, 3 or 5 "
                     "parameters)", qp->size, qp->rows, qp->params, qp->windows,
                     RLMPC_MAX_SIZE, SPEC_MAX_ROWS);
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
                         rlmpc_window_source *sources, Kept *kept) {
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

static int read_design(PyObject *spec, Design *d, Kept *kept) {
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
        if (d->qp[2].size != d->qp[0].size || d->qp[2].params != d->qp[0].params) {
            PyErr_SetString(PyExc_ValueError, "the outside QP differs in size or parameters");
            return -1;
        }
    }
    {   /* every QP and every emergency box has one window per sample the step selects */
        int i;
        if (!c->time_varying && c->windows != 1) {
            PyErr_SetString(PyExc_ValueError, "a constant model's spec has 1 window");
            return -1;
        }
        for (i = 0; i < 4; ++i) {
            if (d->qp[i].size != 0 && d->qp[i].windows != c->windows) {
                PyErr_Format(PyExc_ValueError, "QP %d has %d windows, the controller %d", i,
                             d->qp[i].windows, c->windows);
                return -1;
            }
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

/* The sizes' macros in size_t (rows <= SPEC_MAX_ROWS, size <= RLMPC_MAX_SIZE). */
static size_t qp_reals(const rlmpc_qp_data *q) {
    return RLMPC_QP_REALS((size_t)q->size, (size_t)q->rows);
}

static size_t qp_ints(const rlmpc_qp_data *q) {
    return RLMPC_QP_INTS((size_t)q->size, (size_t)q->rows);
}

static size_t window_reals(const rlmpc_qp_data *q) {
    if (q->source == NULL) return 0;
    return RLMPC_WINDOW_REALS((size_t)q->size, (size_t)q->rows, (size_t)q->params,
                              (size_t)q->source->horizon);
}

static void Controller_dealloc(Controller *self) {
    kept_free(&self->kept);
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
    self->design = PyMem_Calloc(1, sizeof(Design));
    if (self->design == NULL) {
        Py_DECREF(self);
        return PyErr_NoMemory();
    }
    if (read_design(spec, self->design, &self->kept) < 0) {
        Py_DECREF(self);
        return NULL;
    }
    for (i = 0; i < 4; ++i) {
        const rlmpc_qp_data *q = &self->design->qp[i];
        if (q->size == 0) continue;
        reals += qp_reals(q) + window_reals(q);
        ints += qp_ints(q);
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
        offset_reals += qp_reals(q);
        storage[i]->window = q->source != NULL ? (c_float *)self->memory + offset_reals : NULL;
        offset_reals += window_reals(q);
        offset_ints += qp_ints(q);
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
    if (!has_format(&view, "d", 8) || !holds(&view, n, 1, 8)) {
        PyBuffer_Release(&view);
        PyErr_Format(PyExc_ValueError, "%s must be %zd float64 entries", name, n);
        return -1;
    }
    memcpy(out, view.buf, (size_t)n * 8);
    PyBuffer_Release(&view);
    return 0;
}

/* -1 with RuntimeError if run_linear is running on this object in another thread. */
static int check_idle(const Controller *self) {
    if (!self->busy) return 0;
    PyErr_SetString(PyExc_RuntimeError, "the controller is running run_linear in another "
                    "thread; wait for it");
    return -1;
}

static PyObject *Controller_reset(Controller *self, PyObject *const *args, Py_ssize_t nargs) {
    double e0[RLMPC_STATES], previous[RLMPC_INPUTS];
    long start;
    if (check_idle(self) < 0) return NULL;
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
    if (check_idle(self) < 0) return NULL;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step(e, out)");
        return NULL;
    }
    if (read_vector(args[0], e, RLMPC_STATES, "e") < 0) return NULL;
    if (PyObject_GetBuffer(args[1], &out, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return NULL;
    if (!has_format(&out, "d", 8) || !holds(&out, self->design->data.outputs, 1, 8)) {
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

/* A C-contiguous float64 (or int32, when integer) buffer of exactly steps x per entries,
   writable when asked. */
static int acquire(PyObject *obj, Py_buffer *view, Py_ssize_t steps, Py_ssize_t per,
                   int integer, int write, const char *name) {
    const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (write ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    if (!has_format(view, integer ? "i" : "d", integer ? 4 : 8) ||
        !holds(view, steps, per, integer ? 4 : 8)) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s must be %zd x %zd %s%s entries (C-contiguous)",
                     name, steps, per, write ? "writable " : "", integer ? "int32" : "float64");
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
    if (check_idle(self) < 0) return NULL;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "run_linear(maps_t, offsets, steps, errors, nominal, "
                        "outputs, codes, solve_time, step_time)");
        return NULL;
    }
    steps = PyLong_AsSsize_t(args[2]);
    if (steps == -1 && PyErr_Occurred()) return NULL;
    if (steps < 0 || steps > MAX_RUN_STEPS) { /* before any size is computed from it */
        PyErr_Format(PyExc_ValueError, "steps must be 0 to %d, got %zd", MAX_RUN_STEPS, steps);
        return NULL;
    }
    if (PyObject_GetBuffer(args[0], &maps, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    per_step = steps > 1 && holds(&maps, steps, 15, 8);
    if (!has_format(&maps, "d", 8) || !(per_step || holds(&maps, 1, 15, 8))) {
        PyBuffer_Release(&maps);
        PyErr_SetString(PyExc_ValueError, "maps_t must be 15 or steps x 15 float64 entries");
        return NULL;
    }
    if (acquire(args[1], &offsets, steps, 3, 0, 0, "offsets") < 0) goto fail1;
    if (acquire(args[3], &errors, steps + 1, 3, 0, 1, "errors") < 0) goto fail2;
    if (acquire(args[4], &nominal, steps + 1, 3, 0, 1, "nominal") < 0) goto fail3;
    if (acquire(args[5], &outputs, steps, rows, 0, 1, "outputs") < 0) goto fail4;
    if (acquire(args[6], &codes, steps, 5, 1, 1, "codes") < 0) goto fail5;
    if (acquire(args[7], &solve, steps, 1, 0, 1, "solve_time") < 0) goto fail6;
    if (acquire(args[8], &wall, steps, 1, 0, 1, "step_time") < 0) goto fail7;
    self->busy = 1;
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
            /* e+ = offset + [A B] [e; w], column by column as rlmpc.affine (every buffer
               holds its steps' rows, checked above, so these stay inside them) */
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
    self->busy = 0;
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
    PyBuffer_Release(&offsets);
fail1:
    PyBuffer_Release(&maps);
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
