/* RK4 over one communication step; see rk4.h. */
#include <math.h>

#include "rk4.h"

/* One RK4 step of size dt.  The sums are written out in this order so that
 * every build gives the same bits (the FMI 2.0 and 3.0 FMUs of one model too). */
static void rk4_step(Derivatives f, const double *v, int n, double *x, double dt,
                     double *scratch) {
    double *k1 = scratch, *k2 = k1 + n, *k3 = k2 + n, *k4 = k3 + n, *t = k4 + n;
    f(v, x, k1);
    for (int i = 0; i < n; i++) t[i] = x[i] + 0.5 * dt * k1[i];
    f(v, t, k2);
    for (int i = 0; i < n; i++) t[i] = x[i] + 0.5 * dt * k2[i];
    f(v, t, k3);
    for (int i = 0; i < n; i++) t[i] = x[i] + dt * k3[i];
    f(v, t, k4);
    for (int i = 0; i < n; i++) x[i] += dt / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
}

void rk4_advance(Derivatives f, const double *v, int n, double *x, double h, double max_step,
                 double *scratch) {
    /* Whole internal steps that divide h exactly, so the state lands on t + h. The
     * 1e-9 slack keeps h = 1e-4 with max_step = 1e-4 at one step despite rounding. */
    long n_steps = (long)ceil(h / max_step - 1e-9);
    if (n_steps < 1) n_steps = 1;
    const double dt = h / (double)n_steps;
    for (long i = 0; i < n_steps; i++) rk4_step(f, v, n, x, dt, scratch);
}
