"""`caic boards`: the emulated CiA 402 drives and the rig plant as their own process, on the bus
a run file names (e.g. through `caic hub`). Runs until SIGINT or SIGTERM (exit 0), or until the
bus fails under it (exit 3, once the drives' RPDO watchdogs have quick-stopped them)."""
from __future__ import annotations

import gc
import signal
import sys
import threading
import time

import can
import canopen

from caic.drivers import LinkError, describe
from caic.drivers.can402 import open_bus
from firmware_sim.boards import EmulatedBoards
from firmware_sim.config import RigFileError, load_toml, table
from firmware_sim.rig import Rig, RigParams


def run(run_file, stop: threading.Event | None = None) -> int:
    import pathlib
    path = pathlib.Path(run_file)
    try:
        doc = load_toml(path)
        r = table(doc, "run", {"rig": (str, None), "mode": (str, None)}, str(path))
        ids = [int(x) for x in doc.get("link", {}).get("node_ids", [1, 2, 3])]
        bus_kwargs = dict(doc.get("link", {}).get("bus", {}))
        params = RigParams.from_file((path.parent / r["rig"]).resolve())
    except (RigFileError, TypeError, ValueError) as exc:
        print(f"caic boards: error: {exc}", file=sys.stderr)
        return 2
    try:
        net = canopen.Network(open_bus(bus_kwargs))
    except LinkError as exc:
        print(f"caic boards: error: {exc}", file=sys.stderr)
        return 3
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
    status = 0
    try:
        while not stop.wait(0.5):
            if net.notifier.exception is not None:   # the bus failed under the drives
                exc = net.notifier.exception
                # no RPDO reaches the drives any more: their watchdogs quick-stop them
                until = time.monotonic() + 1.0
                while "OPERATION ENABLED" in boards.states() and time.monotonic() < until:
                    time.sleep(0.01)
                print(f"caic boards: the CAN bus failed: {describe(exc)}", file=sys.stderr)
                status = 3
                break
    finally:
        print(f"boards: {boards.cycles} cycles, drive states {boards.states()}", file=sys.stderr, flush=True)
        boards.stop()
        try:
            net.disconnect()
        except (can.CanError, OSError):
            pass
    return status
