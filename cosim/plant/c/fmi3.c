/* FMI 3.0 Co-Simulation interface of the plant over the common model API (model.h).
 *
 * Only the FMI plumbing lives here: the instance wraps a Plant with the environment's log
 * callback, statuses are mapped, and every function of fmi3Functions.h is exported (a master
 * may bind them all at load time); what this FMU does not support (Model Exchange, Scheduled
 * Execution, event mode, clocks, other types) returns fmi3Error with a message. */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

typedef struct {
    Plant plant;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
    fmi3Boolean logging_on;
} Instance;

/* Errors and warnings are always reported; other messages only with debug logging on. */
static void log_message(void *env, PlantStatus status, const char *message) {
    Instance *inst = env;
    if (!inst->log_message || (status == PLANT_OK && !inst->logging_on)) return;
    inst->log_message(inst->environment,
                      status == PLANT_OK ? fmi3OK : status == PLANT_WARNING ? fmi3Warning : fmi3Error,
                      status == PLANT_OK ? "logEvents"
                                         : status == PLANT_WARNING ? "logStatusWarning" : "logStatusError",
                      message);
}

static fmi3Status to_fmi3(PlantStatus status) { return status == PLANT_OK ? fmi3OK : fmi3Error; }

#define PLANT_OF(instance) (&((Instance *)(instance))->plant)
#define REQUIRE_INSTANCE(instance) \
    if (!(instance)) return fmi3Error

static fmi3Status unsupported(fmi3Instance instance, const char *function) {
    REQUIRE_INSTANCE(instance);
    return to_fmi3(plant_error(PLANT_OF(instance), "%s is not supported by %s (Co-Simulation only)", function, PLANT_MODEL_IDENTIFIER));
}

/* ---- common functions ------------------------------------------------------------------ */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    REQUIRE_INSTANCE(instance);
    ((Instance *)instance)->logging_on = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance *inst;
    const char *problem = NULL;
    (void)instanceName;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (!instantiationToken || strcmp(instantiationToken, PLANT_INSTANTIATION_TOKEN) != 0)
        problem = "fmi3InstantiateCoSimulation: the instantiationToken does not match this binary "
                  "(modelDescription.xml and " PLANT_MODEL_IDENTIFIER ".so come from different builds)";
    else if (eventModeUsed)
        problem = "fmi3InstantiateCoSimulation: event mode is not supported (the plant has no events)";
    if (problem) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", problem);
        return NULL;
    }
    inst = calloc(1, sizeof *inst);
    if (!inst) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "Out of memory");
        return NULL;
    }
    inst->environment = instanceEnvironment;
    inst->log_message = logMessage;
    inst->logging_on = loggingOn;
    if (plant_init(&inst->plant, log_message, inst, resourcePath) != PLANT_OK) { /* logged */
        plant_free(&inst->plant);
        free(inst);
        return NULL;
    }
    return inst;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "Model Exchange is not supported");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "Scheduled Execution is not supported");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    plant_free(PLANT_OF(instance));
    free(instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    REQUIRE_INSTANCE(instance);
    return to_fmi3(plant_enter_initialization(PLANT_OF(instance), startTime));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return to_fmi3(plant_exit_initialization(PLANT_OF(instance)));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return unsupported(instance, "fmi3EnterEventMode"); }

fmi3Status fmi3Terminate(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    return to_fmi3(plant_terminate(PLANT_OF(instance)));
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    REQUIRE_INSTANCE(instance);
    plant_reset(PLANT_OF(instance));
    return fmi3OK;
}

/* ---- variables ------------------------------------------------------------------------- */

/* Every variable is a scalar, so FMI 3's nValues must equal nValueReferences. */
static int scalar_counts(fmi3Instance instance, const char *function, size_t nvr, size_t n) {
    if (nvr == n) return 1;
    plant_error(PLANT_OF(instance), "%s: nValues (%u) must equal nValueReferences (%u): all variables are scalars",
                function, (unsigned)n, (unsigned)nvr);
    return 0;
}

#define ACCESSORS(Type, suffix)                                                                          \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             fmi3##Type values[], size_t nValues) {                                       \
        REQUIRE_INSTANCE(instance);                                                                      \
        if (!scalar_counts(instance, "fmi3Get" #Type, nvr, nValues)) return fmi3Error;                   \
        return to_fmi3(plant_get_##suffix(PLANT_OF(instance), vr, nvr, values));                         \
    }                                                                                                    \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             const fmi3##Type values[], size_t nValues) {                                 \
        REQUIRE_INSTANCE(instance);                                                                      \
        if (!scalar_counts(instance, "fmi3Set" #Type, nvr, nValues)) return fmi3Error;                   \
        return to_fmi3(plant_set_##suffix(PLANT_OF(instance), vr, nvr, values));                         \
    }

ACCESSORS(Float64, float64)
ACCESSORS(Int32, int32)
ACCESSORS(Boolean, boolean)

/* Types the FMU has no variable of. */
#define NO_ACCESSORS(Type)                                                                               \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             fmi3##Type values[], size_t nValues) {                                       \
        (void)vr, (void)nvr, (void)values, (void)nValues;                                                \
        return unsupported(instance, "fmi3Get" #Type);                                                   \
    }                                                                                                    \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,          \
                             const fmi3##Type values[], size_t nValues) {                                 \
        (void)vr, (void)nvr, (void)values, (void)nValues;                                                \
        return unsupported(instance, "fmi3Set" #Type);                                                   \
    }

NO_ACCESSORS(Float32)
NO_ACCESSORS(Int8)
NO_ACCESSORS(UInt8)
NO_ACCESSORS(Int16)
NO_ACCESSORS(UInt16)
NO_ACCESSORS(UInt32)
NO_ACCESSORS(Int64)
NO_ACCESSORS(UInt64)
NO_ACCESSORS(String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)vr, (void)nvr, (void)valueSizes, (void)values, (void)nValues;
    return unsupported(instance, "fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)vr, (void)nvr, (void)valueSizes, (void)values, (void)nValues;
    return unsupported(instance, "fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    return unsupported(instance, "fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    return unsupported(instance, "fmi3SetClock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies");
}

/* ---- FMU state ------------------------------------------------------------------------- */

/* A state allocated here is handed out only when it was filled: a failed call leaks nothing. */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    PlantState *state;
    REQUIRE_INSTANCE(instance);
    if (!FMUState) return to_fmi3(plant_error(PLANT_OF(instance), "fmi3GetFMUState: FMUState is NULL"));
    if (!(state = *FMUState ? *FMUState : plant_state_new(PLANT_OF(instance)))) return fmi3Error;
    if (plant_state_save(PLANT_OF(instance), state) != PLANT_OK) {
        if (state != *FMUState) plant_state_free(state);
        return fmi3Error;
    }
    *FMUState = state;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    REQUIRE_INSTANCE(instance);
    if (!FMUState) return to_fmi3(plant_error(PLANT_OF(instance), "fmi3SetFMUState: the FMU state is NULL"));
    return to_fmi3(plant_state_restore(PLANT_OF(instance), FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    REQUIRE_INSTANCE(instance);
    if (!FMUState) return to_fmi3(plant_error(PLANT_OF(instance), "fmi3FreeFMUState: FMUState is NULL"));
    plant_state_free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    REQUIRE_INSTANCE(instance);
    if (!size) return to_fmi3(plant_error(PLANT_OF(instance), "fmi3SerializedFMUStateSize: size is NULL"));
    *size = plant_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    REQUIRE_INSTANCE(instance);
    return to_fmi3(plant_serialize(PLANT_OF(instance), FMUState, serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    PlantState *state;
    REQUIRE_INSTANCE(instance);
    if (!FMUState) return to_fmi3(plant_error(PLANT_OF(instance), "fmi3DeserializeFMUState: FMUState is NULL"));
    /* FMI 3: a non-NULL *FMUState is a previously returned state whose memory is reused. */
    if (!(state = *FMUState ? *FMUState : plant_state_new(PLANT_OF(instance)))) return fmi3Error;
    if (plant_deserialize(PLANT_OF(instance), serializedState, size, state) != PLANT_OK) {
        if (state != *FMUState) plant_state_free(state);
        return fmi3Error;
    }
    *FMUState = state;
    return fmi3OK;
}

/* ---- not supported: derivatives, configuration, clocks, events, Model Exchange ------------ */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3ExitConfigurationMode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)intervals, (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)vr, (void)nvr, (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return unsupported(instance, "fmi3EvaluateDiscreteStates");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate, (void)terminateSimulation, (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged, (void)nextEventTimeDefined, (void)nextEventTime;
    return unsupported(instance, "fmi3UpdateDiscreteStates");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return unsupported(instance, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return unsupported(instance, "fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates, (void)nContinuousStates;
    return unsupported(instance, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives, (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators, (void)nEventIndicators;
    return unsupported(instance, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates, (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals, (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates");
}

/* ---- Co-Simulation ---------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterStepMode (needs event mode)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr, (void)nvr, (void)orders, (void)values, (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Plant *p;
    PlantStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE_INSTANCE(instance);
    p = PLANT_OF(instance);
    status = plant_do_step(p, currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (earlyReturn) *earlyReturn = false;
    if (lastSuccessfulTime) *lastSuccessfulTime = status == PLANT_OK ? p->v.time : currentCommunicationPoint;
    return to_fmi3(status);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition");
}
