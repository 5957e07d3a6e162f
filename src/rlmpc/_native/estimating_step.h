/* The slip-estimating controller's step in one C call (rlmpc.control.adaptive).

   Controller.step_estimating(recursion, e, reference, design, band, armed) does
   what SlipAdaptiveController.step does with the estimator's C recursion and the C step:

     1. reads e as step_record does (an exact float64 (3,) ndarray) and checks it finite;
        anything else is NotImplemented, nothing done (the caller refuses it in Python);
     2. observes it: Recursion.observe(e, reference, w) with w the command applied last
        (the controller's previous command, the last step's wheel speeds), through the
        recursion's capsule (slip_observe.h), so the estimate (i_l, i_r) is bit-equal;
     3. if armed and |i_j - design_j| > band for a wheel (the caller's hysteresis band,
        3/4 of its redesign step), returns the estimate
        (i_l, i_r) without stepping: the caller re-designs and steps the new design;
     4. else steps as step_record does: the ControlStep, or the int code of a step that
        failed.

   Every argument is read and checked (TypeError for a wrong count or type) before the
   recursion or the controller changes. */
#ifndef RLMPC_ESTIMATING_STEP_H
#define RLMPC_ESTIMATING_STEP_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "controller/rlmpc.h"
#include "step_record.h"

/* Steps 1-4 on the controller's workspace and record (its caller checked it is idle). */
PyObject *estimating_step(rlmpc_workspace *ws, StepRecord *record, PyObject *const *args,
                          Py_ssize_t nargs);

#endif
