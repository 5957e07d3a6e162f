/* The slip recursion's observe (slip.c) as a C function, for a step that observes the
   measured pose before it steps (estimating_step.c), so both run in one call.

   Recursion.observe_api() returns a capsule named SLIP_OBSERVE_API holding a SlipObserveApi
   of the module that defined the Recursion's type: its observe runs that module's arithmetic
   (compiled without floating-point contraction), so the estimate is the one
   Recursion.observe returns, to the last bit. */
#ifndef RLMPC_SLIP_OBSERVE_H
#define RLMPC_SLIP_OBSERVE_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#define SLIP_OBSERVE_API "rlmpc._native.slip.observe_api"

typedef struct {
    /* Recursion.observe(*a) on `recursion`, a = (e_x, e_y, e_theta, x_r, y_r, theta_r, w_l,
       w_r), its estimate (i_l, i_r) into slip: 0, or -1 with TypeError when `recursion` is
       not of the capsule's Recursion type (then nothing changed). */
    int (*observe)(PyObject *recursion, const double a[8], double slip[2]);
} SlipObserveApi;

#endif
