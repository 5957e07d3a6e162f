/*
 * rlmpc._native.step: the C controller step (controller/rlmpc.c) as a Python object.
 *
 *   Controller(design) builds a controller from a designed controller (an
 *   rlmpc.control.design.ControllerDesign, or the dict of its fields): its fields are read
 *   with the X-macros of controller/rlmpc_fields.h, generated from the value's field table,
 *   and every length is checked here, so a malformed value is a ValueError, never a read
 *   out of bounds. The object copies every
 *   array it reads (so a caller that resizes or frees one cannot pull memory from under the
 *   step), and owns its state and DAQP's arrays.
 *   reset(e0, previous, start) -> int code; step(e, out) -> (code, status, source,
 *   iterations, solve_time, saturated, recovered) with the step's outputs written into out;
 *   record_steps(ControlStep, statuses, sources, vectors, factory, ndarray), then
 *   step_record(e) -> the step's ControlStep, the int code of a step that failed, or
 *   NotImplemented for an e it does not read (step_record.h);
 *   step_estimating(...) observes the slip estimator's recursion and steps in one call
 *   (estimating_step.h);
 *   nominal(), previous(), plan() read the state; sample is the next step's sample.
 *   run_linear(...) runs a closed loop on the linear plant e+ = [A B] [e; w] + offset(k)
 *   (rlmpc.model.plant.LinearPlant) in C, recording every step (rlmpc.studies.simulation).
 *   run_slip(...) runs the exact slipping robot with adversarial slip (loop/slip_binding.h).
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
#include <math.h>
#include <string.h>
#include <time.h>

#define RLMPC_COUNT(x) ((Py_ssize_t)(x)) /* lengths of the fields, in a wide integer */
#include "controller/rlmpc.h"
#include "controller/window_ldp.h"
#include "design_fields.h"
#include "estimating_step.h"
#include "loop/slip_binding.h"
#include "step_record.h"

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
    rlmpc_controller_data data; /* its child structs and arrays live in the object's Kept */
    rlmpc_qp_storage storage[4];
} Design;

typedef struct {
    PyObject_HEAD
    Design *design;
    rlmpc_workspace ws;
    Kept kept;        /* copies of every array the design points into */
    void *memory;     /* the QPs' real and integer arrays, one block */
    int busy;         /* run_linear runs without the GIL */
    StepRecord record; /* what step_record builds its ControlStep from (step_record.h) */
} Controller;

/* ---- reading the design ------------------------------------------------------------------- */

/* The field `name` of a design value: an attribute (rlmpc.control.design) or, for a dict of
   its fields (rlmpc.control.design.as_mapping), an entry. A new reference, or NULL with
   ValueError naming the field. */
static PyObject *field_of(PyObject *value, const char *name) {
    return rlmpc_design_field(value, name, "controller spec");
}

static int get_int(PyObject *spec, const char *key, int *out) {
    return rlmpc_design_int(spec, key, SPEC_MAX_COUNT, "controller spec", out);
}

static int get_real(PyObject *spec, const char *key, c_float *out) {
    double value;
    if (rlmpc_design_real(spec, key, "controller spec", &value) < 0) return -1;
    *out = (c_float)value;
    return 0;
}

/* The array field `key`: where `present`, a copy of a float64 array of exactly `length`
   entries (C-contiguous) owned by `kept`, or NULL for None when `optional`; elsewhere it must
   be None (or absent) and is NULL. length is a product of counts checked against
   SPEC_MAX_COUNT, SPEC_MAX_ROWS and RLMPC_MAX_SIZE (RLMPC_COUNT: a Py_ssize_t), so it does not
   overflow; holds() checks it against the buffer without multiplying past it. */
static int get_array(PyObject *spec, const char *key, int present, int optional,
                     Py_ssize_t length,
                     Kept *kept, const c_float **out) {
    PyObject *v;
    Py_buffer view;
    double *data;
    *out = NULL;
    if (!present) {
        if (PyDict_Check(spec) && PyDict_GetItemString(spec, key) == NULL) return 0;
        v = field_of(spec, key);
        if (v == NULL) return -1;
        Py_DECREF(v);
        if (v != Py_None) {
            PyErr_Format(PyExc_ValueError, "controller spec '%s' must be None here", key);
            return -1;
        }
        return 0;
    }
    v = field_of(spec, key);
    if (v == NULL) return -1;
    if (optional && v == Py_None) {
        Py_DECREF(v);
        return 0;
    }
    if (PyObject_GetBuffer(v, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        Py_DECREF(v);
        return -1;
    }
    Py_DECREF(v);
    if (!has_format(&view, "d", 8) || !holds(&view, length, 1, 8)) {
        PyErr_Format(PyExc_ValueError, "controller spec '%s' must be %zd float64 entries, "
                     "got %zd bytes", key, length, view.len);
        PyBuffer_Release(&view);
        return -1;
    }
    data = kept_add(kept, (size_t)view.len);
    if (data != NULL) memcpy(data, view.buf, (size_t)view.len);
    PyBuffer_Release(&view);
    *out = data;
    return data == NULL ? -1 : 0;
}

static int read_rlmpc_error_model(PyObject *spec, rlmpc_error_model *d, Kept *kept);
static int read_rlmpc_input_rule(PyObject *spec, rlmpc_input_rule *d, Kept *kept);
static int read_rlmpc_window_source(PyObject *spec, rlmpc_window_source *d, Kept *kept);
static int read_rlmpc_qp_data(PyObject *spec, rlmpc_qp_data *d, Kept *kept);
static int read_rlmpc_follower_data(PyObject *spec, rlmpc_follower_data *d, Kept *kept);

/* A child struct behind a pointer field: a new block owned by kept, or NULL for None when
   optional. */
#define DEFINE_READ_CHILD(type)                                                              \
    static int read_child_##type(PyObject *spec, const char *key, int optional, Kept *kept, \
                                 const type **out) {                                        \
        PyObject *v = field_of(spec, key);                                                  \
        type *child;                                                                        \
        int code;                                                                           \
        *out = NULL;                                                                        \
        if (v == NULL) return -1;                                                           \
        if (v == Py_None) {                                                                 \
            Py_DECREF(v);                                                                   \
            if (optional) return 0;                                                         \
            PyErr_Format(PyExc_ValueError, "controller spec lacks '%s'", key);              \
            return -1;                                                                      \
        }                                                                                   \
        child = kept_add(kept, sizeof(type));                                               \
        if (child == NULL) {                                                                \
            Py_DECREF(v);                                                                   \
            return -1;                                                                      \
        }                                                                                   \
        memset(child, 0, sizeof(type));                                                     \
        code = read_##type(v, child, kept);                                                 \
        Py_DECREF(v);                                                                       \
        *out = child;                                                                       \
        return code;                                                                        \
    }
DEFINE_READ_CHILD(rlmpc_error_model)
DEFINE_READ_CHILD(rlmpc_input_rule)
DEFINE_READ_CHILD(rlmpc_window_source)
DEFINE_READ_CHILD(rlmpc_qp_data)

/* An embedded follower: None is the zero struct (no QP). */
static int read_embedded_rlmpc_follower_data(PyObject *spec, const char *key,
                                             rlmpc_follower_data *out, Kept *kept) {
    PyObject *v = field_of(spec, key);
    int code;
    memset(out, 0, sizeof(*out));
    if (v == NULL) return -1;
    code = v == Py_None ? 0 : read_rlmpc_follower_data(v, out, kept);
    Py_DECREF(v);
    return code;
}

/* The X-macro expanders (rlmpc_fields.h): one pass reads the counts and reals, one the
   child structs, one the arrays, so every length is computed from checked counts. */
#define READ_INT(name) if (get_int(spec, #name, &d->name)) return -1;
#define READ_REAL(name) if (get_real(spec, #name, &d->name)) return -1;
#define READ_ARRAY(name, length, present, optional) \
    if (get_array(spec, #name, (present) != 0, optional, (length), kept, &d->name)) return -1;
#define READ_POINTER(name, type, optional) \
    if (read_child_##type(spec, #name, optional, kept, &d->name)) return -1;
#define READ_EMBEDDED(name, type) if (read_embedded_##type(spec, #name, &d->name, kept)) return -1;
#define SKIP_INT(name)
#define SKIP_REAL(name)
#define SKIP_ARRAY(name, length, present, optional)
#define SKIP_POINTER(name, type, optional)
#define SKIP_EMBEDDED(name, type)
#define READ_COUNTS(FIELDS) FIELDS(READ_INT, READ_REAL, SKIP_ARRAY, SKIP_POINTER, SKIP_EMBEDDED)
#define READ_CHILDREN(FIELDS) FIELDS(SKIP_INT, SKIP_REAL, SKIP_ARRAY, READ_POINTER, READ_EMBEDDED)
#define READ_ARRAYS(FIELDS) FIELDS(SKIP_INT, SKIP_REAL, READ_ARRAY, SKIP_POINTER, SKIP_EMBEDDED)

static int sizes_disagree(const char *what) {
    PyErr_Format(PyExc_ValueError, "the %s's sizes do not agree", what);
    return -1;
}

/* A trajectory's error model constants (rlmpc.control.design.ErrorModelDesign). */
static int read_rlmpc_error_model(PyObject *spec, rlmpc_error_model *d, Kept *kept) {
    READ_COUNTS(RLMPC_ERROR_MODEL_FIELDS)
    if (d->zoh > 1 || !(d->ts > 0)) return sizes_disagree("error model");
    READ_ARRAYS(RLMPC_ERROR_MODEL_FIELDS)
    return 0;
}

/* An input box rule (rlmpc.control.design.InputBoxDesign). */
static int read_rlmpc_input_rule(PyObject *spec, rlmpc_input_rule *d, Kept *kept) {
    READ_COUNTS(RLMPC_INPUT_RULE_FIELDS)
    if (d->clamped > 1) return sizes_disagree("input box");
    READ_ARRAYS(RLMPC_INPUT_RULE_FIELDS)
    return 0;
}

/* What a trajectory QP's windows are condensed from (rlmpc.control.design.WindowSourceDesign). */
static int read_rlmpc_window_source(PyObject *spec, rlmpc_window_source *d, Kept *kept) {
    READ_COUNTS(RLMPC_WINDOW_SOURCE_FIELDS)
    if (d->horizon < 1 || d->size < 1 || d->size > RLMPC_MAX_SIZE || d->has_steps > 1 ||
        d->has_states > 1)
        return sizes_disagree("window source");
    READ_CHILDREN(RLMPC_WINDOW_SOURCE_FIELDS)
    READ_ARRAYS(RLMPC_WINDOW_SOURCE_FIELDS)
    return 0;
}

/* One QP (rlmpc.control.design.QPDesign). */
static int read_rlmpc_qp_data(PyObject *spec, rlmpc_qp_data *d, Kept *kept) {
    const rlmpc_window_source *w;
    READ_COUNTS(RLMPC_QP_DATA_FIELDS)
    if (d->size < 1 || d->size > RLMPC_MAX_SIZE || d->rows < 1 || d->rows > SPEC_MAX_ROWS ||
        d->windows < 1 || (d->params != RLMPC_STATES && d->params != RLMPC_STATES + RLMPC_INPUTS)) {
        PyErr_Format(PyExc_ValueError, "QP of %d variables, %d rows, %d parameters, %d "
                     "windows is not supported (1 to %d variables, 1 to %d rows, 3 or 5 "
                     "parameters)", d->size, d->rows, d->params, d->windows,
                     RLMPC_MAX_SIZE, SPEC_MAX_ROWS);
        return -1;
    }
    READ_CHILDREN(RLMPC_QP_DATA_FIELDS)
    w = d->source;
    if (w != NULL &&
        (w->size != d->size || w->first_rows > d->rows ||
         d->rows != w->horizon * (RLMPC_INPUTS + (w->has_states ? RLMPC_STATES : 0) +
                                  (w->has_steps ? RLMPC_INPUTS : 0)) + w->first_rows ||
         (d->params == RLMPC_STATES) == (w->has_steps != 0)))
        return sizes_disagree("window source");
    READ_ARRAYS(RLMPC_QP_DATA_FIELDS)
    return 0;
}

/* A follower (rlmpc.control.design.FollowerDesign): its QP, relaxed QP and arrays. */
static int read_rlmpc_follower_data(PyObject *spec, rlmpc_follower_data *d, Kept *kept) {
    READ_CHILDREN(RLMPC_FOLLOWER_DATA_FIELDS)
    if (d->relaxed != NULL &&
        (d->relaxed->size != d->qp->size || d->relaxed->params != d->qp->params)) {
        PyErr_SetString(PyExc_ValueError, "the relaxed QP differs in size or parameters");
        return -1;
    }
    if ((d->emergency_box != NULL) != (d->qp->source != NULL)) {
        PyErr_SetString(PyExc_ValueError, "the emergency box is a per-sample rule exactly "
                        "where the QP is condensed per sample");
        return -1;
    }
    READ_ARRAYS(RLMPC_FOLLOWER_DATA_FIELDS)
    return 0;
}

/* The four QPs in the order rlmpc_init binds them (NULL: absent). */
static void design_qps(const rlmpc_controller_data *c, const rlmpc_qp_data *qps[4]) {
    qps[0] = c->planner.qp, qps[1] = c->planner.relaxed;
    qps[2] = c->outside.qp, qps[3] = c->outside.relaxed;
}

/* The controller (rlmpc.control.design.ControllerDesign) and everything it points to. */
static int read_design(PyObject *spec, Design *design, Kept *kept) {
    rlmpc_controller_data *d = &design->data;
    const rlmpc_qp_data *qps[4];
    int i;
    memset(design, 0, sizeof(*design));
    READ_COUNTS(RLMPC_CONTROLLER_DATA_FIELDS)
    if (d->streaming) {
        PyErr_SetString(PyExc_ValueError, "a streaming design takes its reference from the "
                        "caller at each step; the native step runs on the stored reference "
                        "(export it with streaming)");
        return -1;
    }
    if (d->robust > 1 || d->time_varying > 1 || d->steps_limited > 1 || d->windows < 1 ||
        (!d->time_varying && (d->windows != 1 || d->samples != 1)) ||
        d->samples < d->windows) {
        PyErr_SetString(PyExc_ValueError, "the controller spec's flags, windows or samples are "
                        "out of range (a constant model's spec has 1 window and 1 sample)");
        return -1;
    }
    if (d->funnel > 1 || (d->funnel && !d->robust) || (d->funnel_handoff && !d->funnel)) {
        PyErr_SetString(PyExc_ValueError, "the controller spec's funnel is a flag (0 or 1) of "
                        "a robust design, and its tables need it set");
        return -1;
    }
    READ_CHILDREN(RLMPC_CONTROLLER_DATA_FIELDS)
    /* the planner is embedded (None reads as the zero struct), but every controller has one:
       the lengths below and the step read planner.qp */
    if (d->planner.qp == NULL) {
        PyErr_SetString(PyExc_ValueError, "the controller spec lacks 'planner' (a follower "
                        "with its QP)");
        return -1;
    }
    if ((d->model != NULL) != (d->time_varying != 0)) {
        PyErr_SetString(PyExc_ValueError, "the error model is given exactly along a trajectory");
        return -1;
    }
    if (d->outside.qp != NULL && (d->outside.qp->size != d->planner.qp->size ||
                                  d->outside.qp->params != d->planner.qp->params)) {
        PyErr_SetString(PyExc_ValueError, "the outside QP differs in size or parameters");
        return -1;
    }
    design_qps(d, qps);
    for (i = 0; i < 4; ++i) { /* every QP has one window per sample the step selects */
        if (qps[i] != NULL && qps[i]->windows != d->windows) {
            PyErr_Format(PyExc_ValueError, "QP %d has %d windows, the controller %d", i,
                         qps[i]->windows, d->windows);
            return -1;
        }
        if (qps[i] != NULL && qps[i]->source != NULL &&
            (!d->time_varying ||
             (long long)d->samples < (long long)d->windows + qps[i]->source->horizon - 1)) {
            PyErr_Format(PyExc_ValueError, "QP %d's windows need %d reference samples, the "
                         "controller has %d", i, d->windows + qps[i]->source->horizon - 1,
                         d->samples);
            return -1;
        }
    }
    if (d->outputs != (d->robust ? 3 * RLMPC_INPUTS + RLMPC_STATES : 2 * RLMPC_INPUTS) ||
        d->planner.qp->params != (d->steps_limited ? RLMPC_STATES + RLMPC_INPUTS : RLMPC_STATES)) {
        PyErr_SetString(PyExc_ValueError, "the controller spec's dimensions do not agree");
        return -1;
    }
    READ_ARRAYS(RLMPC_CONTROLLER_DATA_FIELDS)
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
    return RLMPC_WINDOW_REALS((size_t)q->size, (size_t)q->rows, (size_t)q->source->horizon);
}

static void Controller_dealloc(Controller *self) {
    step_record_clear(&self->record);
    kept_free(&self->kept);
    PyMem_Free(self->memory);
    PyMem_Free(self->design);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Controller_new(PyTypeObject *type, PyObject *args, PyObject *kwargs) {
    PyObject *spec;
    Controller *self;
    rlmpc_qp_storage *storage[4];
    const rlmpc_qp_data *qps[4];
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
    design_qps(&self->design->data, qps);
    for (i = 0; i < 4; ++i) {
        const rlmpc_qp_data *q = qps[i];
        if (q == NULL) continue;
        reals += qp_reals(q) + window_reals(q);
        ints += qp_ints(q);
    }
    self->memory = PyMem_Calloc(1, reals * sizeof(c_float) + ints * sizeof(int));
    if (self->memory == NULL) {
        Py_DECREF(self);
        return PyErr_NoMemory();
    }
    for (i = 0; i < 4; ++i) {
        const rlmpc_qp_data *q = qps[i];
        storage[i] = &self->design->storage[i];
        if (q == NULL) continue;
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

static PyObject *Controller_record_steps(Controller *self, PyObject *const *args,
                                        Py_ssize_t nargs) {
    if (check_idle(self) < 0) return NULL;
    if (step_record_bind(&self->record, args, nargs, self->design->data.outputs) < 0)
        return NULL;
    Py_RETURN_NONE;
}

/* step(e, out) with the ControlStep built here: the step, or its code when it failed (then
   nothing was recorded); NotImplemented, nothing done, for an e that is not a float64 (3,)
   ndarray (step_record_error: the caller checks it in Python). The record's block has room
   before the step runs, so a step that ran is returned unless an allocation fails. */
static PyObject *Controller_step_record(Controller *self, PyObject *const *args,
                                        Py_ssize_t nargs) {
    double e[RLMPC_STATES];
    rlmpc_step_result result;
    int code;
    if (check_idle(self) < 0) return NULL;
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "step_record(e)");
        return NULL;
    }
    code = step_record_error(&self->record, args[0], e);
    if (code <= 0) return code < 0 ? NULL : Py_NewRef(Py_NotImplemented);
    if (step_record_ready(&self->record) < 0) return NULL;
    memset(&result, 0, sizeof(result));
    code = rlmpc_step(&self->ws, e, &result);
    if (code != RLMPC_OK) return PyLong_FromLong(code);
    return step_record_build(&self->record, &result);
}

/* The slip-estimating step: observe, then step unless the estimate left the design's band
   (estimating_step.h). */
static PyObject *Controller_step_estimating(Controller *self, PyObject *const *args,
                                            Py_ssize_t nargs) {
    if (check_idle(self) < 0) return NULL;
    return estimating_step(&self->ws, &self->record, args, nargs);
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

static PyObject *Controller_run_slip(Controller *self, PyObject *const *args,
                                     Py_ssize_t nargs) {
    PyObject *code;
    if (check_idle(self) < 0) return NULL;
    self->busy = 1;
    code = rlmpc_run_slip(&self->ws, args, nargs);
    self->busy = 0;
    return code;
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
    return vector_tuple(self->ws.planner.plan, self->design->data.planner.qp->size);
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
    {"record_steps", (PyCFunction)(void (*)(void))Controller_record_steps, METH_FASTCALL,
     "record_steps(ControlStep, statuses, sources, vectors, factory, ndarray): what "
     "step_record builds"},
    {"step_record", (PyCFunction)(void (*)(void))Controller_step_record, METH_FASTCALL,
     "step_record(e) -> the ControlStep, the int code of a step that failed, or "
     "NotImplemented for an e that is not a float64 (3,) ndarray"},
    {"step_estimating", (PyCFunction)(void (*)(void))Controller_step_estimating, METH_FASTCALL,
     "step_estimating(recursion, e, reference, design, band, armed) -> the "
     "ControlStep, the estimate when it left the design's band (no step), a failed step's "
     "int code, or NotImplemented (estimating_step.h)"},
    {"run_linear", (PyCFunction)(void (*)(void))Controller_run_linear, METH_FASTCALL,
     "run_linear(maps_t, offsets, steps, errors, nominal, outputs, codes, solve_time, "
     "step_time) -> (steps done, code)"},
    {"run_slip", (PyCFunction)(void (*)(void))Controller_run_slip, METH_FASTCALL,
     "run_slip(...) -> code: runs on the exact robot with adversarial slip "
     "(loop/slip_binding.h)"},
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

/* Whether a window's M is formed with AVX (window_ldp.h): where the build and the processor
   allow it, unless RLMPC_NATIVE_NO_AVX is set; chosen here, once, before any step. */
static long window_avx(void) {
#if defined(RLMPC_DISPATCH_AVX)
    return RLMPC_NAME(window_ldp_use_avx)(getenv("RLMPC_NATIVE_NO_AVX") == NULL);
#else
    return 0;
#endif
}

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
    if (PyModule_AddIntConstant(m, "WINDOW_AVX", window_avx()) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
