"""Comparing two traces field by field, aligned by name and time.

Fields are matched by topic and field name; samples by their exact log time
(ns), so two runs at the same step compare point by point.  A field passes
when ``max|a - b| <= atol + rtol * max|a|`` (the first trace is the reference).
"""
from dataclasses import dataclass

import numpy as np

from traces.files import save_figure
from traces.reader import TraceError, join_field_name


@dataclass
class FieldDifference:
    """Differences of one field over the common samples; ``rms``, ``max_abs`` in the field's unit."""

    name: str
    samples: int
    rms: float
    max_abs: float
    relative: float      # max_abs / max|a|; inf if a is zero and b is not
    passed: bool
    #: a text field (a String output): rms and relative are the share of the samples that
    #: differ, max_abs their count
    text: bool = False


#: Metadata that says which system made a trace and how it was wired
#: (``cosim.master.simulator.run_metadata``): traces that differ here are different experiments.
SYSTEM_KEYS = ("system_file", "blocks", "connections")


def compare(a, b, rtol=1e-9, atol=0.0):
    """Compare traces ``a`` (the reference) and ``b`` (``traces.Trace``).

    Returns
    -------
    (list of FieldDifference, dict of list of str)
        The differences per common field over the common samples, and the structural
        differences, each a line saying what differs: ``"subset"`` (a channel or field in
        one trace only; another time range, count or step) and ``"system"`` (another
        system file, blocks or wiring in the ``cosim`` metadata).  A caller that does not
        allow a kind must treat its lines as failures.

    Raises
    ------
    TraceError
        If the traces share no field or no sample time, or record every n-th step for
        different n (a decimated trace cannot stand for the steps it skips).
    """
    every = [t.metadata.get("cosim", {}).get("trace_every", "1") for t in (a, b)]
    if every[0] != every[1]:
        raise TraceError(f"{a.path} was recorded with [trace] every = {every[0]} and {b.path} "
                         f"with every = {every[1]}; compare traces recorded alike.")
    rows, structural = [], {"subset": [], "system": _system_differences(a, b)}
    for topic in sorted(set(a.channels) | set(b.channels)):
        if topic not in a.channels or topic not in b.channels:
            side = a if topic in a.channels else b
            if not side.channels[topic].drawn:  # a 3D scene is drawn from ports compared here
                structural["subset"].append(f"channel {topic} is only in {side.path}")
            continue
        ca, cb = a.channels[topic], b.channels[topic]
        structural["subset"] += _sampling_differences(topic, a.path, ca, b.path, cb)
        common, ia, ib = np.intersect1d(ca.time_ns, cb.time_ns, return_indices=True)
        if common.size == 0:
            raise TraceError(f"{topic}: the traces share no sample time ({a.path}: "
                             f"{_span(ca)}, {b.path}: {_span(cb)}).")
        for name in ca.fields:
            if name in cb.fields:
                rows.append(field_difference(join_field_name(topic, name), ca[name][ia],
                                             cb[name][ib], rtol, atol))
        for only, side, other in ((ca, a, cb), (cb, b, ca)):
            structural["subset"] += [f"field {join_field_name(topic, n)} is only in {side.path}"
                                     for n in only.fields if n not in other.fields]
    if not rows:
        raise TraceError(f"{a.path} and {b.path} share no field; "
                         f"{'; '.join(structural['subset'])}.")
    return rows, structural


def _sampling_differences(topic, path_a, ca, path_b, cb):
    """Lines for another count, time range or step of one channel in the two traces."""
    out = []
    if ca.time_ns.size != cb.time_ns.size:
        out.append(f"{topic}: {ca.time_ns.size} samples in {path_a}, {cb.time_ns.size} in "
                   f"{path_b}")
    if ca.time_ns.size and cb.time_ns.size and (ca.time_ns[0], ca.time_ns[-1]) != (
            cb.time_ns[0], cb.time_ns[-1]):
        out.append(f"{topic}: {_span(ca)} in {path_a}, {_span(cb)} in {path_b}")
    steps = [np.unique(np.diff(c.time_ns)) for c in (ca, cb)]
    if all(s.size for s in steps) and not np.array_equal(steps[0], steps[1]):
        out.append(f"{topic}: steps {_steps(steps[0])} in {path_a}, {_steps(steps[1])} in "
                   f"{path_b}")
    return out


def _steps(steps_ns):
    return ", ".join(f"{s * 1e-9:.6g} s" for s in steps_ns[:3]) + (" ..." if steps_ns.size > 3
                                                                   else "")


def _system_differences(a, b):
    ma, mb = (t.metadata.get("cosim", {}) for t in (a, b))
    return [f"metadata {key} differs: {_first_difference(ma.get(key), mb.get(key))}"
            for key in SYSTEM_KEYS if ma.get(key) != mb.get(key)]


def _first_difference(x, y):
    """Where two metadata values first differ, line by line (``x`` is the reference's)."""
    if x is None or y is None:
        return f"{'absent' if x is None else 'present'} in the reference, " \
               f"{'absent' if y is None else 'present'} in the other"
    lx, ly = x.splitlines() or [""], y.splitlines() or [""]
    line = next((i for i, (p, q) in enumerate(zip(lx, ly)) if p != q), min(len(lx), len(ly)))
    p, q = (lines[line] if line < len(lines) else "<end>" for lines in (lx, ly))
    return f"line {line + 1}: {p[:70]!r} vs {q[:70]!r}"


def field_difference(name, x, y, rtol, atol):
    """The FieldDifference of samples ``x`` (reference) and ``y`` of one field.  Of a text
    field (a String output), equal or not: rms and relative are the fraction of the
    samples that differ, max_abs their count."""
    if x.dtype.kind == "U" or y.dtype.kind == "U":
        differing = int(np.sum(x.astype(str) != y.astype(str)))
        share = differing / max(x.size, 1)
        return FieldDifference(name, x.size, share, float(differing), share, differing == 0,
                               text=True)
    d = np.abs(x - y)
    max_abs, scale = float(d.max()), float(np.abs(x).max())
    relative = max_abs / scale if scale > 0 else (0.0 if max_abs == 0 else np.inf)
    return FieldDifference(name, x.size, float(np.sqrt(np.mean(d**2))), max_abs, relative,
                           bool(max_abs <= atol + rtol * scale))


def _span(channel):
    t = channel.time
    return f"{t[0]:.6g} to {t[-1]:.6g} s" if t.size else "empty"


def overlay_plot(a, b, names, path):
    """PNG of fields of trace ``a`` (solid) and ``b`` (dashed) against time, one panel each."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(8, 1.8 + 1.6 * len(names)))
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        for trace, style in ((a, "-"), (b, "--")):
            t, v = trace.series(name)
            ax.plot(t, v, style, lw=1.0, label=f"{trace.path.name}")
        ax.set_ylabel(a.label(name))
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{a.path.name} (solid) vs {b.path.name} (dashed)")
    fig.tight_layout()
    save_figure(fig, path)
