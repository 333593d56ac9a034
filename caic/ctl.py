"""The whole controller (csrc/include/caic/caic_ctl.h): a thin class over caic_ctl, one C call per
cycle from the drives' raw feedback (encoder counts, tensions in N or ADC codes, sequence numbers,
drive states) to one command per drive in its profile's unit, the phase (pretension, calibration,
tracking, hold, stop) and the supervisor's state with their causes, and a telemetry record. The
phases, the trajectory of eq. (32), the pose fit and the supervisor are the C core's; this class
fills the config, holds the buffers and names things. Every experiment's run is this one call a
cycle (caic.experiments.section6.controller builds the config from a rig file)."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from caic._native import check, dptr, ffi, lib
from caic.errors import ConfigError
from caic.kin import CABLES_PER_SEGMENT, JOINTS_PER_SEGMENT
from caic.sup import CHECKS, STATES

PHASES = ("pretension", "calibrate", "track", "hold", "stop")
UNITS = ("duty", "torque", "velocity", "tension", "length", "tension_pre")
TRAJECTORIES = ("table", "wave", "straight")
FITS = ("seg", "full")
CAUSES = (None, "supervisor", "drive")
# the config's fields that name one of a C enum's values
LAWS = ("caic", "pid")
_NAMED = {"unit": UNITS[:5], "traj": TRAJECTORIES, "fit_method": FITS, "law": LAWS}


class Step(NamedTuple):
    """One cycle's commands and telemetry (arrays in cable or joint order)."""
    cmd: np.ndarray        # (m,) one command per drive, in `unit`'s terms
    unit: str              # one of UNITS
    phase: str             # the phase this cycle ran, one of PHASES
    cause: str | None      # why the phase is HOLD or STOP: "supervisor", "drive", or None
    cause_index: int       # the drive, for "drive"; else -1
    sup_state: str         # the supervisor's "RUN", "HOLD" or "STOP"
    sup_cause: str | None  # the check that moved the supervisor's state, if any
    cycle: int
    t_s: float             # the phase's time [s]: the trajectory's while tracking
    theta_d: np.ndarray    # (nj,) desired joint angles [rad]
    ld: np.ndarray         # (m,) desired lengths [m]
    l: np.ndarray          # (m,) measured lengths [m]  # noqa: E741
    T: np.ndarray          # (m,) measured tensions [N]
    sp: np.ndarray         # (m,) tension set-points [N]: pretension's, T_nom, HOLD's
    u: np.ndarray          # (m,) the law's outputs [N]
    T_ff: np.ndarray       # (m,) the static feedforward [N]
    w: np.ndarray          # (m, 4) the adaptive estimates
    theta: np.ndarray      # (nj,) the pose fitted to the lengths [rad]
    fit_r: np.ndarray      # (m,) the lengths' residual after the fit [m]
    flags: np.ndarray      # (m,) the coordinator's CAIC_COORD_* flags
    # (nj,) [N m] the statics residual the supervisor was given this cycle (statics_check; with one fit
    # step a cycle the last cycle's J(theta)'T - tau(theta)), or None where none was given
    statics_r: np.ndarray | None = None
    # the supervisor's first fault and the one that moved its state ({"check", "index", "cycle"}, or
    # None), and the checks latched
    sup_first: dict | None = None
    sup_fault: dict | None = None
    sup_latched: tuple = ()


def _fill(dst, values: dict, where: str) -> None:
    """Set the fields of the cffi struct dst from values (nested dicts for nested structs, sequences
    for arrays, names for the enums of _NAMED)."""
    for name, v in values.items():
        if name not in dir(dst):
            raise ConfigError(f"{where}{name}: not a field of caic_ctl_cfg")
        if name == "rule" and isinstance(v, dict):   # sup's rules: a dict, by check name
            unknown = sorted(set(v) - set(CHECKS))
            if unknown:
                raise ConfigError(f"{where}rule: {unknown[0]!r} is not one of {CHECKS}")
            for i, check_name in enumerate(CHECKS):
                if check_name in v:
                    reaction, debounce = v[check_name]
                    dst.rule[i].reaction = ("warn", "hold", "stop", "off").index(reaction)
                    dst.rule[i].debounce = int(debounce)
        elif isinstance(v, dict):
            _fill(getattr(dst, name), v, f"{where}{name}.")
        elif name == "seg":
            for i, (R, L, phi) in enumerate(v):
                dst.seg[i].R_m, dst.seg[i].L_m, dst.seg[i].phi_rad = float(R), float(L), float(phi)
        elif isinstance(v, str):
            if where or name not in _NAMED or v not in _NAMED[name]:
                raise ConfigError(f"{where}{name}: {v!r} is not one of {_NAMED.get(name, ())}")
            setattr(dst, name, _NAMED[name].index(v))
        elif np.ndim(v) > 0:
            arr = getattr(dst, name)
            vals = np.asarray(v, dtype=float).ravel()
            if len(vals) > len(arr):
                raise ConfigError(f"{where}{name}: at most {len(arr)} values, got {len(vals)}")
            for i, x in enumerate(vals):
                arr[i] = x
        else:
            setattr(dst, name, v)


def sup_record(get) -> tuple:
    """The supervisor's output (caic_sup_out's scalars, get(name) -> value) as Step names it:
    (sup_cause, sup_first, sup_fault, sup_latched); one reading for the controller here and on a
    target (caic.pil)."""
    cause = CHECKS[get("cause_check")] if get("cause_check") >= 0 else None
    first = None if get("first_check") < 0 else {"check": CHECKS[get("first_check")],
                                                 "index": int(get("first_index")), "cycle": int(get("first_cycle"))}
    fault = None if cause is None else {"check": cause, "index": int(get("cause_index")),
                                        "cycle": int(get("cause_cycle"))}
    return cause, first, fault, tuple(c for i, c in enumerate(CHECKS) if int(get("latched")) >> i & 1)


class Controller:
    """caic_ctl from its config's fields (caic_ctl.h's names): n_seg; seg, a (R_m, L_m, phi_rad)
    per segment; coord, sup and statics as dicts of their fields (sup's "rule": {check: (reaction,
    debounce)}); per-cable sequences (preload_N, m_per_count, ...); unit, traj and fit_method by
    name; statics_check=1 gives the supervisor its statics residual from the statics model (leave it
    0 for a rig without one and for a run that pushes the mechanism, as section6.controller does).
    blackbox_rows: the supervisor's black box."""

    def __init__(self, blackbox_rows: int = 0, **fields):
        self._cfg = ffi.new("caic_ctl_cfg *")
        _fill(self._cfg, fields, "")
        self.m, self.n_joints = CABLES_PER_SEGMENT * int(self._cfg.n_seg), JOINTS_PER_SEGMENT * int(self._cfg.n_seg)
        self._s = ffi.new("caic_ctl *")
        rows = int(blackbox_rows)
        self._bb = np.zeros(max(1, rows * int(lib.caic_sup_row_len(self.m))))
        check(lib.caic_ctl_init(self._s, self._cfg, dptr(self._bb) if rows else ffi.NULL, rows))
        self._in = ffi.new("caic_ctl_in *")
        self._out = ffi.new("caic_ctl_out *")
        self._counts = np.zeros(self.m, dtype=np.int32)
        self._codes = np.zeros(self.m, dtype=np.int32)
        self._ok = np.ones(self.m, dtype=np.uint8)
        self._T = np.zeros(self.m)
        self._th = np.zeros(self.n_joints)
        self._thd = np.zeros(self.n_joints)
        self._in.counts = ffi.from_buffer("int32_t[]", self._counts)
        self._in.T_N = dptr(self._T)
        self._in.T_code = ffi.from_buffer("int32_t[]", self._codes)
        self._in.theta_d, self._in.theta_d_dot = dptr(self._th), dptr(self._thd)
        self._ok_ptr = ffi.from_buffer("uint8_t[]", self._ok)
        self.blackbox_rows = rows
        self._row = int(lib.caic_sup_row_len(self.m))
        # the output's arrays as views into caic_ctl_out, made once: a cycle copies them out
        o, m, nj = self._out, self.m, self.n_joints

        def view(field, n, dtype=np.float64):
            return np.frombuffer(ffi.buffer(field), dtype=dtype)[:n]
        self._views = tuple(view(getattr(o, f), n) for f, n in (
            ("cmd", m), ("theta_d", nj), ("ld_m", m), ("l_m", m), ("T_N", m), ("sp_N", m), ("u_N", m),
            ("T_ff_N", m)))
        self._w = view(o.w, 4 * m).reshape(m, 4)
        self._theta, self._fit_r = view(o.theta, nj), view(o.fit_r, m)
        self._flags = view(o.flags, m, np.uint16)
        self._statics_r = view(o.statics_r, nj)

    def step(self, counts, tension_N=None, codes=None, drive_ok=None, seq=None,
             theta_d=None, theta_d_dot=None) -> Step:
        """One cycle: counts (m,) [count]; tension_N (m,) [N] or, with tension_codes, codes (m,);
        drive_ok (m,) truthy where a drive is operational (None: not checked); seq the feedback's
        sequence number (None: none); theta_d, theta_d_dot (nj,) for the "table" trajectory."""
        self._counts[...] = counts
        if tension_N is not None:
            self._T[...] = tension_N
        if codes is not None:
            self._codes[...] = codes
        self._in.drive_ok = ffi.NULL
        if drive_ok is not None:
            self._ok[...] = np.asarray(drive_ok, dtype=bool)
            self._in.drive_ok = self._ok_ptr
        self._in.has_seq = 0 if seq is None else 1
        self._in.seq = 0 if seq is None else int(seq) & 0xFFFFFFFF
        if theta_d is not None:
            self._th[...] = theta_d
        if theta_d_dot is not None:
            self._thd[...] = theta_d_dot
        check(lib.caic_ctl_step(self._s, self._in, self._out),
              {"tension_N": self._T, "theta_d": self._th, "theta_d_dot": self._thd})
        return self._record()

    def _record(self) -> Step:
        o = self._out
        cmd, theta_d, ld, l, T, sp, u, T_ff = (v.copy() for v in self._views)
        sup = o.sup
        sup_cause, first, fault, latched = sup_record(lambda name: getattr(sup, name))
        return Step(cmd, UNITS[o.unit], PHASES[o.phase], CAUSES[o.cause], int(o.cause_index),
                    STATES[sup.state], sup_cause, int(o.cycle), float(o.t_s), theta_d,
                    ld, l, T, sp, u, T_ff, self._w.copy(), self._theta.copy(), self._fit_r.copy(),
                    self._flags.copy(), self._statics_r.copy() if o.has_statics_r else None, first, fault, latched)

    def blackbox(self) -> np.ndarray:
        """The supervisor's last cycles, oldest first: (rows, 3 + 8m) as caic.sup.Supervisor.blackbox."""
        first, count = ffi.new("size_t *"), ffi.new("size_t *")
        check(lib.caic_ctl_blackbox(self._s, first, count))
        bb = self._bb[:max(self.blackbox_rows, 1) * self._row].reshape(-1, self._row)
        order = (np.arange(count[0]) + first[0]) % max(self.blackbox_rows, 1)
        return bb[order].copy()

    def blackbox_columns(self) -> list:
        m = self.m
        return (["cycle", "state", "active"] + [f"T_{i + 1}" for i in range(m)] + [f"l_{i + 1}" for i in range(m)]
                + [f"cmd_{i + 1}" for i in range(m)] + [f"w{k + 1}_{i + 1}" for i in range(m) for k in range(4)]
                + [f"flags_{i + 1}" for i in range(m)])
