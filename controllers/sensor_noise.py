"""LQG from the measured accelerometer noise: the Kalman filter's noises, and what the noise
costs the loop.

The predictor of the standard problem (3.2)-(3.5) depends on the ratio of its process
noise D_1 to its sensor noise D_2 only.  The paper's D_2 is fictitious; with a model that
carries the noise the experiment measured (``Model.noise``, [m/s^2 per sample]):

- the sensor noise is the measured one, D_2 = diag(sigma);
- the process noise, a torque noise entering with the inputs (D_1 = d_1 B), is the
  largest the identification could have missed: the torque noise whose accelerations,
  d_1^2 ||G_acc||_2^2 per sample, add DETECTABLE of the accelerometers' own noise variance
  (the experiment's residual would have shown more than that).  ||G_acc||_2 is the H2
  norm of the model's inertance, direct feedthrough included;
- if the design with that d_1 misses the delayed timing's guarantees (``guarantees``), d_1
  is lowered by STEP until it meets them, at most STEPS times; the design says which.

``jitter`` is the RMS position error [m] the sensor noise alone causes in the closed loop:
the noise enters the controller with the accelerations, y_acc + v, v white of std
sigma_i per sample, and the error's variance is the integral of its spectrum,
2 ts sum_j sigma_j^2 int |H_ij(f)|^2 df from JITTER_FROM_HZ to Nyquist (trapezoids on
JITTER_POINTS log-spaced frequencies): the stationary variance.  Not a discrete Lyapunov
equation: the loops keep poles within 1e-9 of z = 1 (W_r's zero), and the plants within
1e-5 at ts = 1e-4 s, which make it ill-conditioned.  ``inertance_h2`` integrates the same
way.
"""
import numpy as np

from controllers import analysis
from controllers.h2 import spectral_radius
from controllers.timing import COUPLINGS

#: The share of the accelerometers' noise variance a missed torque noise may add.
DETECTABLE = 0.1
#: d_1 is divided by this while the guarantees are not met, at most STEPS times.
STEP = 3.0
STEPS = 6
#: The delayed timing's guarantees: the accelerometer gain factors (1 + d) the loop must
#: survive under both couplings, checked on this grid, and the controller stable on its own.
GAIN_TOLERANCE = (-0.5, 0.1)
GAIN_GRID = 12
#: Below this measured noise [m/s^2 per sample] the data are noise-free (a simulation's);
#: the design then takes the fictitious D_2 (cosim.workflows.design.design_controller).
NOISE_FLOOR = 1e-4
#: The spectra are integrated from this frequency [Hz] to Nyquist on this many log-spaced
#: points: the stationary variance to within 1e-4 for every mode faster than a day (the
#: designs' W_r modes, ~1e5 s, see no noise).
JITTER_FROM_HZ = 1e-5
JITTER_POINTS = 4000


def inertance_h2(model):
    """The H2 norm of the model's inertance u -> y_acc per sample, D_acc included: the root
    of its variance for unit white inputs (``_variance``)."""
    matrices = (model.A, model.B, model.C_acc, model.D_acc)
    return float(np.sqrt(_variance(matrices, model.ts).sum()))


def _variance(matrices, ts):
    """(outputs,): the variance of each output of the discrete system (A, B, C, D) at ts [s]
    for unit white inputs: 2 ts int_{JITTER_FROM_HZ}^{Nyquist} sum_j |H_ij(f)|^2 df."""
    f = np.geomspace(JITTER_FROM_HZ, 0.5 / ts, JITTER_POINTS)
    density = np.sum(np.abs(analysis.frequency_response(matrices, f, ts)) ** 2, axis=2)
    # the trapezoid rule, written out: scipy.integrate's import costs more than the design
    return 2 * ts * np.diff(f) @ (density[1:] + density[:-1]) / 2


def process_noise(model, sigma):
    """d_1 [input unit per sample]: the torque noise whose accelerations add DETECTABLE of
    the mean measured noise variance."""
    return float(np.sqrt(DETECTABLE * np.mean(np.square(sigma))) / inertance_h2(model))


def jitter(plant, controller, sigma, coupling="jacobi"):
    """(q,): the RMS of each position's error [m] caused by accelerometer noise of std
    ``sigma`` (p,) [m/s^2 per sample] in the closed loop of ``coupling``."""
    A, _, C, _ = analysis.closed_loop(plant, controller, coupling)
    p = plant.C_acc.shape[0]
    B_v = np.vstack([np.zeros((A.shape[0] - controller.n_states, p)), controller.B[:, :p]])
    matrices = (A, B_v * np.asarray(sigma, float), C, np.zeros((C.shape[0], p)))
    return np.sqrt(_variance(matrices, plant.ts))


def guarantees(plant, controller):
    """None if ``controller`` meets the delayed timing's guarantees on ``plant``, else why
    not: stable on its own, and stable under both couplings for every accelerometer gain
    error on GAIN_GRID points of GAIN_TOLERANCE (C_acc and D_acc times 1 + d)."""
    if spectral_radius(controller.A) >= 1:
        return f"the controller is unstable on its own (rho = {spectral_radius(controller.A):.6g})"
    for coupling in COUPLINGS:
        for d in np.linspace(*GAIN_TOLERANCE, GAIN_GRID):
            A = analysis.closed_loop(plant, controller, coupling, acc_gain=1 + d)[0]
            if spectral_radius(A) >= 1:
                return (f"the loop is unstable under {coupling} coupling with an accelerometer "
                        f"gain error of {d:+.0%}")
    return None


def noise_design(model, design, sigma):
    """A controller for ``model`` from its measured noise ``sigma`` (p,) [m/s^2]: ``design``
    (callable(D1, D2) -> Controller, D1 a multiple of the design model's B) with
    D_2 = diag(sigma) and the process noise of the module docstring.

    Returns
    -------
    (Controller, dict)
        The controller and its "sensor_noise" provenance: the noises, why d_1, the trials.

    Raises
    ------
    ValueError
        If no d_1 on the ladder meets the guarantees.
    """
    sigma = np.asarray(sigma, float)
    d1 = process_noise(model, sigma)
    trials = []
    for _ in range(STEPS + 1):
        controller = design(d1, np.diag(sigma))
        why_not = guarantees(model, controller)
        trials.append({"d1": d1, "missed": why_not})
        if why_not is None:
            return controller, {
                "source": "the model's measured noise (controllers.sensor_noise)",
                "sigma_m_s2": sigma.tolist(), "D2": np.diag(sigma).tolist(),
                "D1": f"{d1:.6g} B", "d1": d1,
                "process_noise": (f"the torque noise whose accelerations add {DETECTABLE:.0%} "
                                  f"of the measured noise variance (||G_acc||_2 = "
                                  f"{inertance_h2(model):.4g})"
                                  + (f", lowered {len(trials) - 1} times by {STEP:g} to meet "
                                     f"the guarantees" if len(trials) > 1 else "")),
                "trials": trials}
        d1 /= STEP
    raise ValueError(f"design: no process noise from {trials[0]['d1']:.3g} down to {d1 * STEP:.3g} "
                     f"gives a controller that meets the delayed timing's guarantees with the "
                     f"measured noise {sigma.tolist()} m/s^2 ({trials[-1]['missed']}); give "
                     f"--d2 to design with a fictitious sensor noise instead.")


def report(plant, controller, sigma, commands=None):
    """JSON-ready: the position jitter [m] the noise causes under each stable coupling and,
    with ``commands`` ((amplitudes [m], frequencies [Hz])), the predicted steady-state
    tracking error RMS(e)/RMS(r) without and with it (the noise is independent of the
    commands, so the mean squares add)."""
    out = {"sigma_m_s2": np.asarray(sigma, float).tolist(), "jitter_m": {}}
    for coupling in COUPLINGS:
        if spectral_radius(analysis.closed_loop(plant, controller, coupling)[0]) >= 1:
            continue
        rms = jitter(plant, controller, sigma, coupling)
        out["jitter_m"][coupling] = rms.tolist()
        if commands is not None:
            amplitudes, frequencies = commands
            steady = analysis.tracking_error(plant, controller, amplitudes, frequencies, coupling)
            reference = np.abs(np.asarray(amplitudes, float)) / np.sqrt(2)
            out.setdefault("tracking", {})[coupling] = {
                "without_noise": steady.tolist(),
                "with_noise": np.sqrt(steady ** 2 + (rms / reference) ** 2).tolist()}
    return out
