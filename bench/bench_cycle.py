"""Cycle benchmark of the AIC core: prints a table and writes bench/results/cycle.json.

- C: ns per actuator-step of caic_aic_step measured in C (csrc/bench/bench_core.c, no Python),
  built by `make -C csrc bench` at -O3, the level CPython builds the extension with.
- Python: median time of one caic.AIC.step call with contiguous float64 inputs, from batches of
  calls timed with perf_counter_ns (the estimate reset between batches, outside the timer); once
  with the same input arrays every call (updated in place, as a control loop would) and once with
  a different array every call.
- NumPy: the same for the pure-NumPy reference in tests/reference.py, and the ratio.
- Instructions per actuator-step under callgrind, which do not depend on how busy the machine is
  (the wall-clock figures here vary by up to 2x between runs on a shared VM), and per cycle of the
  supervisor and the coordinator, on the host (callgrind) and on the emulated Cortex-M4F (qemu
  -icount, csrc/bench/bench_m4f.c; the same cycles, csrc/bench/scenario.h).
- m4f_ctl_step: the whole controller's cycle (caic_ctl_step tracking eq. (32), every supervisor
  check made, csrc/bench/scenario_ctl.h) for 3, 9 and 30 cables: {"instructions": N (qemu
  -icount), "stack_bytes": N (the worst stack of its call tree, -fstack-usage summed along the
  call graph, csrc/bench/stack_tree.py), "stack_bytes_painted": N (the stack the step wrote on
  the target, painted), "host_ns_per_cycle": the same cycle on this host (bench_ctl_host.c,
  median; "host_ns_per_cycle_min" the fastest block), "host_instructions": N (callgrind)}.
- m4f_ctl_step_shipped, m4f_ctl_step_shipped_ff: the same figures for what the shipped rig files
  run (the whole pose fit, the statics check at this cycle's pose, the guide holes' capstan band;
  _ff with snake10.toml's statics feedforward), beside the bench scenario and named as such
  (m4f_ctl_scenarios says what each is); the targets are the bench scenario's.
Targets on the project's machine: C <= 25 ns per actuator-step, AIC.step(n=3) <= 2 us, and at
least 20x faster than the NumPy reference at n=3; the whole step on the M4F <= 60,000
instructions at 30 cables, growing from 3 to 30 cables at most linearly (the ratio at most 10),
its stack <= 4 KiB. This script reports met or missed; it asserts nothing, but it fails with a
message where the cross tools are missing (--no-m4f skips the target's figures) or where the
painted stack exceeds the call graph's bound (the bound would be wrong).
"""
from __future__ import annotations

import argparse
import pathlib
import re
import shutil
import statistics
import subprocess
import sys
import time

import numpy as np

import results_file

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from caic import AIC, AICParams  # noqa: E402
from reference import ReferenceAIC  # noqa: E402

NS = (1, 3, 30, 300)
CTL_MS = (3, 9, 30)
CROSS_TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-objdump", "qemu-system-arm")
CTL_INSTRUCTIONS_30_MAX = 60_000
CTL_STACK_BYTES_MAX = 4096


class BenchError(RuntimeError):
    """A step of the benchmark that cannot run: the message says which and why."""


def missing_cross_tools() -> list[str]:
    """The cross tools the M4F figures need that are not on PATH."""
    return [t for t in CROSS_TOOLS if shutil.which(t) is None]


def _make(target: str) -> str:
    """stdout of `make -C csrc target`; a BenchError with the end of its output where it fails."""
    r = subprocess.run(["make", "-s", "--no-print-directory", "-C", str(ROOT / "csrc"), target],
                       capture_output=True, text=True)
    if r.returncode != 0:
        tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-15:])
        raise BenchError(f"make -C csrc {target} failed (exit {r.returncode}):\n{tail}")
    return r.stdout
P = AICParams(k=0.0, Kbar=170.0, Dbar=170.0, gamma1=20.0, gamma2=20.0)
W0 = (0.0, 0.0, 0.0, 300.0)


def c_core() -> dict:
    subprocess.run(["make", "-s", "-C", str(ROOT / "csrc"), "build/bench/bench_core"], check=True)
    out = subprocess.run([str(ROOT / "csrc" / "build" / "bench" / "bench_core")], check=True,
                         capture_output=True, text=True).stdout
    res = {}
    for line in out.splitlines():
        m = re.match(r"aic n=(\d+) ns_per_actuator_step=([\d.]+) min=([\d.]+) "
                     r"pid ns_per_actuator_step=([\d.]+) min=([\d.]+)", line)
        if m:
            res[int(m[1])] = {"aic_ns": float(m[2]), "aic_ns_min": float(m[3]),
                              "pid_ns": float(m[4]), "pid_ns_min": float(m[5])}
    return res


def _callgrind(*args, exe: str | None = None) -> int:
    """Instructions valgrind's callgrind counts for one run of exe (bench_core) with args."""
    import tempfile
    exe = exe or str(ROOT / "csrc" / "build" / "bench" / "bench_core")
    with tempfile.TemporaryDirectory() as d:
        out = pathlib.Path(d) / "cg.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", exe, *map(str, args)],
                       check=True, capture_output=True)
        return int(re.search(r"^summary:\s+(\d+)", out.read_text(), re.M)[1])


def instructions() -> dict | None:
    """Instructions per actuator-step from valgrind's callgrind (deterministic, unlike time): the
    difference of 2000 steps and 0 steps, per step and actuator. None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    return {n: (_callgrind("--count", n, 2000) - _callgrind("--count", n, 0)) / (2000 * n) for n in (1, 3, 300)}


def cycle_instructions() -> dict | None:
    """Instructions per cycle of the supervisor, of the whole coordinator step and of the
    supervisor's pose fit (callgrind, 2000 steps less 0), for 3 and 30 actuators: the
    supervisor's cost beside the law's."""
    if shutil.which("valgrind") is None:
        return None
    return {what: {m: (_callgrind(f"--count-{what}", m, 2000) - _callgrind(f"--count-{what}", m, 0)) / 2000
                   for m in (3, 30)} for what in ("sup", "coord", "fit")}


def parse_m4f(out: str) -> tuple[dict, dict]:
    """({what: {m: instructions per cycle}}, {what: {m: painted stack bytes}}) from the lines of
    csrc/bench/bench_m4f.c; a BenchError where a figure is negative (a step failed there)."""
    ins: dict = {}
    painted: dict = {}
    for what, m, key, n in re.findall(r"^m4f (\w+) m=(\d+) (instructions_per_cycle|stack_bytes)=(-?\d+)$",
                                      out, re.M):
        if int(n) < 0:
            raise BenchError(f"bench_m4f: {what} m={m} {key}={n} (a step failed on the target)")
        (ins if key == "instructions_per_cycle" else painted).setdefault(what, {})[int(m)] = int(n)
    return ins, painted


def m4f_instructions() -> tuple[dict, dict] | None:
    """The same cycles on the emulated Cortex-M4F (csrc `make m4f-count`: qemu -icount, the float
    build): ({"supervisor": {m: n}, "coordinator": {m: n}, "pose_fit": {m: n}, "ctl_step": ...},
    {"ctl_step": {m: painted stack bytes}, ...}). None without the cross tools."""
    if missing_cross_tools():
        return None
    return parse_m4f(_make("m4f-count"))


def m4f_stack_bound() -> tuple[int, str]:
    """(bytes, deepest path) of caic_ctl_step's call tree (csrc `make m4f-stack`)."""
    out = _make("m4f-stack")
    m = re.search(r"^stack caic_ctl_step bytes=(\d+) path=(\S+)$", out, re.M)
    if m is None:
        raise BenchError(f"make -C csrc m4f-stack gave no figure:\n{out}")
    return int(m[1]), m[2]


def host_ctl() -> dict:
    """{what: {m: (median ns, fastest ns)}} per cycle of csrc/bench/bench_ctl_host.c's scenarios
    (the cycles bench_m4f counts) on this host."""
    _make("build/bench/bench_ctl_host")
    out = subprocess.run([str(ROOT / "csrc" / "build" / "bench" / "bench_ctl_host")], check=True,
                         capture_output=True, text=True).stdout
    res: dict = {}
    for what, m, med, mn in re.findall(r"^host (\w+) m=(\d+) ns_per_cycle=([\d.]+) min=([\d.]+)$", out, re.M):
        res.setdefault(what, {})[int(m)] = (float(med), float(mn))
    return res


def host_ctl_instructions(what: str = "ctl_step") -> dict | None:
    """Instructions per caic_ctl_step cycle of scenario `what` on this host (callgrind, 2000 cycles
    less 0), for CTL_MS cables. None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    exe = str(ROOT / "csrc" / "build" / "bench" / "bench_ctl_host")
    return {m: (_callgrind("--count", m, 2000, what, exe=exe) - _callgrind("--count", m, 0, what, exe=exe)) / 2000
            for m in CTL_MS}


# The whole step's scenarios (csrc/bench/scenario_ctl.h), each under its key in cycle.json: the
# issue's bench scenario, and what the shipped rig files run (caic.experiments.section6.controller
# on every supervised rig: the whole fit, the statics residual at this cycle's pose, the guide
# holes' capstan band with caic2dof.toml's hole_friction; snake10.toml's tension preset adds the
# statics feedforward at theta_d).
CTL_SCENARIOS = {
    "m4f_ctl_step": ("ctl_step", "the bench scenario: eq. (32) tracked, every supervisor check made, the "
                     "statics check through the per-segment fit's Jacobian (one cycle late), no capstan band"),
    "m4f_ctl_step_shipped": ("ctl_step_shipped", "what the shipped rig files run: the whole pose fit "
                             "(caic_kin_fit), the statics check at this cycle's fitted pose (statics_now), "
                             "the guide holes' capstan band (hole_mu 0.15)"),
    "m4f_ctl_step_shipped_ff": ("ctl_step_shipped_ff", "as m4f_ctl_step_shipped, with the statics "
                                "feedforward at theta_d (static_feedforward: snake10.toml's tension preset)"),
}


def ctl_step_record(what: str, ins: dict, painted: dict, bound: int, host: dict, host_ins: dict | None) -> dict:
    """One scenario's {m: {"instructions", "stack_bytes", "stack_bytes_painted",
    "host_ns_per_cycle" (median), "host_ns_per_cycle_min" (fastest block: on a loaded machine the
    median can be several times it), "host_instructions"}} for CTL_MS cables (what: bench_m4f's name)."""
    return {m: {"instructions": ins[what][m], "stack_bytes": bound,
                "stack_bytes_painted": painted[what][m],
                "host_ns_per_cycle": host[what][m][0], "host_ns_per_cycle_min": host[what][m][1],
                "host_instructions": None if host_ins is None else round(host_ins[m])}
            for m in CTL_MS}


def ctl_step_targets(rec: dict) -> dict:
    """Each target of the whole step on the M4F, met or missed: <= 60,000 instructions at 30
    cables; from 3 to 30 cables at most linear (the instructions' ratio at most the cables'); the
    stack <= 4 KiB; and the painted stack within the call graph's bound (else the bound is wrong)."""
    growth = rec[30]["instructions"] / rec[3]["instructions"]
    return {"instructions_30_max": CTL_INSTRUCTIONS_30_MAX, "growth_3_to_30": growth,
            "growth_3_to_30_max": 30 / 3, "stack_bytes_max": CTL_STACK_BYTES_MAX,
            "met": {"instructions_30": rec[30]["instructions"] <= CTL_INSTRUCTIONS_30_MAX,
                    "growth_3_to_30": growth <= 30 / 3,
                    "stack": all(r["stack_bytes"] <= CTL_STACK_BYTES_MAX for r in rec.values()),
                    "stack_bound_holds": all(r["stack_bytes_painted"] <= r["stack_bytes"]
                                             for r in rec.values())}}


def print_ctl_table(rec: dict) -> None:
    """One scenario's rows: M4F instructions and stack beside the host's ns per cycle."""
    print(f"{'cables':>6} {'M4F instructions':>17} {'stack bytes':>12} {'(painted)':>10} "
          f"{'host ns':>8} {'(min)':>8} {'host instructions':>18}")
    for m, r in rec.items():
        hi = "-" if r["host_instructions"] is None else f"{r['host_instructions']:,}"
        print(f"{m:>6} {r['instructions']:>17,} {r['stack_bytes']:>12,} {r['stack_bytes_painted']:>10,} "
              f"{r['host_ns_per_cycle']:>8,.0f} {r['host_ns_per_cycle_min']:>8,.0f} {hi:>18}")


def print_ctl_step(rec: dict, targets: dict, path: str) -> None:
    """The whole step's table: M4F instructions and stack beside the host's ns per cycle."""
    print("the whole controller step (caic_ctl_step, every check made): Cortex-M4F -O2 float "
          "(qemu -icount) and this host (-O3 double)")
    print_ctl_table(rec)
    met = targets["met"]
    word = {True: "met", False: "MISSED"}
    print(f"  <= {targets['instructions_30_max']:,} instructions at 30 cables: {word[met['instructions_30']]}"
          f" ({rec[30]['instructions']:,})")
    print(f"  growth 3 -> 30 cables at most linear (ratio <= 10): {word[met['growth_3_to_30']]}"
          f" ({targets['growth_3_to_30']:.2f})")
    print(f"  stack <= {targets['stack_bytes_max']:,} bytes: {word[met['stack']]} ({rec[30]['stack_bytes']:,},"
          f" deepest path {path})")
    print(f"  painted stack within the call graph's bound: {word[met['stack_bound_holds']]}")


def per_call_ns(make, n, fresh: bool, batches=200, calls=50) -> float:
    """Median ns per step call. fresh=False passes the same two arrays every call (a loop that
    updates its measurement arrays in place); fresh=True passes a different array every call."""
    rng = np.random.default_rng(n)
    x1s = [rng.uniform(-1e-3, 1e-3, n) for _ in range(calls if fresh else 1)]
    x2s = [rng.uniform(-1e-2, 1e-2, n) for _ in range(calls if fresh else 1)]
    pairs = [(x1s[i % len(x1s)], x2s[i % len(x2s)]) for i in range(calls)]
    ctl = make(n)
    times = []
    for _ in range(batches):
        ctl.reset(W0)
        step = ctl.step
        t0 = time.perf_counter_ns()
        for x1, x2 in pairs:
            step(x1, x2)
        times.append((time.perf_counter_ns() - t0) / calls)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-m4f", action="store_true",
                    help="skip the emulated Cortex-M4F's figures (the cross tools are not needed)")
    a = ap.parse_args(argv)
    missing = [] if a.no_m4f else missing_cross_tools()
    if missing:
        print(f"bench_cycle.py: the Cortex-M4F figures need {', '.join(missing)}, not found on PATH. "
              "Install them (`make tools`: Debian's gcc-arm-none-eabi, libnewlib-arm-none-eabi, "
              "qemu-system-arm), or pass --no-m4f to leave the target's figures out.", file=sys.stderr)
        return 2
    try:
        return _run(a.no_m4f)
    except BenchError as e:
        print(f"bench_cycle.py: {e}", file=sys.stderr)
        return 1


def _run(no_m4f: bool) -> int:
    print("building and running the C benchmark ...", file=sys.stderr)
    c = c_core()
    print("counting instructions under callgrind ...", file=sys.stderr)
    ins = instructions()
    cyc = cycle_instructions()
    print("timing the whole controller step on this host ...", file=sys.stderr)
    host = host_ctl()
    host_ins = {key: host_ctl_instructions(what) for key, (what, _) in CTL_SCENARIOS.items()}
    m4f = painted = ctl = ctl_targets = None
    shipped: dict = {}
    if not no_m4f:
        print("counting instructions and stack on the emulated Cortex-M4F ...", file=sys.stderr)
        m4f, painted = m4f_instructions()
        bound, deepest = m4f_stack_bound()
        ctl = ctl_step_record("ctl_step", m4f, painted, bound, host, host_ins["m4f_ctl_step"])
        ctl_targets = ctl_step_targets(ctl)
        for key, (what, _) in CTL_SCENARIOS.items():
            if key != "m4f_ctl_step":
                shipped[key] = ctl_step_record(what, m4f, painted, bound, host, host_ins[key])
    rows = []
    for n in NS:
        print(f"timing Python and NumPy steps, n={n} ...", file=sys.stderr)
        py = per_call_ns(lambda n: AIC(P, n=n, dt=0.01, w0=W0), n, fresh=False)
        py_fresh = per_call_ns(lambda n: AIC(P, n=n, dt=0.01, w0=W0), n, fresh=True)
        ref_params = {"k": P.k, "Kbar": P.Kbar, "Dbar": P.Dbar, "gamma1": P.gamma1,
                      "gamma2": P.gamma2}
        npy = per_call_ns(lambda n: ReferenceAIC(ref_params, n, 0.01, W0), n, fresh=False,
                          batches=40)
        rows.append({"n": n, "c_ns_per_actuator_step": c[n]["aic_ns"],
                     "c_ns_per_actuator_step_min": c[n]["aic_ns_min"],
                     "c_pid_ns_per_actuator_step": c[n]["pid_ns"],
                     "python_step_us": py / 1e3, "python_step_fresh_arrays_us": py_fresh / 1e3,
                     "numpy_step_us": npy / 1e3, "speedup_vs_numpy": npy / py})
    print(f"{'n':>5} {'C ns/act-step':>14} {'(min)':>7} {'C PID ns':>9} {'AIC.step us':>12} "
          f"{'(fresh arrays)':>15} {'NumPy us':>9} {'speed-up':>9}")
    for r in rows:
        print(f"{r['n']:>5} {r['c_ns_per_actuator_step']:>14.1f} "
              f"{r['c_ns_per_actuator_step_min']:>7.1f} {r['c_pid_ns_per_actuator_step']:>9.1f} "
              f"{r['python_step_us']:>12.2f} {r['python_step_fresh_arrays_us']:>15.2f} "
              f"{r['numpy_step_us']:>9.1f} {r['speedup_vs_numpy']:>8.1f}x")
    if ins:
        print("instructions per actuator-step (callgrind): "
              + ", ".join(f"n={n}: {v:.0f}" for n, v in ins.items()))
    if cyc:
        print("instructions per cycle on the host (callgrind): supervisor (every check made) "
              + ", ".join(f"m={m}: {v:.0f}" for m, v in cyc["sup"].items())
              + "; coordinator " + ", ".join(f"m={m}: {v:.0f}" for m, v in cyc["coord"].items())
              + "; pose fit " + ", ".join(f"m={m}: {v:.0f}" for m, v in cyc["fit"].items()))
    if m4f:
        print("instructions per cycle on the Cortex-M4F (qemu -icount): "
              + "; ".join(f"{what} " + ", ".join(f"m={m}: {v}" for m, v in d.items())
                          for what, d in m4f.items()))
    if ctl:
        print_ctl_step(ctl, ctl_targets, deepest)
        for key, rec in shipped.items():
            print(f"{key}: {CTL_SCENARIOS[key][1]} (the targets are the bench scenario's)")
            print_ctl_table(rec)
    else:
        print("the whole controller step on this host (ns per cycle, median): "
              + ", ".join(f"m={m}: {v[0]:.0f}" for m, v in host["ctl_step"].items()))
    n3 = next(r for r in rows if r["n"] == 3)
    targets = {
        "c_ns_per_actuator_step_max": 25.0, "python_step_us_n3_max": 2.0, "speedup_n3_min": 20.0,
        "met": {
            "c_ns_per_actuator_step": all(r["c_ns_per_actuator_step"] <= 25.0 for r in rows),
            "python_step_us_n3": n3["python_step_us"] <= 2.0,
            "speedup_n3": n3["speedup_vs_numpy"] >= 20.0}}
    if ctl_targets:
        targets["m4f_ctl_step"] = ctl_targets
    path = results_file.write("cycle", {"rows": rows, "instructions_per_actuator_step": ins,
                                        "supervisor_instructions_per_cycle": cyc and cyc["sup"],
                                        "coordinator_instructions_per_cycle": cyc and cyc["coord"],
                                        "pose_fit_instructions_per_cycle": cyc and cyc["fit"],
                                        "m4f_instructions_per_cycle": m4f,
                                        "m4f_stack_bytes_painted": painted,
                                        "m4f_ctl_step": ctl,
                                        **shipped,
                                        "m4f_ctl_scenarios": {k: v[1] for k, v in CTL_SCENARIOS.items()},
                                        "host_ctl_ns_per_cycle": {w: {m: v[0] for m, v in d.items()}
                                                                  for w, d in host.items()},
                                        "targets": targets})
    print(f"targets met: {targets['met']}")
    print(f"wrote {path}")
    if ctl_targets and not ctl_targets["met"]["stack_bound_holds"]:
        print("bench_cycle.py: the painted stack exceeds the call graph's bound: the bound is wrong "
              "(csrc/bench/stack_tree.py)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
