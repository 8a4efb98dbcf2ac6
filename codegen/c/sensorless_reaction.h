/*
 * sensorless_reaction.h - what the arm does after a detected collision, for any robot.
 *
 * Included by sensorless_controller.h (after the robot header: SENSORLESS_N, casadi_real).
 * The torque laws are generated from CasADi (symbolic/reactions.py, symbolic/laws.py into
 * <name>_laws.c); this layer only sequences them. A reaction starts at the sample the
 * supervisor leaves FREE for COLLISION, i.e. when some |r_i - bias_i| crosses the collision
 * threshold: a weaker "contact" level below it (a two-level detector) must not enter
 * COLLISION and so never starts one. Strategies (q_ref the reaction's position reference,
 * q_hat the estimate, r the residual of eq. 5, CT(q_d, dq_d) the computed-torque law
 * tau = M (Kd (dq_d - dq) + Kp (q_d - q)) + c + g):
 *
 *   NONE       keep the task, only flag (COLLISION mode) - also the paper's wait before its
 *              hybrid switch (enable_hybrid = 1, then no other strategy and no release)
 *   STOP       tau = CT(q_ref, 0), q_ref := q_hat at detection: hold where the collision was
 *              felt (libfranka's stop on a collision reflex)
 *   REFLEX     tau = g(q) + K_R r (De Luca, Albu-Schaeffer, Haddadin & Hirzinger, IROS 2006:
 *              the arm yields along the contact torque), K_R dimensionless
 *   ADMITTANCE dq_ref = K_R r, q_ref(t_detect) = q_hat, tau = CT(q_ref, dq_ref) (same source:
 *              the arm moves as if pushed by the contact), K_R in rad/(N m s)
 *   RETRACT    tau = CT(P(t_detect - tau'), -dP/dt), tau' = min(t - t_detect, retract_time) (in whole
 *              samples, retract_time rounded to the nearest): the
 *              path P executed before the detection, run backwards at the speed it was run
 *              (the retraction along the executed path of Haddadin, De Luca & Albu-Schaeffer,
 *              T-RO 2017), then held at its end; P is kept in a ring of SENSORLESS_HISTORY
 *              samples of q_hat spaced by whole samples, at least retract_time /
 *              (SENSORLESS_HISTORY - 1), linearly interpolated between them and the estimate at
 *              the detection; a run younger than retract_time retracts to its start
 *
 * Release (every strategy but the paper's hybrid): once ||r - bias|| stays below
 * release_threshold for release_dwell (for RETRACT: counted from the end of the retraction),
 * the contact is over: bias := the mean of r over that dwell (latched, subtracted from r in the
 * detection test from then on, so a lingering offset does not re-trigger; the mean, not the last
 * sample, so that one encoder count's spike is not latched as an offset), the supervisor returns to FREE and detects
 * again, and the free motion targets q_d (RESUME, and always for NONE, which never left the
 * task) or q_hat at the release (HOLD; after RETRACT the retraction's end point, where the
 * arm was sent, not where the computed torque still lags).
 */
#ifndef SENSORLESS_REACTION_H
#define SENSORLESS_REACTION_H

/* Samples of the retract path kept in the state (no heap); a compile-time choice. */
#ifndef SENSORLESS_HISTORY
#define SENSORLESS_HISTORY 32
#endif

typedef enum {
    SENSORLESS_REACT_NONE = 0,
    SENSORLESS_REACT_STOP = 1,
    SENSORLESS_REACT_REFLEX = 2,
    SENSORLESS_REACT_ADMITTANCE = 3,
    SENSORLESS_REACT_RETRACT = 4
} sensorless_reaction_kind;

typedef enum { SENSORLESS_AFTER_HOLD = 0, SENSORLESS_AFTER_RESUME = 1 } sensorless_after_release;

typedef struct {
    int strategy;                        /* sensorless_reaction_kind */
    int after_release;                   /* sensorless_after_release */
    casadi_real K_R[SENSORLESS_N];       /* REFLEX: dimensionless; ADMITTANCE: rad/(N m s); >= 0 */
    casadi_real retract_time;            /* RETRACT: time run back along the path, s, > 0 */
    casadi_real release_threshold;       /* on ||r - bias||, N m, 0 < . <= threshold */
    casadi_real release_dwell;           /* time below release_threshold that ends the contact, s, >= 0 */
} sensorless_reaction_params;

typedef struct {
    casadi_real q_ref[SENSORLESS_N];     /* position reference of STOP, ADMITTANCE and HOLD, rad */
    casadi_real bias[SENSORLESS_N];      /* residual latched at the last release, N m */
    casadi_real quiet_sum[SENSORLESS_N]; /* integral of r over the current quiet time, N m s */
    casadi_real quiet;                   /* time ||r - bias|| has stayed below release_threshold, s */
    int samples;                         /* sample times since the reaction started (whole numbers, so a
                                            single- and a double-precision build sequence alike) */
    int active;                          /* 1 from the detection to the release */
    int held;                            /* 1 after a release with HOLD: FREE targets q_ref */
    int count, head, skip;               /* retract path ring: entries, next slot, samples since the last */
} sensorless_reaction_state;

/* The retract path: the last part of the run's sensorless_state, outside its rollback copy
 * (written only once a step is accepted). */
typedef struct {
    casadi_real q[SENSORLESS_HISTORY][SENSORLESS_N]; /* q_hat, rad */
} sensorless_history;

struct sensorless_params;
struct sensorless_state;
struct sensorless_output;

/* Rules of the reaction parameters, "field rule" into msg like sensorless_check_params. */
int sensorless_reaction_check(const struct sensorless_params *p, char *msg, int len);
/* State flags and indices in range (what the step branches on). */
int sensorless_reaction_valid(const struct sensorless_state *s);
/* r - bias: the residual the detection test sees. */
void sensorless_reaction_debias(const struct sensorless_state *s, casadi_real *r);
/* At the FREE -> COLLISION switch: start the scenario's strategy. */
void sensorless_reaction_start(struct sensorless_state *s);
/* In COLLISION after h seconds: 1 when the contact is released (the caller returns to FREE). */
int sensorless_reaction_release(struct sensorless_state *s, casadi_real h);
/* Nonzero when the COLLISION torque is the strategy's, not the task's. */
int sensorless_reaction_commands(const struct sensorless_state *s);
/* The strategy's command at reading q after h seconds: 0 with the reference (q_d, dq_d) that computed
 * torque is to track, 1 with tau itself (REFLEX), -1 when a law fails. The laws called here are called
 * directly, not through a function pointer, so a static stack analysis sees their own frames. */
int sensorless_reaction_command(struct sensorless_state *s, casadi_real h, const casadi_real *q, casadi_real *q_d,
                                casadi_real *dq_d, casadi_real *tau);
/* The FREE-motion target: the task's q_d, or the held position after a release with HOLD. */
const casadi_real *sensorless_reaction_target(const struct sensorless_state *s);
/* After an accepted step: record q_hat into the retract path (only RETRACT, only before a reaction). */
void sensorless_reaction_record(struct sensorless_state *s);

#endif
