"""Software in the loop against its physics floor: prints a table and writes bench/results/rig.json.

For each path (issue 21, section 1), one experiment (the pretension phase, then --duration s of
the trajectory) run as its command runs it, and this process's CPU time over it per control
cycle. The floor is MuJoCo alone on the same run: a fresh copy of the plant's model (its MJCF,
from the same parameters) stepped the same number of times as the run stepped it, call by call
(Rig._run: an `advance`, or a board loop's slice): each call's steps in one mj_step call from
MuJoCo's state as the call found it (mj_setState, mjSTATE_INTEGRATION: positions, velocities,
the actuators' inputs, the constraints' switches and warm start), with what the plant set on
the model during it (the nuts' friction levels and locks, the tendons' rest lengths and
stiffnesses as the call left them), its CPU time per control cycle measured in the same process
right after the run, less that of setting those inputs (the same loop again without mj_step).
What the floor leaves out: the capstan's slide between the halves of each step and the second
mj_passive where a wire slid (the plant's own physics, done in C); a call whose steps go unstable
without them MuJoCo resets and warns of. Their ratio does not depend on the machine's load
(both are CPU time, taken back to back); a lower ratio is a path nearer its floor. Targets, as
that ratio (issue 21): 2-DOF in process <= 2.0, with the boards' 1 kHz loop <= 2.5, CAN
lock-step <= 5 (2-DOF) and <= 3 (snake), the snake in process <= 1.3.

Each path runs once unmeasured first (0.1 s after the pretension): the imports and caches a
process pays once are not a control cycle's. Recording that pattern costs a few array copies
per call; the same copies are timed again after the run and their CPU taken off the path's
(`recording_cpu_s`). Each path runs
--repeats times (default 1); the table gives the median run, rig.json every run.

    .venv/bin/python bench/bench_rig.py [--duration S] [--repeats K] [--paths NAME,...]
"""
from __future__ import annotations

import argparse
import sys
import time

import mujoco
import numpy as np

import results_file  # noqa: E402

import firmware_sim.rig as plant  # noqa: E402
from caic.experiments import hardware  # noqa: E402
from caic.experiments.run import simulate  # noqa: E402
from caic.experiments.section6 import DEFAULT_RIG, RIGS, Scenario, load  # noqa: E402
from caic.run_file import load_run  # noqa: E402

# name: (the command it stands for, target ratio, the run)
PATHS = {
    "2dof": ("caic sim rig --mode tension", 2.0,
             lambda d: simulate(load(DEFAULT_RIG), Scenario("tension", d))),
    "2dof_board_loop": ("caic sim rig --mode tension --force-loop board", 2.5,
                        lambda d: simulate(load(DEFAULT_RIG), Scenario("tension", d), force_loop="board")),
    "2dof_can": ("caic run --lockstep --config firmware_sim/rigs/run_virtual.toml", 5.0,
                 lambda d: _can(RIGS / "run_virtual.toml", d)),
    "snake": ("caic sim rig --mode position --config firmware_sim/rigs/snake10.toml", 1.3,
              lambda d: simulate(load(RIGS / "snake10.toml"), Scenario("position", d))),
    "snake_can": ("caic run --lockstep --config firmware_sim/rigs/run_snake10.toml", 3.0,
                  lambda d: _can(RIGS / "run_snake10.toml", d)),
}


def _can(path, duration: float):
    rf = load_run(path)
    return hardware.run(rf, Scenario(rf.run.mode, duration), lockstep=True)[0]


STATE = mujoco.mjtState.mjSTATE_INTEGRATION   # everything mj_step reads from mjData


def _snapshot(rig, state) -> tuple:
    """MuJoCo's state before a call (state: mj_getState's mjSTATE_INTEGRATION, the actuators'
    inputs and the equality constraints' switches in it) and what the plant set on the model
    during it: the friction levels, the nuts' locks, the tendons' rest lengths and stiffnesses."""
    m = rig.model
    return (state, m.dof_frictionloss.copy(), m.eq_data.copy(), m.tendon_lengthspring.copy(),
            m.tendon_stiffness.copy())


def _state(rig) -> np.ndarray:
    state = np.empty(mujoco.mj_stateSize(rig.model, STATE))
    mujoco.mj_getState(rig.model, rig.data, state, STATE)
    return state


class Recorder:
    """Every plant built during a run and each one's stepping calls (Rig._run): (snapshot, plant steps)."""

    def __init__(self):
        self.rigs = []   # (rig, [(snapshot, nstep), ...])
        self._init, self._run = plant.Rig.__init__, plant.Rig._run

    def __enter__(self):
        rec = self
        init, run = self._init, self._run

        def __init__(self, p):
            init(self, p)
            self._bench_calls = []
            rec.rigs.append((self, self._bench_calls))

        def record(self, nstep):
            state = _state(self)
            run(self, nstep)
            self._bench_calls.append((_snapshot(self, state), nstep))

        plant.Rig.__init__, plant.Rig._run = __init__, record
        return self

    def __exit__(self, *exc):
        plant.Rig.__init__, plant.Rig._run = self._init, self._run


def recording_cost(rig, calls: int) -> float:
    """CPU s of `calls` snapshots and appends, as Recorder made them during the run."""
    out = []
    cpu0 = time.process_time()
    for _ in range(calls):
        out.append((_snapshot(rig, _state(rig)), 1))
    return time.process_time() - cpu0


def mujoco_alone(rig, calls) -> tuple:
    """(CPU s, plant steps): a fresh copy of rig's model stepped as the run stepped it; the CPU of
    setting each call's inputs (the same loop without mj_step) taken off."""
    m = mujoco.MjModel.from_xml_string(plant.mjcf(rig.p))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)

    def replay(step) -> float:
        cpu0 = time.process_time()
        for (state, friction, eq, spring, stiffness), nstep in calls:
            mujoco.mj_setState(m, d, state, STATE)
            m.dof_frictionloss[:] = friction
            m.eq_data[:] = eq
            m.tendon_lengthspring[:] = spring
            m.tendon_stiffness[:] = stiffness
            step(m, d, nstep=nstep)
        return time.process_time() - cpu0
    stepped = replay(mujoco.mj_step)
    inputs = replay(lambda m, d, nstep: None)
    return stepped - inputs, sum(n for _, n in calls)


def measure(name: str, duration: float) -> dict:
    command, target, run_it = PATHS[name]
    with Recorder() as rec:
        cpu0 = time.process_time()
        run = run_it(duration)
        cpu = time.process_time() - cpu0
    rig, calls = rec.rigs[-1]   # the run's plant (a run builds one)
    recording = recording_cost(rig, sum(len(c) for _, c in rec.rigs))
    cpu -= recording
    period = rig.p.plant.control_period_s
    cycles = int(round(rig.time / period))
    mj_cpu, steps = mujoco_alone(rig, calls)
    ratio = cpu / mj_cpu if mj_cpu > 0 else None
    return {"path": name, "command": command, "simulated_s": rig.time, "control_cycles": cycles,
            "plant_steps": steps, "advance_calls": len(calls), "ended": run.ended.how,
            "cpu_s": cpu, "recording_cpu_s": recording, "cpu_us_per_cycle": cpu / cycles * 1e6,
            "mujoco_cpu_s": mj_cpu, "mujoco_us_per_cycle": mj_cpu / cycles * 1e6,
            "ratio": ratio, "target_ratio": target, "met": ratio is not None and ratio <= target}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="trajectory time after pretension [s] (default 10)")
    ap.add_argument("--repeats", type=int, default=1, help="runs per path (default 1); the table shows the median")
    ap.add_argument("--paths", default=",".join(PATHS), help=f"comma-separated, of {', '.join(PATHS)}")
    args = ap.parse_args(argv)
    names = [x for x in args.paths.split(",") if x]
    unknown = [x for x in names if x not in PATHS]
    if unknown:
        ap.error(f"--paths: unknown {', '.join(unknown)}; one of {', '.join(PATHS)}")
    rows = []
    for name in names:
        # once, unmeasured: what the first run of a path does once per process (imports, caches)
        print(f"warming up {name} ...", file=sys.stderr)
        with Recorder():
            PATHS[name][2](0.1)
        runs = []
        for k in range(args.repeats):
            print(f"running {name} ({k + 1}/{args.repeats}), {args.duration:g} s ...", file=sys.stderr)
            runs.append(measure(name, args.duration))
        best = sorted(runs, key=lambda r: r["ratio"])[len(runs) // 2]
        rows.append({**best, "runs": runs if len(runs) > 1 else []})
    print(f"{'path':>16} {'cycles':>7} {'cpu us/cycle':>13} {'MuJoCo us/cycle':>16} {'ratio':>6} {'target':>7}  met")
    for r in rows:
        print(f"{r['path']:>16} {r['control_cycles']:>7} {r['cpu_us_per_cycle']:>13.0f} "
              f"{r['mujoco_us_per_cycle']:>16.0f} {r['ratio']:>6.2f} {r['target_ratio']:>7.1f}  {r['met']}")
    path = results_file.write("rig", {"duration_s": args.duration, "repeats": args.repeats, "rows": rows,
                                      "target": {"met": all(r["met"] for r in rows)}},
                              mujoco=mujoco.__version__)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
