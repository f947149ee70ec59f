"""An identification experiment from recorded samples (a rig's recording, not our run).

``experiment_from_samples`` takes time-stamped series, each uniformly sampled (a
topic of a ROS 2 bag, read by ``traces.recording``), and makes the
``controllers.experiment.Experiment`` the identification takes:

1. **Time alignment.** Each series must be uniformly spaced; gaps and jitter
   beyond ``JITTER`` of the spacing are errors naming the series and how far off
   it is.  The common rate is the slowest series' rate, which every faster rate
   must divide; the faster series are sampled at the slow series' instants.
   The inputs may change only at the grid's instants (``check_held``).
2. **Rest.** The recording must start at rest: the leading samples where every
   excitation input is exactly 0 give the accelerometers' rest reading.
3. **Hold.** Held inputs are detected as the shortest run of unchanged input
   values after the rest, or given.
4. Names: inputs u1..um, accelerations y_acc1..; with ``rotate_by`` the
   accelerations are (6.14)'s (acc_n, acc_t), rotated by the two angles.
"""
import numpy as np

from controllers import rotation
from controllers.experiment import Experiment

#: Largest deviation of a sample spacing from the series' median spacing, relative.
JITTER = 1e-3
#: Fewest samples, at the hold rate, the excitation must give N4SID.
MIN_SAMPLES = 200


class RecordingError(ValueError):
    """A recording that cannot be an identification experiment; names the series."""


def spacing(name, t):
    """The uniform sample spacing [s] of the stamps ``t``, or RecordingError."""
    if t.size < 2:
        raise RecordingError(f"{name}: {t.size} sample(s); a series needs many.")
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0:
        raise RecordingError(f"{name}: its time stamps do not increase.")
    off = np.abs(steps - dt)
    worst = int(np.argmax(off))
    if off[worst] > JITTER * dt:
        kind = "a gap" if steps[worst] > 1.5 * dt else "jitter"
        raise RecordingError(f"{name}: not uniformly sampled: {kind} of {steps[worst]:.6g} s "
                             f"between t = {t[worst]:.6f} s and {t[worst + 1]:.6f} s against "
                             f"its spacing {dt:.6g} s ({off[worst] / dt:.2%} off; at most "
                             f"{JITTER:.1%}); resample it or record without drops.")
    return dt


def align(series):
    """The series on a common grid: (time (N,) [s] from 0, {name: values (N,)}, dt [s],
    the grid's first stamp [s]).

    ``series`` is ``{name: (t [s], values)}``; the grid is the slowest series' stamps
    where every series has a sample.
    """
    # series of one topic share one array of stamps: their spacing and sample indexes
    # are worked out once per array (each is 0.1 s for 10^6 stamps)
    spacings, rates = {}, {}
    for name, (t, _) in series.items():
        if id(t) not in spacings:
            spacings[id(t)] = spacing(name, t)
        rates[name] = spacings[id(t)]
    slow = max(rates, key=rates.get)
    dt, grid = rates[slow], series[slow][0]
    grid = grid[(grid >= max(t[0] for t, _ in series.values()) - JITTER * dt)
                & (grid <= min(t[-1] for t, _ in series.values()) + JITTER * dt)]
    out, indexes = {}, {}
    for name, (t, values) in series.items():
        if id(t) in indexes:
            out[name] = values[indexes[id(t)]]
            continue
        ratio = dt / rates[name]
        if abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise RecordingError(f"{name}: its rate {1 / rates[name]:.6g} Hz is not a whole "
                                 f"multiple of {slow}'s {1 / dt:.6g} Hz; series must share "
                                 f"their instants.")
        index = np.clip(np.searchsorted(t, grid - JITTER * rates[name]), 0, t.size - 1)
        far = np.abs(t[index] - grid) > JITTER * rates[name]
        if far.any():
            at = grid[int(np.argmax(far))]
            raise RecordingError(f"{name}: no sample at t = {at:.6f} s, where {slow} has one; "
                                 f"series must be sampled at common instants.")
        indexes[id(t)] = index
        out[name] = values[index]
    return grid - grid[0], out, dt, grid[0]


def check_held(excite, start, dt):
    """Every change of each input ``excite`` ({name: (t [s], values)}) falls on an
    instant of the common grid (``start`` + k ``dt`` [s]): otherwise the held value
    changes between two samples of the slowest series (an IMU rate that does not divide
    the hold), and no zero-order-hold model of the grid fits the data."""
    for name, (t, values) in excite.items():
        changes = t[1:][np.diff(values) != 0.0]
        phase = (changes - start) / dt
        off = np.abs(phase - np.round(phase))
        if off.size and off.max() > 10 * JITTER:  # stamps may be off by JITTER of a spacing
            at = float(changes[int(np.argmax(off))])
            raise RecordingError(
                f"{name}: its value changes at t = {at - start:.6f} s, between two instants of "
                f"the common grid of {dt:g} s (the slowest series' spacing): the inputs' hold "
                f"is not a whole multiple of every series' spacing. Record the accelerations "
                f"at a rate that divides the hold (or hold the inputs for a multiple of "
                f"{dt:g} s).")


def rest_samples(u, names):
    """Leading samples where every input is exactly 0."""
    moving = np.any(u != 0.0, axis=1)
    rest = int(np.argmax(moving)) if moving.any() else u.shape[0]
    if rest == 0:
        raise RecordingError(f"{', '.join(names)}: the recording does not start at rest (all "
                             f"inputs 0), so the accelerometers' rest reading is unknown; "
                             f"record a lead-in at rest before the excitation.")
    return rest


def detect_hold(u, rest):
    """The shortest run of unchanged inputs after the rest (the last run may be cut)."""
    changes = np.flatnonzero(np.any(np.diff(u[rest:], axis=0) != 0.0, axis=1)) + 1
    runs = np.diff(np.concatenate([[0], changes]))
    return int(runs.min()) if runs.size else 1


def experiment_from_samples(excite, accelerations, positions=None, rotate_by=None, hold=None,
                            source=""):
    """An Experiment from recorded series (see the module docstring).

    Parameters
    ----------
    excite, accelerations, positions, rotate_by : dict
        ``{name: (t [s] (N,), values (N,))}`` in order: the inputs [their units], the
        accelerations [m/s^2], optional evaluation positions [m], and optional
        (theta1, theta2) [rad] to rotate (acc_n, acc_t) by (6.14).
    hold : int, optional
        Samples each input value is held; default: detected.
    """
    positions, rotate_by = positions or {}, rotate_by or {}
    if rotate_by and (len(rotate_by) != 2 or len(accelerations) != 2):
        raise RecordingError("rotation (6.14) takes two accelerations (acc_n, acc_t) and two "
                             "angles (theta1, theta2).")
    time, values, dt, start = align({**excite, **accelerations, **positions, **rotate_by})
    check_held(excite, start, dt)
    u = np.column_stack([values[n] for n in excite])
    rest = rest_samples(u, list(excite))
    hold = hold or detect_hold(u, rest)
    intervals = (u.shape[0] - rest) // hold
    if intervals < MIN_SAMPLES:
        raise RecordingError(f"{', '.join(excite)}: {intervals} excitation samples at the hold "
                             f"rate ({hold} x {dt:g} s) after {rest} samples at rest; "
                             f"identification needs at least {MIN_SAMPLES}. Record longer.")
    if rotate_by:
        outputs = dict(zip([n for n, _, _ in rotation.INPUTS],
                           [values[n] for n in (*accelerations, *rotate_by)]))
        names = list(rotation.OUTPUTS)
    else:
        names = [f"y_acc{i + 1}" for i in range(len(accelerations))]
        outputs = dict(zip(names, (values[n] for n in accelerations)))
    position_names = [f"p{i + 1}" for i in range(len(positions))]
    outputs.update(zip(position_names, (values[n] for n in positions)))
    settings = {"source": source, "inputs": [f"u{i + 1}" for i in range(len(excite))],
                "fields": {"excite": list(excite), "accelerations": list(accelerations),
                           "positions": list(positions), "rotate_by": list(rotate_by)},
                "hold": hold, "rest_samples": rest, "sample_time_s": dt, "trace": source,
                "seed": None}
    return Experiment("recording", dt, hold, time, u, outputs, settings, rest, names,
                      position_names or None)
