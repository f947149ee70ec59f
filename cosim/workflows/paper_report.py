"""Figures, system files and the Markdown report of ``cosim paper``.

Figures follow the paper's: commands dashed, responses solid, labelled axes
with units, a legend on each.
"""
import numpy as np

from .html_report import write_html
from traces.files import save_figure

from ..files.study import port_names

#: The linkage designs whose tip paths Fig. 9 shows: the paper's, and the delayed ones
FIG9_DESIGNS = ("lqg", "mixed_working_weights", "lqg_delayed", "mixed_robust_delayed")


def figures(study, truth, results, runs, out):
    """The study's figures (its ``figures``, and the identification's); {name: file name}.

    ``truth`` is the true model, ``results`` the study's results so far, ``runs`` the
    co-simulated signals per design.
    """
    estimator = ("estimator" if (out / f"{study.key}_estimator.png").exists()
                 else "singular_values")  # the periodic ML's figure, or N4SID's
    files = {estimator: f"{study.key}_{estimator}.png",
             "identification": f"{study.key}_identification.png"}
    for name in study.figures:
        file = FIGURES[name](study, truth, results, runs, out)
        if file:
            files[name] = file
    return files


def _fig4_of(study, truth, results, runs, out):
    """Fig. 4: the plain LQG design's positions against their commands, if it ran."""
    if "lqg" in runs:
        return _fig4(runs["lqg"], port_names(study.positions), study.plant,
                     out / f"fig4_{study.key}_tracking.png")
    return None


def _fig8_of(study, truth, results, runs, out):
    """Fig. 8: the sensitivities of plain LQG and the mixed designs."""
    return _fig8(truth, results, study, out / "fig8_sensitivity.png", out)


def _fig9_of(study, truth, results, runs, out):
    """Fig. 9: the paths of the FIG9_DESIGNS that ran, in the plane of the two positions."""
    shown = {name: runs[name] for name in FIG9_DESIGNS if name in runs}
    return _fig9(shown, results, port_names(study.positions),
                 out / "fig9_xy_paths.png") if shown else None


def _fig4(run, positions, plant, path):
    from matplotlib.figure import Figure
    fig = Figure(figsize=(8, 5.5))
    axes = fig.subplots(2, 1, sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(run["time"], 1e3 * run["command"][:, i], "k--", lw=1.2, label=f"command r{i + 1}")
        ax.plot(run["time"], 1e3 * run["position"][:, i], "C0-", lw=1.0,
                label=f"position {positions[i]}")
        ax.set_ylabel(f"{positions[i]} [mm]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Fig. 4: {plant}.fmu position tracking with LQG from accelerometers "
                 f"(co-simulation)")
    fig.tight_layout()
    save_figure(fig, path, dpi=120, svg=True)
    return path.name


def _fig8(truth, results, study, path, out):
    """|S11| and |S22| on the true linearization: plain LQG dashed, mixed designs solid."""
    from controllers import analysis
    from controllers.controller_file import load_controller
    from matplotlib.figure import Figure
    f = analysis.frequency_grid(truth.ts)
    fig = Figure(figsize=(11, 4.2))
    axes = fig.subplots(1, 2, sharey=True)
    styles = {"lqg": ("k--", "before: plain LQG"),
              "mixed_paper_weights": ("C3-", "after: mixed, paper's W_cs (SI units)"),
              "mixed_working_weights": ("C0-", "after: mixed, working W_cs")}
    for name, (style, label) in styles.items():
        d = results["designs"].get(name, {})
        if "refused" in d or name not in results["designs"]:
            continue
        controller = load_controller(out / f"{study.key}_{name}_controller.json")
        G = analysis.frequency_response(analysis.closed_loop(truth, controller), f, truth.ts)
        for i, ax in enumerate(axes):
            ax.semilogx(f, 20 * np.log10(np.abs(G[:, i, i])), style, lw=1.1, label=label)
    frequencies, positions = study.commands["frequencies"], port_names(study.positions)
    for i, ax in enumerate(axes):
        ax.axvline(frequencies[i], color="0.5", ls=":", lw=1,
                   label=f"command {frequencies[i]:g} Hz")
        ax.set_title(f"$|S_{{{i + 1}{i + 1}}}|$: $r_{i + 1}$ to $e_{i + 1}$ ({positions[i]})")
        ax.set_xlabel("frequency [Hz]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("magnitude [dB] (m/m)")
    axes[1].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"Fig. 8: sensitivities on the true linearization of {study.plant}.fmu")
    fig.tight_layout()
    save_figure(fig, path, dpi=120, svg=True)
    return path.name


def _fig9(runs, results, positions, path):
    from matplotlib.figure import Figure
    columns = min(len(runs), 2)
    rows = -(-len(runs) // columns)
    fig = Figure(figsize=(4.6 * columns, 4.6 * rows))
    axes = fig.subplots(rows, columns, squeeze=False)
    for ax in axes.flat[len(runs):]:
        ax.set_visible(False)
    for ax, (name, run) in zip(axes.flat, runs.items()):
        last = run["time"] >= run["time"][-1] - 1.0 + 1e-9
        c, p = 1e3 * run["command"][last], 1e3 * run["position"][last]
        ax.plot(c[:, 0], c[:, 1], "k--", lw=1.2, label="command")
        ax.plot(p[:, 0], p[:, 1], "C0-", lw=1.0, label="tip path")
        err = results["designs"][name]["tracking"]["from_trace"]
        ax.set_title(f"{results['designs'][name]['label']}\nerror {positions[0]} {err[0]:.1%}, "
                     f"{positions[1]} {err[1]:.1%}", fontsize=9)
        ax.set_xlabel(f"{positions[0]} - {positions[0]}_eq [mm]")
        ax.set_ylabel(f"{positions[1]} - {positions[1]}_eq [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle("Fig. 9: commanded and co-simulated tip paths, last second")
    fig.tight_layout()
    save_figure(fig, path, dpi=120, svg=True)
    return path.name


def _pct(values):
    return ", ".join(f"{v:.2%}" for v in values)


def table_rows(results):
    """One row per design: (plant, design, identification, sensitivities, tracking, robustness)."""
    rows = []
    for key in results["studies"]:
        plant = results[key]["plant"]
        ident = results[key]["identification"]
        id_text = (f"order {ident.order_identified}/{ident.order_true}; inertance "
                   f"{ident.inertance.hinf_relative:.1e}, compliance "
                   f"{ident.compliance.hinf_relative:.1e}")
        for d in results[key]["designs"].values():
            if "refused" in d:
                rows.append((plant, d["label"], id_text, "refused", "-", d["refused"][:120]))
                continue
            rob = d["robustness_on_true_plant"]
            tr = d.get("tracking")
            rows.append((plant, d["label"], id_text, _pct(d["sensitivity_at_commands"]),
                         f"{_pct(tr['from_trace'])} (linear from rest {_pct(tr['linear_simulation'])}; "
                         f"steady state {_pct(tr['linear_prediction'])})"
                         if tr else "not run", _robustness_text(rob)))
    return rows


def _robustness_text(rob):
    """One cell of a ``robustness_report.RobustnessReport``: rho(A_c), then stability, the
    strict gain-error range and the disk margins under each coupling."""
    parts = [f"ρ(A_c) {rob.controller_spectral_radius:.3g}"]
    for coupling, name in (("gauss-seidel", "Gauss-Seidel"), ("jacobi", "Jacobi")):
        sub = rob.couplings[coupling]
        if not sub.stable:
            parts.append(f"{name}: UNSTABLE (ρ(A_cl) = {sub.closed_loop_spectral_radius:.3g})")
            continue
        text = f"{name}: stable"
        if sub.acc_gain_error_range is not None:
            lo, hi = sub.acc_gain_error_range.strict
            text += f" for acc gain errors {lo:+.1%} .. {hi:+.1%}"
        if sub.disk_margins_at_input is not None:
            text += ", disk margins " + ", ".join(
                f"±{m.gain_range[1] - 1:.1%}" if m.gain_range[1] else "inf"
                for m in sub.disk_margins_at_input)
        parts.append(text)
    return "; ".join(parts)


def summary_text(results):
    lines = [f"cosim paper ({results['preset']} preset, seed {results['seed']}): "
             f"{results['runtime_s']['total']:.0f} s"]
    for row in table_rows(results):
        lines.append(f"  {row[0]:13s} {row[1]:45s} |S| at commands {row[3]}; tracking {row[4]}")
    for c in results["checks"]:
        lines.append(f"  [{'pass' if c['passed'] else 'FAIL'}] {c['claim']}")
    return "\n".join(lines)


def write(results, out):
    """report.md in ``out``: the figures, the table, the checks and the differences from the paper."""
    lines = ["# linkage-cosim: the paper reproduced in co-simulation", "",
             f"Preset `{results['preset']}`, seed {results['seed']}, total runtime "
             f"{results['runtime_s']['total']:.0f} s. Every number below comes from the FMUs and "
             f"the MCAP traces in this folder. Tracking errors are RMS(e)/RMS(r) per channel over "
             f"the last second of each co-simulation, from its trace; next to them, the same "
             f"number for the linear closed loop (5.2) on the true linearization run from rest, "
             f"and its steady state (5.4). The two differ because the designs have very slow "
             f"closed-loop modes (the reference model's zero at z = 1, the linkage's PID "
             f"integrators, 1e2 to 1e5 s) whose start-up transient has not died out.", "",
             "| plant | design | identification (order id/true; H-inf relative error) | "
             "sensitivity at the command frequencies | tracking error, last 1 s (RMS e / RMS r) "
             "| robustness on the true plant |", "|---|---|---|---|---|---|"]
    lines += ["| " + " | ".join(row) + " |" for row in table_rows(results)]
    for key in results["studies"]:
        if "real_sensor" in results[key]:
            lines += real_sensor_table(key, results[key]["real_sensor"])
    lines += ["", "## Checks", ""]
    lines += [f"- **{'pass' if c['passed'] else 'FAIL'}**: {c['claim']} ({_values(c['values'])})"
              for c in results["checks"]]
    lines += ["", "## Figures", ""]
    for key in results["studies"]:
        for name, file in results[key]["figures"].items():
            lines += [f"![{key} {name}]({file})", ""]
    lines += ["## Where this differs from the paper", ""]
    for key in results["studies"]:
        lines += _mixed_differences(results[key]["designs"])
    lines += _DIFFERENCES
    lines += ["", "## Runtimes [s]", ""]
    lines += [f"- {k}: {v:.1f}" for k, v in results["runtime_s"].items()]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    write_html(out / "report.md")


def real_sensor_table(key, real):
    """Markdown: the real accelerometer's table, a row per noise level."""
    parameters = ", ".join(f"{k} = {v}" for k, v in real["parameters"].items())
    lines = ["", f"## {key}: a real accelerometer", "",
             f"The accelerometer senses 1 g and has biases ({parameters}), and white noise of "
             f"std sigma per 1e-4 s sample; sigma = {real['sensor']:g} m/s^2 is a 30 ug/sqrt(Hz) "
             f"class MEMS sensor. Each row: the experiment of the study identified with that "
             f"sensor, the compliance error against the FMU's linearization next to the "
             f"Cramer-Rao bound (CRB, RMS) of the experiment, the design from the measured noise "
             f"(docs/lqg.md), and the co-simulated tracking with the same sensor in the loop.", "",
             "| sigma [m/s^2] | measured | structure | compliance error at the commands (CRB) | "
             "worst over 0.5-10 Hz (CRB) | tracking, last 1 s |", "|---|---|---|---|---|---|"]
    for row in real["rows"]:
        crb = row["crb_at"] or {}
        at = ", ".join(f"{f}: {100 * v:.3g} %" + (f" ({100 * crb[f]:.2g} %)" if f in crb else "")
                       for f, v in row["error_at"].items())
        band = f"{100 * row['error_band_max']:.3g} %" + (
            f" ({100 * row['crb_band_max']:.2g} %)" if row["crb_band_max"] is not None else "")
        tracking = row.get("tracking", {}).get("from_trace")
        lines.append(f"| {row['sigma']:g} | {', '.join(f'{v:.3g}' for v in row['noise_measured'] or [])} "
                     f"| {row['structure']} | {at} | {band} | "
                     + (_pct(tracking) if tracking else "co-simulation failed") + " |")
    return lines


def _values(values):
    if isinstance(values, dict):
        return "; ".join(f"{k} {_values(v)}" for k, v in values.items())
    if isinstance(values, (list, tuple)):
        return _pct(values)
    return f"{values:.3g}"


def _mixed_differences(designs):
    """What the mixed designs with the paper's and the working weights show, if made."""
    paper, working = designs.get("mixed_paper_weights", {}), designs.get("mixed_working_weights", {})
    plain = designs.get("lqg", {})
    out = []
    if "refused" in paper:
        out.append(f"- Mixed sensitivity with the printed W_cs = 0.2 (z-0.999)/(z-0.99), positions "
                   f"in m: the design is refused ({paper['refused'][:200]}).")
    elif "sensitivity_at_commands" in paper and "sensitivity_at_commands" in plain:
        out.append(f"- Mixed sensitivity with the printed W_cs = 0.2 (z-0.999)/(z-0.99) and positions "
                   f"in m makes the sensitivity worse, not better: |S11|, |S22| at the commands "
                   f"{_pct(paper['sensitivity_at_commands'])} against plain LQG's "
                   f"{_pct(plain['sensitivity_at_commands'])}. W_cs weights accelerations [m/s²] "
                   f"while W_s weights positions [m]; the printed gain fits positions in mm, which "
                   f"is a guess. With the W_cs gain {working.get('w_cs_gain', '?')}, the working "
                   f"design gives {_pct(working.get('sensitivity_at_commands', []))}: the paper's "
                   f"Fig. 8 improvement. The printed W_s = W_r also has its zero at exactly "
                   f"z = 1, which leaves a closed-loop pole within 1e-8 of the unit circle, "
                   f"inside or outside by rounding; the working W_s moves it to 1 - 1e-6.")
    return out


#: What differs from the paper whatever the plant.
_DIFFERENCES = [
    "- (7.6) as printed drops the D_cs·C_acc and D_cs·D_acc terms that (7.3) implies; "
    "the design uses them (docs/lqg.md).",
    "- The paper identifies with plain white noise at ts = 1e-4 s; here the excitation is "
    "held over several steps (each study's hold) and N4SID runs at the hold rate, then the "
    "model is mapped exactly to 1e-4 s (docs/identification.md explains why the paper's "
    "path breaks down).",
    "- The compliance uses the exact C_acc A_c⁻² by default; the printed Markov-parameter "
    "fit (4.11) carries a half-sample error (docs/identification.md)."]


#: The paper's figures a study may draw (its ``figures``), each from the study's results.
FIGURES = {"fig4": _fig4_of, "fig8": _fig8_of, "fig9": _fig9_of}
