/*
 * rlmpc._native.following: the mode machine of controller/following.c for Python.
 *
 * Machine(design) reads a rlmpc.control.following_design.FollowingDesign (or a dict of its
 * fields) through the field table's X-macro (rlmpc_fields.h), so the layout is not written
 * again here. Its methods are the C entry points; each returns the C code first, and
 * arguments that are not what the C reads (a pose that is not 3 numbers, a table that is not a
 * C-contiguous float64 buffer of whole rows) are TypeError or ValueError before any C runs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <string.h>

#include "controller/following.h"
#include "design_fields.h"

typedef struct {
    PyObject_HEAD
    rlmpc_following_data data;
    rlmpc_following_state state;
} Machine;

static int get_int(PyObject *spec, const char *key, int *out) {
    return rlmpc_design_int(spec, key, 1000000L, "following design", out);
}

static int get_real(PyObject *spec, const char *key, c_float *out) {
    double value;
    if (rlmpc_design_real(spec, key, "following design", &value) < 0) return -1;
    *out = (c_float)value;
    return 0;
}

#define READ_INT(name) if (get_int(spec, #name, &d->name) < 0) return -1;
#define READ_REAL(name) if (get_real(spec, #name, &d->name) < 0) return -1;
#define READ_NONE(...)

static int read_design(PyObject *spec, rlmpc_following_data *d) {
    RLMPC_FOLLOWING_DATA_FIELDS(READ_INT, READ_REAL, READ_NONE, READ_NONE, READ_NONE)
    /* what the machine divides by: the design value checks the same */
    if (!(d->ts > 0.0) || !(d->wheel_radius > 0.0) || !(d->slip_left < 1.0) ||
        !(d->slip_right < 1.0) || !(d->top_speed > 0.0) || !(d->turn_rate > 0.0) ||
        !(d->turn_acceleration > 0.0) || !(d->low_speed > 0.0) || !(d->low_lead > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "following design: ts, wheel_radius, top_speed, "
                        "turn_rate, turn_acceleration, low_speed and low_lead must be > 0 and "
                        "the slips < 1");
        return -1;
    }
    return 0;
}

static PyObject *Machine_new(PyTypeObject *type, PyObject *args, PyObject *kwargs) {
    PyObject *spec;
    Machine *self;
    static char *names[] = {"design", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "O", names, &spec)) return NULL;
    self = (Machine *)type->tp_alloc(type, 0);
    if (self == NULL) return NULL;
    if (read_design(spec, &self->data) < 0) {
        Py_DECREF(self);
        return NULL;
    }
    rlmpc_following_init(&self->state, &self->data);
    return (PyObject *)self;
}

/* n finite-or-not doubles from a sequence (the C checks finiteness: its own refusal); its
   length is read before it is copied, so a huge one is refused, not listed. */
static int read_numbers(PyObject *obj, double *out, Py_ssize_t n, const char *name) {
    PyObject *seq;
    Py_ssize_t i, size = PySequence_Check(obj) ? PySequence_Size(obj) : -1;
    if (size != n) {
        PyErr_Clear();
        PyErr_Format(PyExc_ValueError, "%s must be %zd numbers", name, n);
        return -1;
    }
    seq = PySequence_Fast(obj, "");
    if (seq == NULL || PySequence_Fast_GET_SIZE(seq) != n) {
        Py_XDECREF(seq);
        PyErr_Format(PyExc_ValueError, "%s must be %zd numbers", name, n);
        return -1;
    }
    for (i = 0; i < n; ++i) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return 0;
}

static PyObject *result_tuple(const rlmpc_following_result *r) {
    return Py_BuildValue("(ddiididd)", (double)r->wheel_speeds[0], (double)r->wheel_speeds[1],
                         r->mode, r->clipped, (double)r->sigma, r->sigma_changed,
                         (double)r->progress, (double)r->speed);
}

static PyObject *Machine_begin_drive(Machine *self, PyObject *arg) {
    int reverse = PyObject_IsTrue(arg);
    if (reverse < 0) return NULL;
    return PyLong_FromLong(rlmpc_following_begin_drive(&self->state, &self->data, reverse));
}

static PyObject *Machine_begin_turn(Machine *self, PyObject *args) {
    PyObject *point;
    double xy[2], heading, target;
    if (!PyArg_ParseTuple(args, "Odd", &point, &heading, &target)) return NULL;
    if (read_numbers(point, xy, 2, "point") < 0) return NULL;
    return PyLong_FromLong(rlmpc_following_begin_turn(&self->state, &self->data, xy, heading,
                                                      target));
}

/* prepare(pose, request, rows or None, first, points, ds, preview) ->
   (code, result or None, plan or None); rows: (count, 5) float64 C-contiguous, preview a
   writable float64 buffer of whole reference rows (its row count is the preview's count). */
static PyObject *Machine_prepare(Machine *self, PyObject *args) {
    PyObject *pose_obj, *rows_obj, *preview_obj, *out;
    double pose[3], ds;
    int request, first, points, code, count;
    Py_buffer rows = {0}, preview = {0};
    rlmpc_path_table table;
    rlmpc_following_plan plan;
    rlmpc_following_result result;
    if (!PyArg_ParseTuple(args, "OiOiidO", &pose_obj, &request, &rows_obj, &first, &points,
                          &ds, &preview_obj))
        return NULL;
    if (read_numbers(pose_obj, pose, 3, "pose") < 0) return NULL;
    if (PyObject_GetBuffer(preview_obj, &preview,
                           PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return NULL;
    if (preview.itemsize != 8 || strcmp(preview.format, "d") != 0 ||
        preview.len % (8 * RLMPC_REFERENCE_WIDTH) != 0 ||
        preview.len / (8 * RLMPC_REFERENCE_WIDTH) > 1000000) {
        PyBuffer_Release(&preview);
        PyErr_SetString(PyExc_ValueError, "preview must be a writable float64 buffer of whole "
                        "rows of 4");
        return NULL;
    }
    count = (int)(preview.len / (8 * RLMPC_REFERENCE_WIDTH));
    if (rows_obj != Py_None) {
        if (PyObject_GetBuffer(rows_obj, &rows, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
            PyBuffer_Release(&preview);
            return NULL;
        }
        if (rows.itemsize != 8 || strcmp(rows.format, "d") != 0 ||
            rows.len % (8 * RLMPC_TABLE_WIDTH) != 0 ||
            rows.len / (8 * RLMPC_TABLE_WIDTH) > 2000000000L) {
            PyBuffer_Release(&rows);
            PyBuffer_Release(&preview);
            PyErr_SetString(PyExc_ValueError, "rows must be a float64 buffer of whole rows "
                            "of 5");
            return NULL;
        }
        table.rows = (const c_float *)rows.buf;
        table.count = (int)(rows.len / (8 * RLMPC_TABLE_WIDTH));
        table.first = first;
        table.points = points;
        table.ds = ds;
    }
    code = rlmpc_following_prepare(&self->state, &self->data, pose, request,
                                   rows_obj == Py_None ? NULL : &table,
                                   (c_float *)preview.buf, count, &plan, &result);
    if (rows_obj != Py_None) PyBuffer_Release(&rows);
    PyBuffer_Release(&preview);
    if (code != RLMPC_FOLLOWING_OK) return Py_BuildValue("(iOO)", code, Py_None, Py_None);
    if (plan.needs_controller) {
        out = Py_BuildValue("(iO(dddidd))", code, Py_None, (double)plan.error[0],
                            (double)plan.error[1], (double)plan.error[2], plan.reset,
                            (double)plan.previous[0], (double)plan.previous[1]);
    } else {
        PyObject *r = result_tuple(&result);
        if (r == NULL) return NULL;
        out = Py_BuildValue("(iNO)", code, r, Py_None);
    }
    return out;
}

static PyObject *Machine_finish(Machine *self, PyObject *args) {
    PyObject *command_obj;
    double command[2];
    int recovered, saturated, code;
    rlmpc_following_result result;
    if (!PyArg_ParseTuple(args, "Opp", &command_obj, &recovered, &saturated)) return NULL;
    if (read_numbers(command_obj, command, 2, "command") < 0) return NULL;
    code = rlmpc_following_finish(&self->state, &self->data, command, recovered, saturated,
                                  &result);
    if (code != RLMPC_FOLLOWING_OK) return Py_BuildValue("(iO)", code, Py_None);
    return Py_BuildValue("(iN)", code, result_tuple(&result));
}

static PyObject *Machine_state(Machine *self, PyObject *unused) {
    const rlmpc_following_state *s = &self->state;
    (void)unused;
    return Py_BuildValue("{s:i,s:i,s:d,s:d,s:d,s:d,s:i,s:i,s:(dd),s:i,s:i}", "mode", s->mode,
                         "reverse", s->reverse, "progress", (double)s->progress, "speed",
                         (double)s->speed, "sigma", (double)s->sigma, "ceiling",
                         (double)s->ceiling, "triggers", s->triggers,
                         "changes", s->changes, "last", (double)s->last[0],
                         (double)s->last[1], "reset", s->reset, "pending", s->pending);
}

static PyMethodDef Machine_methods[] = {
    {"begin_drive", (PyCFunction)Machine_begin_drive, METH_O, "begin_drive(reverse) -> code"},
    {"begin_turn", (PyCFunction)Machine_begin_turn, METH_VARARGS,
     "begin_turn(point, heading, target) -> code"},
    {"prepare", (PyCFunction)Machine_prepare, METH_VARARGS,
     "prepare(pose, request, rows, first, points, ds, preview) -> (code, result, plan)"},
    {"finish", (PyCFunction)Machine_finish, METH_VARARGS,
     "finish(command, recovered, saturated) -> (code, result)"},
    {"state", (PyCFunction)Machine_state, METH_NOARGS, "the machine's state as a dict"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject MachineType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "rlmpc._native.following.Machine",
    .tp_basicsize = sizeof(Machine),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The per-step mode machine of a followed path (controller/following.c).",
    .tp_methods = Machine_methods,
    .tp_new = Machine_new,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "following", "The C mode machine of a followed path.", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_following(void) {
    PyObject *m;
    if (PyType_Ready(&MachineType) < 0) return NULL;
    m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&MachineType);
    if (PyModule_AddObject(m, "Machine", (PyObject *)&MachineType) < 0) {
        Py_DECREF(&MachineType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
