"""``cosim paper``: the paper reproduced end to end in co-simulation, from FMU plants only.

For each plant (TwoMass.fmu, Sec. II-V; TwoBarLinkage.fmu, Sec. VI-VIII):

1. the excitation experiment through the master, recorded to MCAP, and the
   acceleration-based identification with its compliance (Sec. IV,
   ``controllers.identify``), validated against the FMU's true linearization;
2. the LQG design from the identified model (Sec. III; for the linkage also
   the mixed-sensitivity design of Sec. VII, with the paper's and with working
   weights), ``controllers.lqg``;
3. a co-simulation of the closed loop at 1e-4 s with the sinusoidal commands of
   Sec. V / VIII, written as a system file and run by the master, recorded to
   MCAP; the tracking errors are computed from those traces and checked
   against the linear closed-loop prediction (5.2)-(5.5) on the true plant;
4. Figs. 4, 8 and 9 and a report (``cosim.paper_report``).
"""
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.matrix_file import plain
from traces.arguments import NONNEGATIVE_WHOLE

from . import fmus
from .linearize import linearize

PAPER_J0 = [[0.933, 0.433], [1.116, 0.25]]  # (6.8) at Θ_eq = (-π/6, -π/6), 3 digits

#: The commands of the paper: amplitudes [m] and frequencies [Hz] per channel.
COMMANDS = {
    "TwoMass": {"amplitudes": [1e-3, 1e-3], "frequencies": [1.0, 2.0]},          # Sec. V, Fig. 4
    "TwoBarLinkage": {"amplitudes": [1e-3, 2e-3], "frequencies": [6.36, 3.18]},  # Sec. VIII, Fig. 9
}


@dataclass
class Preset:
    """How long each part runs; ``tracking_s`` is the co-simulated time of each closed loop,
    the last second of which gives the tracking error."""

    identification_s: float
    tracking_s: float


PRESETS = {"full": Preset(identification_s=50.0, tracking_s=10.0),
           "quick": Preset(identification_s=20.0, tracking_s=4.0)}

#: The bounds the paper's claims translate to (issue "cosim paper"): RMS error / RMS command.
BOUNDS = {"two_mass_tracking": 0.05, "linkage_plain_tracking": 0.10}
#: The accelerometer gain errors a delayed-timing design must survive under both couplings
#: (issue "controllers that survive deployment")
DELAYED_GAIN_TOLERANCE = (-0.50, 0.10)
#: ... and the robust mixed design, with its tracking advantage over plain (the same issue)
MIXED_GAIN_TOLERANCE = (-0.20, 0.05)


def register(sub):
    p = sub.add_parser("paper")
    p.add_argument("--quick", action="store_true",
                   help="shorter experiments and runs (under a minute), for CI and a first look")
    p.add_argument("--seed", type=NONNEGATIVE_WHOLE, default=1, help="seed of the excitation (default 1)")
    p.add_argument("-o", "--output", default="paper_output",
                   help="folder for the report, figures, traces and files (default paper_output)")
    p.add_argument("--json", action="store_true", help="print the results table as JSON on stdout")
    p.set_defaults(func=run)


class Log:
    """Progress lines on stderr with the elapsed time, so stdout stays clean for --json."""

    def __init__(self):
        self.start = time.perf_counter()

    def __call__(self, text):
        print(f"[{time.perf_counter() - self.start:6.1f} s] {text}", file=sys.stderr, flush=True)


def plant_facts():
    """J0 (6.8) and the linkage's equilibrium, from the FMU's linearization."""
    linkage = linearize(fmus.path("TwoBarLinkage"))
    idx = lambda names, of: [of.index(n) for n in names]
    J0 = linkage.C[np.ix_(idx(["X", "Y"], linkage.outputs), idx(["theta1", "theta2"], linkage.states))]
    return {"theta_eq_rad": [float(v) for v in linkage.x0[:2]],
            "J0": J0.round(6).tolist(), "J0_paper": PAPER_J0,
            "J0_matches_paper_to_3_digits": bool(np.all(np.round(J0, 3) == PAPER_J0))}


def run(args):
    from . import paper_report
    from .paper_steps import closed_loop_study, identification_study
    preset = PRESETS["quick" if args.quick else "full"]
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    say = Log()
    say(f"cosim paper ({'quick' if args.quick else 'full'} preset, seed {args.seed}) -> {out}/")
    results = {"preset": "quick" if args.quick else "full", "seed": args.seed,
               "preset_settings": preset.__dict__, "linkage_facts": plant_facts(), "runtime_s": {}}
    for plant, key, designs in (("TwoMass", "two_mass", ["lqg", "lqg_delayed"]),
                                ("TwoBarLinkage", "linkage",
                                 ["lqg", "lqg_delayed", "mixed_paper_weights",
                                  "mixed_working_weights", "mixed_working_delayed",
                                  "mixed_robust_delayed"])):
        started = time.perf_counter()
        study = identification_study(plant, key, preset, args.seed, out, say)
        results[key] = closed_loop_study(plant, key, study, designs, COMMANDS[plant], preset,
                                         out, say)
        results["runtime_s"][key] = time.perf_counter() - started
    results["runtime_s"]["total"] = time.perf_counter() - say.start
    results["checks"] = checks(results)
    paper_report.write(results, out)
    (out / "results.json").write_text(json.dumps(results, indent=1, default=plain))
    say(f"report: {out / 'report.md'}")
    if args.json:
        print(json.dumps(results, indent=1, default=plain))
    else:
        print(paper_report.summary_text(results))
    return 0 if all(c["passed"] for c in results["checks"]) else 1


def checks(results):
    """The paper's claims as pass/fail lines, each with the numbers behind it."""
    tm = results["two_mass"]["designs"]["lqg"]["tracking"]["from_trace"]
    lk = results["linkage"]["designs"]
    plain_lqg = lk["lqg"]["tracking"]["from_trace"]
    out = [{"claim": "two-mass LQG tracks both commands within 5 %",
            "values": tm, "passed": max(tm) <= BOUNDS["two_mass_tracking"]},
           {"claim": "linkage plain LQG tracks X and Y within 10 %",
            "values": plain_lqg, "passed": max(plain_lqg) <= BOUNDS["linkage_plain_tracking"]}]
    working = lk["mixed_working_weights"]
    if "tracking" in working:
        mixed = working["tracking"]["from_trace"]
        out.append({"claim": "mixed sensitivity (working weights) beats plain LQG in X and Y",
                    "values": {"mixed": mixed, "plain": plain_lqg},
                    "passed": all(m < p for m, p in zip(mixed, plain_lqg))})
    robust = lk["mixed_robust_delayed"]
    if "tracking" in robust and "tracking" in lk["lqg_delayed"]:
        mixed, plain_delayed = robust["tracking"]["from_trace"], lk["lqg_delayed"]["tracking"]["from_trace"]
        ranges = [robust["robustness_on_true_plant"]["couplings"][c].get(
            "acc_gain_error_range", {}).get("strict", [0.0, 0.0]) for c in ("gauss-seidel", "jacobi")]
        low, high = MIXED_GAIN_TOLERANCE
        out.append({"claim": f"mixed sensitivity (robust, delayed) beats delayed plain LQG in X and "
                             f"Y and survives {low:+.0%} .. {high:+.0%} gain errors under both "
                             f"couplings",
                    "values": {"mixed": mixed, "plain": plain_delayed, "gauss-seidel": ranges[0],
                               "jacobi": ranges[1]},
                    "passed": all(m < p for m, p in zip(mixed, plain_delayed))
                    and all(r[0] <= low and r[1] >= high for r in ranges)})
    for key, bound in (("two_mass", BOUNDS["two_mass_tracking"]),
                       ("linkage", BOUNDS["linkage_plain_tracking"])):
        designs = results[key]["designs"]
        delayed = designs["lqg_delayed"]
        if "tracking" in delayed:
            values = delayed["tracking"]["from_trace"]
            out.append({"claim": f"{key} delayed-timing LQG tracks within {bound:.0%} under Jacobi "
                                 f"coupling", "values": values, "passed": max(values) <= bound})
        ranges = [designs["lqg_delayed"].get("robustness_on_true_plant", {}).get("couplings", {})
                  .get(c, {}).get("acc_gain_error_range", {}).get("strict", [0.0, 0.0])
                  for c in ("gauss-seidel", "jacobi")]
        low, high = DELAYED_GAIN_TOLERANCE
        out.append({"claim": f"{key} delayed-timing LQG survives accelerometer gain errors of "
                             f"{low:+.0%} .. {high:+.0%} under both couplings",
                    "values": {"gauss-seidel": ranges[0], "jacobi": ranges[1]},
                    "passed": all(r[0] <= low and r[1] >= high for r in ranges)})
        if "refused" not in designs["lqg"]:
            out.append({"claim": f"{key} paper-timing LQG is unstable under Jacobi coupling (as "
                                 f"libcosim and ecos run it), as the analysis says",
                        "values": {"ρ(A_cl) under Jacobi": designs["lqg"][
                            "robustness_on_true_plant"]["couplings"]["jacobi"][
                            "closed_loop_spectral_radius"]},
                        "passed": not designs["lqg"]["runs_under_jacobi"]})
    for key in ("two_mass", "linkage"):
        for name, d in results[key]["designs"].items():
            if "tracking" in d:
                out.append(_linear_agreement(key, name, d["tracking"]))
    return out


def _linear_agreement(key, name, tracking):
    """The co-simulation against the linear closed loop, at the commands or, where the gap is
    larger there, at a fraction of them (cosim.paper_steps.SMALL)."""
    gap, tol = tracking["cosim_vs_linear"], tracking["tolerance"]
    claim = {"claim": f"{key} {name}: the co-simulated tracking error is the linear closed "
                      f"loop's within {tol:g}", "values": gap, "passed": gap <= tol}
    small = tracking.get("small_commands")
    if small is not None:
        claim.update(
            claim=claim["claim"] + f" at {small['scale']:g} of the commands (at the commands the "
                                   f"gap, {gap:.3g}, is the plant's nonlinearity: the deviation "
                                   f"from the linear loop shrinks with the commands at least 5 "
                                   f"times)",
            values={"gap at the commands": gap, "gap at the small commands": small["cosim_vs_linear"],
                    "deviation / command at the commands": tracking["deviation_over_command"],
                    "deviation / command at the small commands": small["deviation_over_command"]},
            passed=small["cosim_vs_linear"] <= tol
            and small["deviation_over_command"] <= tracking["deviation_over_command"] / 5)
    return claim
