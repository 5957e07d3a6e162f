/*
 * rlmpc._native.gauge: the gauge of loop/gauge.h for Python
 * (rlmpc.sets.gauge_table).
 *
 *   polar_gauge(out, ys, points, offsets, neighbours, seeds, extras):
 *       out[p] = max_v points[v] . ys[p] by climbing the table's graph, each climb starting
 *       also where the previous point's ended (consecutive points of a run lie close).
 *
 * Every argument is checked (gauge_binding.h): C-contiguous buffers of float64 (the
 * indices: int64) with fitting shapes, finite points, indices that are vertices, and an
 * out that shares no memory with the rest. A bad argument is a TypeError or ValueError
 * naming it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "gauge_binding.h"

typedef struct {
    Py_buffer views[7];
    int held;
} Views;

static void release(Views *v) {
    int i;
    for (i = 0; i < v->held; ++i) PyBuffer_Release(&v->views[i]);
    v->held = 0;
}

/* A C-contiguous buffer of `ndim` dimensions and format "d" (or "q" when integer). */
static Py_buffer *take(Views *v, PyObject *obj, int ndim, int integer, int writable,
                       const char *name) {
    Py_buffer *view = &v->views[v->held];
    const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous%s %s array", name,
                     writable ? " writable" : "", integer ? "int64" : "float64");
        return NULL;
    }
    v->held += 1;
    if (view->ndim != ndim || view->itemsize != 8 || view->format == NULL ||
        !(strcmp(view->format, integer ? "q" : "d") == 0 ||
          (integer && strcmp(view->format, "l") == 0 && sizeof(long) == 8))) {
        PyErr_Format(PyExc_TypeError, "%s must be a %d-D %s array", name, ndim,
                     integer ? "int64" : "float64");
        return NULL;
    }
    return view;
}

static PyObject *polar_gauge(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    Views v = {.held = 0};
    Py_buffer *out, *ys, *points, *offsets, *neighbours, *seeds, *extras;
    rlmpc_gauge_table table;
    Py_ssize_t p, count;
    int i;
    (void)module;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError,
                        "polar_gauge(out, ys, points, offsets, neighbours, seeds, extras)");
        return NULL;
    }
    if ((out = take(&v, args[0], 1, 0, 1, "out")) == NULL ||
        (ys = take(&v, args[1], 2, 0, 0, "ys")) == NULL ||
        (points = take(&v, args[2], 2, 0, 0, "points")) == NULL ||
        (offsets = take(&v, args[3], 1, 1, 0, "offsets")) == NULL ||
        (neighbours = take(&v, args[4], 1, 1, 0, "neighbours")) == NULL ||
        (seeds = take(&v, args[5], 1, 1, 0, "seeds")) == NULL ||
        (extras = take(&v, args[6], 1, 1, 0, "extras")) == NULL) {
        release(&v);
        return NULL;
    }
    if (rlmpc_gauge_table_from(&table, points, offsets, neighbours, seeds, extras) < 0) {
        release(&v);
        return NULL;
    }
    count = ys->shape[0];
    if (ys->shape[1] != table.dim || out->shape[0] != count) {
        PyErr_Format(PyExc_ValueError, "ys (%zd, %zd) and out (%zd) do not fit a table of %d "
                     "coordinates", count, ys->shape[1], out->shape[0], table.dim);
        release(&v);
        return NULL;
    }
    for (i = 1; i < 7; ++i) { /* out is written point by point: it must not alias a read */
        const char *o = (const char *)out->buf, *b = (const char *)v.views[i].buf;
        if (out->len > 0 && v.views[i].len > 0 && o < b + v.views[i].len && b < o + out->len) {
            PyErr_SetString(PyExc_ValueError, "out must not overlap ys or the table");
            release(&v);
            return NULL;
        }
    }
    {
        const double *y = (const double *)ys->buf;
        double *value = (double *)out->buf;
        long long hint = -1;
        Py_BEGIN_ALLOW_THREADS
        for (p = 0; p < count; ++p) value[p] = rlmpc_gauge(&table, y + p * table.dim, &hint);
        Py_END_ALLOW_THREADS
    }
    release(&v);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"polar_gauge", (PyCFunction)(void (*)(void))polar_gauge, METH_FASTCALL,
     "polar_gauge(out, ys, points, offsets, neighbours, seeds, extras): out[p] = max over "
     "rows v of points[v] . ys[p] (NaN for a NaN in the point)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "rlmpc._native.gauge", "The tube gauge by climbing the polar polytope.", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_gauge(void) { return PyModule_Create(&module); }
