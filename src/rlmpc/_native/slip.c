/*
 * The slip estimator's recursion (rlmpc.model.estimation) in C, for the per-step path.
 *
 *   Recursion(radius, half_track, ts, forgetting, max_slip)
 *   .reset(s_l, s_r, p_l, p_r, slip_l, slip_r)   the state (sums S_j, P_j and the estimate)
 *   .update(x0, y0, t0, x1, y1, t1, w_l, w_r) -> (i_l, i_r)   one sample
 *   .observe(e_x, e_y, e_theta, x_r, y_r, theta_r, w_l, w_r) -> (i_l, i_r)   the pose
 *       q = q_r - R(theta)^T e (theta = theta_r - e_theta) of a measured error e against the
 *       reference pose q_r; one update from the pose observed last (none after a reset)
 *   .slip() -> (i_l, i_r),  .bounded() -> bool (the last update held an estimate at a
 *   bound),  .state() -> (S_l, S_r, P_l, P_r)
 *   .observe_api() -> a capsule of observe as a C function (slip_observe.h), through which
 *       the C step observes and steps in one call (estimating_step.c)
 *
 * The arithmetic is the Python reference's (SlipEstimator.update_scalars), operation for
 * operation and in the same order, so both give the same numbers to the last bit:
 *
 *   turn  = (t1 - t0 + pi) mod 2 pi - pi          (Python's float %, sign of the divisor)
 *   c     = (x1 - x0) cos(t0 + turn/2) + (y1 - y0) sin(t0 + turn/2)
 *   v     = c / (Ts sinc(turn/2)),  omega = turn / Ts
 *   S_j   = lambda S_j + phi_j^2,  P_j = lambda P_j + phi_j v_j,  i_j = 1 - P_j / S_j
 *   with phi_j = r w_j, v_l = v - omega h/2, v_r = v + omega h/2,
 *
 * and an estimate outside [0, max_slip] (or NaN) held at the bound, P_j = S_j (1 - i_j).
 * It is built without floating-point contraction (-ffp-contract=off in setup.py): a fused
 * multiply-add would round once where Python rounds twice.
 *
 * Invariant: every argument is read as a float before anything changes, so a refused call
 * (a wrong count, a non-number, a non-finite state or parameter) leaves the state as it was.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "slip_observe.h"

typedef struct {
    PyObject_HEAD
    double radius, half_track, ts, forgetting, max_slip;
    double s[2], p[2], slip[2];
    double pose[3];  /* the pose observe() saw last, if has_pose */
    int has_pose, bounded;
} Recursion;

/* Read n arguments as doubles into out; a TypeError naming the method and the argument. */
static int read_doubles(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t n,
                        const char *method, const char *const *names, double *out) {
    if (nargs != n) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd numbers, got %zd", method, n, nargs);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        if (!PyFloat_Check(args[i]) && !PyLong_Check(args[i])) {
            PyErr_Format(PyExc_TypeError, "%s: %s must be a real number, got %.80s", method,
                         names[i], Py_TYPE(args[i])->tp_name);
            return -1;
        }
        out[i] = PyFloat_AsDouble(args[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;  /* an int too large for a double */
    }
    return 0;
}

/* 0 if value is finite and > 0; else a ValueError naming it. */
static int positive(double value, const char *name) {
    if (isfinite(value) && value > 0.0) return 0;
    PyObject *got = PyFloat_FromDouble(value);
    if (got != NULL) {
        PyErr_Format(PyExc_ValueError, "%s must be finite and > 0, got %R", name, got);
        Py_DECREF(got);
    }
    return -1;
}

/* 0 if value lies in (0, 1] (closed) or (0, 1); else a ValueError naming it. */
static int within(double value, const char *name, int closed) {
    if (value > 0.0 && (closed ? value <= 1.0 : value < 1.0)) return 0;  /* NaN fails */
    PyObject *got = PyFloat_FromDouble(value);
    if (got != NULL) {
        PyErr_Format(PyExc_ValueError, "%s must lie in (0, 1%s, got %R", name,
                     closed ? "]" : ")", got);
        Py_DECREF(got);
    }
    return -1;
}

static int recursion_init(Recursion *self, PyObject *args, PyObject *kwargs) {
    static char *keywords[] = {"radius", "half_track", "ts", "forgetting", "max_slip", NULL};
    double radius, half_track, ts, forgetting, max_slip;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "ddddd", keywords, &radius, &half_track,
                                     &ts, &forgetting, &max_slip))
        return -1;
    if (positive(radius, "radius") < 0 || positive(half_track, "half_track") < 0 ||
        positive(ts, "ts") < 0 || within(forgetting, "forgetting", 1) < 0 ||
        within(max_slip, "max_slip", 0) < 0)
        return -1;
    self->radius = radius;
    self->half_track = half_track;
    self->ts = ts;
    self->forgetting = forgetting;
    self->max_slip = max_slip;
    /* the state of a prior of zero weight at zero slip until reset gives one */
    self->s[0] = self->s[1] = 1.0;
    self->p[0] = self->p[1] = 1.0;
    self->slip[0] = self->slip[1] = 0.0;
    self->has_pose = self->bounded = 0;
    return 0;
}

static PyObject *recursion_reset(Recursion *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char *const names[] = {"s_l", "s_r", "p_l", "p_r", "slip_l", "slip_r"};
    double v[6];
    if (read_doubles(args, nargs, 6, "reset", names, v) < 0) return NULL;
    for (int i = 0; i < 6; ++i) {
        if (!isfinite(v[i]) || (i < 2 && !(v[i] > 0.0))) {
            PyErr_Format(PyExc_ValueError, "reset: %s must be finite%s, got %R", names[i],
                         i < 2 ? " and > 0" : "", args[i]);
            return NULL;
        }
    }
    self->s[0] = v[0];
    self->s[1] = v[1];
    self->p[0] = v[2];
    self->p[1] = v[3];
    self->slip[0] = v[4];
    self->slip[1] = v[5];
    self->has_pose = self->bounded = 0;
    Py_RETURN_NONE;
}

/* Python's float x % y for y != 0: fmod's result moved to the sign of y (CPython's
 * float_rem), a zero remainder carrying y's sign. */
static double python_mod(double x, double y) {
    double mod = fmod(x, y);
    if (mod) {
        if ((y < 0.0) != (mod < 0.0)) mod += y;
    } else {
        mod = copysign(0.0, y);
    }
    return mod;
}

/* Hold one wheel's estimate in [0, max_slip]; the held value becomes the state. */
static int hold(Recursion *self, int j, double *estimate) {
    if (0.0 <= *estimate && *estimate <= self->max_slip) return 0;  /* NaN: held too */
    *estimate = *estimate < 0.0 ? 0.0 : self->max_slip;
    self->p[j] = self->s[j] * (1.0 - *estimate);
    return 1;
}

/* One sample from pose 0 to pose 1 under the wheel speeds w (SlipEstimator.update_scalars). */
static void advance(Recursion *self, double x0, double y0, double t0, double x1, double y1,
                    double t1, double w_l, double w_r) {
    const double two_pi = 2.0 * M_PI;
    /* the arc from pose 0 to pose 1 (_arc_velocity) */
    double turn = python_mod(t1 - t0 + M_PI, two_pi) - M_PI;
    double mid = t0 + 0.5 * turn;
    double chord = (x1 - x0) * cos(mid) + (y1 - y0) * sin(mid);
    double half = 0.5 * turn;
    double sinc = fabs(half) > 1e-9 ? sin(half) / half : 1.0 - half * half / 6.0;
    double v = chord / (self->ts * sinc), omega = turn / self->ts;
    /* one scalar recursion per wheel */
    double spin = omega * self->half_track, lam = self->forgetting, r = self->radius;
    double phi = r * w_l;
    self->s[0] = lam * self->s[0] + phi * phi;
    self->p[0] = lam * self->p[0] + phi * (v - spin);
    double left = 1.0 - self->p[0] / self->s[0];
    phi = r * w_r;
    self->s[1] = lam * self->s[1] + phi * phi;
    self->p[1] = lam * self->p[1] + phi * (v + spin);
    double right = 1.0 - self->p[1] / self->s[1];
    int bounded = hold(self, 0, &left);
    bounded |= hold(self, 1, &right);
    self->slip[0] = left;
    self->slip[1] = right;
    self->bounded = bounded;
}

static PyObject *recursion_update(Recursion *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char *const names[] = {"x0", "y0", "t0", "x1", "y1", "t1", "w_l", "w_r"};
    double a[8];
    if (read_doubles(args, nargs, 8, "update", names, a) < 0) return NULL;
    advance(self, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]);
    return Py_BuildValue("(dd)", self->slip[0], self->slip[1]);
}

/* The pose of the measured error a[0..2] against the reference pose a[3..5], and one sample
   from the pose observed last under the wheel speeds a[6..7] (Recursion.observe). */
static void observe_pose(Recursion *self, const double a[8]) {
    const double ex = a[0], ey = a[1];
    double theta = a[5] - a[2];
    double c = cos(theta), s = sin(theta);
    double x = a[3] - (c * ex - s * ey), y = a[4] - (s * ex + c * ey);
    if (self->has_pose)
        advance(self, self->pose[0], self->pose[1], self->pose[2], x, y, theta, a[6], a[7]);
    self->pose[0] = x;
    self->pose[1] = y;
    self->pose[2] = theta;
    self->has_pose = 1;
}

static PyObject *recursion_observe(Recursion *self, PyObject *const *args, Py_ssize_t nargs) {
    static const char *const names[] = {"e_x", "e_y", "e_theta", "x_r", "y_r", "theta_r",
                                        "w_l", "w_r"};
    double a[8];
    if (read_doubles(args, nargs, 8, "observe", names, a) < 0) return NULL;
    observe_pose(self, a);
    return Py_BuildValue("(dd)", self->slip[0], self->slip[1]);
}

static PyTypeObject RecursionType;

/* observe_pose for a C caller (slip_observe.h). */
static int observe_object(PyObject *recursion, const double a[8], double slip[2]) {
    Recursion *self;
    if (!PyObject_TypeCheck(recursion, &RecursionType)) {
        PyErr_Format(PyExc_TypeError, "the recursion must be a rlmpc._native.slip.Recursion, "
                     "got %.80s", Py_TYPE(recursion)->tp_name);
        return -1;
    }
    self = (Recursion *)recursion;
    observe_pose(self, a);
    slip[0] = self->slip[0];
    slip[1] = self->slip[1];
    return 0;
}

static const SlipObserveApi observe_api = {observe_object};

static PyObject *recursion_observe_api(PyObject *self, PyObject *unused) {
    (void)self;
    (void)unused;
    return PyCapsule_New((void *)&observe_api, SLIP_OBSERVE_API, NULL);
}

static PyObject *recursion_slip(Recursion *self, PyObject *unused) {
    (void)unused;
    return Py_BuildValue("(dd)", self->slip[0], self->slip[1]);
}

static PyObject *recursion_bounded(Recursion *self, PyObject *unused) {
    (void)unused;
    return PyBool_FromLong(self->bounded);
}

static PyObject *recursion_state(Recursion *self, PyObject *unused) {
    (void)unused;
    return Py_BuildValue("(dddd)", self->s[0], self->s[1], self->p[0], self->p[1]);
}

static PyMethodDef recursion_methods[] = {
    {"reset", (PyCFunction)(void (*)(void))recursion_reset, METH_FASTCALL,
     "reset(s_l, s_r, p_l, p_r, slip_l, slip_r): the state."},
    {"update", (PyCFunction)(void (*)(void))recursion_update, METH_FASTCALL,
     "update(x0, y0, t0, x1, y1, t1, w_l, w_r) -> (i_l, i_r): one sample."},
    {"observe", (PyCFunction)(void (*)(void))recursion_observe, METH_FASTCALL,
     "observe(e_x, e_y, e_theta, x_r, y_r, theta_r, w_l, w_r) -> (i_l, i_r): the pose of a "
     "measured error, and one sample from the pose observed last."},
    {"bounded", (PyCFunction)recursion_bounded, METH_NOARGS,
     "bounded() -> bool: the last update held an estimate at a bound."},
    {"slip", (PyCFunction)recursion_slip, METH_NOARGS, "slip() -> (i_l, i_r)."},
    {"state", (PyCFunction)recursion_state, METH_NOARGS, "state() -> (S_l, S_r, P_l, P_r)."},
    {"observe_api", (PyCFunction)recursion_observe_api, METH_NOARGS,
     "observe_api() -> a capsule of observe for C callers (slip_observe.h)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject RecursionType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "rlmpc._native.slip.Recursion",
    .tp_basicsize = sizeof(Recursion),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The slip estimator's recursive least squares of both wheels (module comment).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)recursion_init,
    .tp_methods = recursion_methods,
};

static struct PyModuleDef slip_module = {
    PyModuleDef_HEAD_INIT, "slip", "The slip estimator's recursion in C.", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_slip(void) {
    if (PyType_Ready(&RecursionType) < 0) return NULL;
    PyObject *module = PyModule_Create(&slip_module);
    if (module == NULL) return NULL;
    Py_INCREF(&RecursionType);
    if (PyModule_AddObject(module, "Recursion", (PyObject *)&RecursionType) < 0) {
        Py_DECREF(&RecursionType);
        Py_DECREF(module);
        return NULL;
    }
    return module;
}
