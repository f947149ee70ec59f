/* Shared FMI 2.0 glue: every fmi2* function, for Co-Simulation and Model
 * Exchange, on top of the model contract in model.h.
 *
 * Holds the state machine checks, the GUID check, variable access by value
 * reference with causality checks, logging through the callback, FMU state
 * get/set, and fmi2DoStep: the fixed-step RK4 stepper for continuous models, or
 * whole samples of a sampled-data model (SAMPLE_TIME in config.h, see model.h).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

#define ANY_STATE_BUT_ERROR                                                                    \
    (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_EVENT | STATE_CONTINUOUS_TIME |         \
     STATE_STEP_COMPLETE | STATE_TERMINATED)
#define RUNNING (STATE_EVENT | STATE_CONTINUOUS_TIME | STATE_STEP_COMPLETE)
#define MESSAGE_SIZE 512

/* ------------------------------------------------------------------ logging */

static void log_message(ModelInstance *comp, fmi2Status status, const char *category,
                        const char *fmt, va_list args) {
    char message[MESSAGE_SIZE];
    if (!comp || !comp->callbacks || !comp->callbacks->logger) return;
    vsnprintf(message, sizeof message, fmt, args);
    /* Some importers format the message again: a lone '%' must not survive. */
    for (char *p = message; *p; p++)
        if (*p == '%') *p = '#';
    comp->callbacks->logger(comp->callbacks->componentEnvironment, comp->instance_name,
                            status, category, message);
}

void log_error(ModelInstance *comp, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    log_message(comp, fmi2Error, "logStatusError", fmt, args);
    va_end(args);
}

static const char *state_name(MachineState s) {
    switch (s) {
    case STATE_INSTANTIATED: return "Instantiated";
    case STATE_INITIALIZATION: return "InitializationMode";
    case STATE_EVENT: return "EventMode";
    case STATE_CONTINUOUS_TIME: return "ContinuousTimeMode";
    case STATE_STEP_COMPLETE: return "StepComplete";
    case STATE_TERMINATED: return "Terminated";
    default: return "Error";
    }
}

/* The state machine check of every call: a NULL instance, a call in the wrong
 * state, or a call of the other interface type returns fmi2Error. */
static int not_allowed(ModelInstance *comp, const char *function, int allowed_states) {
    if (!comp) return 1;
    if (!(comp->state & allowed_states)) {
        log_error(comp, "%s must not be called in state %s.", function, state_name(comp->state));
        return 1;
    }
    return 0;
}

static fmi2Status fail(ModelInstance *comp) {
    comp->state = STATE_ERROR;
    return fmi2Error;
}

/* ----------------------------------------------------------------- noise */

void seed_noise(ModelInstance *comp, uint64_t seed) {
    /* splitmix64 of the seed: any seed, including 0, gives a good nonzero state */
    uint64_t z = seed + 0x9E3779B97F4A7C15ULL;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    comp->rng = (z ^ (z >> 31)) | 1ULL;
}

static double uniform_open(ModelInstance *comp) { /* in (0, 1) */
    comp->rng ^= comp->rng >> 12;
    comp->rng ^= comp->rng << 25;
    comp->rng ^= comp->rng >> 27;
    return ((double)((comp->rng * 0x2545F4914F6CDD1DULL) >> 11) + 0.5) * 0x1.0p-53;
}

double gaussian(ModelInstance *comp) { /* Box-Muller, one sample per call */
    return sqrt(-2.0 * log(uniform_open(comp))) * cos(6.283185307179586 * uniform_open(comp));
}

/* ------------------------------------------------------------ model state */

static void gather_states(const ModelInstance *comp, double *x) {
    for (int i = 0; i < MODEL_N_STATES; i++) x[i] = comp->v[MODEL_STATES[i]];
}

static void scatter_states(ModelInstance *comp, const double *x) {
    for (int i = 0; i < MODEL_N_STATES; i++) comp->v[MODEL_STATES[i]] = x[i];
    comp->outputs_stale = 1;
}

static void load_start_values(ModelInstance *comp) {
    for (int vr = 0; vr < MODEL_N_VARS; vr++) comp->v[vr] = MODEL_VARS[vr].start;
    comp->outputs_stale = 1;
    comp->start_pending = 1;
}

/* Check the parameters and compute the initial state, once per change. */
static fmi2Status ensure_started(ModelInstance *comp) {
    if (!comp->start_pending) return fmi2OK;
    for (int vr = 0; vr < MODEL_N_VARS; vr++) {
        if (MODEL_VARS[vr].causality == CAUSALITY_PARAMETER && !isfinite(comp->v[vr])) {
            log_error(comp, "Parameter '%s' is not a finite number.", MODEL_VARS[vr].name);
            return fmi2Error;
        }
    }
#ifndef SAMPLE_TIME
    if (!(comp->v[MODEL_VR_RK4_MAX_STEP] > 0.0)) {
        log_error(comp, "Parameter 'rk4_max_step' must be > 0 s, got %g s.",
                  comp->v[MODEL_VR_RK4_MAX_STEP]);
        return fmi2Error;
    }
#endif
    if (model_check_parameters(comp) != fmi2OK) return fmi2Error;
    model_start(comp);
    comp->start_pending = 0;
    comp->outputs_stale = 1;
    return fmi2OK;
}

static fmi2Status ensure_outputs(ModelInstance *comp) {
    if (comp->state & (STATE_INSTANTIATED | STATE_INITIALIZATION))
        if (ensure_started(comp) != fmi2OK) return fmi2Error;
    if (comp->outputs_stale) {
        model_outputs(comp);
        comp->outputs_stale = 0;
    }
    return fmi2OK;
}

/* ------------------------------------------- inquire, instantiate, free */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    ModelInstance probe = {0};
    ModelInstance *comp;
    (void)fmuResourceLocation;
    (void)visible;
    probe.callbacks = functions;
    probe.instance_name = (char *)(instanceName ? instanceName : "?");
    if (!instanceName || !*instanceName) {
        log_error(&probe, "fmi2Instantiate: instanceName must be a non-empty string.");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        log_error(&probe,
                  "fmi2Instantiate: GUID '%s' does not match this binary's GUID '%s'. The "
                  "modelDescription.xml and the binary come from different builds of "
                  MODEL_IDENTIFIER ": rebuild the FMU.",
                  fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        log_error(&probe, "fmi2Instantiate: unknown fmuType %d.", (int)fmuType);
        return NULL;
    }
#ifdef SAMPLE_TIME
    if (fmuType != fmi2CoSimulation) {
        log_error(&probe, "fmi2Instantiate: " MODEL_IDENTIFIER " is a sampled-data system and "
                  "offers Co-Simulation only.");
        return NULL;
    }
#endif
    comp = calloc(1, sizeof *comp);
    if (!comp) return NULL;
    comp->v = calloc((size_t)MODEL_N_VARS, sizeof(double));
    comp->x = calloc(6 * (size_t)MODEL_N_STATES + 1, sizeof(double)); /* +1: calloc(0) may be NULL */
    comp->instance_name = malloc(strlen(instanceName) + 1);
    if (!comp->v || !comp->x || !comp->instance_name) {
        free(comp->v), free(comp->x), free(comp->instance_name), free(comp);
        return NULL;
    }
    strcpy(comp->instance_name, instanceName);
    comp->k1 = comp->x + MODEL_N_STATES;
    comp->k2 = comp->k1 + MODEL_N_STATES;
    comp->k3 = comp->k2 + MODEL_N_STATES;
    comp->k4 = comp->k3 + MODEL_N_STATES;
    comp->xtmp = comp->k4 + MODEL_N_STATES;
    comp->callbacks = functions;
    comp->type = fmuType;
    comp->logging_on = loggingOn;
    comp->state = STATE_INSTANTIATED;
    load_start_values(comp);
    return comp;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *comp = c;
    if (!comp) return;
    free(comp->v);
    free(comp->x);
    free(comp->instance_name);
    free(comp);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ModelInstance *comp = c;
    (void)nCategories;
    (void)categories;
    if (not_allowed(comp, "fmi2SetDebugLogging", ANY_STATE_BUT_ERROR)) return fmi2Error;
    comp->logging_on = loggingOn;
    return fmi2OK;
}

/* -------------------------------------------------------- initialization */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ModelInstance *comp = c;
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    if (not_allowed(comp, "fmi2SetupExperiment", STATE_INSTANTIATED)) return fmi2Error;
    comp->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ModelInstance *comp = c;
    if (not_allowed(comp, "fmi2EnterInitializationMode", STATE_INSTANTIATED)) return fmi2Error;
    comp->state = STATE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ModelInstance *comp = c;
    if (not_allowed(comp, "fmi2ExitInitializationMode", STATE_INITIALIZATION)) return fmi2Error;
    if (ensure_started(comp) != fmi2OK) return fail(comp);
    if (comp->type == fmi2CoSimulation) model_sample(comp);
    comp->outputs_stale = 1;
    comp->state = comp->type == fmi2CoSimulation ? STATE_STEP_COMPLETE : STATE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ModelInstance *comp = c;
    /* After an error, masters such as libcosim still end the run with fmi2Terminate;
     * it is accepted and changes nothing: only fmi2Reset or fmi2FreeInstance leave Error. */
    if (not_allowed(comp, "fmi2Terminate", RUNNING | STATE_ERROR)) return fmi2Error;
    if (comp->state != STATE_ERROR) comp->state = STATE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ModelInstance *comp = c;
    if (not_allowed(comp, "fmi2Reset", ANY_STATE_BUT_ERROR | STATE_ERROR)) return fmi2Error;
    comp->time = 0.0;
    comp->state = STATE_INSTANTIATED;
    load_start_values(comp);
    return fmi2OK;
}

/* ------------------------------------------------------- variable access */

static int bad_vr(ModelInstance *comp, const char *function, fmi2ValueReference vr,
                  VarType type) {
    static const char *type_names[] = {"Real", "Integer", "Boolean"};
    if (vr >= (fmi2ValueReference)MODEL_N_VARS || MODEL_VARS[vr].type != type) {
        log_error(comp, "%s: value reference %u is not a %s variable of " MODEL_IDENTIFIER ".",
                  function, vr, type_names[type]);
        return 1;
    }
    return 0;
}

/* Parameters may be set before initialization ends, inputs at any time. */
static int not_settable(ModelInstance *comp, const char *function, fmi2ValueReference vr) {
    const VarInfo *var = &MODEL_VARS[vr];
    if (var->causality == CAUSALITY_INPUT) return 0;
    if (var->causality == CAUSALITY_PARAMETER &&
        (comp->state & (STATE_INSTANTIATED | STATE_INITIALIZATION))) {
        comp->start_pending = 1;
        return 0;
    }
    if (var->causality == CAUSALITY_PARAMETER)
        log_error(comp, "%s: parameter '%s' is fixed and can only be set before "
                  "fmi2ExitInitializationMode.", function, var->name);
    else
        log_error(comp, "%s: '%s' is an %s and cannot be set; only parameters and inputs can.",
                  function, var->name,
                  var->causality == CAUSALITY_OUTPUT ? "output" : "internal variable");
    return 1;
}

static fmi2Status get_values(ModelInstance *comp, const char *function,
                             const fmi2ValueReference vr[], size_t nvr, VarType type,
                             void *values) {
    if (not_allowed(comp, function, ANY_STATE_BUT_ERROR)) return fmi2Error;
    if (nvr > 0 && (!vr || !values)) {
        log_error(comp, "%s: vr or value is NULL.", function);
        return fmi2Error;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (bad_vr(comp, function, vr[i], type)) return fmi2Error;
        if (MODEL_VARS[vr[i]].causality >= CAUSALITY_OUTPUT && ensure_outputs(comp) != fmi2OK)
            return fmi2Error;
        double v = comp->v[vr[i]];
        if (type == TYPE_REAL) ((fmi2Real *)values)[i] = v;
        else if (type == TYPE_INTEGER) ((fmi2Integer *)values)[i] = (fmi2Integer)v;
        else ((fmi2Boolean *)values)[i] = v != 0.0;
    }
    return fmi2OK;
}

static fmi2Status set_values(ModelInstance *comp, const char *function,
                             const fmi2ValueReference vr[], size_t nvr, VarType type,
                             const void *values) {
    if (not_allowed(comp, function, STATE_INSTANTIATED | STATE_INITIALIZATION | RUNNING))
        return fmi2Error;
    if (nvr > 0 && (!vr || !values)) {
        log_error(comp, "%s: vr or value is NULL.", function);
        return fmi2Error;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (bad_vr(comp, function, vr[i], type) || not_settable(comp, function, vr[i]))
            return fmi2Error;
        if (type == TYPE_REAL) comp->v[vr[i]] = ((const fmi2Real *)values)[i];
        else if (type == TYPE_INTEGER) comp->v[vr[i]] = ((const fmi2Integer *)values)[i];
        else comp->v[vr[i]] = ((const fmi2Boolean *)values)[i] ? 1.0 : 0.0;
    }
    comp->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    return get_values(c, "fmi2GetReal", vr, nvr, TYPE_REAL, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return get_values(c, "fmi2GetInteger", vr, nvr, TYPE_INTEGER, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    return get_values(c, "fmi2GetBoolean", vr, nvr, TYPE_BOOLEAN, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    return set_values(c, "fmi2SetReal", vr, nvr, TYPE_REAL, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return set_values(c, "fmi2SetInteger", vr, nvr, TYPE_INTEGER, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return set_values(c, "fmi2SetBoolean", vr, nvr, TYPE_BOOLEAN, value);
}

static fmi2Status no_strings(ModelInstance *comp, const char *function, size_t nvr) {
    if (not_allowed(comp, function, ANY_STATE_BUT_ERROR)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    log_error(comp, "%s: " MODEL_IDENTIFIER " has no String variables.", function);
    return fmi2Error;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr, (void)value;
    return no_strings(c, "fmi2GetString", nvr);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr, (void)value;
    return no_strings(c, "fmi2SetString", nvr);
}

/* ------------------------------------------------------------- FMU state */

typedef struct {
    double *v;
    double time;
    MachineState state;
    uint64_t rng;
    int start_pending;
} SavedState;

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *comp = c;
    SavedState *s;
    if (not_allowed(comp, "fmi2GetFMUstate", ANY_STATE_BUT_ERROR)) return fmi2Error;
    if (!FMUstate) return fmi2Error;
    s = *FMUstate;
    if (!s) {
        s = calloc(1, sizeof *s);
        if (s) s->v = calloc((size_t)MODEL_N_VARS, sizeof(double));
        if (!s || !s->v) {
            free(s);
            log_error(comp, "fmi2GetFMUstate: out of memory.");
            return fmi2Error;
        }
    }
    memcpy(s->v, comp->v, (size_t)MODEL_N_VARS * sizeof(double));
    s->time = comp->time;
    s->state = comp->state;
    s->rng = comp->rng;
    s->start_pending = comp->start_pending;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ModelInstance *comp = c;
    const SavedState *s = FMUstate;
    if (not_allowed(comp, "fmi2SetFMUstate", ANY_STATE_BUT_ERROR)) return fmi2Error;
    if (!s) {
        log_error(comp, "fmi2SetFMUstate: FMUstate is NULL.");
        return fmi2Error;
    }
    memcpy(comp->v, s->v, (size_t)MODEL_N_VARS * sizeof(double));
    comp->time = s->time;
    comp->state = s->state;
    comp->rng = s->rng;
    comp->start_pending = s->start_pending;
    comp->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    SavedState *s;
    if (!c || !FMUstate) return fmi2Error;
    s = *FMUstate;
    if (s) free(s->v);
    free(s);
    *FMUstate = NULL;
    return fmi2OK;
}

static fmi2Status not_supported(fmi2Component c, const char *function) {
    if (c) log_error(c, "%s is not supported by " MODEL_IDENTIFIER ".", function);
    return fmi2Error;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s, (void)size;
    return not_supported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s, (void)b, (void)n;
    return not_supported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)s, (void)b, (void)n;
    return not_supported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference k[], size_t nk,
                                        const fmi2Real dk[], fmi2Real du[]) {
    (void)u, (void)nu, (void)k, (void)nk, (void)dk, (void)du;
    return not_supported(c, "fmi2GetDirectionalDerivative");
}

/* -------------------------------------------------------- Model Exchange */

#define ME_ONLY(comp, function, states)                                                        \
    do {                                                                                       \
        if (not_allowed(comp, function, states)) return fmi2Error;                             \
        if (comp->type != fmi2ModelExchange) {                                                 \
            log_error(comp, "%s is a Model Exchange function; this instance is Co-Simulation.", \
                      function);                                                               \
            return fmi2Error;                                                                  \
        }                                                                                      \
    } while (0)

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ModelInstance *comp = c;
    ME_ONLY(comp, "fmi2EnterEventMode", STATE_EVENT | STATE_CONTINUOUS_TIME);
    comp->state = STATE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    ModelInstance *comp = c;
    ME_ONLY(comp, "fmi2NewDiscreteStates", STATE_EVENT);
    if (!info) return fmi2Error;
    memset(info, 0, sizeof *info); /* no events, no discrete states */
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ModelInstance *comp = c;
    ME_ONLY(comp, "fmi2EnterContinuousTimeMode", STATE_EVENT);
    comp->state = STATE_CONTINUOUS_TIME;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePrior,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    ModelInstance *comp = c;
    (void)noSetFMUStatePrior;
    ME_ONLY(comp, "fmi2CompletedIntegratorStep", STATE_CONTINUOUS_TIME);
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ModelInstance *comp = c;
    ME_ONLY(comp, "fmi2SetTime", STATE_INSTANTIATED | STATE_EVENT | STATE_CONTINUOUS_TIME);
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
    ModelInstance *comp = c;
    ME_ONLY(comp, "fmi2SetContinuousStates", STATE_EVENT | STATE_CONTINUOUS_TIME);
    if (wrong_nx(comp, "fmi2SetContinuousStates", nx, x)) return fmi2Error;
    scatter_states(comp, x);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ModelInstance *comp = c;
    ME_ONLY(comp, "fmi2GetContinuousStates", ANY_STATE_BUT_ERROR);
    if (wrong_nx(comp, "fmi2GetContinuousStates", nx, x)) return fmi2Error;
    if (ensure_outputs(comp) != fmi2OK) return fmi2Error;
    gather_states(comp, x);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    ModelInstance *comp = c;
    ME_ONLY(comp, "fmi2GetDerivatives", ANY_STATE_BUT_ERROR);
    if (wrong_nx(comp, "fmi2GetDerivatives", nx, dx)) return fmi2Error;
    if (ensure_outputs(comp) != fmi2OK) return fmi2Error;
    for (int i = 0; i < MODEL_N_STATES; i++) dx[i] = comp->v[MODEL_DERIVATIVES[i]];
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[],
                                             size_t nx) {
    ModelInstance *comp = c;
    ME_ONLY(comp, "fmi2GetNominalsOfContinuousStates", ANY_STATE_BUT_ERROR);
    if (wrong_nx(comp, "fmi2GetNominalsOfContinuousStates", nx, x_nominal)) return fmi2Error;
    for (size_t i = 0; i < nx; i++) x_nominal[i] = 1.0;
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    ModelInstance *comp = c;
    (void)z;
    ME_ONLY(comp, "fmi2GetEventIndicators", ANY_STATE_BUT_ERROR);
    if (nz != 0) {
        log_error(comp, "fmi2GetEventIndicators: " MODEL_IDENTIFIER " has no event indicators.");
        return fmi2Error;
    }
    return fmi2OK;
}

/* ----------------------------------------------------------- Co-Simulation */

#define CS_ONLY(comp, function, states)                                                        \
    do {                                                                                       \
        if (not_allowed(comp, function, states)) return fmi2Error;                             \
        if (comp->type != fmi2CoSimulation) {                                                  \
            log_error(comp, "%s is a Co-Simulation function; this instance is Model Exchange.", \
                      function);                                                               \
            return fmi2Error;                                                                  \
        }                                                                                      \
    } while (0)

#ifdef SAMPLE_TIME
/* A step of h runs h / SAMPLE_TIME samples; any other h is refused rather than
 * rounded, since a controller sampled off its design rate is a different controller. */
static fmi2Status advance(ModelInstance *comp, double t, double h) {
    const double samples = h / SAMPLE_TIME;
    const long n = (long)floor(samples + 0.5);
    if (n < 1 || fabs(samples - (double)n) > 1e-9 * (double)n) {
        log_error(comp, "fmi2DoStep at t = %.17g s: communicationStepSize %.17g s is not a "
                  "whole multiple of the sample time %.17g s of " MODEL_IDENTIFIER "; step by "
                  "n * %.17g s with n = 1, 2, ...", t, h, SAMPLE_TIME, SAMPLE_TIME);
        return fmi2Error;
    }
    for (long i = 0; i < n; i++) {
        comp->outputs_stale = 1;
        if (model_update(comp) != fmi2OK) return fail(comp);
    }
    return fmi2OK;
}
#else
/* One classical RK4 step of size dt on comp->x, inputs held constant (ZOH). */
static void rk4_step(ModelInstance *comp, double dt) {
    const int n = MODEL_N_STATES;
    double *x = comp->x, *t = comp->xtmp;
    model_derivatives(comp->v, x, comp->k1);
    for (int i = 0; i < n; i++) t[i] = x[i] + 0.5 * dt * comp->k1[i];
    model_derivatives(comp->v, t, comp->k2);
    for (int i = 0; i < n; i++) t[i] = x[i] + 0.5 * dt * comp->k2[i];
    model_derivatives(comp->v, t, comp->k3);
    for (int i = 0; i < n; i++) t[i] = x[i] + dt * comp->k3[i];
    model_derivatives(comp->v, t, comp->k4);
    for (int i = 0; i < n; i++)
        x[i] += dt / 6.0 * (comp->k1[i] + 2.0 * (comp->k2[i] + comp->k3[i]) + comp->k4[i]);
}

static fmi2Status advance(ModelInstance *comp, double t, double h) {
    /* Whole internal steps that divide h exactly, so the state lands on t + h. The
     * 1e-9 slack keeps h = 1e-4 with max_step = 1e-4 at one step despite rounding. */
    long n_steps = (long)ceil(h / comp->v[MODEL_VR_RK4_MAX_STEP] - 1e-9);
    double dt;
    if (n_steps < 1) n_steps = 1;
    dt = h / (double)n_steps;
    gather_states(comp, comp->x);
    for (long i = 0; i < n_steps; i++) rk4_step(comp, dt);
    for (int i = 0; i < MODEL_N_STATES; i++) {
        if (!isfinite(comp->x[i])) {
            log_error(comp, "fmi2DoStep: state '%s' became %g in the step from t = %.17g s; "
                      "the model diverged (check the gains, inputs and step size).",
                      MODEL_VARS[MODEL_STATES[i]].name, comp->x[i], t);
            return fail(comp);
        }
    }
    scatter_states(comp, comp->x);
    return fmi2OK;
}
#endif

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePrior) {
    ModelInstance *comp = c;
    (void)noSetFMUStatePrior;
    CS_ONLY(comp, "fmi2DoStep", STATE_STEP_COMPLETE);
    if (!(communicationStepSize > 0.0)) {
        log_error(comp, "fmi2DoStep: communicationStepSize must be > 0 s, got %g s.",
                  communicationStepSize);
        return fmi2Error;
    }
    if (fabs(currentCommunicationPoint - comp->time) > 1e-9 * fmax(1.0, fabs(comp->time))) {
        log_error(comp, "fmi2DoStep: currentCommunicationPoint %.17g s differs from the FMU's "
                  "time %.17g s; steps must follow each other without gaps.",
                  currentCommunicationPoint, comp->time);
        return fmi2Error;
    }
    if (advance(comp, currentCommunicationPoint, communicationStepSize) != fmi2OK)
        return fmi2Error;
    comp->time = currentCommunicationPoint + communicationStepSize;
    model_sample(comp);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ModelInstance *comp = c;
    CS_ONLY(comp, "fmi2CancelStep", STATE_STEP_COMPLETE);
    log_error(comp, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending, so there is no "
              "step to cancel.");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return not_supported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return not_supported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    return not_supported(c, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ModelInstance *comp = c;
    CS_ONLY(comp, "fmi2GetRealStatus", RUNNING | STATE_TERMINATED);
    if (s != fmi2LastSuccessfulTime || !value) return not_supported(c, "this fmi2GetRealStatus kind");
    *value = comp->time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    return not_supported(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s, (void)value;
    return not_supported(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    return not_supported(c, "fmi2GetStringStatus");
}
