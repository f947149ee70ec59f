"""The cost of streaming a run live: the traced C loop with ``--live`` at 60 Hz against the
traced C loop without it, in one process, ``--repeat`` interleaved rounds, the best of
each counting.  No client is connected (the SDK then only counts the frames), and one
round runs with a client subscribed to every channel that reads all it is sent.
Target: at most 1.1x.

    python benchmarks/live_cost.py [--duration 20] [--repeat 3]
"""
import argparse
import asyncio
import json
import tempfile
import threading
import time
from pathlib import Path

from cosim.files.examples import load_system, resolve_system
from cosim.master.simulator import simulate
from traces.live import LiveStream


def one_run(folder, duration, live, client=False):
    system = load_system(resolve_system("linkage_closed_loop"))
    started = {}

    def factory(channels):
        stream = LiveStream(channels, system.step_size, 60.0, port=0)
        if client:
            started["thread"] = threading.Thread(target=_read, args=(stream.port,), daemon=True)
            started["thread"].start()
            time.sleep(0.5)  # subscribed before the run starts
        return stream
    start = time.perf_counter()
    simulate(system.build(), system.step_size, duration, trace=Path(folder) / "run.mcap",
             keep=None, live=factory if live else None)
    return time.perf_counter() - start - (0.5 if client else 0.0)


def _read(port):
    import websockets

    async def read():
        async with websockets.connect(f"ws://127.0.0.1:{port}",
                                      subprotocols=["foxglove.sdk.v1"]) as ws:
            while True:
                message = await ws.recv()
                if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                    channels = json.loads(message)["channels"]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": i, "channelId": c["id"]} for i, c in enumerate(channels)]}))
    try:
        asyncio.run(read())
    except Exception:  # noqa: BLE001 - the server stops at the end of the run
        pass


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated s per run")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    best = {"traced": float("inf"), "traced + live": float("inf")}
    with tempfile.TemporaryDirectory() as folder:
        one_run(folder, 0.5, True)  # load the FMUs and the SDK once
        for _ in range(args.repeat):
            best["traced"] = min(best["traced"], one_run(folder, args.duration, False))
            best["traced + live"] = min(best["traced + live"],
                                        one_run(folder, args.duration, True))
        with_client = one_run(folder, args.duration, True, client=True)
    steps = args.duration / 1e-4
    for name, seconds in best.items():
        print(f"{name:24s} {seconds:7.3f} s  {1e6 * seconds / steps:6.2f} us/step")
    print(f"{'traced + live + client':24s} {with_client:7.3f} s  "
          f"{1e6 * with_client / steps:6.2f} us/step (one round)")
    print(f"ratio live / traced: {best['traced + live'] / best['traced']:.3f} (target <= 1.1); "
          f"with a client: {with_client / best['traced']:.3f}")


if __name__ == "__main__":
    main()
