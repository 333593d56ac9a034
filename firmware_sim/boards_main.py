"""`caic boards`: the emulated CiA 402 drives and the rig plant as their own process, on the bus
a run file names (e.g. through `caic hub`). Runs until SIGINT or SIGTERM."""
from __future__ import annotations

import gc
import signal
import sys
import threading

import can
import canopen

from firmware_sim.boards import EmulatedBoards
from firmware_sim.config import load_toml, table
from firmware_sim.rig import Rig, RigParams


def run(run_file, stop: threading.Event | None = None) -> int:
    import pathlib
    path = pathlib.Path(run_file)
    doc = load_toml(path)
    r = table(doc, "run", {"rig": (str, None), "mode": (str, None)}, str(path))
    ids = [int(x) for x in doc.get("link", {}).get("node_ids", [1, 2, 3])]
    bus_kwargs = dict(doc.get("link", {}).get("bus", {}))
    params = RigParams.from_file((path.parent / r["rig"]).resolve())
    net = canopen.Network(can.Bus(**bus_kwargs) if bus_kwargs else can.Bus())
    net.connect()
    boards = EmulatedBoards(Rig(params), net, node_ids=ids)
    boards.start()
    gc.collect()
    gc.freeze()  # what is set up now is never traversed by a full collection mid-run
    print(f"boards: drives {ids} on {bus_kwargs or 'can.conf'}, waiting for the master", file=sys.stderr,
          flush=True)
    stop = stop or threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        while not stop.wait(1.0):
            pass
    finally:
        print(f"boards: {boards.cycles} cycles, drive states {boards.states()}", file=sys.stderr, flush=True)
        boards.stop()
        net.disconnect()
    return 0
