"""The frontier of tracking against accelerometer noise, and each identification against
its Cramer-Rao bound (issue 30).

For each plant and each noise level sigma [m/s^2 per 1e-4 s sample], three loops, each
co-simulated 10 s under Jacobi coupling (the linkage's controller an FMU with (6.14) built
in), tracking RMS(e)/RMS(r) over the last second:

- default: today's default design (fictitious D_2 = 0.01) on the FMU's exact
  linearization, with the noise in the loop;
- aware: the design from the measured noise on the exact linearization (the model given
  the noise sigma; controllers.sensor_noise);
- chain: the whole chain from data, the study's experiment with the real sensor (1 g for
  the linkage, biases, the noise) identified, designed from its measured noise, and run
  with the same sensor (another noise seed).

For the chain it prints the identified structure, the compliance error at the commands
and its worst over 0.5-10 Hz against the FMU's linearization, with the CRB of the
experiment, and the experiment's length.  The line "noise-aware beats the default from"
gives the smallest sigma where the aware design tracks better than the default by more
than 0.5 points in some channel.

    python benchmarks/real_sensor.py [--plants linkage two_mass] [--sigmas 0 0.001 ...]
"""
import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from controllers import frequency_ml, uncertainty
from controllers.validation import validation_report
from cosim.fmi.export import export
from cosim.files import study as studies
from cosim.workflows.design import design_controller
from cosim.workflows.identification import run_and_estimate
from cosim.workflows.linearize import true_model
from cosim.master.simulator import SimulationStopped, simulate
from cosim.files.system import load_system_file

PLANTS = {"linkage": "TwoBarLinkage", "two_mass": "TwoMass"}
SIGMAS = [0.0, 0.001, 0.003, 0.01, 0.02, 0.03, 0.1, 0.3]


def sensor(study, sigma):
    """The plant's parameters of the real sensor at noise ``sigma``."""
    table = study.real_sensor or {"parameters": {"acc1_bias": 0.05, "acc2_bias": -0.03},
                                  "noise": "acc_noise_std"}
    return {**table["parameters"], table["noise"]: sigma}


def tracking(study, controller, folder, name, parameters):
    """RMS(e)/RMS(r) of a 10 s Jacobi co-simulation, last second; None if it diverged."""
    built_in = bool(studies.rotation_blocks(study.closed_loop))
    path = folder / f"{name}.json"
    controller.save(path)
    if built_in:
        path = export(controller, folder / f"{name}.fmu", rotation=True).path
    system = studies.closed_loop_system(study, path, 10.0, "jacobi", None, built_in,
                                        {**parameters, "acc_noise_seed": 7})
    file = studies.save(system, folder / f"{name}.toml", "benchmarks/real_sensor.py")
    loaded = load_system_file(file)
    try:
        result = simulate(loaded.build(), loaded.step_size, 10.0)
    except SimulationStopped:
        return None
    p = np.column_stack([result[port] for port in study.positions])
    r = np.column_stack([result[port] for port in study.references])
    e, last = p - p[0] - r, result.time >= result.time[-1] - 1.0 + 1e-9  # starts at rest
    return np.sqrt(np.mean(e[last] ** 2, axis=0) / np.mean(r[last] ** 2, axis=0))


def run(plant, sigmas, folder):
    study = studies.for_plant(PLANTS[plant])
    truth = true_model(study, 1e-4)
    commands = (study.commands["amplitudes"], study.commands["frequencies"])
    default = design_controller(truth, "true model", D2=None)
    print(f"\n{plant}: commands {commands}; tracking X, Y [%] under Jacobi, 10 s, last second")
    print(f"{'sigma':>7} | {'default':>13} | {'aware':>13} | {'chain':>13} | structure | "
          f"compliance error at the commands (CRB) | worst 0.5-10 Hz (CRB) | id s")
    rows = []
    for sigma in sigmas:
        noise_parameter = (study.real_sensor or {"noise": "acc_noise_std"})["noise"]
        loop_default = tracking(study, default, folder, f"{plant}_default", {noise_parameter: sigma})
        aware = design_controller(dataclasses.replace(truth, noise=[sigma] * 2), "true model")
        loop_aware = tracking(study, aware, folder, f"{plant}_aware", {noise_parameter: sigma})
        started = time.perf_counter()
        experiment = studies.with_plant_parameters(study, study.experiment,
                                                   {**sensor(study, sigma), "acc_noise_seed": 1})
        model, result, record = run_and_estimate(experiment)
        seconds = time.perf_counter() - started
        frequencies = commands[1]
        error = validation_report(model, truth, study.plant, frequencies).compliance
        crb = uncertainty.cramer_rao(truth, result.best, frequency_ml.Problem.of(result.data),
                                     frequencies)
        controller = design_controller(model, "identified", commands=commands)
        loop_chain = tracking(study, controller, folder, f"{plant}_chain", sensor(study, sigma))
        fmt = lambda t: "diverged" if t is None else ", ".join(f"{100 * v:5.2f}" for v in t)
        at = ", ".join(f"{100 * error.at[f]:.3g} ({100 * crb['at'][f]['rms']:.2g})"
                       for f in error.at)
        print(f"{sigma:7g} | {fmt(loop_default):>13} | {fmt(loop_aware):>13} | "
              f"{fmt(loop_chain):>13} | {result.choice:9s} | {at} % | "
              f"{100 * error.pointwise_max:.3g} ({100 * crb['band']['max_rms']:.2g}) % | "
              f"{seconds:.1f}")
        rows.append((sigma, loop_default, loop_aware, loop_chain))
    beats = [s for s, d, a, _ in rows if d is None and a is not None
             or d is not None and a is not None and np.max(d - a) > 0.005]
    print(f"noise-aware beats the default from sigma = {min(beats):g}" if beats else
          "noise-aware never beats the default by 0.5 points here")
    spec = record.settings["excitation"]
    print(f"experiment: {spec['kind']}, {record.settings['duration']:g} s of excitation "
          f"(+ {record.settings['period_steps'] * 1e-4:g} s of validation and 2 x "
          f"{record.settings['rest_s']:g} s at rest in cosim identify)")


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plants", nargs="+", default=list(PLANTS), choices=list(PLANTS))
    parser.add_argument("--sigmas", nargs="+", type=float, default=SIGMAS)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        for plant in args.plants:
            run(plant, args.sigmas, Path(folder))


if __name__ == "__main__":
    main()
