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
from dataclasses import dataclass, replace

import numpy as np

import firmware_sim
from caic import CAIC, AICParams, Chain, ForcePID, PIDParams, Segment
from caic.coord import LOAD_SUM, TENSION_LOW, TORQUE
from firmware_sim.config import RigFileError, load_toml, nonneg, positive, table
from caic.drivers import Feedback, Link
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


@dataclass(frozen=True)
class ModelError:
    """How the controller's kinematic model differs from the plant's true geometry (SI units).
    The plant always uses the true geometry; the controller plans with this one."""

    R_rel: float = 0.0              # model disc radius = true * (1 + R_rel)
    L_rel: float = 0.0              # model half-hinge length = true * (1 + L_rel)
    phi_rad: float = 0.0            # added to the model's cable offset angle
    attach_m: tuple = (0.0, 0.0, 0.0)  # added to the model's length of each cable (attachment point)

    UNITS = {"%": 0.01, "deg": math.pi / 180, "rad": 1.0, "mm": 1e-3, "um": 1e-6, "m": 1.0, "": 1.0}

    @classmethod
    def parse(cls, text: str) -> "ModelError":
        """'R=+3%,L=-3%,phi=+2deg,a1=0.05mm' (R, L relative; phi an angle; a1..a3 lengths)."""
        values = {"R": 0.0, "L": 0.0, "phi": 0.0, "a1": 0.0, "a2": 0.0, "a3": 0.0}
        allowed = {"R": ("%", ""), "L": ("%", ""), "phi": ("deg", "rad"),
                   "a1": ("mm", "um", "m"), "a2": ("mm", "um", "m"), "a3": ("mm", "um", "m")}
        for item in filter(None, (x.strip() for x in text.split(","))):
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep or key not in values:
                raise ValueError(f"--model-error: {item!r}: expected R=, L=, phi=, a1=, a2= or a3=")
            raw = raw.strip()
            unit = next((u for u in sorted(allowed[key], key=len, reverse=True) if u and raw.endswith(u)), "")
            if unit == "" and "" not in allowed[key]:
                raise ValueError(f"--model-error: {key} needs a unit ({' or '.join(allowed[key])}), got {raw!r}")
            try:
                number = float(raw[:len(raw) - len(unit)] if unit else raw)
            except ValueError:
                raise ValueError(f"--model-error: {key}: not a number: {raw!r}") from None
            if not math.isfinite(number):
                raise ValueError(f"--model-error: {key}: must be finite")
            values[key] = number * cls.UNITS[unit]
        return cls(values["R"], values["L"], values["phi"], (values["a1"], values["a2"], values["a3"]))

    @classmethod
    def from_table(cls, t: dict) -> "ModelError":
        return cls(t["disc_radius_rel"], t["half_hinge_rel"], t["cable_offset_rad"],
                   tuple(t["attachment_offset_m"]))

    def scaled(self, k: float) -> "ModelError":
        return ModelError(self.R_rel * k, self.L_rel * k, self.phi_rad * k,
                          tuple(a * k for a in self.attach_m))

    @property
    def zero(self) -> bool:
        return self == ModelError()

    def describe(self) -> str:
        return (f"R {self.R_rel * 100:+.2f}%, L {self.L_rel * 100:+.2f}%, phi "
                f"{math.degrees(self.phi_rad):+.2f} deg, attachment "
                + ", ".join(f"{a * 1e3:+.3f}" for a in self.attach_m) + " mm")


MODEL_ERROR_SCHEMA = {"disc_radius_rel": (float, None), "half_hinge_rel": (float, None),
                      "cable_offset_rad": (float, None),
                      "attachment_offset_m": (list, lambda v: None if len(v) == 3 else "needs 3 values")}
CAIC_SCHEMA = {"Kbar": (float, positive), "Dbar": (float, positive)}


@dataclass
class Setup:
    plant: RigParams
    trajectory: dict
    monitor: dict
    pretension: dict
    pid: dict
    presets: dict
    model_error: ModelError = ModelError()
    impedance: dict | None = None   # the [caic] table: Kbar, Dbar for both CAIC modes

    def true_chain(self) -> Chain:
        p = self.plant
        return Chain([Segment(R=p.mechanism_disc_radius_m, L=p.mechanism_half_hinge_m,
                              phi=p.mechanism_cable_offset_rad)])

    def model_chain(self, err: ModelError) -> Chain:
        p = self.plant
        return Chain([Segment(R=p.mechanism_disc_radius_m * (1 + err.R_rel),
                              L=p.mechanism_half_hinge_m * (1 + err.L_rel),
                              phi=p.mechanism_cable_offset_rad + err.phi_rad)])


@dataclass(frozen=True)
class Scenario:
    """What one run does, beyond the rig: the controller, the model error, the calibration, a
    push, the impedance, and whether the trajectory moves (hold=True keeps the straight pose)."""

    mode: str
    duration: float = 50.0
    model_error: ModelError | None = None   # None: the rig file's [model_error]
    calibrate: bool = True                   # zero the encoders at the straight pose
    push: tuple | None = None                # (tx, ty, start_s, ramp_s)
    kbar: float | None = None
    dbar: float | None = None
    hold: bool = False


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
        presets={m: table(doc, f"controller.{m}", PRESET_SCHEMA, src) for m in ("position", "tension")},
        model_error=(ModelError.from_table(table(doc, "model_error", MODEL_ERROR_SCHEMA, src))
                     if "model_error" in doc else ModelError()),
        impedance=table(doc, "caic", CAIC_SCHEMA, src) if "caic" in doc else None)


def trajectory(tr: dict, t: float, hold: bool = False):
    """eq. (32): joint angles and rates at t (all zero with hold)."""
    w1, w2 = 2 * math.pi / tr["period_s"], 4 * math.pi / tr["period_s"]
    a1, a2 = (0.0, 0.0) if hold else (tr["amplitude1_rad"], tr["amplitude2_rad"])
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
    scenario: Scenario
    columns: dict      # name -> (N,) array, the timeseries.csv columns
    flags: np.ndarray  # (N, 3) monitor flags
    wall_s: float
    simulated_s: float
    preload: float

    @property
    def mode(self) -> str:
        return self.scenario.mode


def antagonistic(chain: Chain, theta: np.ndarray, tension: np.ndarray) -> np.ndarray:
    """Per sample, the part of the tension vector in the null space of J^T at the pose theta: the
    tension that produces no joint torque [N]. With three cables on two joints the null space is a
    line, n = J[:, 0] x J[:, 1] normalised and oriented so that all cables pulling is positive."""
    out = np.empty(len(theta))
    for k in range(len(theta)):
        J = chain.jacobian(theta[k])
        n = np.cross(J[:, 0], J[:, 1])
        n /= np.linalg.norm(n)
        if n.sum() < 0:
            n = -n
        out[k] = n @ tension[k]
    return out


def controller(setup: Setup, sc: Scenario, dt: float):
    """The controller of the scenario's mode, with the impedance overrides applied."""
    p = setup.plant
    if sc.mode == "pid":
        return LengthPID(setup.pid, dt)
    pr = dict(setup.presets[sc.mode])
    if setup.impedance:
        pr.update(setup.impedance)
    if sc.kbar is not None:
        pr["Kbar"] = sc.kbar
    if sc.dbar is not None:
        pr["Dbar"] = sc.dbar
    return CAIC(AICParams(k=pr["k"], Kbar=pr["Kbar"], Dbar=pr["Dbar"], gamma1=pr["gamma1"],
                          gamma2=pr["gamma2"]), force_pid_params(pr, dt), n=3, dt=dt,
                preload=p.plant_preload_N, w0=pr["w0"], tau_v=setup.monitor["rate_filter_s"],
                tension_min=setup.monitor["tension_min_N"], load_sum_max=setup.monitor["load_sum_max_N"],
                torque_arm=p.mechanism_disc_radius_m, torque_tol=setup.monitor["torque_tol_Nm"])


class DirectLink(Link):
    """The plant in this process, read and driven as a board would be: the Link that `caic sim
    rig` uses. Like the emulated CAN boards, it holds the calibration support for the rig's
    pretension time."""

    def __init__(self, rig: Rig):
        self.rig, self.n = rig, 3
        self.m_per_count = rig.p.encoder_m_per_count
        self._N_per_code = rig.p.tension_N_per_code
        self._states = ("OPERATION ENABLED",) * 3
        self._supported = True

    def open(self) -> None:
        pass

    def read(self, timeout: float) -> Feedback:
        counts, codes = self.rig.read()
        return Feedback(counts, codes * self._N_per_code, self._states)

    def write(self, cmd) -> None:
        if self._supported and self.rig.time >= self.rig.p.plant_pretension_s:
            self.rig.support(False)
            self._supported = False
        self.rig.advance(cmd)

    def close(self) -> None:
        pass


def simulate(setup: Setup, sc: Scenario, progress=None) -> Run:
    """One experiment on the plant in this process (see the module docstring and Scenario)."""
    rig = Rig(setup.plant)
    return experiment(setup, sc, DirectLink(rig), rig, progress)


def experiment(setup: Setup, sc: Scenario, link: Link, rig: Rig | None = None, progress=None,
               pace=None) -> Run:
    """One experiment through `link` (opened by the caller). `rig`, when the plant is in this
    process, supplies what no sensor sees (true angles, lengths, tensions; NaN otherwise).
    `pace(k)` is called at the start of each control cycle (the wall-clock runtime sleeps there);
    the feedback deadline is one period."""
    if sc.mode not in MODES:
        raise ValueError(f"mode: must be one of {', '.join(MODES)}, got {sc.mode!r}")
    if not (math.isfinite(sc.duration) and sc.duration > 0):
        raise ValueError(f"duration: must be > 0 s, got {sc.duration}")
    p = setup.plant
    dt = p.plant_control_period_s
    err = setup.model_error if sc.model_error is None else sc.model_error
    chain = setup.model_chain(err)
    offsets = np.asarray(err.attach_m, dtype=float)
    preload = p.plant_preload_N
    # the pid mode has no coordinator: it gets the same eq. (36) monitor from a CAIC's C code
    mon = CAIC(AICParams(), PIDParams(), n=3, dt=dt, preload=preload,
               tension_min=setup.monitor["tension_min_N"], load_sum_max=setup.monitor["load_sum_max_N"],
               torque_arm=p.mechanism_disc_radius_m, torque_tol=setup.monitor["torque_tol_Nm"]) \
        if sc.mode == "pid" else None
    t_wall = time.perf_counter()
    timeout = max(dt, 0.5) if pace is None else dt

    # calibration steps 1-3: the support holds the straight pose while a tension loop brings the
    # cables to their preload; the encoders are zeroed; the support comes out
    pre = ForcePID(PIDParams(kp=setup.pretension["kp_duty_per_N"], ki=setup.pretension["ki_duty_per_Ns"],
                             out_min=-1.0, out_max=1.0), n=3, dt=dt)
    n_pre = int(round(p.plant_pretension_s / dt))
    for k in range(n_pre):
        if pace is not None:
            pace(k)
        link.write(pre.step(preload, link.read(timeout).tension_N))
    counts0 = link.read(timeout).counts
    if sc.calibrate:
        # zeroed where the controller's model says the lengths are (equal, at the straight pose)
        l_cal = chain.cable_lengths(np.zeros(2)) + offsets
    else:
        # no calibration: the encoder zero is the rig's nominal (true) length, the model never
        # meets the rig at a common pose
        l_cal = setup.true_chain().cable_lengths(np.zeros(2))
    ctl = controller(setup, sc, dt)
    m_per_count = link.m_per_count
    nan3 = np.full(3, np.nan)

    n = int(round(sc.duration / dt))
    rec = {key: np.zeros((n, width)) for key, width in
           (("t", 1), ("theta_d", 2), ("theta", 2), ("ld", 3), ("l", 3), ("lt", 3), ("T", 3), ("u", 3),
            ("cmd", 3), ("Tt", 3))}
    flags = np.zeros((n, 3), dtype=np.uint16)
    report = max(1, int(round(5.0 / dt)))
    u = np.zeros(3)
    r_t, r_th, r_lt, r_Tt, r_thd = rec["t"], rec["theta"], rec["lt"], rec["Tt"], rec["theta_d"]
    r_ld, r_l, r_T, r_u, r_cmd = rec["ld"], rec["l"], rec["T"], rec["u"], rec["cmd"]
    for k in range(n):
        if pace is not None:
            pace(n_pre + k)
        t = k * dt
        th_d, thd_d = trajectory(setup.trajectory, t, sc.hold)
        ld, ld_dot = chain.lengths_and_rates(th_d, thd_d)
        ld += offsets
        if sc.push is not None and rig is not None:
            tx, ty, start, ramp = sc.push
            f = 0.0 if t < start else min(1.0, (t - start) / ramp) if ramp > 0 else 1.0
            rig.push((f * tx, f * ty))
        fb = link.read(timeout)                                     # read
        l = l_cal - (fb.counts - counts0) * m_per_count
        T = fb.tension_N
        if sc.mode == "pid":                                        # estimate, law, force loop
            cmd = ctl.step(l, ld)
            flags[k] = mon.monitor(T, cmd)
        else:
            out = ctl.step(l, T, ld, ld_dot)
            cmd, u = out.cmd, out.u
            flags[k] = out.flags
        r_t[k] = t                                                  # what no sensor sees, before
        if rig is not None:                                         # the plant moves on
            r_th[k], r_lt[k], r_Tt[k] = rig.joint_angles(), rig.cable_lengths(), rig.tension()
        else:
            r_th[k], r_lt[k], r_Tt[k] = nan3[:2], nan3, T
        link.write(cmd)                                             # write
        r_thd[k], r_ld[k], r_l[k], r_T[k], r_u[k], r_cmd[k] = th_d, ld, l, T, u, cmd
        if progress and k % report == 0:
            progress(t, sc.duration)
    wall = time.perf_counter() - t_wall
    columns = {"t": rec["t"][:, 0], "theta1_d": rec["theta_d"][:, 0], "theta2_d": rec["theta_d"][:, 1],
               "theta1": rec["theta"][:, 0], "theta2": rec["theta"][:, 1]}
    for i in range(3):
        for key in ("ld", "l", "lt", "T", "u", "cmd"):
            columns[f"{key}_{i + 1}"] = rec[key][:, i]
    for i in range(3):
        columns[f"Tt_{i + 1}"] = rec["Tt"][:, i]
    columns["antag"] = (antagonistic(setup.true_chain(), rec["theta"], rec["Tt"]) if rig is not None
                        else np.full(n, np.nan))
    return Run(sc, columns, flags, wall, p.plant_pretension_s + sc.duration, preload)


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
        "load_sum_max_N": float((tt - run.preload).sum(axis=1).max()),
        "tension_per_cable_N": [{"min": float(tt[:, i].min()), "max": float(tt[:, i].max())}
                                for i in range(3)],
        "antagonistic_force_N": ({"mean": float(c["antag"][late].mean()),
                                  "min": float(c["antag"][late].min()),
                                  "max": float(c["antag"][late].max()),
                                  "range": float(np.ptp(c["antag"][late]))} if late.any() else None),
        "scenario": {"model_error": None if run.scenario.model_error is None
                     else run.scenario.model_error.describe(),
                     "calibrated": run.scenario.calibrate, "hold": run.scenario.hold,
                     "kbar": run.scenario.kbar, "dbar": run.scenario.dbar,
                     "push": None if run.scenario.push is None
                     else dict(zip(("tx_Nm", "ty_Nm", "start_s", "ramp_s"), run.scenario.push))},
        "realtime_factor": run.simulated_s / run.wall_s,
        "wall_time_s": run.wall_s,
    }


def model_error_share(run: Run, baseline: Run) -> float:
    """What the model error causes: max |antag - antag of the same run without it| over t >= 5 s,
    sample by sample (the two runs share the time base and the sensor noise seed)."""
    late = run.columns["t"] >= SETTLE_S
    return float(np.abs(run.columns["antag"] - baseline.columns["antag"])[late].max())


def push_response(pushed: Run, reference: Run, window: float = 1.0) -> dict:
    """The push measured against the same run without it, over the last `window` s (the held
    part): joint deflection, effective stiffness along the applied joint torque, tension change."""
    tx, ty, _, _ = pushed.scenario.push
    q = np.array([-ty, tx])  # generalized torque on (theta1 about -y, theta2 about x)
    c, r = pushed.columns, reference.columns
    last = c["t"] >= c["t"][-1] - window
    dtheta = np.array([np.mean((c[f"theta{j}"] - r[f"theta{j}"])[last]) for j in (1, 2)])
    dT = [float(np.mean((c[f"Tt_{i}"] - r[f"Tt_{i}"])[last])) for i in (1, 2, 3)]
    along = float(q @ dtheta)
    return {"joint_torque_Nm": q.tolist(), "deflection_rad": dtheta.tolist(),
            "stiffness_Nm_per_rad": float(q @ q / along) if along != 0 else None,
            "tension_change_N": dT}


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


def plot_compare(runs: dict, path: pathlib.Path, title: str) -> None:
    """Runs side by side (name -> Run): antagonistic force, tensions, joint errors."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    styles = ["-", "--", ":", "-."]
    for k, (name, run) in enumerate(runs.items()):
        c = run.columns
        ax[0].plot(c["t"], c["antag"], styles[k % 4], color="k", label=name)
        for i in (1, 2, 3):
            ax[1].plot(c["t"], c[f"Tt_{i}"], styles[k % 4], color=f"C{i - 1}",
                       label=f"cable {i}, {name}")
        for j in (1, 2):
            ax[2].plot(c["t"], np.degrees(c[f"theta{j}"] - c[f"theta{j}_d"]), styles[k % 4],
                       color=f"C{j + 2}", label=f"theta{j}, {name}")
    ax[0].set_ylabel("N")
    ax[0].set_title("antagonistic force: tension in the null space of J^T at the true pose")
    ax[1].set_ylabel("T [N]")
    ax[1].set_title("true cable tensions")
    ax[2].set_ylabel("deg")
    ax[2].set_title("joint error, true against desired")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right", fontsize=7, ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def summary(m: dict, keys) -> str:
    """'key value, ...' for the metrics present (floats to 4 digits, None as None)."""
    return ", ".join(f"{k} {m[k]:.4g}" if isinstance(m[k], float) else f"{k} {m[k]}"
                     for k in keys if k in m)


def scenario_from_args(args) -> Scenario:
    return Scenario(mode=args.mode, duration=args.duration,
                    model_error=ModelError.parse(args.model_error) if args.model_error else None,
                    calibrate=not args.no_calibration,
                    push=parse_push(args.push) if args.push else None,
                    kbar=args.kbar, dbar=args.dbar, hold=args.hold)


def main(args) -> int:
    try:
        setup = load(args.config or DEFAULT_RIG)
        sc = scenario_from_args(args)
    except (RigFileError, ValueError) as exc:
        print(f"caic sim rig: error: {exc}", file=sys.stderr)
        return 2
    out = pathlib.Path(args.out or f"out/rig-{args.mode}")
    out.mkdir(parents=True, exist_ok=True)
    err = setup.model_error if sc.model_error is None else sc.model_error
    print(f"rig: mode {sc.mode}, {sc.duration:g} s after {setup.plant.plant_pretension_s:g} s of "
          f"pretension, plant step {setup.plant.plant_step_s * 1e3:g} ms; model error: "
          f"{err.describe()}; {'calibrated' if sc.calibrate else 'no straight-pose calibration'}",
          file=sys.stderr)

    def progress(t, total):
        print(f"rig: {t:5.1f} / {total:g} s", file=sys.stderr)

    run = simulate(setup, sc, progress=progress)
    m = metrics(run)
    m["config"] = str(args.config or DEFAULT_RIG)
    m["scenario"]["model_error"] = err.describe()
    extra = {}
    if args.baseline:
        print("rig: the same run without model error ...", file=sys.stderr)
        base = simulate(setup, replace(sc, model_error=ModelError(), calibrate=True))
        m["model_error_share_N"] = model_error_share(run, base)
        m["baseline"] = metrics(base)
        base_dir = out / "baseline"
        base_dir.mkdir(exist_ok=True)
        write_csv(base, base_dir / "timeseries.csv")
        extra["without model error"] = base
    if sc.push is not None:
        print("rig: the same run without the push, for the push's effect ...", file=sys.stderr)
        ref = simulate(setup, replace(sc, push=None))
        m["push_response"] = push_response(run, ref)
        extra.setdefault("without the push", ref)
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    write_csv(run, out / "timeseries.csv")
    plot(run, out / f"rig-{args.mode}.png")
    if extra:
        plot_compare({"this run": run, **extra}, out / "compare.png",
                     f"caic sim rig --mode {sc.mode}: {err.describe()}")
    show = ("tracking_error_max_m", "true_length_error_max_m", "joint_error_max_rad", "tension_min_N",
            "tension_max_N", "tension_std_N", "vertex_jump_N", "aic_output_range_N",
            "constraint_violations", "model_error_share_N", "realtime_factor")
    print("rig: " + summary(m, show), file=sys.stderr)
    a = m["antagonistic_force_N"]
    if a:
        print(f"rig: antagonistic force mean {a['mean']:.1f} N, range {a['min']:.1f} .. {a['max']:.1f} N",
              file=sys.stderr)
    if "push_response" in m:
        pr = m["push_response"]
        print(f"rig: push: stiffness {pr['stiffness_Nm_per_rad']:.3g} N m/rad, deflection "
              f"{pr['deflection_rad']}, tension change {[round(x, 1) for x in pr['tension_change_N']]} N",
              file=sys.stderr)
    print(f"rig: wrote {out}/timeseries.csv, metrics.json, rig-{args.mode}.png"
          + (", compare.png" if extra else ""), file=sys.stderr)
    return 0
