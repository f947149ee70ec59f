"""The cost of streaming a run live: the traced C loop with ``--live`` at 60 Hz against the
traced C loop without it, in one process, ``--repeat`` interleaved rounds, the best of
each counting.  Both as ``cosim run linkage_closed_loop --trace`` runs them: the 3D scene
in the trace, and in the stream with it.  No client is connected (the SDK then only
counts the frames), and ``--repeat`` more rounds run with a client subscribed to every
channel that reads all it is sent, in a process of its own (as a viewer is), at normal
priority and niced (what serving it costs the run, without the client's own CPU on a
2-core machine).  And an idle round: the server there, handed nothing.  The frames
sent and left out are printed: the stream sends at most 60
per second of wall-clock time, so an unpaced run sends far fewer than its grid holds.
Target: at most 1.1x.

    python benchmarks/live_cost.py [--duration 20] [--repeat 3]
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim.files.examples import load_system, resolve_system
from cosim.master.simulator import simulate
from traces.live import LiveStream


def one_run(folder, duration, live, client=None, reports=None):
    """Wall time [s] of a traced run of ``duration`` simulated seconds, the blocks built
    before it starts and, with a ``client`` ("plain" or "nice", ``_client``), the wait
    for its subscription left out; the stream's report is appended to ``reports``."""
    system = load_system(resolve_system("linkage_closed_loop"))
    waited = {"s": 0.0}

    def factory(channels, strings=(), trace_every=1):
        stream = (IdleStream if live == "idle" else LiveStream)(
            channels, system.step_size, 60.0, port=0, scene=system.scene_spec(),
            strings=strings, trace_every=trace_every)
        if client:
            entered = time.perf_counter()
            waited["client"] = _client(stream.port, client == "nice")
            waited["s"] = time.perf_counter() - entered
        return stream
    diagram = system.build()
    start = time.perf_counter()
    result = simulate(diagram, system.step_size, duration, trace=Path(folder) / "run.mcap",
                      keep=None, scene=system.trace_scene(), live=factory if live else None)
    elapsed = time.perf_counter() - start - waited["s"]
    if reports is not None and result.live:
        reports.append(result.live)
    if client:
        waited["client"].wait(30)
    return elapsed


#: The client, in a process of its own as Foxglove or Lichtblick is (in this process it
#: would take the GIL from the run for every frame it parses).
CLIENT = """
import asyncio, json, sys
import websockets

async def read(port):
    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=["foxglove.sdk.v1"]) as ws:
        while True:
            message = await ws.recv()
            if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                channels = json.loads(message)["channels"]
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": i, "channelId": c["id"]} for i, c in enumerate(channels)]}))
                print("subscribed", flush=True)
try:
    asyncio.run(read(int(sys.argv[1])))
except Exception:  # the server stops at the end of the run
    pass
"""


def _client(port, nice):
    """The client process, once it has subscribed to every channel; ``nice``: at the lowest
    CPU priority, so on a machine with fewer free cores than busy threads the round
    measures what serving a client costs the run, not the client's own parsing."""
    process = subprocess.Popen([sys.executable, "-c", CLIENT, str(port)], stdout=subprocess.PIPE,
                               text=True, preexec_fn=(lambda: os.nice(19)) if nice else None)
    assert process.stdout.readline().strip() == "subscribed"
    return process


class IdleStream(LiveStream):
    """A live stream that is handed nothing: what the SDK's server costs by being there."""

    def write(self, *rows, **strings):
        pass


#: The rounds, in the order each repeat runs them: (name, live, client); live "idle": an
#: ``IdleStream``
VARIANTS = (("traced", False, None), ("traced + idle server", "idle", None),
            ("traced + live", True, None),
            ("traced + live + plain client", True, "plain"),
            ("traced + live + nice client", True, "nice"))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated s per run")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--folder", default="/dev/shm" if os.path.isdir("/dev/shm") else None,
                        help="where the traces are written (default /dev/shm, in memory)")
    args = parser.parse_args()
    times = {name: [] for name, _, _ in VARIANTS}
    reports = {name: [] for name, _, _ in VARIANTS}
    # the traces go to memory where it can: a disk's flush times vary by more than the
    # stream costs (100 s of trace is 190 MB)
    with tempfile.TemporaryDirectory(dir=args.folder) as folder:
        one_run(folder, 0.5, True)  # load the FMUs and the SDK once
        for _ in range(args.repeat):  # every variant in every repeat: drifts hit all alike
            for name, live, client in VARIANTS:
                times[name].append(one_run(folder, args.duration, live, client=client,
                                           reports=reports[name]))
    steps = args.duration / 1e-4
    best, median = min(times["traced"]), np.median(times["traced"])
    for name, seconds in times.items():
        print(f"{name:30s} best {min(seconds):7.3f} s  {1e6 * min(seconds) / steps:6.2f} "
              f"us/step  ratio {min(seconds) / best:.3f}  (medians: "
              f"{np.median(seconds) / median:.3f})")
    for name, done in reports.items():
        if done:
            print(f"{name}: frames sent {[r.frames for r in done]}, unseen "
                  f"{[r.unseen for r in done]}, left out {[r.thinned for r in done]}, dropped "
                  f"{[r.dropped for r in done]}")
    print("target: ratio <= 1.1 (of the best of each)")


if __name__ == "__main__":
    main()
