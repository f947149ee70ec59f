"""Closed-loop analysis of a controller with a plant, (5.1)-(5.5).

The plant is any ``controllers.model.Model``, the true one (the FMU's
linearization) or an identified one.  The controller is a strictly proper
``Controller`` with inputs [y_acc; r] and outputs u:

    A_cl = [A            B C_c                 ]   B_cl = [0     ]
           [B_c12 C_acc  A_c + B_c12 D_acc C_c ]          [B_c34 ]
    C_cl = [C_pos  0],  D_cl = -I                                       (5.2), (5.3)

and G_sens(z) = C_cl (zI - A_cl)^-1 B_cl + D_cl maps r [m] to e = y_pos - r [m].

That is the loop in a Gauss-Seidel master, where the sample y_acc(k) holds
D_acc u(k).  Under Jacobi coupling it holds D_acc u(k-1): the same formulas
apply to the plant augmented with the previous input
(``controllers.timing.as_sampled``), whose state is [x; u(k-1)].  Every
function here takes ``coupling`` ("gauss-seidel", the default, or "jacobi").
"""
import numpy as np

from traces.files import save_figure

from controllers.model import Model
from controllers.timing import as_sampled


def loop_plant(plant, coupling="gauss-seidel", acc_gain=1.0, feedthrough_gain=None):
    """The plant as the controller sees it: sensor gains applied, then sampled per ``coupling``.

    ``acc_gain`` scales the accelerometers, C_acc and D_acc, by (1 + d) = acc_gain;
    ``feedthrough_gain``, if given, scales D_acc alone by it (on top of acc_gain).
    """
    if acc_gain != 1.0 or feedthrough_gain is not None:
        D_gain = acc_gain * (1.0 if feedthrough_gain is None else feedthrough_gain)
        plant = Model(plant.ts, plant.A, plant.B, acc_gain * plant.C_acc, D_gain * plant.D_acc,
                      plant.C_pos, inputs=plant.inputs, outputs=plant.outputs,
                      positions=plant.positions)
    return as_sampled(plant, coupling)


def closed_loop(plant, controller, coupling="gauss-seidel", acc_gain=1.0, feedthrough_gain=None):
    """(A_cl, B_cl, C_cl, D_cl) of (5.2)-(5.3) under ``coupling``; gains as in ``loop_plant``."""
    p, q = plant.C_acc.shape[0], plant.C_pos.shape[0]
    if controller.B.shape[1] != p + q or controller.C.shape[0] != plant.B.shape[1]:
        raise ValueError(f"controller has {controller.B.shape[1]} inputs and "
                         f"{controller.C.shape[0]} outputs; the plant needs {p} + {q} "
                         f"inputs [y_acc; r] and {plant.B.shape[1]} outputs u.")
    if np.any(controller.D):
        raise ValueError("controller D is nonzero; (5.2) is for a strictly proper controller "
                         "(with D_acc it would close an algebraic loop).")
    if not np.isclose(plant.ts, controller.ts, rtol=1e-12, atol=0):
        raise ValueError(f"plant ts = {plant.ts} s, controller ts = {controller.ts} s; they must "
                         f"match.")
    plant = loop_plant(plant, coupling, acc_gain, feedthrough_gain)
    C_acc, D_acc = plant.C_acc, plant.D_acc
    A_c, B12, B34, C_c = controller.A, controller.B[:, :p], controller.B[:, p:], controller.C
    n = plant.n_states
    A_cl = np.block([[plant.A, plant.B @ C_c], [B12 @ C_acc, A_c + B12 @ D_acc @ C_c]])
    B_cl = np.vstack([np.zeros((n, q)), B34])
    C_cl = np.hstack([plant.C_pos, np.zeros((q, controller.n_states))])
    return A_cl, B_cl, C_cl, -np.eye(q)


def sensitivity(plant, controller, coupling="gauss-seidel"):
    """G_sens (5.4) as a python-control StateSpace with the plant's ts."""
    import control
    return control.ss(*closed_loop(plant, controller, coupling), plant.ts)


def frequency_response(matrices, f_hz, ts):
    """C (zI - A)^-1 B + D at z = exp(j 2 pi f ts); shape (len(f), outputs, inputs).

    One LU solve of zI - A per frequency, on A as given: a Hessenberg reduction
    first was faster but, mixing the plant's position and velocity states,
    lost ~1e-7 of the high-frequency position response (checked against a
    long-double solve).
    """
    A, B, C, D = matrices
    z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float)) * ts)
    shifted = z[:, None, None] * np.eye(A.shape[0]) - A
    return C @ np.linalg.solve(shifted, np.broadcast_to(B, (len(z), *B.shape))) + D


def frequency_grid(ts, f_min=0.01, points=800, extra=()):
    """Log-spaced frequencies [Hz] from ``f_min`` to just below Nyquist 1/(2 ts) (``points``
    - 1 of them), with the frequencies ``extra`` [Hz] added, sorted."""
    grid = np.logspace(np.log10(f_min), np.log10(0.5 / ts), points)[:-1]
    return np.unique(np.concatenate([grid, np.asarray(extra, dtype=float)])) if len(extra) \
        else grid


def poles(plant, controller, coupling="gauss-seidel"):
    """Closed-loop poles (eigenvalues of A_cl), sorted by decreasing |z|."""
    eig = np.linalg.eigvals(closed_loop(plant, controller, coupling)[0])
    return eig[np.argsort(-np.abs(eig))]


def tracking_error(plant, controller, amplitudes, frequencies, coupling="gauss-seidel"):
    """Predicted steady-state RMS(e_i) / RMS(r_i) per channel for sinusoidal commands.

    Command i is amplitudes[i] sin(2 pi frequencies[i] t) [m, Hz].  The error is
    the sum of the phasors G_sens[:, i](f_i) a_i; distinct frequencies are
    orthogonal, equal ones add as phasors.
    """
    amplitudes, frequencies = np.asarray(amplitudes, float), np.asarray(frequencies, float)
    G = frequency_response(closed_loop(plant, controller, coupling), frequencies, plant.ts)
    rms_sq = np.zeros(len(amplitudes))
    for f in np.unique(frequencies):
        cols = np.flatnonzero(frequencies == f)
        phasor = sum(G[c][:, c] * amplitudes[c] for c in cols)
        rms_sq += np.abs(phasor) ** 2 / 2
    return np.sqrt(rms_sq) / (np.abs(amplitudes) / np.sqrt(2))


def sine_commands(amplitudes, frequencies, n_steps, ts):
    """r(k) = a_i sin(2 pi f_i k ts) for k = 0..n_steps, shape (n_steps + 1, q) [m]."""
    t = np.arange(n_steps + 1) * ts
    return np.column_stack([a * np.sin(2 * np.pi * f * t) for a, f in zip(amplitudes, frequencies)])


def steady_state(plant, controller, amplitudes, frequencies, coupling="gauss-seidel"):
    """x_cl(0) of the periodic response to the sine commands, so a run from it has no transient."""
    A, B, _, _ = closed_loop(plant, controller, coupling)
    x0 = np.zeros(A.shape[0])
    for i, (a, f) in enumerate(zip(amplitudes, frequencies)):
        z = np.exp(2j * np.pi * f * plant.ts)
        x0 += np.imag(np.linalg.solve(z * np.eye(A.shape[0]) - A, B[:, i] * a))
    return x0


def error_response(plant, controller, r, x0=None, coupling="gauss-seidel"):
    """Linear closed-loop response: e(k) [m] for commands r (N, q) [m], from rest or x_cl(0) = x0."""
    A, B, C, D = closed_loop(plant, controller, coupling)
    x = np.zeros(A.shape[0]) if x0 is None else np.array(x0, dtype=float)
    e = np.empty_like(r, dtype=float)
    for k, r_k in enumerate(r):
        e[k] = C @ x + D @ r_k
        x = A @ x + B @ r_k
    return e


def window_tracking_error(plant, controller, amplitudes, frequencies, stop_s, window_s,
                          coupling="gauss-seidel"):
    """RMS(e_i) / RMS(r_i) over the last ``window_s`` of a linear run from rest to ``stop_s`` [s].

    This, not ``tracking_error``, is what a co-simulation of that length can
    reproduce: the designs have closed-loop modes with time constants of
    1e2 to 1e5 s (W_r's zero at z = 1, the linkage's PID integrators), so the
    start-up transient never dies out within seconds.
    """
    n = int(round(stop_s / plant.ts))
    r = sine_commands(amplitudes, frequencies, n, plant.ts)
    e = error_response(plant, controller, r, coupling=coupling)
    return tracking_ratio(e, r, int(round(window_s / plant.ts)))


def tracking_ratio(error, command, last):
    """RMS(e_i) / RMS(r_i) per channel over the last ``last`` samples: the tracking error
    of the paper's figures, of ``cosim paper`` and of campaigns.

    Parameters
    ----------
    error, command : array_like, (N, q) or (N,)
        e and r [m], sample by sample.
    last : int
        Samples at the end that count.
    """
    tail = slice(len(command) - int(last), None)
    e, r = np.asarray(error, dtype=float)[tail], np.asarray(command, dtype=float)[tail]
    return np.sqrt(np.mean(e ** 2, axis=0) / np.mean(r ** 2, axis=0))


def plot_sensitivity(curves, path, ts, f_min=0.01, title=None):
    """Magnitude [dB] of the four SISO entries of each G_sens, 0.01 Hz to Nyquist (Fig. 8 style).

    ``curves`` maps a legend label to (plant, controller); the first is drawn
    dashed (the paper's "before"), the others solid.
    """
    from matplotlib.figure import Figure
    f = frequency_grid(ts, f_min)
    fig = Figure(figsize=(10, 7))
    axes = fig.subplots(2, 2, sharex=True)
    for k, (label, (plant, controller)) in enumerate(curves.items()):
        G = frequency_response(closed_loop(plant, controller), f, ts)
        for i in range(2):
            for j in range(2):
                ax = axes[i, j]
                ax.semilogx(f, 20 * np.log10(np.abs(G[:, i, j]) + 1e-300),
                            "--" if k == 0 else "-", label=label)
                ax.set_title(f"$G_{{sens,{i + 1}{j + 1}}}$: $r_{j + 1}$ to $e_{i + 1}$")
                ax.set_ylabel("magnitude [dB] (m/m)")
                ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("frequency [Hz]")
    axes[0, 0].legend(loc="lower right", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return path
