"""The steps of ``cosim paper``: identify a plant, design its controllers, co-simulate them.

Every co-simulation goes through a system file written next to its trace, so
a user can rerun any of them with ``cosim run`` and replay it with
``cosim replay``.
"""
import time

import numpy as np

from controllers.timing import NOMINAL_COUPLING

from . import paper_report
from ..files import study as studies
from ..master.simulator import SimulationStopped, simulate
from ..files.system import SystemFileError, load_system_file

#: The co-simulation is checked against the linear closed loop on the true model driven
#: by the same commands from rest, as max_i |E_cosim,i - E_linear,i| <= the study's
#: ``linear_agreement``, with E_i = RMS(e_i) / RMS(r_i) over the last second (a
#: difference of error ratios; the study files say why each plant's is what it is).
#: Where a design's gap exceeds that (the robust mixed design's slow modes respond to
#: the DC accelerations the linkage's nonlinearity makes of the sines), the loop runs
#: again at this fraction of the commands: the linear theory must then hold, and the
#: largest deviation from the linear loop, relative to the command, must have shrunk
#: with the commands at least 5 times (a quadratic nonlinearity's shrinks 10 times).
SMALL = 0.1

#: Each design, its timing (controllers.timing) and so the coupling it is co-simulated
#: in: "paper" timing in our Gauss-Seidel master (the paper's figures), "delayed" under
#: Jacobi coupling, as libcosim and ecos run it.
DESIGNS = {
    "lqg": {"label": "plain LQG (3.2)-(3.5), paper timing", "mixed": False, "timing": "paper"},
    "lqg_delayed": {"label": "plain LQG, delayed timing", "mixed": False, "timing": "delayed"},
    "mixed_paper_weights": {"label": "mixed sensitivity, paper's weights (W_cs gain 0.2)",
                            "mixed": True, "weights": "paper", "timing": "paper"},
    "mixed_working_weights": {"label": "mixed sensitivity, working weights, paper timing",
                              "mixed": True, "weights": "working", "timing": "paper"},
    "mixed_working_delayed": {"label": "mixed sensitivity, working weights, delayed timing",
                              "mixed": True, "weights": "working", "timing": "delayed"},
    "mixed_robust_delayed": {"label": "mixed sensitivity, robust settings, delayed timing",
                             "mixed": True, "weights": "robust", "timing": "delayed"},
}


def check(study):
    """Refuse a study whose designs or figures ``cosim paper`` does not know, before any run."""
    for key, known in (("designs", DESIGNS), ("figures", paper_report.FIGURES)):
        unknown = [name for name in getattr(study, key) if name not in known]
        if unknown:
            raise SystemFileError(f"{study.path}: {key}: unknown {', '.join(map(repr, unknown))}; "
                                  f"valid: {', '.join(known)}.")


def identification_study(study, preset, seed, out, say):
    """The study's experiment, its estimator, and the validation against the FMU's
    linearization; the model file and figures go to ``out``."""
    from controllers.identification_plots import plot_bode, plot_periodic, plot_singular_values
    from controllers.validation import validation_report
    from ..files.excitations import PERIODIC, excitation_of
    from .identification import run_and_estimate
    from .linearize import true_model
    started = time.perf_counter()
    plant, key = study.plant, study.key
    periodic = excitation_of(study.experiment.identification, study.path)["kind"] in PERIODIC
    length = ({"periods": preset.identification_periods} if periodic
              else {"duration": preset.identification_s})
    model, result, _ = run_and_estimate(
        study.experiment, trace=out / f"{key}_experiment.mcap", say=say, seed=seed, **length)
    model.save(out / f"{key}_model.json")
    truth = true_model(study, model.ts)
    report = validation_report(model, truth, plant, study.commands["frequencies"])
    if periodic:
        plot_periodic(result, model, out / f"{key}_estimator.png")
    else:
        plot_singular_values(result, out / f"{key}_singular_values.png")
    plot_bode(report, out / f"{key}_identification.png")
    say(f"{plant}: identified order {model.n_states} (true {report.order_true}), inertance "
        f"error {report.inertance.hinf_relative:.2e}, compliance error "
        f"{report.compliance.hinf_relative:.2e} in band")
    return {"model": model, "truth": truth, "validation": report,
            "runtime_s": time.perf_counter() - started}


def closed_loop_study(study, identified, preset, out, say):
    """Make each of the study's designs from the ``identified`` model
    (``identification_study``), analyse it on the true plant, co-simulate it, and plot."""
    plant, key, commands = study.plant, study.key, study.commands
    results = {"plant": plant, "identification": identified["validation"], "designs": {},
               "runtime_s": {"identification": identified["runtime_s"]}}
    runs = {}
    for name in study.designs:
        started = time.perf_counter()
        entry, controller = _design(identified["model"], name,
                                    out / f"{key}_{name}_controller.json", f"{key}_model.json")
        results["designs"][name] = entry
        if controller is None:
            say(f"{plant} {name}: design refused: {entry['refused']}")
            continue
        coupling = NOMINAL_COUPLING[controller.timing]
        entry.update(_analysis(identified["truth"], controller, commands, coupling))
        if not entry["stable_on_true_plant"]:
            say(f"{plant} {name}: unstable on the true plant; no co-simulation")
            continue
        try:
            entry["tracking"], runs[name], entry["files"] = _co_simulate(
                study, name, identified["truth"], controller, coupling, preset, out, say)
        except SimulationStopped as e:
            entry["co_simulation_failed"] = str(e)
            say(f"{plant} {name}: the co-simulation failed: {e}")
            continue
        entry["runtime_s"] = time.perf_counter() - started
        say(f"{plant} {name}: tracking error (last 1 s, RMS e / RMS r) "
            f"{', '.join(f'{v:.2%}' for v in entry['tracking']['from_trace'])}; linear loop "
            f"from rest {', '.join(f'{v:.2%}' for v in entry['tracking']['linear_simulation'])}")
    results["figures"] = paper_report.figures(study, identified["truth"], results, runs, out)
    return results


def _co_simulate(study, name, truth, controller, coupling, preset, out, say,
                 plant_parameters=None):
    """Run the closed loop through a system file and its trace; (tracking, run, files).

    Under Jacobi coupling a closed loop with a rotation block (the linkage's) runs as
    users deploy it in a Jacobi master: its controller exported as an FMU with (6.14)
    built in (`cosim export-controller --rotation`).  A separate rotation block would add
    a step of its own: in a Jacobi step every block, the rotation too, sees the outputs of
    the step before.  ``plant_parameters`` go into the plant block (a real sensor's).
    """
    from ..fmi.export import export
    plant, key, commands = study.plant, study.key, study.commands
    controller_file = f"{key}_{name}_controller.json"
    built_in = coupling == "jacobi" and bool(studies.rotation_blocks(study.closed_loop))
    if built_in:
        controller_file = export(controller, out / f"{key}_{name}_controller.fmu",
                                 rotation=True).path.name
    def run(stem, run_commands):
        trace = out / f"{stem}.mcap"
        edited = studies.closed_loop_system(study, out / controller_file, preset.tracking_s,
                                            coupling, run_commands, built_in, plant_parameters)
        system = studies.save(edited, out / f"{stem}.toml", f"{plant} closed loop with "
                              f"{controller_file}, written by `cosim paper`")
        say(f"{plant} {name}: co-simulating {preset.tracking_s:g} s, {coupling} coupling"
            f"{', controller FMU with (6.14) built in' if built_in else ''} -> {trace.name}")
        sim = load_system_file(system)
        simulate(sim.build(), sim.step_size, preset.tracking_s, trace=trace, keep=None,
                 metadata={"system_file": sim.text, "system_path": str(system)},
                 scene=sim.trace_scene())
        return (*_tracking(study, truth, controller, trace, run_commands, coupling), system,
                trace)
    tracking, trace_run, system, trace = run(f"{key}_{name}", commands)
    if tracking["cosim_vs_linear"] > tracking["tolerance"]:
        # Is the gap the plant's nonlinearity?  Then it shrinks with the commands.
        small = {**commands, "amplitudes": [SMALL * a for a in commands["amplitudes"]]}
        again = run(f"{key}_{name}_small", small)[0]
        tracking["small_commands"] = {"scale": SMALL, **{k: again[k] for k in (
            "cosim_vs_linear", "deviation_over_command")}}
    return tracking, trace_run, {"system": system.name, "trace": trace.name,
                                 "controller": controller_file}


def _design(model, name, path, model_file):
    from controllers import lqg, weights
    spec = DESIGNS[name]
    options, entry = {"timing": spec["timing"]}, {"label": spec["label"], "timing": spec["timing"],
                                                  "coupling": NOMINAL_COUPLING[spec["timing"]]}
    if spec["mixed"]:
        preset = weights.MIXED_PRESETS[spec["weights"]]
        options.update(mixed=True, **preset(model.ts))
        entry["w_cs_gain"] = preset()["W_cs"].num[0]  # its gain at the paper's ts
    try:
        controller = lqg.design(model, model_file=model_file, **options)
    except ValueError as e:
        return {**entry, "refused": str(e)}, None
    controller.save(path)
    entry["riccati"] = controller.provenance.get("riccati")
    return entry, controller


def _analysis(truth, controller, commands, coupling):
    from controllers import analysis, robustness
    freqs = commands["frequencies"]
    G = analysis.frequency_response(analysis.closed_loop(truth, controller, coupling), freqs,
                                    truth.ts)
    report = robustness.report(truth, controller)
    return {"sensitivity_at_commands": [float(abs(G[i][i, i])) for i in range(len(freqs))],
            "stable_on_true_plant": report.couplings[coupling].stable,
            "runs_under_jacobi": report.couplings["jacobi"].stable,
            "robustness_on_true_plant": report}


def _tracking(study, truth, controller, trace_path, commands, coupling):
    """Tracking errors from the trace, against the linear closed loop driven by the same commands."""
    from controllers import analysis
    from traces.reader import read
    trace = read(trace_path)
    time_s, _ = trace.series(study.positions[0])
    p = np.column_stack([trace.series(port)[1] for port in study.positions])
    r = np.column_stack([trace.series(port)[1] for port in study.references])
    e = (p - p[0]) - r  # the plant starts at rest: p[0] is the equilibrium
    e_linear = analysis.error_response(truth, controller, r, coupling=coupling)
    last = np.count_nonzero(time_s >= time_s[-1] - 1.0 + 1e-9)  # the last second
    from_trace = analysis.tracking_ratio(e, r, last)
    linear = analysis.tracking_ratio(e_linear, r, last)
    return ({"from_trace": from_trace.tolist(),
             "linear_simulation": linear.tolist(),
             "linear_prediction": analysis.tracking_error(truth, controller, commands["amplitudes"],
                                                          commands["frequencies"],
                                                          coupling).tolist(),
             "cosim_vs_linear": float(np.max(np.abs(from_trace - linear))),
             # the largest gap between the two error signals, relative to the command
             "deviation_over_command": float(np.max(np.abs(e - e_linear)) / np.max(np.abs(r))),
             "tolerance": study.linear_agreement},
            {"time": time_s, "position": p - p[0], "command": r, "error": e})


def real_sensor_study(study, preset, seed, out, say):
    """The study's [real_sensor]: at each noise level (the table's, or with the quick
    preset the sensor's alone and 0), the experiment with the real accelerometer's
    parameters, its identification, the compliance error against the FMU's linearization
    next to the experiment's Cramer-Rao bound, the design from the measured noise, and a
    co-simulation with the same sensor (another noise seed) under the nominal coupling of
    the delayed timing.

    Returns
    -------
    dict
        {"sensor": sigma, "rows": [{"sigma", "order", "error_at", "crb_at", "stated_q95_at",
        "tracking", "jitter_m", ...}]}, JSON-ready.
    """
    from controllers.validation import validation_report
    from controllers import frequency_ml, uncertainty
    from .design import design_controller
    from .identification import run_and_estimate
    from .linearize import true_model
    table = study.real_sensor
    sigmas = (sorted({0.0, table["sensor"]}) if preset.identification_periods
              else sorted({*table["sigmas"], table["sensor"]}))
    commands = study.commands
    frequencies = commands["frequencies"]
    truth, rows = None, []
    for sigma in sigmas:
        name = f"sensor_{sigma:g}".replace(".", "p").replace("-", "m")  # a C identifier
        sensor = {**table["parameters"], table["noise"]: sigma}
        say(f"{study.plant} real sensor, sigma = {sigma:g} m/s^2: identification ...")
        experiment = studies.with_plant_parameters(study, study.experiment,
                                                   {**sensor, "acc_noise_seed": seed})
        model, result, _ = run_and_estimate(
            experiment, seed=seed, periods=preset.identification_periods)
        model.save(out / f"{study.key}_{name}_model.json")
        truth = truth or true_model(study, model.ts)
        error = validation_report(model, truth, study.plant, frequencies).compliance
        crb = uncertainty.cramer_rao(truth, result.best, frequency_ml.Problem.of(result.data),
                                     frequencies) if hasattr(result, "data") else None
        controller = design_controller(model, f"{study.key}_{name}_model.json",
                                       commands=(commands["amplitudes"], frequencies))
        coupling = NOMINAL_COUPLING[controller.timing]
        row = {"sigma": sigma, "order": model.n_states, "structure": result.choice
               if hasattr(result, "choice") else str(model.n_states),
               "noise_measured": model.noise, "error_at": error.at,
               "error_band_max": error.pointwise_max,
               "crb_at": {f: v["rms"] for f, v in crb["at"].items()} if crb else None,
               "crb_band_max": crb["band"]["max_rms"] if crb else None,
               "stated_q95_at": {f: v["q95"] for f, v in
                                 model.provenance.get("uncertainty", {}).get("at", {}).items()},
               "design_noise": controller.provenance["sensor_noise"]}
        try:
            row["tracking"], _, row["files"] = _co_simulate(
                study, name, truth, controller, coupling, preset, out, say,
                plant_parameters={**sensor, "acc_noise_seed": seed + 100})
        except SimulationStopped as e:
            row["co_simulation_failed"] = str(e)
        say(f"{study.plant} real sensor, sigma = {sigma:g}: order {row['structure']}, compliance "
            f"error at the commands " + ", ".join(f"{f} {v:.3%}" for f, v in error.at.items())
            + (" (CRB " + ", ".join(f"{row['crb_at'][f]:.3%}" for f in error.at) + ")"
               if crb else "")
            + (f"; tracking {', '.join(f'{v:.2%}' for v in row['tracking']['from_trace'])}"
               if "tracking" in row else "; the co-simulation failed"))
        rows.append(row)
    return {"sensor": table["sensor"], "parameters": table["parameters"],
            "error_bound": table["error_bound"], "rows": rows}
