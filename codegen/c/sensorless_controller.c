/*
 * sensorless_controller.c - state, velocity estimate and supervisor over the generated laws.
 * See sensorless_controller.h for the contract. C99, no heap, no globals.
 */
#include "sensorless_controller.h"

#include <float.h>
#include <math.h>
#include <string.h>

#include SENSORLESS_LAWS_HEADER

#define N SENSORLESS_N
#define R(x) ((casadi_real)(x))
#ifdef SENSORLESS_SINGLE
#define M_SIN sinf
#define M_COS cosf
#define M_SQRT sqrtf
#define M_FABS fabsf
#define M_EXP expf
#else
#define M_SIN sin
#define M_COS cos
#define M_SQRT sqrt
#define M_FABS fabs
#define M_EXP exp
#endif
#define TWO_PI R(6.283185307179586)
/* ||r|| below this (N m) leaves r_hat of eq. (11) undefined. */
#define R_NORM_FLOOR R(1e-9)
/* Encoder readings beyond this (rad, ~160000 turns) are taken as a broken sensor: the
 * differences and momenta they give would overflow or lose all precision. */
#define Q_MAX R(1e6)

/* A robot without the planar internal contact model (a spatial arm) never selects it (check_params). */
#if SENSORLESS_HAS_IDENTIFY_INTERNAL
#define IDENTIFY_INTERNAL SENSORLESS_LAW(identify_internal)
#else
#define IDENTIFY_INTERNAL SENSORLESS_LAW(identify_tip)
#endif

typedef int (*casadi_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);

/* Evaluate one generated function with stack work arrays sized by the robot's sizes header. */
static int eval(casadi_fn fn, const casadi_real **arg, casadi_real **res) {
    casadi_int iw[SENSORLESS_SZ_IW > 0 ? SENSORLESS_SZ_IW : 1];
    casadi_real w[SENSORLESS_SZ_W > 0 ? SENSORLESS_SZ_W : 1];
    return fn(arg, res, iw, w, 0);
}

static int all_finite(const casadi_real *x, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

static casadi_real norm(const casadi_real *x) {
    casadi_real acc = R(0);
    int i;
    for (i = 0; i < N; i++) acc += x[i] * x[i];
    return M_SQRT(acc);
}

/* "field rule" into msg, truncated to len; no stdio so the library stays freestanding. */
static sensorless_status fail(char *msg, int len, const char *field, const char *rule) {
    int k = 0;
    if (!msg || len <= 0) return SENSORLESS_ERR_PARAM;
    while (*field && k < len - 1) msg[k++] = *field++;
    if (k < len - 1) msg[k++] = ' ';
    while (*rule && k < len - 1) msg[k++] = *rule++;
    msg[k] = '\0';
    return SENSORLESS_ERR_PARAM;
}

static int positive_all(const casadi_real *x, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!(x[i] > R(0)) || !isfinite(x[i])) return 0;
    return 1;
}

/* The entries of theta the robot's sizes header lists as physically positive. */
static int theta_positive(const casadi_real *theta) {
    static const int index[] = SENSORLESS_THETA_POSITIVE_INDEX;
    int i;
    for (i = 0; i < (int)(sizeof index / sizeof index[0]); i++)
        if (!(theta[index[i]] > R(0)) || !isfinite(theta[index[i]])) return 0;
    return 1;
}

/* Readings a sensor can give: finite and |q_i| <= Q_MAX. */
static int plausible(const casadi_real *q) {
    int i;
    for (i = 0; i < N; i++)
        if (!isfinite(q[i]) || M_FABS(q[i]) > Q_MAX) return 0;
    return 1;
}

sensorless_status sensorless_check_params(const sensorless_params *p, char *msg, int len) {
    if (!p) return SENSORLESS_ERR_NULL;
    if (!theta_positive(p->theta)) return fail(msg, len, "theta (masses, lengths, inertias)", "must be > 0 and finite");
    if (!all_finite(p->theta, SENSORLESS_THETA_SIZE)) return fail(msg, len, "theta", "must be finite");
    if (!(p->Ts > R(0)) || !isfinite(p->Ts)) return fail(msg, len, "Ts", "must be > 0 and finite");
    if (!positive_all(p->K, N)) return fail(msg, len, "K", "must be > 0");
    {
        int i;
        for (i = 0; i < N; i++)
            if (p->K[i] * p->Ts >= R(2)) return fail(msg, len, "K", "must satisfy K*Ts < 2 (stable discrete residual)");
    }
    if (!(p->threshold > R(0)) || !isfinite(p->threshold)) return fail(msg, len, "threshold", "must be > 0");
    if (!positive_all(p->Kp, N) || !positive_all(p->Kd, N)) return fail(msg, len, "Kp, Kd", "must be > 0");
    if (!plausible(p->q_d))
        return fail(msg, len, "q_d", "must be finite, |q_d| <= 1e6 rad");
    if (!(p->v_threshold > R(0)) || !(p->dwell >= R(0))) return fail(msg, len, "v_threshold, dwell", "must be > 0, >= 0");
    if (!positive_all(p->gains, 4)) return fail(msg, len, "gains", "must be > 0 (K_Ps, K_Is, K_Pf, K_If)");
    if (!isfinite(p->f_d) || !isfinite(p->s_amplitude) || !(p->s_frequency >= R(0)) || !isfinite(p->s_frequency))
        return fail(msg, len, "f_d, s_amplitude, s_frequency", "must be finite, frequency >= 0");
    if (p->estimator < 0 || p->estimator > 2) return fail(msg, len, "estimator", "must be 0, 1 or 2");
    if (p->estimator != SENSORLESS_VEL_DIFFERENCE && (!(p->observer_omega > R(0)) || !isfinite(p->observer_omega)))
        return fail(msg, len, "observer_omega", "must be > 0");
    if (p->contact_model < !SENSORLESS_HAS_IDENTIFY_INTERNAL || p->contact_model > 1)
        return fail(msg, len, "contact_model",
                    SENSORLESS_HAS_IDENTIFY_INTERNAL ? "must be 0 or 1" : "must be 1 (tip): this robot has no internal model");
    return SENSORLESS_OK;
}

sensorless_status sensorless_init(sensorless_state *s, const sensorless_params *p, char *msg, int len) {
    sensorless_status st;
    if (!s || !p) return SENSORLESS_ERR_NULL;
    st = sensorless_check_params(p, msg, len);
    if (st != SENSORLESS_OK) return st;
    memset(s, 0, sizeof *s);
    s->p = *p;
    return SENSORLESS_OK;
}

/* Start the estimator at rest at the first reading; integral = -p(q0, 0) = 0 keeps r(0) = 0. */
static void start(sensorless_state *s, double t, const casadi_real *q) {
    memcpy(s->q_hat, q, sizeof s->q_hat);
    s->t_prev = t;
    s->started = 1;
}

static int estimate_velocity(sensorless_state *s, const casadi_real *q) {
    const sensorless_params *p = &s->p;
    int i;
    if (p->estimator == SENSORLESS_VEL_OBSERVER) {
        casadi_real qn[N], vn[N];
        const casadi_real *arg[8] = {q, s->q_hat, s->v_hat, s->tau, s->r, &p->observer_omega, &p->Ts, p->theta};
        casadi_real *res[2] = {qn, vn};
        if (eval(SENSORLESS_LAW(velocity_observer), arg, res)) return 1;
        memcpy(s->q_hat, qn, sizeof qn);
        memcpy(s->v_hat, vn, sizeof vn);
        return 0;
    }
    {
        casadi_real beta = p->estimator == SENSORLESS_VEL_FILTERED ? R(1) - M_EXP(-p->observer_omega * p->Ts) : R(1);
        for (i = 0; i < N; i++) {
            casadi_real diff = (q[i] - s->q_hat[i]) / p->Ts;
            s->v_hat[i] += beta * (diff - s->v_hat[i]);
            s->q_hat[i] = q[i];
        }
    }
    return 0;
}

static int update_residual(sensorless_state *s, const casadi_real *q) {
    casadi_real integ[N], r[N];
    const casadi_real *arg[8] = {q, s->v_hat, s->tau, s->r, s->integral, s->p.K, &s->p.Ts, s->p.theta};
    casadi_real *res[2] = {integ, r};
    if (eval(SENSORLESS_LAW(residual_step), arg, res)) return 1;
    memcpy(s->integral, integ, sizeof integ);
    memcpy(s->r, r, sizeof r);
    return 0;
}

static int isolated_link(const casadi_real *r, casadi_real threshold) {
    int i, link = 0;
    for (i = 0; i < N; i++)
        if (M_FABS(r[i]) > threshold) link = i + 1; /* eq. (8): most distal residual above threshold */
    return link;
}

static void supervise(sensorless_state *s, double t) {
    const sensorless_params *p = &s->p;
    int link = isolated_link(s->r, p->threshold);
    if (s->mode == SENSORLESS_FREE) {
        if (link) {
            s->mode = SENSORLESS_COLLISION;
            s->detected_link = link;
            s->t_detect = t;
        }
        return;
    }
    /* A distal residual may cross later than the proximal one: keep the most distal seen. */
    if (link > s->detected_link) s->detected_link = link;
    if (s->mode != SENSORLESS_COLLISION || !p->enable_hybrid) return;
    s->quiet_time = norm(s->v_hat) < p->v_threshold ? s->quiet_time + p->Ts : R(0);
    if (s->quiet_time >= p->dwell - R(0.5) * p->Ts && norm(s->r) > R_NORM_FLOOR) {
        s->mode = SENSORLESS_HYBRID;
        s->t_switch = t;
        memset(s->xi, 0, sizeof s->xi);
    }
}

static int computed_torque(sensorless_state *s, const casadi_real *q, const casadi_real *q_d, casadi_real *tau) {
    static const casadi_real zero[N];
    const casadi_real *arg[8] = {q, s->v_hat, q_d, zero, zero, s->p.Kp, s->p.Kd, s->p.theta};
    casadi_real *res[1] = {tau};
    return eval(SENSORLESS_LAW(computed_torque), arg, res);
}

static int hybrid_torque(sensorless_state *s, double t, const casadi_real *q, casadi_real *tau,
                         sensorless_output *out) {
    const sensorless_params *p = &s->p;
    casadi_real phase = TWO_PI * p->s_frequency * (casadi_real)(t - s->t_switch); /* exact in double */
    casadi_real s_d[N], ds_d[N], xi[N], sv[N];
    const casadi_real *arg[10] = {q, s->v_hat, s->r, s_d, ds_d, &p->f_d, s->xi, p->gains, &p->Ts, p->theta};
    casadi_real *res[4] = {tau, sv, &out->f, xi};
    int i;
    for (i = 0; i < N; i++) {
        s_d[i] = p->s_amplitude * M_SIN(phase);
        ds_d[i] = p->s_amplitude * TWO_PI * p->s_frequency * M_COS(phase);
    }
    if (eval(SENSORLESS_LAW(hybrid_torque), arg, res)) return 1;
    memcpy(s->xi, xi, sizeof xi);
    for (i = 0; i < N - 1; i++) {
        out->s[i] = sv[i];
        out->s_d[i] = s_d[i];
    }
    out->f_d = p->f_d;
    return 0;
}

static int identify(const sensorless_state *s, const casadi_real *q, casadi_real *est) {
    const casadi_real *arg[4] = {q, s->r, &s->p.threshold, s->p.theta};
    casadi_real *res[1] = {est};
    return eval(s->p.contact_model ? SENSORLESS_LAW(identify_tip) : IDENTIFY_INTERNAL, arg, res);
}

/* Torque of the current mode; SENSORLESS_ERR_DEGENERATE when r_hat is undefined. */
static sensorless_status command(sensorless_state *s, double t, const casadi_real *q, sensorless_output *out) {
    if (s->mode == SENSORLESS_HYBRID) {
        if (norm(s->r) <= R_NORM_FLOOR) {
            /* Safe output: computed torque holding the estimated position. */
            return computed_torque(s, q, s->q_hat, out->tau) ? SENSORLESS_ERR_NUMERIC : SENSORLESS_ERR_DEGENERATE;
        }
        return hybrid_torque(s, t, q, out->tau, out) ? SENSORLESS_ERR_NUMERIC : SENSORLESS_OK;
    }
    out->f = norm(s->r);
    return computed_torque(s, q, s->p.q_d, out->tau) ? SENSORLESS_ERR_NUMERIC : SENSORLESS_OK;
}

/* Every real of the state and of the output is finite: a state with an overflowed residual or
 * estimate would poison every later sample, so such a step is rolled back instead. */
static int finite_step(const sensorless_state *s, const sensorless_output *out) {
    return all_finite(s->q_hat, N) && all_finite(s->v_hat, N) && all_finite(s->integral, N) && all_finite(s->r, N) &&
           all_finite(s->xi, N) && all_finite(out->tau, N) && all_finite(out->s, N) && all_finite(out->s_d, N) &&
           isfinite(out->f) && isfinite(out->f_d) && all_finite(out->estimate, SENSORLESS_IDENT_SIZE);
}

/* 1 while the rounding of t (its ulp, at most |t| eps) stays below Ts/4, so the +-50 % window of
 * the time check is never hit by rounding alone. Time is a double in every precision build (a
 * float t could not resolve 1 ms after ~2000 s), so this holds up to |t| ~ 1e12 s at Ts = 1 ms. */
static int time_resolves(double t, casadi_real Ts) { return fabs(t) * DBL_EPSILON <= 0.25 * (double)Ts; }

sensorless_status sensorless_step(sensorless_state *s, double t, const casadi_real *q, sensorless_output *out) {
    sensorless_state saved;
    sensorless_status st;
    if (!s || !q || !out) return SENSORLESS_ERR_NULL;
    if (!isfinite(t) || !plausible(q) || !time_resolves(t, s->p.Ts)) return SENSORLESS_ERR_INPUT;
    if (s->started && !(fabs(t - s->t_prev - (double)s->p.Ts) <= 0.5 * (double)s->p.Ts)) return SENSORLESS_ERR_TIME;
    saved = *s;
    memset(out, 0, sizeof *out);
    if (!s->started) {
        start(s, t, q);
    } else if (estimate_velocity(s, q) || update_residual(s, q)) {
        *s = saved;
        return SENSORLESS_ERR_NUMERIC;
    }
    supervise(s, t);
    st = command(s, t, q, out);
    if (st == SENSORLESS_OK && s->mode != SENSORLESS_FREE && identify(s, q, out->estimate)) st = SENSORLESS_ERR_NUMERIC;
    if (st == SENSORLESS_ERR_NUMERIC || !finite_step(s, out)) {
        *s = saved;
        memset(out, 0, sizeof *out);
        return SENSORLESS_ERR_NUMERIC;
    }
    memcpy(s->tau, out->tau, sizeof s->tau);
    memcpy(out->r, s->r, sizeof out->r);
    memcpy(out->dq_est, s->v_hat, sizeof out->dq_est);
    out->mode = s->mode;
    out->detected_link = s->detected_link;
    s->t_prev = t;
    return st;
}

const char *sensorless_status_text(sensorless_status status) {
    switch (status) {
    case SENSORLESS_OK: return "ok";
    case SENSORLESS_ERR_NULL: return "a pointer argument is NULL";
    case SENSORLESS_ERR_PARAM: return "a parameter breaks its rule";
    case SENSORLESS_ERR_INPUT: return "t or q_meas is NaN, infinite or out of range (|q| > 1e6 rad, t too large for Ts)";
    case SENSORLESS_ERR_TIME: return "t is not one sample time after the previous step";
    case SENSORLESS_ERR_NUMERIC: return "a law produced a non-finite value; state rolled back";
    case SENSORLESS_ERR_DEGENERATE: return "hybrid law with ||r|| ~ 0; holding position";
    }
    return "unknown status";
}

int sensorless_struct_sizes(int sizes[3]) {
    if (!sizes) return 1;
    sizes[0] = (int)sizeof(sensorless_params);
    sizes[1] = (int)sizeof(sensorless_state);
    sizes[2] = (int)sizeof(sensorless_output);
    return 0;
}
