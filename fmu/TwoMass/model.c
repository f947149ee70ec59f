/* Two-mass system (paper Sec. II), equations (2.1)-(2.2) as printed:
 *   m1 x1'' + (c1+c2) x1' + (k1+k2) x1 - c2 x2' - k2 x2 = -u1
 *   m2 x2'' + c2 x2' + k2 x2 - c2 x1' - k2 x1 = u1 + u2
 * u1 acts as an internal force pair between the masses, u2 on mass 2 alone.
 * The accelerometers read x1'' and x2'', including the direct feedthrough of u.
 */
#include "model.h"

enum {
    V_M1, V_M2, V_K1, V_K2, V_C1, V_C2, V_RK4_MAX_STEP,
    V_U1, V_U2,
    V_X1, V_X2, V_ACC1, V_ACC2,
    V_V1, V_V2, V_DER_X1, V_DER_X2, V_DER_V1, V_DER_V2,
    N_VARS
};

const char MODEL_DESCRIPTION[] =
    "Two masses on springs and dampers with accelerometers; Chandrasekar and Bernstein, Sec. II";
const double MODEL_STOP_TIME = 10.0;
const int MODEL_N_VARS = N_VARS;
const int MODEL_VR_RK4_MAX_STEP = V_RK4_MAX_STEP;
const int MODEL_STATES[] = {V_X1, V_X2, V_V1, V_V2};
const int MODEL_DERIVATIVES[] = {V_DER_X1, V_DER_X2, V_DER_V1, V_DER_V2};
const int MODEL_N_STATES = 4;

const VarInfo MODEL_VARS[N_VARS] = {
    [V_M1] = RANGED_PARAMETER("m1", "kg", 1.0, ABOVE_ZERO, INFINITY, "Mass 1"),
    [V_M2] = RANGED_PARAMETER("m2", "kg", 2.0, ABOVE_ZERO, INFINITY, "Mass 2"),
    [V_K1] = RANGED_PARAMETER("k1", "N/m", 400.0, 0.0, INFINITY,
                              "Spring between the wall and mass 1"),
    [V_K2] = RANGED_PARAMETER("k2", "N/m", 400.0, 0.0, INFINITY,
                              "Spring between mass 1 and mass 2"),
    [V_C1] = RANGED_PARAMETER("c1", "N.s/m", 2.0, 0.0, INFINITY,
                              "Damper between the wall and mass 1"),
    [V_C2] = RANGED_PARAMETER("c2", "N.s/m", 2.0, 0.0, INFINITY,
                              "Damper between mass 1 and mass 2"),
    [V_RK4_MAX_STEP] = RK4_MAX_STEP_PARAMETER,
    [V_U1] = INPUT("u1", "N", "Force pair: -u1 on mass 1, +u1 on mass 2"),
    [V_U2] = INPUT("u2", "N", "Force on mass 2"),
    [V_X1] = OUTPUT("x1", "m", "Position of mass 1"),
    [V_X2] = OUTPUT("x2", "m", "Position of mass 2"),
    [V_ACC1] = OUTPUT("acc1", "m/s2", "Accelerometer on mass 1"),
    [V_ACC2] = OUTPUT("acc2", "m/s2", "Accelerometer on mass 2"),
    [V_V1] = LOCAL("v1", "m/s", "Velocity of mass 1"),
    [V_V2] = LOCAL("v2", "m/s", "Velocity of mass 2"),
    [V_DER_X1] = LOCAL("der(x1)", "m/s", NULL),
    [V_DER_X2] = LOCAL("der(x2)", "m/s", NULL),
    [V_DER_V1] = LOCAL("der(v1)", "m/s2", NULL),
    [V_DER_V2] = LOCAL("der(v2)", "m/s2", NULL),
};

void model_derivatives(const double *v, const double *x, double *dx) {
    const double k2 = v[V_K2], c2 = v[V_C2];
    const double spring2 = k2 * (x[1] - x[0]) + c2 * (x[3] - x[2]); /* on mass 1, N */
    dx[0] = x[2];
    dx[1] = x[3];
    dx[2] = (-v[V_K1] * x[0] - v[V_C1] * x[2] + spring2 - v[V_U1]) / v[V_M1];
    dx[3] = (-spring2 + v[V_U1] + v[V_U2]) / v[V_M2];
}

Status model_check_parameters(ModelInstance *comp) { /* the table's ranges say it all */
    (void)comp;
    return STATUS_OK;
}

void model_start(ModelInstance *comp) { /* at rest at the origin */
    for (int i = 0; i < 4; i++) comp->v[MODEL_STATES[i]] = 0.0;
}

void model_sample(ModelInstance *comp) { (void)comp; }

void model_outputs(ModelInstance *comp) {
    double *v = comp->v, x[4], dx[4];
    for (int i = 0; i < 4; i++) x[i] = v[MODEL_STATES[i]];
    model_derivatives(v, x, dx);
    for (int i = 0; i < 4; i++) v[MODEL_DERIVATIVES[i]] = dx[i];
    v[V_ACC1] = dx[2];
    v[V_ACC2] = dx[3];
}
