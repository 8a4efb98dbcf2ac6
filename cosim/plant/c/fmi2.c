/* FMI 2.0 Co-Simulation interface of the plant over the common model API (model.h).
 *
 * The FMI 2 counterpart of fmi3.c: only plumbing (instance with callbacks, status mapping,
 * fmi2Boolean <-> bool); all functions of fmi2Functions.h are exported and the Model
 * Exchange and asynchronous ones return fmi2Error with a message. fmi2Real, fmi2Integer and
 * fmi2ValueReference are double, int and unsigned int, the same types as the model API's
 * double, int32_t and uint32_t on the platforms built for (a mismatch fails to compile). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

typedef struct {
    Plant plant;
    fmi2CallbackFunctions callbacks;
    char *name; /* instance name, for the logger */
    fmi2Boolean logging_on;
    double start_time; /* s, from fmi2SetupExperiment */
} Instance;

/* Errors and warnings are always reported; other messages only with debug logging on. The
 * message is passed as an argument, never as the format, so a '%' in it cannot be misread. */
static void log_message(void *env, PlantStatus status, const char *message) {
    Instance *inst = env;
    if (!inst->callbacks.logger || (status == PLANT_OK && !inst->logging_on)) return;
    inst->callbacks.logger(inst->callbacks.componentEnvironment, inst->name,
                           status == PLANT_OK ? fmi2OK : status == PLANT_WARNING ? fmi2Warning : fmi2Error,
                           status == PLANT_OK ? "logEvents"
                                              : status == PLANT_WARNING ? "logStatusWarning" : "logStatusError",
                           "%s", message);
}

static fmi2Status to_fmi2(PlantStatus status) { return status == PLANT_OK ? fmi2OK : fmi2Error; }

#define PLANT_OF(c) (&((Instance *)(c))->plant)
#define REQUIRE_INSTANCE(c) \
    if (!(c)) return fmi2Error

static fmi2Status unsupported(fmi2Component c, const char *function) {
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_error(PLANT_OF(c), "%s is not supported by %s (Co-Simulation only)", function, PLANT_MODEL_IDENTIFIER));
}

/* ---- common functions ------------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories, (void)categories;
    REQUIRE_INSTANCE(c);
    ((Instance *)c)->logging_on = loggingOn;
    return fmi2OK;
}

/* The resources folder as a path (malloc'ed, NULL if none) from FMI 2's fmuResourceLocation
 * URI: file:///abs/path or file:/abs/path (RFC 8089), %XX escapes decoded; a plain path as is. */
static char *resource_path(const char *uri) {
    const char *s = uri;
    char *path, *out;
    unsigned byte;
    if (!uri) return NULL;
    if (strncmp(s, "file://", 7) == 0) s += 7 + (strncmp(s + 7, "localhost/", 10) == 0 ? 9 : 0);
    else if (strncmp(s, "file:", 5) == 0) s += 5;
    if (!(path = malloc(strlen(s) + 1))) return NULL;
    for (out = path; *s; s++) {
        if (s[0] == '%' && s[1] && s[2] && sscanf(s + 1, "%2x", &byte) == 1) {
            *out++ = (char)byte;
            s += 2;
        } else {
            *out++ = *s;
        }
    }
    *out = '\0';
    return path;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    const char *problem = NULL, *name = instanceName ? instanceName : PLANT_MODEL_IDENTIFIER;
    char *resources = NULL;
    (void)visible;
    if (fmuType != fmi2CoSimulation)
        problem = "fmi2Instantiate: only Co-Simulation is supported";
    else if (!fmuGUID || strcmp(fmuGUID, PLANT_INSTANTIATION_TOKEN) != 0)
        problem = "fmi2Instantiate: the GUID does not match this binary "
                  "(modelDescription.xml and " PLANT_MODEL_IDENTIFIER ".so come from different builds)";
    if (!problem && !(inst = calloc(1, sizeof *inst))) problem = "fmi2Instantiate: out of memory";
    if (!problem && !(inst->name = malloc(strlen(name) + 1))) {
        free(inst);
        problem = "fmi2Instantiate: out of memory";
    }
    if (problem) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError", "%s", problem);
        return NULL;
    }
    strcpy(inst->name, name);
    if (functions) inst->callbacks = *functions;
    inst->logging_on = loggingOn;
    resources = resource_path(fmuResourceLocation);
    if (plant_init(&inst->plant, log_message, inst, resources) != PLANT_OK) { /* logged */
        free(resources);
        fmi2FreeInstance(inst);
        return NULL;
    }
    free(resources);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    plant_free(PLANT_OF(c));
    free(((Instance *)c)->name);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    REQUIRE_INSTANCE(c);
    if (PLANT_OF(c)->mode != PLANT_INSTANTIATED)
        return to_fmi2(plant_error(PLANT_OF(c), "fmi2SetupExperiment is only allowed before initialization"));
    ((Instance *)c)->start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_enter_initialization(PLANT_OF(c), ((Instance *)c)->start_time));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_exit_initialization(PLANT_OF(c)));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_terminate(PLANT_OF(c)));
}

fmi2Status fmi2Reset(fmi2Component c) {
    REQUIRE_INSTANCE(c);
    plant_reset(PLANT_OF(c));
    ((Instance *)c)->start_time = 0;
    return fmi2OK;
}

/* ---- variables ------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_get_float64(PLANT_OF(c), vr, nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_set_float64(PLANT_OF(c), vr, nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_get_int32(PLANT_OF(c), vr, nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_set_int32(PLANT_OF(c), vr, nvr, value));
}

/* fmi2Boolean is an int: convert one value at a time. */
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    size_t i;
    bool b;
    REQUIRE_INSTANCE(c);
    for (i = 0; i < nvr; i++) {
        if (plant_get_boolean(PLANT_OF(c), &vr[i], 1, &b) != PLANT_OK) return fmi2Error;
        value[i] = b ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    size_t i;
    bool b;
    REQUIRE_INSTANCE(c);
    for (i = 0; i < nvr; i++) {
        b = value[i] != fmi2False;
        if (plant_set_boolean(PLANT_OF(c), &vr[i], 1, &b) != PLANT_OK) return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr, (void)nvr, (void)value;
    return unsupported(c, "fmi2GetString");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr, (void)nvr, (void)value;
    return unsupported(c, "fmi2SetString");
}

/* ---- FMU state ------------------------------------------------------------------------- */

/* A state allocated here is handed out only when it was filled: a failed call leaks nothing. */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    PlantState *state;
    REQUIRE_INSTANCE(c);
    if (!FMUstate) return to_fmi2(plant_error(PLANT_OF(c), "fmi2GetFMUstate: FMUstate is NULL"));
    if (!(state = *FMUstate ? *FMUstate : plant_state_new(PLANT_OF(c)))) return fmi2Error;
    if (plant_state_save(PLANT_OF(c), state) != PLANT_OK) {
        if (state != *FMUstate) plant_state_free(state);
        return fmi2Error;
    }
    *FMUstate = state;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    REQUIRE_INSTANCE(c);
    if (!FMUstate) return to_fmi2(plant_error(PLANT_OF(c), "fmi2SetFMUstate: the FMU state is NULL"));
    return to_fmi2(plant_state_restore(PLANT_OF(c), FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    REQUIRE_INSTANCE(c);
    if (!FMUstate) return to_fmi2(plant_error(PLANT_OF(c), "fmi2FreeFMUstate: FMUstate is NULL"));
    plant_state_free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    REQUIRE_INSTANCE(c);
    if (!size) return to_fmi2(plant_error(PLANT_OF(c), "fmi2SerializedFMUstateSize: size is NULL"));
    *size = plant_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_serialize(PLANT_OF(c), FMUstate, (unsigned char *)serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    PlantState *state;
    REQUIRE_INSTANCE(c);
    if (!FMUstate) return to_fmi2(plant_error(PLANT_OF(c), "fmi2DeSerializeFMUstate: FMUstate is NULL"));
    /* as fmi2GetFMUstate: a non-NULL *FMUstate is a previous state whose memory is reused */
    if (!(state = *FMUstate ? *FMUstate : plant_state_new(PLANT_OF(c)))) return fmi2Error;
    if (plant_deserialize(PLANT_OF(c), (const unsigned char *)serializedState, size, state) != PLANT_OK) {
        if (state != *FMUstate) plant_state_free(state);
        return fmi2Error;
    }
    *FMUstate = state;
    return fmi2OK;
}

/* ---- not supported: derivatives, Model Exchange, asynchronous Co-Simulation ---------------- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2EnterEventMode(fmi2Component c) { return unsupported(c, "fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)eventInfo;
    return unsupported(c, "fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return unsupported(c, "fmi2EnterContinuousTimeMode"); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return unsupported(c, "fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return unsupported(c, "fmi2SetTime");
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x, (void)nx;
    return unsupported(c, "fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives, (void)nx;
    return unsupported(c, "fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators, (void)ni;
    return unsupported(c, "fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x, (void)nx;
    return unsupported(c, "fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal, (void)nx;
    return unsupported(c, "fmi2GetNominalsOfContinuousStates");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

/* ---- Co-Simulation ---------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE_INSTANCE(c);
    return to_fmi2(plant_do_step(PLANT_OF(c), currentCommunicationPoint, communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep (doStep is synchronous)"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    return unsupported(c, "fmi2GetStatus (doStep is synchronous)");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)s, (void)value;
    return unsupported(c, "fmi2GetRealStatus (doStep is synchronous)");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    return unsupported(c, "fmi2GetIntegerStatus (doStep is synchronous)");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s, (void)value;
    return unsupported(c, "fmi2GetBooleanStatus (doStep is synchronous)");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    return unsupported(c, "fmi2GetStringStatus (doStep is synchronous)");
}
