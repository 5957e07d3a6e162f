/* The ControlStep a native step returns, built in C (step_record.h). */
#include "step_record.h"

#include <string.h>

static void release_block(StepRecord *record) {
    if (record->block != NULL) {
        PyBuffer_Release(&record->view);
        Py_CLEAR(record->block);
    }
    record->rows = record->next = 0;
}

void step_record_clear(StepRecord *record) {
    release_block(record);
    Py_CLEAR(record->step_type);
    Py_CLEAR(record->statuses);
    Py_CLEAR(record->sources);
    Py_CLEAR(record->factory);
    Py_CLEAR(record->array_type);
    record->vectors = 0;
}

int step_record_bind(StepRecord *record, PyObject *const *args, Py_ssize_t nargs,
                     int outputs) {
    PyObject *type, *statuses, *sources, *factory, *array_type;
    long vectors;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "record_steps(step_type, statuses, sources, vectors, "
                        "factory, array_type)");
        return -1;
    }
    type = args[0]; statuses = args[1]; sources = args[2]; factory = args[4];
    array_type = args[5];
    if (!PyType_Check(array_type)) {
        PyErr_SetString(PyExc_TypeError, "array_type must be a type (numpy.ndarray)");
        return -1;
    }
    /* a tuple subclass without items of its own: tp_alloc(type, n) makes an n-tuple of it */
    if (!PyType_Check(type) || !PyType_IsSubtype((PyTypeObject *)type, &PyTuple_Type) ||
        ((PyTypeObject *)type)->tp_itemsize != PyTuple_Type.tp_itemsize) {
        PyErr_SetString(PyExc_TypeError, "step_type must be a tuple subclass (ControlStep)");
        return -1;
    }
    if (!PyTuple_CheckExact(statuses) || !PyTuple_CheckExact(sources) ||
        PyTuple_GET_SIZE(statuses) < 1 || PyTuple_GET_SIZE(sources) < 1) {
        PyErr_SetString(PyExc_TypeError, "statuses and sources must be non-empty tuples");
        return -1;
    }
    if (!PyCallable_Check(factory)) {
        PyErr_SetString(PyExc_TypeError, "factory must be callable");
        return -1;
    }
    vectors = PyLong_AsLong(args[3]);
    if (vectors == -1 && PyErr_Occurred()) return -1;
    if ((vectors != 2 && vectors != 3) || 2 * vectors > outputs) {
        PyErr_Format(PyExc_ValueError, "vectors must be 2 or 3 and at most half the step's "
                     "%d outputs, got %ld", outputs, vectors);
        return -1;
    }
    step_record_clear(record);
    Py_INCREF(type); record->step_type = (PyTypeObject *)type;
    Py_INCREF(statuses); record->statuses = statuses;
    Py_INCREF(sources); record->sources = sources;
    Py_INCREF(factory); record->factory = factory;
    Py_INCREF(array_type); record->array_type = (PyTypeObject *)array_type;
    record->vectors = (int)vectors;
    return 0;
}

/* Take the factory's new block as the current one: 0, or -1 (the current one kept). */
static int new_block(StepRecord *record) {
    Py_buffer view;
    PyObject *block = PyObject_CallNoArgs(record->factory);
    if (block == NULL) return -1;
    if (PyObject_GetBuffer(block, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE |
                           PyBUF_FORMAT | PyBUF_ND) < 0) {
        Py_DECREF(block);
        return -1;
    }
    if (view.format == NULL || strcmp(view.format, "d") != 0 || view.itemsize != 8 ||
        view.ndim != 2 || view.shape[1] != 2 || view.shape[0] < record->vectors) {
        PyBuffer_Release(&view);
        Py_DECREF(block);
        PyErr_SetString(PyExc_ValueError, "the factory's block must be a C-contiguous "
                        "writable float64 array of shape (rows, 2), rows >= 3");
        return -1;
    }
    release_block(record);
    record->block = block;
    record->view = view;
    record->rows = view.shape[0];
    record->next = 0;
    return 0;
}

int step_record_error(const StepRecord *record, PyObject *obj, double e[RLMPC_STATES]) {
    Py_buffer view;
    int fits;
    if (record->array_type == NULL || Py_TYPE(obj) != record->array_type) return 0;
    if (PyObject_GetBuffer(obj, &view, PyBUF_STRIDES | PyBUF_FORMAT) < 0) return -1;
    fits = view.ndim == 1 && view.shape[0] == RLMPC_STATES && view.itemsize == 8 &&
           view.strides[0] == 8 && view.format != NULL && strcmp(view.format, "d") == 0;
    if (fits) memcpy(e, view.buf, RLMPC_STATES * sizeof(double));
    PyBuffer_Release(&view);
    return fits;
}

int step_record_ready(StepRecord *record) {
    if (record->vectors == 0) {
        PyErr_SetString(PyExc_RuntimeError, "step_record before record_steps");
        return -1;
    }
    if (record->block != NULL && record->rows - record->next >= record->vectors) return 0;
    return new_block(record);
}

PyObject *step_record_build(StepRecord *record, const rlmpc_step_result *result) {
    PyObject *items[STEP_RECORD_FIELDS], *step;
    double *rows = (double *)record->view.buf + 2 * record->next;
    int i;
    if (result->status < 0 || result->status >= PyTuple_GET_SIZE(record->statuses) ||
        result->source < 0 || result->source >= PyTuple_GET_SIZE(record->sources)) {
        PyErr_Format(PyExc_SystemError, "the step returned status %d, source %d",
                     result->status, result->source);
        return NULL;
    }
    for (i = 0; i < 2 * record->vectors; ++i) rows[i] = (double)result->outputs[i];
    memset(items, 0, sizeof(items));
    for (i = 0; i < record->vectors; ++i) { /* w, u (and u_bar): views of rows of the block */
        items[i] = PySequence_GetItem(record->block, record->next + i);
        if (items[i] == NULL) goto failed;
    }
    record->next += record->vectors; /* those rows are the step's from here on */
    if (record->vectors == 2) { /* LMPC: u_bar is u, the same array */
        Py_INCREF(items[1]);
        items[2] = items[1];
    }
    items[3] = PyTuple_GET_ITEM(record->statuses, result->status);
    Py_INCREF(items[3]);
    items[4] = PyTuple_GET_ITEM(record->sources, result->source);
    Py_INCREF(items[4]);
    items[5] = PyLong_FromLong(result->iterations);
    items[6] = PyFloat_FromDouble((double)result->solve_time);
    items[7] = PyBool_FromLong(result->saturated == 1);
    items[8] = PyBool_FromLong(result->recovered == 1);
    if (items[5] == NULL || items[6] == NULL) goto failed;
    step = record->step_type->tp_alloc(record->step_type, STEP_RECORD_FIELDS);
    if (step == NULL) goto failed;
    for (i = 0; i < STEP_RECORD_FIELDS; ++i) PyTuple_SET_ITEM(step, i, items[i]); /* stolen */
    return step;
failed:
    for (i = 0; i < STEP_RECORD_FIELDS; ++i) Py_XDECREF(items[i]);
    return NULL;
}
