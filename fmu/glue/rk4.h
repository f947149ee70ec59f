/* The classical fourth-order Runge-Kutta method with inputs held (zero-order
 * hold), the integrator of every continuous model's co-simulation step. */
#ifndef LINKAGE_COSIM_RK4_H
#define LINKAGE_COSIM_RK4_H

/* dx = f(x) of n states, with v every other variable of the model (inputs, parameters). */
typedef void (*Derivatives)(const double *v, const double *x, double *dx);

/* Integrates x [n states] over h [s] in place, in the fewest equal steps no longer
 * than max_step [s]; scratch holds 5 n doubles. */
void rk4_advance(Derivatives f, const double *v, int n, double *x, double h, double max_step,
                 double *scratch);

#endif
