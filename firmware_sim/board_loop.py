"""The motor board's side of the force loop: what a board does with its latched command over one
control period. The emulated CiA 402 boards (firmware_sim.boards) and the in-process link
(firmware_sim.direct) share it.

Per actuator the command is one of (caic.drivers.COMMANDS):
- "duty":       the H-bridge duty, held for the period (the paper's myRIO output, and the pid mode);
- "tension":    a tension set-point [N]: the board closes its own force loop, the same caic_pid C
                code as the host's (its own build, firmware_sim._board: a board links the source,
                not the host's controller) with feedforward, at its own rate (1 kHz) on its own
                tension sensor, for the whole period: the cascade every servo drive uses, the fast
                loop next to its sensor. Gains: the board's tracking set;
- "pretension": the same loop with the board's calibration gain set;
- "velocity", "torque": a servo drive's cyclic synchronous velocity (CSV) or torque (CST) target,
                normalised (caic.drivers): `ServoDrives`, the drive's own loops at its rate;
- None:         the power stage off: no voltage and no braking, the motor free-wheels.
The gains are the board's parameters, written by the host at bring-up (SDO on CAN); `TensionLoop`
validates a new set whole through caic_pid_check and keeps the old one on an error.
"""
from __future__ import annotations

import math

import numpy as np

from caic.drivers import COMMANDS, DUTY, TORQUE, VELOCITY
from caic.protocol import LOOP_GAIN_NAMES as GAINS, TENSION_LOOPS as LOOPS
from firmware_sim._board import ffi, lib


class TensionLoop:
    """One board's tension loop: caic_pid_step_ff at period_s, duty out in [-1, 1]. Unconfigured,
    every gain is zero (the board commands no current until the host has set its loop)."""

    def __init__(self, period_s: float):
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"tension loop period: must be > 0 s, got {period_s!r}")
        self.period_s = period_s
        self.gains = dict.fromkeys(GAINS, 0.0)
        self._slots = ffi.new("caic_pid_slot[]", 2)
        self._s = ffi.new("caic_pid *")
        self._sp, self._y, self._ff, self._out = (ffi.new("double[1]") for _ in range(4))
        self.configure(**self.gains)

    def configure(self, **gains) -> None:
        """New gains (any of GAINS; the others kept), validated whole by the C check; ValueError
        naming the field, and the loop unchanged, for a bad set. The loop restarts (integrator 0)."""
        unknown = set(gains) - set(GAINS)
        if unknown:
            raise ValueError(f"tension loop: unknown gain(s) {', '.join(sorted(unknown))}")
        new = {**self.gains, **{k: float(v) for k, v in gains.items()}}
        if not (math.isfinite(new["feedforward_duty_per_N"]) and new["feedforward_duty_per_N"] >= 0):
            raise ValueError(f"tension loop: feedforward_duty_per_N must be >= 0, got {new['feedforward_duty_per_N']}")
        cfg = ffi.new("caic_pid_cfg *", {"kp": new["kp_duty_per_N"], "ki": new["ki_duty_per_Ns"],
                                         "kd": new["kd_duty_s_per_N"], "tau_d_s": new["tau_d_s"],
                                         "out_min": -1.0, "out_max": 1.0, "dt_s": self.period_s})
        state = ffi.new("caic_pid *")
        st = lib.caic_pid_init(state, cfg, 1, self._slots)
        if st != 0:
            raise ValueError(f"tension loop: {ffi.string(lib.caic_status_str(st)).decode()}")
        self._s, self.gains = state, new
        self._ff_per_N = new["feedforward_duty_per_N"]

    def reset(self) -> None:
        lib.caic_pid_reset(self._s)

    def step(self, setpoint_N: float, measured_N: float) -> float:
        self._sp[0], self._y[0] = setpoint_N, measured_N
        self._ff[0] = self._ff_per_N * setpoint_N
        st = lib.caic_pid_step_ff(self._s, self._sp, self._y, self._ff, ffi.NULL, self._out)
        if st != 0:   # a non-finite input: the output holds (the board's last command)
            return float(self._out[0]) if math.isfinite(self._out[0]) else 0.0
        return float(self._out[0])


class ServoDrives:
    """A servo drive on each motor (an EPOS4-like one, the plant's [servo] table), one loop period
    (loop_period_s) at a time:
    - its current loop, a current source: the winding's current follows the demand with a
      first-order lag (current_loop_tau_s), within the output current limit ([motor]
      current_limit_A, the drive's 0x3001:02) and what its output voltage can drive against the
      back-EMF (at most [servo] max_output_fraction x V_CC: an EPOS4's 0.9, its hardware
      reference); the drive applies R I + Ke w across the winding, so the back-EMF brakes nothing
      until the voltage runs out (the H-bridge's 7.6 kN s/m at the nut is gone);
    - its motor protection, I2t (an EPOS4's, as its firmware specification names the objects:
      0x3001:01 nominal current, 0x3001:02 output current limit, 0x3001:04 thermal time constant
      winding, 0x3200:01 I2t level motor; the model is an assumption, that text was not read
      here): the winding's heating I^2 through a first-order lag of the thermal time constant;
      while it is below the nominal current's I_N^2 the drive gives up to its output current
      limit, from there on at most the nominal current (derated, not faulted), until it cools
      below I_N^2 again. From cold at the limit I_max that takes tau ln(I_max^2 / (I_max^2 -
      I_N^2)): 21.9 s for the RE30 (4 A, 3.44 A, 16.3 s). `nominal_A`, `peak_A` and `tau_s` per
      drive (a drive's objects may change them), `i2t_A2` its state, `derated` whether limited;
    - CST ("torque"): the current demand is the target (normalised: 1.0 is V / R);
    - CSV ("velocity"): a PI on the motor's speed (target normalised: 1.0 is V / Ke), the speed
      estimated from the encoder's counts over one loop period through a first-order low-pass
      (velocity_filter_s), current out, anti-windup at the current limit: the same caic_pid code
      as the boards' tension loops (the drive's firmware is not the host's controller);
    - off (None): no voltage, the motor free-wheels."""

    def __init__(self, rig):
        p = rig.p
        if p.servo is None:
            raise ValueError("the rig file has no [servo] table: no servo drive to emulate")
        sv, n = p.servo, p.n_cables
        sub = sv.loop_period_s / p.plant.step_s
        per = p.plant.control_period_s / sv.loop_period_s
        if abs(sub - round(sub)) > 1e-9 or abs(per - round(per)) > 1e-9 or round(sub) < 1:
            raise ValueError(f"[servo] loop_period_s {sv.loop_period_s:g} s: must be a multiple of the plant "
                             f"step ({p.plant.step_s:g} s) and divide the control period")
        self.rig, self.n = rig, n
        self._sub, self._per = int(round(sub)), int(round(per))
        self._period = sv.loop_period_s
        self._rad_per_count = 2 * math.pi / p.sensors.encoder_counts_per_rev
        self._ilim = p.motor.current_limit_A
        self.peak_A = [p.motor.current_limit_A] * n                 # 0x3001:02
        self.nominal_A = [p.motor.nominal_current_A] * n             # 0x3001:01
        self.tau_s = [p.motor.thermal_time_constant_winding_s] * n   # 0x3001:04
        self.i2t_A2 = [0.0] * n   # [A^2] the winding's heating, I^2 through its thermal lag (cold: 0)
        self.derated = [False] * n
        self._vmax = sv.max_output_fraction
        self._R, self._Ke, self._V = p.motor.terminal_resistance_ohm, p.motor.torque_constant_Nm_per_A, \
            p.motor.supply_voltage_V
        self._w_full, self._i_full = p.no_load_speed_rad_s, p.stall_current_A
        self._lag = 1.0 - math.exp(-sv.loop_period_s / sv.current_loop_tau_s)
        self._filt = 1.0 if sv.velocity_filter_s <= 0 else 1.0 - math.exp(-sv.loop_period_s / sv.velocity_filter_s)
        self._ratio = p.screw_ratio_rad_per_m
        self._slots = ffi.new("caic_pid_slot[]", 2 * n)
        self._pid = ffi.new("caic_pid *")
        cfg = ffi.new("caic_pid_cfg *", {"kp": sv.velocity_kp_A_s_per_rad, "ki": sv.velocity_ki_A_per_rad,
                                         "kd": 0.0, "tau_d_s": 0.0, "out_min": -self._ilim,
                                         "out_max": self._ilim, "dt_s": sv.loop_period_s})
        st = lib.caic_pid_init(self._pid, cfg, n, self._slots)
        if st != 0:
            raise ValueError(f"[servo] velocity loop: {ffi.string(lib.caic_status_str(st)).decode()}")
        self._sp, self._y, self._out = (ffi.new("double[]", n) for _ in range(3))
        self.current = [0.0] * n           # [A] the winding's current
        self.speed = [0.0] * n             # [rad/s] the drive's speed estimate (0x606C's source)
        self._counts = rig.counts().tolist()
        self._looping = False              # the velocity loop ran last period (else it restarts)

    def run_period(self, kinds, targets, seconds: float | None = None) -> None:
        """One control period of the plant under the drives' latched kinds and targets (or
        `seconds` of it, a whole number of the velocity loop's periods)."""
        rig, n = self.rig, self.n
        per = self._per if seconds is None else max(1, round(seconds / self._period))
        velocity = [k == VELOCITY for k in kinds]
        if any(velocity) and not self._looping:
            lib.caic_pid_reset(self._pid)
        self._looping = any(velocity)
        powered = [k is not None for k in kinds]
        duty = [0.0] * n
        for _ in range(per):
            counts = rig.counts().tolist()
            for i in range(n):
                w = (counts[i] - self._counts[i]) * self._rad_per_count / self._period
                self.speed[i] += self._filt * (w - self.speed[i])
                self._sp[i] = targets[i] * self._w_full if velocity[i] else 0.0
                self._y[i] = self.speed[i] if velocity[i] else 0.0
            self._counts = counts
            if self._looping:
                lib.caic_pid_step_ff(self._pid, self._sp, self._y, ffi.NULL, ffi.NULL, self._out)
            w_true = (rig.nut_velocity() * self._ratio).tolist()   # the current loop sees the real winding
            for i, k in enumerate(kinds):
                if k == VELOCITY:
                    demand = self._out[i]
                elif k == TORQUE:
                    demand = targets[i] * self._i_full
                else:
                    demand = 0.0
                limit = self.nominal_A[i] if self.derated[i] else self.peak_A[i]
                demand = min(max(demand, -limit), limit) if powered[i] else 0.0
                self.current[i] += self._lag * (demand - self.current[i])
                volts = self._R * self.current[i] + self._Ke * w_true[i]
                duty[i] = min(max(volts / self._V, -self._vmax), self._vmax) if powered[i] else 0.0
                if duty[i] in (-self._vmax, self._vmax):   # out of voltage: the current the winding can take
                    self.current[i] = (duty[i] * self._V - self._Ke * w_true[i]) / self._R
                self._heat(i)
            rig.advance(duty, self._sub, powered)

    def _heat(self, i: int) -> None:
        """Drive i's I2t over one loop period: its state follows I^2 with the winding's time
        constant; derated from where it reaches the nominal current's square until it falls below."""
        x = self.i2t_A2[i]
        x += (1.0 - math.exp(-self._period / self.tau_s[i])) * (self.current[i] ** 2 - x)
        self.i2t_A2[i] = x
        self.derated[i] = x >= self.nominal_A[i] ** 2


class Boards:
    """The boards of one plant: each one's latched command, and one control period of the plant
    under them. `loops[i][kind]` is board i's tension loop with the gains of kind (LOOPS)."""

    def __init__(self, rig, loop_period_s: float | None = None):
        self.rig = rig
        p = rig.p
        n = p.n_cables
        loop_period_s = loop_period_s or p.plant.board_loop_period_s
        per = p.plant.control_period_s / loop_period_s
        sub = loop_period_s / p.plant.step_s
        if abs(per - round(per)) > 1e-9 or abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            raise ValueError(f"board loop period {loop_period_s:g} s: must be a multiple of the plant "
                             f"step ({p.plant.step_s:g} s) and divide the control period "
                             f"({p.plant.control_period_s:g} s)")
        self.loops = [{kind: TensionLoop(loop_period_s) for kind in LOOPS} for _ in range(n)]
        self._per, self._sub = int(round(per)), int(round(sub))
        self.tick_s = loop_period_s   # the boards' loop period: the finest slice run_period takes
        self._n_per_code = p.tension_N_per_code
        self.kinds = [None] * n
        self.targets = np.zeros(n)
        self.servo = None   # the servo drives, once a servo command arrives (ServoDrives)

    def configure(self, gains: dict) -> None:
        """Every board's loops: gains {kind: {gain: value}} (what a host writes at bring-up)."""
        for loops in self.loops:
            for kind, g in gains.items():
                loops[kind].configure(**g)

    def latch_all(self, kind: str | None, targets) -> None:
        """Every board's command for the coming period, one kind (latch, for each board)."""
        if kind is not None and kind not in COMMANDS:
            raise ValueError(f"command kind: {kind!r}")
        if kind in LOOPS:
            for i, k in enumerate(self.kinds):
                if k != kind:
                    self.loops[i][kind].reset()
        self.kinds = [kind] * len(self.kinds)
        self.targets[:] = targets

    def latch(self, i: int, kind: str | None, target: float) -> None:
        """Board i's command for the coming period; a board that enters a tension loop starts
        it afresh."""
        if kind is not None and kind not in COMMANDS:
            raise ValueError(f"command kind: {kind!r}")
        if kind in LOOPS and self.kinds[i] != kind:
            self.loops[i][kind].reset()
        self.kinds[i] = kind
        self.targets[i] = target

    def run_period(self, slices: int | None = None) -> None:
        """One control period of the plant (or `slices` of the boards' loop periods, tick_s
        each: a plant on its own clock runs in those, so a SYNC between two meets the plant as
        it is, as on the real rig): held duties, and the tension loops at their rate on each
        board's own sensor (the ADC read at the loop's rate)."""
        rig, kinds = self.rig, self.kinds
        per = self._per if slices is None else slices
        rig.release_support_on_time()
        if self.servo is not None or any(k in (VELOCITY, TORQUE) for k in kinds):
            if self.servo is None:
                self.servo = ServoDrives(rig)
            self.servo.run_period(kinds, self.targets.tolist(), None if slices is None else per * self.tick_s)
            return
        duty = np.array([t if k == DUTY else 0.0 for k, t in zip(kinds, self.targets)])
        powered = tuple(k is not None for k in kinds)   # None: the power stage is off, the motor free-wheels
        looped = [(i, self.loops[i][k]) for i, k in enumerate(kinds) if k in LOOPS]
        if not looped:
            rig.advance(duty, None if slices is None else per * self._sub, powered=powered)
            return
        # every looped board's loop in one C call a loop period (firmware_sim/csrc/board_bank.c)
        states = ffi.new("caic_pid *[]", [loop._s for _, loop in looped])
        boards = np.array([i for i, _ in looped], dtype=np.int64)
        ff = np.array([loop._ff_per_N for _, loop in looped])
        targets = np.array(self.targets, dtype=float)
        args = (states, ffi.from_buffer("int64_t[]", boards), ffi.from_buffer("double[]", ff),
                len(looped), ffi.from_buffer("double[]", targets))
        if rig.injector is None:   # the read, the loops and the plant's inputs in one C call a slice
            rig.board_slices(args, duty, self._sub, powered, per)
            return
        out = ffi.from_buffer("double[]", duty)
        for _ in range(per):   # the duty applied is the rig's to record (Rig.sample)
            codes = rig.read_tension()
            lib.board_bank_step(*args, ffi.from_buffer("int64_t[]", codes), self._n_per_code, out)
            rig.advance(duty, self._sub, powered)
