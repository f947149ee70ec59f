"""``cosim run``, ``cosim replay`` and ``cosim examples``.

    cosim examples                                  the bundled system files
    cosim run SYSTEM.toml|SYSTEM.ssp [--stop-time T] [--coupling gauss-seidel|jacobi] [--trace out.mcap]
              [--trace-every N] [--trace-channels a,b]
              [--trace-compression lz4|zstd] [--no-trace-scene] [--json]
    cosim replay run.mcap --block controller=controller.json [--tol 1e-9] [--json]
"""
import dataclasses
import json
import sys
import time
from pathlib import Path


from .arguments import COUNT, NONNEGATIVE, PORT, POSITIVE
from traces.files import check_outputs, write_csv
from traces.writer import COMPRESSORS

from ..files import system as systems
from ..master.blocks import SignalBlock, controller_block
from ..master.diagram import COUPLINGS, Diagram
from ..fmi.errors import FmuTerminated
from ..master.simulator import SimulationStopped, check_times, interrupted_status, simulate
from ..files import fmu_alone
from ..files.examples import EXAMPLES, STUDIES, load_system, resolve_system



def register(sub):
    p = sub.add_parser("examples")
    p.set_defaults(func=cmd_examples)
    p = sub.add_parser("run")
    p.add_argument("system", help="a system file (TOML), a bundled example name, an SSP "
                                  "package (.ssp), or an FMU (.fmu) to run alone")
    p.add_argument("--start-time", type=NONNEGATIVE,
                   help="[s] t_0 (default: the file's start_time, else 0; an FMU's "
                        "DefaultExperiment startTime)")
    p.add_argument("--stop-time", type=POSITIVE, help="[s] (default: the file's stop_time; "
                                                      "an FMU's DefaultExperiment stopTime)")
    p.add_argument("--step-size", type=POSITIVE,
                   help="[s] an FMU run alone: the communication step (default: its "
                        "DefaultExperiment stepSize, else 10^(round(log10(stop)) - 3))")
    p.add_argument("--start-values", nargs="+", metavar="NAME VALUE", default=None,
                   help="an FMU run alone: parameter and start values, as pairs")
    p.add_argument("--fmi-type", choices=["CoSimulation", "ModelExchange"],
                   help="an FMU run alone: its interface (default: Co-Simulation where it "
                        "offers it)")
    p.add_argument("--solver", choices=["cvode", "rk4"], default="cvode",
                   help="an FMU run alone as Model Exchange: fmpy's CVODE (default), or "
                        "fixed-step RK4 (bits that repeat)")
    p.add_argument("--relative-tolerance", type=POSITIVE, metavar="RTOL",
                   help="an FMU run alone with CVODE (default: its DefaultExperiment's "
                        "tolerance, else 1e-5)")
    p.add_argument("--input-file", metavar="CSV",
                   help="an FMU run alone: its inputs, a 'time' column and one column per "
                        "input (FMPy's convention: continuous Real inputs interpolated, the "
                        "others held, a repeated time an event)")
    p.add_argument("--output-file", metavar="CSV",
                   help="write time and every output (named as the FMU's variables for an "
                        "FMU run alone) as CSV, 17 significant digits")
    p.add_argument("--coupling", choices=list(COUPLINGS),
                   help="when a block sees this step's outputs: gauss-seidel (within the step) "
                        "or jacobi (the next step, as libcosim and ecos); default: the file's "
                        "coupling, else gauss-seidel")
    p.add_argument("--trace", help="MCAP file to record every port to")
    p.add_argument("--trace-every", type=COUNT, default=None, metavar="N",
                   help="record every N-th step (default: the file's [trace] every, else 1)")
    p.add_argument("--trace-channels", default=None, metavar="BLOCKS",
                   help="comma-separated blocks to record (default: the file's [trace] "
                        "channels, else all)")
    p.add_argument("--trace-compression", choices=list(COMPRESSORS), default=None,
                   help="chunk compression: lz4 (fast) or zstd (smaller); default: the file's "
                        "[trace] compression, else lz4")
    p.add_argument("--no-trace-scene", action="store_true",
                   help="leave the 3D mechanism of the file's [scene] table out of the trace "
                        "(as [trace] scene = false)")
    p.add_argument("--live", action="store_true",
                   help="stream the run to Foxglove or Lichtblick (Open connection, "
                        "ws://127.0.0.1:PORT) on the trace's channels")
    p.add_argument("--port", type=PORT, default=8765,
                   help="--live: the WebSocket server's port (default 8765; 0: a free one)")
    p.add_argument("--live-rate", type=POSITIVE, default=60.0, metavar="HZ",
                   help="--live: at most HZ frames per second of wall-clock time (default "
                        "60), on every N-th step, N = FACTOR / (HZ h) rounded up to a "
                        "multiple of --trace-every")
    p.add_argument("--realtime", type=POSITIVE, nargs="?", const=1.0, default=None,
                   metavar="FACTOR",
                   help="--live: pace the run at FACTOR times wall-clock speed (default 1)")
    p.add_argument("--json", action="store_true", help="print a summary as JSON on stdout")
    p.add_argument("--python-loop", action="store_true",
                   help="step in Python even where the C loop could (for comparison)")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("replay")
    p.add_argument("trace")
    p.add_argument("--block", required=True, metavar="NAME=FILE",
                   help="the block to replay and its new file: controller.json, an .fmu, or a "
                        "system file or .ssp holding a block of that name")
    p.add_argument("--tol", type=NONNEGATIVE, default=1e-9,
                   help="relative tolerance per output (default 1e-9), as in `trace compare`")
    p.add_argument("--json", action="store_true", help="print the differences as JSON")
    p.set_defaults(func=cmd_replay)


def cmd_examples(args):
    for what, folder in (("System files", EXAMPLES), ("Study files (cosim paper)", STUDIES)):
        print(f"{what} in {folder}:")
        for path in sorted(folder.glob("*.toml")):
            first = path.read_text().splitlines()[0].lstrip("# ")
            print(f"  {path.stem:24s} {first}")
    return 0


class Progress:
    """A progress bar on stderr, shown once a run has taken more than 1 s of wall time."""

    def __init__(self, h, stream=sys.stderr):
        self.h, self.stream, self.start, self.last, self.shown = h, stream, time.perf_counter(), 0.0, False

    def __call__(self, k, n_steps):
        now = time.perf_counter()
        elapsed = now - self.start
        if elapsed < 1.0 or (now - self.last < 0.1 and k < n_steps):
            return
        self.last, self.shown = now, True
        k = max(k, 0)  # -1: nothing on disk yet
        done = k / n_steps
        bar = "#" * int(30 * done) + "." * (30 - int(30 * done))
        self.stream.write(f"\r[{bar}] t = {k * self.h:.3f} / {n_steps * self.h:.3f} s  "
                          f"{k / elapsed:,.0f} steps/s ")
        self.stream.flush()

    def finish(self):
        if self.shown:
            self.stream.write("\n")


def _system(args, path):
    """The System to run: a system file, an SSP package, or an FMU alone."""
    alone = {"--step-size": args.step_size, "--start-values": args.start_values,
             "--input-file": args.input_file, "--fmi-type": args.fmi_type,
             "--solver": None if args.solver == "cvode" else args.solver,
             "--relative-tolerance": args.relative_tolerance}
    if path.suffix == ".fmu":
        values = args.start_values or []
        if len(values) % 2:
            raise ValueError(f"--start-values {' '.join(values)}: give NAME VALUE pairs.")
        return fmu_alone.system_of(path, args.stop_time, args.step_size,
                              dict(zip(values[0::2], values[1::2])), args.start_time,
                              args.input_file, args.fmi_type, args.solver,
                              args.relative_tolerance)
    given = [option for option, value in alone.items() if value is not None]
    if given:
        raise ValueError(f"{', '.join(given)}: only for an FMU run alone (cosim run MODEL.fmu); "
                         f"a system file sets these in the file.")
    return load_system(path)


def _check_live_options(args):
    given = [o for o, v in (("--port", args.port != 8765), ("--live-rate",
                                                           args.live_rate != 60.0),
                            ("--realtime", args.realtime is not None)) if v]
    if given and not args.live:
        raise ValueError(f"{', '.join(given)}: only for a live run; add --live.")


def _live(args, h, scene):
    """The live stream's factory for ``simulate``, which opens it on the trace's channels,
    with the system's 3D scene (a ``traces.scene.SceneSpec``, or None)."""
    if not args.live:
        return None

    def open_stream(channels, strings=(), trace_every=1):
        from traces.live import LiveStream
        stream = LiveStream(channels, h, args.live_rate, args.port, args.realtime,
                            scene=scene, strings=strings, trace_every=trace_every)
        print(f"live: {stream.report.url}: open it in Foxglove or Lichtblick (Open "
              f"connection, Foxglove WebSocket), {_count(len(channels) + len(strings), 'channel')}, "
              f"at most {args.live_rate:g} frames per wall-clock second "
              f"({stream.report.grid()})"
              + (f", paced at {args.realtime:g}x real time" if args.realtime else "")
              + (", the mechanism in 3D on /tf and /scene" if scene else ""),
              file=sys.stderr)
        if not args.realtime:
            print("live: unpaced, the run goes as fast as it can and the stream samples it "
                  "at the display rate; add --realtime to watch the loop at its own pace.",
                  file=sys.stderr)
        return stream
    return open_stream


def _count(n, noun):
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _write_outputs(csv_path, result, fmu_alone_run):
    """Time and every column of ``result`` as CSV, String outputs last (as text, which
    fmpy leaves out); an FMU run alone names its outputs as the FMU's variables
    (``time,h,v``, as fmpy writes them), other runs ``block.port``."""
    columns = [c for c in result.columns + list(result.texts)
               if not c.startswith(f"{fmu_alone.INPUTS}.")]
    header = [c.partition(".")[2] if fmu_alone_run else c for c in columns]
    write_csv(csv_path, ["time"] + header, [result.time] + [result[c] for c in columns])


def cmd_run(args):
    path = resolve_system(args.system)
    system = _system(args, path)
    if args.coupling:
        system.coupling = args.coupling
    stop = system.stop_time if args.stop_time is None else args.stop_time
    begin = system.start_time if args.start_time is None else args.start_time
    check_times(begin, stop, system.step_size,  # before any FMU is loaded
                ("--start-time" if args.start_time is not None else "start_time",
                 "--stop-time" if args.stop_time is not None else "stop_time"))
    trace = args.trace or system.trace.get("path")
    unused = [o for o, v in (("--trace-every", args.trace_every), ("--trace-channels",
              args.trace_channels), ("--trace-compression", args.trace_compression),
              ("--no-trace-scene", args.no_trace_scene)) if v]
    if unused and not trace:
        raise ValueError(f"{', '.join(unused)}: there is no trace to apply them to; give "
                         f"--trace FILE (or a [trace] path in the system file).")
    _check_live_options(args)
    check_outputs({"--trace": trace, "--output-file": args.output_file}, system.input_files())
    for warning in systems.coupling_warnings(system):
        print(f"cosim: warning: {warning}", file=sys.stderr)
    diagram = system.build()
    progress = Progress(system.step_size)
    start = time.perf_counter()
    summary = {"system": str(path), "step_size_s": system.step_size, "start_time_s": begin,
               "stop_time_s": stop,
               "coupling": system.coupling, "trace": trace}
    every = args.trace_every if args.trace_every is not None else system.trace.get("every", 1)
    channels = (args.trace_channels.split(",") if args.trace_channels
                else system.trace.get("channels"))
    try:
        # keep=None: only the last row stays in memory, so a run of any length fits
        result = simulate(diagram, system.step_size, stop, trace=trace, progress=progress,
                          metadata={"system_file": system.text, "system_path": str(path)},
                          use_native=not args.python_loop,
                          keep="all" if args.output_file else None, trace_every=every,
                          trace_channels=channels,
                          trace_compression=args.trace_compression
                          or system.trace.get("compression", "lz4"), start_time=begin,
                          live=_live(args, system.step_size,
                                     system.scene_spec() if args.live else None),
                          scene=system.trace_scene() if trace and not args.no_trace_scene
                          else None)
        status = 0
    except SimulationStopped as e:
        progress.finish()
        if not len(e.result.time) and not isinstance(e.__cause__, KeyboardInterrupt):
            # refused before the first step: a setting of the file, not a failed run
            raise systems.SystemFileError(f"{path}: the run could not start: {e.__cause__}") from None
        result = e.result
        if isinstance(e.__cause__, FmuTerminated):  # the FMU's own end: a complete run
            status, summary["terminated"] = 0, str(e.__cause__)
            print(f"cosim: {e.__cause__}", file=sys.stderr)
        else:
            status = interrupted_status(e.__cause__) if isinstance(
                e.__cause__, KeyboardInterrupt) else 1
            summary["error"] = str(e)
            print(f"cosim: {e}", file=sys.stderr)
    progress.finish()
    if result.live is not None:
        summary["live"] = dataclasses.asdict(result.live)
        print(result.live.text(), file=sys.stderr)
    if args.output_file:
        _write_outputs(args.output_file, result, path.suffix == ".fmu")
    wall = time.perf_counter() - start
    steps = int(round((result.time[-1] - begin) / system.step_size)) if len(result.time) else 0
    summary.update(complete=result.complete, loop=result.loop, steps=steps,
                   simulated_s=steps * system.step_size,
                   wall_s=wall, us_per_step=1e6 * wall / max(steps, 1),
                   realtime_factor=steps * system.step_size / wall if wall > 0 else None,
                   final={c: float(result.values[-1, i]) for i, c in enumerate(result.columns)}
                   if len(result.time) else {})
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{path.name}: {summary['simulated_s']:.6g} s simulated in {wall:.2f} s "
              f"({summary['us_per_step']:.2f} us/step, {summary['realtime_factor'] or 0:.1f}x "
              f"real time, {result.loop} loop, {system.coupling} coupling)"
              f"{', trace: ' + trace if trace else ''}")
    return status


def cmd_replay(args):
    from traces.compare import field_difference
    from traces.reader import read
    name, eq, file = args.block.partition("=")
    if not eq or not name or not file:
        raise ValueError(f"--block {args.block!r}: give NAME=FILE, e.g. controller=controller.json.")
    trace = read(args.trace)
    meta = trace.metadata.get("cosim", {})
    if "connections" not in meta or "step_size_s" not in meta:
        raise ValueError(f"{args.trace} has no cosim metadata with the step size and the wiring; "
                         f"only traces written by the master can be replayed.")
    if meta.get("trace_every", "1") != "1":
        raise ValueError(f"{args.trace} records every {meta['trace_every']}th step only; replay "
                         f"feeds a block every step's inputs, so it needs a trace of every step "
                         f"([trace] every = 1).")
    h = float(meta["step_size_s"])
    sources = dict(reversed(c.split(" -> ")) for c in meta["connections"].split("; ") if c)
    block = _fresh_block(name, Path(file))
    try:
        missing = [p for p in block.inputs if f"{name}.{p}" not in sources]
        if missing:
            raise ValueError(f"{args.trace}: the recorded run has no source for input(s) "
                             f"{', '.join(missing)} of '{name}'; its wiring: {meta['connections']}.")
        recorded = {p: trace.series(sources[f"{name}.{p}"])[1] for p in block.inputs}
    except (ValueError, KeyError):
        block.close()
        raise
    n_steps = min(len(v) for v in recorded.values()) - 1
    feed = SignalBlock("recorded", {p: {"kind": "samples", "values": v} for p, v in recorded.items()})
    if abs(getattr(block, "ts", h) - h) > 1e-12 * h:
        block.close()
        raise ValueError(f"--block {name}={file}: its sample time is {block.ts} s, but "
                         f"{args.trace} was recorded at {h} s.")
    try:
        result = simulate(Diagram([feed, block],
                                  [(f"recorded.{p}", f"{name}.{p}") for p in block.inputs]),
                          h, n_steps * h)
    except SimulationStopped as e:
        raise ValueError(f"replaying '{name}' from {file} on {args.trace} stopped: {e}") from None
    rows = []
    for out in block.outputs:
        field = f"{name}.{out}"
        if field in trace.field_names():
            rows.append(field_difference(field, trace.series(field)[1][:n_steps + 1], result[field],
                                    args.tol, 0.0))
    if not rows:
        raise ValueError(f"{args.trace} holds none of the outputs of the new '{name}' "
                         f"({', '.join(block.outputs)}); nothing to compare.")
    failed = [r for r in rows if not r.passed]
    if args.json:
        print(json.dumps({"trace": args.trace, "block": name, "file": file, "steps": n_steps,
                          "passed": not failed, "fields": [r.__dict__ for r in rows]}, indent=1))
    else:
        print(f"replayed '{name}' from {file} over {n_steps} steps of {h:g} s:")
        for r in rows:
            print(f"  {r.name:24s} rms {r.rms:.3e}  max {r.max_abs:.3e}  relative "
                  f"{r.relative:.2e}  {'ok' if r.passed else 'DIFFERS'}")
    return 1 if failed else 0


def _fresh_block(name, file):
    if file.suffix == ".json":
        from controllers.controller_file import load_controller
        return controller_block(load_controller(file), name)
    if file.suffix == ".fmu":
        return systems.fmu_block(name, file)
    if file.suffix in (".toml", ".ssp"):
        return load_system(file).build(only=[name])[name]
    raise ValueError(f"--block {name}={file}: the file must be a controller .json, an .fmu, a "
                     f"system .toml or an SSP package .ssp.")
