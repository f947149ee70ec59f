"""How fragile a controller is: the robustness report the paper does not give.

For a plant model and a controller (see ``analysis.closed_loop``), the
spectral radius of A_c (the controller on its own), and under each coupling of
``controllers.timing.COUPLINGS`` (Gauss-Seidel: the sample holds u(k); Jacobi:
it holds u(k-1), as in libcosim, ecos and fmpy.ssp):

- the closed loop's spectral radius, its margin 1 - rho from the unit circle,
  and its slowest time constant;
- the accelerometer gain errors it survives: C_acc and D_acc scaled by
  (1 + d), and D_acc alone scaled by (1 + d).  The range is the interval of d
  around 0 where the closed loop stays stable, found by doubling |d| from 1e-6
  until unstable and bisecting; islands of stability beyond the first
  instability are not looked for.  Two criteria: "strict", 1 - rho(A_cl) >
  h2.STABILITY_MARGIN; and "fast", no mode grows faster than exp(t / 1000 s).
  They differ when the nominal loop has real poles within ~1e-9 of z = 1 (the
  mixed designs do: DC position is invisible to accelerometers), which a tiny
  gain error pushes just outside, into a drift with a time constant of hours;
- the balanced (skew 0) disk margin of each loop at the plant input, the
  others closed: alpha_i = 1 / max_f |S_i - 1/2| with S_i = [(I - K G)^-1]_ii,
  giving the gain range [(1 - alpha/2)/(1 + alpha/2), (1 + alpha/2)/(1 - alpha/2)]
  and the phase margin 2 atan(alpha/2);
- the peak of each diagonal entry of G_sens and of its largest singular value.

Frequency peaks are taken on ``analysis.frequency_grid`` (0.01 Hz to Nyquist)
and refined by a finer grid around the peak.

``report`` gives a ``controllers.robustness_report.RobustnessReport``.
"""
import numpy as np

from controllers import analysis
from controllers.h2 import STABILITY_MARGIN, spectral_radius
from controllers.robustness_report import (NO_MARGINS, SLOW_GROWTH_S, CouplingReport, DiskMargin,
                                           GainErrorRange, Peak, RobustnessReport)
from controllers.timing import SAMPLINGS

GAIN_ERROR_LIMITS = (-0.99, 10.0)  # d is searched within these
BISECTION_STEPS = 30


def report(plant, controller):
    """The robustness report of ``controller`` on ``plant``, for each sample age
    (``controllers.timing.SAMPLINGS``: both couplings, and Jacobi with the rotation as a
    block of its own).

    Returns
    -------
    RobustnessReport
    """
    return RobustnessReport(spectral_radius(controller.A), controller.timing,
                            {c: coupling_report(plant, controller, c) for c in SAMPLINGS})


def stability(plant, controller, coupling="gauss-seidel"):
    """The closed loop's spectral radius and slowest time constant [s] under ``coupling``,
    without margins.

    Returns
    -------
    CouplingReport
    """
    rho = spectral_radius(analysis.closed_loop(plant, controller, coupling)[0])
    return CouplingReport(rho, float(np.inf if rho >= 1 else -plant.ts / np.log(rho)))


def coupling_report(plant, controller, coupling):
    """Stability, gain-error ranges, disk margins and sensitivity peaks under ``coupling``.

    Returns
    -------
    CouplingReport
    """
    out = stability(plant, controller, coupling)
    if not out.stable or out.closed_loop_1_minus_radius <= STABILITY_MARGIN:
        out.note = NO_MARGINS
        return out
    out.acc_gain_error_range, out.d_acc_gain_error_range = (
        GainErrorRange(gain_error_range(plant, controller, which, coupling=coupling),
                       gain_error_range(plant, controller, which, SLOW_GROWTH_S, coupling))
        for which in ("acc_gain", "feedthrough_gain"))
    out.disk_margins_at_input = disk_margins(plant, controller, coupling)
    out.sensitivity_peaks = sensitivity_peaks(plant, controller, coupling)
    return out


def gain_error_range(plant, controller, which="acc_gain", growth_s=None, coupling="gauss-seidel"):
    """[d_low, d_high]: the stable interval of the gain error d around 0.

    ``which`` is "acc_gain" (C_acc and D_acc scaled by 1 + d) or
    "feedthrough_gain" (D_acc alone).  With ``growth_s`` [s], modes growing
    slower than exp(t / growth_s) count as stable.  An end at the search limit
    means no instability was found up to it.
    """
    bound = 1 - STABILITY_MARGIN if growth_s is None else np.exp(plant.ts / growth_s)
    A_0, A_1 = affine_loop(plant, controller, which, coupling)

    def stable(d):
        return spectral_radius(A_0 + d * A_1) < bound

    ends = []
    for sign, limit in ((-1, GAIN_ERROR_LIMITS[0]), (1, GAIN_ERROR_LIMITS[1])):
        good, d = 0.0, sign * 1e-6
        while abs(d) < abs(limit) and stable(d):
            good, d = d, 2 * d
        if abs(d) >= abs(limit):
            d = limit
            if stable(d):
                ends.append(float(limit))
                continue
        bad = d
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (good + bad)
            good, bad = (mid, bad) if stable(mid) else (good, mid)
        ends.append(float(good))
    return ends


def affine_loop(plant, controller, which, coupling):
    """(A_0, A_1): the closed loop's A with the gain error d is A_0 + d A_1, since the
    gain scales a measurement the loop is linear in.  The search evaluates hundreds of
    d; built once, each costs one eigenvalue problem.  The affinity is checked at
    d = -1/2 against the loop built there, and a failure is an error, not a wrong range."""
    def at(gain):
        return analysis.closed_loop(plant, controller, coupling, **{which: gain})[0]
    A_0 = at(1.0)
    A_1 = at(2.0) - A_0
    check = at(0.5)
    if not np.allclose(A_0 - 0.5 * A_1, check, rtol=0, atol=1e-12 * max(np.abs(check).max(), 1.0)):
        raise ValueError(f"robustness: the closed loop under {coupling} coupling is not affine "
                         f"in the {which.replace('_', ' ')}; the gain-error search assumes it.")
    return A_0, A_1


def input_sensitivity(plant, controller, coupling="gauss-seidel"):
    """(A, B, C, D) of S_in = (I - K G)^-1, from a disturbance at the plant input to u + d."""
    A_cl = analysis.closed_loop(plant, controller, coupling)[0]
    sampled = analysis.loop_plant(plant, coupling)
    B12 = controller.B[:, :plant.C_acc.shape[0]]
    B_d = np.vstack([sampled.B, B12 @ sampled.D_acc])
    C_u = np.hstack([np.zeros((controller.C.shape[0], sampled.n_states)), controller.C])
    return A_cl, B_d, C_u, np.eye(plant.B.shape[1])


def _peak(matrices, ts, value):
    """max over frequency of value(G(f)), refined around the coarse peak: (max, f [Hz])."""
    f = analysis.frequency_grid(ts)
    v = np.array([value(G) for G in analysis.frequency_response(matrices, f, ts)])
    k = int(np.argmax(v))
    fine = np.logspace(np.log10(f[max(k - 1, 0)]), np.log10(f[min(k + 1, len(f) - 1)]), 101)
    v_fine = np.array([value(G) for G in analysis.frequency_response(matrices, fine, ts)])
    j = int(np.argmax(v_fine))
    return (float(v_fine[j]), float(fine[j])) if v_fine[j] >= v[k] else (float(v[k]), float(f[k]))


def disk_margins(plant, controller, coupling="gauss-seidel"):
    """Per input loop, its balanced disk margin: alpha, gain range, phase margin [deg], peak
    f [Hz] (a list of DiskMargin)."""
    S_in = input_sensitivity(plant, controller, coupling)
    out = []
    for i in range(plant.B.shape[1]):
        worst, f = _peak(S_in, plant.ts, lambda G, i=i: abs(G[i, i] - 0.5))
        alpha = 1.0 / worst
        low, high = ((1 - alpha / 2) / (1 + alpha / 2), (1 + alpha / 2) / (1 - alpha / 2)) \
            if alpha < 2 else (0.0, np.inf)
        out.append(DiskMargin(plant.inputs[i], alpha,
                              [low, float(high) if np.isfinite(high) else None],
                              float(np.degrees(2 * np.arctan(alpha / 2))), f))
    return out


def sensitivity_peaks(plant, controller, coupling="gauss-seidel"):
    """Peaks of |G_sens_ii| and of sigma_max(G_sens), with their frequencies [Hz]: {"S11":
    Peak, ..., "sigma_max": Peak}."""
    G = analysis.closed_loop(plant, controller, coupling)
    out = {}
    for i in range(plant.C_pos.shape[0]):
        out[f"S{i + 1}{i + 1}"] = Peak(*_peak(G, plant.ts, lambda M, i=i: abs(M[i, i])))
    out["sigma_max"] = Peak(*_peak(G, plant.ts, lambda M: np.linalg.norm(M, 2)))
    return out
