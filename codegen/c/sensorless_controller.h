/*
 * sensorless_controller.h - collision detection and hybrid force/motion control (De Luca &
 * Mattone) for any robot of codegen/robots, one call per sample, no heap, no globals.
 *
 * The robot is chosen at compile time: build with -DSENSORLESS_ROBOT_HEADER='"<name>_robot.h"'
 * (generated/<name>_robot.h), which gives the joint count SENSORLESS_N, the sizes, and
 * SENSORLESS_LAW(fn) -> <name>_fn. Nothing here names a robot or a joint count.
 * The dynamics and every law come from CasADi (generated/<name>_laws.c); this layer holds
 * the state, the velocity estimator choice and the supervisor of the paper's Sect. V:
 *
 *   FREE      computed torque to q_d; residual r of eq. (5) watched
 *   COLLISION some |r_i| > theta_i (collision level): still computed torque; wait until ||dq_est|| stays
 *             below v_threshold for dwell seconds (quasi-static contact)
 *   HYBRID    eqs. (11)-(17): f = ||r|| regulated to f_d, s tracks s_d(t)
 *
 * With enable_hybrid = 0, COLLISION runs the reaction of params.reaction instead (stop, reflex,
 * admittance, retract, or none: keep the task) until the contact is released, then FREE again
 * (sensorless_reaction.h).
 *
 * Inputs per sample: time and encoder readings only (no velocity, acceleration or force).
 * All state lives in a caller-owned sensorless_state; several instances may coexist.
 *
 * Bad samples: after any error the caller holds the last torque and calls again at the next
 * sample time. A rejected or missed sample does not end the controller: the next call may come
 * up to max_missed + 1 sample times after the last accepted one, and the estimator, the residual
 * of eq. (5) and the hybrid integrals then advance over the whole elapsed time h = m Ts (m the
 * whole number of samples elapsed), with the torque held over the gap, as the plant saw it.
 * A longer gap is ERR_TIME: the estimate is then too old to trust; sensorless_init restarts.
 * Units: SI throughout (rad, rad/s, N m, s).
 */
#ifndef SENSORLESS_CONTROLLER_H
#define SENSORLESS_CONTROLLER_H

#ifndef SENSORLESS_ROBOT_HEADER
#error "build with -DSENSORLESS_ROBOT_HEADER='\"<name>_robot.h\"' (generated/<name>_robot.h names the robot)"
#endif
#include SENSORLESS_ROBOT_HEADER

#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int int
#endif

#include "sensorless_reaction.h"

/* Exported from a shared library built with -fvisibility=hidden -DSENSORLESS_EXPORT. */
#if defined(SENSORLESS_EXPORT) && defined(__GNUC__)
#define SENSORLESS_API __attribute__((visibility("default")))
#else
#define SENSORLESS_API
#endif

#ifdef __cplusplus
extern "C" {
#endif

typedef enum {
    SENSORLESS_OK = 0,
    SENSORLESS_ERR_NULL = 1,           /* a pointer argument is NULL */
    SENSORLESS_ERR_PARAM = 2,          /* a parameter breaks its rule (see sensorless_check_params) */
    SENSORLESS_ERR_INPUT = 3,          /* q_meas or t is NaN or infinite, some |q_meas| > 1e6 rad,
                                          |t| * epsilon > Ts/4 (t too large to resolve one sample), or
                                          some |q_meas - q_last| > v_max h (a jump from the last
                                          accepted reading no joint can make in the elapsed time h:
                                          an encoder glitch) */
    SENSORLESS_ERR_TIME = 4,           /* t - t_prev is below Ts/2 (a repeated or backward clock) or
                                          above (max_missed + 1.5) Ts (too many missed samples) */
    SENSORLESS_ERR_NUMERIC = 5,        /* a law produced a non-finite value; state rolled back */
    SENSORLESS_ERR_DEGENERATE = 6,     /* hybrid law undefined (||r|| ~ 0, or r_hat on the one direction where
                                          the tangent basis of eq. (12) is singular, n > 2): safe hold torque */
    SENSORLESS_ERR_STATE = 7           /* the state was not written by sensorless_init or is corrupted:
                                          marker, mode, flags, the parameters the step branches on
                                          (Ts, v_max, estimator, contact_model, max_missed) or a
                                          non-finite real; nothing is computed */
} sensorless_status;

typedef enum { SENSORLESS_FREE = 0, SENSORLESS_COLLISION = 1, SENSORLESS_HYBRID = 2 } sensorless_mode;

typedef enum {
    SENSORLESS_VEL_OBSERVER = 0,   /* model-based observer, poles at -observer_omega (default) */
    SENSORLESS_VEL_DIFFERENCE = 1, /* backward difference of encoder readings (the paper's) */
    SENSORLESS_VEL_FILTERED = 2    /* backward difference through a 1st-order low-pass at observer_omega */
} sensorless_velocity;

typedef struct sensorless_params {
    casadi_real theta[SENSORLESS_THETA_SIZE]; /* controller's robot model (layout: <name>_sizes.h) */
    casadi_real Ts;                      /* sample time, s */
    casadi_real K[SENSORLESS_N];         /* residual gains of eq. (5), 1/s */
    casadi_real threshold[SENSORLESS_N]; /* per-joint collision threshold theta_0,i on |r_i|, N m */
    casadi_real q_d[SENSORLESS_N];       /* free-motion target, rad */
    casadi_real Kp[SENSORLESS_N];        /* computed-torque stiffness, 1/s^2 */
    casadi_real Kd[SENSORLESS_N];        /* computed-torque damping, 1/s */
    casadi_real v_threshold;             /* quasi-static test on ||dq_est||, rad/s */
    casadi_real dwell;                   /* time below v_threshold before switching, s */
    casadi_real f_d;                     /* desired ||tau_c||, N m */
    casadi_real s_amplitude;             /* s_d(t) = s_amplitude sin(2 pi s_frequency (t - t_switch)), rad/s */
    casadi_real s_frequency;             /* Hz */
    casadi_real gains[4];                /* K_Ps, K_Is, K_Pf, K_If of eq. (17) */
    casadi_real observer_omega;          /* estimator bandwidth, rad/s */
    casadi_real v_max;                   /* joint speed no reading can imply: |q_meas - q_last| > v_max h
                                            is a glitch (ERR_INPUT), rad/s */
    int estimator;                       /* sensorless_velocity */
    int contact_model;                   /* 0: internal contact on a smooth obstacle, 1: at the link tip,
                                            2: at contact_point (robots with SENSORLESS_HAS_IDENTIFY_POINT) */
    int enable_hybrid;                   /* 0: stay in computed torque after a detection */
    int max_missed;                      /* missed or rejected samples in a row that are bridged, >= 0;
                                            K (max_missed + 1) Ts < 2 keeps eq. (5) stable over the gap */
#if SENSORLESS_HAS_IDENTIFY_POINT
    casadi_real contact_point[SENSORLESS_CONTACT_POINT_SIZE]; /* contact_model 2: link k's assumed contact
                                            point at [3(k-1), 3k), m, in link k's frame */
#endif
    sensorless_reaction_params reaction; /* what follows a detection (sensorless_reaction.h) */
    /* Robust detection (sensorless_detection.c): the model's joint friction enters the observer and
     * eq. (5) as a known torque, and the threshold may grow with the motion. */
    casadi_real friction[SENSORLESS_FRICTION_SIZE]; /* [b_i N m s/rad, c_i N m, v_s rad/s]; v_s = 0: none */
    casadi_real threshold_velocity[SENSORLESS_N]; /* a_i of theta_i = theta_0,i + a_i|v_i| + b_i|tau_i - g_i|, >= 0 */
    casadi_real threshold_torque[SENSORLESS_N];   /* b_i, dimensionless, >= 0 */
    casadi_real threshold_stick[SENSORLESS_N];    /* D_i of the term D_i max(0, 1 - |v_i|/v_w,i) near standstill, N m, >= 0 */
    casadi_real threshold_stick_velocity[SENSORLESS_N]; /* v_w,i, rad/s, > 0 */
    casadi_real contact_fraction;        /* contact flag above contact_fraction * theta_i(t), in [0, 1]; 0: no flag */
    int threshold_mode;                  /* 0: fixed theta_0,i; 1: dynamic theta_i(t) */
} sensorless_params;

/* What a step changes comes first, up to p: the step's rollback copy is that part alone (p is constant
 * after sensorless_init, the retract path is written only once a step is accepted). */
typedef struct sensorless_state {
    casadi_real q_hat[SENSORLESS_N];    /* estimator position state, rad */
    casadi_real v_hat[SENSORLESS_N];    /* estimated joint velocity, rad/s */
    casadi_real integral[SENSORLESS_N]; /* int(alpha - tau - r) dt + p(0) offset of eq. (5) */
    casadi_real r[SENSORLESS_N];        /* residual, N m */
    casadi_real tau[SENSORLESS_N];      /* torque commanded at the last sample, N m */
    casadi_real xi[SENSORLESS_N];       /* integrals of s_d - s and f_d - f, eq. (17) */
    casadi_real q_last[SENSORLESS_N];   /* last accepted encoder reading, rad */
    double t_prev, t_detect, t_switch;  /* s; double in every precision build (see sensorless_step) */
    casadi_real quiet_time;             /* s */
    int mode, detected_link, started;
    int marker;                         /* a fixed value written by sensorless_init: a state it did not
                                           write is refused (ERR_STATE) */
    sensorless_reaction_state reaction;
    sensorless_params p;                /* outside the rollback copy, as is the history */
    int friction_on;                    /* some b_i or c_i of p.friction is > 0: the friction law acts;
                                           decided once by sensorless_init (0 or 1) */
    sensorless_history history;
} sensorless_state;

typedef struct sensorless_output {
    casadi_real tau[SENSORLESS_N];      /* commanded torque, N m */
    casadi_real r[SENSORLESS_N];        /* residual, N m */
    casadi_real dq_est[SENSORLESS_N];   /* estimated joint velocity, rad/s */
    casadi_real s[SENSORLESS_N];        /* s = T^# dq_est (first n-1 used; 0 outside HYBRID), rad/s */
    casadi_real s_d[SENSORLESS_N];      /* desired s, rad/s */
    casadi_real f;                      /* ||r||, N m */
    casadi_real f_d;                    /* desired f (0 outside HYBRID), N m */
    casadi_real estimate[SENSORLESS_IDENT_SIZE]; /* link, distance m, F_n N, F_t N, moment N m, identifiable */
    casadi_real threshold[SENSORLESS_N]; /* collision threshold theta_i(t) of this sample, N m */
    int mode;                           /* sensorless_mode */
    int detected_link;                  /* eq. (8) at detection time, 0 before */
    int contact;                        /* 1 while some |r_i| > contact_fraction theta_i(t): the contact level;
                                           a collision (mode COLLISION) needs |r_i| > theta_i(t) */
} sensorless_output;

/* Check every parameter; on failure write "field: rule" into msg (may be NULL). */
SENSORLESS_API sensorless_status sensorless_check_params(const sensorless_params *p, char *msg, int msg_len);
/* Validate p and reset s; the first sensorless_step then starts the estimator at q_meas.
 * A state not written here (zeroed, random bytes) is refused by sensorless_step (ERR_STATE). */
SENSORLESS_API sensorless_status sensorless_init(sensorless_state *s, const sensorless_params *p, char *msg, int msg_len);
/* One sample at time t (s) with encoder readings q_meas (rad). t is a double also in a
 * single-precision build: one 1 ms sample stays resolvable for ~1e12 s of run time. On any
 * error the state is left as it was before the call, except SENSORLESS_ERR_DEGENERATE; the
 * next call at a later sample time (within max_missed + 1 samples) with a plausible reading
 * then succeeds. */
SENSORLESS_API sensorless_status sensorless_step(sensorless_state *s, double t, const casadi_real *q_meas,
                                  sensorless_output *out);
SENSORLESS_API const char *sensorless_status_text(sensorless_status status);
/* sizeof of the three structs, so bindings can check their layout. */
SENSORLESS_API int sensorless_struct_sizes(int sizes[3]);

#ifdef __cplusplus
}
#endif
#endif
