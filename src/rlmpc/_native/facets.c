/*
 * The facet normals of a zonotope in R^3 (rlmpc.sets.facet_normals), for the offline design.
 *
 *   facet_normals_into(facets, half, generators) -> (rows, half_rows)
 *   gauge_directions_into(out, half, spread)
 *
 * generators is G (3 x p, C order, finite); facets (at least p (p - 1) rows of 3) and half
 * (at least p (p - 1) / 2 rows of 3) are C-ordered float64 buffers it writes. The result is
 * NumPy's (rlmpc.sets.zonotope.facet_rows), number for number:
 *
 *   u_j     = g_j / ||g_j||           for every generator with ||g_j|| > 0
 *   n_ij    = u_i x u_j               for i < j (i the outer index)
 *   f       = n_ij / ||n_ij||         for every n_ij with ||n_ij|| > 1e-10
 *   rows    = [f_1; ...; f_k; -f_1; ...; -f_k]
 *   facets  = the rows, each kept only if no earlier row is equal to it after rounding to
 *             10 decimals (round(x) = rint(x 1e10) / 1e10, NumPy's np.round), in order
 *   half    = the facets whose first non-zero entry is positive, in order
 *
 * with ||v|| = sqrt((v_0^2 + v_1^2) + v_2^2) summed in that order and each cross product
 * entry a difference of two rounded products, as NumPy computes them. It is built without
 * floating-point contraction (-ffp-contract=off in setup.py): a fused multiply-add would
 * round once where NumPy rounds twice. Rows equal after rounding are found by a hash of the
 * rounded entries (-0.0 counted as 0.0, as == does), which keeps the first of each class,
 * the row NumPy's stable lexicographic sort keeps.
 *
 * gauge_directions_into takes the rows H (k x 3) of one facet of each pair and their
 * products S = H G with the generators (k x p, NumPy's matmul: BLAS's rounding is left to
 * BLAS) and writes Z's gauge directions, out (3 x k, C order):
 *
 *   out[c][i] = H[i][c] / r_i,   r_i = 0.0 + sum_j |S[i][j]|
 *
 * the sum taken as NumPy's np.sum takes it along a contiguous row (its pairwise sum: eight
 * running sums over blocks of 8, combined as ((s0 + s1) + (s2 + s3)) + ((s4 + s5) +
 * (s6 + s7)), the rest added one by one; rows of more than 128 split in two halves whose
 * first has a multiple of 8), so r_i is NumPy's to the last bit. Non-finite products are
 * not refused: they propagate as in NumPy (IEEE arithmetic).
 *
 * Invariant: nothing is written to an output before every argument is checked; a refused
 * call raises TypeError (a wrong type, dtype, shape or order), ValueError (a non-finite
 * generator, a buffer too small or overlapping another, shapes that do not agree) or
 * MemoryError.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

/* Acquire obj as a C-contiguous 2-D float64 buffer with `columns` columns (-1: any). */
static int acquire(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t columns,
                   const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous%s float64 array", name,
                     writable ? " writable" : "");
        return -1;
    }
    if (view->ndim != 2 || view->itemsize != 8 || view->format == NULL ||
        strcmp(view->format, "d") != 0 || (columns >= 0 && view->shape[1] != columns)) {
        PyErr_Format(PyExc_TypeError, "%s must be a 2-D float64 array%s", name,
                     columns == 3 ? " of 3 columns" : "");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* The three arrays of a call, each as acquire checks it (views[i] from args[i], with its
   writable, columns and name): 0, or -1 with the views acquired before released. */
static int acquire_three(PyObject *const *args, Py_buffer views[3], const int writable[3],
                         const Py_ssize_t columns[3], const char *const names[3]) {
    int i;
    for (i = 0; i < 3; ++i) {
        if (acquire(args[i], &views[i], writable[i], columns[i], names[i]) < 0) {
            while (--i >= 0) PyBuffer_Release(&views[i]);
            return -1;
        }
    }
    return 0;
}

static void release_three(Py_buffer views[3]) {
    int i;
    for (i = 0; i < 3; ++i) PyBuffer_Release(&views[i]);
}

/* Whether two buffers share a byte. */
static int overlap(const Py_buffer *a, const Py_buffer *b) {
    const char *a0 = (const char *)a->buf, *b0 = (const char *)b->buf;
    return a->len > 0 && b->len > 0 && a0 < b0 + b->len && b0 < a0 + a->len;
}

/* NumPy's np.round(x, 10): rint(x * 10^10) / 10^10 (1e10 is exact). */
static double rounded(double x) { return rint(x * 1e10) / 1e10; }

/* The bits of x + 0.0 (so -0.0 and 0.0, equal under ==, hash alike). */
static uint64_t bits(double x) {
    double y = x + 0.0;
    uint64_t b;
    memcpy(&b, &y, sizeof b);
    return b;
}

static uint64_t hash_row(const double *r) {
    uint64_t h = 0x9e3779b97f4a7c15ull;
    for (int c = 0; c < 3; ++c) {
        h ^= bits(r[c]);
        h *= 0xbf58476d1ce4e5b9ull;
        h ^= h >> 31;
    }
    return h;
}

/* Rows kept so far, as rounded triples, and an open-addressing table of their indices. */
typedef struct {
    double *keys;       /* rounded rows, 3 per kept row */
    Py_ssize_t *slots;  /* -1 or an index into keys */
    size_t mask;        /* table size - 1 (a power of two, at least twice the rows) */
    Py_ssize_t count;
} Seen;

static int seen_init(Seen *s, Py_ssize_t rows) {
    size_t size = 16;
    while (size < 2 * (size_t)rows) size <<= 1;
    s->keys = PyMem_Malloc(sizeof(double) * 3 * (size_t)(rows > 0 ? rows : 1));
    s->slots = PyMem_Malloc(sizeof(Py_ssize_t) * size);
    s->mask = size - 1;
    s->count = 0;
    if (s->keys == NULL || s->slots == NULL) {
        PyMem_Free(s->keys);
        PyMem_Free(s->slots);
        PyErr_NoMemory();
        return -1;
    }
    for (size_t i = 0; i < size; ++i) s->slots[i] = -1;
    return 0;
}

static void seen_free(Seen *s) {
    PyMem_Free(s->keys);
    PyMem_Free(s->slots);
}

/* 1 if row (unrounded) is new after rounding (and is then remembered), 0 if it repeats. */
static int first_seen(Seen *s, const double *row) {
    double key[3] = {rounded(row[0]), rounded(row[1]), rounded(row[2])};
    size_t i = (size_t)hash_row(key) & s->mask;
    for (; s->slots[i] >= 0; i = (i + 1) & s->mask) {
        const double *other = s->keys + 3 * s->slots[i];
        if (other[0] == key[0] && other[1] == key[1] && other[2] == key[2]) return 0;
    }
    memcpy(s->keys + 3 * s->count, key, sizeof key);
    s->slots[i] = s->count++;
    return 1;
}

/* Whether the first non-zero entry of row is positive (an all-zero row: no). */
static int leads_positive(const double *row) {
    for (int c = 0; c < 3; ++c)
        if (row[c] != 0.0) return row[c] > 0.0;
    return 0;
}

/* The unit generators u_j (3 per row of units); returns how many. */
static Py_ssize_t unit_generators(const double *g, Py_ssize_t p, double *units) {
    Py_ssize_t kept = 0;
    for (Py_ssize_t j = 0; j < p; ++j) {
        double x = g[j], y = g[p + j], z = g[2 * p + j];
        double length = sqrt((x * x + y * y) + z * z);
        if (!(length > 0.0)) continue;
        units[3 * kept] = x / length;
        units[3 * kept + 1] = y / length;
        units[3 * kept + 2] = z / length;
        ++kept;
    }
    return kept;
}

/* The unit normals f of the pairs i < j into normals (3 per row); returns how many. */
static Py_ssize_t pair_normals(const double *u, Py_ssize_t count, double *normals) {
    Py_ssize_t kept = 0;
    for (Py_ssize_t i = 0; i < count; ++i) {
        const double *a = u + 3 * i;
        for (Py_ssize_t j = i + 1; j < count; ++j) {
            const double *b = u + 3 * j;
            double n0 = a[1] * b[2] - a[2] * b[1];
            double n1 = a[2] * b[0] - a[0] * b[2];
            double n2 = a[0] * b[1] - a[1] * b[0];
            double length = sqrt((n0 * n0 + n1 * n1) + n2 * n2);
            if (!(length > 1e-10)) continue;
            double *f = normals + 3 * kept++;
            f[0] = n0 / length;
            f[1] = n1 / length;
            f[2] = n2 / length;
        }
    }
    return kept;
}

static PyObject *facet_normals_into(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "facet_normals_into takes (facets, half, generators), "
                     "got %zd arguments", nargs);
        return NULL;
    }
    Py_buffer views[3];
    static const int writable[3] = {1, 1, 0};
    static const Py_ssize_t columns[3] = {3, 3, -1};
    static const char *const names[3] = {"facets", "half", "generators"};
    if (acquire_three(args, views, writable, columns, names) < 0) return NULL;
    Py_buffer *facets = &views[0], *half = &views[1], *generators = &views[2];
    PyObject *result = NULL;
    double *units = NULL;
    Seen seen = {NULL, NULL, 0, 0};
    const double *g = (const double *)generators->buf;
    Py_ssize_t p = generators->shape[1], pairs = 0;
    if (generators->shape[0] != 3) {
        PyErr_Format(PyExc_ValueError, "generators must have 3 rows (a zonotope in R^3), got "
                     "%zd", generators->shape[0]);
        goto done;
    }
    for (Py_ssize_t i = 0; i < 3 * p; ++i) {
        if (!isfinite(g[i])) {
            PyErr_Format(PyExc_ValueError, "generator entry %zd (row %zd, column %zd) is not "
                         "finite; a zonotope's generators must be finite", i, i / p, i % p);
            goto done;
        }
    }
    /* facets needs p (p - 1) rows: compared by a division, so no product can overflow */
    if (p > 1 && facets->shape[0] / p < p - 1) {
        PyErr_Format(PyExc_ValueError, "facets needs at least p (p - 1) rows for p = %zd "
                     "generators, got %zd", p, facets->shape[0]);
        goto done;
    }
    pairs = p > 1 ? p * (p - 1) / 2 : 0;  /* at most half the rows of facets */
    if (half->shape[0] < pairs) {
        PyErr_Format(PyExc_ValueError, "half needs at least p (p - 1) / 2 = %zd rows for p = "
                     "%zd generators, got %zd", pairs, p, half->shape[0]);
        goto done;
    }
    if (overlap(facets, half) || overlap(facets, generators) ||
        overlap(half, generators)) {
        PyErr_SetString(PyExc_ValueError, "facets, half and generators must not overlap");
        goto done;
    }
    /* scratch: the unit generators, then the unit normals f_1..f_k */
    units = PyMem_Malloc(sizeof(double) * 3 * (size_t)(p + pairs > 0 ? p + pairs : 1));
    if (units == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    if (seen_init(&seen, 2 * pairs) < 0) goto done;
    double *normals = units + 3 * p, *out = (double *)facets->buf, *halves = (double *)half->buf;
    Py_ssize_t k = pair_normals(units, unit_generators(g, p, units), normals);
    Py_ssize_t rows = 0, half_rows = 0;
    for (Py_ssize_t i = 0; i < 2 * k; ++i) {  /* the rows [f; -f], in order */
        const double *f = normals + 3 * (i < k ? i : i - k);
        double row[3] = {f[0], f[1], f[2]};
        if (i >= k) {  /* a negation is exact: NumPy's -normals */
            row[0] = -row[0];
            row[1] = -row[1];
            row[2] = -row[2];
        }
        if (!first_seen(&seen, row)) continue;
        memcpy(out + 3 * rows++, row, sizeof row);
        if (leads_positive(row)) memcpy(halves + 3 * half_rows++, row, sizeof row);
    }
    result = Py_BuildValue("(nn)", rows, half_rows);
done:
    seen_free(&seen);
    PyMem_Free(units);
    release_three(views);
    return result;
}

/* NumPy's pairwise sum of |a[0..n)| (its DOUBLE_pairwise_sum with the absolute value
 * applied first, as np.abs then np.sum do), for n >= 0. */
static double pairwise_abs_sum(const double *a, Py_ssize_t n) {
    if (n < 8) {
        double res = -0.0;
        for (Py_ssize_t i = 0; i < n; ++i) res += fabs(a[i]);
        return res;
    }
    if (n <= 128) {
        double r[8];
        for (int j = 0; j < 8; ++j) r[j] = fabs(a[j]);
        Py_ssize_t i = 8;
        for (; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; ++j) r[j] += fabs(a[i + j]);
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; ++i) res += fabs(a[i]);
        return res;
    }
    Py_ssize_t half = n / 2;
    half -= half % 8;
    return pairwise_abs_sum(a, half) + pairwise_abs_sum(a + half, n - half);
}

static PyObject *gauge_directions_into(PyObject *self, PyObject *const *args,
                                       Py_ssize_t nargs) {
    (void)self;
    if (nargs != 3) {
        PyErr_Format(PyExc_TypeError, "gauge_directions_into takes (out, half, spread), got "
                     "%zd arguments", nargs);
        return NULL;
    }
    Py_buffer views[3];
    static const int writable[3] = {1, 0, 0};
    static const Py_ssize_t columns[3] = {-1, 3, -1};
    static const char *const names[3] = {"out", "half", "spread"};
    if (acquire_three(args, views, writable, columns, names) < 0) return NULL;
    Py_buffer *out = &views[0], *half = &views[1], *spread = &views[2];
    PyObject *result = NULL;
    Py_ssize_t k = half->shape[0], p = spread->shape[1];
    if (spread->shape[0] != k || out->shape[0] != 3 || out->shape[1] != k) {
        PyErr_Format(PyExc_ValueError, "half (%zd x 3), spread (%zd x %zd) and out (%zd x %zd) "
                     "must be k x 3, k x p and 3 x k", k, spread->shape[0], p, out->shape[0],
                     out->shape[1]);
        goto done;
    }
    if (overlap(out, half) || overlap(out, spread)) {
        PyErr_SetString(PyExc_ValueError, "out must not overlap half or spread");
        goto done;
    }
    const double *h = (const double *)half->buf, *products = (const double *)spread->buf;
    double *directions = (double *)out->buf;
    for (Py_ssize_t i = 0; i < k; ++i) {
        /* np.sum starts from its identity 0.0 (which turns the -0.0 of no terms to 0.0) */
        double radius = 0.0 + pairwise_abs_sum(products + i * p, p);
        for (int c = 0; c < 3; ++c) directions[c * k + i] = h[3 * i + c] / radius;
    }
    result = Py_None;
    Py_INCREF(result);
done:
    release_three(views);
    return result;
}

static PyMethodDef methods[] = {
    {"facet_normals_into", (PyCFunction)(void (*)(void))facet_normals_into, METH_FASTCALL,
     "facet_normals_into(facets, half, generators) -> (rows, half_rows)"},
    {"gauge_directions_into", (PyCFunction)(void (*)(void))gauge_directions_into,
     METH_FASTCALL, "gauge_directions_into(out, half, spread): out[c][i] = half[i][c] / "
     "sum_j |spread[i][j]|"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "rlmpc._native.facets", "The facet normals of a zonotope in R^3.",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_facets(void) { return PyModule_Create(&module); }
