/* The slip-estimating controller's step in one C call (estimating_step.h). */
#include "estimating_step.h"

#include <math.h>
#include <string.h>

#include "slip_observe.h"

/* The observe function of the recursion type seen last (a cache: the capsule is asked for
   only when the type changes, e.g. a second build of the slip module). A stale hit (a freed
   type whose address a new one took) is harmless: the function lives in an extension module,
   which is never unloaded, and checks the recursion's type itself before it reads it. */
static PyTypeObject *observe_type = NULL;
static const SlipObserveApi *observe_of_type = NULL;

static const SlipObserveApi *observe_api(PyObject *recursion) {
    PyObject *capsule;
    const SlipObserveApi *api;
    if (Py_TYPE(recursion) == observe_type) return observe_of_type;
    capsule = PyObject_CallMethod(recursion, "observe_api", NULL);
    if (capsule == NULL) {
        if (PyErr_ExceptionMatches(PyExc_AttributeError)) {
            PyErr_Clear();
            PyErr_Format(PyExc_TypeError, "step_estimating: the recursion must be a "
                         "rlmpc._native.slip.Recursion, got %.80s", Py_TYPE(recursion)->tp_name);
        }
        return NULL;
    }
    api = PyCapsule_GetPointer(capsule, SLIP_OBSERVE_API); /* NULL, ValueError: another name */
    Py_DECREF(capsule);
    if (api == NULL) return NULL;
    observe_type = Py_TYPE(recursion); /* compared, never dereferenced */
    observe_of_type = api;
    return api;
}

/* n real numbers of a tuple or list into out: 0, or -1 with TypeError naming `what`. */
static int read_reals(PyObject *obj, Py_ssize_t n, const char *what, double *out) {
    Py_ssize_t i;
    PyObject *item;
    if ((!PyTuple_Check(obj) && !PyList_Check(obj)) || PySequence_Fast_GET_SIZE(obj) != n) {
        PyErr_Format(PyExc_TypeError, "step_estimating: %s must be a tuple or list of %zd "
                     "numbers, got %.80s", what, n, Py_TYPE(obj)->tp_name);
        return -1;
    }
    for (i = 0; i < n; ++i) {
        item = PySequence_Fast_GET_ITEM(obj, i);
        if (PyFloat_CheckExact(item)) {
            out[i] = PyFloat_AS_DOUBLE(item);
            continue;
        }
        if (!PyFloat_Check(item) && !PyLong_Check(item)) {
            PyErr_Format(PyExc_TypeError, "step_estimating: %s must hold numbers, got %.80s",
                         what, Py_TYPE(item)->tp_name);
            return -1;
        }
        out[i] = PyFloat_AsDouble(item);
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

PyObject *estimating_step(rlmpc_workspace *ws, StepRecord *record, PyObject *const *args,
                          Py_ssize_t nargs) {
    double observed[8], design[2], band, slip[2];
    const SlipObserveApi *api;
    rlmpc_step_result result;
    int code, armed, i;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "step_estimating(recursion, e, reference, design, "
                        "band, armed)");
        return NULL;
    }
    api = observe_api(args[0]);
    if (api == NULL) return NULL;
    code = step_record_error(record, args[1], observed); /* e into observed[0..2] */
    if (code < 0) return NULL;
    if (code == 0 || !isfinite(observed[0]) || !isfinite(observed[1]) ||
        !isfinite(observed[2]))
        return Py_NewRef(Py_NotImplemented); /* refused in Python, before anything changes */
    if (read_reals(args[2], 3, "reference", observed + 3) < 0 ||
        read_reals(args[3], 2, "design", design) < 0)
        return NULL;
    if (!PyFloat_Check(args[4])) {
        PyErr_Format(PyExc_TypeError, "step_estimating: band must be a float, got "
                     "%.80s", Py_TYPE(args[4])->tp_name);
        return NULL;
    }
    band = PyFloat_AS_DOUBLE(args[4]);
    if (!PyBool_Check(args[5])) {
        PyErr_Format(PyExc_TypeError, "step_estimating: armed must be a bool, got %.80s",
                     Py_TYPE(args[5])->tp_name);
        return NULL;
    }
    armed = args[5] == Py_True;
    if (step_record_ready(record) < 0) return NULL; /* room for the step, before observing */
    /* the wheel speeds applied since the last observed pose: the command applied last */
    for (i = 0; i < RLMPC_INPUTS; ++i) observed[6 + i] = (double)ws->previous[i];
    if (api->observe(args[0], observed, slip) < 0) return NULL;
    if (armed && (fabs(slip[0] - design[0]) > band || fabs(slip[1] - design[1]) > band))
        return Py_BuildValue("(dd)", slip[0], slip[1]); /* the caller re-designs, then steps */
    memset(&result, 0, sizeof(result));
    code = rlmpc_step(ws, observed, &result); /* observed[0..2] is e */
    if (code != RLMPC_OK) return PyLong_FromLong(code);
    return step_record_build(record, &result);
}
