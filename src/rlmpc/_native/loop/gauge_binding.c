/* The gauge table of loop/gauge.h read from Python buffers, checked (gauge_binding.h). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "gauge_binding.h"

/* Whether every one of the count indices lies in [0, limit). */
static int indices_within(const long long *index, Py_ssize_t count, long long limit) {
    Py_ssize_t i;
    for (i = 0; i < count; ++i)
        if (index[i] < 0 || index[i] >= limit) return 0;
    return 1;
}

int rlmpc_gauge_table_from(rlmpc_gauge_table *table, const Py_buffer *points,
                           const Py_buffer *offsets, const Py_buffer *neighbours,
                           const Py_buffer *seeds, const Py_buffer *extras) {
    const Py_ssize_t v = points->shape[0], n = points->shape[1], edges = neighbours->shape[0];
    const long long *o = (const long long *)offsets->buf;
    const double *x = (const double *)points->buf;
    Py_ssize_t i;
    if (n < 1 || n > RLMPC_GAUGE_MAX_DIM || v < 1 || offsets->shape[0] != v + 1 ||
        seeds->shape[0] < 1) {
        PyErr_Format(PyExc_ValueError, "the gauge table does not fit: points (%zd, %zd) (at "
                     "least 1 of 1 to %d coordinates), offsets (%zd) (points + 1), seeds (%zd) "
                     "(at least 1)", v, n, RLMPC_GAUGE_MAX_DIM, offsets->shape[0],
                     seeds->shape[0]);
        return -1;
    }
    if (o[0] != 0 || o[v] != (long long)edges) {
        PyErr_Format(PyExc_ValueError, "offsets must run from 0 to the %zd neighbours, got "
                     "%lld to %lld", edges, o[0], o[v]);
        return -1;
    }
    for (i = 0; i < v; ++i)
        if (o[i + 1] < o[i]) {
            PyErr_Format(PyExc_ValueError, "offsets must not decrease (entry %zd)", i + 1);
            return -1;
        }
    if (!indices_within((const long long *)neighbours->buf, edges, v) ||
        !indices_within((const long long *)seeds->buf, seeds->shape[0], v) ||
        !indices_within((const long long *)extras->buf, extras->shape[0], v)) {
        PyErr_Format(PyExc_ValueError, "the gauge table's neighbours, seeds and extras must "
                     "be vertices, 0 to %zd", v - 1);
        return -1;
    }
    for (i = 0; i < v * n; ++i)
        if (!isfinite(x[i])) {
            PyErr_Format(PyExc_ValueError, "the gauge table's points must be finite (entry "
                         "%zd is not)", i);
            return -1;
        }
    table->dim = (int)n;
    table->vertices = v;
    table->points = x;
    table->offsets = o;
    table->neighbours = (const long long *)neighbours->buf;
    table->seed_count = seeds->shape[0];
    table->seeds = (const long long *)seeds->buf;
    table->extra_count = extras->shape[0];
    table->extras = (const long long *)extras->buf;
    return 0;
}
