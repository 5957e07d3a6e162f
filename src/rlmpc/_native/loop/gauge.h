/*
 * The gauge of a point in a centrally symmetric polytope Z about its centre,
 *
 *     gauge(y) = max_f |d_f . y|   over its directions d_f
 *
 * (for a zonotope Z = c + G B: d_f = f / ||G^T f||_1, one facet f of each pair), evaluated
 * without visiting every direction. gauge(y) is the support function at y of the polar
 * polytope P = conv{+-d_f}, and a linear function on a convex polytope has no local
 * maximum on the polytope's graph (its vertices and edges) other than the global one. So
 * the maximum is found by climbing: from the best of a few seed vertices (and the vertex
 * the previous point ended on), move to the best neighbour while it is strictly better.
 * The table holds P's vertices with their neighbours (edges of a triangulation of P's
 * boundary, which include P's own edges) and, as extras always evaluated, the directions
 * that the hull computation found on or inside the boundary. Each move raises the value,
 * so the climb ends, in at most (vertices) moves.
 */
#ifndef RLMPC_LOOP_GAUGE_H
#define RLMPC_LOOP_GAUGE_H

#define RLMPC_GAUGE_MAX_DIM 16 /* coordinates of a point */

typedef struct {
    int dim;                     /* n, 1 to RLMPC_GAUGE_MAX_DIM */
    long long vertices;          /* V >= 1 */
    const double *points;        /* V x n: row v is the direction (+-d_f) of vertex v */
    const long long *offsets;    /* V + 1: the neighbours of v are neighbours[offsets[v] ..] */
    const long long *neighbours; /* offsets[V] entries in [0, V) */
    long long seed_count;        /* S >= 1 */
    const long long *seeds;      /* S vertices the climb may start from */
    long long extra_count;       /* E >= 0 */
    const long long *extras;     /* E rows of points evaluated at every point */
} rlmpc_gauge_table;

/* max over the table's rows of points . y (= max_f |d_f . y|); NaN if y holds a NaN, every
   row visited if y is not finite. `hint`: in, a vertex to start from as well (or -1); out,
   the vertex the climb ended on (for the next, nearby, point). */
double rlmpc_gauge(const rlmpc_gauge_table *table, const double *y, long long *hint);

#endif
