"""How well an identified compliance is known: its uncertainty and the Cramer-Rao bound.

Both come from the same Fisher information of the frequency-domain likelihood
(``controllers.frequency_ml``), evaluated at different parameters:

- at the estimate, it is the estimate's own covariance: the uncertainty a user can
  state without knowing the plant (``of``);
- at the true parameters (a plant whose exact linear model is known, e.g. from its
  FMU's Model Exchange linearization), with the experiment's inputs and measured
  noise, it is the Cramer-Rao bound (CRB): no unbiased estimator from that experiment
  does better (``cramer_rao``).

The figure reported at a frequency f is the relative error of the compliance matrix,
sigma_max(dG(f)) / sigma_max(G(f)) (the figure ``controllers.validation.response_errors``
gives against a truth): its RMS and its 95 % quantile under the Gaussian parameter
distribution, by Monte Carlo (``frequency_ml.relative_error_quantiles``).  Over a
band, the largest RMS on ``BAND_POINTS`` log-spaced frequencies.
"""
import numpy as np

from controllers import frequency_ml as fml
from controllers.zoh import d2c

#: The band the compliance error is summarised over [Hz], and its grid.
BAND = (0.5, 10.0)
BAND_POINTS = 120


def of(fit, ts, frequencies, band=BAND):
    """The relative compliance error under ``fit``'s covariance, at ``frequencies`` [Hz]
    and over ``band``: {"at": {"3.18 Hz": {"rms", "q95"}}, "band": {"hz", "max_rms",
    "max_q95", "at_hz"}}."""
    at = {}
    if len(frequencies):
        q = fml.relative_error_quantiles(fit, frequencies, ts)
        at = {f"{f:g} Hz": {"rms": float(q["rms"][i]), "q95": float(q["q95"][i])}
              for i, f in enumerate(frequencies)}
    grid = np.geomspace(band[0], band[1], BAND_POINTS)
    q = fml.relative_error_quantiles(fit, grid, ts)
    worst = int(np.argmax(q["rms"]))
    return {"at": at, "band": {"hz": list(band), "max_rms": float(q["rms"][worst]),
                               "max_q95": float(q["q95"].max()), "at_hz": float(grid[worst])}}


def true_parameters(truth, structure):
    """The parameters of ``structure`` that reproduce the discrete model ``truth``
    (``controllers.model.Model``): its continuous (A, B) through d2c, in the mechanical
    basis of its C_pos.  The pickup F is zero: the linearization's accelerations are the
    positions' second derivatives."""
    A, B = d2c(truth.A, truth.B, truth.ts)
    A_m, B_m = fml.mechanical_form(A, B, truth.C_pos)
    return structure.pack(A_m, B_m)


def cramer_rao(truth, fit, problem, frequencies, band=BAND):
    """The CRB of the compliance for the experiment of ``problem`` (its inputs, lines and
    noise covariance), at the parameters of ``truth`` in the structure of ``fit`` with the
    truth's order, as ``of``; None when the truth has no mechanical form."""
    structure = fml.Structure(truth.n_states, fit.structure.p, fit.structure.m,
                              fit.structure.integral, fit.structure.pickup)
    try:
        theta = true_parameters(truth, structure)
    except ValueError:
        return None
    # the transient is fitted at the truth too: it is a nuisance parameter of the experiment
    full, _ = fml.linear_solution(structure, problem, theta[:structure.nonlinear_size])
    full[:theta.size] = theta
    at_truth = fml.finished(structure, problem, full, "truth", 0)
    return of(at_truth, problem.ts, frequencies, band)
