/*
 * Small dense affine maps for the controller's per-step path.
 *
 *   affine_into(out, matrix, base, x_1, ..., x_k):  out = base + matrix @ [x_1; ...; x_k]
 *   max_affine(matrix, base, x_1, ..., x_k) -> float: max_i (base + matrix @ [x_1; ...; x_k])_i
 *   limit_command(out, lower, upper, previous, step, tolerance) -> int: the command guard
 *   max_bound_violation(constraints, x, lower, upper) -> float:
 *       max_r max((C x)_r - upper_r, lower_r - (C x)_r), C row-major, (C x)_r summed from 0
 *       in column order (the C step's qp_satisfies_bounds rounds alike)
 *
 * Every argument is a contiguous float64 buffer (NumPy arrays, or views of them); the matrix
 * may be in C or Fortran order, and Fortran order is the faster one (the loop over rows
 * vectorises). The vectors are read in place, so no concatenation is allocated. max_affine returns NaN if
 * any entry is NaN, so a NaN in the input can never pass a "max <= tolerance" test.
 * Neither holds state: both are pure functions of their arguments.
 *
 * Sizes come from the buffers' own shapes (the exporter allocated them), so no product of
 * them overflows; a kernel whose work is not bounded by its buffers' bytes (a direction of
 * length 0 repeated 10^18 times costs no memory) refuses the empty dimension instead, and
 * affine_into refuses an out that overlaps an input.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define MAX_VECTORS 8

typedef struct {
    Py_buffer views[MAX_VECTORS + 3];
    int held;
} Buffers;

static void release_all(Buffers *b) {
    for (int i = 0; i < b->held; ++i) PyBuffer_Release(&b->views[i]);
    b->held = 0;
}

/* Acquire args[i] as a contiguous float64 buffer of dimension ndim (1 or 2). */
static Py_buffer *acquire(Buffers *b, PyObject *obj, int ndim, int writable, const char *name) {
    Py_buffer *view = &b->views[b->held];
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous%s float64 array", name,
                     writable ? " writable" : "");
        return NULL;
    }
    b->held += 1;
    if (view->ndim != ndim || view->itemsize != 8 || view->format == NULL ||
        strcmp(view->format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a %d-D float64 array", name, ndim);
        return NULL;
    }
    return view;
}

/* Acquire a 2-D float64 matrix stored in C or Fortran order. */
static Py_buffer *acquire_matrix(Buffers *b, PyObject *obj) {
    Py_buffer *view = &b->views[b->held];
    if (PyObject_GetBuffer(obj, view, PyBUF_ANY_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_SetString(PyExc_TypeError, "matrix must be a contiguous float64 array");
        return NULL;
    }
    b->held += 1;
    if (view->ndim != 2 || view->itemsize != 8 || view->format == NULL ||
        strcmp(view->format, "d") != 0) {
        PyErr_SetString(PyExc_TypeError, "matrix must be a 2-D float64 array");
        return NULL;
    }
    return view;
}

/* Whether two buffers share a byte. */
static int overlap(const Py_buffer *a, const Py_buffer *b) {
    const char *a0 = (const char *)a->buf, *b0 = (const char *)b->buf;
    return a->len > 0 && b->len > 0 && a0 < b0 + b->len && b0 < a0 + a->len;
}

static int is_fortran(const Py_buffer *matrix) {
    return matrix->shape[0] > 1 && matrix->strides[0] == 8;
}

/* Evaluates base + matrix @ [x...] into *result (rows entries); a NULL *result is
   allocated with PyMem_Malloc (the caller frees it). Returns the row count, or -1. */
static Py_ssize_t evaluate(PyObject *const *args, Py_ssize_t nargs, Buffers *b,
                           double **result, Py_ssize_t expected_rows, int has_out) {
    Py_ssize_t first = has_out ? 1 : 0;
    if (nargs - first < 3 || nargs - first - 2 > MAX_VECTORS) {
        PyErr_Format(PyExc_TypeError, "expected matrix, base and 1 to %d vectors",
                     MAX_VECTORS);
        return -1;
    }
    Py_buffer *matrix = acquire_matrix(b, args[first]);
    if (matrix == NULL) return -1;
    Py_buffer *base = acquire(b, args[first + 1], 1, 0, "base");
    if (base == NULL) return -1;
    Py_ssize_t rows = matrix->shape[0], cols = matrix->shape[1];
    if (base->shape[0] != rows || (expected_rows >= 0 && expected_rows != rows)) {
        PyErr_Format(PyExc_ValueError, "matrix has %zd rows but base has %zd%s", rows,
                     base->shape[0], expected_rows >= 0 ? " (or out differs)" : "");
        return -1;
    }
    const double *parts[MAX_VECTORS];
    Py_ssize_t lengths[MAX_VECTORS], total = 0, count = nargs - first - 2;
    for (Py_ssize_t j = 0; j < count; ++j) {
        Py_buffer *v = acquire(b, args[first + 2 + j], 1, 0, "vector");
        if (v == NULL) return -1;
        parts[j] = (const double *)v->buf;
        lengths[j] = v->shape[0];
        total += lengths[j];
    }
    if (total != cols) {
        PyErr_Format(PyExc_ValueError, "matrix has %zd columns but the vectors have %zd "
                     "entries", cols, total);
        return -1;
    }
    if (*result == NULL) {
        *result = PyMem_Malloc(sizeof(double) * (size_t)(rows > 0 ? rows : 1));
        if (*result == NULL) {
            PyErr_NoMemory();
            return -1;
        }
    }
    double *y = *result;
    const double *m = (const double *)matrix->buf, *c = (const double *)base->buf;
    if (is_fortran(matrix)) {
        /* Column by column: result += x_k * matrix[:, k], a loop over rows that the
           compiler vectorises. */
        for (Py_ssize_t i = 0; i < rows; ++i) y[i] = c[i];
        const double *column = m;
        for (Py_ssize_t j = 0; j < count; ++j) {
            for (Py_ssize_t k = 0; k < lengths[j]; ++k, column += rows) {
                const double xk = parts[j][k];
                for (Py_ssize_t i = 0; i < rows; ++i) y[i] += column[i] * xk;
            }
        }
        return rows;
    }
    for (Py_ssize_t i = 0; i < rows; ++i) {
        const double *row = m + i * cols;
        double acc = c[i];
        for (Py_ssize_t j = 0; j < count; ++j) {
            const double *x = parts[j];
            for (Py_ssize_t k = 0; k < lengths[j]; ++k) acc += row[k] * x[k];
            row += lengths[j];
        }
        y[i] = acc;
    }
    return rows;
}

static PyObject *affine_into(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    Buffers b = {.held = 0};
    if (nargs < 1) {
        PyErr_SetString(PyExc_TypeError, "affine_into(out, matrix, base, *vectors)");
        return NULL;
    }
    Py_buffer *out = acquire(&b, args[0], 1, 1, "out");
    if (out == NULL) { release_all(&b); return NULL; }
    /* out may not alias an input: evaluate() writes row by row. Inputs are read-only views
       acquired after out, and the caller's buffers are distinct by construction. */
    double *result = (double *)out->buf;
    Py_ssize_t rows = evaluate(args, nargs, &b, &result, out->shape[0], 1);
    for (int i = 1; rows >= 0 && i < b.held; ++i) {
        if (overlap(out, &b.views[i])) {
            PyErr_SetString(PyExc_ValueError, "out must not overlap the matrix, the base or "
                            "a vector");
            rows = -1;
        }
    }
    release_all(&b);
    if (rows < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *max_affine(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    Buffers b = {.held = 0};
    double *result = NULL;
    Py_ssize_t rows = evaluate(args, nargs, &b, &result, -1, 0);
    release_all(&b);
    if (rows < 0) {
        PyMem_Free(result);
        return NULL;
    }
    double worst = -INFINITY;
    for (Py_ssize_t i = 0; i < rows; ++i) {
        if (isnan(result[i])) { worst = NAN; break; }
        if (result[i] > worst) worst = result[i];
    }
    PyMem_Free(result);
    return PyFloat_FromDouble(worst);
}

/* max over f of (u_f a_q + v_f c_q + w_f e_q), for eight points q at a time. */
static Py_ssize_t max_products_3d(const double *x, Py_ssize_t k, const double *d,
                                  Py_ssize_t count, double *y, int absolute) {
    const double *d0 = d, *d1 = d + count, *d2 = d + 2 * count;
    Py_ssize_t p = 0;
    for (; p + 8 <= k; p += 8) {
        double a[8], c[8], e[8], best[8];
        for (int q = 0; q < 8; ++q) {
            a[q] = x[(p + q) * 3]; c[q] = x[(p + q) * 3 + 1]; e[q] = x[(p + q) * 3 + 2];
            best[q] = -INFINITY;
        }
        for (Py_ssize_t f = 0; f < count; ++f) {
            const double u = d0[f], v = d1[f], w = d2[f];
            for (int q = 0; q < 8; ++q) {
                const double product = u * a[q] + v * c[q] + w * e[q];
                const double value = absolute ? fabs(product) : product;
                best[q] = value > best[q] ? value : best[q];
            }
        }
        for (int q = 0; q < 8; ++q) y[p + q] = best[q];
    }
    return p;
}

/* max_products_into(out, points, directions[, absolute]):
 * out[p] = max_f directions[:, f] . points[p], or max_f |directions[:, f] . points[p]|.
 *
 * points is (k, n) C-contiguous, directions (n, F) C-contiguous (one direction per
 * column), out (k,). The products are never stored: each point keeps a running maximum,
 * and four points share each load of a direction. NaN in a point makes its result NaN. */
static PyObject *max_products_into(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    Buffers b = {.held = 0};
    if (nargs != 3 && nargs != 4) {
        PyErr_SetString(PyExc_TypeError,
                        "max_products_into(out, points, directions, absolute=False)");
        return NULL;
    }
    int absolute = nargs == 4 ? PyObject_IsTrue(args[3]) : 0;
    if (absolute < 0) return NULL;
    Py_buffer *out = acquire(&b, args[0], 1, 1, "out");
    Py_buffer *points = out ? acquire(&b, args[1], 2, 0, "points") : NULL;
    Py_buffer *directions = points ? acquire(&b, args[2], 2, 0, "directions") : NULL;
    if (directions == NULL) { release_all(&b); return NULL; }
    Py_ssize_t k = points->shape[0], n = points->shape[1], count = directions->shape[1];
    if (directions->shape[0] != n || out->shape[0] != k || count < 1 || n < 1) {
        release_all(&b);
        PyErr_Format(PyExc_ValueError, "points (%zd, %zd), directions (%zd, %zd) and out (%zd) "
                     "do not fit, or there are no directions or no coordinates", k, n,
                     directions->shape[0], count, out->shape[0]);
        return NULL;
    }
    const double *x = (const double *)points->buf, *d = (const double *)directions->buf;
    double *y = (double *)out->buf;
    Py_ssize_t p = 0;
    Py_BEGIN_ALLOW_THREADS
    if (n == 3) p = max_products_3d(x, k, d, count, y, absolute);  /* the tube's case, R^3 */
    for (; p + 4 <= k; p += 4) {
        double best[4] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY};
        for (Py_ssize_t f = 0; f < count; ++f) {
            double v[4] = {0.0, 0.0, 0.0, 0.0};
            for (Py_ssize_t j = 0; j < n; ++j) {
                const double dj = d[j * count + f];
                for (int q = 0; q < 4; ++q) v[q] += dj * x[(p + q) * n + j];
            }
            for (int q = 0; q < 4; ++q) {
                const double value = absolute ? fabs(v[q]) : v[q];
                best[q] = value > best[q] ? value : best[q];
            }
        }
        for (int q = 0; q < 4; ++q) y[p + q] = best[q];
    }
    for (; p < k; ++p) {
        double best = -INFINITY;
        for (Py_ssize_t f = 0; f < count; ++f) {
            double v = 0.0;
            for (Py_ssize_t j = 0; j < n; ++j) v += d[j * count + f] * x[p * n + j];
            if (absolute) v = fabs(v);
            best = v > best ? v : best;
        }
        y[p] = best;
    }
    /* "v > best" is false for NaN, so propagate NaN explicitly. */
    for (Py_ssize_t q = 0; q < k; ++q) {
        for (Py_ssize_t j = 0; j < n; ++j) {
            if (isnan(x[q * n + j])) { y[q] = NAN; break; }
        }
    }
    Py_END_ALLOW_THREADS
    release_all(&b);
    Py_RETURN_NONE;
}

/* limit_command(out, lower, upper, previous, step, tolerance) -> int
 *
 * The last line of defence of a controller step. out holds the step's results, the first
 * m = lower.size entries being the command. If any entry of out is not finite, nothing is
 * changed and -1 is returned. Otherwise command entry i is clipped to
 * [max(lower_i, previous_i - step_i), min(upper_i, previous_i + step_i)] (the box of the
 * wheel speeds and of their change since the previous command; step_i = inf for none),
 * previous is overwritten with the clipped command, and the count of entries that had
 * to move by more than tolerance is returned. */
static PyObject *limit_command(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    Buffers b = {.held = 0};
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError,
                        "limit_command(out, lower, upper, previous, step, tolerance)");
        return NULL;
    }
    double tolerance = PyFloat_AsDouble(args[5]);
    if (tolerance == -1.0 && PyErr_Occurred()) return NULL;
    Py_buffer *out = acquire(&b, args[0], 1, 1, "out");
    Py_buffer *lower = out ? acquire(&b, args[1], 1, 0, "lower") : NULL;
    Py_buffer *upper = lower ? acquire(&b, args[2], 1, 0, "upper") : NULL;
    Py_buffer *previous = upper ? acquire(&b, args[3], 1, 1, "previous") : NULL;
    Py_buffer *step = previous ? acquire(&b, args[4], 1, 0, "step") : NULL;
    if (step == NULL) { release_all(&b); return NULL; }
    Py_ssize_t m = lower->shape[0];
    if (upper->shape[0] != m || previous->shape[0] != m || step->shape[0] != m ||
        out->shape[0] < m) {
        release_all(&b);
        PyErr_SetString(PyExc_ValueError, "lower, upper, previous and step must have the "
                        "same size, at most that of out");
        return NULL;
    }
    double *x = (double *)out->buf, *prev = (double *)previous->buf;
    const double *lo = (const double *)lower->buf, *hi = (const double *)upper->buf;
    const double *dw = (const double *)step->buf;
    long moved = 0;
    for (Py_ssize_t i = 0; i < out->shape[0]; ++i) {
        if (!isfinite(x[i])) { moved = -1; break; }
    }
    if (moved == 0) {
        for (Py_ssize_t i = 0; i < m; ++i) {
            const double low = fmax(lo[i], prev[i] - dw[i]);
            const double high = fmin(hi[i], prev[i] + dw[i]);
            double v = x[i];
            if (v < low) { if (low - v > tolerance) ++moved; v = low; }
            if (v > high) { if (v - high > tolerance) ++moved; v = high; }
            x[i] = v;
            prev[i] = v;
        }
    }
    release_all(&b);
    return PyLong_FromLong(moved);
}

/* max_abs_difference(directions, x, y) -> float: max_f |directions[f] . (x - y)|.
 *
 * directions is (F, n) C-contiguous (one direction per row), x and y (n,): the gauge of
 * x - y against a centrally symmetric polytope whose facet normals, scaled by their
 * offsets, are the rows. NaN if x - y has a NaN. */
static PyObject *max_abs_difference(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    Buffers b = {.held = 0};
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "max_abs_difference(directions, x, y)");
        return NULL;
    }
    Py_buffer *directions = acquire(&b, args[0], 2, 0, "directions");
    Py_buffer *x = directions ? acquire(&b, args[1], 1, 0, "x") : NULL;
    Py_buffer *y = x ? acquire(&b, args[2], 1, 0, "y") : NULL;
    if (y == NULL) { release_all(&b); return NULL; }
    Py_ssize_t count = directions->shape[0], n = directions->shape[1];
    if (x->shape[0] != n || y->shape[0] != n || n < 1 || n > 16) {
        release_all(&b);
        PyErr_SetString(PyExc_ValueError, "directions (F, n), x and y (n,) do not fit "
                        "(1 <= n <= 16)");
        return NULL;
    }
    const double *d = (const double *)directions->buf;
    const double *xs = (const double *)x->buf, *ys = (const double *)y->buf;
    double diff[16];
    int has_nan = 0;
    for (Py_ssize_t j = 0; j < n; ++j) {
        diff[j] = xs[j] - ys[j];
        if (isnan(diff[j])) has_nan = 1;
    }
    double worst = 0.0;
    if (n == 3) {
        const double a = diff[0], c = diff[1], e = diff[2];
        for (Py_ssize_t f = 0; f < count; ++f) {
            const double v = fabs(d[3 * f] * a + d[3 * f + 1] * c + d[3 * f + 2] * e);
            worst = v > worst ? v : worst;
        }
    } else {
        for (Py_ssize_t f = 0; f < count; ++f) {
            double v = 0.0;
            for (Py_ssize_t j = 0; j < n; ++j) v += d[f * n + j] * diff[j];
            v = fabs(v);
            worst = v > worst ? v : worst;
        }
    }
    release_all(&b);
    return PyFloat_FromDouble(has_nan ? NAN : worst);
}

/* max_bound_violation(constraints, x, lower, upper): the largest excess of C x over its
 * bounds (header); NaN if any row's value is NaN, so a NaN never passes "<= slack". */
static PyObject *max_bound_violation(PyObject *module, PyObject *const *args,
                                     Py_ssize_t nargs) {
    (void)module;
    Buffers b = {.held = 0};
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "max_bound_violation(constraints, x, lower, upper)");
        return NULL;
    }
    Py_buffer *c = acquire(&b, args[0], 2, 0, "constraints");
    Py_buffer *x = c ? acquire(&b, args[1], 1, 0, "x") : NULL;
    Py_buffer *lower = x ? acquire(&b, args[2], 1, 0, "lower") : NULL;
    Py_buffer *upper = lower ? acquire(&b, args[3], 1, 0, "upper") : NULL;
    if (upper == NULL) { release_all(&b); return NULL; }
    Py_ssize_t rows = c->shape[0], cols = c->shape[1];
    if (x->shape[0] != cols || lower->shape[0] != rows || upper->shape[0] != rows || rows < 1) {
        release_all(&b);
        PyErr_Format(PyExc_ValueError, "constraints (%zd, %zd), x (%zd), lower (%zd) and upper "
                     "(%zd) do not fit, or there are no rows", rows, cols, x->shape[0],
                     lower->shape[0], upper->shape[0]);
        return NULL;
    }
    const double *m = c->buf, *v = x->buf, *lo = lower->buf, *hi = upper->buf;
    double worst = -INFINITY;
    for (Py_ssize_t r = 0; r < rows; ++r) {
        double value = 0.0;
        for (Py_ssize_t j = 0; j < cols; ++j) value += m[r * cols + j] * v[j];
        const double above = value - hi[r], below = lo[r] - value;
        if (isnan(above) || isnan(below)) { worst = NAN; break; }
        if (above > worst) worst = above;
        if (below > worst) worst = below;
    }
    release_all(&b);
    return PyFloat_FromDouble(worst);
}

static PyMethodDef methods[] = {
    {"max_bound_violation", (PyCFunction)(void (*)(void))max_bound_violation, METH_FASTCALL,
     "max_bound_violation(constraints, x, lower, upper) -> max over rows of the excess of "
     "constraints @ x over [lower, upper]; NaN if any row is NaN."},
    {"max_abs_difference", (PyCFunction)(void (*)(void))max_abs_difference, METH_FASTCALL,
     "max_abs_difference(directions, x, y) -> max over rows f of |directions[f] . (x - y)|."},
    {"limit_command", (PyCFunction)(void (*)(void))limit_command, METH_FASTCALL,
     "limit_command(out, lower, upper, previous, step, tolerance) -> entries clipped by more "
     "than tolerance, or -1 (nothing changed) if out is not finite."},
    {"max_products_into", (PyCFunction)(void (*)(void))max_products_into, METH_FASTCALL,
     "max_products_into(out, points, directions, absolute=False): out[p] = max over columns "
     "f of directions[:, f] . points[p] (of its absolute value if absolute)."},
    {"affine_into", (PyCFunction)(void (*)(void))affine_into, METH_FASTCALL,
     "affine_into(out, matrix, base, *vectors): out = base + matrix @ concat(vectors)."},
    {"max_affine", (PyCFunction)(void (*)(void))max_affine, METH_FASTCALL,
     "max_affine(matrix, base, *vectors) -> max of base + matrix @ concat(vectors); NaN if "
     "any entry is NaN."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "rlmpc._native.affine", "Small dense affine maps.", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_affine(void) { return PyModule_Create(&module); }
