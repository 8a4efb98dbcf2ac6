/* Common model API of the plant FMUs, written once under both FMI glues (fmi3.c, fmi2.c) and
 * for both engines.
 *
 * A Plant holds the values of every variable (PlantValues, generated from the engine's
 * variable table into plant_variables.h), the FMI-like mode it is in, a log callback and the
 * engine's own data. plant_core.c implements this API once (modes, parameter rules, get/set,
 * FMU state); each engine implements the engine_* hooks below: model.c over the robot's
 * generated CasADi model, mujoco.c over MuJoCo. The functions check the mode and the values,
 * log a message naming the variable and the rule when something is wrong, and return
 * PLANT_ERROR; they never abort. There is no global state, so any number of instances can
 * live in one process. */
#ifndef PLANT_MODEL_H
#define PLANT_MODEL_H

#include <stddef.h>
#include <stdint.h>

#include "plant_variables.h"

/* Causalities and validity rules used by the X-macro lists of plant_variables.h. */
enum { PLANT_INDEPENDENT, PLANT_PARAMETER, PLANT_INPUT, PLANT_OUTPUT };
enum { PLANT_RULE_NONE, PLANT_RULE_FINITE, PLANT_RULE_NONNEGATIVE, PLANT_RULE_POSITIVE };

/* PLANT_WARNING is a log status only (a call that logs a warning succeeds with PLANT_OK). */
typedef enum { PLANT_OK, PLANT_ERROR, PLANT_WARNING } PlantStatus;

typedef enum {
    PLANT_INSTANTIATED,
    PLANT_INITIALIZATION,
    PLANT_STEP,
    PLANT_TERMINATED,
    PLANT_FAILED /* after a failed initialisation or step: only get, reset and free are allowed */
} PlantMode;

typedef void (*PlantLogger)(void *env, PlantStatus status, const char *message);

typedef struct {
    PlantValues v;
    PlantMode mode;
    PlantLogger log;
    void *log_env;
    void *engine; /* the engine's data (NULL for the generated model) */
} Plant;

/* An FMU state: the values, the mode and the engine's state (opaque to the glue). */
typedef struct PlantState PlantState;

/* Start values, mode Instantiated; resources is the FMU's resources folder (a path, may be
 * NULL for an engine that reads none). PLANT_ERROR (logged) if the engine cannot start. */
PlantStatus plant_init(Plant *p, PlantLogger log, void *log_env, const char *resources);
void plant_free(Plant *p);
void plant_reset(Plant *p);

PlantStatus plant_enter_initialization(Plant *p, double start_time);
/* Checks every parameter against its rule; on success the outputs hold the initial state. */
PlantStatus plant_exit_initialization(Plant *p);
/* RK4 from t to t + h (s) in substeps of integration_step, the last one shorter if needed. */
PlantStatus plant_do_step(Plant *p, double t, double h);
PlantStatus plant_terminate(Plant *p);

PlantStatus plant_get_float64(Plant *p, const uint32_t vr[], size_t n, double values[]);
PlantStatus plant_set_float64(Plant *p, const uint32_t vr[], size_t n, const double values[]);
PlantStatus plant_get_int32(Plant *p, const uint32_t vr[], size_t n, int32_t values[]);
PlantStatus plant_set_int32(Plant *p, const uint32_t vr[], size_t n, const int32_t values[]);
PlantStatus plant_get_boolean(Plant *p, const uint32_t vr[], size_t n, bool values[]);
PlantStatus plant_set_boolean(Plant *p, const uint32_t vr[], size_t n, const bool values[]);

/* FMU state: a heap copy of the values, the mode and the engine's state. */
PlantState *plant_state_new(Plant *p);
void plant_state_free(PlantState *state);
PlantStatus plant_state_save(Plant *p, PlantState *state);
PlantStatus plant_state_restore(Plant *p, const PlantState *state);
size_t plant_serialized_size(void);
PlantStatus plant_serialize(Plant *p, const PlantState *state, unsigned char out[], size_t size);
PlantStatus plant_deserialize(Plant *p, const unsigned char in[], size_t size, PlantState *state);

#if defined(__GNUC__)
#define PLANT_PRINTF __attribute__((format(printf, 2, 3)))
#else
#define PLANT_PRINTF
#endif

/* Log through the instance's callback; plant_error returns PLANT_ERROR for `return plant_error(...)`. */
PlantStatus plant_error(Plant *p, const char *format, ...) PLANT_PRINTF;
void plant_info(Plant *p, const char *format, ...) PLANT_PRINTF;
void plant_warning(Plant *p, const char *format, ...) PLANT_PRINTF;

/* 1 if value obeys rule (PLANT_RULE_*), else log "Variable <name> <rule>, got <value>" and return 0. */
int plant_check(Plant *p, const char *name, int rule, double value);
/* Encoder: q rounded to the nearest multiple of resolution (rad; 0: ideal sensor). */
double plant_quantise(double q, double resolution);

/* ---- engine hooks: one implementation per engine, called by plant_core.c only --------- */

/* At instantiation: the engine's data in p->engine (resources: see plant_init). */
PlantStatus engine_init(Plant *p, const char *resources);
void engine_free(Plant *p);
/* When initialization ends, after every parameter passed its rule: engine-specific checks,
 * the state from q_start and dq_start, the outputs. */
PlantStatus engine_start(Plant *p);
/* In Initialization Mode: the outputs follow the start parameters (for an early get). */
void engine_follow_start(Plant *p);
/* Advance from t to t + h (s; the core checked mode, t and h > 0); sets p->v.time and the outputs. */
PlantStatus engine_step(Plant *p, double t, double h);
/* The engine's part of an FMU state: PLANT_ENGINE_STATE_SIZE doubles (plant_variables.h). */
PlantStatus engine_save(Plant *p, double state[]);
PlantStatus engine_restore(Plant *p, const double state[]);

#endif
