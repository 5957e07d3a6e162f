/* The ControlStep a native step returns (rlmpc.control.step.ControlStep), built in C.

   The binding's step_record(e) returns the finished step, so the Python side of a native
   step is one call: no outputs array made, no result tuple taken apart, no slices, no
   look-ups of the status and source members. The record is bound once per controller
   (step_record_bind) to the ControlStep type, the QPStatus and PlanSource members by value,
   the vectors a step returns (2: w and u, u serving as u_bar too; 3: w, u and u_bar), a
   factory of blocks (C-contiguous writable float64 arrays of shape (rows, 2)) and the array
   type whose (3,) float64 arrays the step reads directly (numpy.ndarray). Each step
   copies its vectors into the next free rows of the current block and returns views of
   them, so each ControlStep holds arrays of its own values (no later step writes into its
   rows), as the outputs array of the step it replaces did. */
#ifndef RLMPC_STEP_RECORD_H
#define RLMPC_STEP_RECORD_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "controller/rlmpc.h"

typedef struct {
    PyTypeObject *step_type; /* ControlStep: a tuple subclass of STEP_RECORD_FIELDS fields */
    PyObject *statuses;      /* tuple of the QPStatus members, by value */
    PyObject *sources;       /* tuple of the PlanSource members, by value */
    PyObject *factory;       /* () -> a new block */
    PyTypeObject *array_type; /* numpy.ndarray: the measured errors read here */
    PyObject *block;         /* the current block, or NULL before the first step */
    Py_buffer view;          /* held while `block` is the current block */
    Py_ssize_t rows, next;   /* rows of the block; the first free one */
    int vectors;             /* rows a step takes: 2 or 3; 0 while unbound */
} StepRecord;

#define STEP_RECORD_FIELDS 9

/* Bind the record: args (step_type, statuses, sources, vectors, factory, array_type), with
   `outputs`
   the entries of the step's outputs (2 x vectors of them are returned). 0, or -1 with
   TypeError or ValueError; a bound record is rebound. */
int step_record_bind(StepRecord *record, PyObject *const *args, Py_ssize_t nargs,
                     int outputs);

/* The measured error e into `e`: 1 where `obj` is exactly of the array type, 1-D, 3 float64
   entries (native byte order) 8 bytes apart, the only measurements read here; 0 for
   anything else (the caller checks it in Python); -1 with an exception set. */
int step_record_error(const StepRecord *record, PyObject *obj, double e[RLMPC_STATES]);

/* Before the step: a block with room for one step (a new one from the factory when the
   current one is full). 0, or -1 with an exception set (a record never bound is a
   RuntimeError); the controller's state is not touched either way. */
int step_record_ready(StepRecord *record);

/* After a successful step whose record is ready: the ControlStep of `result` (a new
   reference), or NULL with an exception set (MemoryError, or a status or source code
   that names no member: SystemError). */
PyObject *step_record_build(StepRecord *record, const rlmpc_step_result *result);

/* Drop every reference the record holds (the controller's deallocation). */
void step_record_clear(StepRecord *record);

#endif
