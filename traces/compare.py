"""Comparing two traces field by field, aligned by name and time.

Fields are matched by topic and field name; samples by their exact log time
(ns), so two runs at the same step compare point by point.  A field passes
when ``max|a - b| <= atol + rtol * max|a|`` (the first trace is the reference).
"""
from dataclasses import dataclass

import numpy as np

from .reader import TraceError, join_field_name


@dataclass
class FieldDifference:
    """Differences of one field over the common samples; ``rms``, ``max_abs`` in the field's unit."""

    name: str
    samples: int
    rms: float
    max_abs: float
    relative: float      # max_abs / max|a|; inf if a is zero and b is not
    passed: bool


def compare(a, b, rtol=1e-9, atol=0.0):
    """Compare traces ``a`` (the reference) and ``b`` (``traces.Trace``).

    Returns
    -------
    (list of FieldDifference, list of str)
        The differences per common field, and the fields only one trace has.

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
    rows, unmatched = [], []
    for topic in sorted(set(a.channels) | set(b.channels)):
        if topic not in a.channels or topic not in b.channels:
            side = a if topic in a.channels else b
            unmatched += [join_field_name(topic, f) for f in side.channels[topic].fields]
            continue
        ca, cb = a.channels[topic], b.channels[topic]
        common, ia, ib = np.intersect1d(ca.time_ns, cb.time_ns, return_indices=True)
        if common.size == 0:
            raise TraceError(f"{topic}: the traces share no sample time ({a.path}: "
                             f"{_span(ca)}, {b.path}: {_span(cb)}).")
        for name in ca.fields:
            if name not in cb.fields:
                unmatched.append(join_field_name(topic, name))
                continue
            rows.append(field_difference(join_field_name(topic, name), ca[name][ia], cb[name][ib],
                                    rtol, atol))
        unmatched += [join_field_name(topic, n) for n in cb.fields if n not in ca.fields]
    if not rows:
        raise TraceError(f"{a.path} and {b.path} share no field; fields only in one: "
                         f"{', '.join(unmatched)}.")
    return rows, unmatched


def field_difference(name, x, y, rtol, atol):
    """The FieldDifference of samples ``x`` (reference) and ``y`` of one field."""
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
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(names), 1, sharex=True, squeeze=False,
                             figsize=(8, 1.8 + 1.6 * len(names)))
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
    fig.savefig(path, dpi=120)
    plt.close(fig)
