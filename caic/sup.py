"""The supervisor (csrc/include/caic/caic_sup.h): a thin class over caic_sup, one C call per cycle
after the coordinator. Checks, reactions, the RUN -> HOLD -> STOP state machine with sticky faults
and the black box are the C core's; this class holds the buffers and names things."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from caic._native import check, dptr, ffi, lib
from caic.errors import ConfigError

# the checks, in the C core's order (the bit of each in `active` and `latched`)
CHECKS = ("sensor_nonfinite", "tension_range", "tension_step", "length_step", "stuck", "stale",
          "slack", "over_tension", "joint_range", "load_sum", "estimates", "cmd_sat", "ctrl_nonfinite",
          "following", "length_fit", "statics")
REACTIONS = ("warn", "hold", "stop", "off")
STATES = ("RUN", "HOLD", "STOP")
BOUNDS = ("tension_noise_N", "tension_range_N", "tension_step_N", "length_step_m", "stuck_band_N",
          "stuck_cmd", "slack_N", "joint_max_rad", "w_max", "hold_ramp_s", "following_max", "length_fit_m",
          "statics_max_Nm", "statics_filter_s", "stuck_length_m", "stall_cmd", "stall_length_m", "stall_speed_m_s")
# bounds a caller may leave out: 0 turns their part of a check off (STUCK by the nut's travel, FOLLOWING
# by a drive whose motion does not explain its command; stall_cmd > 0 needs stall_speed_m_s > 0)
OPTIONAL_BOUNDS = {"stuck_length_m": 0.0, "stall_cmd": 0.0, "stall_length_m": 0.0, "stall_speed_m_s": 0.0}


# what each check does unless the rig file's [supervisor.rules] says otherwise: (reaction, debounce
# cycles); the reasons in README, "The supervisor"
DEFAULT_RULES = {
    "sensor_nonfinite": ("stop", 1), "tension_range": ("stop", 3), "tension_step": ("hold", 1),
    "length_step": ("stop", 1), "stuck": ("stop", 100), "stale": ("warn", 3), "slack": ("hold", 20),
    "over_tension": ("stop", 2), "joint_range": ("stop", 3), "load_sum": ("warn", 10),
    "estimates": ("hold", 1), "cmd_sat": ("warn", 100), "ctrl_nonfinite": ("stop", 1),
    "following": ("stop", 50), "length_fit": ("stop", 20), "statics": ("stop", 20)}


class SupervisorStop(Exception):
    """The supervisor's STOP: the run ends there (commands zero, drives quick-stopped)."""

    def __init__(self, message: str, fault: dict):
        super().__init__(message)
        self.fault = fault


class SupervisorOutput(NamedTuple):
    state: str            # "RUN", "HOLD" or "STOP"
    active: tuple         # the checks that fired this cycle
    latched: tuple        # the checks that fired since the last reset (sticky)
    first: dict | None    # the first fault: {"check", "index", "cycle"}
    cause: dict | None    # the first fault that moved the state (to HOLD or STOP), the same keys
    hold_T: np.ndarray    # (m,) HOLD's tension set-points [N] (the preloads' ramp); NaN outside HOLD


class Supervisor:
    """m actuators, n_joints joints of the pose estimate, period dt [s]. rules {check: (reaction,
    debounce cycles)} for every check in CHECKS; bounds {name: value} for BOUNDS; tension_max_N a
    number or (m,); a black box of blackbox_rows cycles."""

    def __init__(self, m: int, n_joints: int, dt: float, preload, rules: dict, bounds: dict,
                 tension_max_N, blackbox_rows: int = 500):
        self.m, self.n_joints = int(m), int(n_joints)
        self._cfg = self._config(rules, bounds, tension_max_N, dt)
        self.rules = dict(rules)
        pre = np.broadcast_to(np.asarray(preload, dtype=float), (self.m,)).copy()
        self._row = int(lib.caic_sup_row_len(self.m))
        self.blackbox_rows = int(blackbox_rows)
        self._bb = np.zeros((max(self.blackbox_rows, 1), self._row))
        self._s = ffi.new("caic_sup *")
        check(lib.caic_sup_init(self._s, self._cfg, self.m, self.n_joints, dptr(pre),
                                dptr(self._bb) if self.blackbox_rows else ffi.NULL, self.blackbox_rows))
        self._hold = np.full(self.m, np.nan)
        self._out = ffi.new("caic_sup_out *")
        self._out.hold_T_N = dptr(self._hold)
        self._in = ffi.new("caic_sup_in *")
        self._keep = ()

    def _config(self, rules: dict, bounds: dict, tension_max_N, dt: float):
        unknown = set(rules) - set(CHECKS)
        if unknown:
            raise ConfigError(f"supervisor rules: unknown check {sorted(unknown)[0]!r} (one of {', '.join(CHECKS)})")
        missing = [c for c in CHECKS if c not in rules]
        if missing:
            raise ConfigError(f"supervisor rules: no rule for {', '.join(missing)}")
        cfg = ffi.new("caic_sup_cfg *")
        for i, name in enumerate(CHECKS):
            reaction, debounce = rules[name]
            if reaction not in REACTIONS:
                raise ConfigError(f"supervisor rules: {name}: reaction one of {', '.join(REACTIONS)}, got {reaction!r}")
            if isinstance(debounce, bool) or not isinstance(debounce, (int, np.integer)) or not 0 <= debounce <= 65535:
                raise ConfigError(f"supervisor rules: {name}: debounce 0..65535 cycles, got {debounce!r}")
            cfg.rule[i].reaction = REACTIONS.index(reaction)
            cfg.rule[i].debounce = int(debounce)
        bounds = dict(OPTIONAL_BOUNDS, **bounds)
        for name in BOUNDS:
            if name not in bounds:
                raise ConfigError(f"supervisor: {name}: missing")
            setattr(cfg, name, float(bounds[name]))
        cfg.dt_s = float(dt)
        tmax = np.broadcast_to(np.asarray(tension_max_N, dtype=float), (self.m,))
        for i, v in enumerate(tmax):
            cfg.T_max_N[i] = float(v)
        return cfg

    def configure(self, rules: dict, bounds: dict, tension_max_N, dt: float) -> None:
        """A new config, validated whole, taken at the next cycle; ConfigError (the running one
        kept) when refused."""
        cfg = self._config(rules, bounds, tension_max_N, dt)
        check(lib.caic_sup_configure(self._s, cfg))
        self._cfg, self.rules = cfg, dict(rules)

    def _inputs(self, T, l, cmd=None, w=None, theta=None, flags=None, seq=None, following=None,  # noqa: E741
                fit=None, statics=None):
        arrs = [np.ascontiguousarray(T, dtype=float), np.ascontiguousarray(l, dtype=float)]
        cin = self._in
        cin.T_N, cin.l_m = dptr(arrs[0]), dptr(arrs[1])
        for name, v, n in (("cmd", cmd, self.m), ("w", w, 4 * self.m), ("theta_rad", theta, self.n_joints),
                           ("following_e", following, self.m), ("fit_r", fit, self.m),
                           ("statics_r", statics, self.n_joints)):
            if v is None:
                setattr(cin, name, ffi.NULL)
            else:
                a = np.ascontiguousarray(v, dtype=float).ravel()
                if a.shape != (n,):
                    raise ValueError(f"{name}: expected {n} values, got {a.shape}")
                arrs.append(a)
                setattr(cin, name, dptr(a))
        if flags is None:
            cin.flags = ffi.NULL
        else:
            f = np.ascontiguousarray(flags, dtype=np.uint16)
            arrs.append(f)
            cin.flags = ffi.from_buffer("uint16_t[]", f)
        cin.has_seq = 0 if seq is None else 1
        cin.seq = 0 if seq is None else int(seq) & 0xFFFFFFFF
        self._keep = arrs   # alive for the call
        return cin

    def step(self, T, l, cmd=None, w=None, theta=None, flags=None, seq=None,  # noqa: E741
             following=None, fit=None, statics=None) -> SupervisorOutput:
        """One cycle: tensions T [N] and lengths l [m] (measured), commands, estimates (m, 4),
        the pose estimate, the coordinator's flags, the feedback's sequence number, and the inner
        loop's following errors (m,) in the unit of following_max and the lengths' residuals after
        the pose fit (m,) [m] and the statics residuals (n_joints,) [N m] (None: not checked)."""
        cin = self._inputs(T, l, cmd, w, theta, flags, seq, following, fit, statics)
        check(lib.caic_sup_step(self._s, cin, self._out))
        o = self._out
        bits = lambda mask: tuple(c for i, c in enumerate(CHECKS) if mask >> i & 1)  # noqa: E731
        first = None if o.first_check < 0 else {"check": CHECKS[o.first_check], "index": int(o.first_index),
                                                "cycle": int(o.first_cycle)}
        cause = None if o.cause_check < 0 else {"check": CHECKS[o.cause_check], "index": int(o.cause_index),
                                                "cycle": int(o.cause_cycle)}
        state = STATES[o.state]
        return SupervisorOutput(state, bits(o.active), bits(o.latched), first, cause,
                                self._hold.copy() if state == "HOLD" else np.full(self.m, np.nan))

    def reset(self, T, l, cmd=None, w=None, theta=None, flags=None, following=None,  # noqa: E741
              fit=None, statics=None) -> bool:
        """Back to RUN, faults cleared, if the cause is gone on these inputs; False (nothing
        changed) while a check's condition still holds."""
        st = lib.caic_sup_reset(self._s, self._inputs(T, l, cmd, w, theta, flags, following=following, fit=fit,
                                                     statics=statics))
        if st == lib.CAIC_ERR_SUP_CAUSE:
            return False
        check(st)
        return True

    def blackbox(self) -> np.ndarray:
        """The last cycles recorded, oldest first: (rows, 3 + 8m) of cycle, state, active mask,
        T[m], l[m], cmd[m], w[4m], flags[m]."""
        first, count = ffi.new("size_t *"), ffi.new("size_t *")
        check(lib.caic_sup_blackbox(self._s, first, count))
        order = (np.arange(count[0]) + first[0]) % max(self.blackbox_rows, 1)
        return self._bb[order].copy()

    def blackbox_columns(self) -> list:
        m = self.m
        return (["cycle", "state", "active"] + [f"T_{i + 1}" for i in range(m)] + [f"l_{i + 1}" for i in range(m)]
                + [f"cmd_{i + 1}" for i in range(m)] + [f"w{k + 1}_{i + 1}" for i in range(m) for k in range(4)]
                + [f"flags_{i + 1}" for i in range(m)])
