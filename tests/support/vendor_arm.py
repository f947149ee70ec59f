"""The vendor-like test plant (tests/data/vendor_fmu): its build, and its exact linear model
derived here from its equations, independently of the FMU and of our linearization.

The FMU is another implementation than ours (its own FMI functions, no Model
Exchange, a fixed internal RK4 step of 25 us), with other masses, lengths, servo
gains and joint friction, and a vendor's units: degrees, gn (with the 1 g pickup
and a bias), millimetres.  ``PARAMETERS`` repeats its start values on purpose:
the model description and this module are two statements of the same plant,
which the tests compare.
"""
import subprocess
import zipfile
from pathlib import Path

import numpy as np

from cosim.fmi.export import compiler, fmi_headers
from controllers.model import Model
from controllers.rotation import rotate
from controllers.zoh import c2d

from . import DATA

SOURCES = DATA / "vendor_fmu"
G0 = 9.80665  # m/s2 per gn
#: The FMU's parameters at their start values (SI, angles in deg as the FMU takes them).
PARAMETERS = {"m1": 1.2, "m2": 1.6, "l1": 0.9, "l2": 0.55, "b1": 0.8, "b2": 0.3, "kp1": 450.0,
              "kp2": 200.0, "ki1": 1400.0, "ki2": 900.0, "kd1": 60.0, "kd2": 6.0,
              "ref1": -35.0, "ref2": 70.0, "bias_x": 0.02, "bias_y": -0.01, "g": 9.81}
def build(folder):
    """Compile arm.c with the system C compiler and zip VendorArm.fmu into ``folder``."""
    folder = Path(folder)
    binary = folder / "stage" / "binaries" / "linux64" / "VendorArm.so"
    binary.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([*compiler(), "-O2", "-shared", "-fPIC", "-I", str(fmi_headers()),
                    str(SOURCES / "arm.c"), "-o", str(binary), "-lm"], check=True)
    fmu = folder / "VendorArm.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(SOURCES / "modelDescription.xml", "modelDescription.xml")
        z.write(binary, "binaries/linux64/VendorArm.so")
        z.write(SOURCES / "arm.c", "sources/arm.c")
    return fmu


def _linearization(p):
    """(A_c, B_c, J) at the servo's equilibrium: states (q1, q2, w1, w2, eta1, eta2),
    inputs the joint torques [N.m], J the tip Jacobian [m/rad]."""
    q1, q2 = np.radians(p["ref1"]), np.radians(p["ref2"])
    m1, m2, l1, l2, g = p["m1"], p["m2"], p["l1"], p["l2"], p["g"]
    s1, s12, c1, c12 = np.sin(q1), np.sin(q1 + q2), np.cos(q1), np.cos(q1 + q2)
    M = np.array([[(m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * np.cos(q2),
                   m2 * l2**2 + m2 * l1 * l2 * np.cos(q2)],
                  [m2 * l2**2 + m2 * l1 * l2 * np.cos(q2), m2 * l2**2]])
    # At rest the Coriolis terms are quadratic in the rates, and the change of M(q)
    # multiplies a torque balance that is zero: only gravity's slope and the servo remain.
    dG = np.array([[-(m1 + m2) * g * l1 * s1 - m2 * g * l2 * s12, -m2 * g * l2 * s12],
                   [-m2 * g * l2 * s12, -m2 * g * l2 * s12]])
    Minv = np.linalg.inv(M)
    Kp, Ki = np.diag([p["kp1"], p["kp2"]]), np.diag([p["ki1"], p["ki2"]])
    damping = np.diag([p["kd1"] + p["b1"], p["kd2"] + p["b2"]])
    Z, I = np.zeros((2, 2)), np.eye(2)
    A = np.block([[Z, I, Z], [-Minv @ (Kp + dG), -Minv @ damping, Minv @ Ki], [-I, Z, Z]])
    B = np.vstack([Z, Minv, Z])
    J = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
    return A, B, J


def exact_model(ts, parameters=None):
    """The exact discrete model of the mapped arm behind the rotation (6.14), at ``ts`` [s].

    The controller's accelerations are (6.14) of the mapped IMU: the Cartesian specific
    force plus the IMU bias rotated by the measured link angle, so beside J q'' they
    move with the angle by dR/dtheta times the bias.  ZOH for the torques.
    """
    p = {**PARAMETERS, **(parameters or {})}
    A, B, J = _linearization(p)
    angle = np.radians(p["ref1"] + p["ref2"])
    bias = np.array([G0 * p["bias_x"], -G0 * p["bias_y"]])  # mapped (acc_n, acc_t) [m/s2]
    dR = np.array([[-np.sin(angle), -np.cos(angle)], [np.cos(angle), -np.sin(angle)]])
    C_acc = J @ A[2:4] + np.outer(dR @ bias, [1, 1, 0, 0, 0, 0])
    rest = np.empty(2)
    rotate(np.array([bias[0], bias[1], angle, 0.0]), rest)
    rest += [0.0, p["g"]]  # the 1 g pickup, Cartesian
    Ad, Bd = c2d(A, B, ts)
    return Model(ts, Ad, Bd, C_acc, J @ B[2:4], np.hstack([J, np.zeros((2, 4))]),
                 inputs=["u1", "u2"], outputs=["y_acc1", "y_acc2"], positions=["X", "Y"],
                 acc_offset=list(rest),
                 provenance={"source": "tests/support/vendor_arm.py: the arm's equations, linearized "
                                       "at the servo's equilibrium",
                             "discretization": "ZOH, block-matrix exponential"})
