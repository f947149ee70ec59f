"""The accelerometer rotation (6.14): the linkage's tip accelerometer reads along and
across link 2, (acc_n, acc_t); the controller wants Cartesian accelerations.

    y_acc1 = acc_n cos(theta1 + theta2) - acc_t sin(theta1 + theta2)
    y_acc2 = acc_n sin(theta1 + theta2) + acc_t cos(theta1 + theta2)

One definition for every user: the master's rotation block (``cosim.master.blocks``, and
its C twin in ``cosim.master.native``), the identification's preprocessing and the
exported controller FMU's built-in rotation.
"""
import numpy as np

#: Inputs of (6.14), in order: (name, unit, description).
INPUTS = (("acc_n", "m/s2", "Tip accelerometer along link 2 (TwoBarLinkage.acc_n)"),
          ("acc_t", "m/s2", "Tip accelerometer normal to link 2 (TwoBarLinkage.acc_t)"),
          ("theta1", "rad", "Angle of joint 1 (TwoBarLinkage.theta1)"),
          ("theta2", "rad", "Angle of joint 2 (TwoBarLinkage.theta2)"))
#: Outputs of (6.14), in order [m/s^2].
OUTPUTS = ("y_acc1", "y_acc2")
UNITS = {**{name: unit for name, unit, _ in INPUTS}, **{name: "m/s2" for name in OUTPUTS}}


def rotate(u, y):
    """(6.14) of u = (acc_n, acc_t, theta1, theta2) into y = (y_acc1, y_acc2), in place.

    Elementwise with numpy, so ``u`` may be whole columns (4, N) and ``y`` (2, N).
    """
    n, t, angle = u[0], u[1], u[2] + u[3]
    c, s = np.cos(angle), np.sin(angle)
    y[0] = n * c - t * s
    y[1] = n * s + t * c
