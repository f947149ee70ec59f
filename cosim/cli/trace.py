"""``cosim trace ...``: look into, plot, export, compare and recover MCAP traces.

    cosim trace info run.mcap                  channels, fields, counts, duration, metadata
    cosim trace plot run.mcap plant.X plant.Y -o run.png
    cosim trace export run.mcap [fields ...] --csv run.csv
    cosim trace compare a.mcap b.mcap --tol 1e-9 [-o overlay.png] [--json]
                        [--allow-subset] [--allow-other-system]
    cosim trace recover cut.mcap fixed.mcap
"""
import json
import sys
from pathlib import Path

import numpy as np

from .arguments import NONNEGATIVE
from traces.compare import compare, overlay_plot
from traces.files import check_folder, refuse_inputs, save_figure, write_csv
from traces.reader import TraceError, read
from traces.recover import recover


def register(sub):
    trace = sub.add_parser("trace")
    actions = trace.add_subparsers(dest="action", required=True)
    p = actions.add_parser("info", help="channels, fields, counts, duration and metadata")
    p.add_argument("trace")
    p.set_defaults(func=cmd_info)
    p = actions.add_parser("plot", help="PNG of fields against time")
    p.add_argument("trace")
    p.add_argument("fields", nargs="*", help="e.g. plant.X (default: every field)")
    p.add_argument("-o", "--output", help="PNG file (default: <trace>.png)")
    p.set_defaults(func=cmd_plot)
    p = actions.add_parser("export", help="write fields as CSV (time in s first)")
    p.add_argument("trace")
    p.add_argument("fields", nargs="*", help="e.g. plant.X (default: every field)")
    p.add_argument("--csv", required=True, help="CSV file to write")
    p.set_defaults(func=cmd_export)
    p = actions.add_parser("compare", help="differences per field; exit 1 above the tolerance")
    p.add_argument("reference")
    p.add_argument("other")
    p.add_argument("--tol", type=NONNEGATIVE, default=1e-9,
                   help="relative tolerance: a field passes if max|a-b| <= atol + tol*max|a| "
                        "(default 1e-9)")
    p.add_argument("--atol", type=NONNEGATIVE, default=0.0, help="absolute tolerance (default 0)")
    p.add_argument("-o", "--output", help="overlay PNG of the fields that differ most")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.add_argument("--allow-subset", action="store_true",
                   help="compare only what both traces hold: channels or fields in one trace "
                        "only, and other time ranges, counts or steps, are listed but do not fail")
    p.add_argument("--allow-other-system", action="store_true",
                   help="the traces come from different system files, blocks or wiring (e.g. a "
                        "controller file and its exported FMU); listed but do not fail")
    p.set_defaults(func=cmd_compare)
    p = actions.add_parser("recover", help="rebuild a finished file from a cut or killed trace")
    p.add_argument("source")
    p.add_argument("target")
    p.set_defaults(func=cmd_recover)


def cmd_info(args):
    trace = read(args.trace)
    print(f"{trace.path}")
    for topic, channel in trace.channels.items():
        t = channel.time
        span = f"{t[0]:.6g} .. {t[-1]:.6g} s" if t.size else "empty"
        print(f"  {topic}: {t.size} messages, {span}"
              + (f"; fields not read: {channel.note}" if channel.note else ""))
        if channel.drawn:  # hundreds of leaves, for Foxglove's panels: listed by number
            print(f"      {channel.schema}: {len(channel.fields)} fields, for Foxglove's 3D "
                  f"panel (traces.read gives each)")
            continue
        for name, values in channel.fields.items():
            unit = channel.units.get(name, "")
            print(f"      {name}" + (f" [{unit}]" if unit else "")
                  + (" (text)" if values.dtype.kind == "U" else ""))
    for a in trace.attachments:
        print(f"  attachment '{a.name}': {a.size} bytes, {a.media_type or 'no media type'}, "
              f"log time {a.log_time_ns / 1e9:.9g} s")
    for name, entries in trace.metadata.items():
        print(f"  metadata '{name}':")
        for key, value in entries.items():
            lines = value.count("\n") + 1
            shown = (value if lines == 1 and len(value) < 200 else
                     f"<{lines} lines, {len(value)} characters>")
            print(f"      {key} = {shown}")
    return 0


def _fields(trace, names):
    """The fields named, checked; by default every field but those of drawn channels (the
    3D scene)."""
    names = names or trace.field_names(drawn=False)
    for n in names:
        trace.series(n)  # fails early with the valid names
    return names


def cmd_plot(args):
    from matplotlib.figure import Figure
    out = args.output or str(Path(args.trace).with_suffix(".png"))
    refuse_inputs(out, [args.trace], "-o")
    trace = read(args.trace)
    names = _fields(trace, args.fields)
    fig = Figure(figsize=(8, 1.6 + 1.5 * len(names)))
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        ax.plot(*trace.series(name), lw=1.0)
        ax.set_ylabel(trace.label(name))
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(trace.path.name)
    fig.tight_layout()
    save_figure(fig, out)
    print(f"wrote {out}")
    return 0


def cmd_export(args):
    refuse_inputs(args.csv, [args.trace], "--csv")
    check_folder(args.csv, "--csv")
    trace = read(args.trace)
    names = _fields(trace, args.fields)
    series = [trace.series(n) for n in names]
    time = series[0][0]
    for name, (t, _) in zip(names, series):
        if t.shape != time.shape or not np.array_equal(t, time):
            raise TraceError(f"{name} is sampled at other times than {names[0]}; export fields "
                             f"of one time base at a time.")
    table = [time] + [v for _, v in series]  # a list of columns: text ones stay text
    write_csv(args.csv, ["time [s]"] + [trace.label(n) for n in names], table)
    print(f"wrote {args.csv}: {time.size} rows, {len(names)} fields")
    return 0


def cmd_compare(args):
    if args.output:
        refuse_inputs(args.output, [args.reference, args.other], "-o")
    a, b = read(args.reference), read(args.other)
    rows, structural = compare(a, b, rtol=args.tol, atol=args.atol)
    allowed = {"subset": args.allow_subset, "system": args.allow_other_system}
    blocking = [line for kind, lines in structural.items() if not allowed[kind] for line in lines]
    failed = [r for r in rows if not r.passed]
    if args.json:
        print(json.dumps({"reference": str(a.path), "other": str(b.path), "rtol": args.tol,
                          "atol": args.atol, "passed": not failed and not blocking,
                          "structural": structural, "allowed": allowed,
                          "fields": [r.__dict__ for r in rows]}, indent=1))
    else:
        print(f"{'field':28s} {'samples':>8s} {'rms':>11s} {'max abs':>11s} {'relative':>10s}")
        for r in rows:
            numbers = (f"{'text:':>11s} {int(r.max_abs):>11d} {'differ':>10s}" if r.text else
                       f"{r.rms:11.3e} {r.max_abs:11.3e} {r.relative:10.2e}")
            print(f"{r.name:28s} {r.samples:8d} {numbers}  {'ok' if r.passed else 'DIFFERS'}")
        for kind, lines in structural.items():
            for line in lines:
                print(f"{'allowed' if allowed[kind] else 'STRUCTURE'}: {line}")
        print(f"{len(failed)} of {len(rows)} fields differ beyond max|a-b| <= {args.atol:g} + "
              f"{args.tol:g} max|a|" if failed else f"all {len(rows)} fields agree")
        if blocking:
            flags = " / ".join(f"--allow-{'subset' if k == 'subset' else 'other-system'}"
                               for k, lines in structural.items() if lines and not allowed[k])
            print(f"the traces differ in structure ({len(blocking)} line(s) above); {flags} "
                  f"compares what they share")
    if args.output:
        worst = sorted((r for r in rows if not r.text), key=lambda r: -r.relative)[:4]
        overlay_plot(a, b, [r.name for r in worst], args.output)
        print(f"wrote {args.output}", file=sys.stderr if args.json else sys.stdout)
    return 1 if failed or blocking else 0


def cmd_recover(args):
    report = recover(args.source, args.target)
    for line in report["lost"]:
        print(f"lost: {line}")
    print(f"recovered {report['messages']} messages up to t = {report['end_time_s']:.6g} s "
          f"into {args.target} (reading stopped at: {report['stopped']})")
    return 0
