/*
 * sensorless_reaction.c - the reactions to a detected collision, sequencing generated laws.
 * See sensorless_reaction.h for the strategies and their sources. C99, no heap, no globals.
 */
#include "sensorless_controller.h"

#include <math.h>
#include <string.h>

#include SENSORLESS_LAWS_HEADER

#define N SENSORLESS_N
#define R(x) ((casadi_real)(x))

static int reaction_fail(char *msg, int len, const char *text) {
    int k = 0;
    if (msg && len > 0) {
        while (*text && k < len - 1) msg[k++] = *text++;
        msg[k] = '\0';
    }
    return 1;
}

int sensorless_reaction_check(const sensorless_params *p, char *msg, int len) {
    const sensorless_reaction_params *rp = &p->reaction;
    casadi_real lowest = p->threshold[0]; /* the lowest collision threshold theta_0,i */
    int i;
    for (i = 1; i < N; i++)
        if (p->threshold[i] < lowest) lowest = p->threshold[i];
    if (rp->strategy < SENSORLESS_REACT_NONE || rp->strategy > SENSORLESS_REACT_RETRACT)
        return reaction_fail(msg, len, "reaction.strategy must be 0 (none) to 4 (retract)");
    if (p->enable_hybrid && rp->strategy != SENSORLESS_REACT_NONE)
        return reaction_fail(msg, len, "reaction.strategy must be 0 (none) with enable_hybrid (the paper's reaction)");
    if (rp->after_release != SENSORLESS_AFTER_HOLD && rp->after_release != SENSORLESS_AFTER_RESUME)
        return reaction_fail(msg, len, "reaction.after_release must be 0 (hold) or 1 (resume)");
    for (i = 0; i < N; i++)
        if (!(rp->K_R[i] >= R(0)) || !isfinite(rp->K_R[i]))
            return reaction_fail(msg, len, "reaction.K_R must be >= 0 and finite");
    if (rp->strategy == SENSORLESS_REACT_RETRACT && (!(rp->retract_time > R(0)) || !isfinite(rp->retract_time)))
        return reaction_fail(msg, len, "reaction.retract_time must be > 0 and finite");
    if (!(rp->release_threshold > R(0)) || !(rp->release_threshold <= lowest))
        return reaction_fail(msg, len, "reaction.release_threshold must be > 0 and <= the lowest threshold");
    if (!(rp->release_dwell >= R(0)) || !isfinite(rp->release_dwell))
        return reaction_fail(msg, len, "reaction.release_dwell must be >= 0 and finite");
    return 0;
}

/* retract_time in whole samples (at least one). */
static int retract_samples(const sensorless_params *p) {
    int m = (int)(p->reaction.retract_time / p->Ts + R(0.5));
    return m > 0 ? m : 1;
}

/* Samples between two entries of the retract path: the ring spans retract_time. */
static int stride(const sensorless_params *p) {
    int m = retract_samples(p);
    return (m + SENSORLESS_HISTORY - 2) / (SENSORLESS_HISTORY - 1);
}

int sensorless_reaction_valid(const sensorless_state *s) {
    const sensorless_reaction_state *rs = &s->reaction;
    int strategy = s->p.reaction.strategy;
    if (strategy < SENSORLESS_REACT_NONE || strategy > SENSORLESS_REACT_RETRACT) return 0;
    if ((rs->active != 0 && rs->active != 1) || (rs->held != 0 && rs->held != 1)) return 0;
    if (rs->count < 0 || rs->count > SENSORLESS_HISTORY || rs->head < 0 || rs->head >= SENSORLESS_HISTORY ||
        rs->skip < 0 || rs->samples < 0)
        return 0;
    {
        int i;
        for (i = 0; i < N; i++)
            if (!isfinite(rs->q_ref[i]) || !isfinite(rs->bias[i]) || !isfinite(rs->quiet_sum[i])) return 0;
    }
    return isfinite(rs->quiet);
}

void sensorless_reaction_debias(const sensorless_state *s, casadi_real *r) {
    int i;
    for (i = 0; i < N; i++) r[i] = s->r[i] - s->reaction.bias[i];
}

void sensorless_reaction_start(sensorless_state *s) {
    sensorless_reaction_state *rs = &s->reaction;
    if (s->p.enable_hybrid) return;
    rs->active = 1;
    rs->held = 0;
    rs->quiet = R(0);
    rs->samples = 0;
    memset(rs->quiet_sum, 0, sizeof rs->quiet_sum);
    memcpy(rs->q_ref, s->q_hat, sizeof rs->q_ref);
}

static casadi_real debiased_norm2(const sensorless_state *s) {
    casadi_real r[N], acc = R(0);
    int i;
    sensorless_reaction_debias(s, r);
    for (i = 0; i < N; i++) acc += r[i] * r[i];
    return acc;
}

int sensorless_reaction_commands(const sensorless_state *s) {
    return s->reaction.active && s->p.reaction.strategy != SENSORLESS_REACT_NONE;
}

const casadi_real *sensorless_reaction_target(const sensorless_state *s) {
    return s->reaction.held ? s->reaction.q_ref : s->p.q_d;
}

/* Entry k back from the newest of the retract path (k < count). */
static const casadi_real *path_entry(const sensorless_state *s, int k) {
    int slot = (s->reaction.head - 1 - k) % SENSORLESS_HISTORY;
    return s->history.q[slot < 0 ? slot + SENSORLESS_HISTORY : slot];
}

/* q_d = a + w (b - a) and, while moving, dq_d = (b - a) / span. */
static void between(const casadi_real *a, const casadi_real *b, casadi_real w, casadi_real span, int moving,
                    casadi_real *q_d, casadi_real *dq_d) {
    int i;
    for (i = 0; i < N; i++) {
        q_d[i] = a[i] + w * (b[i] - a[i]);
        dq_d[i] = moving ? (b[i] - a[i]) / span : R(0);
    }
}

/* The reversed path tau' = min(samples, retract samples) sample times after the detection, and its
 * velocity. The path runs from q_ref (q_hat at the detection) to the newest entry, lag = skip + 1
 * samples older (the samples since it was recorded), then back through the ring one stride of
 * samples per entry. Segments are chosen in whole samples: alike in every precision. */
static void retract_reference(const sensorless_state *s, casadi_real *q_d, casadi_real *dq_d) {
    const sensorless_reaction_state *rs = &s->reaction;
    int every = stride(&s->p), lag = rs->skip + 1, end = retract_samples(&s->p);
    int moving = rs->samples < end, back = moving ? rs->samples : end, k = (back - lag) / every;
    casadi_real period = R(every) * s->p.Ts;
    if (rs->count == 0) {
        between(rs->q_ref, rs->q_ref, R(0), period, 0, q_d, dq_d);
    } else if (back < lag) {
        between(rs->q_ref, path_entry(s, 0), R(back) / R(lag), R(lag) * s->p.Ts, moving, q_d, dq_d);
    } else if (k + 1 >= rs->count) {
        between(path_entry(s, rs->count - 1), path_entry(s, rs->count - 1), R(0), period, 0, q_d, dq_d);
    } else {
        between(path_entry(s, k), path_entry(s, k + 1), R((back - lag) % every) / R(every), period, moving, q_d,
                dq_d);
    }
}

int sensorless_reaction_release(sensorless_state *s, casadi_real h) {
    const sensorless_reaction_params *rp = &s->p.reaction;
    sensorless_reaction_state *rs = &s->reaction;
    int i;
    if (!rs->active) return 0;
    rs->samples += (int)(h / s->p.Ts + R(0.5));
    if (rp->strategy == SENSORLESS_REACT_RETRACT && rs->samples < retract_samples(&s->p)) return 0;
    if (debiased_norm2(s) < rp->release_threshold * rp->release_threshold) {
        rs->quiet += h;
        for (i = 0; i < N; i++) rs->quiet_sum[i] += h * s->r[i];
    } else {
        rs->quiet = R(0);
        memset(rs->quiet_sum, 0, sizeof rs->quiet_sum);
    }
    if (rs->quiet < rp->release_dwell - R(0.5) * s->p.Ts) return 0;
    for (i = 0; i < N; i++) rs->bias[i] = rs->quiet > R(0) ? rs->quiet_sum[i] / rs->quiet : s->r[i];
    rs->active = 0;
    rs->held = rp->strategy != SENSORLESS_REACT_NONE && rp->after_release == SENSORLESS_AFTER_HOLD;
    if (rp->strategy == SENSORLESS_REACT_RETRACT) { /* hold where the retraction was sent, not where it lags */
        casadi_real dq_d[N];
        retract_reference(s, rs->q_ref, dq_d);
    } else {
        memcpy(rs->q_ref, s->q_hat, sizeof rs->q_ref);
    }
    return 1;
}

/* Call generated law fn with work arrays of its own size (a direct call). */
#define CALL_LAW(fn, arg, res)                                                                                       \
    do {                                                                                                             \
        casadi_int iw_[SENSORLESS_LAW(fn##_SZ_IW) > 0 ? SENSORLESS_LAW(fn##_SZ_IW) : 1];                            \
        casadi_real w_[SENSORLESS_LAW(fn##_SZ_W) > 0 ? SENSORLESS_LAW(fn##_SZ_W) : 1];                              \
        if (SENSORLESS_LAW(fn)(arg, res, iw_, w_, 0)) return -1;                                                    \
    } while (0)

int sensorless_reaction_command(sensorless_state *s, casadi_real h, const casadi_real *q, casadi_real *q_d,
                                casadi_real *dq_d, casadi_real *tau) {
    sensorless_reaction_state *rs = &s->reaction;
    const casadi_real *K_R = s->p.reaction.K_R;
    switch (s->p.reaction.strategy) {
    case SENSORLESS_REACT_REFLEX: { /* tau = g(q) + K_R r */
        const casadi_real *arg[4] = {q, s->r, K_R, s->p.theta};
        casadi_real *res[1] = {tau};
        CALL_LAW(reflex_torque, arg, res);
        return 1;
    }
    case SENSORLESS_REACT_ADMITTANCE: { /* q_ref += h K_R r, tracked with dq_ref = K_R r */
        const casadi_real *arg[4] = {rs->q_ref, s->r, K_R, &h};
        casadi_real *res[2] = {q_d, dq_d};
        CALL_LAW(admittance_reference, arg, res);
        memcpy(rs->q_ref, q_d, N * sizeof *q_d);
        return 0;
    }
    case SENSORLESS_REACT_RETRACT: retract_reference(s, q_d, dq_d); return 0;
    default: /* STOP: the estimate at the detection, at rest */
        memcpy(q_d, rs->q_ref, N * sizeof *q_d);
        memset(dq_d, 0, N * sizeof *dq_d);
        return 0;
    }
}

void sensorless_reaction_record(sensorless_state *s) {
    sensorless_reaction_state *rs = &s->reaction;
    if (s->p.reaction.strategy != SENSORLESS_REACT_RETRACT || rs->active) return;
    if (rs->count > 0 && ++rs->skip < stride(&s->p)) return;
    rs->skip = 0;
    memcpy(s->history.q[rs->head], s->q_hat, sizeof s->history.q[rs->head]);
    rs->head = (rs->head + 1) % SENSORLESS_HISTORY;
    if (rs->count < SENSORLESS_HISTORY) rs->count++;
}
