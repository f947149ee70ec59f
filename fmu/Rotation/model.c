/* The accelerometer rotation (6.14) as an FMU, for SSP packages of systems that
 * hold a rotation block (`cosim export-ssp`, cosim/files/ssp_export.py).
 *
 * Inputs acc_n, acc_t, theta1, theta2; outputs y_acc1, y_acc2, computed from the
 * inputs whenever they are read (direct feedthrough), by the same C function as
 * the master's C loop.  A sampled-data model of no state: SAMPLE_TIME is the
 * system's step, so a master steps it as it steps the rest.  The generated
 * ports.h holds the variable table, from controllers/rotation.py.
 */
#include "model.h"
#include "rotation.h"
#include "ports.h"

enum { V_ACC_N, V_ACC_T, V_THETA1, V_THETA2, V_Y_ACC1, V_Y_ACC2, N_VARS };

const char MODEL_DESCRIPTION[] = "The accelerometer rotation (6.14): (acc_n, acc_t) along "
                                 "and across link 2 into Cartesian (y_acc1, y_acc2)";
const double MODEL_STOP_TIME = STOP_TIME;
NO_CONTINUOUS_STATES(N_VARS);
const VarInfo MODEL_VARS[N_VARS] = {VAR_TABLE};

Status model_check_parameters(ModelInstance *comp) { (void)comp; return STATUS_OK; }
void model_start(ModelInstance *comp) { (void)comp; }
void model_sample(ModelInstance *comp) { (void)comp; }
Status model_update(ModelInstance *comp) { (void)comp; return STATUS_OK; }

void model_outputs(ModelInstance *comp) {
    double *v = comp->v;
    rotate_614(v[V_ACC_N], v[V_ACC_T], v[V_THETA1], v[V_THETA2], &v[V_Y_ACC1], &v[V_Y_ACC2]);
}
