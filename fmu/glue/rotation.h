/* The accelerometer rotation (6.14), in C: the exported controller's built-in
 * rotation (LqgController), the Rotation FMU of SSP packages and the master's C
 * loop all call this one function; controllers/rotation.py is its Python twin.
 *
 *   y_acc1 = acc_n cos(theta1 + theta2) - acc_t sin(theta1 + theta2)
 *   y_acc2 = acc_n sin(theta1 + theta2) + acc_t cos(theta1 + theta2)
 *
 * The products and sums come in numpy's order (compiled without fused
 * multiply-add), so C and Python give the same bits.
 */
#ifndef LINKAGE_COSIM_ROTATION_H
#define LINKAGE_COSIM_ROTATION_H

#include <math.h>

/* acc_n, acc_t [m/s2] along and across link 2; theta1, theta2 [rad]. */
static inline void rotate_614(double acc_n, double acc_t, double theta1, double theta2,
                              double *y_acc1, double *y_acc2) {
    const double angle = theta1 + theta2;
    const double c = cos(angle), s = sin(angle);
    *y_acc1 = acc_n * c - acc_t * s;
    *y_acc2 = acc_n * s + acc_t * c;
}

#endif
