/* A signal block as an FMU, for SSP packages (`cosim export-ssp`,
 * cosim/files/ssp_fmus.py): one output per signal, no inputs.
 *
 * Like the master's SignalBlock, every value comes from the integer step index
 * k, never from an accumulated time: t = k * SAMPLE_TIME, with SAMPLE_TIME the
 * system's step.  The step index is a local variable that each sample (each
 * fmi2DoStep of one step) increments, so FMU state get/set covers it.  The
 * generated signal.h holds, per output, its kind and constants:
 *
 *   KIND_SINES     sum of a sin(w t + p), per term (a, w, p), w = 2 pi f [rad/s]
 *   KIND_STEP      offset + amplitude (t >= time), as (offset, amplitude, time)
 *   KIND_CHIRP     a sin(TWO_PI (f0 t + c t^2)), as (a, f0, c), c = (f1 - f0) / (2 duration)
 *   KIND_CONSTANT  value
 *   KIND_TABLE     TABLE[k][column]: noise and recorded samples, tabulated by the
 *                  SignalBlock itself for TABLE_ROWS steps (the export's stop time)
 *
 * The operations come in numpy's order, so the values equal the SignalBlock's
 * bit for bit.
 */
#include <math.h>
#include "model.h"

enum { KIND_SINES, KIND_STEP, KIND_CHIRP, KIND_CONSTANT, KIND_TABLE }; /* used by signal.h */
#include "signal.h"
enum { V_OUTPUTS = 0, V_STEP = N_OUT, N_VARS };

const char MODEL_DESCRIPTION[] = SIGNAL_DESCRIPTION;
const double MODEL_STOP_TIME = STOP_TIME;
NO_CONTINUOUS_STATES(N_VARS);
const VarInfo MODEL_VARS[N_VARS] = {VAR_TABLE};

Status model_check_parameters(ModelInstance *comp) { (void)comp; return STATUS_OK; }
void model_start(ModelInstance *comp) { comp->v[V_STEP] = 0.0; }
void model_sample(ModelInstance *comp) { (void)comp; }

Status model_update(ModelInstance *comp) {
    const double next = comp->v[V_STEP] + 1.0;
    if (N_TABLE_COLUMNS > 0 && next >= (double)TABLE_ROWS) {
        log_error(comp, "fmi2DoStep: the step to t = %.17g s passes the %d steps this FMU's "
                  "noise and sample signals were tabulated for (the stop time of the export, "
                  "%g s); export again with a longer stop time.", next * SAMPLE_TIME,
                  TABLE_ROWS - 1, STOP_TIME);
        return STATUS_ERROR;
    }
    comp->v[V_STEP] = next;
    return STATUS_OK;
}

static double value(int i, long k, double t) {
    const double *c = &CONSTANTS[FIRST[i]];
    switch (KIND[i]) {
    case KIND_SINES: {
        double sum = 0.0;
        for (int j = FIRST[i]; j < FIRST[i + 1]; j += 3, c += 3) sum += c[0] * sin(c[1] * t + c[2]);
        return sum;
    }
    case KIND_STEP: return c[0] + c[1] * (t >= c[2] ? 1.0 : 0.0);
    case KIND_CHIRP: return c[0] * sin(TWO_PI * (c[1] * t + c[2] * (t * t)));
    case KIND_CONSTANT: return c[0];
    default: return TABLE_VALUES[k * N_TABLE_COLUMNS + (long)c[0]];
    }
}

void model_outputs(ModelInstance *comp) {
    const long k = (long)comp->v[V_STEP];
    const double t = (double)k * SAMPLE_TIME;
    for (int i = 0; i < N_OUT; i++) comp->v[V_OUTPUTS + i] = value(i, k, t);
}
