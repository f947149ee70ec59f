/* What the FMI 2.0 glue (fmi2_glue.c) and the FMI 3.0 glue (fmi3_glue.c) do
 * alike, on the model contract (model.h): an instance's life cycle, the state
 * machine check, variable access with causality and range checks, FMU state
 * get/set, and the co-simulation step.  A glue's fmi* functions are thin
 * wrappers that convert its types and name themselves in every message.
 */
#ifndef LINKAGE_COSIM_INSTANCE_H
#define LINKAGE_COSIM_INSTANCE_H

#include "model.h"

#define ANY_STATE_BUT_ERROR                                                                    \
    (STATE_INSTANTIATED | STATE_INITIALIZATION | STATE_EVENT | STATE_CONTINUOUS_TIME |         \
     STATE_STEP_COMPLETE | STATE_TERMINATED)
/* Bits beside the states in a glue's table of allowed states: the function
 * belongs to one interface type, and the other type's instances refuse it. */
#define ME_FUNCTION (1u << 8)
#define CS_FUNCTION (1u << 9)

/* Each glue names the states as its standard does, indexed by MachineState's bit. */
extern const char *const STATE_NAMES[7];

/* The state machine check of every call, against the function's entry in the
 * glue's table: a NULL instance, the other interface type or a wrong state
 * refuses the call (1), logged with the function's name; the state is left as
 * it was, since a refused call changed nothing. */
int call_refused(ModelInstance *comp, const char *function, unsigned allowed);
/* A failure inside a call that may have changed the instance: enter the Error state. */
Status fail(ModelInstance *comp);

/* A new instance at the parameters' start values, or NULL after logging why
 * (empty name, wrong GUID / instantiation token, an interface the model lacks). */
ModelInstance *instance_new(const char *function, const char *name, const char *token,
                            InterfaceType type, int logging_on, LogMessage log_message,
                            void (*logger)(void), void *logger_environment);
void instance_free(ModelInstance *comp);
void instance_reset(ModelInstance *comp);
/* Terminated, except after an error: masters such as libcosim still end a failed
 * run with fmi*Terminate, which is accepted there and changes nothing (only a reset
 * or freeing the instance leaves Error). */
void terminate(ModelInstance *comp);
/* Check the parameters, compute the start state, leave initialization mode. */
Status exit_initialization(ModelInstance *comp, const char *function);
/* Bring outputs and derivative variables up to date before a read. */
Status ensure_outputs(ModelInstance *comp, const char *function);

void gather_states(const ModelInstance *comp, double *x);
void scatter_states(ModelInstance *comp, const double *x);

/* The C arrays of values the FMI functions take, one per FMI type and version. */
typedef enum { AS_DOUBLE, AS_INT32, AS_INT_BOOLEAN, AS_C_BOOL } ValueArray;

Status get_values(ModelInstance *comp, const char *function, const unsigned int vr[],
                  size_t nvr, ValueArray as, void *values);
Status set_values(ModelInstance *comp, const char *function, const unsigned int vr[],
                  size_t nvr, ValueArray as, const void *values);
/* Access to a type the model has no variables of: only nvr = 0 succeeds. */
Status no_variables(ModelInstance *comp, const char *function, const char *type, size_t nvr);

Status get_fmu_state(ModelInstance *comp, const char *function, void **state);
Status set_fmu_state(ModelInstance *comp, const char *function, const void *state);
void free_fmu_state(void **state);

/* One co-simulation step from t [s] over h [s]: RK4, or whole samples of a
 * sampled-data model; then the sample at the new communication point. */
Status do_step(ModelInstance *comp, const char *function, double t, double h);

#ifdef SAMPLE_CLOCK
/* One tick of a clocked model's sample clock, in Event Mode: the outputs u(k) from the
 * state and the inputs set for the tick (held until the next tick), then the state to
 * k + 1 (model_update).  A tick off the sample instants is refused. */
Status sample_tick(ModelInstance *comp, const char *function);
#endif

Status not_supported(ModelInstance *comp, const char *function);

#endif
