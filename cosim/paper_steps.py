"""The steps of ``cosim paper``: identify a plant, design its controllers, co-simulate them.

Every co-simulation goes through a system file written next to its trace, so
a user can rerun any of them with ``cosim run`` and replay it with
``cosim replay``.
"""
import time

import numpy as np

from controllers.timing import NOMINAL_COUPLING

from . import paper_report
from .simulator import simulate
from .system import load as load_system

HOLD = 100  # steps each excitation value is held: the multi-rate path (docs/identification.md)
#: Tolerances of co-simulation against the linear closed loop on the true model
#: driven by the same commands from rest, as max_i |E_cosim,i - E_linear,i|, with
#: E_i = RMS(e_i) / RMS(r_i) over the last second (a difference of error ratios).
#: TwoMass is linear: the FMU (RK4) matches the exact ZOH model to about 1e-9
#: per sample (tests/test_two_mass.py), and the LQG closed loop has a mode at
#: |z| = 1 - 1e-9 that integrates such differences over a run (measured: 1e-7).
#: The linkage is nonlinear; its departure from the linear loop grows with the
#: square of the command amplitude (tests/test_analysis.py) and is 0.1 to 0.8
#: points of the error ratio at the paper's millimetre commands (measured).
LINEAR_AGREEMENT = {"TwoMass": 1e-5, "TwoBarLinkage": 1e-2}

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
}


def identification_study(plant, key, preset, seed, out, say):
    """Experiment, N4SID, compliance and validation; the model file and figures go to ``out``."""
    from controllers.identify import identify, plot_bode, plot_singular_values, summary, validate
    from controllers.model import true_model
    started = time.perf_counter()
    model, result = identify(plant, duration=preset.identification_s, hold=HOLD, seed=seed,
                             trace=out / f"{key}_experiment.mcap", progress=say)
    model.save(out / f"{key}_model.json")
    report = validate(model, plant)
    plot_singular_values(result, out / f"{key}_singular_values.png")
    plot_bode(report, out / f"{key}_identification.png")
    say(f"{plant}: identified order {model.n_states} (true {report['order_true']}), inertance "
        f"error {report['inertance']['hinf_relative']:.2e}, compliance error "
        f"{report['compliance']['hinf_relative']:.2e} in band")
    return {"model": model, "truth": true_model(plant, model.ts), "validation": summary(report),
            "runtime_s": time.perf_counter() - started}


def closed_loop_study(plant, key, study, designs, commands, preset, out, say):
    """Design each controller, analyse it on the true plant, co-simulate it, and plot."""
    results = {"identification": study["validation"], "designs": {},
               "runtime_s": {"identification": study["runtime_s"]}}
    runs = {}
    for name in designs:
        started = time.perf_counter()
        entry, controller = _design(study["model"], name, out / f"{key}_{name}_controller.json",
                                    f"{key}_model.json")
        results["designs"][name] = entry
        if controller is None:
            say(f"{plant} {name}: design refused: {entry['refused']}")
            continue
        coupling = NOMINAL_COUPLING[controller.timing]
        entry.update(_analysis(study["truth"], controller, commands, coupling))
        if not entry["stable_on_true_plant"]:
            say(f"{plant} {name}: unstable on the true plant; no co-simulation")
            continue
        trace = out / f"{key}_{name}.mcap"
        system = paper_report.write_system_file(plant, out / f"{key}_{name}.toml",
                                                controller_file=f"{key}_{name}_controller.json",
                                                commands=commands, stop_time=preset.tracking_s,
                                                coupling=coupling)
        say(f"{plant} {name}: co-simulating {preset.tracking_s:g} s, {coupling} coupling -> "
            f"{trace.name}")
        sim = load_system(system)
        result = simulate(sim.build(), sim.step_size, preset.tracking_s, trace=trace,
                          metadata={"system_file": sim.text, "system_path": str(system)})
        entry["tracking"], runs[name] = _tracking(plant, study["truth"], controller, trace,
                                                  commands, coupling)
        entry["files"] = {"system": system.name, "trace": trace.name,
                          "controller": f"{key}_{name}_controller.json"}
        entry["runtime_s"] = time.perf_counter() - started
        del result
        say(f"{plant} {name}: tracking error (last 1 s, RMS e / RMS r) "
            f"{', '.join(f'{v:.2%}' for v in entry['tracking']['from_trace'])}; linear loop "
            f"from rest {', '.join(f'{v:.2%}' for v in entry['tracking']['linear_simulation'])}")
    results["figures"] = paper_report.figures(plant, key, study, results, runs, commands, out)
    return results


def _design(model, name, path, model_file):
    from controllers import lqg, weights
    spec = DESIGNS[name]
    options, entry = {"timing": spec["timing"]}, {"label": spec["label"], "timing": spec["timing"],
                                                  "coupling": NOMINAL_COUPLING[spec["timing"]]}
    if spec["mixed"]:
        mixed = {"paper": weights.paper_mixed, "working": weights.working_mixed}[spec["weights"]]
        options.update(mixed=True, **mixed(model.ts))
        entry["w_cs_gain"] = {"paper": weights.W_CS_GAIN_PAPER,
                              "working": weights.W_CS_GAIN_WORKING}[spec["weights"]]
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
            "stable_on_true_plant": bool(report["couplings"][coupling]["stable"]),
            "runs_under_jacobi": bool(report["couplings"]["jacobi"]["stable"]),
            "robustness_on_true_plant": report}


def _tracking(plant, truth, controller, trace_path, commands, coupling):
    """Tracking errors from the trace, against the linear closed loop driven by the same commands."""
    from controllers import analysis
    from controllers.model import PLANT_PORTS
    from traces.reader import read
    trace = read(trace_path)
    positions = PLANT_PORTS[plant]["positions"]
    time_s, _ = trace.series(f"plant.{positions[0]}")
    p = np.column_stack([trace.series(f"plant.{n}")[1] for n in positions])
    r = np.column_stack([trace.series(f"reference.r{i + 1}")[1] for i in range(len(positions))])
    e = (p - p[0]) - r  # the plant starts at rest: p[0] is the equilibrium
    e_linear = analysis.simulate(truth, controller, r, coupling=coupling)
    last = time_s >= time_s[-1] - 1.0 + 1e-9
    rms = lambda v: np.sqrt(np.mean(v[last] ** 2, axis=0))
    return ({"from_trace": (rms(e) / rms(r)).tolist(),
             "linear_simulation": (rms(e_linear) / rms(r)).tolist(),
             "linear_prediction": analysis.tracking_error(truth, controller, commands["amplitudes"],
                                                          commands["frequencies"],
                                                          coupling).tolist(),
             "cosim_vs_linear": float(np.max(np.abs(rms(e) - rms(e_linear)) / rms(r))),
             "tolerance": LINEAR_AGREEMENT[plant]},
            {"time": time_s, "position": p - p[0], "command": r, "error": e})
