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
    [V_M1] = PARAMETER("m1", "kg", 1.0, "Mass 1"),
    [V_M2] = PARAMETER("m2", "kg", 2.0, "Mass 2"),
    [V_K1] = PARAMETER("k1", "N/m", 400.0, "Spring between the wall and mass 1"),
    [V_K2] = PARAMETER("k2", "N/m", 400.0, "Spring between mass 1 and mass 2"),
    [V_C1] = PARAMETER("c1", "N.s/m", 2.0, "Damper between the wall and mass 1"),
    [V_C2] = PARAMETER("c2", "N.s/m", 2.0, "Damper between mass 1 and mass 2"),
    [V_RK4_MAX_STEP] = PARAMETER("rk4_max_step", "s", 1e-4,
                                 "Largest internal RK4 step; each communication step is cut "
                                 "into equal steps no longer than this"),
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

static const struct { int vr; int strict; const char *rule; } RANGES[] = {
    {V_M1, 1, "a mass must be > 0"}, {V_M2, 1, "a mass must be > 0"},
    {V_K1, 0, "a stiffness must be >= 0"}, {V_K2, 0, "a stiffness must be >= 0"},
    {V_C1, 0, "a damping must be >= 0"}, {V_C2, 0, "a damping must be >= 0"}};

fmi2Status model_check_parameters(ModelInstance *comp) {
    for (unsigned i = 0; i < sizeof RANGES / sizeof RANGES[0]; i++) {
        const double p = comp->v[RANGES[i].vr];
        if (RANGES[i].strict ? !(p > 0.0) : !(p >= 0.0)) {
            log_error(comp, "Parameter '%s' = %g is invalid: %s.", MODEL_VARS[RANGES[i].vr].name,
                      p, RANGES[i].rule);
            return fmi2Error;
        }
    }
    return fmi2OK;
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
