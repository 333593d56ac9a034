"""Link benchmark: prints a table and writes bench/results/link.json.

1. SYNC-to-all-feedback latency (median, p99, max): the time from the SYNC a cycle sends until
   TPDO1 of all three emulated drives is in, in lock-step, on python-can's virtual bus with the
   drives in this process (in this thread, as `caic run --lockstep` runs them, and, for
   comparison, on canopen's notifier thread) and through `caic hub` (drives in a `caic boards`
   process); and the lock-step speed against real time of those cycles (plant included).
2. A 60 s wall-clock `caic run` through the hub (pretension included): cycle-start jitter, late
   and missed cycles. Alongside it a stall probe, a process that does nothing but wake at 10 ms
   deadlines and works 0.5 ms, records when the machine itself did not run it on time; each late or
   missed cycle of the run is lined up with the probe's stalls, and the host's steal time over the
   run is read from /proc/stat. A tap on the hub records every frame with the hub's stamp, which
   says for each missed cycle whether the SYNC (master or hub held up) or the drives' answer
   (drives or hub held up) came late. (On a shared VM a
   process is held up for ~20 ms every so often; a cycle lost then is the machine's.)
The hub's lock-step figure is measured REPEATS times, since this machine's speed drifts by up to
2x over minutes. Targets on the project's machine: no missed cycle in the 60 s run, p99 jitter
<= 1 ms, lock-step >= 10x real time.
"""
from __future__ import annotations

import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import tempfile
import time

import can
import canopen
import numpy as np

import results_file

ROOT = pathlib.Path(__file__).resolve().parent.parent
CAIC = [sys.executable, "-c", "import sys; from caic.cli import main; sys.exit(main())"]
REPEATS = 3      # hub lock-step measurements
STALL_S = 0.005  # a probe wake-up this late is a stall of the machine
BUSY_S = 0.0005  # what the probe works per cycle: about what the drives' process does in one

from caic.experiments.section6 import DEFAULT_RIG  # noqa: E402
from caic.drivers import Link, LockStep, describe  # noqa: E402
from caic.drivers.can402 import CanLink  # noqa: E402
from caic.run_file import load_run  # noqa: E402
from firmware_sim.boards import EmulatedBoards  # noqa: E402
from firmware_sim.rig import Rig, RigParams  # noqa: E402


def steal_s() -> float:
    """The host's steal time so far, summed over CPUs [s] (/proc/stat; 0 where there is none)."""
    try:
        fields = pathlib.Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far [s] (/proc/PID/stat)."""
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def latency(link: Link, cycles: int, processes: dict | None = None) -> dict:
    """SYNC-to-feedback figures of `cycles` lock-step exchanges; with processes ({name: pid}), the
    CPU time each spent per cycle and the share of the CPUs the host stole meanwhile (figures
    that say what a cycle costs whatever else the machine is doing)."""
    processes = {"master": os.getpid(), **(processes or {})}
    cpu0, steal0 = {k: cpu_s(pid) for k, pid in processes.items()}, steal_s()
    lat = []
    t0 = time.perf_counter()
    for _ in range(cycles):
        t = time.perf_counter()
        link.write(np.zeros(3))
        link.read(0.5)
        lat.append(time.perf_counter() - t)
    wall = time.perf_counter() - t0
    a = np.array(lat) * 1e3
    return {"cycles": cycles, "median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "lockstep_x_realtime": cycles * 0.01 / wall,
            "cpu_us_per_cycle": {k: round((cpu_s(pid) - cpu0[k]) / cycles * 1e6, 1) for k, pid in processes.items()},
            "steal_percent": round(100 * (steal_s() - steal0) / ((os.cpu_count() or 1) * wall), 1)}


def probe(duration: float, path: str) -> int:
    """The stall probe (a process of its own): wakes at absolute 10 ms deadlines for `duration`
    seconds and then works (spins) for BUSY_S, as a process of the stack does each cycle; writes
    each wake-up later than STALL_S, and each gap longer than that while it worked, with its
    system-clock time, to `path`."""
    period = 0.01
    t0, t0_unix = time.perf_counter(), time.time()
    late = []
    stopped = _stop_on_sigterm()
    def stall(at: float, lag: float) -> None:   # one entry per episode: the wake-ups it delayed merge
        if late and at <= late[-1][0] + late[-1][1] + period:
            late[-1] = (late[-1][0], max(late[-1][1], at + lag - late[-1][0]))
        else:
            late.append((at, lag))
    k = 0
    for k in range(1, int(duration / period) + 1):
        if stopped:   # SIGTERM: the run it watched ended early; what it saw so far is written
            break
        start = t0 + k * period
        now = time.perf_counter()
        if start > now:
            time.sleep(start - now)
        last = time.perf_counter()
        if last - start > STALL_S:
            stall(t0_unix + k * period, last - start)
        while (now := time.perf_counter()) < start + BUSY_S:
            if now - last > STALL_S:
                stall(t0_unix + (last - t0), now - last)
            last = now
    pathlib.Path(path).write_text(json.dumps({"wakeups": k, "stalls": late}))
    return 0


def tap(port: int, duration: float, path: str) -> int:
    """A listener of its own on the hub: writes (hub time stamp, CAN id) of every frame it hears
    for `duration` seconds to `path`. The stamps are the hub's, taken when it forwarded each frame."""
    bus = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="caic", tcp_tune=True)
    frames = []
    end = time.monotonic() + duration
    stopped = _stop_on_sigterm()
    while time.monotonic() < end and not stopped:
        msg = bus.recv(0.1)
        if msg is not None:
            frames.append((msg.timestamp, msg.arbitration_id))
    bus.shutdown()
    pathlib.Path(path).write_text(json.dumps(frames))
    return 0


def _stop_on_sigterm() -> list:
    """A list that SIGTERM makes non-empty: a probe or tap told to stop writes what it has."""
    stopped = []
    signal.signal(signal.SIGTERM, lambda *_: stopped.append(True))
    return stopped


def late_frames(run: dict, frames: list, period: float = 0.01, late_s: float = 0.005) -> dict:
    """For each missed cycle, which frames the hub forwarded late, from its stamps: the SYNC (more
    than late_s later than one period after the one before: the master or the hub was held up) or
    the drives' TPDO1s (more than late_s after their SYNC: the drives or the hub was held up)."""
    sync = np.array([t for t, cob in frames if cob == 0x80])
    tpdo = np.array([t for t, cob in frames if 0x181 <= cob <= 0x1FF])
    out = {"sync_late": 0, "feedback_late": 0, "neither": 0}
    for t in run["missed_at_s"]:
        T = run["start_unix_s"] + t  # when the read gave up: one period after its cycle started
        i0, i1 = np.searchsorted(sync, [T - 4 * period, T + period])
        window = sync[max(i0 - 1, 0):i1]
        sync_late = bool(np.any(np.diff(window) > period + late_s))
        answers = [tpdo[(tpdo >= s) & (tpdo < s + 0.1)] for s in window]
        feedback_late = any(len(a) < 3 or a[:3].max() - s > late_s for s, a in zip(window, answers))
        out["sync_late" if sync_late else "feedback_late" if feedback_late else "neither"] += 1
    return out


def line_up(run: dict, stalls: list, window: float = 0.05) -> dict:
    """Which late or missed cycles of the run fall within `window` s of a probe stall."""
    t0 = run["start_unix_s"]
    out = {}
    for key in ("late_at_s", "missed_at_s"):
        hits = [t for t in run[key] if any(ts - window <= t0 + t <= ts + lag + window for ts, lag in stalls)]
        out[key.replace("_at_s", "_with_probe_stall")] = len(hits)
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def hub_run_file(port: int, directory: pathlib.Path) -> pathlib.Path:
    text = (ROOT / "firmware_sim" / "rigs" / "run_hub.toml").read_text()
    text = text.replace('rig = "caic2dof.toml"', f'rig = "{DEFAULT_RIG}"').replace("port = 29536", f"port = {port}")
    path = directory / "run_hub.toml"
    path.write_text(text)
    return path


def virtual_latency(params: RigParams) -> dict:
    """SYNC-to-feedback on python-can's virtual bus, the drives in this process: on canopen's
    notifier thread, then in this thread (as `caic run --lockstep` runs in-process drives)."""
    print("latency on the virtual bus ...", file=sys.stderr)
    out = {}
    ids = load_run(ROOT / "firmware_sim" / "rigs" / "run_virtual.toml").link.node_ids   # its drives
    net = canopen.Network(can.Bus(interface="virtual", channel="bench"))
    boards = EmulatedBoards(Rig(params), net, node_ids=ids)
    boards.start()
    try:
        for name, one_thread in (("virtual_threads", False), ("virtual", True)):
            link = CanLink(can.Bus(interface="virtual", channel="bench"), node_ids=ids)
            if one_thread:   # a master of its own, its drives run before each read (caic.drivers.LockStep)
                link = LockStep(link, boards)
            link.open()
            try:
                out[name] = latency(link, 2000)
            finally:
                link.close()
    finally:
        boards.stop()
        net.disconnect()
    return out


class Processes:
    """The processes a section starts, each stopped (SIGTERM, then SIGKILL) when it ends."""

    def __init__(self):
        self.procs = []

    def start(self, args, **kw) -> subprocess.Popen:
        self.procs.append(subprocess.Popen(args, **kw))
        return self.procs[-1]

    def boards(self, run_file: pathlib.Path, d: pathlib.Path) -> subprocess.Popen:
        bp = self.start(CAIC + ["boards", "--config", str(run_file), "--out", str(d / "boards")],
                        stderr=subprocess.PIPE, text=True)
        line = bp.stderr.readline()
        if "waiting for the master" not in line:
            raise RuntimeError(f"caic boards did not start: {line.strip() or f'exit {bp.wait(10)}'}")
        return bp

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for p in reversed(self.procs):
            stop(p)


def stop(p: subprocess.Popen, wait_s: float = 10.0) -> None:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(wait_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(wait_s)


def hub_latency(port: int, run_file: pathlib.Path, d: pathlib.Path, hub_pid: int) -> dict:
    """SYNC-to-feedback through the hub, the drives in a `caic boards` process, REPEATS times:
    the median run by speed stands for the path; every run is kept."""
    runs = []
    with Processes() as procs:
        bp = procs.boards(run_file, d)
        for i in range(REPEATS):
            print(f"latency through the hub ({i + 1}/{REPEATS}) ...", file=sys.stderr)
            link = CanLink(can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="caic",
                                   tcp_tune=True), node_ids=load_run(run_file).link.node_ids)
            try:
                link.open()
                runs.append(latency(link, 1000, {"hub": hub_pid, "boards": bp.pid}))
            finally:
                link.close()
    return {**sorted(runs, key=lambda r: r["lockstep_x_realtime"])[len(runs) // 2], "runs": runs}


def wall_clock(port: int, run_file: pathlib.Path, d: pathlib.Path, duration: float,
               probe_s: float | None = None, boards_file: pathlib.Path | None = None) -> dict:
    """A wall-clock `caic run` of `duration` s through the hub beside the stall probe and the tap
    (each for probe_s, default duration + 5 s), the drives a `caic boards` on boards_file (default
    run_file; one with [[inject]] faults them). A run that fails is a result: its exit status and
    last line under "error", the figures of what it recorded, and the probe and tap stopped at
    once (they write what they have) rather than awaited for the time planned for a whole run."""
    probe_s = duration + 5.0 if probe_s is None else probe_s
    run_dir, probe_file, tap_file = d / "wall", d / "probe.json", d / "tap.json"
    with Processes() as procs:
        procs.boards(boards_file or run_file, d)
        print(f"{duration:g} s wall-clock run through the hub ...", file=sys.stderr)
        prober = procs.start([sys.executable, __file__, "--probe", str(probe_s), str(probe_file)])
        tapper = procs.start([sys.executable, __file__, "--tap", str(port), str(probe_s), str(tap_file)])
        steal0, t0 = steal_s(), time.monotonic()
        try:
            r = subprocess.run(CAIC + ["run", "--config", str(run_file), "--duration", str(duration),
                                       "--out", str(run_dir)],
                               capture_output=True, text=True, timeout=3 * duration + 120)
            status, err = r.returncode, r.stderr
        except subprocess.TimeoutExpired as exc:
            status, err = None, f"{exc.stderr or ''}\ncaic run: no end after {exc.timeout:.0f} s"
        steal = steal_s() - steal0
        for p in (prober, tapper):   # a failed run: now; a whole one: when they planned to end
            if status != 0:
                p.terminate()
            try:
                p.wait(max(probe_s - (time.monotonic() - t0), 0.0) + 30.0)
            except subprocess.TimeoutExpired:
                stop(p)
    stalls = _read_json(probe_file, {}).get("stalls", [])
    frames = _read_json(tap_file, [])
    doc = _read_json(run_dir / "metrics.json", {})
    m = doc.get("link", {}) if isinstance(doc, dict) else {}
    w = {}
    if status != 0:
        print(err, file=sys.stderr)
        lines = err.strip().splitlines()
        said = [line for line in lines if line.startswith("caic run:")]   # its error, not "run: wrote ..."
        w = {"error": (said or lines or [f"exit {status}"])[-1], "exit_status": status,
             "ended": doc.get("ended") if isinstance(doc, dict) else None}
    if "jitter_ms" in m:   # what the run recorded, up to its end
        w.update({k: m[k] for k in ("cycles", "late_cycles", "missed_cycles", "jitter_ms", "late_at_s",
                                    "missed_at_s")},
                 **line_up(m, stalls), missed_late_frames=late_frames(m, frames))
    w["machine"] = {
        "probe_stalls": len(stalls), "probe_stall_max_ms": max((1e3 * lag for _, lag in stalls), default=0.0),
        # [s from the run's first cycle, as late_at_s and missed_at_s], [ms]
        "probe_stalls_at_s": [round(ts - m["start_unix_s"], 3) for ts, _ in stalls] if "jitter_ms" in m else [],
        "probe_stalls_ms": [round(1e3 * lag, 1) for _, lag in stalls],
        "steal_s": round(steal, 3)}
    return w


def _read_json(path: pathlib.Path, default):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return default


def section(out: dict, names: tuple, fn, *args) -> None:
    """out[name] = fn(*args) (with several names, fn gives {name: figures}), or {"error": ...}
    under each name when it fails: the benchmark goes on to the next section."""
    try:
        got = fn(*args)
        out.update(got if len(names) > 1 else {names[0]: got})
    except Exception as exc:   # noqa: BLE001 - a benchmark reports a section that failed, and goes on
        print(f"{', '.join(names)}: FAILED: {describe(exc)}", file=sys.stderr)
        out.update({name: {"error": describe(exc)} for name in names})


def targets(out: dict) -> dict:
    w = out.get("wall_clock_60s", {})
    lockstep = {k: out.get(k, {}).get("lockstep_x_realtime", 0.0) >= 10.0 for k in ("virtual", "hub")}
    return {"missed_cycles_60s": 0, "jitter_p99_ms_max": 1.0, "lockstep_x_realtime_min": 10.0,
            "met": {"run": "error" not in w, "missed": w.get("missed_cycles") == 0,
                    "jitter": w.get("jitter_ms", {}).get("p99", 1e9) <= 1.0,
                    "lockstep_virtual": lockstep["virtual"], "lockstep_hub": lockstep["hub"]}}


def report(out: dict) -> None:
    """The table: every section, a failed one with its error."""
    print(f"{'path':>16} {'median ms':>10} {'p99 ms':>8} {'max ms':>8} {'lock-step x':>12} {'steal %':>8}  CPU us/cycle")
    for k in ("virtual", "virtual_threads", "hub"):
        r = out.get(k, {"error": "not run"})
        if "error" in r:
            print(f"{k:>16} FAILED: {r['error']}")
            continue
        print(f"{k:>16} {r['median_ms']:>10.3f} {r['p99_ms']:>8.3f} {r['max_ms']:>8.3f} "
              f"{r['lockstep_x_realtime']:>12.1f} {r['steal_percent']:>8.1f}  "
              + ", ".join(f"{name} {us:.0f}" for name, us in r["cpu_us_per_cycle"].items()))
    if "runs" in out.get("hub", {}):
        print("hub lock-step runs: " + ", ".join(f"{r['lockstep_x_realtime']:.1f}x ({r['steal_percent']:.0f}% stolen)"
                                                 for r in out["hub"]["runs"]))
    w = out.get("wall_clock_60s", {"error": "not run"})
    if "error" in w:
        print(f"60 s wall clock through the hub: FAILED (exit {w.get('exit_status')}): {w['error']}")
    if "jitter_ms" in w:
        print(f"60 s wall clock through the hub{' (up to the failure)' if 'error' in w else ''}: {w['cycles']} "
              f"cycles, {w['late_cycles']} late ({w['late_with_probe_stall']} with a probe stall), "
              f"{w['missed_cycles']} missed ({w['missed_with_probe_stall']} with a probe stall), jitter median "
              f"{w['jitter_ms']['median']:.3f} ms, p99 {w['jitter_ms']['p99']:.3f} ms, max {w['jitter_ms']['max']:.3f} ms")
        print(f"missed cycles by what the hub forwarded late (its stamps): {w['missed_late_frames']}")
    if "machine" in w:
        mach = w["machine"]
        print(f"the machine meanwhile: stall probe held up {mach['probe_stalls']} times by > {STALL_S * 1e3:g} ms "
              f"(longest {mach['probe_stall_max_ms']:.1f} ms), host steal time {mach['steal_s']:.2f} s")


def main(duration: float | None = None) -> int:
    """Every section, each reported even when another failed; exit 0 once the results are written
    (a target missed or a section failed is in the table and the JSON, under "targets")."""
    params = RigParams.from_file(DEFAULT_RIG)
    duration = 60.0 - params.plant.pretension_s if duration is None else duration
    out = {}
    section(out, ("virtual_threads", "virtual"), virtual_latency, params)
    with tempfile.TemporaryDirectory() as tmp:
        d = pathlib.Path(tmp)
        port = free_port()
        run_file = hub_run_file(port, d)
        with Processes() as procs:
            hub = procs.start(CAIC + ["hub", "--port", str(port)], stderr=subprocess.PIPE, text=True)
            hub.stderr.readline()
            section(out, ("hub",), hub_latency, port, run_file, d, hub.pid)
            section(out, ("wall_clock_60s",), wall_clock, port, run_file, d, duration)
    out["targets"] = targets(out)
    report(out)
    path = results_file.write("link", out, canopen=canopen.__version__, python_can=can.__version__)
    print(f"targets met: {out['targets']['met']}; wrote {path}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--probe":
        sys.exit(probe(float(sys.argv[2]), sys.argv[3]))
    if len(sys.argv) == 5 and sys.argv[1] == "--tap":
        sys.exit(tap(int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]))
    sys.exit(main())
