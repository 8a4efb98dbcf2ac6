/* The plant model of one planar robot: switch-based get/set over the generated variable
 * lists, parameter checks, the right-hand side of eq. (1) with the contact torque of eq. (2),
 * fixed-step RK4, the encoder model and the contact outputs.
 *
 * All dynamics come from the robot's generated/<robot>_model.c (CasADi, parametric in theta),
 * bound by the build's plant_variables.h (PLANT_FN(f) -> <robot>_f, PLANT_N joints):
 * plant_ddq solves M ddq = tau + tau_c - c - g, contact gives tau_c = J_c^T n F per
 * obstacle, energy the total energy. Nothing of the model is retyped here. */
#include "model.h"

#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define N PLANT_N
#define NX (2 * PLANT_N) /* state x = [q, dq] */
#define MODE(m) (1u << (m))
/* At most this many RK4 substeps per doStep (~0.5 s of CPU): a huge step size, or a tiny
 * integration_step, is refused instead of hanging the master. */
#define MAX_SUBSTEPS 1e6

/* The generated functions need no integer work and at most these real work arrays; +1 keeps
 * the arrays non-empty when CasADi needs none (zero-length arrays are not C99). */
#define WORK(f) (PLANT_FN(f##_SZ_W) + 1)

static const char *mode_name(PlantMode mode) {
    switch (mode) {
    case PLANT_INSTANTIATED: return "Instantiated";
    case PLANT_INITIALIZATION: return "Initialization Mode";
    case PLANT_STEP: return "Step Mode";
    case PLANT_TERMINATED: return "Terminated";
    default: return "Error (after a failed call)";
    }
}

static void vlog(Plant *p, PlantStatus status, const char *format, va_list args) {
    char message[512];
    if (!p->log) return;
    vsnprintf(message, sizeof message, format, args);
    p->log(p->log_env, status, message);
}

PlantStatus plant_error(Plant *p, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vlog(p, PLANT_ERROR, format, args);
    va_end(args);
    return PLANT_ERROR;
}

void plant_info(Plant *p, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vlog(p, PLANT_OK, format, args);
    va_end(args);
}

static int allowed(Plant *p, unsigned modes, const char *what) {
    if (modes & MODE(p->mode)) return 1;
    plant_error(p, "%s is not allowed in %s", what, mode_name(p->mode));
    return 0;
}

/* ---- physics ------------------------------------------------------------------------- */

/* Present when it has a radius and, with t_end > 0, before t_end (judged at the start of each step
 * and at each communication point: a scenario's short-lived contact). */
static int obstacle_present(const PlantValues *v, int k) {
    return v->obstacle[k].radius > 0 && !(v->obstacle[k].t_end > 0 && v->time >= v->obstacle[k].t_end);
}

/* Contact of every link with obstacle k at (q, dq): tau_c (N m) and per link force (N), point (m). */
static void contact(const PlantValues *v, int k, const double theta[], const double q[], const double dq[],
                    double tau_c[], double force[], double x[], double y[]) {
    const double obstacle[] = PLANT_OBSTACLE(&v->obstacle[k]);
    const casadi_real *arg[PLANT_FN(contact_SZ_ARG)] = {q, dq, theta, obstacle};
    casadi_real *res[PLANT_FN(contact_SZ_RES)] = {tau_c, force, x, y, NULL};
    casadi_real w[WORK(contact)];
    /* CasADi SX functions cannot fail once their work arrays are given; the status is always 0. */
    (void)PLANT_FN(contact)(arg, res, NULL, w, 0);
}

/* dx/dt of x = [q, dq]: eq. (1) with the commanded torque plus the contact torques of eq. (2). */
static void derivatives(const PlantValues *v, const double theta[], const double x[], double dx[]) {
    double tau[N], tau_c[N];
    const casadi_real *arg[PLANT_FN(plant_ddq_SZ_ARG)] = {x, x + N, tau, theta};
    casadi_real *res[PLANT_FN(plant_ddq_SZ_RES)] = {dx + N};
    casadi_real w[WORK(plant_ddq)];
    int i, k;
    memcpy(tau, v->tau, sizeof tau);
    for (k = 0; k < PLANT_N_OBSTACLES; k++) {
        if (!obstacle_present(v, k)) continue;
        contact(v, k, theta, x, x + N, tau_c, NULL, NULL, NULL);
        for (i = 0; i < N; i++) tau[i] += tau_c[i];
    }
    (void)PLANT_FN(plant_ddq)(arg, res, NULL, w, 0);
    memcpy(dx, x + N, N * sizeof(double));
}

static void rk4(const PlantValues *v, const double theta[], double x[], double dt) {
    double k1[NX], k2[NX], k3[NX], k4[NX], xt[NX];
    int i;
    derivatives(v, theta, x, k1);
    for (i = 0; i < NX; i++) xt[i] = x[i] + 0.5 * dt * k1[i];
    derivatives(v, theta, xt, k2);
    for (i = 0; i < NX; i++) xt[i] = x[i] + 0.5 * dt * k2[i];
    derivatives(v, theta, xt, k3);
    for (i = 0; i < NX; i++) xt[i] = x[i] + dt * k3[i];
    derivatives(v, theta, xt, k4);
    for (i = 0; i < NX; i++) x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

static int finite_state(const double x[]) {
    int i;
    for (i = 0; i < NX; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* Encoder: round to the nearest multiple of the resolution (0: ideal sensor). */
static double quantise(double q, double resolution) {
    double counts = resolution > 0 ? q / resolution : 0;
    /* a resolution so fine that q / resolution overflows reads as an ideal sensor, not inf */
    return resolution > 0 && isfinite(counts) ? round(counts) * resolution : q;
}

/* Outputs from the state: encoder readings, the contact with the largest force, the energy. */
static void update_outputs(PlantValues *v) {
    const double theta[] = PLANT_THETA(v);
    const casadi_real *arg[PLANT_FN(energy_SZ_ARG)] = {v->q, v->dq, theta};
    casadi_real *res[PLANT_FN(energy_SZ_RES)] = {&v->energy};
    casadi_real w[WORK(energy)];
    double tau_c[N], force[N], x[N], y[N];
    int i, k;
    for (i = 0; i < N; i++) {
        v->q_meas[i] = quantise(v->q[i], v->encoder_resolution[i]);
        v->tau_contact[i] = 0;
    }
    v->contact.active = false;
    v->contact.link = 0;
    v->contact.force = v->contact.x = v->contact.y = v->contact.angle = 0;
    for (k = 0; k < PLANT_N_OBSTACLES; k++) {
        if (!obstacle_present(v, k)) continue;
        contact(v, k, theta, v->q, v->dq, tau_c, force, x, y);
        for (i = 0; i < N; i++) {
            v->tau_contact[i] += tau_c[i];
            if (force[i] > v->contact.force) {
                v->contact.active = true;
                v->contact.link = i + 1;
                v->contact.force = force[i];
                v->contact.x = x[i];
                v->contact.y = y[i];
                v->contact.angle = atan2(y[i] - v->obstacle[k].center_y, x[i] - v->obstacle[k].center_x);
            }
        }
    }
    (void)PLANT_FN(energy)(arg, res, NULL, w, 0);
}

/* In Initialization Mode the state follows the start parameters, so outputs can be read early. */
static void follow_start(PlantValues *v) {
    memcpy(v->q, v->q_start, sizeof v->q);
    memcpy(v->dq, v->dq_start, sizeof v->dq);
    update_outputs(v);
}

/* ---- life cycle ---------------------------------------------------------------------- */

void plant_init(Plant *p, PlantLogger log, void *log_env) {
    p->log = log;
    p->log_env = log_env;
    plant_reset(p);
}

void plant_reset(Plant *p) {
#define START(vr, name, member, causality, rule, start) p->v.member = start;
    PLANT_FLOAT64(START)
    PLANT_INT32(START)
    PLANT_BOOLEAN(START)
#undef START
    p->mode = PLANT_INSTANTIATED;
}

PlantStatus plant_enter_initialization(Plant *p, double start_time) {
    if (!allowed(p, MODE(PLANT_INSTANTIATED), "Entering Initialization Mode")) return PLANT_ERROR;
    if (!isfinite(start_time)) return plant_error(p, "The start time must be finite, got %g s", start_time);
    p->v.time = start_time;
    p->mode = PLANT_INITIALIZATION;
    return PLANT_OK;
}

static const char *rule_text(int rule) {
    switch (rule) {
    case PLANT_RULE_NONNEGATIVE: return "must be >= 0";
    case PLANT_RULE_POSITIVE: return "must be > 0";
    default: return "must be finite";
    }
}

/* 1 if value obeys rule, else log "Variable <name> <rule>, got <value>" and return 0. */
static int check(Plant *p, const char *name, int rule, double value) {
    int ok = rule == PLANT_RULE_NONE ||
             (isfinite(value) && (rule == PLANT_RULE_FINITE || (rule == PLANT_RULE_NONNEGATIVE && value >= 0) ||
                                  (rule == PLANT_RULE_POSITIVE && value > 0)));
    if (!ok) plant_error(p, "Variable %s %s, got %g", name, isfinite(value) ? rule_text(rule) : "must be finite", value);
    return ok;
}

PlantStatus plant_exit_initialization(Plant *p) {
    int ok = 1;
    if (!allowed(p, MODE(PLANT_INITIALIZATION), "Exiting Initialization Mode")) return PLANT_ERROR;
    /* Parameters are checked here, not when set: FMI lets a master set them in any order. */
#define CHECK(vr, name, member, causality, rule, start) \
    if ((causality) == PLANT_PARAMETER) ok &= check(p, name, rule, p->v.member);
    PLANT_FLOAT64(CHECK)
#undef CHECK
    if (!ok) {
        p->mode = PLANT_FAILED;
        return PLANT_ERROR;
    }
    follow_start(&p->v);
    p->mode = PLANT_STEP;
    return PLANT_OK;
}

PlantStatus plant_do_step(Plant *p, double t, double h) {
    PlantValues *v = &p->v;
    double theta[] = PLANT_THETA(v);
    double x[NX], dt = v->integration_step;
    size_t k, n;
    if (!allowed(p, MODE(PLANT_STEP), "doStep")) return PLANT_ERROR;
    if (!(h > 0) || !isfinite(h)) return plant_error(p, "doStep: the communication step size must be > 0, got %g s", h);
    if (!isfinite(t)) return plant_error(p, "doStep: the communication point must be finite, got %g s", t);
    if (!(dt > 0) || !isfinite(dt)) /* only a restored or deserialized state can bring this */
        return plant_error(p, "doStep: Variable integration_step must be > 0, got %g", dt);
    if (!(h / dt <= MAX_SUBSTEPS))
        return plant_error(p, "doStep: the communication step size %g s needs more than %.0f substeps of "
                           "integration_step %g s; take smaller steps", h, MAX_SUBSTEPS, dt);
    if (fabs(t - v->time) > 1e-9 * fmax(1.0, fabs(t)))
        return plant_error(p, "doStep: the communication point %.17g s is not the FMU time %.17g s", t, v->time);
    memcpy(x, v->q, sizeof v->q);
    memcpy(x + N, v->dq, sizeof v->dq);
    /* Whole substeps of dt and a shorter last one; the tolerance stops rounding of h / dt
     * from adding a needless tiny substep. */
    n = (size_t)ceil(h / dt * (1 - 1e-12));
    if (n < 1) n = 1;
    for (k = 0; k < n; k++) {
        rk4(v, theta, x, k + 1 < n ? dt : h - (double)(n - 1) * dt);
        if (!finite_state(x)) {
            p->mode = PLANT_FAILED;
            return plant_error(p, "doStep: the state is not finite at t = %.9g s (substep %u of %u from t = %.9g s)",
                               t + (double)(k + 1) * dt, (unsigned)(k + 1), (unsigned)n, t);
        }
    }
    memcpy(v->q, x, sizeof v->q);
    memcpy(v->dq, x + N, sizeof v->dq);
    v->time = t + h;
    update_outputs(v);
    return PLANT_OK;
}

PlantStatus plant_terminate(Plant *p) {
    if (!allowed(p, MODE(PLANT_STEP) | MODE(PLANT_INITIALIZATION), "Terminating")) return PLANT_ERROR;
    p->mode = PLANT_TERMINATED;
    return PLANT_OK;
}

/* ---- get and set ----------------------------------------------------------------------- */

#define READABLE (MODE(PLANT_INITIALIZATION) | MODE(PLANT_STEP) | MODE(PLANT_TERMINATED) | MODE(PLANT_FAILED))

static int can_get(Plant *p) {
    if (!allowed(p, READABLE, "Getting variables")) return 0;
    if (p->mode == PLANT_INITIALIZATION) follow_start(&p->v);
    return 1;
}

/* 1 if the variable may be set now; inputs are checked against their rule at once. */
static int can_set(Plant *p, const char *name, int causality, int rule, double value) {
    unsigned modes = MODE(PLANT_INSTANTIATED) | MODE(PLANT_INITIALIZATION);
    if (causality == PLANT_OUTPUT || causality == PLANT_INDEPENDENT) {
        plant_error(p, "Variable %s is %s and cannot be set", name,
                    causality == PLANT_OUTPUT ? "an output" : "the independent variable");
        return 0;
    }
    if (causality == PLANT_INPUT) modes |= MODE(PLANT_STEP);
    if (!(modes & MODE(p->mode))) {
        plant_error(p, "Variable %s %s, not in %s", name,
                    causality == PLANT_PARAMETER ? "is a fixed parameter: it can only be set before initialization ends"
                                                 : "can only be set in Instantiated, Initialization or Step Mode",
                    mode_name(p->mode));
        return 0;
    }
    return causality != PLANT_INPUT || check(p, name, rule, value);
}

static PlantStatus unknown(Plant *p, uint32_t vr, const char *type) {
    return plant_error(p, "Value reference %u is not a %s variable", (unsigned)vr, type);
}

static PlantStatus null_arrays(Plant *p) {
    return plant_error(p, "The value reference or value array is NULL with a nonzero count");
}

#define GET(vr_, name, member, causality, rule, start) \
    case vr_: values[i] = p->v.member; break;
#define SET(vr_, name, member, causality, rule, start) \
    case vr_: if (!can_set(p, name, causality, rule, (double)values[i])) return PLANT_ERROR; \
              p->v.member = values[i]; break;

/* One getter and one setter per type, expanded from the generated lists. */
#define ACCESSORS(suffix, ctype, list, type_name)                                                \
    PlantStatus plant_get_##suffix(Plant *p, const uint32_t vr[], size_t n, ctype values[]) {    \
        size_t i;                                                                                \
        if (n && (!vr || !values)) return null_arrays(p);                                        \
        if (!can_get(p)) return PLANT_ERROR;                                                     \
        for (i = 0; i < n; i++) {                                                                \
            switch (vr[i]) {                                                                     \
            list(GET)                                                                            \
            default: return unknown(p, vr[i], type_name);                                        \
            }                                                                                    \
        }                                                                                        \
        return PLANT_OK;                                                                         \
    }                                                                                            \
    PlantStatus plant_set_##suffix(Plant *p, const uint32_t vr[], size_t n, const ctype values[]) { \
        size_t i;                                                                                \
        if (n && (!vr || !values)) return null_arrays(p);                                        \
        for (i = 0; i < n; i++) {                                                                \
            switch (vr[i]) {                                                                     \
            list(SET)                                                                            \
            default: return unknown(p, vr[i], type_name);                                        \
            }                                                                                    \
        }                                                                                        \
        return PLANT_OK;                                                                         \
    }

ACCESSORS(float64, double, PLANT_FLOAT64, "Float64")
ACCESSORS(int32, int32_t, PLANT_INT32, "Int32")
ACCESSORS(boolean, bool, PLANT_BOOLEAN, "Boolean")

/* ---- FMU state ------------------------------------------------------------------------- */

/* An FMU state is everything needed to continue: the values and the mode (FMI 3.0), so a
 * state restored into an instance right after instantiation can be read and stepped. The
 * glue code holds it as a PlantValues pointer: the values are the first member. */
typedef struct {
    PlantValues v;
    PlantMode mode;
} PlantState;

#define STATE_OF(values) ((PlantState *)(void *)(values))
#define CONST_STATE_OF(values) ((const PlantState *)(const void *)(values))

/* Serialized form: magic, size of PlantState, then its bytes; same build and platform only. */
static const unsigned char MAGIC[4] = {'A', '2', 'R', 'S'};
#define HEADER (sizeof MAGIC + sizeof(uint32_t))

PlantValues *plant_state_new(Plant *p) {
    PlantState *state = malloc(sizeof *state);
    if (!state) plant_error(p, "Out of memory for an FMU state");
    return state ? &state->v : NULL;
}

void plant_state_free(PlantValues *state) { free(state ? STATE_OF(state) : NULL); }

PlantStatus plant_state_save(Plant *p, PlantValues *state) {
    if (!state) return plant_error(p, "Getting the FMU state: the state is NULL");
    if (!allowed(p, READABLE, "Getting the FMU state")) return PLANT_ERROR;
    STATE_OF(state)->v = p->v;
    STATE_OF(state)->mode = p->mode;
    return PLANT_OK;
}

PlantStatus plant_state_restore(Plant *p, const PlantValues *state) {
    if (!state) return plant_error(p, "Setting the FMU state: the state is NULL");
    if (!allowed(p, READABLE | MODE(PLANT_INSTANTIATED), "Setting the FMU state")) return PLANT_ERROR;
    p->v = CONST_STATE_OF(state)->v;
    p->mode = CONST_STATE_OF(state)->mode;
    return PLANT_OK;
}

size_t plant_serialized_size(void) { return HEADER + sizeof(PlantState); }

PlantStatus plant_serialize(Plant *p, const PlantValues *state, unsigned char out[], size_t size) {
    uint32_t n = (uint32_t)sizeof(PlantState);
    if (!state || !out) return plant_error(p, "Serializing the FMU state: the state or the buffer is NULL");
    if (size < plant_serialized_size())
        return plant_error(p, "Serializing the FMU state needs %u bytes, got %u", (unsigned)plant_serialized_size(),
                           (unsigned)size);
    memcpy(out, MAGIC, sizeof MAGIC);
    memcpy(out + sizeof MAGIC, &n, sizeof n);
    memcpy(out + HEADER, CONST_STATE_OF(state), sizeof(PlantState));
    return PLANT_OK;
}

PlantStatus plant_deserialize(Plant *p, const unsigned char in[], size_t size, PlantValues *state) {
    uint32_t n = 0;
    PlantMode mode;
    if (!in || !state) return plant_error(p, "Deserializing the FMU state: the buffer or the state is NULL");
    if (size >= HEADER) memcpy(&n, in + sizeof MAGIC, sizeof n);
    if (size != plant_serialized_size() || memcmp(in, MAGIC, sizeof MAGIC) != 0 || n != sizeof(PlantState))
        return plant_error(p, "The serialized FMU state is not one of this FMU (%u bytes)", (unsigned)size);
    memcpy(&mode, in + HEADER + offsetof(PlantState, mode), sizeof mode);
    if ((unsigned)mode > PLANT_FAILED || !(READABLE & MODE(mode)))
        return plant_error(p, "The serialized FMU state holds mode %d, not one a state is saved in", (int)mode);
    memcpy(STATE_OF(state), in + HEADER, sizeof(PlantState));
    /* A corrupted blob may hold a byte other than 0 or 1 where a bool is: reading that is
     * undefined behaviour, so every bool is rebuilt from its byte. */
#define FIX_BOOL(vr, name, member, causality, rule, start)                      \
    {                                                                           \
        unsigned char byte;                                                     \
        memcpy(&byte, &state->member, 1);                                       \
        state->member = byte != 0;                                              \
    }
    PLANT_BOOLEAN(FIX_BOOL)
#undef FIX_BOOL
    return PLANT_OK;
}
