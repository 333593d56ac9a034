"""`caic sim rig`: the experiments of Section VI on the MuJoCo plant (software in the loop).

Composes the plant (firmware_sim.rig, read and driven like a board: encoder counts, tension ADC
codes, PWM duty) with the controller of the chosen mode:
- pid:      pure position control (VI-B), a PID on cable length error driving the motors;
- position: position-based CAIC (VI-C);  tension: tension-based CAIC (VI-D): caic.CAIC.
Each run: support in, cables brought to their preload by a tension loop, encoders zeroed where the
controller's model says the cable lengths are equal (the straight pose), support out; then the
joint trajectory of eq. (32) through the controller's inverse kinematics.
"""
from __future__ import annotations

import csv
import json
import math
import pathlib
import sys
import time
from dataclasses import dataclass

import numpy as np

import firmware_sim
from caic import CAIC, AICParams, Chain, ForcePID, PIDParams, Segment
from caic.coord import LOAD_SUM, TENSION_LOW, TORQUE
from firmware_sim.config import RigFileError, load_toml, nonneg, positive, table
from firmware_sim.rig import Rig, RigParams

DEFAULT_RIG = pathlib.Path(firmware_sim.__file__).resolve().parent / "rigs" / "caic2dof.toml"
MODES = ("pid", "position", "tension")
SETTLE_S = 5.0  # metrics are taken over t >= 5 s, as the paper's "after the first 5 s"

PRESET_SCHEMA = {"Kbar": (float, positive), "Dbar": (float, positive), "gamma1": (float, positive),
                 "gamma2": (float, positive), "w0": (list, lambda v: None if len(v) == 4 else "needs 4 values"),
                 "k": (float, nonneg), "kI": (float, nonneg), "kP": (float, nonneg), "kD": (float, nonneg),
                 "gain_form": (str, lambda v: None if v in ("per_sample", "per_second")
                               else "must be per_sample or per_second"),
                 "output_scale_duty_per_unit": (float, positive), "tau_d_s": (float, nonneg)}


@dataclass
class Setup:
    plant: RigParams
    trajectory: dict
    monitor: dict
    pretension: dict
    pid: dict
    presets: dict


def load(path) -> Setup:
    doc = load_toml(path)
    src = str(path)
    return Setup(
        plant=RigParams.from_doc(doc, src),
        trajectory=table(doc, "trajectory", {"amplitude1_rad": (float, None), "amplitude2_rad": (float, None),
                                             "period_s": (float, positive)}, src),
        monitor=table(doc, "controller", {"tension_min_N": (float, None), "load_sum_max_N": (float, None),
                                          "torque_tol_Nm": (float, nonneg), "rate_filter_s": (float, nonneg)}, src),
        pretension=table(doc, "controller.pretension", {"kp_duty_per_N": (float, nonneg),
                                                        "ki_duty_per_Ns": (float, nonneg)}, src),
        pid=table(doc, "controller.pid", {"kp_duty_per_m": (float, nonneg), "ki_duty_per_ms": (float, nonneg),
                                          "kd_duty_s_per_m": (float, nonneg), "tau_d_s": (float, nonneg)}, src),
        presets={m: table(doc, f"controller.{m}", PRESET_SCHEMA, src) for m in ("position", "tension")})


def trajectory(tr: dict, t: float):
    """eq. (32): joint angles and rates at t."""
    w1, w2 = 2 * math.pi / tr["period_s"], 4 * math.pi / tr["period_s"]
    a1, a2 = tr["amplitude1_rad"], tr["amplitude2_rad"]
    return (np.array([a1 * math.sin(w1 * t), a2 * math.sin(w2 * t)]),
            np.array([a1 * w1 * math.cos(w1 * t), a2 * w2 * math.cos(w2 * t)]))


def force_pid_params(preset: dict, dt: float) -> PIDParams:
    """The paper's force-PID gains in duty units: scaled by output_scale and, in per-sample form,
    kI per sample -> ki = kI/dt per second, kD per sample -> kd = kD*dt."""
    s = preset["output_scale_duty_per_unit"]
    per_sample = preset["gain_form"] == "per_sample"
    ki = preset["kI"] / dt if per_sample else preset["kI"]
    kd = preset["kD"] * dt if per_sample else preset["kD"]
    return PIDParams(kp=s * preset["kP"], ki=s * ki, kd=s * kd, tau_d=preset["tau_d_s"],
                     out_min=-1.0, out_max=1.0)


class LengthPID:
    """VI-B: a PID on cable length error l - l_d, duty out (positive winds in)."""

    def __init__(self, g: dict, dt: float):
        self.pid = ForcePID(PIDParams(kp=g["kp_duty_per_m"], ki=g["ki_duty_per_ms"],
                                      kd=g["kd_duty_s_per_m"], tau_d=g["tau_d_s"],
                                      out_min=-1.0, out_max=1.0), n=3, dt=dt)

    def step(self, l, ld):
        # e = setpoint - measured = l - l_d with the derivative on -l (the measurement)
        return self.pid.step(-ld, -l)


@dataclass
class Run:
    mode: str
    columns: dict      # name -> (N,) array, the timeseries.csv columns
    flags: np.ndarray  # (N, 3) monitor flags
    wall_s: float
    simulated_s: float
    preload: float


def simulate(setup: Setup, mode: str, duration: float, push=None, progress=None,
             model_chain: Chain | None = None) -> Run:
    """One experiment; push = (tx, ty, start_s, ramp_s) applies a ramped then held torque [N m]."""
    if mode not in MODES:
        raise ValueError(f"mode: must be one of {', '.join(MODES)}, got {mode!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration: must be > 0 s, got {duration}")
    p = setup.plant
    dt = p.plant_control_period_s
    rig = Rig(p)
    chain = model_chain or Chain([Segment(R=p.mechanism_disc_radius_m, L=p.mechanism_half_hinge_m,
                                          phi=p.mechanism_cable_offset_rad)])
    preload = p.plant_preload_N
    mon = CAIC(AICParams(), PIDParams(), n=3, dt=dt, preload=preload,
               tension_min=setup.monitor["tension_min_N"], load_sum_max=setup.monitor["load_sum_max_N"],
               torque_arm=p.mechanism_disc_radius_m, torque_tol=setup.monitor["torque_tol_Nm"])
    t_wall = time.perf_counter()

    # calibration steps 1-3: support in, tension loop to the preload, encoders zeroed, support out
    pre = ForcePID(PIDParams(kp=setup.pretension["kp_duty_per_N"], ki=setup.pretension["ki_duty_per_Ns"],
                             out_min=-1.0, out_max=1.0), n=3, dt=dt)
    for _ in range(int(round(p.plant_pretension_s / dt))):
        _, codes = rig.read()
        rig.advance(pre.step(preload, codes * p.tension_N_per_code))
    counts0, _ = rig.read()
    l_cal = chain.cable_lengths(np.zeros(2))
    rig.support(False)

    if mode == "pid":
        ctl = LengthPID(setup.pid, dt)
    else:
        pr = setup.presets[mode]
        ctl = CAIC(AICParams(k=pr["k"], Kbar=pr["Kbar"], Dbar=pr["Dbar"], gamma1=pr["gamma1"],
                             gamma2=pr["gamma2"]), force_pid_params(pr, dt), n=3, dt=dt,
                   preload=preload, w0=pr["w0"], tau_v=setup.monitor["rate_filter_s"],
                   tension_min=setup.monitor["tension_min_N"],
                   load_sum_max=setup.monitor["load_sum_max_N"],
                   torque_arm=p.mechanism_disc_radius_m, torque_tol=setup.monitor["torque_tol_Nm"])

    n = int(round(duration / dt))
    rec = {key: np.zeros((n, width)) for key, width in
           (("t", 1), ("theta_d", 2), ("theta", 2), ("ld", 3), ("l", 3), ("lt", 3), ("T", 3), ("u", 3),
            ("cmd", 3), ("Tt", 3))}
    flags = np.zeros((n, 3), dtype=np.uint16)
    report = max(1, int(round(5.0 / dt)))
    u = np.zeros(3)
    r_t, r_th, r_lt, r_Tt, r_thd = rec["t"], rec["theta"], rec["lt"], rec["Tt"], rec["theta_d"]
    r_ld, r_l, r_T, r_u, r_cmd = rec["ld"], rec["l"], rec["T"], rec["u"], rec["cmd"]
    m_per_count, n_per_code = p.encoder_m_per_count, p.tension_N_per_code
    for k in range(n):
        t = k * dt
        th_d, thd_d = trajectory(setup.trajectory, t)
        ld, ld_dot = chain.lengths_and_rates(th_d, thd_d)
        if push is not None:
            tx, ty, start, ramp = push
            f = 0.0 if t < start else min(1.0, (t - start) / ramp) if ramp > 0 else 1.0
            rig.push((f * tx, f * ty))
        counts, codes = rig.read()                                  # read
        l = l_cal - (counts - counts0) * m_per_count
        T = codes * n_per_code
        if mode == "pid":                                           # estimate, law, force loop
            cmd = ctl.step(l, ld)
            flags[k] = mon.monitor(T, cmd)
        else:
            out = ctl.step(l, T, ld, ld_dot)
            cmd, u = out.cmd, out.u
            flags[k] = out.flags
        r_t[k] = t                                                  # what no sensor sees, before
        r_th[k] = rig.joint_angles()                                # the plant moves on
        r_lt[k] = rig.cable_lengths()
        r_Tt[k] = rig.tension()
        rig.advance(cmd)                                            # write
        r_thd[k], r_ld[k], r_l[k], r_T[k], r_u[k], r_cmd[k] = th_d, ld, l, T, u, cmd
        if progress and k % report == 0:
            progress(t, duration)
    columns = {"t": rec["t"][:, 0], "theta1_d": rec["theta_d"][:, 0], "theta2_d": rec["theta_d"][:, 1],
               "theta1": rec["theta"][:, 0], "theta2": rec["theta"][:, 1]}
    for i in range(3):
        for key in ("ld", "l", "lt", "T", "u", "cmd"):
            columns[f"{key}_{i + 1}"] = rec[key][:, i]
    for i in range(3):
        columns[f"Tt_{i + 1}"] = rec["Tt"][:, i]
    wall = time.perf_counter() - t_wall
    return Run(mode, columns, flags, wall, p.plant_pretension_s + duration, preload)


def vertex_jumps(t, ld, T, after=SETTLE_S, window=0.5) -> list:
    """Tension jumps at the vertices of a cable's desired length (where its motion reverses):
    |mean T over [t_v, t_v + window] - mean T over [t_v - window, t_v]| for each vertex t_v >= after."""
    v = np.diff(ld)
    jumps = []
    for j in np.flatnonzero(np.sign(v[1:]) * np.sign(v[:-1]) < 0) + 1:
        tv = t[j]
        if tv < after or tv + window > t[-1]:
            continue
        before = T[(t >= tv - window) & (t < tv)]
        later = T[(t >= tv) & (t < tv + window)]
        jumps.append(abs(later.mean() - before.mean()))
    return jumps


def metrics(run: Run) -> dict:
    c = run.columns
    t = c["t"]
    late = t >= SETTLE_S
    err = np.stack([c[f"l_{i}"] - c[f"ld_{i}"] for i in (1, 2, 3)], axis=1)
    terr = np.stack([c[f"lt_{i}"] - c[f"ld_{i}"] for i in (1, 2, 3)], axis=1)
    tt = np.stack([c[f"Tt_{i}"] for i in (1, 2, 3)], axis=1)
    tm = np.stack([c[f"T_{i}"] for i in (1, 2, 3)], axis=1)
    u = np.stack([c[f"u_{i}"] for i in (1, 2, 3)], axis=1)
    jumps = [j for i in (1, 2, 3) for j in vertex_jumps(t, c[f"ld_{i}"], c[f"Tt_{i}"])]
    violated = (run.flags & (TENSION_LOW | LOAD_SUM | TORQUE)) != 0
    return {
        "mode": run.mode,
        "duration_s": float(t[-1] + (t[1] - t[0] if len(t) > 1 else 0.0)),
        "tracking_error_max_m": float(np.abs(err[late]).max()) if late.any() else None,
        "true_length_error_max_m": float(np.abs(terr[late]).max()) if late.any() else None,
        "joint_error_max_rad": float(np.abs(np.stack([c["theta1"] - c["theta1_d"], c["theta2"] - c["theta2_d"]], 1)[late]).max()) if late.any() else None,
        "tension_min_N": float(tt.min()),
        "tension_max_N": float(tt.max()),
        "tension_measured_min_N": float(tm.min()),
        "tension_measured_max_N": float(tm.max()),
        "tension_std_N": float(np.mean(np.std(tt[late] - run.preload, axis=0))) if late.any() else None,
        "vertex_jump_N": float(np.mean(jumps)) if jumps else None,
        "vertex_count": len(jumps),
        "aic_output_range_N": (float(np.max(u[late].max(0) - u[late].min(0)))
                               if run.mode != "pid" and late.any() else None),
        "constraint_violations": int(violated.any(axis=1).sum()),
        "realtime_factor": run.simulated_s / run.wall_s,
        "wall_time_s": run.wall_s,
    }


def write_csv(run: Run, path: pathlib.Path) -> None:
    names = list(run.columns)
    data = np.stack([run.columns[nm] for nm in names], axis=1)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in data:
            w.writerow([f"{row[0]:.3f}"] + [f"{v:.9g}" for v in row[1:]])


def plot(run: Run, path: pathlib.Path) -> None:
    """Panels in the style of Figs. 7-9: joints, cable lengths, length errors, tensions, AIC output."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = run.columns
    t = c["t"]
    panels = 5 if run.mode != "pid" else 4
    fig, ax = plt.subplots(panels, 1, figsize=(9, 2.6 * panels), sharex=True)
    for j in (1, 2):
        ax[0].plot(t, np.degrees(c[f"theta{j}_d"]), "--", color=f"C{j - 1}", label=f"theta{j} desired")
        ax[0].plot(t, np.degrees(c[f"theta{j}"]), color=f"C{j - 1}", alpha=0.7, label=f"theta{j}")
    ax[0].set_ylabel("joint [deg]")
    ax[0].set_title("(a) joint space trajectory, eq. (32)")
    for i in (1, 2, 3):
        ax[1].plot(t, c[f"ld_{i}"] * 1e3, label=f"cable {i}")
        ax[2].plot(t, (c[f"l_{i}"] - c[f"ld_{i}"]) * 1e3, label=f"cable {i} (encoder)")
        ax[2].plot(t, (c[f"lt_{i}"] - c[f"ld_{i}"]) * 1e3, ":", color=f"C{i - 1}", alpha=0.7)
        ax[3].plot(t, c[f"T_{i}"], label=f"cable {i}")
        if run.mode != "pid":
            ax[4].plot(t, c[f"u_{i}"], label=f"cable {i}")
    ax[1].set_ylabel("l_d [mm]")
    ax[1].set_title("(b) actuation space trajectory, eq. (33)")
    ax[2].set_ylabel("l - l_d [mm]")
    ax[2].set_ylim(-0.5, 0.5)
    ax[2].axhspan(-0.1, 0.1, color="g", alpha=0.08)
    ax[2].set_title("(c) length errors: encoder (solid), true between the discs (dotted); +-0.1 mm band")
    ax[3].set_ylabel("T [N]")
    ax[3].set_title("(d) measured cable tensions")
    if run.mode != "pid":
        ax[4].set_ylabel("u [N]")
        ax[4].set_title("(e) AIC outputs u, eq. (13)")
    ax[-1].set_xlabel("t [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right", fontsize=7, ncol=3)
    fig.suptitle(f"caic sim rig --mode {run.mode}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def parse_push(text: str):
    parts = [float(x) for x in text.split(",")]
    if len(parts) not in (2, 3, 4) or not all(math.isfinite(x) for x in parts):
        raise ValueError("--push: expected TX,TY[,START_S[,RAMP_S]] in N m and s")
    tx, ty = parts[:2]
    start = parts[2] if len(parts) > 2 else 10.0
    ramp = parts[3] if len(parts) > 3 else 2.0
    if start < 0 or ramp < 0:
        raise ValueError("--push: START_S and RAMP_S must be >= 0")
    return (tx, ty, start, ramp)


def main(args) -> int:
    try:
        setup = load(args.config or DEFAULT_RIG)
        push = parse_push(args.push) if args.push else None
    except (RigFileError, ValueError) as exc:
        print(f"caic sim rig: error: {exc}", file=sys.stderr)
        return 2
    out = pathlib.Path(args.out or f"out/rig-{args.mode}")
    out.mkdir(parents=True, exist_ok=True)
    print(f"rig: mode {args.mode}, {args.duration:g} s after {setup.plant.plant_pretension_s:g} s of "
          f"pretension, plant step {setup.plant.plant_step_s * 1e3:g} ms", file=sys.stderr)

    def progress(t, total):
        print(f"rig: {t:5.1f} / {total:g} s", file=sys.stderr)

    run = simulate(setup, args.mode, args.duration, push=push, progress=progress)
    m = metrics(run)
    m["config"] = str(args.config or DEFAULT_RIG)
    m["push"] = None if push is None else dict(zip(("tx_Nm", "ty_Nm", "start_s", "ramp_s"), push))
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    write_csv(run, out / "timeseries.csv")
    plot(run, out / f"rig-{args.mode}.png")
    show = ("tracking_error_max_m", "true_length_error_max_m", "tension_min_N", "tension_max_N",
            "tension_std_N", "vertex_jump_N", "aic_output_range_N", "constraint_violations",
            "realtime_factor")
    print("rig: " + ", ".join(f"{k} {m[k]:.4g}" if isinstance(m[k], float) else f"{k} {m[k]}"
                              for k in show), file=sys.stderr)
    print(f"rig: wrote {out}/timeseries.csv, metrics.json, rig-{args.mode}.png", file=sys.stderr)
    return 0
