"""`caic run`: the controller of `caic sim rig` through the link a run file names.

Lock-step (--lockstep): the emulated plant advances one cycle per SYNC and nothing sleeps, so a
run is deterministic and as fast as the bus allows. Wall clock (default): the loop keeps a 10 ms
cycle on absolute deadlines, waits for feedback up to the end of the cycle, and counts late and
missed cycles and the cycle-start jitter (in metrics.json). --can-log records the bus traffic
through python-can's loggers (.blf, .asc, .log by suffix).
"""
from __future__ import annotations

import gc
import json
import pathlib
import sys
import time

import can
import numpy as np

import firmware_sim
from caic.cli.rig import Scenario, experiment, load, metrics, plot, summary, write_csv
from caic.drivers import Feedback, FeedbackTimeout, Link, LinkError, describe
from firmware_sim.config import RigFileError, load_toml, nonneg, positive, table

DEFAULT_RUN = pathlib.Path(firmware_sim.__file__).resolve().parent / "rigs" / "run_virtual.toml"
LINK_SCHEMA = {
    "can": {"type": (str, None), "emulate": (bool, None),
            "node_ids": (list, lambda v: None if len(v) == 3 and all(1 <= x <= 127 and x == int(x) for x in v)
                         else "needs 3 node ids in 1..127"),
            "heartbeat_timeout_s": (float, positive), "rpdo_timeout_ms": (float, nonneg)},
    "serial": {"type": (str, None), "emulate": (bool, None), "port": (str, None),
               "baudrate": (int, positive), "watchdog_ms": (float, positive),
               "m_per_count": (float, positive), "N_per_code": (float, positive)},
}


class PacedLink(Link):
    """Wraps a link for the wall-clock runtime: a cycle whose feedback misses its deadline is
    counted as missed (with the time it happened, time.perf_counter) and runs on the last
    feedback instead of stopping the run; more than MAX_CONSECUTIVE_MISSED in a row stop it
    (LinkError; closing the link then stops the drives): the controller must not run blind."""

    MAX_CONSECUTIVE_MISSED = 5   # 50 ms at 10 ms; this machine's stalls cost 2-3 in a row

    def __init__(self, link: Link):
        self.link, self.n = link, link.n
        self._last = None
        self.missed_at = []
        self._in_a_row = 0

    @property
    def m_per_count(self):
        return self.link.m_per_count

    def open(self):
        self.link.open()

    def read(self, timeout: float) -> Feedback:
        try:
            self._last = self.link.read(timeout)
            self._in_a_row = 0
        except FeedbackTimeout as exc:
            if self._last is None:
                raise
            self.missed_at.append(time.perf_counter())
            self._in_a_row += 1
            if self._in_a_row > self.MAX_CONSECUTIVE_MISSED:
                raise LinkError(f"{exc}: {self._in_a_row} cycles in a row without feedback") from exc
        return self._last

    def write(self, cmd):
        self.link.write(cmd)

    def close(self):
        self.link.close()


class Pacer:
    """Absolute 10 ms deadlines: sleeps to within SPIN_S of each cycle start, then spins (the
    scheduler's wake-up is coarser than that), and records how late each cycle started. (A 0.2 ms
    spin was tried: p99 jitter 4.1 ms through the hub against 0.23-0.85 ms with 1 ms.)"""

    SPIN_S = 1e-3

    def __init__(self, period: float):
        self.period = period
        self.t0 = None
        self.t0_unix = None  # the same instant on the system clock: to line up with other processes
        self.jitter = []
        self.late_at = []   # [s from the first cycle] starts more than a period late

    def __call__(self, k: int) -> None:
        now = time.perf_counter()
        if self.t0 is None:
            self.t0, self.t0_unix = now, time.time()
        start = self.t0 + k * self.period
        if now < start:
            if start - now > self.SPIN_S:
                time.sleep(start - now - self.SPIN_S)
            while (now := time.perf_counter()) < start:
                pass
        elif now > start + self.period:
            self.late_at.append(k * self.period)
        self.jitter.append(now - start)

    def stats(self, missed_at=()) -> dict:
        """Jitter figures; late and missed cycles with their times [s from the first cycle start]
        (missed_at: time.perf_counter instants, as PacedLink records them)."""
        j = np.array(self.jitter[1:]) * 1e3 if len(self.jitter) > 1 else np.zeros(1)
        return {"cycles": len(self.jitter), "late_cycles": len(self.late_at),
                "jitter_ms": {"median": float(np.median(j)), "p99": float(np.percentile(j, 99)),
                              "max": float(j.max())},
                "start_unix_s": self.t0_unix, "late_at_s": [round(t, 3) for t in self.late_at],
                "missed_cycles": len(missed_at),
                "missed_at_s": [round(t - self.t0, 3) for t in missed_at] if self.t0 is not None else []}


def build(run_file):
    """(setup, mode, link config, bus kwargs) from a run file; errors name file and key."""
    path = pathlib.Path(run_file)
    doc = load_toml(path)
    run = table(doc, "run", {"rig": (str, None), "mode": (str, lambda v: None if v in ("pid", "position", "tension")
                                                         else "must be pid, position or tension")}, str(path))
    kind = doc.get("link", {}).get("type")
    if kind not in LINK_SCHEMA:
        raise RigFileError(f"{path}: [link] type: must be one of {', '.join(LINK_SCHEMA)}, got {kind!r}")
    link = table(doc, "link", LINK_SCHEMA[kind], str(path))
    bus = dict(doc.get("link", {}).get("bus", {}))
    rig_path = (path.parent / run["rig"]).resolve()
    return load(rig_path), run["mode"], link, bus


def main(args) -> int:
    try:
        setup, mode, cfg, bus_kwargs = build(args.config or DEFAULT_RUN)
        mode = args.mode or mode
    except RigFileError as exc:
        print(f"caic run: error: {exc}", file=sys.stderr)
        return 2
    out = pathlib.Path(args.out or f"out/run-{mode}")
    out.mkdir(parents=True, exist_ok=True)
    rig = boards = board_net = tap = board = None
    pieces = []
    try:
        if cfg["type"] == "serial":
            import serial

            from caic.drivers.serial_link import SerialLink
            if cfg["emulate"]:
                from firmware_sim.rig import Rig
                from firmware_sim.serial_board import SerialBoard
                rig = Rig(setup.plant)
                board = SerialBoard(rig, watchdog_s=cfg["watchdog_ms"] / 1000.0)
                board.start()
                port_name = board.path
            else:
                port_name = cfg["port"]
            try:
                port = serial.Serial(port_name, baudrate=cfg["baudrate"], timeout=0.05)
            except (serial.SerialException, OSError, ValueError) as exc:
                raise LinkError(f"cannot open the serial port {port_name}: {describe(exc)}") from exc
            link = SerialLink(port, n=3, m_per_count=cfg["m_per_count"], N_per_code=cfg["N_per_code"])
            where = f"serial {port_name}"
        else:
            from caic.drivers.can402 import CanLink, open_bus
            if cfg["emulate"]:
                import canopen

                from firmware_sim.boards import EmulatedBoards
                from firmware_sim.rig import Rig
                rig = Rig(setup.plant)
                board_net = canopen.Network(open_bus(bus_kwargs))
                board_net.connect()
                boards = EmulatedBoards(rig, board_net, node_ids=[int(x) for x in cfg["node_ids"]])
                boards.start()
            if args.can_log:
                tap = open_bus(bus_kwargs)
                pieces.append(can.Notifier(tap, [can.Logger(args.can_log)]))
            link = CanLink(open_bus(bus_kwargs), node_ids=[int(x) for x in cfg["node_ids"]],
                           heartbeat_timeout=cfg["heartbeat_timeout_s"],
                           rpdo_timeout_ms=int(cfg["rpdo_timeout_ms"]))
            where = f"CANopen ({bus_kwargs or 'can.conf'})"
        print(f"run: {mode} through {where}, {'lock-step' if args.lockstep else 'wall clock'}, "
              f"{'emulated boards' if cfg['emulate'] else 'boards on the wire'}", file=sys.stderr)
        pacer = None if args.lockstep else Pacer(setup.plant.plant_control_period_s)
        wrapped = link if args.lockstep else PacedLink(link)
        one_thread = args.lockstep and boards is not None
        try:
            wrapped.open()
            print("run: drives enabled", file=sys.stderr)
            # a full collection of everything set up so far took 48 ms mid-run (two missed cycles
            # each): collect it once now and exempt it from later collections
            gc.collect()
            gc.freeze()
            if one_thread:  # lock-step with the drives in this process: run them in this thread too
                boards.detach()
                link.pump = boards.pump
            result = experiment(setup, Scenario(mode, args.duration), wrapped, rig,
                                progress=lambda t, total: print(f"run: {t:5.1f} / {total:g} s", file=sys.stderr),
                                pace=pacer)
        finally:
            if one_thread:
                link.pump = None
                boards.attach()
            wrapped.close()
    except LinkError as exc:
        print(f"caic run: stopped: {exc}", file=sys.stderr)
        return 3
    finally:
        for n in pieces:
            n.stop()
        if tap is not None:
            tap.shutdown()
        if boards is not None:
            boards.stop()
            board_net.disconnect()
        if board is not None:
            board.stop()
    m = metrics(result)
    m["link"] = {"type": cfg["type"], "lockstep": args.lockstep, "bus": bus_kwargs or None,
                 **({"frames": link.rx.counters} if cfg["type"] == "serial" else {}),
                 **({} if pacer is None else pacer.stats(wrapped.missed_at))}
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    write_csv(result, out / "timeseries.csv")
    plot(result, out / f"rig-{mode}.png")
    print("run: " + summary(m, ("tracking_error_max_m", "tension_min_N", "tension_max_N",
                                "constraint_violations", "realtime_factor")), file=sys.stderr)
    if pacer is not None:
        st = m["link"]
        when = "".join(f"; {what} at {', '.join(f'{t:.2f}' for t in st[key][:10])} s"
                       for what, key in (("late", "late_at_s"), ("missed", "missed_at_s")) if st[key])
        print(f"run: {st['cycles']} cycles, {st['late_cycles']} late, {st['missed_cycles']} missed, "
              f"jitter p99 {st['jitter_ms']['p99']:.3f} ms{when}", file=sys.stderr)
    print(f"run: wrote {out}/timeseries.csv, metrics.json, rig-{mode}.png"
          + (f", {args.can_log}" if args.can_log else ""), file=sys.stderr)
    return 0
