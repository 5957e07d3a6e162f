/* The scalar fields of a design value (rlmpc.control.design, rlmpc.control.following_design)
   read by the native bindings (stepmodule.c, followingmodule.c): an attribute of the value,
   or an entry of a dict of its fields. `what` names the value in the messages, e.g.
   "controller spec". */
#ifndef RLMPC_DESIGN_FIELDS_H
#define RLMPC_DESIGN_FIELDS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

/* The field `name`: a new reference, or NULL with ValueError naming the field. */
PyObject *rlmpc_design_field(PyObject *value, const char *name, const char *what);

/* An integer field in [0, max]; 0, or -1 with ValueError naming the field and its value. */
int rlmpc_design_int(PyObject *value, const char *name, long max, const char *what, int *out);

/* A finite real field (as the design value refuses NaN and inf, rlmpc.control.layout); 0, or
   -1 with ValueError naming the field. */
int rlmpc_design_real(PyObject *value, const char *name, const char *what, double *out);

#endif
