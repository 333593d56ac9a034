"""Five lock-step runs of each run file beside two busy processes: do they all complete, with the
same figures? Lock-step runs count the plant's time, so the machine's load should change nothing
a run measures; this puts that to the test under load the run does not control.

Each run is `caic run --config FILE --lockstep --duration S` in a process of its own, while two
processes of pure Python arithmetic (BUSY) keep the machine's cores busy (2 vCPUs here: the run,
its drives and the busy pair contend). run_hub and run_multicast get a fresh `caic boards` (and
`caic hub`) per run (bench_multicast.pair), as a user would start them. A run's figures are every
number in its metrics.json but the wall clock's (wall_time_s, realtime_factor and whatever
FIGURES_SKIP names), with each bus's measured load and frame count (an emulated bus in the run's
process; across processes `caic boards`' own count of the SYNCs it served instead, their heartbeats
being on threads of the wall clock there): identical means equal to the last digit across the runs
of one file.

    python bench/bench_under_load.py [--repeats 5] [--duration 6] [--files run_virtual,run_epos4,...]

prints one line per run and a table per file, and writes bench/results/under_load.json.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile
import time

import bench_multicast
from results_file import RESULTS, write

ROOT = pathlib.Path(__file__).resolve().parent.parent
RIGS = ROOT / "firmware_sim" / "rigs"
CAIC = bench_multicast.CAIC
FILES = ("run_virtual", "run_epos4", "run_snake10", "run_multicast", "run_hub", "run_serial")
ACROSS = {"run_multicast": "multicast", "run_hub": "hub"}   # the drives in a `caic boards` of their own
BUSY = "x = 0\nwhile True:\n    x = (x * 1103515245 + 12345) % 2147483648\n"
FIGURES_SKIP = ("wall_time_s", "realtime_factor", "config", "can_log", "files")
KEYS_SKIP = ("link.bus.",)   # the run file's bus arguments (the free port a hub run was given)


def busy(n: int = 2) -> list:
    """n processes that keep a core busy each (stopped by `stop_busy`)."""
    return [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(n)]


def stop_busy(procs) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)


def figures(doc: dict, prefix: str = "") -> dict:
    """The numbers of a metrics.json (nested keys joined by '.'), the wall clock's aside."""
    out = {}
    items = doc.items() if isinstance(doc, dict) else enumerate(doc)
    for k, v in items:
        if k in FIGURES_SKIP:
            continue
        key = f"{prefix}{k}"
        if key.startswith(KEYS_SKIP) or f"{key}.".startswith(KEYS_SKIP):
            continue
        if isinstance(v, (dict, list)):
            out.update(figures(v, key + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = v
        elif isinstance(v, str) and prefix.startswith(("ended", "supervisor")):
            out[key] = v
    return out


def run_once(name: str, duration: float, out: pathlib.Path) -> dict:
    """One lock-step run of run file `name` (its drives in a fresh process for ACROSS): exit
    status, how it ended, its figures."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    extra = {}
    if name in ACROSS:
        try:
            x = bench_multicast.pair(ACROSS[name], "3", out, duration)
            doc, status, error = x["metrics"], 0, None
        except RuntimeError as exc:
            doc, status, error = {}, 3, str(exc)[-300:]
        else:
            doc = json.loads((out / "run" / "metrics.json").read_text())
            extra["boards.cycles"] = x["cycles"]   # the SYNCs `caic boards` served, the bring-up's among them
    else:
        p = subprocess.run(CAIC + ["run", "--config", str(RIGS / f"{name}.toml"), "--lockstep",
                                   "--duration", f"{duration:g}", "--out", str(out / "run")],
                           capture_output=True, text=True)
        status, error = p.returncode, (p.stderr.strip().splitlines() or [""])[-1] if p.returncode else None
        path = out / "run" / "metrics.json"
        doc = json.loads(path.read_text()) if path.exists() else {}
    return {"file": name, "exit_status": status, "ended": (doc.get("ended") or {}).get("how"),
            "error": error, "wall_s": time.monotonic() - t0, "figures": {**figures(doc), **extra}}


def compare(runs: list) -> dict:
    """Whether the runs of one file all completed and agree figure for figure; the figures that
    differ, with their range."""
    done = [r for r in runs if r["exit_status"] == 0 and r["ended"] == "completed"]
    keys = sorted(set().union(*(r["figures"] for r in runs))) if runs else []
    differ = {}
    for k in keys:
        values = [r["figures"].get(k) for r in runs]
        if any(v != values[0] for v in values):
            nums = [v for v in values if isinstance(v, (int, float))]
            differ[k] = [min(nums), max(nums)] if len(nums) == len(values) else values
    return {"runs": len(runs), "completed": len(done), "identical": not differ and len(done) == len(runs),
            "figures": len(keys), "differ": differ}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--duration", type=float, default=6.0,
                    help="experiment time after the pretension [s] (6: the tracking figures start at 5 s)")
    ap.add_argument("--shorter", default="run_snake10=2",
                    help="files run shorter, FILE=S,... (the snake: 2 s, its cycle costs ~10x the 2-DOF's)")
    ap.add_argument("--files", default=",".join(FILES))
    ap.add_argument("--out", default=None, help="the runs' folders (default: a temporary one)")
    ap.add_argument("--update", action="store_true",
                    help="keep the other files' rows of bench/results/under_load.json, replace these files'")
    a = ap.parse_args(argv)
    names = [x for x in a.files.split(",") if x]
    shorter = {k: float(v) for k, v in (x.split("=") for x in a.shorter.split(",") if x)}
    durations = {name: shorter.get(name, a.duration) for name in names}
    out = pathlib.Path(a.out or tempfile.mkdtemp(prefix="bench_under_load_"))
    procs = busy(2)
    results = {}
    try:
        for name in names:
            runs = []
            for i in range(a.repeats):
                r = run_once(name, durations[name], out / f"{name}{i}")
                runs.append(r)
                print(f"{name:14s} run {i + 1}: exit {r['exit_status']}, {r['ended']}, {len(r['figures'])} figures, "
                      f"tracking {r['figures'].get('tracking_error_max_m')}, wall {r['wall_s']:.1f} s"
                      + (f"; {r['error']}" if r["error"] else ""), flush=True)
            results[name] = {**compare(runs), "duration_s": durations[name], "results": runs}
    finally:
        stop_busy(procs)
    print(f"\n{'run file':14s} | duration | completed | identical figures | differing figures (of all)")
    for name, c in results.items():
        print(f"{name:14s} | {c['duration_s']:6g} s | {c['completed']}/{c['runs']:<7d} | "
              f"{'yes' if c['identical'] else 'no':17s} | "
              f"{len(c['differ'])} of {c['figures']}" + (f": {', '.join(list(c['differ'])[:4])}" if c["differ"] else ""))
    if a.update and (RESULTS / "under_load.json").exists():
        kept = json.loads((RESULTS / "under_load.json").read_text())["files"]
        results = {**{k: v for k, v in kept.items() if k not in results}, **results}
        durations = {k: v["duration_s"] for k, v in results.items()}
    path = write("under_load", {"repeats": a.repeats, "durations_s": durations, "busy_processes": 2,
                                "files": results})
    print(f"wrote {path}")
    return 0 if all(c["identical"] for c in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
