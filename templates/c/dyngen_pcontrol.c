/*
 * P-control driver of dyngen (static source, copied into every model's build; not a
 * template). One call of dyngen_simulate() integrates one P-control motion (DESIGN.md
 * section 2): adaptive steps of the integrator in dyngen_integrator.h, events (joint start,
 * regime switch, stop, stall, position limits) located on the step's dense output by a
 * safeguarded Newton iteration (bracket kept, bisection fallback), integration restarted at
 * each event with the new modes.
 *
 * The model comes from dyngen_model.h (NQ, HELD_DYNAMICS, MASS_MATRIX and their work sizes);
 * the interface (struct, statuses, modes, event kinds) from dyngen_abi.h, generated from
 * dyngen.pcontrol. The dynamics are HELD_DYNAMICS(q, qdot, R, moving) -> (qddot, R_full,
 * pivot) with moving[i] = sign_i for a moving joint and 0 for a held one.
 *
 * simulate_core() is the whole simulation on a caller-owned sim_t; dyngen_simulate() is
 * its one exported wrapper, which the shooting solver (dyngen_shoot.c) calls once per
 * evaluation of F.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "dyngen_abi.h"
#include "dyngen_model.h"

#define NX (2 * NQ)
#define WORK_IW (HELD_DYNAMICS_SZ_IW > MASS_MATRIX_SZ_IW ? HELD_DYNAMICS_SZ_IW : MASS_MATRIX_SZ_IW)
#define WORK_W (HELD_DYNAMICS_SZ_W > MASS_MATRIX_SZ_W ? HELD_DYNAMICS_SZ_W : MASS_MATRIX_SZ_W)

struct sim;
static void rhs(struct sim *s, const double *y, double *dy);

#include "dyngen_integrator.h"

/* Step-size control (as scipy's RungeKutta). */
#define SAFETY 0.9
#define MIN_FACTOR 0.2
#define MAX_FACTOR 10.0
#define MAX_ROOT_ITER 100

typedef struct sim {
    dyngen_sim_io *io;
    int mode[NQ];
    int just_started[NQ];
    double sgn[NQ];
    double Rcmd[NQ];
    double moving[NQ];            /* held_dynamics' moving: sign_i or 0 */
    double rf[NQ];                /* R_full of the last right-hand side evaluation */
    double pivot;
    double pivot_floor;           /* DYNGEN_PIVOT_RATIO_MIN * max_i M_ii(q0) */
    double bad_pivot;             /* the pivot that failed */
    int singular;
    int k_next;                   /* index into order of the next joint to start */
    int started;                  /* a joint started at the last event */
    integ_t g;
    casadi_int iw[WORK_IW + 1];
    casadi_real w[WORK_W + 1];
    long long nfev;
} sim_t;

/* Relay forces and moving arguments of the current modes (dyngen.pcontrol.relay_force). */
static void set_modes(sim_t *s)
{
    for (int i = 0; i < NQ; ++i) {
        int m = s->mode[i];
        int moving = (m == MODE_REGIME_I || m == MODE_REGIME_II);
        s->moving[i] = moving ? s->sgn[i] : 0.0;
        if (!moving)
            s->Rcmd[i] = 0.0;
        else if ((m == MODE_REGIME_I) == (s->sgn[i] > 0.0))
            s->Rcmd[i] = s->io->upper[i];
        else
            s->Rcmd[i] = s->io->lower[i];
    }
}

/* dy = f(y) for the current modes; R_full goes to s->rf. */
static void rhs(sim_t *s, const double *y, double *dy)
{
    const casadi_real *arg[HELD_DYNAMICS_SZ_ARG + 1];
    casadi_real *res[HELD_DYNAMICS_SZ_RES + 1];
    arg[0] = y;
    arg[1] = y + NQ;
    arg[2] = s->Rcmd;
    arg[3] = s->moving;
    res[0] = dy + NQ;
    res[1] = s->rf;
    res[2] = &s->pivot;
    HELD_DYNAMICS(arg, res, s->iw, s->w, 0);
    s->nfev++;
    /* a NaN pivot is left to the step control (a trial point outside the model's domain)
     * and to the finiteness checks at accepted states */
    if (!(s->pivot > s->pivot_floor) && !isnan(s->pivot) && !s->singular) {
        s->singular = 1;
        s->bad_pivot = s->pivot;
    }
    for (int i = 0; i < NQ; ++i) {
        if (s->moving[i] != 0.0) {
            dy[i] = y[NQ + i];
        } else {
            dy[i] = 0.0;
            dy[NQ + i] = 0.0;
        }
    }
}

/* The status of a failed pivot test: ill-conditioned (a pivot within roundoff of zero, or
 * positive but tiny) or not positive definite. */
static int pivot_status(const sim_t *s)
{
    return s->bad_pivot > -s->pivot_floor ? ST_ILL_CONDITIONED_MASS_MATRIX : ST_SINGULAR_MASS_MATRIX;
}

/* pivot_floor from the largest diagonal entry of M(q0). */
static void set_pivot_floor(sim_t *s, const double *q0)
{
    const casadi_real *arg[MASS_MATRIX_SZ_ARG + 1];
    casadi_real *res[MASS_MATRIX_SZ_RES + 1];
    double M[NQ * NQ], scale = 0.0;
    arg[0] = q0;
    res[0] = M;
    MASS_MATRIX(arg, res, s->iw, s->w, 0);
    for (int i = 0; i < NQ; ++i)
        if (fabs(M[i * NQ + i]) > scale)
            scale = fabs(M[i * NQ + i]);
    s->pivot_floor = isfinite(scale) ? DYNGEN_PIVOT_RATIO_MIN * scale : 0.0;
}

static int finite_vector(const double *v, int n)
{
    double acc = 0.0;
    for (int i = 0; i < n; ++i)
        acc += v[i] * 0.0;   /* NaN iff some entry is NaN or inf */
    return acc == 0.0;
}

/* Holding-force extremes of the held joints; 0 if a holding force is not finite. */
static int track_holding(sim_t *s)
{
    dyngen_sim_io *io = s->io;
    int ok = 1;
    for (int i = 0; i < NQ; ++i) {
        if (s->moving[i] != 0.0)
            continue;
        ok &= isfinite(s->rf[i]);
        if (s->rf[i] < io->holding_min[i]) io->holding_min[i] = s->rf[i];
        if (s->rf[i] > io->holding_max[i]) io->holding_max[i] = s->rf[i];
    }
    return ok;
}

static void record(sim_t *s, int joint, int kind, double t, const double *y)
{
    dyngen_sim_io *io = s->io;
    int k = io->n_events;
    if (k >= io->max_events)
        return;
    io->event_joint[k] = joint;
    io->event_kind[k] = kind;
    io->event_t[k] = t;
    memcpy(io->event_q + (size_t)k * NQ, y, NQ * sizeof(double));
    memcpy(io->event_qdot + (size_t)k * NQ, y + NQ, NQ * sizeof(double));
    io->n_events = k + 1;
}

static void stop_joint(sim_t *s, int i, double t, double *y)
{
    y[NQ + i] = 0.0;
    s->mode[i] = MODE_STOPPED;
    s->io->final[i] = y[i];
    s->io->t_stop[i] = t;
    record(s, i, EV_STOP, t, y);
}

static void start_joint(sim_t *s, int j, double t, double *y)
{
    const double *sw = s->io->switch_values;
    s->mode[j] = MODE_REGIME_I;
    s->k_next++;
    s->started = 1;
    record(s, j, EV_START, t, y);
    if (s->sgn[j] * (y[j] - sw[j]) >= 0.0) {
        /* switch value at q0: regime II from rest, an immediate stop */
        record(s, j, EV_SWITCH, t, y);
        stop_joint(s, j, t, y);
    } else {
        s->just_started[j] = 1;
    }
}

/* Fire every event whose condition holds at (t, y), chains included (the rules of
 * dyngen.pcontrol.events.start_due); then evaluate f0 = f(y) with the new modes and check
 * the start accelerations. Returns a status. */
static int process_instant(sim_t *s, double t, double *y, double *f0)
{
    dyngen_sim_io *io = s->io;
    int changed = 1;
    while (changed) {
        changed = 0;
        if (s->k_next < io->n_order) {
            int j = io->order[s->k_next];
            int fire = (s->k_next == 0);
            if (!fire) {
                int p = io->order[s->k_next - 1];
                double v = io->start_values[s->k_next - 1];
                fire = (s->mode[p] == MODE_STOPPED)
                       || (v != io->qf[p] && s->sgn[p] * (y[p] - v) >= 0.0);
            }
            if (fire) {
                start_joint(s, j, t, y);
                changed = 1;
            }
        }
        for (int i = 0; i < NQ; ++i) {
            if (s->mode[i] == MODE_REGIME_I && !s->just_started[i]
                && s->sgn[i] * (y[i] - io->switch_values[i]) >= 0.0) {
                s->mode[i] = MODE_REGIME_II;
                record(s, i, EV_SWITCH, t, y);
                changed = 1;
            }
            if (s->mode[i] == MODE_REGIME_II && s->sgn[i] * y[NQ + i] <= 0.0) {
                stop_joint(s, i, t, y);
                changed = 1;
            }
        }
    }
    set_modes(s);
    rhs(s, y, f0);
    if (s->singular)
        return pivot_status(s);
    if (!track_holding(s) || !finite_vector(f0 + NQ, NQ))
        return ST_NON_FINITE_DYNAMICS;
    int status = ST_RUNNING;
    for (int i = 0; i < NQ; ++i) {
        if (s->just_started[i] && !(s->sgn[i] * f0[NQ + i] > 0.0))
            status = ST_STALL;
        s->just_started[i] = 0;
    }
    return status;
}

static void dense_state(const sim_t *s, double x, double *y)
{
    for (int i = 0; i < NX; ++i)
        y[i] = integ_dense(&s->g, i, x);
}

/* An event candidate (dyngen.pcontrol.events.Candidate): "happened" at x when
 * value(x) >= 0 (> 0 for a limit), value = scale * y[comp] + offset. */
typedef struct {
    int joint, kind, comp;
    double scale, offset;
} cand_t;

static double cand_value(const sim_t *s, const cand_t *c, double x)
{
    return c->scale * integ_dense(&s->g, c->comp, x) + c->offset;
}

/* Earliest x in (lo, hi] where the candidate has happened, to within xtol; value(lo) < 0 <=
 * value(hi). Safeguarded Newton on the interpolant from the secant point: the bracket
 * shrinks with every evaluation, an iterate outside it is replaced by the midpoint, and a
 * converged iterate is confirmed by a probe xtol/2 away. */
static double locate(const sim_t *s, const cand_t *c, double lo, double hi, double xtol)
{
    double flo = cand_value(s, c, lo), fhi = cand_value(s, c, hi);
    double x = hi - fhi * (hi - lo) / (fhi - flo);
    for (int it = 0; it < MAX_ROOT_ITER; ++it) {
        if (!(x > lo && x < hi))
            x = 0.5 * (lo + hi);
        double d, g = c->scale * integ_dense_d(&s->g, c->comp, x, &d) + c->offset;
        d *= c->scale;
        if (g >= 0.0) hi = x; else lo = x;
        if (hi - lo <= xtol)
            break;
        double xn = x - g / d;
        if (fabs(xn - x) < 0.5 * xtol)
            xn = (g >= 0.0) ? x - 0.5 * xtol : x + 0.5 * xtol;
        x = xn;
    }
    return hi;
}

/* The armed events of the current modes (dyngen.pcontrol.events.candidates): start
 * trigger, switch, stall, stop, limits. */
static int collect_candidates(const sim_t *s, cand_t *c)
{
    const dyngen_sim_io *io = s->io;
    int nc = 0;
    if (s->k_next > 0 && s->k_next < io->n_order) {
        int p = io->order[s->k_next - 1];
        /* p = q^f of the previous joint means "start at its stop" (Table 1 row 3) */
        if ((s->mode[p] == MODE_REGIME_I || s->mode[p] == MODE_REGIME_II)
            && io->start_values[s->k_next - 1] != io->qf[p]) {
            cand_t e = {io->order[s->k_next], EV_START, p, s->sgn[p],
                        -s->sgn[p] * io->start_values[s->k_next - 1]};
            c[nc++] = e;
        }
    }
    for (int i = 0; i < NQ; ++i) {
        int m = s->mode[i];
        if (m == MODE_REGIME_I) {
            cand_t e = {i, EV_SWITCH, i, s->sgn[i], -s->sgn[i] * io->switch_values[i]};
            cand_t st = {i, EV_STALL, NQ + i, -s->sgn[i], 0.0};
            c[nc++] = e;
            c[nc++] = st;
        } else if (m == MODE_REGIME_II) {
            cand_t e = {i, EV_STOP, NQ + i, -s->sgn[i], 0.0};
            c[nc++] = e;
        }
        if ((m == MODE_REGIME_I || m == MODE_REGIME_II) && io->limit_lower != NULL) {
            /* violated when strictly outside: value > 0 */
            cand_t lo = {i, EV_LIMIT, i, -1.0, io->limit_lower[i]};
            cand_t up = {i, EV_LIMIT, i, 1.0, -io->limit_upper[i]};
            c[nc++] = lo;
            c[nc++] = up;
        }
    }
    return nc;
}

static int is_velocity_event(const cand_t *c) { return c->comp >= NQ; }

static int happened(const cand_t *c, double value)
{
    return c->kind == EV_LIMIT ? value > 0.0 : value >= 0.0;
}

/* Left end of the bracket: 0, or (velocity events of a joint at rest at the step start)
 * the largest point x = 2^-k where the event has not happened; -1 if there is none. */
static double bracket_start(const sim_t *s, const cand_t *c)
{
    if (cand_value(s, c, 0.0) < 0.0)
        return 0.0;
    for (double x = 0.5; x > 1e-12; x *= 0.5)
        if (cand_value(s, c, x) < 0.0)
            return x;
    return -1.0;
}

/* Fill the samples with t <= t_end from the dense output of the step at (t, h). */
static void fill_samples(sim_t *s, int *si, double t, double h, double t_end, int dense)
{
    dyngen_sim_io *io = s->io;
    double ys[NX], dys[NX];
    while (*si < io->n_samples && io->sample_t[*si] <= t_end) {
        if (dense)
            dense_state(s, h > 0.0 ? (io->sample_t[*si] - t) / h : 0.0, ys);
        else
            memcpy(ys, s->g.y_old, sizeof ys);
        rhs(s, ys, dys);
        size_t o = (size_t)(*si) * NQ;
        memcpy(io->sample_q + o, ys, NQ * sizeof(double));
        memcpy(io->sample_qdot + o, ys + NQ, NQ * sizeof(double));
        memcpy(io->sample_R + o, s->rf, NQ * sizeof(double));
        ++*si;
    }
}

static double initial_step(sim_t *s, const double *y, const double *f0, double span)
{
    const dyngen_sim_io *io = s->io;
    double d0 = 0.0, d1 = 0.0, d2 = 0.0, y1[NX], f1[NX];
    for (int i = 0; i < NX; ++i) {
        double sc = io->atol + fabs(y[i]) * io->rtol;
        d0 += (y[i] / sc) * (y[i] / sc);
        d1 += (f0[i] / sc) * (f0[i] / sc);
    }
    d0 = sqrt(d0 / NX);
    d1 = sqrt(d1 / NX);
    double h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    if (h0 > span) h0 = span;
    for (int i = 0; i < NX; ++i)
        y1[i] = y[i] + h0 * f0[i];
    rhs(s, y1, f1);
    for (int i = 0; i < NX; ++i) {
        double sc = io->atol + fabs(y[i]) * io->rtol;
        d2 += ((f1[i] - f0[i]) / sc) * ((f1[i] - f0[i]) / sc);
    }
    d2 = sqrt(d2 / NX) / h0;
    double h1 = (d1 <= 1e-15 && d2 <= 1e-15) ? fmax(1e-6, h0 * 1e-3)
                                             : pow(0.01 / fmax(d1, d2), INTEG_ERROR_EXPONENT);
    /* Hairer's bound 100 h0 is dropped from rest (h0 = 1e-6 there): a joint starting under
     * a constant force is smooth, and the bound would cost several tiny steps. */
    double h = (d0 < 1e-5) ? h1 : fmin(100.0 * h0, h1);
    return h > span ? span : h;
}

static int all_done(const sim_t *s)
{
    if (s->k_next < s->io->n_order)
        return 0;
    for (int i = 0; i < NQ; ++i)
        if (s->mode[i] == MODE_REGIME_I || s->mode[i] == MODE_REGIME_II)
            return 0;
    return 1;
}

static void fill_rest(sim_t *s, int si, const double *y, int ok)
{
    dyngen_sim_io *io = s->io;
    double dy[NX];
    if (ok) {
        set_modes(s);
        rhs(s, y, dy);
    }
    for (; si < io->n_samples; ++si) {
        for (int i = 0; i < NQ; ++i) {
            size_t o = (size_t)si * NQ + i;
            io->sample_q[o] = ok ? y[i] : NAN;
            io->sample_qdot[o] = ok ? y[NQ + i] : NAN;
            io->sample_R[o] = ok ? s->rf[i] : NAN;
        }
    }
}

/* Earliest event of the step (dyngen.pcontrol.events.earliest_event): velocity events
 * (stop, stall) first; a coordinate event of a joint is looked for only up to that joint's
 * velocity event, since past it the interpolant runs backwards. Returns the candidate index
 * (or -1) and sets *x_best. */
static int earliest_event(sim_t *s, double h, const double *y_new, cand_t *c, int nc,
                          double *x_best, int *dense_built)
{
    const dyngen_sim_io *io = s->io;
    double x_vel[NQ];
    int best = -1;
    *x_best = 2.0;
    for (int i = 0; i < NQ; ++i)
        x_vel[i] = 1.0;
    for (int pass = 0; pass < 2; ++pass) {
        for (int k = 0; k < nc; ++k) {
            if (is_velocity_event(&c[k]) != (pass == 0))
                continue;
            double x_end = pass == 0 ? 1.0 : x_vel[c[k].comp];
            double end = (x_end >= 1.0) ? c[k].scale * y_new[c[k].comp] + c[k].offset
                                        : cand_value(s, &c[k], x_end);
            if (!happened(&c[k], end))
                continue;
            if (!*dense_built) {
                integ_build_dense(&s->g, s, h, y_new);
                *dense_built = 1;
            }
            double lo = bracket_start(s, &c[k]);
            if (lo < 0.0)
                continue;
            double x = locate(s, &c[k], lo, x_end, io->event_tol / h);
            if (pass == 0 && x < x_vel[c[k].comp - NQ])
                x_vel[c[k].comp - NQ] = x;
            if (x < *x_best) {
                *x_best = x;
                best = k;
            }
        }
    }
    return best;
}

/* Accept the step and look for events in it. Returns the status; *t and y advance to the
 * step end or to the earliest event. */
static int advance(sim_t *s, double *t, double h, double *y, const double *y_new, int *si)
{
    dyngen_sim_io *io = s->io;
    cand_t c[4 * NQ + 1];          /* trigger + (switch, stall | stop) + 2 limits per joint */
    double rf_new[NQ];
    memcpy(rf_new, s->rf, sizeof rf_new);
    int nc = collect_candidates(s, c);
    int dense = 0;
    double x_best;
    int best = earliest_event(s, h, y_new, c, nc, &x_best, &dense);
    if (!dense && *si < io->n_samples && io->sample_t[*si] <= *t + h) {
        integ_build_dense(&s->g, s, h, y_new);
        dense = 1;
    }
    if (best < 0) {
        fill_samples(s, si, *t, h, *t + h, 1);
        memcpy(s->rf, rf_new, sizeof rf_new);
        if (!track_holding(s))
            return ST_NON_FINITE_DYNAMICS;
        *t += h;
        memcpy(y, y_new, NX * sizeof(double));
        memcpy(s->g.K[0], s->g.K[INTEG_FSAL], NX * sizeof(double));
        return ST_RUNNING;
    }
    double t_e = (x_best >= 1.0) ? *t + h : *t + x_best * h;
    fill_samples(s, si, *t, h, t_e, 1);
    if (x_best >= 1.0)
        memcpy(y, y_new, NX * sizeof(double));
    else
        dense_state(s, x_best, y);
    *t = t_e;
    rhs(s, y, s->g.K[0]);         /* left limit: holding forces with the old modes */
    if (s->singular)
        return pivot_status(s);
    if (!track_holding(s))
        return ST_NON_FINITE_DYNAMICS;
    if (c[best].kind == EV_STALL)
        return ST_STALL;
    if (c[best].kind == EV_LIMIT)
        return ST_LIMIT_VIOLATED;
    return process_instant(s, *t, y, s->g.K[0]);
}

static int init(sim_t *s, dyngen_sim_io *io, double *y)
{
    memset(s, 0, sizeof *s);
    s->io = io;
    io->n_events = 0;
    io->steps = io->rejected = io->nfev = 0;
    io->T = 0.0;
    if (io->n != NQ || io->n_order < 0 || io->n_order > NQ)
        return ST_BAD_INPUT;
    for (int i = 0; i < NQ; ++i) {
        s->sgn[i] = (io->qf[i] > io->q0[i]) ? 1.0 : ((io->qf[i] < io->q0[i]) ? -1.0 : 0.0);
        s->mode[i] = MODE_STOPPED;
        io->final[i] = io->q0[i];
        io->t_stop[i] = 0.0;
        io->holding_min[i] = INFINITY;
        io->holding_max[i] = -INFINITY;
        y[i] = io->q0[i];
        y[NQ + i] = 0.0;
    }
    for (int k = 0; k < io->n_order; ++k) {
        int j = io->order[k];
        if (j < 0 || j >= NQ || s->sgn[j] == 0.0 || s->mode[j] != MODE_STOPPED)
            return ST_BAD_INPUT;
        s->mode[j] = MODE_WAITING;
    }
    set_pivot_floor(s, io->q0);
    return ST_RUNNING;
}

/* The status of a step size below min_step: the dynamics (a stage) became non-finite, or
 * the state did, or else the tolerances cannot be met (a finite error estimate that stays
 * above 1, or one that overflows, as with an atol far below the state's resolution). */
static int underflow_status(const sim_t *s, const double *y_new)
{
    for (int k = 0; k <= INTEG_FSAL; ++k)
        if (!finite_vector(s->g.K[k], NX))
            return ST_NON_FINITE_DYNAMICS;
    if (!finite_vector(y_new, NX))
        return ST_NON_FINITE;
    return ST_STEP_UNDERFLOW;
}

static int integrate(sim_t *s, double *t, double *y, int *si)
{
    dyngen_sim_io *io = s->io;
    double y_new[NX];
    int status = process_instant(s, 0.0, y, s->g.K[0]);
    double h = initial_step(s, y, s->g.K[0], io->t_max);
    if (s->singular)
        return pivot_status(s);
    while (status == ST_RUNNING) {
        if (all_done(s))
            return ST_SUCCESS;
        if (*t >= io->t_max)
            return ST_NO_STOP;
        if (io->steps >= io->max_steps)
            return ST_MAX_STEPS;
        double min_step = 10.0 * (nextafter(*t, INFINITY) - *t);
        if (h > io->t_max - *t) h = io->t_max - *t;
        if (!(h >= min_step)) h = min_step;   /* also a NaN step from initial_step */
        int rejected = 0;
        memcpy(s->g.y_old, y, sizeof y_new);
        for (;;) {
            double err = integ_step(&s->g, s, h, y_new, io->rtol, io->atol);
            if (s->singular)
                return pivot_status(s);
            if (err < 1.0) {
                double factor = (err == 0.0) ? MAX_FACTOR
                                             : fmin(MAX_FACTOR, SAFETY / integ_root(err));
                if (rejected && factor > 1.0) factor = 1.0;
                io->steps++;
                s->started = 0;
                status = advance(s, t, h, y, y_new, si);
                h *= factor;
                if (s->started && status == ST_RUNNING)
                    h = fmin(h, initial_step(s, y, s->g.K[0], io->t_max - *t));
                break;
            }
            io->rejected++;
            rejected = 1;
            h *= isfinite(err) ? fmax(MIN_FACTOR, SAFETY / integ_root(err)) : 0.25;
            if (!(h >= min_step))
                return underflow_status(s, y_new);
        }
    }
    return status;
}

/* One whole simulation of io on the caller's sim_t; returns (and sets) io->status. */
static int simulate_core(sim_t *s, dyngen_sim_io *io)
{
    double y[NX];
    double t = 0.0;
    int si = 0;
    int status = init(s, io, y);
    if (status == ST_RUNNING)
        status = integrate(s, &t, y, &si);
    io->nfev = s->nfev;
    if (status == ST_BAD_INPUT) {
        io->status = status;
        return status;
    }
    double T = 0.0;
    for (int i = 0; i < NQ; ++i) {
        int m = s->mode[i];
        if (m == MODE_REGIME_I || m == MODE_REGIME_II || m == MODE_WAITING) {
            io->final[i] = y[i];
            io->t_stop[i] = t;
        }
        if (s->sgn[i] != 0.0 && io->t_stop[i] > T)
            T = io->t_stop[i];
    }
    io->T = T;
    if (status == ST_SUCCESS) {
        for (int i = 0; i < NQ; ++i)
            if (io->holding_min[i] < io->lower[i] || io->holding_max[i] > io->upper[i])
                status = ST_HOLDING_INFEASIBLE;
    }
    fill_rest(s, si, y, status == ST_SUCCESS || status == ST_HOLDING_INFEASIBLE);
    io->nfev = s->nfev;
    io->status = status;
    return status;
}

int dyngen_sim_abi(void) { return DYNGEN_SIM_ABI; }

int dyngen_sim_nq(void) { return NQ; }

const char *dyngen_sim_method(void) { return INTEG_METHOD; }

/* Simulate one P-control motion; returns io->status. */
int dyngen_simulate(dyngen_sim_io *io)
{
    sim_t s;
    return simulate_core(&s, io);
}
