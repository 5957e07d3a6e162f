/* Reading a gauge table (gauge.h) from Python buffers. */
#ifndef RLMPC_LOOP_GAUGE_BINDING_H
#define RLMPC_LOOP_GAUGE_BINDING_H

#include "gauge.h"

/* The table over points (V x n float64), offsets (V + 1 int64), neighbours, seeds and
   extras (int64), all C-contiguous with their shapes set: 0, or -1 with ValueError when a
   shape does not fit (1 to RLMPC_GAUGE_MAX_DIM coordinates, at least one vertex and one
   seed), the offsets do not run from 0 to the neighbours' count without going back, an
   index is outside [0, V) or a point is not finite. The table points into the buffers. */
int rlmpc_gauge_table_from(rlmpc_gauge_table *table, const Py_buffer *points,
                           const Py_buffer *offsets, const Py_buffer *neighbours,
                           const Py_buffer *seeds, const Py_buffer *extras);

#endif
