/* Common model API of the plant FMU, written once under both FMI glues (fmi3.c, fmi2.c).
 *
 * A Plant holds the values of every variable (PlantValues, generated from
 * cosim/plant/variables.py into plant_variables.h), the FMI-like mode it is in and a log
 * callback. The functions check the mode and the values, log a message naming the variable
 * and the rule when something is wrong, and return PLANT_ERROR; they never abort. There is
 * no global state, so any number of instances can live in one process. */
#ifndef PLANT_MODEL_H
#define PLANT_MODEL_H

#include <stddef.h>
#include <stdint.h>

#include "plant_variables.h"

/* Causalities and validity rules used by the X-macro lists of plant_variables.h. */
enum { PLANT_INDEPENDENT, PLANT_PARAMETER, PLANT_INPUT, PLANT_OUTPUT };
enum { PLANT_RULE_NONE, PLANT_RULE_FINITE, PLANT_RULE_NONNEGATIVE, PLANT_RULE_POSITIVE };

typedef enum { PLANT_OK, PLANT_ERROR } PlantStatus;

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
} Plant;

/* Start values, mode Instantiated. */
void plant_init(Plant *p, PlantLogger log, void *log_env);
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

/* FMU state: a heap copy of the values. */
PlantValues *plant_state_new(Plant *p);
void plant_state_free(PlantValues *state);
PlantStatus plant_state_save(Plant *p, PlantValues *state);
PlantStatus plant_state_restore(Plant *p, const PlantValues *state);
size_t plant_serialized_size(void);
PlantStatus plant_serialize(Plant *p, const PlantValues *state, unsigned char out[], size_t size);
PlantStatus plant_deserialize(Plant *p, const unsigned char in[], size_t size, PlantValues *state);

#if defined(__GNUC__)
#define PLANT_PRINTF __attribute__((format(printf, 2, 3)))
#else
#define PLANT_PRINTF
#endif

/* Log through the instance's callback; plant_error returns PLANT_ERROR for `return plant_error(...)`. */
PlantStatus plant_error(Plant *p, const char *format, ...) PLANT_PRINTF;
void plant_info(Plant *p, const char *format, ...) PLANT_PRINTF;

#endif
