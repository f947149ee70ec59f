/* The contract between the shared FMI 2.0 glue (fmi2_glue.c) and one model.
 *
 * A model folder holds a single model.c that defines the variable table and
 * the physics functions declared below.  Everything FMI (state machine, value
 * references, logging, the RK4 co-simulation stepper, Model Exchange access)
 * lives in the glue, so no model repeats the plumbing.
 *
 * Every variable, whatever its FMI type, is stored as a double in
 * ModelInstance.v, indexed by its value reference (= its index in the table).
 * Integers and Booleans are exact in a double, which keeps one storage array.
 *
 * Sampled-data models (a discrete controller) have no continuous states: their
 * config.h defines SAMPLE_TIME [s].  They offer Co-Simulation only; fmi2DoStep
 * takes whole multiples of SAMPLE_TIME and calls model_update once per sample.
 * They set MODEL_N_STATES = 0 and need neither model_derivatives nor the
 * 'rk4_max_step' parameter.  If config.h also defines NO_DIRECT_FEEDTHROUGH, the
 * outputs depend on the discrete states only, and md_gen declares so, which lets
 * a master close a loop through a plant whose outputs depend on its inputs.
 */
#ifndef LINKAGE_COSIM_MODEL_H
#define LINKAGE_COSIM_MODEL_H

#include <stddef.h>
#include <stdint.h>
#include "fmi2Functions.h"
#include "config.h" /* generated per model: MODEL_IDENTIFIER, MODEL_GUID */

typedef enum { TYPE_REAL, TYPE_INTEGER, TYPE_BOOLEAN } VarType;
typedef enum { CAUSALITY_PARAMETER, CAUSALITY_INPUT, CAUSALITY_OUTPUT, CAUSALITY_LOCAL } Causality;

typedef struct {
    const char *name;
    VarType type;
    Causality causality;
    const char *unit;        /* NULL for dimensionless */
    double start;            /* used for parameters and inputs only */
    const char *description;
} VarInfo;

/* Table-building helpers, so a model's table reads as a list of facts. */
#define PARAMETER(n, u, s, d) {n, TYPE_REAL, CAUSALITY_PARAMETER, u, s, d}
#define INT_PARAMETER(n, s, d) {n, TYPE_INTEGER, CAUSALITY_PARAMETER, NULL, s, d}
#define BOOL_PARAMETER(n, s, d) {n, TYPE_BOOLEAN, CAUSALITY_PARAMETER, NULL, s, d}
#define INPUT(n, u, d) {n, TYPE_REAL, CAUSALITY_INPUT, u, 0.0, d}
#define OUTPUT(n, u, d) {n, TYPE_REAL, CAUSALITY_OUTPUT, u, 0.0, d}
#define LOCAL(n, u, d) {n, TYPE_REAL, CAUSALITY_LOCAL, u, 0.0, d}

typedef enum {
    STATE_INSTANTIATED = 1 << 0,
    STATE_INITIALIZATION = 1 << 1,
    STATE_EVENT = 1 << 2,
    STATE_CONTINUOUS_TIME = 1 << 3,
    STATE_STEP_COMPLETE = 1 << 4,
    STATE_TERMINATED = 1 << 5,
    STATE_ERROR = 1 << 6
} MachineState;

typedef struct {
    double *v;               /* all variables, indexed by value reference */
    double *x, *k1, *k2, *k3, *k4, *xtmp; /* RK4 scratch, n_states each */
    double time;             /* s */
    fmi2Type type;
    MachineState state;
    int outputs_stale;       /* outputs must be recomputed before a read */
    int start_pending;       /* initial state must be recomputed from parameters */
    int logging_on;
    uint64_t rng;            /* state of the noise generator (xorshift64*) */
    char *instance_name;
    const fmi2CallbackFunctions *callbacks;
} ModelInstance;

/* ---- provided by each model's model.c ---- */
extern const char MODEL_DESCRIPTION[];
extern const VarInfo MODEL_VARS[];
extern const int MODEL_N_VARS;
extern const int MODEL_STATES[];       /* value references of the states */
extern const int MODEL_DERIVATIVES[];  /* value references of their derivatives */
extern const int MODEL_N_STATES;
extern const double MODEL_STOP_TIME;   /* s, for the DefaultExperiment */
/* Value reference of the Real parameter 'rk4_max_step' [s]: the largest internal
 * RK4 step of fmi2DoStep, which every continuous model has. */
extern const int MODEL_VR_RK4_MAX_STEP;

/* Log and return fmi2Error for any parameter outside its physical range. */
fmi2Status model_check_parameters(ModelInstance *comp);
/* Write the initial states (at their value references) from the parameters. */
void model_start(ModelInstance *comp);
/* dx = f(x, inputs, parameters); x and dx ordered as MODEL_STATES. */
void model_derivatives(const double *v, const double *x, double *dx);
/* Compute all outputs and derivative variables from the states stored in v. */
void model_outputs(ModelInstance *comp);
/* Called at every communication point in co-simulation (e.g. draw sensor noise). */
void model_sample(ModelInstance *comp);
#ifdef SAMPLE_TIME
/* One sample of a sampled-data model: its discrete states from k to k+1, inputs
 * held.  Logs and returns fmi2Error if a state turns non-finite. */
fmi2Status model_update(ModelInstance *comp);
#endif

/* The declarations of a model with no continuous states (sampled data), made the
 * same way by each: its variable count and empty state lists (one unused entry,
 * since C has no empty arrays). */
#define NO_CONTINUOUS_STATES(n_vars)                                                       \
    const int MODEL_N_VARS = (n_vars);                                                     \
    const int MODEL_N_STATES = 0;                                                          \
    const int MODEL_STATES[1] = {-1};                                                      \
    const int MODEL_DERIVATIVES[1] = {-1}

/* ---- services of the glue for models ---- */
void log_error(ModelInstance *comp, const char *fmt, ...);
/* Standard normal sample from the instance's generator. */
double gaussian(ModelInstance *comp);
void seed_noise(ModelInstance *comp, uint64_t seed);

#endif
