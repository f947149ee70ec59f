/* The FMI 3.0 glue: Co-Simulation on the shared instance (instance.c) and the
 * model contract (model.h), so a model's one model.c builds both its FMI 2.0
 * FMU (fmi2_glue.c) and its FMI 3.0 FMU.
 *
 * Supported: Float64, Int32 and Boolean scalars, FMU state get/set, and
 * fmi3DoStep without early return or intermediate updates (a step always reaches
 * its end).  Event Mode only for a model with a sample clock (SAMPLE_CLOCK, model.h):
 * fmi3EnterEventMode, fmi3SetClock on its clock, fmi3UpdateDiscreteStates (the
 * tick's sample), fmi3EnterStepMode and fmi3GetIntervalDecimal.  Model Exchange and
 * Scheduled Execution are not offered.  Every other function exists, since
 * importers such as fmpy bind them all, and logs and returns fmi3Error.
 */
#include "fmi3Functions.h"
#include "instance.h"

const char *const STATE_NAMES[7] = {"Instantiated", "InitializationMode", "EventMode",
                                    "ContinuousTimeMode", "StepMode", "Terminated", "Error"};

/* ----------------------------------------- the states each function is allowed in */

#define ANY_STATE (ANY_STATE_BUT_ERROR | STATE_ERROR)
#ifdef SAMPLE_CLOCK
/* the value reference of the sample clock, after the variables and 'time' */
#define VR_CLOCK (MODEL_N_VARS + 1)
#define STEP_OR_EVENT (STATE_STEP_COMPLETE | STATE_EVENT)
#else
#define STEP_OR_EVENT STATE_STEP_COMPLETE /* no Event Mode */
#endif
#define SETTABLE (STATE_INSTANTIATED | STATE_INITIALIZATION | STEP_OR_EVENT)

#define MASK_fmi3SetDebugLogging ANY_STATE_BUT_ERROR
#define MASK_fmi3EnterInitializationMode STATE_INSTANTIATED
#define MASK_fmi3ExitInitializationMode STATE_INITIALIZATION
#define MASK_fmi3Terminate (STEP_OR_EVENT | STATE_ERROR) /* Error: see terminate() */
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
#define MASK_fmi3EnterEventMode STATE_STEP_COMPLETE
#define MASK_fmi3SetClock STATE_EVENT
#define MASK_fmi3UpdateDiscreteStates STATE_EVENT
#define MASK_fmi3EnterStepMode STATE_EVENT
#define MASK_fmi3GetIntervalDecimal (STATE_INITIALIZATION | STEP_OR_EVENT)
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
#ifdef SAMPLE_CLOCK
    if (!eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: " MODEL_IDENTIFIER " samples at the "
                       "ticks of its clock, in Event Mode; instantiate with eventModeUsed = "
                       "true (for a master without clocks, export it without --clocked).");
        return NULL;
    }
#else
    if (eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: " MODEL_IDENTIFIER " has no Event Mode "
                       "(hasEventMode=\"false\"); instantiate with eventModeUsed = false.");
        return NULL;
    }
#endif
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
    const Status status = exit_initialization(comp, "fmi3ExitInitializationMode");
#ifdef SAMPLE_CLOCK /* with eventModeUsed, Co-Simulation starts in Event Mode (FMI 3.0, 4.3) */
    if (status <= STATUS_WARNING) comp->state = STATE_EVENT;
#endif
    return (fmi3Status)status;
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

#ifdef SAMPLE_CLOCK
/* ----------------------------------------------------- Event Mode, the clock */

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    BEGIN(fmi3EnterEventMode);
    comp->state = STATE_EVENT;
    return fmi3OK;
}

/* The model's one clock is its sample clock: any other value reference is refused. */
static int not_the_clock(ModelInstance *comp, const char *function, fmi3ValueReference vr) {
    if (vr == (fmi3ValueReference)VR_CLOCK) return 0;
    log_error(comp, "%s: value reference %u is not a clock; the sample clock of "
              MODEL_IDENTIFIER " is %d.", function, vr, VR_CLOCK);
    return 1;
}

/* The clock alone is settable, active (a tick) or not. */
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    BEGIN(fmi3SetClock);
    for (size_t i = 0; i < nvr; i++) {
        if (not_the_clock(comp, "fmi3SetClock", vr[i])) return fmi3Error;
        comp->clock_active = values[i];
    }
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    BEGIN(fmi3UpdateDiscreteStates);
    Status status = STATUS_OK;
    if (comp->clock_active) status = sample_tick(comp, "fmi3UpdateDiscreteStates");
    comp->clock_active = 0; /* a tick samples once */
    /* one pass settles it; the input clock's ticks are the master's to schedule */
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return (fmi3Status)status;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    BEGIN(fmi3EnterStepMode);
    if (comp->clock_active) {
        log_error(comp, "fmi3EnterStepMode at t = %.17g s: the sample clock is active but "
                  "fmi3UpdateDiscreteStates was not called, so the tick was not sampled.",
                  comp->time);
        return (fmi3Status)fail(comp);
    }
    comp->state = STATE_STEP_COMPLETE;
    return fmi3OK;
}

/* The clock's interval is constant, SAMPLE_TIME, as the model description says. */
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    BEGIN(fmi3GetIntervalDecimal);
    for (size_t i = 0; i < nvr; i++) {
        if (not_the_clock(comp, "fmi3GetIntervalDecimal", vr[i])) return fmi3Error;
        intervals[i] = SAMPLE_TIME;
        qualifiers[i] = fmi3IntervalUnchanged;
    }
    return fmi3OK;
}
#endif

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
#ifndef SAMPLE_CLOCK
UNSUPPORTED(fmi3SetClock, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
#endif
#ifndef SAMPLE_CLOCK
UNSUPPORTED_NO_ARGUMENTS(fmi3EnterEventMode)
#endif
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
#ifndef SAMPLE_CLOCK
UNSUPPORTED(fmi3GetIntervalDecimal, const fmi3ValueReference vr[], size_t nvr,
            fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
#endif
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
#ifndef SAMPLE_CLOCK
UNSUPPORTED(fmi3UpdateDiscreteStates, fmi3Boolean *discreteStatesNeedUpdate,
            fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
            fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
            fmi3Float64 *nextEventTime)
#endif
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
#ifndef SAMPLE_CLOCK
UNSUPPORTED_NO_ARGUMENTS(fmi3EnterStepMode)
#endif
UNSUPPORTED(fmi3GetOutputDerivatives, const fmi3ValueReference vr[], size_t nvr,
            const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
UNSUPPORTED(fmi3ActivateModelPartition, fmi3ValueReference clockReference,
            fmi3Float64 activationTime)
