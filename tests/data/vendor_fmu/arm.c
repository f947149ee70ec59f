/* A vendor's two-link arm, as a vendor would ship it: an FMI 2.0 Co-Simulation FMU
 * with its own implementation of the FMI functions (not linkage-cosim's glue), its
 * own names and units, and no Model Exchange.  The tests identify it, design a
 * controller for it and close the loop through a system file's mapping alone.
 *
 * Physics: point masses m1 (elbow) and m2 (tip) on massless links l1, l2, gravity g
 * along -y, viscous joint friction b1, b2, and a PID servo per joint holding the
 * angles at ref1, ref2 [deg] with an external torque added:
 *
 *   M(q) q'' + c(q, q') + G(q) + diag(b) q' = tau_servo + tau_ext
 *   tau_servo_i = Kp_i (r_i - q_i) + Ki_i eta_i - Kd_i q'_i,   eta_i' = r_i - q_i
 *
 * Outputs: the joint angles [deg] (q2 relative to link 1), the tip position [mm], and
 * a tip IMU [gn] that senses specific force (so 1 g at rest) plus a bias, on axes
 * along link 2 (imu.ax) and across it pointing *inwards* (imu.ay = -across),
 * saturating at +-imu.range gn (an Integer parameter).  Also an Integer output (the
 * internal steps taken), a Boolean output (no divergence) and a String parameter
 * (a serial number), as vendors' FMUs have them.
 * Integration: classical RK4 at a fixed internal step DT; a communication step must
 * be a whole multiple of it.  The servo's integrators start balancing gravity, so
 * the arm starts at rest at the reference.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define DT 2.5e-5 /* s, the fixed internal step */
#define G0 9.80665 /* m/s2 per gn */
#define PI 3.14159265358979323846

enum { /* value references */
    TAU1, TAU2, ANGLE1, ANGLE2, IMU_AX, IMU_AY, TIP_X, TIP_Y,
    M1, M2, L1, L2, B1, B2, KP1, KP2, KI1, KI2, KD1, KD2, REF1, REF2, BIAS_X, BIAS_Y, GRAV,
    N_REALS
};
enum { N_STATES = 6 }; /* q1, q2 [rad], w1, w2 [rad/s], eta1, eta2 [rad.s] */

static const double START[N_REALS] = {
    [M1] = 1.2, [M2] = 1.6, [L1] = 0.9, [L2] = 0.55, [B1] = 0.8, [B2] = 0.3,
    [KP1] = 450.0, [KP2] = 200.0, [KI1] = 1400.0, [KI2] = 900.0, [KD1] = 60.0, [KD2] = 6.0,
    [REF1] = -35.0, [REF2] = 70.0, [BIAS_X] = 0.02, [BIAS_Y] = -0.01, [GRAV] = 9.81};

typedef enum { INSTANTIATED, INITIALIZING, STEPPING, TERMINATED, FAILED } Phase;

/* Integer, Boolean and String variables, as vendors have them: value references per type. */
enum { STEPS, RANGE, N_INTEGERS };   /* status.steps (output), imu.range [gn] (parameter) */
enum { OK, N_BOOLEANS };             /* status.ok (output) */
enum { SERIAL, N_STRINGS };          /* serial (parameter) */

typedef struct {
    double r[N_REALS];
    double x[N_STATES];
    int integers[N_INTEGERS];
    int ok;
    char serial[64];
    double time;
    Phase phase;
    fmi2CallbackFunctions cb;
    char name[128];
} Arm;

static void say(Arm *a, fmi2Status status, const char *fmt, ...) {
    char text[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    /* the message itself, no arguments: a master's logger may not expand them (fmpy's
     * ctypes callback cannot), and no '%' is left in it to expand */
    for (char *p = text; *p; p++)
        if (*p == '%') *p = ' ';
    if (a->cb.logger) a->cb.logger(a->cb.componentEnvironment, a->name, status, "logError", text);
}

/* ---- the physics ---------------------------------------------------------------- */

static void gravity(const double *p, double q1, double q2, double *g) {
    const double c1 = cos(q1), c12 = cos(q1 + q2);
    g[0] = (p[M1] + p[M2]) * p[GRAV] * p[L1] * c1 + p[M2] * p[GRAV] * p[L2] * c12;
    g[1] = p[M2] * p[GRAV] * p[L2] * c12;
}

/* The joint accelerations for state x and the current inputs. */
static void accelerations(const double *p, const double *x, double *qdd) {
    const double q1 = x[0], q2 = x[1], w1 = x[2], w2 = x[3];
    const double m2 = p[M2], l1 = p[L1], l2 = p[L2], c2 = cos(q2), s2 = sin(q2);
    const double m11 = (p[M1] + m2) * l1 * l1 + m2 * l2 * l2 + 2.0 * m2 * l1 * l2 * c2;
    const double m12 = m2 * l2 * l2 + m2 * l1 * l2 * c2, m22 = m2 * l2 * l2;
    double g[2], t[2];
    gravity(p, q1, q2, g);
    const double r1 = p[REF1] * PI / 180.0, r2 = p[REF2] * PI / 180.0;
    t[0] = p[KP1] * (r1 - q1) + p[KI1] * x[4] - p[KD1] * w1 + p[TAU1]
         + m2 * l1 * l2 * s2 * (2.0 * w1 * w2 + w2 * w2) - g[0] - p[B1] * w1;
    t[1] = p[KP2] * (r2 - q2) + p[KI2] * x[5] - p[KD2] * w2 + p[TAU2]
         - m2 * l1 * l2 * s2 * w1 * w1 - g[1] - p[B2] * w2;
    const double det = m11 * m22 - m12 * m12;
    qdd[0] = (m22 * t[0] - m12 * t[1]) / det;
    qdd[1] = (m11 * t[1] - m12 * t[0]) / det;
}

static void derivatives(const double *p, const double *x, double *dx) {
    double qdd[2];
    accelerations(p, x, qdd);
    dx[0] = x[2];
    dx[1] = x[3];
    dx[2] = qdd[0];
    dx[3] = qdd[1];
    dx[4] = p[REF1] * PI / 180.0 - x[0];
    dx[5] = p[REF2] * PI / 180.0 - x[1];
}

static void outputs(Arm *a) {
    double *p = a->r, *x = a->x, qdd[2];
    const double q1 = x[0], q12 = x[0] + x[1], w1 = x[2], w12 = x[2] + x[3];
    accelerations(p, x, qdd);
    const double c1 = cos(q1), s1 = sin(q1), c12 = cos(q12), s12 = sin(q12);
    const double ax = -p[L1] * (c1 * w1 * w1 + s1 * qdd[0]) - p[L2] * (c12 * w12 * w12 + s12 * (qdd[0] + qdd[1]));
    const double ay = p[L1] * (c1 * qdd[0] - s1 * w1 * w1) + p[L2] * (c12 * (qdd[0] + qdd[1]) - s12 * w12 * w12);
    const double fx = ax, fy = ay + p[GRAV]; /* specific force: the 1 g pickup */
    p[ANGLE1] = x[0] * 180.0 / PI;
    p[ANGLE2] = x[1] * 180.0 / PI;
    const double range = (double)a->integers[RANGE]; /* the IMU saturates at +-range gn */
    p[IMU_AX] = fmax(-range, fmin(range, (fx * c12 + fy * s12) / G0 + p[BIAS_X]));
    p[IMU_AY] = fmax(-range, fmin(range, -(-fx * s12 + fy * c12) / G0 + p[BIAS_Y]));
    p[TIP_X] = 1000.0 * (p[L1] * c1 + p[L2] * c12);
    p[TIP_Y] = 1000.0 * (p[L1] * s1 + p[L2] * s12);
}

static void start(Arm *a) {
    double g[2];
    a->x[0] = a->r[REF1] * PI / 180.0;
    a->x[1] = a->r[REF2] * PI / 180.0;
    a->x[2] = a->x[3] = 0.0;
    gravity(a->r, a->x[0], a->x[1], g);
    a->x[4] = g[0] / a->r[KI1]; /* the integrators hold the arm against gravity */
    a->x[5] = g[1] / a->r[KI2];
}

static int rk4(Arm *a) {
    double k1[N_STATES], k2[N_STATES], k3[N_STATES], k4[N_STATES], t[N_STATES];
    derivatives(a->r, a->x, k1);
    for (int i = 0; i < N_STATES; i++) t[i] = a->x[i] + 0.5 * DT * k1[i];
    derivatives(a->r, t, k2);
    for (int i = 0; i < N_STATES; i++) t[i] = a->x[i] + 0.5 * DT * k2[i];
    derivatives(a->r, t, k3);
    for (int i = 0; i < N_STATES; i++) t[i] = a->x[i] + DT * k3[i];
    derivatives(a->r, t, k4);
    for (int i = 0; i < N_STATES; i++) {
        a->x[i] += DT / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        if (!isfinite(a->x[i])) return 0;
    }
    return 1;
}

/* ---- FMI 2.0 ---------------------------------------------------------------------- */

static int is_input_or_parameter(fmi2ValueReference vr) { return vr <= TAU2 || vr >= M1; }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)location; (void)visible; (void)logging;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, "{7e0c9d2a-4a55-4c1b-9d7e-a2b2c3d4e5f6}")) {
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logError",
                                         "VendorArm: Co-Simulation only, and the GUID must match");
        return NULL;
    }
    Arm *a = calloc(1, sizeof(Arm));
    if (!a) return NULL;
    memcpy(a->r, START, sizeof START);
    a->integers[RANGE] = 16;
    a->ok = 1;
    snprintf(a->serial, sizeof a->serial, "ARM-0001");
    a->cb = *cb;
    snprintf(a->name, sizeof a->name, "%s", name ? name : "arm");
    a->phase = INSTANTIATED;
    return a;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real tolerance, fmi2Real t0,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol; (void)tolerance; (void)stop_defined; (void)stop;
    ((Arm *)c)->time = t0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Arm *a = c;
    if (a->phase != INSTANTIATED) return fmi2Error;
    a->phase = INITIALIZING;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Arm *a = c;
    if (a->phase != INITIALIZING) return fmi2Error;
    if (a->r[M1] <= 0 || a->r[M2] <= 0 || a->r[L1] <= 0 || a->r[L2] <= 0) {
        say(a, fmi2Error, "VendorArm: masses and lengths must be positive");
        a->phase = FAILED;
        return fmi2Error;
    }
    start(a);
    a->phase = STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { ((Arm *)c)->phase = TERMINATED; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    Arm *a = c;
    memcpy(a->r, START, sizeof START);
    a->integers[STEPS] = 0;
    a->integers[RANGE] = 16;
    a->ok = 1;
    a->phase = INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Arm *a = c;
    if (a->phase == STEPPING || a->phase == INITIALIZING) {
        if (a->phase == INITIALIZING) start(a);
        outputs(a);
    }
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_REALS) return fmi2Error;
        v[i] = a->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Arm *a = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_REALS || !is_input_or_parameter(vr[i])) {
            say(a, fmi2Error, "VendorArm: value reference %u cannot be set", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (vr[i] >= M1 && a->phase == STEPPING) {
            say(a, fmi2Error, "VendorArm: parameters are fixed after initialization");
            return fmi2Error;
        }
        a->r[vr[i]] = v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Arm *a = c;
    (void)no_prior;
    const double n = h / DT;
    const long steps = (long)floor(n + 0.5);
    if (a->phase != STEPPING) return fmi2Error;
    if (steps < 1 || fabs(n - (double)steps) > 1e-6 * n) {
        say(a, fmi2Error, "VendorArm: the communication step %g s is not a multiple of the "
            "internal step %g s", h, DT);
        return fmi2Error;
    }
    for (long i = 0; i < steps; i++) {
        if (!rk4(a)) {
            say(a, fmi2Error, "VendorArm: the state diverged at t = %g s", t);
            a->ok = 0;
            a->phase = FAILED;
            return fmi2Error;
        }
        a->integers[STEPS] = (a->integers[STEPS] + 1) & 0x7fffffff;
    }
    a->time = t + h;
    return fmi2OK;
}

/* What this FMU does not offer: refused, as its model description says. */
#define REFUSE(...) { (void)c; return fmi2Error; }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Arm *a = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_INTEGERS) return fmi2Error;
        v[i] = a->integers[vr[i]];
    }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Arm *a = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != RANGE || a->phase == STEPPING || v[i] < 1) {
            say(a, fmi2Error, "VendorArm: Integer %u cannot be set to %d now", (unsigned)vr[i], (int)v[i]);
            return fmi2Error;
        }
        a->integers[RANGE] = v[i];
    }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != OK) return fmi2Error;
        v[i] = ((Arm *)c)->ok;
    }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)vr; (void)v; if (n == 0) return fmi2OK; REFUSE()
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != SERIAL) return fmi2Error;
        v[i] = ((Arm *)c)->serial;
    }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    Arm *a = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != SERIAL || a->phase == STEPPING || !v[i]) return fmi2Error;
        snprintf(a->serial, sizeof a->serial, "%s", v[i]);
    }
    return fmi2OK;
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; REFUSE() }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; REFUSE() }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; REFUSE() }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)s; (void)n; REFUSE() }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)s; (void)b; (void)n; REFUSE() }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)s; (void)b; (void)n; REFUSE() }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; REFUSE()
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) { (void)vr; (void)n; (void)o; (void)v; REFUSE() }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[]) { (void)vr; (void)n; (void)o; (void)v; REFUSE() }
fmi2Status fmi2CancelStep(fmi2Component c) { REFUSE() }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { (void)k; (void)v; REFUSE() }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { (void)k; (void)v; REFUSE() }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { (void)k; (void)v; REFUSE() }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { (void)k; (void)v; REFUSE() }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { (void)k; (void)v; REFUSE() }
