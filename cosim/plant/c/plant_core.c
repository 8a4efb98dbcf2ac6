/* The engine-neutral part of the plant model (model.h): modes, the parameter and input rules,
 * switch-based get/set over the generated variable lists, the FMU state and its serialized
 * form. What happens to the state (dynamics, contact, outputs) is the engine's: model.c (the
 * robot's generated CasADi model) or mujoco.c (MuJoCo), through the engine_* hooks. */
#include "model.h"

#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MODE(m) (1u << (m))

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

void plant_warning(Plant *p, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vlog(p, PLANT_WARNING, format, args);
    va_end(args);
}

static int allowed(Plant *p, unsigned modes, const char *what) {
    if (modes & MODE(p->mode)) return 1;
    plant_error(p, "%s is not allowed in %s", what, mode_name(p->mode));
    return 0;
}

double plant_quantise(double q, double resolution) {
    double counts = resolution > 0 ? q / resolution : 0;
    /* a resolution so fine that q / resolution overflows reads as an ideal sensor, not inf */
    return resolution > 0 && isfinite(counts) ? round(counts) * resolution : q;
}

/* ---- life cycle ---------------------------------------------------------------------- */

PlantStatus plant_init(Plant *p, PlantLogger log, void *log_env, const char *resources) {
    p->log = log;
    p->log_env = log_env;
    p->engine = NULL;
    plant_reset(p);
    return engine_init(p, resources);
}

void plant_free(Plant *p) { engine_free(p); }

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

int plant_check(Plant *p, const char *name, int rule, double value) {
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
    if ((causality) == PLANT_PARAMETER) ok &= plant_check(p, name, rule, p->v.member);
    PLANT_FLOAT64(CHECK)
#undef CHECK
    if (!ok || engine_start(p) != PLANT_OK) {
        p->mode = PLANT_FAILED;
        return PLANT_ERROR;
    }
    p->mode = PLANT_STEP;
    return PLANT_OK;
}

PlantStatus plant_do_step(Plant *p, double t, double h) {
    if (!allowed(p, MODE(PLANT_STEP), "doStep")) return PLANT_ERROR;
    if (!(h > 0) || !isfinite(h)) return plant_error(p, "doStep: the communication step size must be > 0, got %g s", h);
    if (!isfinite(t)) return plant_error(p, "doStep: the communication point must be finite, got %g s", t);
    if (fabs(t - p->v.time) > 1e-9 * fmax(1.0, fabs(t)))
        return plant_error(p, "doStep: the communication point %.17g s is not the FMU time %.17g s", t, p->v.time);
    return engine_step(p, t, h); /* the engine sets Error mode when the state is lost */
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
    if (p->mode == PLANT_INITIALIZATION) engine_follow_start(p);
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
    return causality != PLANT_INPUT || plant_check(p, name, rule, value);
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

/* An FMU state is everything needed to continue: the values, the mode (FMI 3.0), so a state
 * restored into an instance right after instantiation can be read and stepped, and the
 * engine's own state (+1 keeps the array non-empty for an engine with none). */
struct PlantState {
    PlantValues v;
    PlantMode mode;
    double engine[PLANT_ENGINE_STATE_SIZE + 1];
};

/* Serialized form: magic, size of PlantState, then its bytes; same build and platform only. */
static const unsigned char MAGIC[4] = {'A', '2', 'R', 'S'};
#define HEADER (sizeof MAGIC + sizeof(uint32_t))

PlantState *plant_state_new(Plant *p) {
    PlantState *state = calloc(1, sizeof *state);
    if (!state) plant_error(p, "Out of memory for an FMU state");
    return state;
}

void plant_state_free(PlantState *state) { free(state); }

PlantStatus plant_state_save(Plant *p, PlantState *state) {
    if (!state) return plant_error(p, "Getting the FMU state: the state is NULL");
    if (!allowed(p, READABLE, "Getting the FMU state")) return PLANT_ERROR;
    if (engine_save(p, state->engine) != PLANT_OK) return PLANT_ERROR;
    state->v = p->v;
    state->mode = p->mode;
    return PLANT_OK;
}

PlantStatus plant_state_restore(Plant *p, const PlantState *state) {
    PlantValues before = p->v;
    PlantMode mode = p->mode;
    if (!state) return plant_error(p, "Setting the FMU state: the state is NULL");
    if (!allowed(p, READABLE | MODE(PLANT_INSTANTIATED), "Setting the FMU state")) return PLANT_ERROR;
    p->v = state->v;
    p->mode = state->mode;
    if (engine_restore(p, state->engine) == PLANT_OK) return PLANT_OK;
    p->v = before; /* the instance is left as it was */
    p->mode = mode;
    return PLANT_ERROR;
}

size_t plant_serialized_size(void) { return HEADER + sizeof(PlantState); }

PlantStatus plant_serialize(Plant *p, const PlantState *state, unsigned char out[], size_t size) {
    uint32_t n = (uint32_t)sizeof(PlantState);
    if (!state || !out) return plant_error(p, "Serializing the FMU state: the state or the buffer is NULL");
    if (size < plant_serialized_size())
        return plant_error(p, "Serializing the FMU state needs %u bytes, got %u", (unsigned)plant_serialized_size(),
                           (unsigned)size);
    memcpy(out, MAGIC, sizeof MAGIC);
    memcpy(out + sizeof MAGIC, &n, sizeof n);
    memcpy(out + HEADER, state, sizeof(PlantState));
    return PLANT_OK;
}

PlantStatus plant_deserialize(Plant *p, const unsigned char in[], size_t size, PlantState *state) {
    uint32_t n = 0;
    PlantMode mode;
    if (!in || !state) return plant_error(p, "Deserializing the FMU state: the buffer or the state is NULL");
    if (size >= HEADER) memcpy(&n, in + sizeof MAGIC, sizeof n);
    if (size != plant_serialized_size() || memcmp(in, MAGIC, sizeof MAGIC) != 0 || n != sizeof(PlantState))
        return plant_error(p, "The serialized FMU state is not one of this FMU (%u bytes)", (unsigned)size);
    memcpy(&mode, in + HEADER + offsetof(PlantState, mode), sizeof mode);
    if ((unsigned)mode > PLANT_FAILED || !(READABLE & MODE(mode)))
        return plant_error(p, "The serialized FMU state holds mode %d, not one a state is saved in", (int)mode);
    memcpy(state, in + HEADER, sizeof(PlantState));
    /* A corrupted blob may hold a byte other than 0 or 1 where a bool is: reading that is
     * undefined behaviour, so every bool is rebuilt from its byte. */
#define FIX_BOOL(vr, name, member, causality, rule, start)                      \
    {                                                                           \
        unsigned char byte;                                                     \
        memcpy(&byte, &state->v.member, 1);                                       \
        state->v.member = byte != 0;                                              \
    }
    PLANT_BOOLEAN(FIX_BOOL)
#undef FIX_BOOL
    return PLANT_OK;
}
