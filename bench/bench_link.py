"""Link benchmark: prints a table and writes bench/results/link.json.

1. SYNC-to-all-feedback latency (median, p99, max): the time from the SYNC a cycle sends until
   TPDO1 of all three emulated drives is in, in lock-step, on python-can's virtual bus with the
   drives in this process (in this thread, as `caic run --lockstep` runs them, and, for
   comparison, on canopen's notifier thread) and through `caic hub` (drives in a `caic boards`
   process); and the lock-step speed against real time of those cycles (plant included).
2. A 60 s wall-clock `caic run` through the hub (pretension included): cycle-start jitter, late
   and missed cycles. Alongside it a stall probe, a process that does nothing but sleep to 10 ms
   deadlines, records when the machine itself did not run it on time; each late or missed cycle of
   the run is lined up with the probe's stalls, and the host's steal time over the run is read
   from /proc/stat. (On a shared VM a bare process is held up for ~20 ms every so often; a cycle
   lost then is the machine's, not the stack's.)
The hub's lock-step figure is measured REPEATS times, since this machine's speed drifts by up to
2x over minutes. Targets on the project's machine: no missed cycle in the 60 s run, p99 jitter
<= 1 ms, lock-step >= 10x real time.
"""
from __future__ import annotations

import json
import os
import pathlib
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

from caic.cli.rig import DEFAULT_RIG  # noqa: E402
from caic.drivers.can402 import CanLink  # noqa: E402
from firmware_sim.boards import EmulatedBoards  # noqa: E402
from firmware_sim.rig import Rig, RigParams  # noqa: E402


def latency(link: CanLink, cycles: int) -> dict:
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
            "max_ms": float(a.max()), "lockstep_x_realtime": cycles * 0.01 / wall}


def probe(duration: float, path: str) -> int:
    """The stall probe (a process of its own): sleeps to absolute 10 ms deadlines for `duration`
    seconds and writes each wake-up later than STALL_S, with its system-clock time, to `path`."""
    period = 0.01
    t0, t0_unix = time.perf_counter(), time.time()
    late = []
    for k in range(1, int(duration / period) + 1):
        start = t0 + k * period
        now = time.perf_counter()
        if start > now:
            time.sleep(start - now)
        lag = time.perf_counter() - start
        if lag > STALL_S:
            late.append((t0_unix + k * period, lag))
    pathlib.Path(path).write_text(json.dumps({"wakeups": k, "stalls": late}))
    return 0


def steal_s() -> float:
    """The host's steal time so far, summed over CPUs [s] (/proc/stat; 0 where there is none)."""
    try:
        fields = pathlib.Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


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


def main() -> int:
    params = RigParams.from_file(DEFAULT_RIG)
    out = {}
    print("latency on the virtual bus ...", file=sys.stderr)
    net = canopen.Network(can.Bus(interface="virtual", channel="bench"))
    net.connect()
    boards = EmulatedBoards(Rig(params), net)
    boards.start()
    link = CanLink(can.Bus(interface="virtual", channel="bench"))
    link.open()
    out["virtual_threads"] = latency(link, 2000)
    boards.detach()            # as `caic run --lockstep` runs in-process drives: in one thread
    link.pump = boards.pump
    out["virtual"] = latency(link, 2000)
    link.pump = None
    boards.attach()
    link.close()
    boards.stop()
    net.disconnect()

    with tempfile.TemporaryDirectory() as d:
        port = free_port()
        run_file = hub_run_file(port, pathlib.Path(d))
        hub = subprocess.Popen(CAIC + ["hub", "--port", str(port)], stderr=subprocess.PIPE, text=True)
        hub.stderr.readline()
        procs = [hub]
        try:
            bp = subprocess.Popen(CAIC + ["boards", "--config", str(run_file)], stderr=subprocess.PIPE, text=True)
            procs.append(bp)
            bp.stderr.readline()
            runs = []
            for i in range(REPEATS):
                print(f"latency through the hub ({i + 1}/{REPEATS}) ...", file=sys.stderr)
                link = CanLink(can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="caic",
                                       tcp_tune=True))
                link.open()
                runs.append(latency(link, 1000))
                link.close()
            # the median run by speed stands for the path; every run is kept
            out["hub"] = {**sorted(runs, key=lambda r: r["lockstep_x_realtime"])[len(runs) // 2], "runs": runs}
            bp.terminate()
            bp.wait(10)
            bp = subprocess.Popen(CAIC + ["boards", "--config", str(run_file)], stderr=subprocess.PIPE, text=True)
            procs.append(bp)
            bp.stderr.readline()
            print("60 s wall-clock run through the hub ...", file=sys.stderr)
            run_dir = pathlib.Path(d) / "wall"
            duration = 60.0 - params.plant_pretension_s
            probe_file = pathlib.Path(d) / "probe.json"
            prober = subprocess.Popen([sys.executable, __file__, "--probe", str(duration + 5.0), str(probe_file)])
            procs.append(prober)
            steal0 = steal_s()
            r = subprocess.run(CAIC + ["run", "--config", str(run_file), "--duration", str(duration),
                                       "--out", str(run_dir)], capture_output=True, text=True)
            steal = steal_s() - steal0
            prober.wait(30)
            stalls = json.loads(probe_file.read_text())["stalls"]
            m = {}
            if r.returncode != 0:
                print(r.stderr, file=sys.stderr)
                out["wall_clock_60s"] = {"error": r.stderr.strip().splitlines()[-1]}
            else:
                m = json.loads((run_dir / "metrics.json").read_text())["link"]
                out["wall_clock_60s"] = {**{k: m[k] for k in ("cycles", "late_cycles", "missed_cycles", "jitter_ms",
                                                              "late_at_s", "missed_at_s")},
                                         **line_up(m, stalls)}
            out["wall_clock_60s"]["machine"] = {
                "probe_stalls": len(stalls), "probe_stall_max_ms": max((1e3 * lag for _, lag in stalls), default=0.0),
                # [s from the run's first cycle, as late_at_s and missed_at_s], [ms]
                "probe_stalls_at_s": [round(ts - m["start_unix_s"], 3) for ts, _ in stalls] if "jitter_ms" in m else [],
                "probe_stalls_ms": [round(1e3 * lag, 1) for _, lag in stalls],
                "steal_s": round(steal, 3)}
        finally:
            for p in reversed(procs):
                p.terminate()
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()

    w = out["wall_clock_60s"]
    out["targets"] = {"missed_cycles_60s": 0, "jitter_p99_ms_max": 1.0, "lockstep_x_realtime_min": 10.0,
                      "met": {"missed": w.get("missed_cycles") == 0,
                              "jitter": w.get("jitter_ms", {}).get("p99", 1e9) <= 1.0,
                              "lockstep_virtual": out["virtual"]["lockstep_x_realtime"] >= 10.0,
                              "lockstep_hub": out["hub"]["lockstep_x_realtime"] >= 10.0}}
    print(f"{'path':>16} {'median ms':>10} {'p99 ms':>8} {'max ms':>8} {'lock-step x':>12}")
    for k in ("virtual", "virtual_threads", "hub"):
        r = out[k]
        print(f"{k:>16} {r['median_ms']:>10.3f} {r['p99_ms']:>8.3f} {r['max_ms']:>8.3f} {r['lockstep_x_realtime']:>12.1f}")
    print("hub lock-step runs: " + ", ".join(f"{r['lockstep_x_realtime']:.1f}x" for r in out["hub"]["runs"]))
    if "jitter_ms" in w:
        print(f"60 s wall clock through the hub: {w['cycles']} cycles, {w['late_cycles']} late "
              f"({w['late_with_probe_stall']} with a probe stall), {w['missed_cycles']} missed "
              f"({w['missed_with_probe_stall']} with a probe stall), jitter median {w['jitter_ms']['median']:.3f} ms, "
              f"p99 {w['jitter_ms']['p99']:.3f} ms, max {w['jitter_ms']['max']:.3f} ms")
    mach = w["machine"]
    print(f"the machine meanwhile: stall probe held up {mach['probe_stalls']} times by > {STALL_S * 1e3:g} ms "
          f"(longest {mach['probe_stall_max_ms']:.1f} ms), host steal time {mach['steal_s']:.2f} s")
    path = results_file.write("link", out, canopen=canopen.__version__, python_can=can.__version__)
    print(f"targets met: {out['targets']['met']}; wrote {path}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--probe":
        sys.exit(probe(float(sys.argv[2]), sys.argv[3]))
    sys.exit(main())
