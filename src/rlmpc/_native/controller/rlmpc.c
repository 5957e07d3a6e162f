/*
 * rlmpc: one controller step in C (see rlmpc.h for what it is and the order of operations).
 *
 * Invariants kept from rlmpc.control:
 *   - a QP solution is OPTIMAL only if DAQP says exit flag 1 AND the re-check passes;
 *   - a warm solve that is not OPTIMAL is retried once from an empty working set, and the
 *     next solve starts cold after a failure (DAQP's kept working set may be stale);
 *   - a time-varying QP switches DAQP's H and C lazily, at the first solve or feasibility
 *     test after its window was selected, and keeps the working set across the switch;
 *   - no command leaves the wheel box or the step limit (the guard is the last operation).
 * Every affine map is evaluated column by column in the order rlmpc.affine uses, so the
 * Python and the native step round alike.
 */
#include "rlmpc.h"

#include <limits.h>
#include <math.h>
#include <string.h>

#include "api.h"       /* daqp_solve, daqp_default_settings */
#include "constants.h" /* DAQP_UPDATE_* */
#include "daqp.h"      /* reset_daqp_workspace */
#include "utils.h"     /* daqp_update_ldp */
#include "sample_model.h"
#include "window.h"
#include "window_ldp.h"
#include "funnel.h"

#define N_STATES RLMPC_STATES
#define N_INPUTS RLMPC_INPUTS
#define RLMPC_ABS(x) ((x) < 0 ? -(x) : (x)) /* no promotion to double in a float build */

/* ---- small dense kernels ---------------------------------------------------------------- */

/* y = base + M x with M stored column by column (map_t: cols x rows, row-major). */
static void affine(c_float *restrict y, int rows, const c_float *restrict map_t,
                   const c_float *restrict base, const c_float *const *parts,
                   const int *lengths, int count) {
    int i, j, k;
    const c_float *column = map_t;
    for (i = 0; i < rows; ++i) y[i] = base[i];
    for (j = 0; j < count; ++j) {
        for (k = 0; k < lengths[j]; ++k, column += rows) {
            const c_float xk = parts[j][k];
            for (i = 0; i < rows; ++i) y[i] += column[i] * xk;
        }
    }
}

/* y = M x, M row-major (rows x cols). */
static void product(c_float *y, int rows, int cols, const c_float *m, const c_float *x) {
    int i, j;
    for (i = 0; i < rows; ++i) {
        c_float acc = 0;
        for (j = 0; j < cols; ++j) acc += m[i * cols + j] * x[j];
        y[i] = acc;
    }
}

/* ---- the window a QP holds --------------------------------------------------------------- */

/* Point qp at window w of its data: into the given windows, or condensed now into the
   storage's window from the reference rows qp->rows (a trajectory's QP; NULL: a neutral
   row, v_r = omega_r = w_ff = 0, for the whole horizon, what a streaming controller sets
   DAQP up with before it has a preview); DAQP is not told (see switch_window). */
static void use_window(rlmpc_qp *qp, int w) {
    const rlmpc_qp_data *d = qp->data;
    const int size = d->size, rows = d->rows, moving = size + 2 * rows;
    if (d->source != NULL) {
        static const c_float neutral[RLMPC_REFERENCE_WIDTH] = {0};
        rlmpc_window win;
        RLMPC_NAME(condense_window)(d, qp->controller, qp->rows != NULL ? qp->rows : neutral,
                                    qp->rows != NULL ? RLMPC_REFERENCE_WIDTH : 0,
                                    qp->storage->window, &win);
        qp->hessian = win.hessian;
        qp->constraints = win.constraints;
        qp->moving_map_t = NULL; /* the bounds at p are formed from the window's arrays */
        qp->moving_base = win.moving_base;
        qp->check_map_t = qp->check_base = NULL; /* the re-check needs C and the bounds */
        qp->slack = win.slack;
    } else {
        qp->hessian = d->hessian + (size_t)w * size * size;
        qp->constraints = d->constraints + (size_t)w * rows * size;
        qp->moving_map_t = d->moving_map_t + (size_t)w * d->params * moving;
        qp->moving_base = d->moving_base + (size_t)w * moving;
        qp->check_map_t = d->check_map_t + (size_t)w * (size + d->params) * 2 * rows;
        qp->check_base = d->check_base + (size_t)w * 2 * rows;
        qp->slack = d->slack[w];
    }
    qp->window = w;
}

/* ---- DAQP on caller storage --------------------------------------------------------------- */

/* What setup_daqp does for a QP of `rows` general rows (no simple bounds, soft or binary
   constraints), with the caller's arrays instead of malloc: the workspace of
   allocate_daqp_workspace and allocate_daqp_ldp, then the LDP formed by daqp_update_ldp. */
static int bind_daqp(rlmpc_qp *qp, const rlmpc_qp_data *d, const rlmpc_controller_data *c,
                     rlmpc_qp_storage *s) {
    const int n = d->size, m = d->rows;
    DAQPWorkspace *w = &s->work;
    c_float *r = s->reals;
    int *z = s->ints;
    int i, flag;

    memset(w, 0, sizeof(*w));
    memset(&s->problem, 0, sizeof(s->problem));
    memset(r, 0, sizeof(c_float) * (size_t)RLMPC_QP_REALS(n, m));
    memset(z, 0, sizeof(int) * (size_t)RLMPC_QP_INTS(n, m));
    daqp_default_settings(&s->settings);
    w->settings = &s->settings;

    w->n = n;
    w->lam = r; r += n + 1;
    w->lam_star = r; r += n + 1;
    w->D = r; r += n + 1;
    w->xldl = r; r += n + 1;
    w->zldl = r; r += n + 1;
    w->L = r; r += RLMPC_TRI(n);
    w->u = r; r += n;
    w->x = w->u;
    w->xold = r; r += n;
    qp->eta = r; r += n;
    w->Rinv = r; r += n * (n + 1) / 2;
    w->v = r; r += n;
    s->problem.f = r; r += n; /* f = 0 at setup, as rlmpc.control.qp sets DAQP up */
    w->scaling = r; r += m;
    w->Mu = r; r += m;
    w->dupper = r; r += m;
    w->dlower = r; r += m;
    w->M = r; r += n * m;
    qp->moving = r; r += n + 2 * m;
    qp->checks = r;
    w->WS = z; z += n + 1;
    w->prox_mask = z; z += n;
    w->sense = z; z += m;
    qp->cold = z;
    w->outer_iter = 1;
    reset_daqp_workspace(w);

    qp->data = d;
    qp->controller = c;
    qp->storage = s;
    qp->rows = c->streaming ? NULL : c->reference; /* window 0's samples */
    if (d->source != NULL) RLMPC_NAME(prepare_window)(d, c, s->window);
    use_window(qp, 0);
    s->problem.n = n;
    s->problem.m = m;
    s->problem.ms = 0;
    s->problem.H = (c_float *)qp->hessian;
    s->problem.A = (c_float *)qp->constraints;
    /* window 0's bounds at p = 0 */
    s->problem.blower = (c_float *)(d->source != NULL ? qp->moving_base + n : d->lower0);
    s->problem.bupper = (c_float *)(d->source != NULL ? qp->moving_base + n + m : d->upper0);
    s->problem.sense = qp->cold; /* all zeros: every row an inactive inequality */
    flag = daqp_update_ldp(DAQP_UPDATE_M | DAQP_UPDATE_d | DAQP_UPDATE_sense |
                           DAQP_UPDATE_Rinv | DAQP_UPDATE_v, w, &s->problem);
    if (flag < 0) return RLMPC_ERROR_SETUP;
    /* rlmpc's settings, set after the setup as rlmpc.control.qp does */
    s->settings.iter_limit = d->iter_limit;
    s->settings.primal_tol = d->primal_tol;
    for (i = 0; i < m; ++i) qp->cold[i] = 0;
    qp->cold_next = 0;
    qp->wanted = 0;
    return RLMPC_OK;
}

static int moving_size(const rlmpc_qp_data *d) { return d->size + 2 * d->rows; }

/* Make the selected window (not DAQP's yet) the QP's: H and C in DAQP's problem with the
   constraint states `sense` (DAQP's own: the working set kept, as daqp.Model.update(H=, A=,
   ...) after a solve; or the cold ones), R^-1 and M formed for them (window_ldp.h); returns
   what DAQP's next update must still form, so that one update takes the new window and the
   new bounds together. */
static int switch_window(rlmpc_qp *qp, const int *sense) {
    DAQPWorkspace *w = &qp->storage->work;
    DAQPProblem *p = &qp->storage->problem;
    int i;
    use_window(qp, qp->wanted);
    p->H = (c_float *)qp->hessian;
    p->A = (c_float *)qp->constraints;
    if (sense != w->sense) { /* installed first, as DAQP's update installs them before M */
        for (i = 0; i < qp->data->rows; ++i) w->sense[i] = sense[i];
    }
    p->sense = w->sense;
    return RLMPC_NAME(window_ldp)(w, p->H, qp->constraints);
}

/* max(C eta - upper, lower - C eta) <= slack on the window DAQP holds, with the bounds
   qp_solve gave DAQP (qp->moving: valid for the e0 and u_ref of this step's solve); a NaN
   fails (so NaN never passes "<= slack"). (C eta)_r is summed from 0 in column order, as
   rlmpc.affine.max_bound_violation sums it. */
static int qp_satisfies_bounds(const rlmpc_qp *qp, const c_float *eta) {
    const int size = qp->data->size, rows = qp->data->rows;
    const c_float *lower = qp->moving + size, *upper = qp->moving + size + rows;
    const c_float *row = qp->constraints;
    c_float worst = -INFINITY;
    int r, c;
    for (r = 0; r < rows; ++r, row += size) {
        c_float value = 0, above, below;
        for (c = 0; c < size; ++c) value += row[c] * eta[c];
        above = value - upper[r];
        below = lower[r] - value;
        if (isnan(above) || isnan(below)) return 0;
        if (above > worst) worst = above;
        if (below > worst) worst = below;
    }
    return worst <= qp->slack;
}

static int daqp_status(int exitflag) {
    if (exitflag == -1) return RLMPC_INFEASIBLE;
    if (exitflag == -4) return RLMPC_ITERATION_LIMIT;
    return RLMPC_NUMERICAL_FAILURE;
}

/* One DAQP solve of the data in the workspace: eta, exit flag, iterations and time. */
static int daqp_once(rlmpc_qp *qp, int *iterations, c_float *solve_time) {
    DAQPResult res;
    memset(&res, 0, sizeof(res));
    res.x = qp->eta;
    res.lam = NULL;
    daqp_solve(&res, &qp->storage->work);
    *iterations += res.iter;
    *solve_time += res.solve_time;
    return res.exitflag;
}

/* CondensedQP.solve: the QP from e0 (and u_ref) with the re-check and the cold retry.
   eta is qp->eta; returns the status. */
static int qp_solve(rlmpc_qp *qp, const c_float *e0, const c_float *ref, int *iterations,
                    c_float *solve_time) {
    const rlmpc_qp_data *d = qp->data;
    DAQPWorkspace *w = &qp->storage->work;
    DAQPProblem *p = &qp->storage->problem;
    const c_float *parts[2] = {e0, ref};
    const int lengths[2] = {N_STATES, N_INPUTS};
    const int rows = moving_size(d);
    int exitflag, mask = DAQP_UPDATE_v | DAQP_UPDATE_d;

    *iterations = 0;
    *solve_time = 0;
    if (qp->wanted != qp->window) {
        mask |= switch_window(qp, qp->cold_next ? qp->cold : w->sense);
    } else if (qp->cold_next) {
        p->sense = qp->cold;
        mask |= DAQP_UPDATE_sense;
    }
    if (d->source != NULL)
        RLMPC_NAME(window_bounds)(d, qp->storage->window, e0, ref, qp->moving);
    else
        affine(qp->moving, rows, qp->moving_map_t, qp->moving_base, parts, lengths,
               d->params == N_STATES ? 1 : 2);
    p->f = qp->moving;
    p->blower = qp->moving + d->size;
    p->bupper = qp->moving + d->size + d->rows;
    daqp_update_ldp(mask, w, p);
    exitflag = daqp_once(qp, iterations, solve_time);
    if (exitflag == 1 && qp_satisfies_bounds(qp, qp->eta)) {
        qp->cold_next = 0;
        return RLMPC_OPTIMAL;
    }
    if (!qp->cold_next) { /* the kept working set may be stale: retry cold once */
        p->sense = qp->cold;
        daqp_update_ldp(DAQP_UPDATE_sense, w, p);
        exitflag = daqp_once(qp, iterations, solve_time);
        if (exitflag == 1 && qp_satisfies_bounds(qp, qp->eta)) return RLMPC_OPTIMAL;
    }
    qp->cold_next = 1;
    return exitflag == 1 ? RLMPC_NUMERICAL_FAILURE : daqp_status(exitflag);
}

/* ---- the fallback chain (_PlanFollower.plan) ---------------------------------------------- */

/* Plan for sample k, whose reference rows (and the horizon's after them) are `rows`. */
static void follower_select(rlmpc_follower *f, int k, const c_float *rows) {
    f->windowed = 1;
    f->sample = k;
    f->rows = rows;
    f->qp.wanted = k;
    f->qp.rows = rows;
}

/* v (the plan, or the emergency input) and its source; *status etc. are the QP's.
   feedforward: w_ff of the sample (the emergency box along a trajectory follows it). */
static int follower_plan(rlmpc_follower *f, const rlmpc_controller_data *c,
                         const c_float *feedforward, const c_float *e0, const c_float *ref,
                         c_float *v, int *source, int *status, int *iterations,
                         c_float *solve_time) {
    const rlmpc_follower_data *d = f->data;
    const int size = d->qp->size;
    int i;
    *status = qp_solve(&f->qp, e0, ref, iterations, solve_time);
    if (*status == RLMPC_OPTIMAL) {
        for (i = 0; i < size; ++i) v[i] = f->plan[i] = f->qp.eta[i];
        f->has_plan = 1;
        *source = RLMPC_FROM_PLAN;
        return RLMPC_OK;
    }
    if (f->has_plan) {
        c_float shifted[RLMPC_MAX_SIZE] = {0};
        /* the solve switched the window and formed the bounds of e0 and ref */
        product(shifted, size, size, d->shift, f->plan);
        if (qp_satisfies_bounds(&f->qp, shifted)) {
            for (i = 0; i < size; ++i) v[i] = f->plan[i] = shifted[i];
            *source = RLMPC_SHIFTED;
            return RLMPC_OK;
        }
    }
    if (d->relaxed != NULL) {
        int relaxed_iterations;
        c_float relaxed_time;
        if (f->windowed) {
            f->relaxed.wanted = f->sample;
            f->relaxed.rows = f->rows;
        }
        if (qp_solve(&f->relaxed, e0, ref, &relaxed_iterations, &relaxed_time) ==
            RLMPC_OPTIMAL) {
            for (i = 0; i < size; ++i) v[i] = f->plan[i] = f->relaxed.eta[i];
            f->has_plan = 1;
            *source = RLMPC_RELAXED;
            return RLMPC_OK;
        }
    }
    {
        c_float box_lower[N_INPUTS], box_upper[N_INPUTS], gain[N_INPUTS];
        const c_float *lower = d->emergency_lower, *upper = d->emergency_upper;
        if (d->emergency_box != NULL) { /* the sample's box, from its feedforward */
            RLMPC_NAME(input_box)(d->emergency_box, c->wheel_lower, c->wheel_upper, feedforward,
                                  box_lower, box_upper);
            lower = box_lower;
            upper = box_upper;
        }
        product(gain, N_INPUTS, N_STATES, d->gain, e0);
        for (i = 0; i < N_INPUTS; ++i) {
            if (!isfinite(gain[i])) return RLMPC_ERROR_OVERFLOW;
        }
        for (i = 0; i < N_INPUTS; ++i) {
            c_float u = gain[i] > lower[i] ? gain[i] : lower[i];
            v[i] = u < upper[i] ? u : upper[i];
        }
        f->has_plan = 0;
        *source = RLMPC_EMERGENCY;
        return RLMPC_OK;
    }
}

static int follower_init(rlmpc_follower *f, const rlmpc_follower_data *d,
                         const rlmpc_controller_data *c, rlmpc_qp_storage *qp_storage,
                         rlmpc_qp_storage *relaxed_storage) {
    memset(f, 0, sizeof(*f));
    f->data = d;
    if (d->qp == NULL) return RLMPC_OK;
    if (bind_daqp(&f->qp, d->qp, c, qp_storage) != RLMPC_OK) return RLMPC_ERROR_SETUP;
    if (d->relaxed != NULL &&
        bind_daqp(&f->relaxed, d->relaxed, c, relaxed_storage) != RLMPC_OK)
        return RLMPC_ERROR_SETUP;
    return RLMPC_OK;
}

/* ---- the controller ----------------------------------------------------------------------- */

/* y = e - e_bar in Z (TubeMembership.gauge == 0). */
static int inside_tube(const rlmpc_controller_data *d, const c_float *e, const c_float *e_bar) {
    c_float y[N_STATES], centred[N_STATES];
    int f, i;
    for (i = 0; i < N_STATES; ++i) {
        const c_float c = d->centre == NULL ? 0 : d->centre[i];
        centred[i] = (d->centre == NULL ? e[i] : e[i] - c) - e_bar[i];
        y[i] = (e[i] - e_bar[i]) - c;
    }
    if (d->inner_count > 0) {
        /* the pre-test: an ellipsoid inside the inner set (rlmpc.sets.tube), so it says
           inside only where the inner test would; a NaN fails "<=" and goes on */
        const c_float *w = d->ellipsoid;
        const c_float x0 = w[0] * centred[0];
        const c_float x1 = w[3] * centred[0] + w[4] * centred[1];
        const c_float x2 = w[6] * centred[0] + w[7] * centred[1] + w[8] * centred[2];
        c_float worst = 0;
        if (x0 * x0 + x1 * x1 + x2 * x2 <= d->ellipsoid_limit) return 1;
        int nan = 0;
        for (f = 0; f < d->inner_count; ++f) {
            const c_float *r = d->inner + 3 * f;
            const c_float v = RLMPC_ABS(r[0] * centred[0] + r[1] * centred[1] + r[2] * centred[2]);
            if (isnan(v)) nan = 1;
            if (v > worst) worst = v;
        }
        if (!nan && worst <= d->gauge_limit) return 1;
    }
    {
        c_float worst = -INFINITY;
        for (f = 0; f < d->gauge_count; ++f) {
            const c_float *r = d->gauge + 3 * f;
            const c_float v = RLMPC_ABS(r[0] * y[0] + r[1] * y[1] + r[2] * y[2]);
            worst = v > worst ? v : worst;
        }
        if (isnan(y[0]) || isnan(y[1]) || isnan(y[2])) return 1; /* NaN gauge: not "> 0" */
        if (worst < 0) worst = 0;
        return !(worst > d->gauge_limit);
    }
}

/* The largest QP of a follower (0: none). */
static int follower_size(const rlmpc_follower_data *f) {
    int size = f->qp == NULL ? 0 : f->qp->size;
    if (f->relaxed != NULL && f->relaxed->size > size) size = f->relaxed->size;
    return size;
}

int RLMPC_NAME(init)(rlmpc_workspace *ws, const rlmpc_controller_data *data,
                     rlmpc_qp_storage *storage[4]) {
    memset(ws, 0, sizeof(*ws)); /* data NULL: every later call returns RLMPC_ERROR_NOT_READY */
    if (data->outputs > RLMPC_MAX_OUTPUTS || data->planner.qp == NULL ||
        follower_size(&data->planner) > RLMPC_MAX_SIZE ||
        follower_size(&data->outside) > RLMPC_MAX_SIZE)
        return RLMPC_ERROR_SETUP;
    if (follower_init(&ws->planner, &data->planner, data, storage[0], storage[1]) != RLMPC_OK ||
        follower_init(&ws->outside, &data->outside, data, storage[2], storage[3]) != RLMPC_OK) {
        memset(ws, 0, sizeof(*ws)); /* a failed init leaves no half-bound workspace */
        return RLMPC_ERROR_SETUP;
    }
    ws->data = data; /* bound last: a workspace with data is fully set up */
    return RLMPC_OK;
}

/* Every QP of the workspace holds no window: the next solve condenses its own. */
static void forget_windows(rlmpc_workspace *ws) {
    ws->planner.qp.window = ws->planner.relaxed.window = -1;
    ws->outside.qp.window = ws->outside.relaxed.window = -1;
}

int RLMPC_NAME(reset)(rlmpc_workspace *ws, const c_float e0[RLMPC_STATES],
                      const c_float previous[RLMPC_INPUTS], int start) {
    const rlmpc_controller_data *d;
    const c_float *feedforward = NULL;
    int i;
    if (ws == NULL || ws->data == NULL) return RLMPC_ERROR_NOT_READY; /* never initialised */
    d = ws->data;
    if (e0 == NULL) return RLMPC_ERROR_ARGUMENT;
    if (start < 0 || (d->time_varying && !d->streaming && start >= d->windows) ||
        (d->streaming && start != 0))
        return RLMPC_ERROR_SAMPLE; /* a streaming run starts where its first preview does */
    for (i = 0; i < N_STATES; ++i) {
        if (!isfinite(e0[i])) return RLMPC_ERROR_MEASUREMENT;
    }
    if (previous != NULL) {
        for (i = 0; i < N_INPUTS; ++i) {
            if (!isfinite(previous[i])) return RLMPC_ERROR_MEASUREMENT;
        }
    }
    ws->sample = start;
    if (d->streaming) { /* the first step's preview gives the samples (and w_ff(0)) */
        forget_windows(ws);
        ws->previous_pending = previous == NULL;
    } else {
        feedforward = d->reference +
                      (size_t)(d->time_varying ? start : 0) * RLMPC_REFERENCE_WIDTH + 2;
        if (d->time_varying)
            follower_select(&ws->planner, start,
                            d->reference + (size_t)start * RLMPC_REFERENCE_WIDTH);
    }
    for (i = 0; i < N_STATES; ++i) ws->nominal[i] = e0[i];
    if (d->funnel) RLMPC_NAME(funnel_nominal)(d, start, ws->nominal); /* its table's e_bar */
    for (i = 0; i < N_INPUTS; ++i) {
        if (previous != NULL) {
            c_float w = previous[i];
            w = w > d->wheel_lower ? w : d->wheel_lower;
            w = w < d->wheel_upper ? w : d->wheel_upper;
            ws->previous[i] = w;
        } else {
            ws->previous[i] = feedforward != NULL ? feedforward[i] : 0;
        }
    }
    ws->planner.has_plan = 0;
    ws->outside.has_plan = 0;
    ws->ready = 1;
    return RLMPC_OK;
}

/* The command guard (rlmpc.affine.limit_command): -1 if out is not finite, else the count of
   entries moved by more than the tolerance; w is clipped and remembered. */
static int guard(rlmpc_workspace *ws, c_float *out, int rows) {
    const rlmpc_controller_data *d = ws->data;
    int i, moved = 0;
    for (i = 0; i < rows; ++i) {
        if (!isfinite(out[i])) return -1;
    }
    for (i = 0; i < N_INPUTS; ++i) {
        c_float low = d->wheel_lower, high = d->wheel_upper, v = out[i];
        if (d->wheel_step > 0) {
            const c_float down = ws->previous[i] - d->wheel_step;
            const c_float up = ws->previous[i] + d->wheel_step;
            low = low > down ? low : down;
            high = high < up ? high : up;
        }
        if (v < low) { if (low - v > d->guard_tolerance) ++moved; v = low; }
        if (v > high) { if (v - high > d->guard_tolerance) ++moved; v = high; }
        out[i] = v;
        ws->previous[i] = v;
    }
    return moved;
}

/* The robust output maps of the sample whose reference is `sample` (sample_output_maps), the
   input map for the emergency law only. A(k) and B(k) L_0 are those `held` condensed its
   window from at this step (computed once), else (stored windows, or no window condensed for
   the sample) from rlmpc_sample_model, which the emergency law's B(k) needs in any case. */
static void tube_maps(rlmpc_workspace *ws, const c_float *sample, const rlmpc_qp *held,
                      int emergency) {
    const rlmpc_controller_data *d = ws->data;
    const c_float *a_k = NULL, *response = NULL;
    c_float a[N_STATES * N_STATES], b[N_STATES * N_INPUTS];
    if (held->data->source != NULL && held->window == held->wanted)
        RLMPC_NAME(window_first_step)(held->data, held->storage->window, &a_k, &response);
    if (a_k == NULL || emergency) {
        RLMPC_NAME(sample_model)(d->model, sample[0], sample[1], a, b);
        if (a_k == NULL) a_k = a;
    }
    RLMPC_NAME(sample_output_maps)(&d->planner, a_k, emergency || response == NULL ? b : NULL,
                                   response, ws->plan_map_t,
                                   emergency ? ws->input_map_t : NULL);
}

/* The certified funnel law's step (funnel.h): its outputs, then the guard as every step. */
static int funnel_step(rlmpc_workspace *ws, const c_float e[RLMPC_STATES],
                       const c_float *feedforward, rlmpc_step_result *result) {
    int i, code;
    RLMPC_NAME(funnel_outputs)(ws->data, ws->sample, e, feedforward, result->outputs);
    result->status = RLMPC_OPTIMAL, result->source = RLMPC_CERTIFIED;
    result->iterations = 0, result->solve_time = 0, result->recovered = 0;
    code = guard(ws, result->outputs, ws->data->outputs);
    if (code < 0) return RLMPC_ERROR_OVERFLOW;
    for (i = 0; code > 0 && i < N_INPUTS; ++i)
        result->outputs[N_INPUTS + i] = result->outputs[i] - feedforward[i];
    result->saturated = code > 0;
    for (i = 0; i < N_STATES; ++i) ws->nominal[i] = result->outputs[3 * N_INPUTS + i];
    if (ws->sample < INT_MAX) ws->sample += 1; /* past k* every sample is the same */
    return RLMPC_OK;
}

/* One step of a bound, reset workspace from e (finite: checked by the caller) with the
   reference rows of the step's sample and the horizon after it: the stored table's or a
   streaming step's preview. */
static int step_on(rlmpc_workspace *ws, const c_float e[RLMPC_STATES], const c_float *sample,
                   rlmpc_step_result *result) {
    if (ws->data->funnel) return funnel_step(ws, e, sample + 2, result);
    {
        const rlmpc_controller_data *d = ws->data;
        const int k = ws->sample, m = N_INPUTS, n = N_STATES, rows = d->outputs;
        const int windowed = d->time_varying;
        const c_float *feedforward = sample + 2;
        const c_float *nominal = d->robust ? ws->nominal : e; /* what the QP starts from */
        c_float v[RLMPC_MAX_SIZE], ref[N_INPUTS];
        const c_float *ref_used = NULL;
        int i, code;
        rlmpc_follower *chain = &ws->planner;

        if (windowed) follower_select(&ws->planner, k, sample);
        result->recovered = d->robust && d->outside.qp != NULL && !inside_tube(d, e, nominal);
        if (result->recovered) { /* re-anchor e_bar = e and plan as LMPC */
            nominal = e;
            chain = &ws->outside;
            if (windowed) follower_select(chain, k, sample);
            for (i = 0; i < d->planner.qp->size; ++i) chain->plan[i] = ws->planner.plan[i];
            chain->has_plan = ws->planner.has_plan;
        }
        if (d->steps_limited) {
            if (d->robust) { /* ref = -w_ff + [I, -K, K] [w(k-1); e; e_bar] */
                const c_float *parts[3] = {ws->previous, e, nominal};
                const int lengths[3] = {m, n, n};
                c_float base[N_INPUTS];
                for (i = 0; i < m; ++i) base[i] = -feedforward[i];
                affine(ref, m, d->ref_map, base, parts, lengths, 3);
            } else {
                for (i = 0; i < m; ++i) ref[i] = ws->previous[i] - feedforward[i];
            }
            ref_used = ref;
        }
        code = follower_plan(chain, d, feedforward, nominal, ref_used, v, &result->source,
                             &result->status, &result->iterations, &result->solve_time);
        if (code != RLMPC_OK) return code;
        if (result->recovered) { /* the planner continues from the plan applied */
            for (i = 0; i < d->planner.qp->size; ++i) ws->planner.plan[i] = chain->plan[i];
            ws->planner.has_plan = chain->has_plan;
        }
        {
            const c_float *parts[3] = {v, e, nominal};
            const int lengths[3] = {result->source == RLMPC_EMERGENCY ? m : d->planner.qp->size,
                                    n, n};
            const c_float *input_map_t = d->input_map_t, *plan_map_t = d->plan_map_t;
            c_float base[RLMPC_MAX_OUTPUTS] = {0}; /* [w_ff(k); 0] */
            if (d->robust && windowed) {
                tube_maps(ws, sample, &chain->qp, result->source == RLMPC_EMERGENCY);
                input_map_t = ws->input_map_t;
                plan_map_t = ws->plan_map_t;
            }
            for (i = 0; i < m; ++i) base[i] = feedforward[i];
            affine(result->outputs, rows,
                   result->source == RLMPC_EMERGENCY ? input_map_t : plan_map_t, base, parts,
                   lengths, d->robust ? 3 : 1);
        }
        code = guard(ws, result->outputs, rows);
        if (code < 0) return RLMPC_ERROR_OVERFLOW;
        if (code > 0) {
            for (i = 0; i < m; ++i) result->outputs[m + i] = result->outputs[i] - feedforward[i];
        }
        result->saturated = code > 0;
        if (d->robust) {
            for (i = 0; i < n; ++i) ws->nominal[i] = result->outputs[3 * m + i];
        }
        /* a constant model's step has no sample to count, nor a streaming one's (its
           windows are condensed from each preview) */
        if (windowed && !d->streaming) ws->sample = k + 1;
        return RLMPC_OK;
    }
}

/* e finite (RLMPC_ERROR_MEASUREMENT) and NULL pointers (RLMPC_ERROR_ARGUMENT). */
static int checked_measurement(const c_float *e, const rlmpc_step_result *result) {
    int i;
    if (e == NULL || result == NULL) return RLMPC_ERROR_ARGUMENT;
    for (i = 0; i < N_STATES; ++i) {
        if (!isfinite(e[i])) return RLMPC_ERROR_MEASUREMENT;
    }
    return RLMPC_OK;
}

int RLMPC_NAME(step)(rlmpc_workspace *ws, const c_float e[RLMPC_STATES],
                     rlmpc_step_result *result) {
    const rlmpc_controller_data *d;
    int code;
    /* nothing of ws is read before it is known to be bound and reset: a zero-filled
       workspace that was never initialised returns the not-ready code, on every call */
    if (ws == NULL || ws->data == NULL || !ws->ready) return RLMPC_ERROR_NOT_READY;
    d = ws->data;
    if (d->streaming) return RLMPC_ERROR_PREVIEW; /* its steps take the preview */
    if (d->time_varying && ws->sample >= d->windows) return RLMPC_ERROR_SAMPLE;
    code = checked_measurement(e, result);
    if (code != RLMPC_OK) return code;
    return step_on(ws, e,
                   d->reference + (size_t)(d->time_varying ? ws->sample : 0) *
                                      RLMPC_REFERENCE_WIDTH,
                   result);
}

int RLMPC_NAME(step_preview)(rlmpc_workspace *ws, const c_float e[RLMPC_STATES],
                             const c_float *preview, int count, rlmpc_step_result *result) {
    const rlmpc_controller_data *d;
    int code, i, j;
    if (ws == NULL || ws->data == NULL || !ws->ready || !ws->data->streaming)
        return RLMPC_ERROR_NOT_READY;
    d = ws->data;
    code = checked_measurement(e, result);
    if (code != RLMPC_OK) return code;
    if (preview == NULL || count < RLMPC_PREVIEW(d)) return RLMPC_ERROR_PREVIEW;
    for (j = 0; j < RLMPC_PREVIEW(d); ++j) {
        for (i = 0; i < RLMPC_REFERENCE_WIDTH; ++i) {
            if (!isfinite(preview[j * RLMPC_REFERENCE_WIDTH + i])) return RLMPC_ERROR_PREVIEW;
        }
    }
    if (ws->previous_pending) { /* reset without a command: the robot runs at w_ff(0) */
        for (i = 0; i < N_INPUTS; ++i) ws->previous[i] = preview[2 + i];
        ws->previous_pending = 0;
    }
    forget_windows(ws); /* every window of this step is condensed from this preview */
    code = step_on(ws, e, preview, result);
    return code;
}
