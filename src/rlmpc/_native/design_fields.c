/* Reading a design value's scalar fields (design_fields.h). */
#include "design_fields.h"

#include <math.h>

PyObject *rlmpc_design_field(PyObject *value, const char *name, const char *what) {
    PyObject *v;
    if (PyDict_Check(value)) {
        v = PyDict_GetItemString(value, name);
        Py_XINCREF(v);
    } else {
        v = PyObject_GetAttrString(value, name);
        if (v == NULL && !PyErr_ExceptionMatches(PyExc_AttributeError)) return NULL;
        PyErr_Clear();
    }
    if (v == NULL) PyErr_Format(PyExc_ValueError, "%s lacks '%s'", what, name);
    return v;
}

int rlmpc_design_int(PyObject *value, const char *name, long max, const char *what, int *out) {
    PyObject *v = rlmpc_design_field(value, name, what);
    long read;
    if (v == NULL) return -1;
    read = PyLong_AsLong(v);
    Py_DECREF(v);
    if (read == -1 && PyErr_Occurred()) return -1;
    if (read < 0 || read > max) {
        PyErr_Format(PyExc_ValueError, "%s '%s' = %ld is out of range", what, name, read);
        return -1;
    }
    *out = (int)read;
    return 0;
}

int rlmpc_design_real(PyObject *value, const char *name, const char *what, double *out) {
    PyObject *v = rlmpc_design_field(value, name, what);
    double read;
    if (v == NULL) return -1;
    read = PyFloat_AsDouble(v);
    Py_DECREF(v);
    if (read == -1.0 && PyErr_Occurred()) return -1;
    if (!isfinite(read)) {
        PyErr_Format(PyExc_ValueError, "%s '%s' must be a finite real number", what, name);
        return -1;
    }
    *out = read;
    return 0;
}
