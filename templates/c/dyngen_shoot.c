/*
 * Shooting solver of dyngen (static source, copied into every model's build; not a
 * template). One call of dyngen_shoot() solves F(q^s) = q^f (the paper's eq. 8) for the
 * switching values of one P-control with a fixed order and start values, making one
 * dyngen_simulate() call (templates/c/dyngen_pcontrol.c) per evaluation of F. It is the
 * algorithm of dyngen/shoot.py, step for step, so that both give the same iterates:
 *
 * - SHOOT_NEWTON: damped Newton on the normalised switching values x_k in [0, 1] of the
 *   moving joints, forward-difference Jacobian (step fd_step, backwards at x_k + fd_step >
 *   1 or where the forward point fails), projection onto [0, 1], backtracking on
 *   max_k |r_k| / tol_k; a failed start is retreated towards the guess, then restarted
 *   from fixed points.
 * - SHOOT_BISECTION: the paper's CORRECTION loop, Gauss-Seidel sweeps of one-dimensional
 *   bisections in the start order.
 *
 * r_k = (F_k - q^f_k) / (q^f_k - q^0_k) is the normalised residual. The solve ends with
 * one more simulation at the solution, whose results stay in io->sim.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

/* No fused multiply-adds: the Python shooting rounds every product and sum on its own, and
 * both must take bit-identical steps (also under -march flags with FMA). */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

#include "dyngen_abi.h"
#include "dyngen_model.h"

typedef struct {
    dyngen_shoot_io *io;
    dyngen_sim_io *sim;
    int m;
    int joint[NQ];        /* moving joints */
    double travel[NQ];    /* q^f - q^0 of the moving joints */
    double sw[NQ];        /* the switching values being simulated */
    int last_status;      /* of the last simulation */
} shoot_t;

/* q^s of x: q^0 + x (q^f - q^0) on the moving joints, exactly q^f at x >= 1. */
static void switch_values(shoot_t *p, const double *x)
{
    const dyngen_sim_io *sim = p->sim;
    for (int i = 0; i < NQ; ++i)
        p->sw[i] = sim->q0[i];
    for (int k = 0; k < p->m; ++k) {
        int j = p->joint[k];
        p->sw[j] = (x[k] >= 1.0) ? sim->qf[j] : sim->q0[j] + x[k] * p->travel[k];
    }
}

/* One simulation at x; the normalised residual into r. Returns 1 if the motion is complete
 * (SUCCESS or HOLDING_INFEASIBLE) with a finite F, 0 if not, ST_BAD_INPUT if rejected. */
static int residual(shoot_t *p, const double *x, double *r)
{
    dyngen_sim_io *sim = p->sim;
    p->io->simulations++;
    switch_values(p, x);
    int status = dyngen_simulate(sim);
    p->last_status = status;
    if (status == ST_BAD_INPUT)
        return ST_BAD_INPUT;
    if (status != ST_SUCCESS && status != ST_HOLDING_INFEASIBLE)
        return 0;
    for (int i = 0; i < NQ; ++i)
        if (!isfinite(sim->final[i]))
            return 0;
    for (int k = 0; k < p->m; ++k) {
        int j = p->joint[k];
        r[k] = (sim->final[j] - sim->qf[j]) / p->travel[k];
    }
    return 1;
}

static int within(const shoot_t *p, const double *r)
{
    for (int k = 0; k < p->m; ++k)
        if (!(fabs(r[k]) <= p->io->tol[k]))
            return 0;
    return 1;
}

static double scaled_norm(const shoot_t *p, const double *r)
{
    double norm = 0.0;
    for (int k = 0; k < p->m; ++k) {
        double v = fabs(r[k]) / p->io->tol[k];
        if (v > norm || isnan(v))
            norm = v;
    }
    return norm;
}

/* Solve A y = b (A: m x m row-major, destroyed; y into b) by Gaussian elimination with
 * partial pivoting (the first largest |pivot|); 0 if a pivot is exactly zero (LAPACK's
 * singular case). dyngen.shoot._solve does the same operations in the same order. */
static int solve(int m, double *A, double *b)
{
    for (int c = 0; c < m; ++c) {
        int piv = c;
        for (int i = c + 1; i < m; ++i)
            if (fabs(A[i * m + c]) > fabs(A[piv * m + c]))
                piv = i;
        if (A[piv * m + c] == 0.0)
            return 0;
        if (piv != c) {
            for (int k = 0; k < m; ++k) {
                double t = A[c * m + k];
                A[c * m + k] = A[piv * m + k];
                A[piv * m + k] = t;
            }
            double t = b[c];
            b[c] = b[piv];
            b[piv] = t;
        }
        for (int i = c + 1; i < m; ++i) {
            double l = A[i * m + c] / A[c * m + c];
            for (int k = c + 1; k < m; ++k)
                A[i * m + k] -= l * A[c * m + k];
            b[i] -= l * b[c];
        }
    }
    for (int c = m - 1; c >= 0; --c) {
        double s = b[c];
        for (int k = c + 1; k < m; ++k)
            s -= A[c * m + k] * b[k];
        b[c] = s / A[c * m + c];
    }
    return 1;
}

#define CHECK(call) do { int rc_ = (call); if (rc_ == ST_BAD_INPUT) return ST_BAD_INPUT; ok = rc_; } while (0)

/* dyngen.shoot._newton. */
static int newton(shoot_t *p, double *x)
{
    dyngen_shoot_io *io = p->io;
    const int m = p->m;
    double r[NQ], rh[NQ], xh[NQ], J[NQ * NQ], dx[NQ], xn[NQ], rn[NQ];
    int ok;
    CHECK(residual(p, x, r));
    for (int trial = 1; !ok && trial <= io->n_retreats + io->n_restarts; ++trial) {
        for (int k = 0; k < m; ++k)
            x[k] = (trial <= io->n_retreats) ? 0.5 * (x[k] + io->guess[k])
                                             : io->restarts[(size_t)(trial - io->n_retreats - 1) * m + k];
        CHECK(residual(p, x, r));
    }
    io->iterations = 0;
    if (!ok)
        return SH_SIMULATION_FAILED;
    for (int iteration = 1; iteration <= io->max_iterations; ++iteration) {
        io->iterations = iteration - 1;
        if (within(p, r))
            return SH_CONVERGED;
        io->iterations = iteration;
        for (int j = 0; j < m; ++j) {
            double h = (x[j] + io->fd_step <= 1.0) ? io->fd_step : -io->fd_step;
            memcpy(xh, x, m * sizeof(double));
            xh[j] += h;
            CHECK(residual(p, xh, rh));
            if (!ok) {
                h = -h;
                memcpy(xh, x, m * sizeof(double));
                xh[j] += h;
                CHECK(residual(p, xh, rh));
            }
            for (int i = 0; i < m; ++i)
                J[i * m + j] = ok ? (rh[i] - r[i]) / h : 0.0;
        }
        memcpy(dx, r, m * sizeof(double));
        int solved = solve(m, J, dx);
        for (int k = 0; k < m; ++k)
            dx[k] = -dx[k];
        int finite = 1;
        for (int k = 0; k < m; ++k)
            finite &= isfinite(dx[k]) != 0;
        if (!solved || !finite)   /* F_i increases with q_i^s: a diagonal step */
            for (int k = 0; k < m; ++k)
                dx[k] = -r[k];
        double norm = scaled_norm(p, r), alpha = 1.0;
        int accepted = 0;
        for (int b = 0; b < io->max_backtracks; ++b) {
            for (int k = 0; k < m; ++k)
                xn[k] = fmin(fmax(x[k] + alpha * dx[k], 0.0), 1.0);
            CHECK(residual(p, xn, rn));
            if (ok && scaled_norm(p, rn) < norm) {
                accepted = 1;
                break;
            }
            alpha *= 0.5;
        }
        if (!accepted)
            return SH_STALLED;
        memcpy(x, xn, m * sizeof(double));
        memcpy(r, rn, m * sizeof(double));
    }
    io->iterations = io->max_iterations;
    return within(p, r) ? SH_CONVERGED : SH_NO_CONVERGENCE;
}

/* dyngen.shoot._bisection. */
static int bisection(shoot_t *p, double *x)
{
    dyngen_shoot_io *io = p->io;
    dyngen_sim_io *sim = p->sim;
    const int m = p->m;
    const double *tol = io->tol;
    double r[NQ];
    int sequence[NQ], ok;
    for (int s = 0; s < m; ++s)
        for (int k = 0; k < m; ++k)
            if (p->joint[k] == sim->order[s])
                sequence[s] = k;
    memcpy(x, io->guess, m * sizeof(double));
    io->iterations = 0;
    CHECK(residual(p, x, r));
    if (!ok && p->last_status == ST_STALL)
        return SH_SIMULATION_FAILED;
    for (int sweep = 1; sweep <= io->max_iterations; ++sweep) {
        io->iterations = sweep - 1;
        if (ok && within(p, r))
            return SH_CONVERGED;
        io->iterations = sweep;
        for (int s = 0; s < m; ++s) {
            int i = sequence[s];
            if (ok && fabs(r[i]) <= tol[i])
                continue;
            double lo = 0.0, hi = 1.0;
            for (int h = 0; h < io->max_halvings; ++h) {
                x[i] = 0.5 * (lo + hi);
                CHECK(residual(p, x, r));
                if (!ok) {   /* no stop or a failed motion: an overshoot */
                    if (p->last_status == ST_STALL)
                        return SH_SIMULATION_FAILED;
                    hi = x[i];
                    continue;
                }
                if (fabs(r[i]) <= tol[i])
                    break;
                if (r[i] > 0.0)
                    hi = x[i];
                else
                    lo = x[i];
            }
        }
    }
    io->iterations = io->max_iterations;
    return (ok && within(p, r)) ? SH_CONVERGED : SH_NO_CONVERGENCE;
}

/* Solve one shooting problem; returns io->status, or ST_BAD_INPUT (the simulator rejected
 * the order, or the sizes are wrong). io->sim->switch_values is restored on return. */
int dyngen_shoot(dyngen_shoot_io *io)
{
    shoot_t p;
    dyngen_sim_io *sim = io->sim;
    io->iterations = io->simulations = 0;
    if (sim == NULL || io->m < 1 || io->m > NQ || io->m != sim->n_order
        || !(io->method == SHOOT_NEWTON || io->method == SHOOT_BISECTION))
        return ST_BAD_INPUT;
    p.io = io;
    p.sim = sim;
    p.m = io->m;
    p.last_status = ST_SUCCESS;
    for (int k = 0; k < io->m; ++k) {
        int j = io->moving[k];
        if (j < 0 || j >= NQ)
            return ST_BAD_INPUT;
        p.joint[k] = j;
        p.travel[k] = sim->qf[j] - sim->q0[j];
    }
    const double *caller_switch = sim->switch_values;
    sim->switch_values = p.sw;
    int status = (io->method == SHOOT_NEWTON) ? newton(&p, io->x) : bisection(&p, io->x);
    if (status != ST_BAD_INPUT) {
        double r[NQ];
        if (residual(&p, io->x, r) == ST_BAD_INPUT)
            status = ST_BAD_INPUT;
        memcpy(io->switch_values, p.sw, NQ * sizeof(double));
    }
    sim->switch_values = caller_switch;
    io->status = status;
    return status;
}
