/* The Python entry point of the adversarial slip runs (slip_run.h), for
   rlmpc._native.step.Controller.run_slip (stepmodule.c registers it). */
#ifndef RLMPC_LOOP_SLIP_BINDING_H
#define RLMPC_LOOP_SLIP_BINDING_H

#include <Python.h>

#include "controller/rlmpc.h"

/* run_slip(pose, references, steps, corners, choices, robot, bounds, weights, points,
 *          offsets, neighbours, seeds, extras, centre, terminal_normals, terminal_offsets,
 *          optimal_status, optimal_source, errors, slips, gauges, counts, sums) -> code
 * on the controller's workspace `ws` (reset by the caller), the GIL released for the loop.
 * Every argument is checked first (shapes, dtypes, C-contiguity, writability, finiteness,
 * positive robot sizes, corner choices, no overlap of what is written with anything else):
 * a TypeError or ValueError naming it, nothing run. */
PyObject *rlmpc_run_slip(rlmpc_workspace *ws, PyObject *const *args, Py_ssize_t nargs);

#endif
