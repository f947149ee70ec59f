"""The figures of an identification, written to PNG files.

- ``plot_singular_values``: N4SID's singular values with the chosen and suggested orders;
- ``plot_bode``: the inertance and compliance identified against the true ones
  (a ``controllers.validation.ValidationReport``'s curves);
- ``plot_periodic``: a periodic identification (``controllers.identify_periodic``):

  - inertance y_i / u_j: at input j's lines (each line excites one input), the measured
    Y_i / U_j with +-1.96 sigma from the lines' noise (``PeriodicData.line_covariance``),
    and the model on a fine grid;
  - compliance y_pos,i / u_j: the model with the 2.5 % and 97.5 % quantiles of |G_ij|
    under its covariance (Monte Carlo, ``frequency_ml.response_covariance``), and a
    truth if given;
  - the residual of the period mean: its autocorrelations and cross-correlations with
    the inputs against the 99 % band (``controllers.residuals``).
"""
import numpy as np

from traces.files import save_figure

from controllers import frequency_ml as fml

GRID_POINTS = 300
DRAWS = 2000


def plot_singular_values(result, path):
    """Semilog plot of the N4SID singular values with the chosen and suggested orders, to ``path``."""
    from matplotlib.figure import Figure
    s = result.singular_values
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    k = np.arange(1, s.size + 1)
    ax.semilogy(k, np.maximum(s, s[0] * 1e-17), "o-", ms=4)
    ax.axvline(result.order + 0.5, color="C1", ls="--", label=f"order {result.order}")
    if result.suggested_order != result.order:
        ax.axvline(result.suggested_order + 0.5, color="C2", ls=":",
                   label=f"suggested {result.suggested_order}")
    ax.set_xlabel("index")
    ax.set_ylabel("singular value (scaled data)")
    ax.set_title(f"N4SID ({result.weighting}), horizon {result.horizon}, {result.n_samples} samples",
                 fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def plot_bode(report, path):
    """Bode magnitude of every inertance and compliance channel, identified against true, to ``path``."""
    from matplotlib.figure import Figure
    c = report.curves
    f = c["freqs"]
    p, m = c["inertance_true"].shape[1:]
    fig = Figure(figsize=(4 * m, 2.6 * 2 * p))
    axes = fig.subplots(2 * p, m, sharex=True, squeeze=False)
    for row, kind in enumerate(("inertance", "compliance")):
        for i in range(p):
            for j in range(m):
                ax = axes[row * p + i, j]
                ax.loglog(f, np.abs(c[f"{kind}_true"][:, i, j]), "k-", lw=1.2, label="true")
                ax.loglog(f, np.abs(c[f"{kind}_id"][:, i, j]), "C1--", lw=1.0, label="identified")
                ax.set_title(f"{kind} y{i + 1}/u{j + 1}", fontsize=9)
                if j == 0:
                    unit = "(m/s²)" if kind == "inertance" else "m"
                    ax.set_ylabel(f"|{kind}| [{unit}/{report.input_units[j]}]", fontsize=8)
                ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    fig.suptitle(f"{report.plant}: identified vs true linearization (ts = {report.ts_s:g} s)",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def plot_periodic(result, model, path, truth=None):
    """Write the figure of ``result`` (``identify_periodic.PeriodicResult``, with its data)
    and ``model`` (its provenance holds the residual tests) to ``path`` (PNG)."""
    from matplotlib.figure import Figure
    data, fit = result.data, result.best
    p, m = data.Y.shape[1], data.U.shape[1]
    f_lines = data.frequencies[data.lines]
    grid = np.geomspace(f_lines.min() / 2, f_lines.max() * 2, GRID_POINTS)
    zm1 = np.expm1(2j * np.pi * grid * data.ts)
    G_acc, G_pos = fml.responses(fit.structure, fit.model_theta, zm1, data.ts)
    low, high = _quantiles(fit, zm1, data.ts, G_pos)
    fig = Figure(figsize=(5 * m, 2.7 * (2 * p + 1)))
    axes = fig.subplots(2 * p + 1, m, squeeze=False)
    _inertance(axes[:p], data, grid, G_acc, model)
    _compliance(axes[p:2 * p], grid, G_pos, low, high, model, truth)
    _residuals(axes[2 * p], model.provenance.get("residual_tests"))
    fig.suptitle(f"{model.provenance.get('experiment', {}).get('system', '')}: order "
                 f"{result.order}, {int(data.lines.sum())} lines, {data.periods} periods",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def _inertance(axes, data, grid, G_acc, model):
    lines = np.flatnonzero(data.lines)
    cov = data.line_covariance()
    for i in range(G_acc.shape[1]):
        for j in range(G_acc.shape[2]):
            ax = axes[i, j]
            own = np.abs(data.U[lines, j]) > 1e-9 * np.abs(data.U[lines]).max()
            k = lines[own]
            G = data.Y[k, i] / data.U[k, j]
            sigma = np.sqrt(np.real(cov[own, i, i]) / 2) / np.abs(data.U[k, j])
            f = data.frequencies[k]
            ax.errorbar(f, np.abs(G), yerr=1.96 * sigma, fmt="o", ms=3, color="C0",
                        label="measured +-95 %")
            ax.loglog(grid, np.abs(G_acc[:, i, j]), "C1-", lw=1.2, label="model")
            ax.set_title(f"inertance {model.outputs[i]} / {model.inputs[j]}", fontsize=9)
            ax.set_ylabel("[(m/s²)/unit]", fontsize=8)
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=7)


def _compliance(axes, grid, G_pos, low, high, model, truth):
    for i in range(G_pos.shape[1]):
        for j in range(G_pos.shape[2]):
            ax = axes[i, j]
            ax.fill_between(grid, low[:, i, j], high[:, i, j], color="C1", alpha=0.3,
                            label="model 95 %")
            ax.loglog(grid, np.abs(G_pos[:, i, j]), "C1-", lw=1.2, label="model")
            if truth is not None:
                ax.loglog(grid, np.abs(truth[:, i, j]), "k--", lw=1.0, label="true")
            ax.set_title(f"compliance {model.positions[i]} / {model.inputs[j]}", fontsize=9)
            ax.set_ylabel("[m/unit]", fontsize=8)
            ax.set_xlabel("frequency [Hz]", fontsize=8)
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=7)


def _quantiles(fit, zm1, ts, G):
    """Per element, the 2.5 % and 97.5 % quantiles of |G| under the fit's covariance."""
    grad, _ = fml.response_covariance(fit, zm1, ts)
    cov = fit.covariance[:grad.shape[2], :grad.shape[2]]
    w, V = np.linalg.eigh((cov + cov.T) / 2)
    draws = (V * np.sqrt(np.clip(w, 0, None))) @ np.random.default_rng(0).standard_normal(
        (w.size, DRAWS))
    dG = np.einsum("fkd,ds->fsk", grad, draws).reshape(G.shape[0], DRAWS, *G.shape[1:])
    magnitude = np.abs(G[:, None] + dG)
    return np.quantile(magnitude, 0.025, axis=1), np.quantile(magnitude, 0.975, axis=1)


def _residuals(axes, tests):
    if not tests:
        return
    band = tests["band"]
    ax = axes[0]
    for name, v in tests["whiteness"].items():
        ax.plot(np.arange(1, len(v["values"]) + 1), v["values"], "o-", ms=3, label=name)
    ax.set_title("residual autocorrelation (whiteness)", fontsize=9)
    ax.set_xlabel("lag [samples]", fontsize=8)
    ax = axes[-1]
    for name, v in tests["cross_correlation"].items():
        lags = np.arange(len(v["values"])) - (len(v["values"]) - 1) // 2
        ax.plot(lags, v["values"], ".-", ms=3, label=name)
    ax.set_title("residual-input cross-correlation", fontsize=9)
    ax.set_xlabel("lag [samples]", fontsize=8)
    for ax in (axes[0], axes[-1]):
        ax.axhspan(-band, band, color="0.85", label=f"{tests['level']:.0%} band")
        ax.legend(fontsize=6, ncol=2)
        ax.grid(True, alpha=0.3)
