"""The cost of streaming a run live: the traced C loop with ``--live`` at 60 Hz against the
traced C loop without it, in one process, ``--repeat`` interleaved rounds, the best of
each counting.  Both as ``cosim run linkage_closed_loop --trace`` runs them: the 3D scene
in the trace, and in the stream with it.  No client is connected (the SDK then only
counts the frames), and ``--repeat`` more rounds run with a client subscribed to every
channel that reads all it is sent, in a process of its own (as a viewer is), at normal
priority and niced (what serving it costs the run, without the client's own CPU on a
2-core machine).  The frames sent and left out are printed: the stream sends at most 60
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
        stream = LiveStream(channels, system.step_size, 60.0, port=0,
                            scene=system.scene_spec(), strings=strings,
                            trace_every=trace_every)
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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated s per run")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--folder", default="/dev/shm" if os.path.isdir("/dev/shm") else None,
                        help="where the traces are written (default /dev/shm, in memory)")
    args = parser.parse_args()
    best = {"traced": float("inf"), "traced + live": float("inf")}
    reports = {"no": [], "plain": [], "nice": []}
    # the traces go to memory where it can: a disk's flush times vary by more than the
    # stream costs (100 s of trace is 190 MB)
    with tempfile.TemporaryDirectory(dir=args.folder) as folder:
        one_run(folder, 0.5, True)  # load the FMUs and the SDK once
        for _ in range(args.repeat):
            best["traced"] = min(best["traced"], one_run(folder, args.duration, False))
            best["traced + live"] = min(best["traced + live"],
                                        one_run(folder, args.duration, True,
                                                reports=reports["no"]))
        with_client = {kind: min(one_run(folder, args.duration, True, client=kind,
                                         reports=reports[kind])
                                 for _ in range(args.repeat)) for kind in ("plain", "nice")}
    steps = args.duration / 1e-4
    for name, seconds in best.items():
        print(f"{name:24s} {seconds:7.3f} s  {1e6 * seconds / steps:6.2f} us/step")
    for kind, seconds in with_client.items():
        print(f"{'traced + live + ' + kind + ' client':30s} {seconds:7.3f} s  "
              f"{1e6 * seconds / steps:6.2f} us/step")
    for kind, done in reports.items():
        print(f"{kind} client: frames sent {[r.frames for r in done]}, unseen "
              f"{[r.unseen for r in done]}, left out {[r.thinned for r in done]}, dropped "
              f"{[r.dropped for r in done]}")
    print(f"ratio live / traced: {best['traced + live'] / best['traced']:.3f} (target <= 1.1); "
          f"with a client: {with_client['plain'] / best['traced']:.3f}, with a niced client: "
          f"{with_client['nice'] / best['traced']:.3f}")


if __name__ == "__main__":
    main()
