/* Two-bar linkage with two PID joint loops (paper Sec. VI).
 *
 * Point masses m1, m2 at the ends of massless links a1, a2 in a vertical plane,
 * frictionless joints: M(Θ)Θ'' + V(Θ,Θ') + G(Θ) = τ  (Lewis, Abdallah & Dawson),
 * with Θ1 from the horizontal and Θ2 relative to link 1, counterclockwise
 * positive.  Diagonal PID loops (6.3): η' = Θ - Θ_eq,
 * v = -K_I η - K_P (Θ - Θ_eq) - K_D Θ', and τ = v + u.
 * The tip accelerometer reports the tip acceleration in link 2's frame:
 * acc_n along link 2 and acc_t normal to it, as (6.14) rotates them back.
 */
#include <math.h>
#include "model.h"

enum {
    /* parameters */
    V_M1, V_M2, V_A1, V_A2, V_G,
    V_KP1, V_KP2, V_KI1, V_KI2, V_KD1, V_KD2,
    V_THETA1_EQ, V_THETA2_EQ,
    V_THETA1_DEV0, V_THETA2_DEV0, V_OMEGA1_0, V_OMEGA2_0,
    V_ACC_GRAVITY, V_ACC_N_BIAS, V_ACC_T_BIAS, V_ACC_N_SCALE_ERROR, V_ACC_T_SCALE_ERROR,
    V_ACC_NOISE_STD, V_ACC_NOISE_SEED,
    V_RK4_MAX_STEP,
    /* inputs and outputs */
    V_U1, V_U2,
    V_THETA1, V_THETA2, V_ACC_N, V_ACC_T, V_X, V_Y,
    /* other states, derivatives and internals */
    V_OMEGA1, V_OMEGA2, V_ETA1, V_ETA2,
    V_DER_THETA1, V_DER_THETA2, V_DER_OMEGA1, V_DER_OMEGA2, V_DER_ETA1, V_DER_ETA2,
    V_TAU1, V_TAU2, V_ACC_N_NOISE, V_ACC_T_NOISE,
    N_VARS
};

const char MODEL_DESCRIPTION[] =
    "Two-bar linkage (point masses, frictionless joints) with two PID joint loops and a "
    "tip accelerometer; Chandrasekar and Bernstein, Sec. VI";
const double MODEL_STOP_TIME = 10.0;
const int MODEL_N_VARS = N_VARS;
const int MODEL_VR_RK4_MAX_STEP = V_RK4_MAX_STEP;
const int MODEL_STATES[] = {V_THETA1, V_THETA2, V_OMEGA1, V_OMEGA2, V_ETA1, V_ETA2};
const int MODEL_DERIVATIVES[] = {V_DER_THETA1, V_DER_THETA2, V_DER_OMEGA1,
                                 V_DER_OMEGA2, V_DER_ETA1, V_DER_ETA2};
const int MODEL_N_STATES = 6;

#define PI_6 0.52359877559829887

const VarInfo MODEL_VARS[N_VARS] = {
    [V_M1] = RANGED_PARAMETER("m1", "kg", 1.0, ABOVE_ZERO, INFINITY,
                              "Point mass at the end of link 1"),
    [V_M2] = RANGED_PARAMETER("m2", "kg", 2.0, ABOVE_ZERO, INFINITY,
                              "Point mass at the end of link 2 (the tip)"),
    [V_A1] = RANGED_PARAMETER("a1", "m", 1.0, ABOVE_ZERO, INFINITY, "Length of link 1"),
    [V_A2] = RANGED_PARAMETER("a2", "m", 0.5, ABOVE_ZERO, INFINITY, "Length of link 2"),
    [V_G] = PARAMETER("g", "m/s2", 9.81, "Gravitational acceleration, along -Y"),
    [V_KP1] = PARAMETER("Kp1", "N.m/rad", 480.0, "Proportional gain of joint 1"),
    [V_KP2] = PARAMETER("Kp2", "N.m/rad", 180.0, "Proportional gain of joint 2"),
    [V_KI1] = PARAMETER("Ki1", "N.m/(rad.s)", 1500.0, "Integral gain of joint 1"),
    [V_KI2] = PARAMETER("Ki2", "N.m/(rad.s)", 1000.0, "Integral gain of joint 2"),
    [V_KD1] = PARAMETER("Kd1", "N.m.s/rad", 70.0, "Derivative gain of joint 1"),
    [V_KD2] = PARAMETER("Kd2", "N.m.s/rad", 4.0, "Derivative gain of joint 2"),
    [V_THETA1_EQ] = PARAMETER("theta1_eq", "rad", -PI_6, "PID set-point of joint 1"),
    [V_THETA2_EQ] = PARAMETER("theta2_eq", "rad", -PI_6, "PID set-point of joint 2"),
    [V_THETA1_DEV0] = PARAMETER("theta1_dev0", "rad", 0.0,
                                "Initial angle of joint 1 minus theta1_eq"),
    [V_THETA2_DEV0] = PARAMETER("theta2_dev0", "rad", 0.0,
                                "Initial angle of joint 2 minus theta2_eq"),
    [V_OMEGA1_0] = PARAMETER("omega1_0", "rad/s", 0.0, "Initial rate of joint 1"),
    [V_OMEGA2_0] = PARAMETER("omega2_0", "rad/s", 0.0, "Initial rate of joint 2"),
    [V_ACC_GRAVITY] = BOOL_PARAMETER("acc_gravity", 0.0,
                                     "Accelerometer senses specific force (adds the 1 g "
                                     "pickup of a real accelerometer)"),
    [V_ACC_N_BIAS] = PARAMETER("acc_n_bias", "m/s2", 0.0, "Bias of acc_n"),
    [V_ACC_T_BIAS] = PARAMETER("acc_t_bias", "m/s2", 0.0, "Bias of acc_t"),
    [V_ACC_N_SCALE_ERROR] = PARAMETER("acc_n_scale_error", NULL, 0.0,
                                      "Relative scale error e of acc_n: reads (1+e) times true"),
    [V_ACC_T_SCALE_ERROR] = PARAMETER("acc_t_scale_error", NULL, 0.0,
                                      "Relative scale error e of acc_t: reads (1+e) times true"),
    [V_ACC_NOISE_STD] = RANGED_PARAMETER("acc_noise_std", "m/s2", 0.0, 0.0, INFINITY,
                                         "Standard deviation of the white noise on acc_n and "
                                         "acc_t, one sample per communication point "
                                         "(Co-Simulation only)"),
    [V_ACC_NOISE_SEED] = INT_PARAMETER("acc_noise_seed", 0.0, "Seed of the accelerometer noise"),
    [V_RK4_MAX_STEP] = RK4_MAX_STEP_PARAMETER,
    [V_U1] = INPUT("u1", "N.m", "External torque at joint 1, added to the PID torque"),
    [V_U2] = INPUT("u2", "N.m", "External torque at joint 2, added to the PID torque"),
    [V_THETA1] = OUTPUT("theta1", "rad", "Measured angle of joint 1 from the horizontal"),
    [V_THETA2] = OUTPUT("theta2", "rad", "Measured angle of joint 2 relative to link 1"),
    [V_ACC_N] = OUTPUT("acc_n", "m/s2", "Tip accelerometer, component along link 2"),
    [V_ACC_T] = OUTPUT("acc_t", "m/s2", "Tip accelerometer, component normal to link 2"),
    [V_X] = OUTPUT("X", "m", "True tip position from joint O1, horizontal (evaluation only)"),
    [V_Y] = OUTPUT("Y", "m", "True tip position from joint O1, vertical (evaluation only)"),
    [V_OMEGA1] = LOCAL("omega1", "rad/s", "Rate of joint 1"),
    [V_OMEGA2] = LOCAL("omega2", "rad/s", "Rate of joint 2"),
    [V_ETA1] = LOCAL("eta1", "rad.s", "PID integrator state of joint 1"),
    [V_ETA2] = LOCAL("eta2", "rad.s", "PID integrator state of joint 2"),
    [V_DER_THETA1] = LOCAL("der(theta1)", "rad/s", NULL),
    [V_DER_THETA2] = LOCAL("der(theta2)", "rad/s", NULL),
    [V_DER_OMEGA1] = LOCAL("der(omega1)", "rad/s2", NULL),
    [V_DER_OMEGA2] = LOCAL("der(omega2)", "rad/s2", NULL),
    [V_DER_ETA1] = LOCAL("der(eta1)", "rad", NULL),
    [V_DER_ETA2] = LOCAL("der(eta2)", "rad", NULL),
    [V_TAU1] = LOCAL("tau1", "N.m", "Total torque at joint 1, PID plus u1"),
    [V_TAU2] = LOCAL("tau2", "N.m", "Total torque at joint 2, PID plus u2"),
    [V_ACC_N_NOISE] = LOCAL("acc_n_noise", "m/s2", "Current noise sample on acc_n"),
    [V_ACC_T_NOISE] = LOCAL("acc_t_noise", "m/s2", "Current noise sample on acc_t"),
};

/* Gravity torques G(Θ) [N.m]. */
static void gravity(const double *v, double th1, double th2, double *G) {
    const double c1 = cos(th1), c12 = cos(th1 + th2), m2 = v[V_M2], g = v[V_G];
    G[0] = (v[V_M1] + m2) * g * v[V_A1] * c1 + m2 * g * v[V_A2] * c12;
    G[1] = m2 * g * v[V_A2] * c12;
}

/* State x = (Θ1, Θ2, Θ1', Θ2', η1, η2); writes dx and the joint torques tau. */
static void dynamics(const double *v, const double *x, double *dx, double *tau) {
    const double m2 = v[V_M2], a1 = v[V_A1], a2 = v[V_A2];
    const double e1 = x[0] - v[V_THETA1_EQ], e2 = x[1] - v[V_THETA2_EQ];
    const double w1 = x[2], w2 = x[3];
    const double c2 = cos(x[1]), s2 = sin(x[1]);
    const double h = m2 * a1 * a2;
    const double M11 = (v[V_M1] + m2) * a1 * a1 + m2 * a2 * a2 + 2.0 * h * c2;
    const double M12 = m2 * a2 * a2 + h * c2, M22 = m2 * a2 * a2;
    double G[2], r1, r2, det;
    gravity(v, x[0], x[1], G);
    tau[0] = -v[V_KI1] * x[4] - v[V_KP1] * e1 - v[V_KD1] * w1 + v[V_U1];
    tau[1] = -v[V_KI2] * x[5] - v[V_KP2] * e2 - v[V_KD2] * w2 + v[V_U2];
    r1 = tau[0] + h * (2.0 * w1 * w2 + w2 * w2) * s2 - G[0]; /* τ - V - G */
    r2 = tau[1] - h * w1 * w1 * s2 - G[1];
    det = M11 * M22 - M12 * M12;
    dx[0] = w1;
    dx[1] = w2;
    dx[2] = (M22 * r1 - M12 * r2) / det;
    dx[3] = (M11 * r2 - M12 * r1) / det;
    dx[4] = e1;
    dx[5] = e2;
}

void model_derivatives(const double *v, const double *x, double *dx) {
    double tau[2];
    dynamics(v, x, dx, tau);
}

Status model_check_parameters(ModelInstance *comp) { /* the table's ranges say it all */
    (void)comp;
    return STATUS_OK;
}

void model_start(ModelInstance *comp) {
    double *v = comp->v, G[2];
    v[V_THETA1] = v[V_THETA1_EQ] + v[V_THETA1_DEV0];
    v[V_THETA2] = v[V_THETA2_EQ] + v[V_THETA2_DEV0];
    v[V_OMEGA1] = v[V_OMEGA1_0];
    v[V_OMEGA2] = v[V_OMEGA2_0];
    /* η_eq = -K_I^-1 G(Θ_eq): the integrators start holding gravity, so with
     * u = 0 the linkage rests at Θ_eq.  A zero K_I leaves its integrator unused. */
    gravity(v, v[V_THETA1_EQ], v[V_THETA2_EQ], G);
    v[V_ETA1] = v[V_KI1] != 0.0 ? -G[0] / v[V_KI1] : 0.0;
    v[V_ETA2] = v[V_KI2] != 0.0 ? -G[1] / v[V_KI2] : 0.0;
    seed_noise(comp, (uint64_t)(int64_t)v[V_ACC_NOISE_SEED]);
}

void model_sample(ModelInstance *comp) {
    const double std = comp->v[V_ACC_NOISE_STD];
    comp->v[V_ACC_N_NOISE] = std > 0.0 ? std * gaussian(comp) : 0.0;
    comp->v[V_ACC_T_NOISE] = std > 0.0 ? std * gaussian(comp) : 0.0;
    comp->outputs_stale = 1;
}

void model_outputs(ModelInstance *comp) {
    double *v = comp->v, x[6], dx[6];
    for (int i = 0; i < 6; i++) x[i] = v[MODEL_STATES[i]];
    dynamics(v, x, dx, &v[V_TAU1]);
    for (int i = 0; i < 6; i++) v[MODEL_DERIVATIVES[i]] = dx[i];

    const double a1 = v[V_A1], a2 = v[V_A2], th12 = x[0] + x[1];
    const double c2 = cos(x[1]), s2 = sin(x[1]), c12 = cos(th12), s12 = sin(th12);
    const double w1 = x[2], w12 = x[2] + x[3], al1 = dx[2], al12 = dx[2] + dx[3];
    /* Kinematic tip acceleration in link 2's frame (radial n, tangential t). */
    double acc_n = -a1 * w1 * w1 * c2 + a1 * al1 * s2 - a2 * w12 * w12;
    double acc_t = a1 * w1 * w1 * s2 + a1 * al1 * c2 + a2 * al12;
    if (v[V_ACC_GRAVITY] != 0.0) { /* specific force: minus gravity (0, -g) */
        acc_n += v[V_G] * s12;
        acc_t += v[V_G] * c12;
    }
    v[V_ACC_N] = (1.0 + v[V_ACC_N_SCALE_ERROR]) * acc_n + v[V_ACC_N_BIAS] + v[V_ACC_N_NOISE];
    v[V_ACC_T] = (1.0 + v[V_ACC_T_SCALE_ERROR]) * acc_t + v[V_ACC_T_BIAS] + v[V_ACC_T_NOISE];
    v[V_X] = a1 * cos(x[0]) + a2 * c12;
    v[V_Y] = a1 * sin(x[0]) + a2 * s12;
}
