/* The gauge by climbing the polar polytope's graph (gauge.h). */
#include "gauge.h"

#include <math.h>

static double product(const double *d, const double *y, int n) {
    double v = 0.0;
    int j;
    if (n == 3) return d[0] * y[0] + d[1] * y[1] + d[2] * y[2]; /* the tube's case, R^3 */
    for (j = 0; j < n; ++j) v += d[j] * y[j];
    return v;
}

double rlmpc_gauge(const rlmpc_gauge_table *t, const double *y, long long *hint) {
    const int n = t->dim;
    long long v, i, at = -1;
    double best = -INFINITY;
    int j, finite = 1;
    for (j = 0; j < n; ++j) {
        if (isnan(y[j])) return NAN;
        finite = finite && isfinite(y[j]);
    }
    if (!finite) { /* infinite products: no climb, the maximum over every row */
        for (v = 0; v < t->vertices; ++v) {
            const double value = product(t->points + v * n, y, n);
            best = value > best ? value : best;
        }
        return best;
    }
    if (*hint >= 0 && *hint < t->vertices) {
        at = *hint;
        best = product(t->points + at * n, y, n);
    }
    for (i = 0; i < t->seed_count; ++i) {
        const double value = product(t->points + t->seeds[i] * n, y, n);
        if (at < 0 || value > best) {
            best = value;
            at = t->seeds[i];
        }
    }
    /* Invariant: best = points[at] . y, and it rises strictly with every move. */
    for (;;) {
        long long next = -1;
        double top = best;
        for (i = t->offsets[at]; i < t->offsets[at + 1]; ++i) {
            const long long w = t->neighbours[i];
            const double value = product(t->points + w * n, y, n);
            if (value > top) {
                top = value;
                next = w;
            }
        }
        if (next < 0) break;
        best = top;
        at = next;
    }
    *hint = at;
    for (i = 0; i < t->extra_count; ++i) {
        const double value = product(t->points + t->extras[i] * n, y, n);
        best = value > best ? value : best;
    }
    return best;
}
