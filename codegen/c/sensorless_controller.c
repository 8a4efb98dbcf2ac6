/*
 * sensorless_controller.c - state, velocity estimate and supervisor over the generated laws.
 * See sensorless_controller.h for the contract. C99, no heap, no globals.
 */
#include "sensorless_controller.h"

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#include SENSORLESS_LAWS_HEADER
#include SENSORLESS_STEP_HEADER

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
/* Written by sensorless_init into every state it sets up ("SENS"). */
#define STATE_MARKER 0x53454E53

/* A robot without the planar internal contact model (a spatial arm) never selects it (check_params). */
#if SENSORLESS_HAS_IDENTIFY_INTERNAL
#define IDENTIFY_INTERNAL SENSORLESS_LAW(identify_internal)
#else
#define IDENTIFY_INTERNAL SENSORLESS_LAW(identify_tip)
#endif

/* The contact models this robot's laws provide: 0 internal, 1 tip, 2 a given point per link. */
#define MAX_CONTACT_MODEL (1 + SENSORLESS_HAS_IDENTIFY_POINT)

/* The outputs of the fused step (<robot>_step: the laws of codegen.generate.FUSED_STEP as one generated
 * function, sharing their common subexpressions), evaluated once per sample from the state as the
 * velocity estimate leaves it. The call sites below take a law's result from here when its inputs
 * are the ones the fused step saw, and evaluate the law on its own otherwise: computed torque
 * towards q_hat (the safe hold), the hybrid law at the switch (xi reset, s_d restarted). Built with
 * -DSENSORLESS_SEPARATE_LAWS every law is evaluated on its own (the former four-function step, the
 * benchmark's comparison). */
#ifdef SENSORLESS_SEPARATE_LAWS
#define FUSED_BUILD 0
#else
#define FUSED_BUILD 1
#endif
/* The contact model of the fused step's estimate: the planar internal one where the robot has it;
 * a planar arm has a second fused step with the tip model (SENSORLESS_STEP_TIP). */
#define FUSED_MODEL (SENSORLESS_HAS_IDENTIFY_INTERNAL ? 0 : 1)
typedef struct {
    casadi_real q_hat[N], v[N]; /* the observer's, when the step computed it (observer_in_step) */
    casadi_real thr[N];         /* this sample's collision threshold, fixed or dynamic */
    casadi_real integral[N], r[N], link, tau_free[N], tau_hybrid[N], s[N], f, xi[N], s_d[N];
    casadi_real estimate[SENSORLESS_IDENT_SIZE];  /* of the contact model `model` */
    int hybrid; /* the hybrid law's outputs hold: the step began in HYBRID (same xi, same s_d) */
    int model;  /* the contact model of estimate */
} fused_results;

static const casadi_real zero[N]; /* a rest target's velocity and acceleration */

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

/* ---- robust detection: the model's friction as a known torque, per-joint and dynamic thresholds,
 * and the contact level below the collision threshold. ---------------------------------------- */

static int nonnegative_all(const casadi_real *x, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!(x[i] >= R(0)) || !isfinite(x[i])) return 0;
    return 1;
}

/* A zero-initialised friction (v_s = 0) is "no friction"; Coulomb terms need v_s > 0. */
static int has_friction(const sensorless_params *p) { return p->friction[2 * N] > R(0); }

/* Some b_i or c_i is > 0 (with v_s > 0, check_detection): the friction law's torque is not zero.
 * Decided once, by sensorless_init (state.friction_on): p is constant after it. */
static int friction_acts(const sensorless_params *p) {
    int i;
    if (!has_friction(p)) return 0;
    for (i = 0; i < 2 * N; i++)
        if (p->friction[i] > R(0)) return 1;
    return 0;
}

static sensorless_status check_detection(const sensorless_params *p, char *msg, int len) {
    int i;
    if (!nonnegative_all(p->friction, 2 * N + 1))
        return fail(msg, len, "friction", "must be b_i >= 0, c_i >= 0 and v_s >= 0, finite");
    for (i = 0; i < 2 * N; i++)
        if (p->friction[i] > R(0) && !has_friction(p))
            return fail(msg, len, "friction", "needs v_s > 0 when some b_i or c_i is > 0");
    if (!nonnegative_all(p->threshold_velocity, N) || !nonnegative_all(p->threshold_torque, N))
        return fail(msg, len, "threshold_velocity, threshold_torque", "must be >= 0 and finite");
    if (!nonnegative_all(p->threshold_stick, N) || !positive_all(p->threshold_stick_velocity, N))
        return fail(msg, len, "threshold_stick, threshold_stick_velocity", "must be >= 0, > 0 and finite");
    if (!(p->contact_fraction >= R(0)) || !(p->contact_fraction <= R(1)))
        return fail(msg, len, "contact_fraction", "must be in [0, 1] (0: no contact level)");
    if (p->threshold_mode < 0 || p->threshold_mode > 1) return fail(msg, len, "threshold_mode", "must be 0 or 1");
    return SENSORLESS_OK;
}

/* tau less the model's friction at the current velocity estimate: what eq. (5) and the observer
 * take as the torque that moved the arm, so that r sees only what the model misses. */
static int known_torque(const sensorless_state *s, casadi_real *known) {
    casadi_real tau_f[N];
    const casadi_real *arg[2] = {s->v_hat, s->p.friction};
    casadi_real *res[1] = {tau_f};
    int i;
    if (!s->friction_on) { /* the law would give 0 exactly: tau itself */
        memcpy(known, s->tau, sizeof s->tau);
        return 0;
    }
    if (eval(SENSORLESS_LAW(friction), arg, res)) return 1;
    for (i = 0; i < N; i++) known[i] = s->tau[i] - tau_f[i];
    return 0;
}

/* The collision threshold of each joint at this sample: theta_0,i, or the generated dynamic bound
 * theta_0,i + D_i max(0, 1 - |v_i|/v_w,i) + a_i |v_i| + b_i |tau_i - g_i(q)| (never below theta_0,i:
 * D_i, a_i, b_i >= 0). */
static int thresholds(const sensorless_state *s, const casadi_real *q, casadi_real *thr) {
    const sensorless_params *p = &s->p;
    const casadi_real *arg[9] = {q, s->v_hat, s->tau, p->theta, p->threshold, p->threshold_velocity,
                                 p->threshold_torque, p->threshold_stick, p->threshold_stick_velocity};
    casadi_real *res[1] = {thr};
    if (p->threshold_mode == 0) {
        memcpy(thr, p->threshold, sizeof p->threshold);
        return 0;
    }
    return eval(SENSORLESS_LAW(threshold), arg, res) || !all_finite(thr, N);
}

/* The contact level: some |r_i| above contact_fraction of its collision threshold (0: never). */
static int contact_level(const casadi_real *r, const casadi_real *thr, casadi_real fraction) {
    int i;
    if (!(fraction > R(0))) return 0;
    for (i = 0; i < N; i++)
        if (M_FABS(r[i]) > fraction * thr[i]) return 1;
    return 0;
}

sensorless_status sensorless_check_params(const sensorless_params *p, char *msg, int len) {
    if (!p) return SENSORLESS_ERR_NULL;
    if (!theta_positive(p->theta)) return fail(msg, len, "theta (masses, lengths, inertias)", "must be > 0 and finite");
    if (!all_finite(p->theta, SENSORLESS_THETA_SIZE)) return fail(msg, len, "theta", "must be finite");
    if (!(p->Ts > R(0)) || !isfinite(p->Ts)) return fail(msg, len, "Ts", "must be > 0 and finite");
    if (!positive_all(p->K, N)) return fail(msg, len, "K", "must be > 0");
    if (p->max_missed < 0) return fail(msg, len, "max_missed", "must be >= 0");
    {
        int i;
        casadi_real longest = ((casadi_real)p->max_missed + R(1)) * p->Ts; /* longest bridged step, s */
        for (i = 0; i < N; i++)
            if (!(p->K[i] * longest < R(2)))
                return fail(msg, len, "K", "must satisfy K*(max_missed + 1)*Ts < 2 (stable discrete residual)");
    }
    if (!positive_all(p->threshold, N)) return fail(msg, len, "threshold", "must be > 0");
    if (check_detection(p, msg, len) != SENSORLESS_OK) return SENSORLESS_ERR_PARAM;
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
    if (!(p->v_max > R(0)) || !isfinite(p->v_max)) return fail(msg, len, "v_max", "must be > 0 and finite");
    if (p->contact_model < !SENSORLESS_HAS_IDENTIFY_INTERNAL || p->contact_model > MAX_CONTACT_MODEL)
        return fail(msg, len, "contact_model",
                    SENSORLESS_HAS_IDENTIFY_INTERNAL ? "must be 0 or 1"
                    : "must be 1 (tip) or 2 (point): this robot has no internal model");
#if SENSORLESS_HAS_IDENTIFY_POINT
    if (!all_finite(p->contact_point, SENSORLESS_CONTACT_POINT_SIZE))
        return fail(msg, len, "contact_point", "must be finite");
#endif
    return sensorless_reaction_check(p, msg, len) ? SENSORLESS_ERR_PARAM : SENSORLESS_OK;
}

sensorless_status sensorless_init(sensorless_state *s, const sensorless_params *p, char *msg, int len) {
    sensorless_status st;
    if (!s || !p) return SENSORLESS_ERR_NULL;
    st = sensorless_check_params(p, msg, len);
    if (st != SENSORLESS_OK) return st;
    memset(s, 0, sizeof *s);
    s->p = *p;
    s->friction_on = friction_acts(p);
    s->marker = STATE_MARKER;
    return SENSORLESS_OK;
}

/* Start the estimator at rest at the first reading; integral = -p(q0, 0) = 0 keeps r(0) = 0. */
static void start(sensorless_state *s, double t, const casadi_real *q) {
    memcpy(s->q_hat, q, sizeof s->q_hat);
    memcpy(s->q_last, q, sizeof s->q_last);
    s->t_prev = t;
    s->started = 1;
}

/* Advance the estimate over h seconds (one sample time, or more after missed samples); tau is the
 * torque that moved the arm as the model knows it (known_torque). */
static int estimate_velocity(sensorless_state *s, const casadi_real *q, casadi_real h, const casadi_real *tau) {
    const sensorless_params *p = &s->p;
    int i;
    if (p->estimator == SENSORLESS_VEL_OBSERVER) {
        casadi_real qn[N], vn[N];
        const casadi_real *arg[8] = {q, s->q_hat, s->v_hat, tau, s->r, &p->observer_omega, &h, p->theta};
        casadi_real *res[2] = {qn, vn};
        if (eval(SENSORLESS_LAW(velocity_observer), arg, res)) return 1;
        memcpy(s->q_hat, qn, sizeof qn);
        memcpy(s->v_hat, vn, sizeof vn);
        return 0;
    }
    {
        casadi_real beta = p->estimator == SENSORLESS_VEL_FILTERED ? R(1) - M_EXP(-p->observer_omega * h) : R(1);
        for (i = 0; i < N; i++) {
            casadi_real diff = (q[i] - s->q_hat[i]) / h;
            s->v_hat[i] += beta * (diff - s->v_hat[i]);
            s->q_hat[i] = q[i];
        }
    }
    return 0;
}

/* s_d(t) of the hybrid phase and its derivative, t_switch seconds after the switch. */
static void desired_s(const sensorless_params *p, casadi_real since_switch, casadi_real *s_d, casadi_real *ds_d) {
    casadi_real phase = TWO_PI * p->s_frequency * since_switch, sin_phase = M_SIN(phase), cos_phase = M_COS(phase);
    int i;
    for (i = 0; i < N - 1; i++) {
        s_d[i] = p->s_amplitude * sin_phase;
        ds_d[i] = p->s_amplitude * TWO_PI * p->s_frequency * cos_phase;
    }
}

/* The fused step computes the velocity observer itself, in the same function as the laws that read
 * its estimate (and the dynamic threshold, which reads it too), when the observer is the estimator. */
static int observer_in_step(const sensorless_params *p) {
#ifdef SENSORLESS_SEPARATE_LAWS
    (void)p;
    return 0;
#else
    return p->estimator == SENSORLESS_VEL_OBSERVER;
#endif
}

/* Evaluate the fused step into *f (once per sample, after the velocity estimate unless observe, the
 * step's own observer then giving it), this sample's thresholds into thr, and point *use at f. */
static int evaluate_fused(const sensorless_state *s, double t, casadi_real h, const casadi_real *q,
                          const casadi_real *tau, casadi_real *thr, int observe, fused_results *f,
                          const fused_results **use) {
#ifdef SENSORLESS_SEPARATE_LAWS
    (void)s, (void)t, (void)h, (void)q, (void)tau, (void)thr, (void)observe, (void)f, (void)use;
    return 0;
#else
    const sensorless_params *p = &s->p;
    const casadi_real observe_flag = (casadi_real)observe, dynamic_flag = (casadi_real)p->threshold_mode;
    casadi_real ds_d[N] = {0};
    const casadi_real *arg[SENSORLESS_STEP_SZ_ARG] = {0};
    casadi_real *res[SENSORLESS_STEP_SZ_RES] = {0};
    casadi_int iw[SENSORLESS_STEP_SZ_IW > 0 ? SENSORLESS_STEP_SZ_IW : 1];
    casadi_real w[SENSORLESS_STEP_SZ_W > 0 ? SENSORLESS_STEP_SZ_W : 1];
    casadi_fn step = SENSORLESS_STEP;
    f->hybrid = s->mode == SENSORLESS_HYBRID;
    f->model = FUSED_MODEL;
#if SENSORLESS_HAS_STEP_TIP
    if (p->contact_model == 1) { /* the run's model has a fused step of its own */
        step = SENSORLESS_STEP_TIP;
        f->model = 1;
    }
#endif
    memset(f->s_d, 0, sizeof f->s_d);
    if (f->hybrid) desired_s(p, (casadi_real)(t - s->t_switch), f->s_d, ds_d); /* exact in double */
    arg[SENSORLESS_STEP_IN(q)] = q;
    arg[SENSORLESS_STEP_IN(q_hat)] = s->q_hat;
    arg[SENSORLESS_STEP_IN(v_hat)] = s->v_hat;
    arg[SENSORLESS_STEP_IN(omega)] = &p->observer_omega;
    arg[SENSORLESS_STEP_IN(v_given)] = s->v_hat;
    arg[SENSORLESS_STEP_IN(observe)] = &observe_flag;
    arg[SENSORLESS_STEP_IN(tau)] = s->tau;
    arg[SENSORLESS_STEP_IN(threshold0)] = p->threshold;
    arg[SENSORLESS_STEP_IN(coef_velocity)] = p->threshold_velocity;
    arg[SENSORLESS_STEP_IN(coef_torque)] = p->threshold_torque;
    arg[SENSORLESS_STEP_IN(coef_stick)] = p->threshold_stick;
    arg[SENSORLESS_STEP_IN(stick_velocity)] = p->threshold_stick_velocity;
    arg[SENSORLESS_STEP_IN(dynamic)] = &dynamic_flag;
    arg[SENSORLESS_STEP_IN(tau_prev)] = tau;
    arg[SENSORLESS_STEP_IN(r_prev)] = s->r;
    arg[SENSORLESS_STEP_IN(integral)] = s->integral;
    arg[SENSORLESS_STEP_IN(K)] = p->K;
    arg[SENSORLESS_STEP_IN(Ts)] = &h;
    arg[SENSORLESS_STEP_IN(theta)] = p->theta;
    arg[SENSORLESS_STEP_IN(q_d)] = p->q_d;
    arg[SENSORLESS_STEP_IN(dq_d)] = zero;
    arg[SENSORLESS_STEP_IN(ddq_d)] = zero;
    arg[SENSORLESS_STEP_IN(Kp)] = p->Kp;
    arg[SENSORLESS_STEP_IN(Kd)] = p->Kd;
    arg[SENSORLESS_STEP_IN(s_d)] = f->s_d;
    arg[SENSORLESS_STEP_IN(ds_d)] = ds_d;
    arg[SENSORLESS_STEP_IN(f_d)] = &p->f_d;
    arg[SENSORLESS_STEP_IN(xi)] = s->xi;
    arg[SENSORLESS_STEP_IN(gains)] = p->gains;
    res[SENSORLESS_STEP_OUT(velocity_estimate_q_hat_next)] = f->q_hat;
    res[SENSORLESS_STEP_OUT(velocity_estimate_v)] = f->v;
    res[SENSORLESS_STEP_OUT(collision_threshold_threshold)] = f->thr;
    res[SENSORLESS_STEP_OUT(residual_step_integral_next)] = f->integral;
    res[SENSORLESS_STEP_OUT(residual_step_r)] = f->r;
    res[SENSORLESS_STEP_OUT(isolated_link_link)] = &f->link;
    res[SENSORLESS_STEP_OUT(computed_torque_tau)] = f->tau_free;
    res[SENSORLESS_STEP_OUT(hybrid_torque_tau)] = f->tau_hybrid;
    res[SENSORLESS_STEP_OUT(hybrid_torque_s)] = f->s;
    res[SENSORLESS_STEP_OUT(hybrid_torque_f)] = &f->f;
    res[SENSORLESS_STEP_OUT(hybrid_torque_xi_next)] = f->xi;
    res[SENSORLESS_STEP_OUT(identify_estimate)] = f->estimate;
    if (step(arg, res, iw, w, 0) || !all_finite(f->thr, N)) return 1;
    memcpy(thr, f->thr, sizeof f->thr);
    *use = f;
    return 0;
#endif
}

/* Eq. (5) over h seconds with the torque held since the last accepted sample (less the model's friction). */
static int update_residual(sensorless_state *s, const casadi_real *q, casadi_real h, const casadi_real *tau,
                           const fused_results *f) {
    casadi_real integ[N], r[N];
    const casadi_real *arg[8] = {q, s->v_hat, tau, s->r, s->integral, s->p.K, &h, s->p.theta};
    casadi_real *res[2] = {integ, r};
    if (f) {
        memcpy(integ, f->integral, sizeof integ);
        memcpy(r, f->r, sizeof r);
    } else if (eval(SENSORLESS_LAW(residual_step), arg, res)) {
        return 1;
    }
    memcpy(s->integral, integ, sizeof integ);
    memcpy(s->r, r, sizeof r);
    return 0;
}

/* Eq. (8), generated: the most distal link whose |r_i| exceeds its threshold thr_i, 0 when none;
 * r is the residual less the bias latched at the last release of a contact. The fused step's
 * link holds while no bias is latched (r - bias is then r itself, bit for bit). */
static int isolated_link(const sensorless_state *s, const casadi_real *thr, int *link, const fused_results *f) {
    casadi_real k, r[N];
    const casadi_real *arg[2] = {r, thr};
    casadi_real *res[1] = {&k};
    sensorless_reaction_debias(s, r);
    if (f && !memcmp(r, s->r, sizeof r))
        k = f->link;
    else if (eval(SENSORLESS_LAW(isolated_link), arg, res))
        return 1;
    if (!(k >= R(0) && k <= R(N))) return 1;
    *link = (int)k;
    return 0;
}

/* Mode switches of Sect. V after a step of h seconds; nonzero when eq. (8) fails. */
static int supervise(sensorless_state *s, double t, casadi_real h, const casadi_real *thr,
                     const fused_results *f) {
    const sensorless_params *p = &s->p;
    int link = 0;
    if (isolated_link(s, thr, &link, f)) return 1;
    if (s->mode == SENSORLESS_FREE) {
        if (link) {
            s->mode = SENSORLESS_COLLISION;
            s->detected_link = link;
            s->t_detect = t;
            sensorless_reaction_start(s);
        }
        return 0;
    }
    /* A distal residual may cross later than the proximal one: keep the most distal seen. */
    if (link > s->detected_link) s->detected_link = link;
    if (s->mode == SENSORLESS_COLLISION && sensorless_reaction_release(s, h)) s->mode = SENSORLESS_FREE;
    if (s->mode != SENSORLESS_COLLISION || !p->enable_hybrid) return 0;
    s->quiet_time = norm(s->v_hat) < p->v_threshold ? s->quiet_time + h : R(0);
    if (s->quiet_time >= p->dwell - R(0.5) * p->Ts && norm(s->r) > R_NORM_FLOOR) {
        s->mode = SENSORLESS_HYBRID;
        s->t_switch = t;
        memset(s->xi, 0, sizeof s->xi);
    }
    return 0;
}

/* tau = M (Kd (dq_d - dq) + Kp (q_d - q)) + c + g, the generated computed-torque law (ddq_d = 0); the
 * fused step's when the target is the one it was given (q_d at rest, not the hold or a reaction's). */
static int computed_torque(sensorless_state *s, const casadi_real *q, const casadi_real *q_d, const casadi_real *dq_d,
                           casadi_real *tau, const fused_results *f) {
    const casadi_real *arg[8] = {q, s->v_hat, q_d, dq_d, zero, s->p.Kp, s->p.Kd, s->p.theta};
    casadi_real *res[1] = {tau};
    if (f && q_d == s->p.q_d && dq_d == zero) {
        memcpy(tau, f->tau_free, sizeof f->tau_free);
        return 0;
    }
    return eval(SENSORLESS_LAW(computed_torque), arg, res);
}

static int hybrid_torque(sensorless_state *s, double t, casadi_real h, const casadi_real *q, casadi_real *tau,
                         sensorless_output *out, const fused_results *f) {
    const sensorless_params *p = &s->p;
    casadi_real s_d[N] = {0}, ds_d[N] = {0}, xi[N], sv[N]; /* s of eq. (12) has N - 1 entries */
    const casadi_real *arg[10] = {q, s->v_hat, s->r, s_d, ds_d, &p->f_d, s->xi, p->gains, &h, p->theta};
    casadi_real *res[4] = {tau, sv, &out->f, xi};
    int i;
    if (f && f->hybrid) {
        memcpy(s_d, f->s_d, sizeof s_d);
        memcpy(tau, f->tau_hybrid, sizeof f->tau_hybrid);
        memcpy(sv, f->s, sizeof(casadi_real) * (N - 1));
        memcpy(xi, f->xi, sizeof xi);
        out->f = f->f;
    } else {
        desired_s(p, (casadi_real)(t - s->t_switch), s_d, ds_d); /* exact in double */
        if (eval(SENSORLESS_LAW(hybrid_torque), arg, res)) return 1;
    }
    /* A non-finite law here is the tangent basis T of eq. (12) at its one singular direction
     * (r_hat = e_n for n > 2: no smooth basis covers the whole sphere), reported to the caller,
     * which holds position; nothing is committed. */
    if (!all_finite(tau, N) || !all_finite(xi, N) || !all_finite(sv, N - 1) || !isfinite(out->f)) return 1;
    memcpy(s->xi, xi, sizeof xi);
    for (i = 0; i < N - 1; i++) {
        out->s[i] = sv[i];
        out->s_d[i] = s_d[i];
    }
    out->f_d = p->f_d;
    return 0;
}

static int identify(const sensorless_state *s, const casadi_real *q, const casadi_real *thr, casadi_real *est,
                    const fused_results *f) {
    const casadi_real *arg[5] = {q, s->r, thr, s->p.theta, 0};
    casadi_real *res[1] = {est};
    if (f && s->p.contact_model == f->model) {
        int i;
        for (i = 0; i < SENSORLESS_IDENT_SIZE; i++) est[i] = f->estimate[i]; /* a memcpy here is rep movs */
        return 0;
    }
#if SENSORLESS_HAS_IDENTIFY_POINT
    if (s->p.contact_model == 2) {
        arg[4] = s->p.contact_point;
        return eval(SENSORLESS_LAW(identify_point), arg, res);
    }
#endif
    return eval(s->p.contact_model ? SENSORLESS_LAW(identify_tip) : IDENTIFY_INTERNAL, arg, res);
}

/* Torque of the current mode; SENSORLESS_ERR_DEGENERATE when the hybrid law is undefined. */
static sensorless_status command(sensorless_state *s, double t, casadi_real h, const casadi_real *q,
                                 sensorless_output *out, const fused_results *f) {
    if (s->mode == SENSORLESS_HYBRID) {
        if (norm(s->r) > R_NORM_FLOOR && !hybrid_torque(s, t, h, q, out->tau, out, f)) return SENSORLESS_OK;
        /* r_hat of eq. (11) undefined, or T of eq. (12) singular: computed torque holding the
         * estimated position, the defined safe output. */
        memset(out, 0, sizeof *out);
        return computed_torque(s, q, s->q_hat, zero, out->tau, f) ? SENSORLESS_ERR_NUMERIC : SENSORLESS_ERR_DEGENERATE;
    }
    out->f = norm(s->r);
    if (sensorless_reaction_commands(s)) { /* the reaction's reference, or its torque (reflex) */
        casadi_real q_d[N], dq_d[N];
        int how = sensorless_reaction_command(s, h, q, q_d, dq_d, out->tau);
        if (how) return how > 0 ? SENSORLESS_OK : SENSORLESS_ERR_NUMERIC;
        return computed_torque(s, q, q_d, dq_d, out->tau, f) ? SENSORLESS_ERR_NUMERIC : SENSORLESS_OK;
    }
    return computed_torque(s, q, sensorless_reaction_target(s), zero, out->tau, f) ? SENSORLESS_ERR_NUMERIC
                                                                                : SENSORLESS_OK;
}

/* Every real of the state and of the output is finite: a state with an overflowed residual or
 * estimate would poison every later sample, so such a step is rolled back instead. */
static int finite_step(const sensorless_state *s, const sensorless_output *out) {
    return all_finite(s->q_hat, N) && all_finite(s->v_hat, N) && all_finite(s->integral, N) && all_finite(s->r, N) &&
           all_finite(s->xi, N) && all_finite(out->tau, N) && all_finite(out->s, N) && all_finite(out->s_d, N) &&
           isfinite(out->f) && isfinite(out->f_d) && all_finite(out->estimate, SENSORLESS_IDENT_SIZE) &&
           sensorless_reaction_valid(s);
}

/* 1 while the rounding of t (its ulp, at most |t| eps) stays below Ts/4, so the +-50 % window of
 * the time check is never hit by rounding alone. Time is a double in every precision build (a
 * float t could not resolve 1 ms after ~2000 s), so this holds up to |t| ~ 1e12 s at Ts = 1 ms. */
static int time_resolves(double t, casadi_real Ts) { return fabs(t) * DBL_EPSILON <= 0.25 * (double)Ts; }

/* A state that sensorless_init wrote and accepted steps kept: marker, flags in range, the
 * parameters the step branches on valid, and finite reals. Anything else (never initialised,
 * overwritten) is refused. The other parameters are not re-checked at every sample (too
 * costly on a small target): a corrupted gain gives at worst a non-finite law, rolled back. */
static int valid_state(const sensorless_state *s) {
    const sensorless_params *p = &s->p;
    if (s->marker != STATE_MARKER || s->mode < SENSORLESS_FREE || s->mode > SENSORLESS_HYBRID) return 0;
    if ((s->started != 0 && s->started != 1) || (s->friction_on != 0 && s->friction_on != 1) ||
        s->detected_link < 0 || s->detected_link > N)
        return 0;
    if (p->estimator < 0 || p->estimator > 2 || p->contact_model < 0 || p->contact_model > MAX_CONTACT_MODEL ||
        p->max_missed < 0 || p->threshold_mode < 0 || p->threshold_mode > 1)
        return 0;
    if (!(p->Ts > R(0)) || !isfinite(p->Ts) || !(p->v_max > R(0)) || !isfinite(s->t_prev)) return 0;
    return all_finite(s->q_hat, N) && all_finite(s->v_hat, N) && all_finite(s->integral, N) && all_finite(s->r, N) &&
           all_finite(s->tau, N) && all_finite(s->xi, N) && all_finite(s->q_last, N) && sensorless_reaction_valid(s);
}

/* Whole sample times m since the last accepted sample: 1 normally, up to max_missed + 1 after
 * missed or rejected ones; 0 when t - t_prev is below Ts/2 or above (max_missed + 1.5) Ts.
 * Only the difference is taken in double (time is a double in every build); the ratio is a
 * casadi_real, exact enough for a +-50 % window. */
static int elapsed_samples(const sensorless_state *s, double t) {
    casadi_real dt = (casadi_real)(t - s->t_prev), ratio, most;
    if (dt >= R(0.75) * s->p.Ts && dt <= R(1.25) * s->p.Ts) return 1; /* the ratio's m, without its division */
    ratio = dt / s->p.Ts;
    most = (casadi_real)s->p.max_missed + R(1);
    if (!(ratio >= R(0.5)) || !(ratio <= most + R(0.5))) return 0;
    return ratio >= most ? s->p.max_missed + 1 : (int)(ratio + R(0.5));
}

/* No reading moves farther from the last accepted one than v_max h: a larger jump is a glitch.
 * Measured against the last reading, not the estimate, so that a reading equal to the last
 * accepted one is always plausible whatever the estimator predicts. */
static int plausible_move(const sensorless_state *s, const casadi_real *q, casadi_real h) {
    int i;
    for (i = 0; i < N; i++)
        if (!(M_FABS(q[i] - s->q_last[i]) <= s->p.v_max * h)) return 0;
    return 1;
}

/* Velocity estimate, this sample's thresholds and eq. (5) of a started run, with the model's
 * friction as a known torque; the fused step's results, when it ran, in *f. */
static int advance(sensorless_state *s, double t, casadi_real h, const casadi_real *q, casadi_real *thr,
                   fused_results *fused, const fused_results **f) {
    casadi_real known[N];
    int in_step = observer_in_step(&s->p);
    if (known_torque(s, known) || (!in_step && estimate_velocity(s, q, h, known)) ||
        (!FUSED_BUILD && thresholds(s, q, thr)) || evaluate_fused(s, t, h, q, known, thr, in_step, fused, f))
        return 1;
    if (in_step) { /* the step's observer: the estimate the laws saw */
        memcpy(s->q_hat, fused->q_hat, sizeof s->q_hat);
        memcpy(s->v_hat, fused->v, sizeof s->v_hat);
    }
    return update_residual(s, q, h, known, *f);
}

/* The part of the state a step changes (everything before p), as whole words: the compiler expands
 * memcpy of one word inline into a word move, where a call of the C library's memcpy is a byte loop
 * on some targets' small C libraries (2000 instructions a step on RV32 with picolibc). */
#define PREFIX_BYTES offsetof(sensorless_state, p)
#define PREFIX_WORDS (PREFIX_BYTES / sizeof(double))
typedef struct { double w[PREFIX_WORDS + 1]; } state_prefix; /* + 1: the bytes after the last whole word */

static void save_prefix(state_prefix *saved, const sensorless_state *s) {
    const unsigned char *src = (const unsigned char *)s;
    size_t k;
    for (k = 0; k < PREFIX_WORDS; k++) memcpy(&saved->w[k], src + k * sizeof(double), sizeof(double));
    memcpy(&saved->w[PREFIX_WORDS], src + PREFIX_WORDS * sizeof(double), PREFIX_BYTES % sizeof(double));
}

static void restore_prefix(sensorless_state *s, const state_prefix *saved) {
    unsigned char *dst = (unsigned char *)s;
    size_t k;
    for (k = 0; k < PREFIX_WORDS; k++) memcpy(dst + k * sizeof(double), &saved->w[k], sizeof(double));
    memcpy(dst + PREFIX_WORDS * sizeof(double), &saved->w[PREFIX_WORDS], PREFIX_BYTES % sizeof(double));
}

/* Zero the outputs that only some modes write (s, s_d, f_d: HYBRID; the estimate: not in FREE); an
 * accepted step writes every other field. Field by field: a memset of the whole struct is a string
 * instruction on x86 (rep stos), the costliest instruction of the step. */
static void clear_mode_outputs(sensorless_output *out) {
    memset(out->s, 0, sizeof out->s);
    memset(out->s_d, 0, sizeof out->s_d);
    out->f_d = R(0);
    memset(out->estimate, 0, sizeof out->estimate);
}

sensorless_status sensorless_step(sensorless_state *s, double t, const casadi_real *q, sensorless_output *out) {
    state_prefix saved; /* the rollback copy: what a step changes */
    sensorless_status st;
    casadi_real h, thr[N];
    fused_results fused;
    const fused_results *f = NULL; /* the fused step's results, once evaluated */
    int failed;
    if (!s || !q || !out) return SENSORLESS_ERR_NULL;
    if (!valid_state(s)) return SENSORLESS_ERR_STATE;
    if (!isfinite(t) || !plausible(q) || !time_resolves(t, s->p.Ts)) return SENSORLESS_ERR_INPUT;
    h = s->p.Ts;
    if (s->started) {
        int m = elapsed_samples(s, t);
        if (!m) return SENSORLESS_ERR_TIME;
        h = (casadi_real)m * s->p.Ts; /* exactly Ts when no sample was missed */
        if (!plausible_move(s, q, h)) return SENSORLESS_ERR_INPUT;
    }
    save_prefix(&saved, s);
    clear_mode_outputs(out);
    if (!s->started) {
        start(s, t, q);
        failed = thresholds(s, q, thr);
    } else {
        failed = advance(s, t, h, q, thr, &fused, &f);
    }
    if (failed) {
        restore_prefix(s, &saved);
        memset(out, 0, sizeof *out);
        return SENSORLESS_ERR_NUMERIC;
    }
    st = supervise(s, t, h, thr, f) ? SENSORLESS_ERR_NUMERIC : command(s, t, h, q, out, f);
    if (st == SENSORLESS_OK && s->mode != SENSORLESS_FREE && identify(s, q, thr, out->estimate, f))
        st = SENSORLESS_ERR_NUMERIC;
    if (st == SENSORLESS_ERR_NUMERIC || !finite_step(s, out)) {
        restore_prefix(s, &saved);
        memset(out, 0, sizeof *out);
        return SENSORLESS_ERR_NUMERIC;
    }
    memcpy(s->tau, out->tau, sizeof s->tau);
    memcpy(s->q_last, q, sizeof s->q_last);
    memcpy(out->r, s->r, sizeof out->r);
    memcpy(out->dq_est, s->v_hat, sizeof out->dq_est);
    out->mode = s->mode;
    out->detected_link = s->detected_link;
    memcpy(out->threshold, thr, sizeof out->threshold);
    out->contact = contact_level(s->r, thr, s->p.contact_fraction);
    s->t_prev = t;
    sensorless_reaction_record(s);
    return st;
}

const char *sensorless_status_text(sensorless_status status) {
    switch (status) {
    case SENSORLESS_OK: return "ok";
    case SENSORLESS_ERR_NULL: return "a pointer argument is NULL";
    case SENSORLESS_ERR_PARAM: return "a parameter breaks its rule";
    case SENSORLESS_ERR_INPUT:
        return "t or q_meas is NaN, infinite or out of range (|q| > 1e6 rad, t too large for Ts, "
               "|q - q_hat| > v_max h)";
    case SENSORLESS_ERR_TIME: return "t is not 1 to max_missed + 1 sample times after the last accepted step";
    case SENSORLESS_ERR_NUMERIC: return "a law produced a non-finite value; state rolled back";
    case SENSORLESS_ERR_DEGENERATE: return "hybrid law undefined (||r|| ~ 0 or a singular tangent basis); holding position";
    case SENSORLESS_ERR_STATE: return "the state was not set up by sensorless_init or is corrupted";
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
