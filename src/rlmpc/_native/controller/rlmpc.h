/*
 * rlmpc: one step of LMPC (paper Eq. 12) or robust tube LMPC (Eqs. 13-18) in C.
 *
 * The same file is compiled into the Python extension (rlmpc._native.step) and into the
 * controller that `rlmpc export` writes, so the exported controller is the library's own
 * step, not a re-implementation. The step is the one of rlmpc.control.controller, operation
 * for operation:
 *
 *   1. (trajectory) select the sample's window: its reference [v_r, omega_r, w_ff] (the
 *      stored table's row, or a streaming step's preview) gives the feedforward, A(k), B(k)
 *      and the output maps, and the QP window is condensed from the horizon's samples
 *      (sample_model.h, window.h);
 *   2. (robust) the tube membership test of y = e - e_bar in Z; outside it, re-anchor
 *      e_bar = e and plan with LMPC's own QP on the untightened sets;
 *   3. the condensed QP from e (or e_bar): [f; lower; upper] = base + map [e0; u_ref],
 *      DAQP, the optimality re-check max(C eta - upper, lower - C eta) <= slack and one
 *      cold retry; then the fallback chain: shifted plan eta <- A_l^T eta if feasible, the
 *      relaxed QP (no state rows), the emergency law sat(K e0);
 *   4. the output map: [w; u; u_bar; e_bar+] = base + M [v; e; e_bar] (Eqs. 14-15);
 *   5. the command guard: w into [w_min, w_max] and w(k-1) +- Ts a_max.
 *
 * Memory: every array is the caller's. The constant data (rlmpc_controller_data) is read
 * only; the mutable state (rlmpc_workspace) holds the plans, the nominal state, the last
 * command and DAQP's workspaces, whose arrays the caller provides (rlmpc_qp_storage). Nothing
 * is allocated, printed or read from a file, so two controllers (different prefixes) can live
 * in one program, and the code runs on a microcontroller without a heap.
 *
 * Numbers: c_float is DAQP's (double, or float with DAQP_SINGLE_PRECISION).
 */
#ifndef RLMPC_H
#define RLMPC_H

#include "types.h" /* DAQP: c_float, DAQPProblem, DAQPSettings, DAQPWorkspace */

#ifdef __cplusplus
extern "C" {
#endif

/* Symbol prefix: compile with -DRLMPC_PREFIX=name_ to rename every function. */
#ifndef RLMPC_PREFIX
#define RLMPC_PREFIX rlmpc_
#endif
#define RLMPC_CAT_(a, b) a##b
#define RLMPC_CAT(a, b) RLMPC_CAT_(a, b)
#define RLMPC_NAME(name) RLMPC_CAT(RLMPC_PREFIX, name)

#define RLMPC_STATES 3 /* e = [e_x, e_y, e_theta] */
#define RLMPC_MAX_SIZE 64    /* decision variables of a QP (standard MPC over 32 steps) */
#define RLMPC_MAX_OUTPUTS 16
#define RLMPC_INPUTS 2 /* u = [u_l, u_r] */

/* The codes (enum rlmpc_qp_status, rlmpc_plan_source, rlmpc_error: only RLMPC_OPTIMAL is a
   QP's success; RLMPC_ERROR_NOT_READY is also what a zero-filled workspace returns on every
   call), RLMPC_SLACK_FACTOR and the structs' fields, generated from rlmpc.control.design. */
#include "rlmpc_fields.h"

/* Integer fields in the fields' length expressions (rlmpc_fields.h) are read wide. */
#ifndef RLMPC_COUNT
#define RLMPC_COUNT(x) ((long long)(x))
#endif
#define RLMPC_DECLARE_INT(name) int name;
#define RLMPC_DECLARE_REAL(name) c_float name;
#define RLMPC_DECLARE_ARRAY(name, length, present, optional) const c_float *name;
#define RLMPC_DECLARE_POINTER(name, type, optional) const type *name;
#define RLMPC_DECLARE_EMBEDDED(name, type) type name;
#define RLMPC_DECLARE(FIELDS) FIELDS(RLMPC_DECLARE_INT, RLMPC_DECLARE_REAL, RLMPC_DECLARE_ARRAY, \
                                     RLMPC_DECLARE_POINTER, RLMPC_DECLARE_EMBEDDED)

/*
 * Along a trajectory the design stores per sample only the reference, [v_r, omega_r, w_ff_l,
 * w_ff_r] (rlmpc_controller_data.reference), and the step computes what varies from it
 * (sample_model.h): A(k), B(k) with the error model's constants (rlmpc_error_model: Euler
 * or the exact ZOH, Ts, B_c) and each input box with a rule (rlmpc_input_rule:
 * [w_min, w_max] - w_ff(k) tightened by margins, possibly clamped to a region, shrunk).
 */
typedef struct rlmpc_error_model {
    RLMPC_DECLARE(RLMPC_ERROR_MODEL_FIELDS)
} rlmpc_error_model;

typedef struct rlmpc_input_rule {
    RLMPC_DECLARE(RLMPC_INPUT_RULE_FIELDS)
} rlmpc_input_rule;

/*
 * Along a trajectory, what each window is condensed from at the step (rlmpc.control.qp.
 * WindowSource) besides the reference, so memory grows by the reference's numbers per sample
 * and not by a window: window w predicts with A(w+j), B(w+j) of reference samples w..w+Np-1,
 * bounds its inputs by the `inputs` box at w_ff(w+j), its input steps by step_lower/upper(j)
 * - (w_ff(w+j) - w_ff(w+j-1)) (j >= 1; row 0: no jump), with state rows every predicted
 * error by the state box and, with first_rows > 0, the first predicted error by
 * first_lower <= F e_1 <= first_upper (a terminal set's rows, the same in every window;
 * e_1 = A(w) e_0 + B(w) L_0 eta is condensed per window). Row-major arrays.
 */
typedef struct rlmpc_window_source {
    RLMPC_DECLARE(RLMPC_WINDOW_SOURCE_FIELDS)
} rlmpc_window_source;

/*
 * One condensed QP over `windows` windows (rlmpc.control.qp._Layout): window w has
 * Hessian H_w (size x size), constraint matrix C_w (rows x size) and the maps of the
 * parameter p = [e0; u_ref] (params = 3, or 5 with input-step rows). Per window, row-major:
 *   moving_map_t  (params x (size + 2 rows)): [f; lower; upper] = base + map^T' p, i.e. the
 *                 transposed storage of the Fortran-ordered map of rlmpc.affine;
 *   check_map_t   ((size + params) x (2 rows)) and check_base (2 rows): eta is feasible iff
 *                 max(check_base + check_map [eta; p]) <= slack (the step re-checks C eta
 *                 against the bounds it formed instead, which is the same test).
 * lower0/upper0 are window 0's bounds at p = 0, the data DAQP is set up with.
 * With a `source` the windows are condensed at the step and these arrays are NULL.
 */
typedef struct rlmpc_qp_data {
    RLMPC_DECLARE(RLMPC_QP_DATA_FIELDS)
} rlmpc_qp_data;

/* A QP and the fallback chain around it (rlmpc.control.fallback.PlanFollower); the emergency
   law's box is emergency_lower/upper on a constant model, else emergency_box at w_ff(k). */
typedef struct rlmpc_follower_data {
    RLMPC_DECLARE(RLMPC_FOLLOWER_DATA_FIELDS)
} rlmpc_follower_data;

/*
 * A designed controller. `outputs` rows of the output map: 2 m for LMPC ([w; u]),
 * 3 m + n for robust LMPC ([w; u; u_bar; e_bar+]); its base is [w_ff(k); 0]. Row-major:
 *   input_map_t (columns x outputs) with columns m (LMPC) or m + 2 n (robust: [u_bar; e;
 *   e_bar]), plan_map_t the same map with u(0) = L_0 eta (size, or size + 2 n, columns);
 *   along a trajectory the robust controller builds both at each sample from A(k), B(k)
 *   of the sample's reference (Eq. 15; rlmpc_sample_model), the gain and L_0, and these two
 *   are NULL;
 *   reference: [v_r, omega_r, w_ff_l, w_ff_r] per sample (one row on a constant model), the
 *   only per-sample data; model: the error model's constants along a trajectory.
 * The robust controller's first input step is measured from ref = -w_ff(k) + ref_map
 * [w(k-1); e; e_bar] (ref_map stored as (m + 2 n) x m); LMPC's from w(k-1) - w_ff(k).
 * Membership: y in Z iff the inner test max_f |inner[f] . (e - c - e_bar)| <= limit holds or
 * max_f |gauge[f] . (e - e_bar - c)| <= limit (rows of unit-gauge directions, 3 each).
 */
typedef struct rlmpc_controller_data {
    RLMPC_DECLARE(RLMPC_CONTROLLER_DATA_FIELDS)
} rlmpc_controller_data;

/* Arrays DAQP needs for one QP of `size` variables and `rows` rows; see rlmpc_qp_storage_doubles. */
typedef struct {
    DAQPWorkspace work;
    DAQPProblem problem;
    DAQPSettings settings;
    c_float *reals;  /* RLMPC_QP_REALS(size, rows) entries */
    int *ints;       /* RLMPC_QP_INTS(size, rows) entries */
    c_float *window; /* RLMPC_WINDOW_REALS(size, rows, Np) with a source, else NULL */
} rlmpc_qp_storage;

#define RLMPC_TRI(n) (((n) + 1) * ((n) + 2) / 2)
/* lam, lam_star, D, xldl, zldl (n + 1 each), L, u, xold, eta, Rinv, v, zero f (n each, Rinv
   n (n + 1) / 2), scaling, Mu, dupper, dlower (rows each), M (n rows), moving (n + 2 rows),
   the re-check's values (2 rows) */
#define RLMPC_QP_REALS(n, rows) (5 * ((n) + 1) + RLMPC_TRI(n) + 5 * (n) + (n) * ((n) + 1) / 2 \
                                 + 4 * (rows) + (n) * (rows) + (n) + 4 * (rows))
/* A window condensed at the step: H, C, the bounds' base [0; lower; upper], then Phi and
   Gamma L (Np n rows each), one block's W Gamma L (n rows) and F (size x n); the bounds at
   p are formed from these (rlmpc_window_bounds), no map of p is stored */
#define RLMPC_WINDOW_REALS(size, rows, horizon) \
    ((size) * (size) + (rows) * (size) + (size) + 2 * (rows) \
     + (horizon) * RLMPC_STATES * (RLMPC_STATES + (size)) + 2 * RLMPC_STATES * (size))
/* WS (n + 1), prox_mask (n), sense and a cold sense (rows each) */
#define RLMPC_QP_INTS(n, rows) (2 * (n) + 1 + 2 * (rows))

/* The mutable state of one QP (rlmpc.control.qp.CondensedQP / TimeVaryingQP). */
typedef struct {
    const rlmpc_qp_data *data;
    const rlmpc_controller_data *controller; /* the reference, error model and wheel box */
    rlmpc_qp_storage *storage;
    c_float *moving;   /* [f; lower; upper], read by DAQP */
    c_float *checks;   /* the re-check's 2 rows values */
    /* the window DAQP holds: into the data, or the storage's window condensed at the step */
    const c_float *hessian, *constraints, *moving_map_t, *moving_base, *check_map_t,
        *check_base;
    c_float slack;
    c_float *eta;      /* the last solve's solution */
    int *cold;         /* an empty working set */
    int cold_next;     /* the last solve failed: start the next one cold */
    int window;        /* the window DAQP holds (-1: none yet, condense at the next use) */
    int wanted;        /* the window selected for the next solve or test */
    const c_float *rows; /* the reference samples of the wanted window (Np rows) */
} rlmpc_qp;

/* The mutable state of a follower: its QPs and its previous plan. */
typedef struct {
    const rlmpc_follower_data *data;
    rlmpc_qp qp, relaxed;
    c_float plan[RLMPC_MAX_SIZE]; /* the plan applied last */
    int has_plan;
    int windowed;
    int sample;
    const c_float *rows; /* the reference samples of `sample` (the stored table or a preview) */
} rlmpc_follower;

/* A controller's state: the caller owns it (and its QPs' storage). It holds pointers into
   itself and into that storage (the QPs' arrays, DAQP's workspaces), so it must not be
   copied: a memcpy'd copy still writes into the original's arrays. Initialise each
   workspace with rlmpc_init instead (a static or zero-filled one before that is not ready). */
typedef struct {
    const rlmpc_controller_data *data;
    rlmpc_follower planner, outside;
    c_float nominal[RLMPC_STATES];  /* e_bar (robust) */
    c_float previous[RLMPC_INPUTS]; /* the command applied last, rad/s */
    /* the output maps of the sample (a trajectory's robust controller builds them) */
    c_float input_map_t[(RLMPC_INPUTS + 2 * RLMPC_STATES) * (3 * RLMPC_INPUTS + RLMPC_STATES)];
    c_float plan_map_t[(RLMPC_MAX_SIZE + 2 * RLMPC_STATES) * (3 * RLMPC_INPUTS + RLMPC_STATES)];
    int sample;                     /* the trajectory sample the next step is for (0: constant) */
    int ready;
    int previous_pending;           /* streaming, reset without a command: w(k-1) = w_ff(0) */
} rlmpc_workspace;

/* What one step returns (rlmpc.control.step.ControlStep). */
typedef struct {
    c_float outputs[RLMPC_MAX_OUTPUTS]; /* [w; u] or [w; u; u_bar; e_bar+] */
    int status;      /* enum rlmpc_qp_status of this step's QP */
    int source;      /* enum rlmpc_plan_source */
    int iterations;  /* DAQP iterations, retries included */
    c_float solve_time; /* s inside DAQP (0 where DAQP is built without PROFILING) */
    int saturated;   /* the guard moved the command by more than its tolerance */
    int recovered;   /* the robust controller re-anchored its nominal state */
} rlmpc_step_result;

/* Bind the workspace to the data and to storage for its QPs (up to 4: the planner's QP and
   relaxed QP, then the outside follower's), and set DAQP up for each. Returns RLMPC_OK or
   RLMPC_ERROR_SETUP (a QP past RLMPC_MAX_SIZE variables, more than RLMPC_MAX_OUTPUTS
   outputs, or an H DAQP cannot factor; the workspace is then left not ready).
   Allocation-free: storage[i] must hold RLMPC_QP_REALS / _INTS entries. */
int RLMPC_NAME(init)(rlmpc_workspace *ws, const rlmpc_controller_data *data,
                     rlmpc_qp_storage *storage[4]);

/* Start a run at `start` from measured error e0 (robust: e_bar = e0) and the command the robot
   runs at now (NULL: the sample's feedforward), clipped into the wheel box. */
int RLMPC_NAME(reset)(rlmpc_workspace *ws, const c_float e0[RLMPC_STATES],
                      const c_float previous[RLMPC_INPUTS], int start);

/* One step from measured error e. Returns RLMPC_OK (result filled, state advanced) or an
   error code (RLMPC_ERROR_OVERFLOW: the plan chain may have moved, the nominal, the last
   command and the sample have not). A streaming controller returns RLMPC_ERROR_PREVIEW:
   it steps with rlmpc_step_preview. */
int RLMPC_NAME(step)(rlmpc_workspace *ws, const c_float e[RLMPC_STATES],
                     rlmpc_step_result *result);

/* Streaming (data->streaming): one step from measured error e with the reference preview
   given by the caller, LinearMPC.jl's convention: `preview` holds `count` samples of the
   reference from the sample this step is for, each [v_r m/s, omega_r rad/s, w_ff_l rad/s,
   w_ff_r rad/s] (RLMPC_REFERENCE_WIDTH numbers, row after row); the step reads the first
   RLMPC_PREVIEW(data) of them (the horizon) and keeps no pointer to them after it returns,
   so a path of any length runs in the workspace's fixed memory. Returns as rlmpc_step,
   and RLMPC_ERROR_PREVIEW for a NULL preview, fewer than RLMPC_PREVIEW(data) samples or a
   value that is not finite (nothing changed), RLMPC_ERROR_ARGUMENT for a NULL e or result,
   RLMPC_ERROR_NOT_READY for a controller that does not stream or was not reset. */
int RLMPC_NAME(step_preview)(rlmpc_workspace *ws, const c_float e[RLMPC_STATES],
                             const c_float *preview, int count, rlmpc_step_result *result);

/* The reference samples a streaming step reads: the horizon Np of the planner's QP. */
#define RLMPC_PREVIEW(data) ((data)->planner.qp->source->horizon)

#ifdef __cplusplus
}
#endif

#endif /* RLMPC_H */
