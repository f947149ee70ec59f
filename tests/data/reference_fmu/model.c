/* A reference source for the ecos test: r_i = a_i sin(2 pi f_i t_k), t_k = k SAMPLE_TIME,
 * from the sample counter k, so it matches cosim's SignalBlock "sines" term by term.
 * A sampled-data model on the shared glue, built by cosim.fmi.export.build_sampled_fmu.
 */
#include <math.h>
#include "model.h"

#ifndef M_PI /* not in strict ISO C */
#define M_PI 3.14159265358979323846
#endif

enum { V_A1, V_F1, V_A2, V_F2, V_R1, V_R2, V_K, N_VARS };

const char MODEL_DESCRIPTION[] = "Two sine references from a sample counter";
const double MODEL_STOP_TIME = 10.0;
NO_CONTINUOUS_STATES(N_VARS);

const VarInfo MODEL_VARS[N_VARS] = {
    [V_A1] = PARAMETER("a1", "m", 0.05, "Amplitude of r1"),
    [V_F1] = PARAMETER("f1", "Hz", 1.0, "Frequency of r1"),
    [V_A2] = PARAMETER("a2", "m", 0.03, "Amplitude of r2"),
    [V_F2] = PARAMETER("f2", "Hz", 0.5, "Frequency of r2"),
    [V_R1] = OUTPUT("r1", "m", "Reference 1"),
    [V_R2] = OUTPUT("r2", "m", "Reference 2"),
    [V_K] = LOCAL("k", NULL, "Sample counter"),
};

Status model_check_parameters(ModelInstance *comp) { (void)comp; return STATUS_OK; }
void model_start(ModelInstance *comp) { comp->v[V_K] = 0.0; }
void model_sample(ModelInstance *comp) { (void)comp; }

Status model_update(ModelInstance *comp) {
    comp->v[V_K] += 1.0;
    return STATUS_OK;
}

void model_outputs(ModelInstance *comp) {
    double *v = comp->v;
    const double t = v[V_K] * SAMPLE_TIME;
    v[V_R1] = v[V_A1] * sin(2 * M_PI * v[V_F1] * t);
    v[V_R2] = v[V_A2] * sin(2 * M_PI * v[V_F2] * t);
}
