"""A campaign's report: OUTDIR/report.md with its figures (PNG).

- ``tracking.png``: histograms of the tracking error RMS(e)/RMS(r) [%] per position
  channel, over the samples that finished;
- ``stability.png``: the probability of a stable sample against each varied value
  (numbers in equal-width bins, other values one by one), one curve per value of a
  varied choice of words (e.g. the design's timing) when there is exactly one;
- ``frontier.png`` when the design varies: the predicted gain tolerance
  min(-d_low, d_high) [%] against the worst channel's tracking error [%] of the
  stable samples, with their Pareto frontier (no other sample both tolerates more
  and tracks better).

Matplotlib is imported here only, when a report is written.
"""
import re
from collections import Counter

import numpy as np

from .html_report import write_html
from traces.files import atomic_output, save_figure

BINS = 8  # bins of a numeric varied value in the stability plot


def write_report(outdir, campaign, table):
    """Write report.md and its PNGs into ``outdir``; returns the report's path."""
    rows = table.to_pylist()
    lines = _head(campaign, rows)
    if campaign.tracking:
        lines += _tracking_section(outdir, campaign, rows)
    lines += _stability_section(outdir, campaign, rows)
    if campaign.design is not None and campaign.tracking:
        lines += _frontier_section(outdir, campaign, rows)
    lines += _samples_section(campaign, rows)
    path = outdir / "report.md"
    with atomic_output(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    write_html(path)
    return path


def _samples_section(campaign, rows):
    """Each sample's outcome and the command that reruns it, traced."""
    lines = ["## Samples", "", "| sample | finished | stable | rerun it traced |",
             "|---|---|---|---|"]
    lines += [f"| {r['sample']} | {'yes' if r['finished'] else 'no'} | "
              f"{'yes' if r['stable'] else 'no'} | `cosim campaign {campaign.path} --sample "
              f"{r['sample']} --trace sample_{r['sample']}.mcap` |" for r in rows]
    return lines + [""]


def _head(campaign, rows):
    finished = [r for r in rows if r["finished"]]
    stable = [r for r in rows if r["stable"]]
    lines = [f"# Campaign {campaign.path.name}", "",
             f"System `{campaign.system_path.name}`, {campaign.stop_time:g} s per sample, "
             f"{campaign.kind}, {len(rows)} of {campaign.n_samples} samples"
             f"{f', seed {campaign.seed}' if campaign.kind == 'monte-carlo' else ''}. "
             f"Finished: {len(finished)}; stable (finished, every tracking error below "
             f"{campaign.stable_below:g}): {len(stable)} ({_share(len(stable), len(rows))}).", "",
             "Varied:", ""]
    lines += [f"- `{path}`: {d.kind} {list(d.args)}" for path, d in campaign.vary.items()]
    group = _grouping(campaign)
    if group:
        lines += ["", f"Stable samples by `{group}`: " + ", ".join(
            f"{label}: {sum(r['stable'] for r in subset)} of {len(subset)} "
            f"({_share(sum(r['stable'] for r in subset), len(subset))})"
            for label, subset in _groups(rows, group)) + "."]
    reasons = Counter(_first_line(r["message"]) for r in rows if not r["finished"])
    if reasons:
        lines += ["", "Why samples did not finish (first line of the message, count):", ""]
        lines += [f"- {n} x {reason}" for reason, n in reasons.most_common(8)]
    return lines + [""]


def _tracking_section(outdir, campaign, rows):
    from matplotlib.figure import Figure
    positions = campaign.tracking["positions"]
    group = _grouping(campaign)
    lines = ["## Tracking", "",
             f"RMS(e)/RMS(r) over the last {campaign.tracking['last']:g} s, e = (p - p(0)) - r, "
             f"samples that finished:", "",
             "| channel | samples | median | 5 % | 95 % | max |", "|---|---|---|---|---|---|"]
    fig = Figure(figsize=(5 * len(positions), 3.5))
    axes = fig.subplots(1, len(positions), squeeze=False)
    for ax, p in zip(axes[0], positions):
        v = 100 * np.array([r[f"tracking.{p}"] for r in rows if r["finished"]], dtype=float)
        if len(v):
            q = np.percentile(v, [50, 5, 95])
            lines.append(f"| {p} | {len(v)} | {q[0]:.3g} % | {q[1]:.3g} % | {q[2]:.3g} % | "
                         f"{v.max():.3g} % |")
            bins = _bins(v)
            for label, subset in _groups(rows, group):
                values = [100 * r[f"tracking.{p}"] for r in subset if r["finished"]]
                ax.hist(values, bins=bins, alpha=0.6 if group else 1.0, label=label)
            ax.set_xscale(_scale(v))
            if group:
                ax.legend(title=group.split(".")[-1], fontsize="small")
        ax.set(xlabel=f"tracking error {p} [%]", ylabel="samples")
    fig.tight_layout()
    save_figure(fig, outdir / "tracking.png", svg=True)
    return lines + ["", "![tracking](tracking.png)", ""]


def _scale(v):
    """A log axis for positive values spread over more than a factor of 30."""
    return "log" if v.min() > 0 and v.max() / v.min() > 30 else "linear"


def _bins(v):
    if _scale(v) == "log":
        return np.logspace(np.log10(v.min()), np.log10(v.max()), 30)
    return np.linspace(v.min(), v.max(), 31) if v.max() > v.min() else 1


def _stability_section(outdir, campaign, rows):
    from matplotlib.figure import Figure
    group = _grouping(campaign)
    paths = [p for p in campaign.vary if p != group]
    if not paths:
        paths = [group]
        group = None
    fig = Figure(figsize=(4.5 * len(paths), 3.5))
    axes = fig.subplots(1, len(paths), squeeze=False)
    lines = ["## Stability", "", "The share of stable samples against each varied value"
             + (f", one curve per `{group}`" if group else "") + ":", ""]
    for ax, path in zip(axes[0], paths):
        for label, subset in _groups(rows, group):
            x, p, n = _stable_share(subset, path, campaign.vary[path])
            ax.plot(x, p, "o-", label=label)
            lines.append(f"- `{path}`{f' ({group} = {label})' if group else ''}: " + ", ".join(
                f"{_fmt(xi)}: {pi:.0%} of {ni}" for xi, pi, ni in zip(x, p, n)))
        ax.set(xlabel=path.split(".")[-1], ylabel="P(stable)", ylim=(-0.05, 1.05))
        numbers = [v for v in (r[path] for r in rows) if isinstance(v, float)]
        if numbers and len(numbers) == len(rows):  # e.g. R over decades: a log axis
            ax.set_xscale(_scale(np.array(numbers)))
        if group:
            ax.legend(title=group.split(".")[-1], fontsize="small")
    fig.tight_layout()
    save_figure(fig, outdir / "stability.png", svg=True)
    return lines + ["", "![stability](stability.png)", ""]


def _grouping(campaign):
    """The one varied choice of words that splits the curves, or None."""
    words = [p for p, d in campaign.vary.items()
             if d.values is not None and all(isinstance(v, str) for v in d.values)]
    return words[0] if len(words) == 1 and len(campaign.vary) > 1 else None


def _groups(rows, group):
    if group is None:
        return [(None, rows)]
    labels = sorted({r[group] for r in rows})
    return [(label, [r for r in rows if r[group] == label]) for label in labels]


def _stable_share(rows, path, distribution):
    """(x, share of stable samples, count) per value or per bin of ``path``."""
    values = [r[path] for r in rows]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    if not numeric or (distribution.values is not None and len(distribution.values) <= BINS):
        keys = sorted(set(values), key=(lambda v: v) if numeric else str)
        return (keys, [np.mean([r["stable"] for r in rows if r[path] == k]) for k in keys],
                [sum(r[path] == k for r in rows) for k in keys])
    edges = np.linspace(min(values), max(values), BINS + 1)
    which = np.clip(np.digitize(values, edges) - 1, 0, BINS - 1)
    stable = np.array([r["stable"] for r in rows], dtype=float)
    keep = [b for b in range(BINS) if np.any(which == b)]
    return ([0.5 * (edges[b] + edges[b + 1]) for b in keep],
            [stable[which == b].mean() for b in keep], [int(np.sum(which == b)) for b in keep])


def _frontier_section(outdir, campaign, rows):
    from matplotlib.figure import Figure
    positions = campaign.tracking["positions"]
    points = [(100 * max(r[f"tracking.{p}"] for p in positions),
               100 * min(-r["gain_tolerance_low"], r["gain_tolerance_high"]), r)
              for r in rows if r["stable"] and r["gain_tolerance_low"] is not None]
    lines = ["## Design frontier", ""]
    if not points:
        return lines + ["No stable designed sample with a predicted gain tolerance.", ""]
    front = pareto(points)
    designs = [p for p in campaign.vary if p.startswith("design.")]
    lines += ["Gain tolerance: the accelerometer gain error d the design's analysis predicts "
              "the loop survives on both sides, min(-d_low, d_high); tracking: the worst "
              "channel. The Pareto frontier (no sample tolerates more and tracks better):", "",
              "| tracking [%] | gain tolerance [%] | " + " | ".join(f"`{d}`" for d in designs)
              + " |", "|---|---|" + "---|" * len(designs)]
    lines += [f"| {t:.3g} | {g:.3g} | " + " | ".join(_fmt(r[d]) for d in designs) + " |"
              for t, g, r in front]
    fig = Figure(figsize=(5.5, 4))
    ax = fig.subplots()
    ax.scatter([t for t, _, _ in points], [g for _, g, _ in points], s=12, label="stable samples")
    ax.plot([t for t, _, _ in front], [g for _, g, _ in front], "r.-", label="Pareto frontier")
    ax.set(xlabel="tracking error, worst channel [%]", ylabel="predicted gain tolerance [%]",
           xscale=_scale(np.array([t for t, _, _ in points])))
    ax.legend(fontsize="small")
    fig.tight_layout()
    save_figure(fig, outdir / "frontier.png", svg=True)
    return lines + ["", "![frontier](frontier.png)", ""]


def pareto(points):
    """The points (tracking, tolerance, ...) that no other point beats in both: lower
    tracking and higher tolerance; sorted by tracking."""
    front, best = [], -np.inf
    for point in sorted(points, key=lambda p: (p[0], -p[1])):
        if point[1] > best:
            front.append(point)
            best = point[1]
    return front


def _share(n, total):
    return f"{n / total:.0%}" if total else "-"


def _first_line(message):
    """The line of a message that says why, with times blanked so that equal causes count
    together."""
    text = (message or "").strip()
    lines = text.splitlines() or ["no message"]
    line = next((x for x in lines if "[Error]" in x), lines[0])  # the FMU's own words
    return re.sub(r"t = [-+0-9.e]+ s", "t = ... s", line.strip())


def _fmt(value):
    return f"{value:.4g}" if isinstance(value, float) else str(value)
