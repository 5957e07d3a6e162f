/* Checked Python buffers (buffers.h). */
#include "loop/buffers.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

void rlmpc_release_held(rlmpc_held *h) {
    int i;
    for (i = 0; i < h->held; ++i) PyBuffer_Release(&h->views[i]);
    h->held = 0;
}

/* A C-contiguous buffer of `format` ("d", "i" or "q") holding exactly rows x width entries
   (a 2-D view when width > 0, else 1-D of rows). */
Py_buffer *rlmpc_take_exact(rlmpc_held *h, PyObject *obj, const char *format, Py_ssize_t rows,
                             Py_ssize_t width, int writable, const char *name) {
    if (h->held >= RLMPC_MAX_VIEWS) {
        PyErr_SetString(PyExc_SystemError, "an entry point holds more buffers than "
                        "RLMPC_MAX_VIEWS");
        return NULL;
    }
    Py_buffer *view = &h->views[h->held];
    const Py_ssize_t itemsize = format[0] == 'i' ? 4 : 8;
    const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND | (writable ? PyBUF_WRITABLE : 0);
    const Py_ssize_t count = width > 0 ? rows * width : rows;
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous%s array", name,
                     writable ? " writable" : "");
        return NULL;
    }
    h->written[h->held] = writable;
    h->held += 1;
    if (view->itemsize != itemsize || view->format == NULL ||
        !(strcmp(view->format, format) == 0 ||
          (format[0] == 'q' && strcmp(view->format, "l") == 0 && sizeof(long) == 8))) {
        PyErr_Format(PyExc_TypeError, "%s must hold %s entries", name,
                     format[0] == 'd' ? "float64" : format[0] == 'i' ? "int32" : "int64");
        return NULL;
    }
    if (view->len != count * itemsize || (width > 0 && !(view->ndim == 2 &&
                                                        view->shape[1] == width))) {
        PyErr_Format(PyExc_ValueError, "%s must hold %zd entries%s", name, count,
                     width > 0 ? " in rows of its width" : "");
        return NULL;
    }
    return view;
}

/* A C-contiguous buffer of `format` ("d" or "q") with `ndim` dimensions, of any length. */
Py_buffer *rlmpc_take_any(rlmpc_held *h, PyObject *obj, const char *format, int ndim,
                           const char *name) {
    if (h->held >= RLMPC_MAX_VIEWS) {
        PyErr_SetString(PyExc_SystemError, "an entry point holds more buffers than "
                        "RLMPC_MAX_VIEWS");
        return NULL;
    }
    Py_buffer *view = &h->views[h->held];
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) < 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous array", name);
        return NULL;
    }
    h->written[h->held] = 0;
    h->held += 1;
    if (view->ndim != ndim || view->itemsize != 8 || view->format == NULL ||
        !(strcmp(view->format, format) == 0 ||
          (format[0] == 'q' && strcmp(view->format, "l") == 0 && sizeof(long) == 8))) {
        PyErr_Format(PyExc_TypeError, "%s must be a %d-D %s array", name, ndim,
                     format[0] == 'd' ? "float64" : "int64");
        return NULL;
    }
    return view;
}

/* Whether the first `count` entries of a float64 buffer (all when count < 0) are finite. */
int rlmpc_finite_entries(const Py_buffer *view, Py_ssize_t count, const char *name) {
    const double *x = (const double *)view->buf;
    Py_ssize_t i;
    char message[160];
    if (count < 0 || count > view->len / 8) count = view->len / 8;
    for (i = 0; i < count; ++i)
        if (!isfinite(x[i])) {
            snprintf(message, sizeof(message), "%s must be finite (entry %zd is %g)", name, i,
                     x[i]);
            PyErr_SetString(PyExc_ValueError, message);
            return 0;
        }
    return 1;
}

int rlmpc_overlap(const Py_buffer *a, const Py_buffer *b) {
    const char *x = (const char *)a->buf, *y = (const char *)b->buf;
    return a->len > 0 && b->len > 0 && x < y + b->len && y < x + a->len;
}

int rlmpc_check_no_aliasing(const rlmpc_held *h, const char *what) {
    int i, j;
    for (i = 0; i < h->held; ++i)
        for (j = 0; j < h->held; ++j)
            if (i != j && (h->written[i] || h->written[j]) &&
                rlmpc_overlap(&h->views[i], &h->views[j])) {
                PyErr_Format(PyExc_ValueError, "%s must not share memory with any other "
                             "argument", what);
                return -1;
            }
    return 0;
}
