/* The FMI 2.0 glue: every fmi2* function, for Co-Simulation and Model Exchange,
 * on the shared instance (instance.c) and the model contract (model.h).
 *
 * Each function checks its entry in the table of allowed states below, then
 * converts FMI 2.0's types for instance.c.
 */
#include <string.h>

#include "fmi2Functions.h"
#include "instance.h"

const char *const STATE_NAMES[7] = {"Instantiated", "InitializationMode", "EventMode",
                                    "ContinuousTimeMode", "StepComplete", "Terminated",
                                    "Error"};

/* ----------------------------------------- the states each function is allowed in */

#define RUNNING (STATE_EVENT | STATE_CONTINUOUS_TIME | STATE_STEP_COMPLETE)
#define ANY_STATE (ANY_STATE_BUT_ERROR | STATE_ERROR)
#define SETTABLE (STATE_INSTANTIATED | STATE_INITIALIZATION | RUNNING)

#define MASK_fmi2SetDebugLogging ANY_STATE_BUT_ERROR
#define MASK_fmi2SetupExperiment STATE_INSTANTIATED
#define MASK_fmi2EnterInitializationMode STATE_INSTANTIATED
#define MASK_fmi2ExitInitializationMode STATE_INITIALIZATION
#define MASK_fmi2Terminate (RUNNING | STATE_ERROR) /* Error: see terminate() */
#define MASK_fmi2Reset ANY_STATE
#define MASK_fmi2GetReal ANY_STATE_BUT_ERROR
#define MASK_fmi2GetInteger ANY_STATE_BUT_ERROR
#define MASK_fmi2GetBoolean ANY_STATE_BUT_ERROR
#define MASK_fmi2GetString ANY_STATE_BUT_ERROR
#define MASK_fmi2SetReal SETTABLE
#define MASK_fmi2SetInteger SETTABLE
#define MASK_fmi2SetBoolean SETTABLE
#define MASK_fmi2SetString SETTABLE
#define MASK_fmi2GetFMUstate ANY_STATE_BUT_ERROR
#define MASK_fmi2SetFMUstate ANY_STATE_BUT_ERROR
#define MASK_fmi2FreeFMUstate ANY_STATE
#define MASK_fmi2EnterEventMode (ME_FUNCTION | STATE_EVENT | STATE_CONTINUOUS_TIME)
#define MASK_fmi2NewDiscreteStates (ME_FUNCTION | STATE_EVENT)
#define MASK_fmi2EnterContinuousTimeMode (ME_FUNCTION | STATE_EVENT)
#define MASK_fmi2CompletedIntegratorStep (ME_FUNCTION | STATE_CONTINUOUS_TIME)
#define MASK_fmi2SetTime (ME_FUNCTION | STATE_INSTANTIATED | STATE_EVENT | STATE_CONTINUOUS_TIME)
#define MASK_fmi2SetContinuousStates (ME_FUNCTION | STATE_EVENT | STATE_CONTINUOUS_TIME)
#define MASK_fmi2GetContinuousStates (ME_FUNCTION | ANY_STATE_BUT_ERROR)
#define MASK_fmi2GetDerivatives (ME_FUNCTION | ANY_STATE_BUT_ERROR)
#define MASK_fmi2GetNominalsOfContinuousStates (ME_FUNCTION | ANY_STATE_BUT_ERROR)
#define MASK_fmi2GetEventIndicators (ME_FUNCTION | ANY_STATE_BUT_ERROR)
#define MASK_fmi2DoStep (CS_FUNCTION | STATE_STEP_COMPLETE)
#define MASK_fmi2CancelStep (CS_FUNCTION | STATE_STEP_COMPLETE)
#define MASK_fmi2GetRealStatus (CS_FUNCTION | RUNNING | STATE_TERMINATED)

/* Opens every function with a state: comp, checked against the function's mask. */
#define BEGIN(function)                                                                        \
    ModelInstance *comp = (ModelInstance *)c;                                                  \
    if (call_refused(comp, #function, MASK_##function)) return fmi2Error

/* ------------------------------------------- inquire, instantiate, free */

static void log_message(const ModelInstance *comp, Status status, const char *category,
                        const char *message) {
    ((fmi2CallbackLogger)comp->logger)(comp->logger_environment, comp->instance_name,
                                       (fmi2Status)status, category, message);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    /* fmi2Type and InterfaceType number Model Exchange and Co-Simulation alike */
    return instance_new("fmi2Instantiate", instanceName, fmuGUID, (InterfaceType)fmuType, loggingOn,
                        log_message, functions ? (void (*)(void))functions->logger : NULL,
                        functions ? functions->componentEnvironment : NULL);
}

void fmi2FreeInstance(fmi2Component c) { instance_free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN(fmi2SetDebugLogging);
    (void)nCategories, (void)categories;
    comp->logging_on = loggingOn;
    return fmi2OK;
}

/* -------------------------------------------------------- initialization */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN(fmi2SetupExperiment);
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    comp->time = comp->start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN(fmi2EnterInitializationMode);
    comp->state = STATE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN(fmi2ExitInitializationMode);
    return (fmi2Status)exit_initialization(comp, "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN(fmi2Terminate);
    terminate(comp);
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN(fmi2Reset);
    instance_reset(comp);
    return fmi2OK;
}

/* ------------------------------------------------------- variable access */

/* fmi2Get<type> and fmi2Set<type> of one type, on the array layout `as`. */
#define ACCESS(type, ctype, as)                                                                \
    fmi2Status fmi2Get##type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,      \
                             ctype value[]) {                                                  \
        BEGIN(fmi2Get##type);                                                                  \
        return (fmi2Status)get_values(comp, "fmi2Get" #type, vr, nvr, as, value);              \
    }                                                                                          \
    fmi2Status fmi2Set##type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,      \
                             const ctype value[]) {                                            \
        BEGIN(fmi2Set##type);                                                                  \
        return (fmi2Status)set_values(comp, "fmi2Set" #type, vr, nvr, as, value);              \
    }
ACCESS(Real, fmi2Real, AS_DOUBLE)
ACCESS(Integer, fmi2Integer, AS_INT32)
ACCESS(Boolean, fmi2Boolean, AS_INT_BOOLEAN)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    BEGIN(fmi2GetString);
    (void)vr, (void)value;
    return (fmi2Status)no_variables(comp, "fmi2GetString", "String", nvr);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    BEGIN(fmi2SetString);
    (void)vr, (void)value;
    return (fmi2Status)no_variables(comp, "fmi2SetString", "String", nvr);
}

/* ------------------------------------------------------------- FMU state */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN(fmi2GetFMUstate);
    return (fmi2Status)get_fmu_state(comp, "fmi2GetFMUstate", FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    BEGIN(fmi2SetFMUstate);
    return (fmi2Status)set_fmu_state(comp, "fmi2SetFMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN(fmi2FreeFMUstate);
    (void)comp;
    if (!FMUstate) return fmi2Error;
    free_fmu_state(FMUstate);
    return fmi2OK;
}

static fmi2Status unsupported(fmi2Component c, const char *function) {
    return c ? (fmi2Status)not_supported(c, function) : fmi2Error;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s, (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s, (void)b, (void)n;
    return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)s, (void)b, (void)n;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference k[], size_t nk,
                                        const fmi2Real dk[], fmi2Real du[]) {
    (void)u, (void)nu, (void)k, (void)nk, (void)dk, (void)du;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* -------------------------------------------------------- Model Exchange */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN(fmi2EnterEventMode);
    comp->state = STATE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    BEGIN(fmi2NewDiscreteStates);
    (void)comp;
    if (!info) return fmi2Error;
    memset(info, 0, sizeof *info); /* no events, no discrete states */
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    BEGIN(fmi2EnterContinuousTimeMode);
    comp->state = STATE_CONTINUOUS_TIME;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePrior,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    BEGIN(fmi2CompletedIntegratorStep);
    (void)comp, (void)noSetFMUStatePrior;
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN(fmi2SetTime);
    comp->time = time;
    return fmi2OK;
}

static int wrong_nx(ModelInstance *comp, const char *function, size_t nx, const void *p) {
    if (nx == (size_t)MODEL_N_STATES && p) return 0;
    log_error(comp, "%s: nx is %u but " MODEL_IDENTIFIER " has %d states.", function,
              (unsigned)nx, MODEL_N_STATES);
    return 1;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN(fmi2SetContinuousStates);
    if (wrong_nx(comp, "fmi2SetContinuousStates", nx, x)) return fmi2Error;
    scatter_states(comp, x);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN(fmi2GetContinuousStates);
    if (wrong_nx(comp, "fmi2GetContinuousStates", nx, x)) return fmi2Error;
    if (ensure_outputs(comp, "fmi2GetContinuousStates") != STATUS_OK) return fmi2Error;
    gather_states(comp, x);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    BEGIN(fmi2GetDerivatives);
    if (wrong_nx(comp, "fmi2GetDerivatives", nx, dx)) return fmi2Error;
    if (ensure_outputs(comp, "fmi2GetDerivatives") != STATUS_OK) return fmi2Error;
    for (int i = 0; i < MODEL_N_STATES; i++) dx[i] = comp->v[MODEL_DERIVATIVES[i]];
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[],
                                             size_t nx) {
    BEGIN(fmi2GetNominalsOfContinuousStates);
    if (wrong_nx(comp, "fmi2GetNominalsOfContinuousStates", nx, x_nominal)) return fmi2Error;
    for (size_t i = 0; i < nx; i++) x_nominal[i] = 1.0;
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    BEGIN(fmi2GetEventIndicators);
    (void)z;
    if (nz != 0) {
        log_error(comp, "fmi2GetEventIndicators: " MODEL_IDENTIFIER " has no event indicators.");
        return fmi2Error;
    }
    return fmi2OK;
}

/* ----------------------------------------------------------- Co-Simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePrior) {
    BEGIN(fmi2DoStep);
    (void)noSetFMUStatePrior;
    return (fmi2Status)do_step(comp, "fmi2DoStep", currentCommunicationPoint,
                               communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN(fmi2CancelStep);
    log_error(comp, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending, so there is no "
              "step to cancel.");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    return unsupported(c, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN(fmi2GetRealStatus);
    if (s != fmi2LastSuccessfulTime || !value) return unsupported(c, "this fmi2GetRealStatus kind");
    *value = comp->time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s, (void)value;
    return unsupported(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
