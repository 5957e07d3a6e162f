/* Checked Python buffers for the loops' entry points (slip_binding.c, funnelmodule.c). */
#ifndef RLMPC_LOOP_BUFFERS_H
#define RLMPC_LOOP_BUFFERS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#define RLMPC_MAX_VIEWS 32 /* buffers one entry point holds at most */

/* The buffers an entry point holds, released together; written[i]: view i is written. */
typedef struct {
    Py_buffer views[RLMPC_MAX_VIEWS];
    int written[RLMPC_MAX_VIEWS];
    int held;
} rlmpc_held;

void rlmpc_release_held(rlmpc_held *h);

/* A C-contiguous buffer of `format` ("d", "i" or "q") holding exactly rows x width entries
   (2-D of that width when width > 0, else rows entries), writable if asked; NULL with a
   TypeError (not a buffer, wrong dtype) or ValueError (wrong count) naming it. */
Py_buffer *rlmpc_take_exact(rlmpc_held *h, PyObject *obj, const char *format, Py_ssize_t rows,
                            Py_ssize_t width, int writable, const char *name);

/* A C-contiguous buffer of `format` ("d" or "q") with `ndim` dimensions, of any length. */
Py_buffer *rlmpc_take_any(rlmpc_held *h, PyObject *obj, const char *format, int ndim,
                          const char *name);

/* Whether the first `count` float64 entries (all when count < 0) are finite; 0 with a
   ValueError naming the entry if not. */
int rlmpc_finite_entries(const Py_buffer *view, Py_ssize_t count, const char *name);

/* Whether two buffers share memory. */
int rlmpc_overlap(const Py_buffer *a, const Py_buffer *b);

/* 0, or -1 with ValueError when a written buffer shares memory with any other held one. */
int rlmpc_check_no_aliasing(const rlmpc_held *h, const char *what);

#endif
