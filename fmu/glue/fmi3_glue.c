/* The FMI 3.0 glue: Co-Simulation on the shared instance (instance.c) and the
 * model contract (model.h), so a model's one model.c builds both its FMI 2.0
 * FMU (fmi2_glue.c) and its FMI 3.0 FMU.
 *
 * Supported: Float64, Int32 and Boolean scalars, FMU state get/set, and
 * fmi3DoStep without Event Mode, early return or intermediate updates (the
 * model has no events, so a step always reaches its end).  Model Exchange and
 * Scheduled Execution are not offered.  Every other function exists, since
 * importers such as fmpy bind them all, and logs and returns fmi3Error.
 */
#include "fmi3Functions.h"
#include "instance.h"

const char *const STATE_NAMES[7] = {"Instantiated", "InitializationMode", "EventMode",
                                    "ContinuousTimeMode", "StepMode", "Terminated", "Error"};

/* ----------------------------------------- the states each function is allowed in */

#define ANY_STATE (ANY_STATE_BUT_ERROR | STATE_ERROR)
#define SETTABLE (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_STEP_COMPLETE)

#define MASK_fmi3SetDebugLogging ANY_STATE_BUT_ERROR
#define MASK_fmi3EnterInitializationMode STATE_INSTANTIATED
#define MASK_fmi3ExitInitializationMode STATE_INITIALIZATION
#define MASK_fmi3Terminate (STATE_STEP_COMPLETE | STATE_ERROR) /* Error: see terminate() */
#define MASK_fmi3Reset ANY_STATE
#define MASK_fmi3GetFloat64 ANY_STATE_BUT_ERROR
#define MASK_fmi3GetInt32 ANY_STATE_BUT_ERROR
#define MASK_fmi3GetBoolean ANY_STATE_BUT_ERROR
#define MASK_fmi3SetFloat64 SETTABLE
#define MASK_fmi3SetInt32 SETTABLE
#define MASK_fmi3SetBoolean SETTABLE
#define MASK_fmi3GetFMUState ANY_STATE_BUT_ERROR
#define MASK_fmi3SetFMUState ANY_STATE_BUT_ERROR
#define MASK_fmi3FreeFMUState ANY_STATE
#define MASK_fmi3DoStep STATE_STEP_COMPLETE /* every instance is Co-Simulation */
/* the types the model has no variables of: an empty access succeeds where any would */
#define MASK_NO_VARIABLES ANY_STATE_BUT_ERROR

/* Opens every function with a state: comp, checked against the function's mask. */
#define BEGIN_WITH(function, mask)                                                             \
    ModelInstance *comp = (ModelInstance *)instance;                                           \
    if (call_refused(comp, function, mask)) return fmi3Error
#define BEGIN(function) BEGIN_WITH(#function, MASK_##function)

/* ------------------------------------------- inquire, instantiate, free */

static void log_message(const ModelInstance *comp, Status status, const char *category,
                        const char *message) {
    ((fmi3LogMessageCallback)comp->logger)(comp->logger_environment, (fmi3Status)status,
                                           category, message);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath, (void)visible, (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables, (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate; /* a step never stops inside, so there is nothing to update */
    if (eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: " MODEL_IDENTIFIER " has no Event Mode "
                       "(hasEventMode=\"false\"); instantiate with eventModeUsed = false.");
        return NULL;
    }
    return instance_new("fmi3InstantiateCoSimulation", instanceName, instantiationToken,
                        CO_SIMULATION, loggingOn, log_message, (void (*)(void))logMessage,
                        instanceEnvironment);
}

/* Model Exchange and Scheduled Execution: refused with the reason. */
static fmi3Instance co_simulation_only(const char *message, fmi3InstanceEnvironment env,
                                       fmi3LogMessageCallback logMessage) {
    if (logMessage) logMessage(env, fmi3Error, "logStatusError", message);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible,
        (void)loggingOn;
    return co_simulation_only("fmi3InstantiateModelExchange: the FMI 3.0 " MODEL_IDENTIFIER
                              " offers Co-Simulation only (its FMI 2.0 build offers Model "
                              "Exchange).", instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible,
        (void)loggingOn, (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    return co_simulation_only("fmi3InstantiateScheduledExecution: " MODEL_IDENTIFIER
                              " offers Co-Simulation only.", instanceEnvironment, logMessage);
}

void fmi3FreeInstance(fmi3Instance instance) { instance_free(instance); }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn,
                               size_t nCategories, const fmi3String categories[]) {
    BEGIN(fmi3SetDebugLogging);
    (void)nCategories, (void)categories;
    comp->logging_on = loggingOn;
    return fmi3OK;
}

/* -------------------------------------------------------- initialization */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    BEGIN(fmi3EnterInitializationMode);
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    comp->time = comp->start_time = startTime;
    comp->state = STATE_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    BEGIN(fmi3ExitInitializationMode);
    return (fmi3Status)exit_initialization(comp, "fmi3ExitInitializationMode");
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN(fmi3Terminate);
    terminate(comp);
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN(fmi3Reset);
    instance_reset(comp);
    return fmi3OK;
}

/* ------------------------------------------------------- variable access */

/* Every variable is a scalar: one value per value reference. */
static int not_scalar(ModelInstance *comp, const char *function, size_t nvr, size_t nValues) {
    if (nValues == nvr) return 0;
    log_error(comp, "%s: %u values for %u value references; every variable of "
              MODEL_IDENTIFIER " is a scalar.", function, (unsigned)nValues, (unsigned)nvr);
    return 1;
}

/* fmi3Get<type> and fmi3Set<type> of one type, on the array layout `as`. */
#define ACCESS(type, as)                                                                       \
    fmi3Status fmi3Get##type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             fmi3##type values[], size_t nValues) {                            \
        BEGIN(fmi3Get##type);                                                                  \
        if (not_scalar(comp, "fmi3Get" #type, nvr, nValues)) return fmi3Error;                \
        return (fmi3Status)get_values(comp, "fmi3Get" #type, vr, nvr, as, values);             \
    }                                                                                          \
    fmi3Status fmi3Set##type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             const fmi3##type values[], size_t nValues) {                      \
        BEGIN(fmi3Set##type);                                                                  \
        if (not_scalar(comp, "fmi3Set" #type, nvr, nValues)) return fmi3Error;                \
        return (fmi3Status)set_values(comp, "fmi3Set" #type, vr, nvr, as, values);             \
    }
ACCESS(Float64, AS_DOUBLE)
ACCESS(Int32, AS_INT32)
ACCESS(Boolean, AS_C_BOOL)

/* fmi3Get<type> and fmi3Set<type> of a type the model has no variables of. */
#define NO_VARIABLES(type, ctype)                                                 \
    fmi3Status fmi3Get##type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             ctype values[], size_t nValues) {                                 \
        BEGIN_WITH("fmi3Get" #type, MASK_NO_VARIABLES);                                        \
        (void)vr, (void)values, (void)nValues;                                                 \
        return (fmi3Status)no_variables(comp, "fmi3Get" #type, #type, nvr);                    \
    }                                                                                          \
    fmi3Status fmi3Set##type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             const ctype values[], size_t nValues) {                           \
        BEGIN_WITH("fmi3Set" #type, MASK_NO_VARIABLES);                                        \
        (void)vr, (void)values, (void)nValues;                                                 \
        return (fmi3Status)no_variables(comp, "fmi3Set" #type, #type, nvr);                    \
    }
NO_VARIABLES(Float32, fmi3Float32)
NO_VARIABLES(Int8, fmi3Int8)
NO_VARIABLES(UInt8, fmi3UInt8)
NO_VARIABLES(Int16, fmi3Int16)
NO_VARIABLES(UInt16, fmi3UInt16)
NO_VARIABLES(UInt32, fmi3UInt32)
NO_VARIABLES(Int64, fmi3Int64)
NO_VARIABLES(UInt64, fmi3UInt64)
NO_VARIABLES(String, fmi3String)

/* ------------------------------------------------------------- FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN(fmi3GetFMUState);
    return (fmi3Status)get_fmu_state(comp, "fmi3GetFMUState", FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    BEGIN(fmi3SetFMUState);
    return (fmi3Status)set_fmu_state(comp, "fmi3SetFMUState", FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN(fmi3FreeFMUState);
    (void)comp;
    if (!FMUState) return fmi3Error;
    free_fmu_state(FMUState);
    return fmi3OK;
}

/* ----------------------------------------------------------- Co-Simulation */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    BEGIN(fmi3DoStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    const Status status = do_step(comp, "fmi3DoStep", currentCommunicationPoint,
                                  communicationStepSize);
    /* no events, no reason to stop, and a step reaches its end or fails */
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = comp->time;
    return (fmi3Status)status;
}

/* ------------------------------------------------------------ not offered */

static fmi3Status unsupported(fmi3Instance instance, const char *function) {
    return instance ? (fmi3Status)not_supported(instance, function) : fmi3Error;
}

/* Their arguments are unused by design: the functions only say they are not offered. */
#pragma GCC diagnostic ignored "-Wunused-parameter"

/* A function that logs and returns fmi3Error, with the standard's signature. */
#define UNSUPPORTED(function, ...)                                                             \
    fmi3Status function(fmi3Instance instance, __VA_ARGS__) {                                  \
        return unsupported(instance, #function);                                               \
    }
#define UNSUPPORTED_NO_ARGUMENTS(function)                                                     \
    fmi3Status function(fmi3Instance instance) { return unsupported(instance, #function); }

UNSUPPORTED(fmi3GetBinary, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
            fmi3Binary values[], size_t nValues)
UNSUPPORTED(fmi3SetBinary, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
            const fmi3Binary values[], size_t nValues)
UNSUPPORTED(fmi3GetClock, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
UNSUPPORTED(fmi3SetClock, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
UNSUPPORTED_NO_ARGUMENTS(fmi3EnterEventMode)
UNSUPPORTED(fmi3GetNumberOfVariableDependencies, fmi3ValueReference vr, size_t *n)
UNSUPPORTED(fmi3GetVariableDependencies, fmi3ValueReference dependent,
            size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
            size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
            size_t nDependencies)
UNSUPPORTED(fmi3SerializedFMUStateSize, fmi3FMUState FMUState, size_t *size)
UNSUPPORTED(fmi3SerializeFMUState, fmi3FMUState FMUState, fmi3Byte serializedState[],
            size_t size)
UNSUPPORTED(fmi3DeserializeFMUState, const fmi3Byte serializedState[], size_t size,
            fmi3FMUState *FMUState)
UNSUPPORTED(fmi3GetDirectionalDerivative, const fmi3ValueReference unknowns[],
            size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
            const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
            size_t nSensitivity)
UNSUPPORTED(fmi3GetAdjointDerivative, const fmi3ValueReference unknowns[], size_t nUnknowns,
            const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
            size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
UNSUPPORTED_NO_ARGUMENTS(fmi3EnterConfigurationMode)
UNSUPPORTED_NO_ARGUMENTS(fmi3ExitConfigurationMode)
UNSUPPORTED(fmi3GetIntervalDecimal, const fmi3ValueReference vr[], size_t nvr,
            fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
UNSUPPORTED(fmi3GetIntervalFraction, const fmi3ValueReference vr[], size_t nvr,
            fmi3UInt64 counters[], fmi3UInt64 resolutions[],
            fmi3IntervalQualifier qualifiers[])
UNSUPPORTED(fmi3GetShiftDecimal, const fmi3ValueReference vr[], size_t nvr,
            fmi3Float64 shifts[])
UNSUPPORTED(fmi3GetShiftFraction, const fmi3ValueReference vr[], size_t nvr,
            fmi3UInt64 counters[], fmi3UInt64 resolutions[])
UNSUPPORTED(fmi3SetIntervalDecimal, const fmi3ValueReference vr[], size_t nvr,
            const fmi3Float64 intervals[])
UNSUPPORTED(fmi3SetIntervalFraction, const fmi3ValueReference vr[], size_t nvr,
            const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
UNSUPPORTED(fmi3SetShiftDecimal, const fmi3ValueReference vr[], size_t nvr,
            const fmi3Float64 shifts[])
UNSUPPORTED(fmi3SetShiftFraction, const fmi3ValueReference vr[], size_t nvr,
            const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
UNSUPPORTED_NO_ARGUMENTS(fmi3EvaluateDiscreteStates)
UNSUPPORTED(fmi3UpdateDiscreteStates, fmi3Boolean *discreteStatesNeedUpdate,
            fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
            fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
            fmi3Float64 *nextEventTime)
UNSUPPORTED_NO_ARGUMENTS(fmi3EnterContinuousTimeMode)
UNSUPPORTED(fmi3CompletedIntegratorStep, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
            fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
UNSUPPORTED(fmi3SetTime, fmi3Float64 time)
UNSUPPORTED(fmi3SetContinuousStates, const fmi3Float64 continuousStates[],
            size_t nContinuousStates)
UNSUPPORTED(fmi3GetContinuousStateDerivatives, fmi3Float64 derivatives[],
            size_t nContinuousStates)
UNSUPPORTED(fmi3GetEventIndicators, fmi3Float64 eventIndicators[], size_t nEventIndicators)
UNSUPPORTED(fmi3GetContinuousStates, fmi3Float64 continuousStates[],
            size_t nContinuousStates)
UNSUPPORTED(fmi3GetNominalsOfContinuousStates, fmi3Float64 nominals[],
            size_t nContinuousStates)
UNSUPPORTED(fmi3GetNumberOfEventIndicators, size_t *nEventIndicators)
UNSUPPORTED(fmi3GetNumberOfContinuousStates, size_t *nContinuousStates)
UNSUPPORTED_NO_ARGUMENTS(fmi3EnterStepMode)
UNSUPPORTED(fmi3GetOutputDerivatives, const fmi3ValueReference vr[], size_t nvr,
            const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
UNSUPPORTED(fmi3ActivateModelPartition, fmi3ValueReference clockReference,
            fmi3Float64 activationTime)
