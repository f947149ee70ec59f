"""What ``cosim design`` makes of a model: the model a name or file means, and the
controller its options ask for (plain LQG, mixed sensitivity, the robust preset), with
the sensor noise the model measured (``controllers.sensor_noise``)."""
from pathlib import Path


from controllers import lqg, robustness_report, sensor_noise
from controllers import weights
from controllers.model import load_model
from controllers.timing import DEFAULT_TIMING, SAMPLINGS

from ..files.study import is_plant_name, plants
from .linearize import true_model


def model_for(spec, ts):
    """(model, description): a model file, or a bundled plant's true model at ``ts`` [s]."""
    if is_plant_name(str(spec)):
        return true_model(spec, ts), f"true model of {spec} at ts = {ts} s"
    if Path(spec).exists():
        return load_model(spec), str(spec)
    raise ValueError(f"{spec}: no such model file, and not a bundled plant name "
                     f"({', '.join(plants())}).")


def design_controller(model, source, timing=DEFAULT_TIMING, mixed=False, mixed_robust=False,
                      R=weights.R_GAIN, D2=None, eps=weights.EPS,
                      wcs_gain=weights.W_CS_GAIN_WORKING, ws_zero=weights.W_S_ZERO_WORKING,
                      position_unit="m", commands=None):
    """The controller ``cosim design`` makes with these options (its flags, same names):
    plain LQG, mixed sensitivity with the W_cs gain and W_s zero given, or, with
    ``mixed_robust``, the settings of ``weights.ROBUST_MIXED`` (which replace R, eps and
    the weights).

    The sensor noise: ``D2`` (a number: D_2 = D2 I) if given; else the model's measured
    noise, with the process noise that goes with it (``controllers.sensor_noise``; noise
    below ``sensor_noise.NOISE_FLOOR``, a simulation's noise-free data, is taken as the
    fictitious ``weights.D2_GAIN``, with the same process noise rule: the predictor depends
    on D_1 / D_2 alone, and tiny noises would leave the DAREs badly scaled); else (no noise
    in the model) the fictitious ``weights.D2_GAIN`` I, or ROBUST_MIXED's.  The
    provenance's "sensor_noise" says which,
    and, for a model with measured noise, what it costs the loop on the model
    (``sensor_noise.report``, with the tracking error at ``commands``, (amplitudes [m],
    frequencies [Hz]), if given).
    """
    settings = dict(timing=timing, R=R, eps=eps, position_unit=position_unit, model_file=source)
    if mixed_robust:
        settings.update(weights.robust_mixed(model.ts))
    else:
        settings.update(weights.mixed(model.ts, wcs_gain, ws_zero), D2=weights.D2_GAIN)
    make = lambda **noise: lqg.design(model, mixed=mixed or mixed_robust, **{**settings, **noise})
    measured = model.noise is not None
    if D2 is not None:
        controller = make(D2=D2)
        controller.provenance["sensor_noise"] = {"source": "--d2 (fictitious)", "D2": D2}
    elif measured:
        quiet = min(model.noise) < sensor_noise.NOISE_FLOOR
        sigma = [weights.D2_GAIN] * len(model.noise) if quiet else model.noise
        controller, noise = sensor_noise.noise_design(
            model, lambda d1, d2: make(D1=d1, D2=d2), sigma)
        if quiet:
            noise["source"] += (f"; the measured {max(model.noise):.3g} m/s^2 is below "
                                f"{sensor_noise.NOISE_FLOOR:g} (noise-free data): taken as the "
                                f"fictitious {weights.D2_GAIN:g}")
        controller.provenance["sensor_noise"] = noise
    else:
        controller = make()
        controller.provenance["sensor_noise"] = {
            "source": "fictitious: the model carries no measured noise", "D2": settings["D2"]}
    if measured:
        controller.provenance["sensor_noise"]["effect"] = sensor_noise.report(
            model, controller, model.noise, commands)
    return controller


#: What a design robust to the sample's age must hold at each age (0, 1, 2 steps):
#: stability and at least this accelerometer gain tolerance [low, high].
ROBUST_GAIN = (-0.5, 0.10)
#: R is raised by this factor per try, at most ROBUST_TRIES times.
ROBUST_STEP, ROBUST_TRIES = 3.0 ** 0.5, 8


def robust_design(model, source, R=weights.R_GAIN, say=None, **options):
    """``design_controller`` whose loop holds at every sample age
    (``controllers.timing.SAMPLINGS``): stable, with the ``ROBUST_GAIN`` tolerance.  Where
    the design with ``R`` does not, R is raised by ``ROBUST_STEP`` until it does (a slower
    regulator; docs/lqg.md, "The frontier"), each try said through ``say``.  The
    provenance's "robust_timing" records the R it took and the tries.

    Raises
    ------
    ValueError
        When ``ROBUST_TRIES`` raises do not reach it, naming the ages that still fail.
    """
    fixed = [o for o in ("mixed_robust", "mixed") if options.get(o)]
    if fixed or options.get("timing", DEFAULT_TIMING) != "delayed":
        raise ValueError("--robust-timing raises the control weight R of a plain LQG design "
                         "of the delayed timing; it does not apply to "
                         + (f"--{fixed[0].replace('_', '-')}" if fixed else "--timing paper")
                         + ", whose R is not the knob (docs/lqg.md).")
    tries = []
    for attempt in range(ROBUST_TRIES + 1):
        controller = design_controller(model, source, R=R, **options)
        failing = _failing_ages(robustness_report.of(controller))
        tries.append({"R": R, "failing": failing})
        if not failing:
            controller.provenance["robust_timing"] = {
                "R": R, "tries": tries, "gain_tolerance_required": list(ROBUST_GAIN)}
            return controller
        if attempt == ROBUST_TRIES:
            break
        if say:
            say(f"robust timing: R = {R:.3g} fails at {', '.join(failing)}; raising R")
        R *= ROBUST_STEP
    raise ValueError(f"--robust-timing: after {ROBUST_TRIES} raises of R (the last tried "
                     f"{R:.3g}) the loop still fails at {', '.join(failing)}; the tries: "
                     f"{tries}.")


def _failing_ages(report):
    """The samplings where ``report`` (a RobustnessReport) misses stability or ROBUST_GAIN."""
    out = []
    for sampling in SAMPLINGS:
        loop = report.couplings[sampling]
        ranges = loop.acc_gain_error_range.strict if loop.stable else None
        if not loop.stable or ranges[0] > ROBUST_GAIN[0] or ranges[1] < ROBUST_GAIN[1]:
            out.append(sampling)
    return out
