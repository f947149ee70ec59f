/* A discrete linear controller, exported from a controller file by
 * cosim/fmi/export.py (`cosim export-controller`):
 *
 *   x(k+1) = A x(k) + B v(k),   u(k) = C x(k) + D v(k),   sample time SAMPLE_TIME [s]
 *
 * v are the controller's inputs minus V_OFFSET (the accelerometers' rest reading),
 * u its outputs.  The generated controller.h holds
 * the matrices as compiled-in constants, the sizes and the variable table.  With
 * ROTATION, the first two accelerations in v are formed here from the linkage's
 * raw outputs by (6.14), so the FMU connects straight to TwoBarLinkage.fmu.
 * The states x are local variables in the glue's storage, so reset and FMU
 * state get/set cover them with no code here.
 */
#include <math.h>
#include "model.h"
#include "rotation.h"
#include "controller.h"

enum { V_INPUTS = 0, V_OUTPUTS = N_IN, V_STATES = N_IN + N_U, N_VARS = V_STATES + N_X };

const char MODEL_DESCRIPTION[] = CONTROLLER_DESCRIPTION;
const double MODEL_STOP_TIME = 10.0;
NO_CONTINUOUS_STATES(N_VARS);

const VarInfo MODEL_VARS[N_VARS] = {VAR_TABLE};

/* The controller's input vector v from the FMU's inputs. */
static void controller_inputs(const double *var, double *v) {
    for (int i = 0; i < N_V; i++)
        if (V_FROM_INPUT[i] >= 0) v[i] = var[V_INPUTS + V_FROM_INPUT[i]];
#if ROTATION /* inputs 0..3 are acc_n, acc_t, theta1, theta2 */
    rotate_614(var[V_INPUTS], var[V_INPUTS + 1], var[V_INPUTS + 2], var[V_INPUTS + 3],
               &v[V_Y_ACC1], &v[V_Y_ACC2]);
#endif
    /* + (-offset), as the Python StateSpaceBlock does: the same bits as v - offset */
    for (int i = 0; i < N_V; i++) v[i] += V_NEGATED_OFFSET[i];
}

Status model_check_parameters(ModelInstance *comp) { /* no parameters */
    (void)comp;
    return STATUS_OK;
}

void model_start(ModelInstance *comp) { /* the controller starts at rest */
    for (int i = 0; i < N_X; i++) comp->v[V_STATES + i] = 0.0;
}

void model_sample(ModelInstance *comp) { (void)comp; }

Status model_update(ModelInstance *comp) {
    double *var = comp->v, v[N_V], next[N_X];
    controller_inputs(var, v);
    for (int i = 0; i < N_X; i++) {
        double sum = 0.0;
        for (int j = 0; j < N_X; j++) sum += A[i][j] * var[V_STATES + j];
        for (int j = 0; j < N_V; j++) sum += B[i][j] * v[j];
        next[i] = sum;
    }
    for (int i = 0; i < N_X; i++) {
        if (!isfinite(next[i])) {
            for (int j = 0; j < N_IN; j++)
                if (!isfinite(var[V_INPUTS + j]))
                    log_error(comp, "Input '%s' is %g.", MODEL_VARS[V_INPUTS + j].name,
                              var[V_INPUTS + j]);
            log_error(comp, "fmi2DoStep: state '%s' became %g in the step from t = %.17g s; "
                      "an input is not finite or the loop has diverged.",
                      MODEL_VARS[V_STATES + i].name, next[i], comp->time);
            return STATUS_ERROR;
        }
    }
    for (int i = 0; i < N_X; i++) var[V_STATES + i] = next[i];
    return STATUS_OK;
}

void model_outputs(ModelInstance *comp) {
    double *var = comp->v;
#ifndef NO_DIRECT_FEEDTHROUGH
    double v[N_V];
    controller_inputs(var, v);
#endif
    for (int i = 0; i < N_U; i++) {
        double sum = 0.0;
        for (int j = 0; j < N_X; j++) sum += C[i][j] * var[V_STATES + j];
#ifndef NO_DIRECT_FEEDTHROUGH
        for (int j = 0; j < N_V; j++) sum += D[i][j] * v[j];
#endif
        var[V_OUTPUTS + i] = sum;
    }
}
