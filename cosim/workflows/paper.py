"""``cosim paper``: the paper reproduced end to end in co-simulation, from FMU plants only.

For each study file (``cosim.files.study``; the bundled ones, cosim/files/examples/studies/*.toml,
are the two-mass system's, Sec. II-V, and the linkage's, Sec. VI-VIII):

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
4. Figs. 4, 8 and 9 and a report (``cosim.workflows.paper_report``).
"""
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.matrix_file import plain

from ..files import study as studies
from .linearize import linearize


@dataclass
class Preset:
    """How long each part runs: the identification experiment's periods (a periodic
    excitation; None: the study's) or seconds (white noise), and ``tracking_s``, the
    co-simulated time of each closed loop, the last second of which gives the tracking
    error."""

    identification_periods: object
    identification_s: float
    tracking_s: float


PRESETS = {"full": Preset(identification_periods=None, identification_s=50.0, tracking_s=10.0),
           "quick": Preset(identification_periods=3, identification_s=20.0, tracking_s=4.0)}

#: The accelerometer gain errors a delayed-timing design must survive under both couplings
#: (issue "controllers that survive deployment")
DELAYED_GAIN_TOLERANCE = (-0.50, 0.10)
#: ... and the robust mixed design, with its tracking advantage over plain (the same issue)
MIXED_GAIN_TOLERANCE = (-0.20, 0.05)


class Log:
    """Progress lines on stderr with the elapsed time, so stdout stays clean for --json."""

    def __init__(self):
        self.start = time.perf_counter()

    def __call__(self, text):
        print(f"[{time.perf_counter() - self.start:6.1f} s] {text}", file=sys.stderr, flush=True)


def jacobian_facts(study):
    """The positions' Jacobian J0 (6.8) at the equilibrium, over the study's [jacobian]
    states, from the FMU's linearization, against the paper's print (3 digits)."""
    variables = [v for v, _ in study.plant_variables(study.positions)]
    lin = linearize(study.plant_fmu(), parameters=study.plant_parameters())
    states = [lin.states.index(n) for n in study.jacobian["states"]]
    J0 = lin.C[np.ix_([lin.outputs.index(v) for v in variables], states)]
    paper = study.jacobian["paper"]
    return {"theta_eq_rad": [float(lin.x0[i]) for i in states],
            "J0": J0.round(6).tolist(), "J0_paper": paper,
            "J0_matches_paper_to_3_digits": bool(np.all(np.round(J0, 3) == paper))}


def run(args):
    from . import paper_report
    from .paper_steps import check, closed_loop_study, identification_study, real_sensor_study
    preset = PRESETS["quick" if args.quick else "full"]
    chosen = [studies.load_study(p) for p in args.study] if args.study else studies.bundled()
    for study in chosen:
        check(study)
    keys = [s.key for s in chosen]
    if len(set(keys)) < len(keys):
        raise ValueError(f"paper: two studies have the same key ({', '.join(keys)}); each "
                         f"study's key names its files.")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ValueError(f"-o {out}: is a file; give a folder for the report (new or "
                         f"existing).")
    if not out.parent.is_dir():
        raise ValueError(f"-o {out}: the folder {out.parent} does not exist.")
    out.mkdir(exist_ok=True)
    say = Log()
    say(f"cosim paper ({'quick' if args.quick else 'full'} preset, seed {args.seed}) -> {out}/")
    results = {"preset": "quick" if args.quick else "full", "seed": args.seed,
               "preset_settings": preset.__dict__, "studies": keys,
               **{f"{s.key}_facts": jacobian_facts(s) for s in chosen if s.jacobian},
               "runtime_s": {}}
    for study in chosen:
        started = time.perf_counter()
        identified = identification_study(study, preset, args.seed, out, say)
        results[study.key] = closed_loop_study(study, identified, preset, out, say)
        if study.real_sensor:
            results[study.key]["real_sensor"] = real_sensor_study(study, preset, args.seed, out,
                                                                  say)
        results["runtime_s"][study.key] = time.perf_counter() - started
    results["runtime_s"]["total"] = time.perf_counter() - say.start
    results["checks"] = checks(results, chosen)
    paper_report.write(results, out)
    (out / "results.json").write_text(json.dumps(results, indent=1, default=plain))
    say(f"report: {out / 'report.md'}")
    if args.json:
        print(json.dumps(results, indent=1, default=plain))
    else:
        print(paper_report.summary_text(results))
    return 0 if all(c["passed"] for c in results["checks"]) else 1


def checks(results, studies):
    """The paper's claims as pass/fail lines, each with the numbers behind it: for each
    study, those its designs make (the tracking claim with the study's bound)."""
    out = []
    for claims in (_tracking_claims, _mixed_claims, _delayed_claims):
        for study in studies:
            out += claims(study, results[study.key]["designs"])
    for study in studies:
        for name, d in results[study.key]["designs"].items():
            if "tracking" in d:
                out.append(_linear_agreement(study.key, name, d["tracking"]))
    for study in studies:
        if "real_sensor" in results[study.key]:
            out += _real_sensor_claims(study, results[study.key]["real_sensor"])
    return out


#: The noise levels [m/s^2 per sample] up to which a real sensor must track within
#: REAL_SENSOR_AGREEMENT of the noise-free chain (issue 30).
QUIET_SENSOR = 0.01
REAL_SENSOR_AGREEMENT = 0.005


def _real_sensor_claims(study, real):
    """The real accelerometer's claims: at every noise level of the table, the compliance
    error at the commands within ``error_bound`` CRBs of the experiment and the
    co-simulated tracking within the study's bound; up to QUIET_SENSOR, the tracking within
    REAL_SENSOR_AGREEMENT of the noise-free chain."""
    out, key, bound = [], study.key, real["error_bound"]
    rows = {r["sigma"]: r for r in real["rows"]}
    for sigma, row in rows.items():
        tracking = row.get("tracking", {}).get("from_trace")
        if sigma > 0 and row["crb_at"]:
            ratios = [row["error_at"][f] / row["crb_at"][f] for f in row["error_at"]]
            out.append({"claim": f"{key} real sensor, sigma = {sigma:g} m/s^2: the compliance "
                                 f"error at the commands is within {bound:g} CRBs of the "
                                 f"experiment",
                        "passed": max(ratios) <= bound,
                        "values": {"error": row["error_at"], "crb": row["crb_at"],
                                   "ratio": ratios}})
        out.append({"claim": f"{key} real sensor, sigma = {sigma:g} m/s^2: tracks "
                             f"{_channels(study)} within {study.tracking_bound:.0%} under "
                             f"Jacobi coupling, with the sensor in the loop",
                    "passed": tracking is not None and max(tracking) <= study.tracking_bound,
                    "values": tracking})
    quiet = rows.get(0.0, {}).get("tracking", {}).get("from_trace")
    for sigma, row in rows.items():
        tracking = row.get("tracking", {}).get("from_trace")
        if 0 < sigma <= QUIET_SENSOR and quiet is not None:
            gap = max(abs(a - b) for a, b in zip(tracking or [np.inf] * 2, quiet))
            out.append({"claim": f"{key} real sensor, sigma = {sigma:g} m/s^2: tracks within "
                                 f"{REAL_SENSOR_AGREEMENT * 100:g} points of the noise-free "
                                 f"chain",
                        "passed": gap <= REAL_SENSOR_AGREEMENT,
                        "values": {"tracking": tracking, "noise_free": quiet, "gap": gap}})
    return out


def _from_trace(design):
    """The co-simulated tracking errors of a design, or None if it did not run."""
    return design.get("tracking", {}).get("from_trace")


def _channels(study):
    return " and ".join(studies.port_names(study.positions))


def _gain_ranges(design):
    """The strict accelerometer gain error ranges under both couplings ([0, 0] if unknown:
    a refused design, or a loop without margins)."""
    report = design.get("robustness_on_true_plant")
    if report is None:
        return [[0.0, 0.0], [0.0, 0.0]]
    gains = (report.couplings[c].acc_gain_error_range for c in ("gauss-seidel", "jacobi"))
    return [[0.0, 0.0] if g is None else g.strict for g in gains]


def _tracking_claims(study, designs):
    if "lqg" not in designs:
        return []
    values = _from_trace(designs["lqg"])
    return [{"claim": f"{study.key} plain LQG tracks {_channels(study)} within "
                      f"{study.tracking_bound:.0%}",
             "values": values, "passed": values is not None
             and max(values) <= study.tracking_bound}]


def _mixed_claims(study, designs):
    """Mixed sensitivity against plain LQG: with the working weights (paper timing), and
    with the robust settings (delayed timing), which must also survive gain errors."""
    out = []
    plain, working = (_from_trace(designs.get(n, {})) for n in ("lqg", "mixed_working_weights"))
    if plain is not None and working is not None:
        out.append({"claim": f"{study.key} mixed sensitivity (working weights) beats plain LQG "
                             f"in {_channels(study)}",
                    "values": {"mixed": working, "plain": plain},
                    "passed": all(m < p for m, p in zip(working, plain))})
    robust = designs.get("mixed_robust_delayed", {})
    mixed, plain_delayed = _from_trace(robust), _from_trace(designs.get("lqg_delayed", {}))
    if mixed is not None and plain_delayed is not None:
        ranges = _gain_ranges(robust)
        low, high = MIXED_GAIN_TOLERANCE
        out.append({"claim": f"{study.key} mixed sensitivity (robust, delayed) beats delayed "
                             f"plain LQG in {_channels(study)} and survives {low:+.0%} .. "
                             f"{high:+.0%} gain errors under both couplings",
                    "values": {"mixed": mixed, "plain": plain_delayed, "gauss-seidel": ranges[0],
                               "jacobi": ranges[1]},
                    "passed": all(m < p for m, p in zip(mixed, plain_delayed))
                    and all(r[0] <= low and r[1] >= high for r in ranges)})
    return out


def _delayed_claims(study, designs):
    """The delayed-timing design tracks under Jacobi coupling and survives gain errors; the
    paper-timing one is unstable under Jacobi coupling."""
    out, key, bound = [], study.key, study.tracking_bound
    if "lqg_delayed" in designs:
        values = _from_trace(designs["lqg_delayed"])
        if values is not None:
            out.append({"claim": f"{key} delayed-timing LQG tracks within {bound:.0%} under "
                                 f"Jacobi coupling", "values": values,
                        "passed": max(values) <= bound})
        ranges = _gain_ranges(designs["lqg_delayed"])
        low, high = DELAYED_GAIN_TOLERANCE
        out.append({"claim": f"{key} delayed-timing LQG survives accelerometer gain errors of "
                             f"{low:+.0%} .. {high:+.0%} under both couplings",
                    "values": {"gauss-seidel": ranges[0], "jacobi": ranges[1]},
                    "passed": all(r[0] <= low and r[1] >= high for r in ranges)})
    if "lqg" in designs and "refused" not in designs["lqg"]:
        jacobi = designs["lqg"]["robustness_on_true_plant"].couplings["jacobi"]
        out.append({"claim": f"{key} paper-timing LQG is unstable under Jacobi coupling (as "
                             f"libcosim and ecos run it), as the analysis says",
                    "values": {"ρ(A_cl) under Jacobi": jacobi.closed_loop_spectral_radius},
                    "passed": not designs["lqg"]["runs_under_jacobi"]})
    return out


def _linear_agreement(key, name, tracking):
    """The co-simulation against the linear closed loop, at the commands or, where the gap is
    larger there, at a fraction of them (cosim.workflows.paper_steps.SMALL)."""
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
