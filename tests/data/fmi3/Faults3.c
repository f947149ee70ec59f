/* Faults3: an FMI 3.0 test FMU for the master's error paths, and nothing else.
 *
 * Its physics is the least a plant can have: one integrator, x' = u1 + u2, on
 * the shared glue (fmu/glue, FMI 3.0).  The bundled plants cover everything
 * else; what they cannot show is a step that fails, asks to terminate or
 * returns early, since the glue never does the last two.  So this file also
 * wraps the glue's fmi3DoStep: build_faults3.py renames the glue's symbol to
 * glue_fmi3DoStep (objcopy), and the fmi3DoStep below injects the fault that
 * fault_kind selects in the step that passes fault_time [s].
 */
#include "fmi3Functions.h"
#include "instance.h"

enum { V_FAULT_TIME, V_FAULT_KIND, V_RK4_MAX_STEP, V_U1, V_U2, V_X, V_DER_X, N_VARS };
enum { FAULT_NONE, FAULT_ERROR, FAULT_TERMINATE, FAULT_EARLY_RETURN };

const char MODEL_DESCRIPTION[] =
    "An integrator x' = u1 + u2 with injectable step faults (test FMU)";
const double MODEL_STOP_TIME = 1.0;
const int MODEL_N_VARS = N_VARS;
const int MODEL_VR_RK4_MAX_STEP = V_RK4_MAX_STEP;
const int MODEL_STATES[] = {V_X};
const int MODEL_DERIVATIVES[] = {V_DER_X};
const int MODEL_N_STATES = 1;

const VarInfo MODEL_VARS[N_VARS] = {
    [V_FAULT_TIME] = PARAMETER("fault_time", "s", 0.0,
                               "The step that passes this time shows fault_kind"),
    [V_FAULT_KIND] = INT_PARAMETER("fault_kind", 0.0, "0: none, 1: fmi3DoStep returns fmi3Error, "
                                   "2: terminateSimulation, 3: early return at fault_time"),
    [V_RK4_MAX_STEP] = RK4_MAX_STEP_PARAMETER,
    [V_U1] = INPUT("u1", "m/s", "First rate"),
    [V_U2] = INPUT("u2", "m/s", "Second rate"),
    [V_X] = OUTPUT("x", "m", "The integral of u1 + u2"),
    [V_DER_X] = LOCAL("der(x)", "m/s", NULL),
};

void model_derivatives(const double *v, const double *x, double *dx) {
    (void)x;
    dx[0] = v[V_U1] + v[V_U2];
}

/* A check across two parameters, so the master's initialization error path has a cause. */
Status model_check_parameters(ModelInstance *comp) {
    if (comp->v[V_FAULT_KIND] == FAULT_NONE || comp->v[V_FAULT_TIME] > 0.0) return STATUS_OK;
    log_error(comp, "fault_kind %d needs a fault_time > 0 s, got %g s.",
              (int)comp->v[V_FAULT_KIND], comp->v[V_FAULT_TIME]);
    return STATUS_ERROR;
}
void model_start(ModelInstance *comp) { comp->v[V_X] = 0.0; }
void model_sample(ModelInstance *comp) { (void)comp; }
void model_outputs(ModelInstance *comp) { comp->v[V_DER_X] = comp->v[V_U1] + comp->v[V_U2]; }

/* fmu/glue/fmi3_glue.c's fmi3DoStep, renamed when this FMU is built. */
fmi3Status glue_fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h,
                           fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                           fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                           fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime);

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    ModelInstance *comp = instance;
    fmi3Status status;
    int fault;
    if (!comp || comp->state != STATE_STEP_COMPLETE) /* the glue refuses it */
        return glue_fmi3DoStep(instance, t, h, noSetFMUStatePriorToCurrentPoint,
                               eventHandlingNeeded, terminateSimulation, earlyReturn,
                               lastSuccessfulTime);
    fault = comp->v[V_FAULT_TIME] < t + h ? (int)comp->v[V_FAULT_KIND] : FAULT_NONE;
    if (fault == FAULT_ERROR) {
        log_error(comp, "Injected fault: fmi3DoStep fails in the step past fault_time = %g s.",
                  comp->v[V_FAULT_TIME]);
        return (fmi3Status)fail(comp);
    }
    /* An early return although the master did not allow it, on purpose: the
     * master must notice an FMU that stops short of the communication point. */
    if (fault == FAULT_EARLY_RETURN) h = comp->v[V_FAULT_TIME] - t;
    status = h > 0.0 ? glue_fmi3DoStep(instance, t, h, noSetFMUStatePriorToCurrentPoint,
                                       eventHandlingNeeded, terminateSimulation, earlyReturn,
                                       lastSuccessfulTime)
                     : fmi3OK;
    *eventHandlingNeeded = fmi3False;
    *earlyReturn = fault == FAULT_EARLY_RETURN;
    *terminateSimulation = fault == FAULT_TERMINATE;
    *lastSuccessfulTime = comp->time;
    return status;
}
