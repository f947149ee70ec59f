/* The contract between one model and the shared FMI glue, for FMI 2.0 and 3.0.
 *
 * A model folder holds a single model.c that defines the variable table and
 * the physics functions declared below.  Everything FMI lives in the glue:
 * instance.c (what both versions do alike: state machine checks, variable
 * access, parameter ranges, FMU state, the step), rk4.c (the integrator), and
 * fmi2_glue.c or fmi3_glue.c (the functions of one FMI version).  This header
 * knows no FMI version, so one model.c builds both the FMI 2.0 and the FMI 3.0
 * FMU.
 *
 * Every variable, whatever its FMI type, is stored as a double in
 * ModelInstance.v, indexed by its value reference (= its index in the table).
 * Integers and Booleans are exact in a double, which keeps one storage array.
 * FMI 3.0 requires an independent variable: the glue adds 'time' [s] at value
 * reference MODEL_N_VARS, read-only.
 *
 * Sampled-data models (a discrete controller) have no continuous states: their
 * config.h defines SAMPLE_TIME [s].  They offer Co-Simulation only; a step
 * takes whole multiples of SAMPLE_TIME and calls model_update once per sample.
 * They set MODEL_N_STATES = 0 and need neither model_derivatives nor the
 * 'rk4_max_step' parameter.  If config.h also defines NO_DIRECT_FEEDTHROUGH, the
 * outputs depend on the discrete states only, and md_gen declares so, which lets
 * a master close a loop through a plant whose outputs depend on its inputs.
 *
 * If config.h also defines SAMPLE_CLOCK (FMI 3.0 only), the model samples at the
 * ticks of a periodic input clock at SAMPLE_TIME instead: in Event Mode, the master
 * activates the clock and calls fmi3UpdateDiscreteStates, which computes the outputs
 * from the inputs of the tick and updates the states; steps only move time on, the
 * outputs held.  The sample is then taken where the master ticks the clock, not where
 * its coupling happens to set the inputs.
 */
#ifndef LINKAGE_COSIM_MODEL_H
#define LINKAGE_COSIM_MODEL_H

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include "config.h" /* generated per model: MODEL_IDENTIFIER, MODEL_GUID */

/* The same values as fmi2Status and fmi3Status, so the glues return them as they are. */
typedef enum { STATUS_OK, STATUS_WARNING, STATUS_DISCARD, STATUS_ERROR, STATUS_FATAL } Status;

typedef enum { TYPE_REAL, TYPE_INTEGER, TYPE_BOOLEAN } VarType;
typedef enum { CAUSALITY_PARAMETER, CAUSALITY_INPUT, CAUSALITY_OUTPUT, CAUSALITY_LOCAL } Causality;

typedef struct {
    const char *name;
    VarType type;
    Causality causality;
    const char *unit;        /* NULL for dimensionless */
    double start;            /* used for parameters and inputs only */
    double min, max;         /* the valid range, inclusive, in the variable's unit */
    const char *description;
} VarInfo;

/* min = ABOVE_ZERO is "> 0": FMI's min is inclusive, and the smallest normal double
 * is the least value a physical quantity that must be positive can sensibly take. */
#define ABOVE_ZERO DBL_MIN

/* Table-building helpers, so a model's table reads as a list of facts. */
#define UNBOUNDED -INFINITY, INFINITY /* min, max of a variable without a range */
#define RANGED_PARAMETER(n, u, s, lo, hi, d) {n, TYPE_REAL, CAUSALITY_PARAMETER, u, s, lo, hi, d}
#define PARAMETER(n, u, s, d) {n, TYPE_REAL, CAUSALITY_PARAMETER, u, s, UNBOUNDED, d}
#define INT_PARAMETER(n, s, d) {n, TYPE_INTEGER, CAUSALITY_PARAMETER, NULL, s, UNBOUNDED, d}
#define BOOL_PARAMETER(n, s, d) {n, TYPE_BOOLEAN, CAUSALITY_PARAMETER, NULL, s, UNBOUNDED, d}
#define INPUT(n, u, d) {n, TYPE_REAL, CAUSALITY_INPUT, u, 0.0, UNBOUNDED, d}
#define OUTPUT(n, u, d) {n, TYPE_REAL, CAUSALITY_OUTPUT, u, 0.0, UNBOUNDED, d}
#define LOCAL(n, u, d) {n, TYPE_REAL, CAUSALITY_LOCAL, u, 0.0, UNBOUNDED, d}
/* The parameter every continuous model has, at MODEL_VR_RK4_MAX_STEP. */
#define RK4_MAX_STEP_PARAMETER                                                                 \
    RANGED_PARAMETER("rk4_max_step", "s", 1e-4, ABOVE_ZERO, INFINITY,                          \
                     "Largest internal RK4 step; each communication step is cut into equal "   \
                     "steps no longer than this")

/* The states of the FMI state machines; each glue names them as its standard does. */
typedef enum {
    STATE_INSTANTIATED = 1 << 0,
    STATE_INITIALIZATION = 1 << 1,
    STATE_EVENT = 1 << 2,
    STATE_CONTINUOUS_TIME = 1 << 3,
    STATE_STEP_COMPLETE = 1 << 4, /* FMI 3.0: Step Mode */
    STATE_TERMINATED = 1 << 5,
    STATE_ERROR = 1 << 6
} MachineState;

typedef enum { MODEL_EXCHANGE, CO_SIMULATION } InterfaceType;

typedef struct ModelInstance ModelInstance;

/* Hands one message to the importer's logger, whose type depends on the FMI version. */
typedef void (*LogMessage)(const ModelInstance *comp, Status status, const char *category,
                           const char *message);

struct ModelInstance {
    double *v;               /* all variables, indexed by value reference */
    double *x, *rk4_scratch; /* the states while stepping (n_states), RK4 stages (5 n_states) */
    double time;             /* s */
    double start_time;       /* s, of the experiment: sample instants count from it */
    InterfaceType type;
    MachineState state;
    int outputs_stale;       /* outputs must be recomputed before a read */
    int start_pending;       /* initial state must be recomputed from parameters */
    int logging_on;
    int clock_active;        /* SAMPLE_CLOCK: the sample clock ticks at this event */
    long ticks;              /* SAMPLE_CLOCK: ticks sampled, the index of the next one */
    uint64_t rng;            /* state of the noise generator (xorshift64*) */
    char *instance_name;
    LogMessage log_message;  /* set by the glue */
    void (*logger)(void);    /* the importer's logger, cast back to its type by log_message */
    void *logger_environment;
};

/* ---- provided by each model's model.c ---- */
extern const char MODEL_DESCRIPTION[];
extern const VarInfo MODEL_VARS[];
extern const int MODEL_N_VARS;
extern const int MODEL_STATES[];       /* value references of the states */
extern const int MODEL_DERIVATIVES[];  /* value references of their derivatives */
extern const int MODEL_N_STATES;
extern const double MODEL_STOP_TIME;   /* s, for the DefaultExperiment */
/* Value reference of the Real parameter 'rk4_max_step' [s]: the largest internal
 * RK4 step of a co-simulation step, which every continuous model has. */
extern const int MODEL_VR_RK4_MAX_STEP;

/* Log and return STATUS_ERROR for parameters that are invalid together or in a
 * way a range cannot say; the glue has checked every min/max of the table. */
Status model_check_parameters(ModelInstance *comp);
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
 * held.  Logs and returns STATUS_ERROR if a state turns non-finite. */
Status model_update(ModelInstance *comp);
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
