/* The FMI-version-neutral part of the glue; see instance.h. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"
#ifndef SAMPLE_TIME
#include "rk4.h"
#endif

#define MESSAGE_SIZE 512

/* ------------------------------------------------------------------ logging */

void log_error(ModelInstance *comp, const char *fmt, ...) {
    char message[MESSAGE_SIZE];
    va_list args;
    if (!comp || !comp->log_message || !comp->logger) return;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    /* Some importers format the message again: a lone '%' must not survive. */
    for (char *p = message; *p; p++)
        if (*p == '%') *p = '#';
    comp->log_message(comp, STATUS_ERROR, "logStatusError", message);
}

static const char *state_name(MachineState s) {
    int bit = 0;
    while (bit < 6 && !(s & (1 << bit))) bit++;
    return STATE_NAMES[bit];
}

int call_refused(ModelInstance *comp, const char *function, unsigned allowed) {
    if (!comp) return 1;
    if ((allowed & ME_FUNCTION) && comp->type != MODEL_EXCHANGE) {
        log_error(comp, "%s is a Model Exchange function; this instance is Co-Simulation.",
                  function);
        return 1;
    }
    if ((allowed & CS_FUNCTION) && comp->type != CO_SIMULATION) {
        log_error(comp, "%s is a Co-Simulation function; this instance is Model Exchange.",
                  function);
        return 1;
    }
    if (!(comp->state & allowed)) {
        log_error(comp, "%s must not be called in state %s.", function, state_name(comp->state));
        return 1;
    }
    return 0;
}

Status fail(ModelInstance *comp) {
    comp->state = STATE_ERROR;
    return STATUS_ERROR;
}

Status not_supported(ModelInstance *comp, const char *function) {
    log_error(comp, "%s is not supported by " MODEL_IDENTIFIER ".", function);
    return STATUS_ERROR;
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

void gather_states(const ModelInstance *comp, double *x) {
    for (int i = 0; i < MODEL_N_STATES; i++) x[i] = comp->v[MODEL_STATES[i]];
}

void scatter_states(ModelInstance *comp, const double *x) {
    for (int i = 0; i < MODEL_N_STATES; i++) comp->v[MODEL_STATES[i]] = x[i];
    comp->outputs_stale = 1;
}

static void load_start_values(ModelInstance *comp) {
    for (int vr = 0; vr < MODEL_N_VARS; vr++) comp->v[vr] = MODEL_VARS[vr].start;
    comp->outputs_stale = 1;
    comp->start_pending = 1;
}

/* "m1 > 0 kg", "x >= 1 m and <= 2 m": the variable's range from its min and max. */
static void describe_range(const VarInfo *var, char *text, size_t size) {
    const char *unit = var->unit ? var->unit : "";
    const char *space = var->unit ? " " : "";
    int n = snprintf(text, size, "%s", var->name);
    if (var->min == ABOVE_ZERO)
        n += snprintf(text + n, size - (size_t)n, " > 0%s%s", space, unit);
    else if (var->min > -INFINITY)
        n += snprintf(text + n, size - (size_t)n, " >= %g%s%s", var->min, space, unit);
    if (var->max < INFINITY)
        snprintf(text + n, size - (size_t)n, "%s <= %g%s%s", var->min > -INFINITY ? " and" : "",
                 var->max, space, unit);
}

/* A value for a parameter or an input, refused with the reason: a parameter must
 * be finite, and either must lie in the table's [min, max]. */
static int bad_value(ModelInstance *comp, const char *function, int vr, double value) {
    const VarInfo *var = &MODEL_VARS[vr];
    char range[160];
    if (var->causality == CAUSALITY_PARAMETER && !isfinite(value)) {
        log_error(comp, "%s: parameter '%s' is not a finite number (%g).", function, var->name,
                  value);
        return 1;
    }
    /* a NaN input passes: the model reports it (LqgController) */
    if (!(value < var->min || value > var->max)) return 0;
    describe_range(var, range, sizeof range);
    log_error(comp, "%s: %s '%s' = %g%s%s is out of range; the model description says %s.",
              function, var->causality == CAUSALITY_PARAMETER ? "parameter" : "input",
              var->name, value, var->unit ? " " : "", var->unit ? var->unit : "", range);
    return 1;
}

/* Mark the outputs for recomputing before the next read; a clocked model's outputs,
 * once initialized, change only at its clock's ticks (sample_tick) and hold between. */
static void outputs_may_change(ModelInstance *comp) {
#ifdef SAMPLE_CLOCK
    if (!(comp->state & (STATE_INSTANTIATED | STATE_INITIALIZATION))) return;
#endif
    comp->outputs_stale = 1;
}

/* Check the parameters and compute the initial state, once per change. */
static Status ensure_started(ModelInstance *comp, const char *function) {
    if (!comp->start_pending) return STATUS_OK;
    for (int vr = 0; vr < MODEL_N_VARS; vr++)
        if (MODEL_VARS[vr].causality <= CAUSALITY_INPUT && /* a parameter or an input */
            bad_value(comp, function, vr, comp->v[vr]))
            return STATUS_ERROR;
    if (model_check_parameters(comp) != STATUS_OK) return STATUS_ERROR;
    model_start(comp);
    comp->start_pending = 0;
    comp->outputs_stale = 1;
    return STATUS_OK;
}

Status ensure_outputs(ModelInstance *comp, const char *function) {
    if (comp->state & (STATE_INSTANTIATED | STATE_INITIALIZATION))
        if (ensure_started(comp, function) != STATUS_OK) return STATUS_ERROR;
    if (comp->outputs_stale) {
        model_outputs(comp);
        comp->outputs_stale = 0;
    }
    return STATUS_OK;
}

Status exit_initialization(ModelInstance *comp, const char *function) {
    if (ensure_started(comp, function) != STATUS_OK) return fail(comp);
    if (comp->type == CO_SIMULATION) model_sample(comp);
    comp->outputs_stale = 1;
    comp->state = comp->type == CO_SIMULATION ? STATE_STEP_COMPLETE : STATE_EVENT;
    return STATUS_OK;
}

/* ------------------------------------------------------------- life cycle */

ModelInstance *instance_new(const char *function, const char *name, const char *token,
                            InterfaceType type, int logging_on, LogMessage log_message,
                            void (*logger)(void), void *logger_environment) {
    ModelInstance probe = {0}, *comp;
    probe.log_message = log_message;
    probe.logger = logger;
    probe.logger_environment = logger_environment;
    probe.instance_name = (char *)(name ? name : "?");
    if (!name || !*name) {
        log_error(&probe, "%s: instanceName must be a non-empty string.", function);
        return NULL;
    }
    if (!token || strcmp(token, MODEL_GUID) != 0) {
        log_error(&probe, "%s: the GUID (FMI 3.0: instantiationToken) '%s' does not match "
                  "this binary's GUID '%s'. The modelDescription.xml and the binary come from "
                  "different builds of " MODEL_IDENTIFIER ": rebuild the FMU.", function,
                  token ? token : "(null)", MODEL_GUID);
        return NULL;
    }
    if (type != MODEL_EXCHANGE && type != CO_SIMULATION) {
        log_error(&probe, "%s: unknown interface type %d.", function, (int)type);
        return NULL;
    }
#ifdef SAMPLE_TIME
    if (type != CO_SIMULATION) {
        log_error(&probe, "%s: " MODEL_IDENTIFIER " is a sampled-data system and offers "
                  "Co-Simulation only.", function);
        return NULL;
    }
#endif
    comp = calloc(1, sizeof *comp);
    if (!comp) return NULL;
    *comp = probe;
    comp->v = calloc((size_t)MODEL_N_VARS, sizeof(double));
    /* x and the RK4 stages; +1: calloc(0) may be NULL */
    comp->x = calloc(6 * (size_t)MODEL_N_STATES + 1, sizeof(double));
    comp->instance_name = malloc(strlen(name) + 1);
    if (!comp->v || !comp->x || !comp->instance_name) {
        free(comp->v), free(comp->x), free(comp->instance_name), free(comp);
        return NULL;
    }
    strcpy(comp->instance_name, name);
    comp->rk4_scratch = comp->x + MODEL_N_STATES;
    comp->type = type;
    comp->logging_on = logging_on;
    comp->state = STATE_INSTANTIATED;
    load_start_values(comp);
    return comp;
}

void instance_free(ModelInstance *comp) {
    if (!comp) return;
    free(comp->v);
    free(comp->x);
    free(comp->instance_name);
    free(comp);
}

void terminate(ModelInstance *comp) {
    if (comp->state != STATE_ERROR) comp->state = STATE_TERMINATED;
}

void instance_reset(ModelInstance *comp) {
    comp->time = comp->start_time = 0.0;
    comp->state = STATE_INSTANTIATED;
    comp->clock_active = 0, comp->ticks = 0;
    load_start_values(comp);
}

/* ------------------------------------------------------- variable access */

static VarType type_of(ValueArray as) {
    return as == AS_DOUBLE ? TYPE_REAL : as == AS_INT32 ? TYPE_INTEGER : TYPE_BOOLEAN;
}

static int bad_vr(ModelInstance *comp, const char *function, unsigned int vr, VarType type) {
    if (vr >= (unsigned int)MODEL_N_VARS || MODEL_VARS[vr].type != type) {
        log_error(comp, "%s: " MODEL_IDENTIFIER " has no variable of this type at value "
                  "reference %u.", function, vr);
        return 1;
    }
    return 0;
}

/* Parameters may be set before initialization ends, inputs at any time. */
static int not_settable(ModelInstance *comp, const char *function, unsigned int vr) {
    const VarInfo *var = &MODEL_VARS[vr];
    if (var->causality == CAUSALITY_INPUT) return 0;
    if (var->causality == CAUSALITY_PARAMETER &&
        (comp->state & (STATE_INSTANTIATED | STATE_INITIALIZATION)))
        return 0;
    if (var->causality == CAUSALITY_PARAMETER)
        log_error(comp, "%s: parameter '%s' is fixed and can only be set before "
                  "initialization mode ends.", function, var->name);
    else
        log_error(comp, "%s: '%s' is an %s and cannot be set; only parameters and inputs can.",
                  function, var->name,
                  var->causality == CAUSALITY_OUTPUT ? "output" : "internal variable");
    return 1;
}

static double load(ValueArray as, const void *values, size_t i) {
    switch (as) {
    case AS_DOUBLE: return ((const double *)values)[i];
    case AS_INT32: return ((const int32_t *)values)[i];
    case AS_INT_BOOLEAN: return ((const int *)values)[i] ? 1.0 : 0.0;
    default: return ((const _Bool *)values)[i] ? 1.0 : 0.0;
    }
}

static void store(ValueArray as, void *values, size_t i, double v) {
    switch (as) {
    case AS_DOUBLE: ((double *)values)[i] = v; break;
    case AS_INT32: ((int32_t *)values)[i] = (int32_t)v; break;
    case AS_INT_BOOLEAN: ((int *)values)[i] = v != 0.0; break;
    default: ((_Bool *)values)[i] = v != 0.0;
    }
}

Status get_values(ModelInstance *comp, const char *function, const unsigned int vr[],
                  size_t nvr, ValueArray as, void *values) {
    if (nvr > 0 && (!vr || !values)) {
        log_error(comp, "%s: vr or value is NULL.", function);
        return STATUS_ERROR;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (as == AS_DOUBLE && vr[i] == (unsigned int)MODEL_N_VARS) { /* FMI 3.0's 'time' */
            store(as, values, i, comp->time);
            continue;
        }
        if (bad_vr(comp, function, vr[i], type_of(as))) return STATUS_ERROR;
        if (MODEL_VARS[vr[i]].causality >= CAUSALITY_OUTPUT &&
            ensure_outputs(comp, function) != STATUS_OK)
            return STATUS_ERROR;
        store(as, values, i, comp->v[vr[i]]);
    }
    return STATUS_OK;
}

Status set_values(ModelInstance *comp, const char *function, const unsigned int vr[],
                  size_t nvr, ValueArray as, const void *values) {
    if (nvr > 0 && (!vr || !values)) {
        log_error(comp, "%s: vr or value is NULL.", function);
        return STATUS_ERROR;
    }
    for (size_t i = 0; i < nvr; i++) {
        const double value = load(as, values, i);
        if (bad_vr(comp, function, vr[i], type_of(as)) || not_settable(comp, function, vr[i]) ||
            bad_value(comp, function, (int)vr[i], value))
            return STATUS_ERROR;
        comp->v[vr[i]] = value;
        if (MODEL_VARS[vr[i]].causality == CAUSALITY_PARAMETER) comp->start_pending = 1;
    }
    outputs_may_change(comp);
    return STATUS_OK;
}

Status no_variables(ModelInstance *comp, const char *function, const char *type, size_t nvr) {
    if (nvr == 0) return STATUS_OK;
    log_error(comp, "%s: " MODEL_IDENTIFIER " has no %s variables.", function, type);
    return STATUS_ERROR;
}

/* ------------------------------------------------------------- FMU state */

typedef struct {
    double *v;
    double time;
    MachineState state;
    uint64_t rng;
    int start_pending, outputs_stale, clock_active;
    long ticks;
} SavedState;

Status get_fmu_state(ModelInstance *comp, const char *function, void **state) {
    SavedState *s;
    if (!state) return STATUS_ERROR;
    s = *state;
    if (!s) {
        s = calloc(1, sizeof *s);
        if (s) s->v = calloc((size_t)MODEL_N_VARS, sizeof(double));
        if (!s || !s->v) {
            free(s);
            log_error(comp, "%s: out of memory.", function);
            return STATUS_ERROR;
        }
    }
    memcpy(s->v, comp->v, (size_t)MODEL_N_VARS * sizeof(double));
    s->time = comp->time;
    s->state = comp->state;
    s->rng = comp->rng;
    s->start_pending = comp->start_pending;
    s->outputs_stale = comp->outputs_stale; /* a clocked model's outputs are held ones */
    s->clock_active = comp->clock_active;
    s->ticks = comp->ticks;
    *state = s;
    return STATUS_OK;
}

Status set_fmu_state(ModelInstance *comp, const char *function, const void *state) {
    const SavedState *s = state;
    if (!s) {
        log_error(comp, "%s: the FMU state is NULL.", function);
        return STATUS_ERROR;
    }
    memcpy(comp->v, s->v, (size_t)MODEL_N_VARS * sizeof(double));
    comp->time = s->time;
    comp->state = s->state;
    comp->rng = s->rng;
    comp->start_pending = s->start_pending;
    comp->outputs_stale = s->outputs_stale;
    comp->clock_active = s->clock_active;
    comp->ticks = s->ticks;
    return STATUS_OK;
}

void free_fmu_state(void **state) {
    SavedState *s = *state;
    if (s) free(s->v);
    free(s);
    *state = NULL;
}

/* ----------------------------------------------------------- Co-Simulation */

#ifdef SAMPLE_TIME
/* How far, in sample times, a step's end (or a clock's tick) may lie from a sample instant.  A master
 * that keeps time as a running float sum (t += h, as OMSimulator does) ends its
 * steps off the grid by 8.7e-6 samples after a minute at 10 kHz (7.2e-5 with steps
 * of h (1 +- 1e-7)), and may cut its last step to reach the stop time; a master
 * sampling at another rate is off by a large fraction of a sample at once. */
#define SAMPLE_PHASE_TOLERANCE 1e-3

/* The sample instants are start_time + k * SAMPLE_TIME, counted from the master's
 * time, never from a sum of steps, so no drift accumulates.  A step from t to t + h
 * runs the samples k(t) ... k(t + h) - 1, its inputs held: none for a residual
 * step far below the sample time.  A step that does not end on a sample instant is
 * refused rather than rounded, since a controller sampled off its design rate is a
 * different controller. */
static double sample_index(const ModelInstance *comp, double t) {
    return (t - comp->start_time) / SAMPLE_TIME;
}

#ifdef SAMPLE_CLOCK
/* A clocked model samples at its clock's ticks in Event Mode (sample_tick), so a step
 * only moves time on, its outputs held, whatever its length. */
static Status advance(ModelInstance *comp, const char *function, double t, double h) {
    /* a step past a sample instant not ticked would skip a sample: the wrong controller */
    if (sample_index(comp, t + h) > (double)comp->ticks + SAMPLE_PHASE_TOLERANCE) {
        log_error(comp, "%s at t = %.17g s: the step of %.17g s passes the sample instant "
                  "%.17g s, where the sample clock did not tick (tick it at start time + k * "
                  "%.17g s, each in Event Mode, before stepping past it).", function, t, h,
                  comp->start_time + (double)comp->ticks * SAMPLE_TIME, SAMPLE_TIME);
        return STATUS_ERROR;
    }
    return STATUS_OK;
}

Status sample_tick(ModelInstance *comp, const char *function) {
    const double k = sample_index(comp, comp->time);
    if (fabs(k - floor(k + 0.5)) > SAMPLE_PHASE_TOLERANCE) {
        log_error(comp, "%s at t = %.17g s: the sample clock ticked %.3g sample times from "
                  "the nearest sample instant (start time + k * %.17g s; at most %g allowed); "
                  "its ticks are periodic at the sample time.", function, comp->time,
                  fabs(k - floor(k + 0.5)), SAMPLE_TIME, SAMPLE_PHASE_TOLERANCE);
        return fail(comp);
    }
    if ((long)floor(k + 0.5) != comp->ticks) { /* each instant once, none skipped */
        log_error(comp, "%s at t = %.17g s: the sample clock ticked at sample %ld, but the "
                  "next sample is %ld; it ticks once at each sample instant.", function,
                  comp->time, (long)floor(k + 0.5), comp->ticks);
        return fail(comp);
    }
    model_outputs(comp); /* u(k) from x(k) and the inputs at the tick, held until the next */
    comp->outputs_stale = 0;
    comp->ticks++;
    return model_update(comp) == STATUS_OK ? STATUS_OK : fail(comp);
}
#else
static Status advance(ModelInstance *comp, const char *function, double t, double h) {
    const double end = sample_index(comp, t + h);
    const double n = floor(end + 0.5) - floor(sample_index(comp, t) + 0.5);
    if (fabs(end - floor(end + 0.5)) > SAMPLE_PHASE_TOLERANCE || n < 0) {
        log_error(comp, "%s at t = %.17g s: the step of %.17g s ends at %.17g s, %.3g sample "
                  "times from the nearest sample instant of " MODEL_IDENTIFIER " (start time "
                  "+ k * %.17g s; at most %g allowed); step by n * %.17g s with n = 1, 2, ...",
                  function, t, h, t + h, fabs(end - floor(end + 0.5)), SAMPLE_TIME,
                  SAMPLE_PHASE_TOLERANCE, SAMPLE_TIME);
        return STATUS_ERROR;
    }
    for (long i = 0; i < (long)n; i++) {
        comp->outputs_stale = 1;
        if (model_update(comp) != STATUS_OK) return fail(comp);
    }
    return STATUS_OK;
}
#endif
#else
/* The most RK4 steps one communication step may take: beyond it a tiny rk4_max_step
 * would stall the master for hours (or overflow the step count) instead of failing. */
#define MAX_INTERNAL_STEPS 1e6

static Status advance(ModelInstance *comp, const char *function, double t, double h) {
    const double max_step = comp->v[MODEL_VR_RK4_MAX_STEP];
    if (!(h / max_step <= MAX_INTERNAL_STEPS)) {
        log_error(comp, "%s at t = %.17g s: rk4_max_step = %g s would take %.3g internal "
                  "steps in this step of %g s; at most %g are taken, so give rk4_max_step "
                  ">= %g s.", function, t, max_step, ceil(h / max_step), h,
                  MAX_INTERNAL_STEPS, h / MAX_INTERNAL_STEPS);
        return STATUS_ERROR;
    }
    gather_states(comp, comp->x);
    rk4_advance(model_derivatives, comp->v, MODEL_N_STATES, comp->x, h, max_step,
                comp->rk4_scratch);
    for (int i = 0; i < MODEL_N_STATES; i++) {
        if (!isfinite(comp->x[i])) {
            log_error(comp, "%s: state '%s' became %g in the step from t = %.17g s; the model "
                      "diverged (check the gains, inputs and step size).", function,
                      MODEL_VARS[MODEL_STATES[i]].name, comp->x[i], t);
            return fail(comp);
        }
    }
    scatter_states(comp, comp->x);
    return STATUS_OK;
}
#endif

Status do_step(ModelInstance *comp, const char *function, double t, double h) {
    if (!(h > 0.0)) {
        log_error(comp, "%s: communicationStepSize must be > 0 s, got %g s.", function, h);
        return STATUS_ERROR;
    }
    if (fabs(t - comp->time) > 1e-9 * fmax(1.0, fabs(comp->time))) {
        log_error(comp, "%s: currentCommunicationPoint %.17g s differs from the FMU's time "
                  "%.17g s; steps must follow each other without gaps.", function, t,
                  comp->time);
        return STATUS_ERROR;
    }
    if (advance(comp, function, t, h) != STATUS_OK) return STATUS_ERROR;
    comp->time = t + h;
    model_sample(comp);
    return STATUS_OK;
}
