/* Two-mass system (paper Sec. II), equations (2.1)-(2.2) as printed:
 *   m1 x1'' + (c1+c2) x1' + (k1+k2) x1 - c2 x2' - k2 x2 = -u1
 *   m2 x2'' + c2 x2' + k2 x2 - c2 x1' - k2 x1 = u1 + u2
 * u1 acts as an internal force pair between the masses, u2 on mass 2 alone.
 * The accelerometers read x1'' and x2'', including the direct feedthrough of u, plus
 * a real sensor's imperfections, all off by default: a bias and a relative scale
 * error per sensor and white noise drawn at each communication point.
 */
#include "model.h"

enum {
    V_M1, V_M2, V_K1, V_K2, V_C1, V_C2,
    V_ACC1_BIAS, V_ACC2_BIAS, V_ACC1_SCALE_ERROR, V_ACC2_SCALE_ERROR,
    V_ACC_NOISE_STD, V_ACC_NOISE_SEED,
    V_RK4_MAX_STEP,
    V_U1, V_U2,
    V_X1, V_X2, V_ACC1, V_ACC2,
    V_V1, V_V2, V_DER_X1, V_DER_X2, V_DER_V1, V_DER_V2,
    V_ACC1_NOISE, V_ACC2_NOISE,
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
    [V_ACC1_BIAS] = PARAMETER("acc1_bias", "m/s2", 0.0, "Bias of acc1"),
    [V_ACC2_BIAS] = PARAMETER("acc2_bias", "m/s2", 0.0, "Bias of acc2"),
    [V_ACC1_SCALE_ERROR] = PARAMETER("acc1_scale_error", NULL, 0.0,
                                     "Relative scale error e of acc1: reads (1+e) times true"),
    [V_ACC2_SCALE_ERROR] = PARAMETER("acc2_scale_error", NULL, 0.0,
                                     "Relative scale error e of acc2: reads (1+e) times true"),
    [V_ACC_NOISE_STD] = RANGED_PARAMETER("acc_noise_std", "m/s2", 0.0, 0.0, INFINITY,
                                         "Standard deviation of the white noise on acc1 and "
                                         "acc2, one sample per communication point "
                                         "(Co-Simulation only)"),
    [V_ACC_NOISE_SEED] = INT_PARAMETER("acc_noise_seed", 0.0, "Seed of the accelerometer noise"),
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
    [V_ACC1_NOISE] = LOCAL("acc1_noise", "m/s2", "Current noise sample on acc1"),
    [V_ACC2_NOISE] = LOCAL("acc2_noise", "m/s2", "Current noise sample on acc2"),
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
    seed_noise(comp, (uint64_t)(int64_t)comp->v[V_ACC_NOISE_SEED]);
}

void model_sample(ModelInstance *comp) {
    const double std = comp->v[V_ACC_NOISE_STD];
    comp->v[V_ACC1_NOISE] = std > 0.0 ? std * gaussian(comp) : 0.0;
    comp->v[V_ACC2_NOISE] = std > 0.0 ? std * gaussian(comp) : 0.0;
    comp->outputs_stale = 1;
}

void model_outputs(ModelInstance *comp) {
    double *v = comp->v, x[4], dx[4];
    for (int i = 0; i < 4; i++) x[i] = v[MODEL_STATES[i]];
    model_derivatives(v, x, dx);
    for (int i = 0; i < 4; i++) v[MODEL_DERIVATIVES[i]] = dx[i];
    v[V_ACC1] = (1.0 + v[V_ACC1_SCALE_ERROR]) * dx[2] + v[V_ACC1_BIAS] + v[V_ACC1_NOISE];
    v[V_ACC2] = (1.0 + v[V_ACC2_SCALE_ERROR]) * dx[3] + v[V_ACC2_BIAS] + v[V_ACC2_NOISE];
}
