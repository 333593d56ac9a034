"""The 2-DOF cable-driven parallel mechanism of Section VI as a MuJoCo plant with its drive train.

What is modelled, and where (parameters and their sources in rigs/*.toml):
- MuJoCo multibody: a fixed base disc, the universal joint on the central support (two hinges,
  -theta1 about y then theta2 about x, as eq. 1) with the support's rotational stiffness,
  damping and its bearings' Coulomb friction, the moving disc with its mass and inertia, gravity. The MJCF is generated from the
  parameters (firmware_sim.rig_model.mjcf; the parameters, firmware_sim.rig_params).
- Cables: each wire two spatial tendons, from its nut to the base disc's guide hole and from there
  through every hole above to its disc; elastic (EA over the wire each holds) above their rest
  length, slack (no force at all) below it. The holes' capstan friction lies between the two
  (firmware_sim.rig_friction.Capstan): the wire slides through the holes only when the two sides'
  tensions differ by e^(mu sum theta), so the tension at the disc differs from the one at the nut
  by up to that factor, on the side the wire slides to, whether the nut or the disc moves it. The
  load cell sits where [cable] load_cell_at says (the paper's rig: at the nut, in the actuation unit).
- Drive per cable: an RE30 DC motor on PWM duty * supply through an H-bridge with a current limit,
  as a MuJoCo actuator on the nut's slide joint: force = (2 pi/lead)*Kt*(V - Ke*omega)/R,
  clamped at the current limit (the electrical time constant, 0.2 ms, is neglected); with the
  power stage off (a drive disabled or faulted) no force and no back-EMF braking: it free-wheels.
  The rotor's, screw's and coupling's inertia reflected through the screw as the joint's armature.
- The screw, a named type ([screw]): lead angle lambda = atan(lead/(pi d2)), friction angle
  phi' = atan(mu/cos(alpha)); forward efficiency tan(lambda)/tan(lambda+phi'), back-drive
  tan(lambda-phi')/tan(lambda), self-locking when phi' >= lambda. Its losses are a Coulomb
  friction at the nut that grows with the axial load (thread_friction_per_N * T), on top of the
  constant Coulomb friction of the nut and of the motor (Kt * no-load current), with Stribeck's
  rise to a breakaway level at low speed, and the viscous friction of the grease
  (firmware_sim.rig_friction.NutFriction). Sliding, it is MuJoCo's frictionloss (solimpfriction
  near 1, solreffriction at two steps); a stopped nut is held by an equality lock until the force
  on it exceeds its breakaway level (MuJoCo's soft friction alone leaks ~1e-6 m/s per N below its
  level, so a self-locking nut would creep 0.1 mm/s under its cable). The levels follow the
  tensions at each call of `advance` (a period, or a board loop's millisecond); stick and slip
  are decided every 2 ms, the wire's slide through the holes at every plant step.
- The rope breaks at its breaking load on either side of the holes (`broken` says which and
  when, `rope_broken` per cable).
- Sensors: an incremental encoder on the motor (counts, finite resolution) and a tension load
  cell (terminal non-linearity and hysteresis of full scale, amplifier noise, then a 0..range ADC
  of finite bits), read by `read`.
- `support(True)` holds the straight pose (the calibration cylinder, steps 1-3 of VI-A); `push`
  applies an external torque to the moving disc.
The controller never appears here: `advance` takes duty cycles and returns nothing; the caller reads
the sensors like a board would. `joint_angles`, `cable_lengths`, `tension` (at the load cells),
`nut_tension` and `disc_tension` give what no sensor
sees (for metrics and plots).
"""
from __future__ import annotations

import sys

import mujoco
import numpy as np

from firmware_sim._board import ffi, lib
from firmware_sim.rig_friction import Capstan, NutFriction
from firmware_sim.rig_model import cable_angle, mjcf  # noqa: F401 (cable_angle: by its old name)
# the plant's parameters, by their old names too (pyproject.toml's caic.rig_tables and caic.plant
# entry points name firmware_sim.rig)
from firmware_sim.rig_params import (JOINTS_PER_SEGMENT, MAX_PRETENSION_S, MAX_SEGMENTS, MAX_SUBSTEPS,  # noqa: F401
                                     RIG_TABLES, Cable, Friction, InjectTable, Mechanism, Motor, Plant, RigParams, Screw,
                                     SegmentPlant, Sensors, Servo)


def _mujoco_warning(message: str) -> None:
    """MuJoCo's warnings (an unstable simulation) to stderr, the first of each kind once, instead
    of its default: appending them to MUJOCO_LOG.TXT in whatever folder the process runs in."""
    kind = message.split(" at ")[0].split(". ")[0]
    if kind not in _WARNED:
        _WARNED.add(kind)
        print(f"plant (MuJoCo): {message}", file=sys.stderr)


_WARNED: set = set()
mujoco.set_mju_user_warning(_mujoco_warning)


def antagonistic_force(J: np.ndarray, tension: np.ndarray) -> np.ndarray:
    """The part of tension vectors [N] that produces no joint torque: their projection onto the
    null space of J^T (J = dl/dtheta, cables x joints; from an SVD, so any number of cables and
    joints), signed so that all cables pulling is positive. Batched: J (..., m, n), tension
    (..., m) -> (...). With three cables on two joints the null space is a line and this is n . T
    for the unit null vector n (at the straight pose (1,1,1)/sqrt(3): 100 N on each cable is 173 N)."""
    J = np.asarray(J, dtype=float)
    T = np.asarray(tension, dtype=float)
    lead = J.shape[:-2]
    J, T = J.reshape(-1, *J.shape[-2:]), T.reshape(-1, T.shape[-1])
    out = np.full(len(J), np.nan)   # NaN where J or T is not finite
    ok = np.isfinite(J).all(axis=(1, 2)) & np.isfinite(T).all(axis=1)
    if ok.any():
        U, sv, _ = np.linalg.svd(J[ok])
        rank = (sv > sv.max(axis=-1, keepdims=True) * 1e-9).sum(axis=-1)
        res = np.empty(len(U))
        for r in np.unique(rank):   # one batch per rank (all full rank but at a singular pose)
            sel = rank == r
            N = U[sel][..., :, r:]
            proj = np.einsum("kij,kj->ki", N, np.einsum("kji,kj->ki", N, T[ok][sel]))
            size = np.linalg.norm(proj, axis=-1)
            res[sel] = np.where(proj.sum(axis=-1) >= 0, size, -size)
        out[ok] = res
    return out.reshape(lead) if lead else out[0]


class Rig:
    """The plant, advanced one control period at a time under zero-order hold on the duty."""

    def __init__(self, p: RigParams):
        self.p = p
        self.model = mujoco.MjModel.from_xml_string(mjcf(p))
        self.data = mujoco.MjData(self.model)
        self.substeps = int(round(p.plant.control_period_s / p.plant.step_s))
        m = self.model
        self.n = n = p.n_cables
        joints = [f"theta{q}_{j}" for j in range(p.n_seg) for q in (1, 2)]
        self._nut_q = np.array([m.jnt_qposadr[m.joint(f"nut{i}").id] for i in range(n)])
        self._theta_q = np.array([m.jnt_qposadr[m.joint(x).id] for x in joints])
        self._disc = m.body(f"disc{p.n_seg - 1}").id   # the tip disc: what a push pushes
        self._hole = np.array([m.site(f"hole{i}_0").id for i in range(n)])   # in the base disc
        self._att = np.array([m.site(f"att{i}").id for i in range(n)])
        self._rng = np.random.default_rng(p.sensors.seed)
        self._breaking = p.cable.breaking_load_N
        self._near_break = False
        self.broken = []   # the ropes that broke: {"cable" (1-based), "t_s" (from the release), "tension_N"}
        self._volts = p.motor.supply_voltage_V
        self._m_per_count = p.encoder_m_per_count
        self._n_per_code = p.tension_N_per_code
        self._top = float(2 ** p.sensors.tension_adc_bits - 1)
        self._theta_dof = np.array([m.jnt_dofadr[m.joint(x).id] for x in joints])
        self._ten_J = np.zeros((m.ntendon, m.nv))
        self._nut_site = np.array([m.site(f"nut{i}").id for i in range(n)])
        self._nut_dof = np.array([m.jnt_dofadr[m.joint(f"nut{i}").id] for i in range(n)])
        self._back_emf = float(-m.actuator_biasprm[0, 2])
        self._powered = self._all_on = (True,) * n
        self._on = bytes(self._powered)   # the same, for the C side
        self._ctrl = ffi.cast("double *", ffi.from_buffer(self.data.ctrl))
        self._friction_chunk = max(1, int(round(self.FRICTION_UPDATE_S / p.plant.step_s)))
        self._fs = p.sensors.tension_range_N
        self._hyst = np.zeros(n)   # the load cell's hysteresis (play) state [N] (the C side holds it)
        self._hyst_c = ffi.cast("double *", ffi.from_buffer(self._hyst))
        fs = self._fs   # the cells' 1 / full scale, non-linearity and hysteresis half-band [N]
        self._cell = (1.0 / fs, p.sensors.tension_nonlinearity_FS * fs, 0.5 * p.sensors.tension_hysteresis_FS * fs)
        self._noise_block, self._noise_next = np.empty((0, n)), 0
        self._support_eq = np.array([m.equality(f"support{q}_{j}").id for j in range(p.n_seg) for q in (1, 2)])
        self._lock_eq = np.array([m.equality(f"lock{i}").id for i in range(n)])
        self._code_per_N = 1.0 / p.tension_N_per_code
        self.nut_friction = NutFriction(p, m, self.data, self._nut_q, self._nut_dof, self._lock_eq)
        # each cable's path: nut, the guide holes (base disc first), its attachment
        paths = [[int(self._nut_site[i])] + [m.site(f"hole{i}_{k}").id for k in range(p.cable_segment(i) + 1)]
                 + [int(self._att[i])] for i in range(n)]
        self.capstan = Capstan(p, m, self.data, paths)
        self._rest = self.capstan.rest_below   # the nut's side's rest length (firmware_sim.inject's creep moves it)
        self._cell_at_nut = p.cable.load_cell_at == "nut"
        self.time = 0.0
        self._steps = 0
        self._duty_sum, self._duty_steps = np.zeros(n), 0
        self._duty_sum_c = ffi.cast("double *", ffi.from_buffer(self._duty_sum))
        self.sampled = None   # the truth at the last sample (see `sample`)
        self.injector = None  # faults injected into the sensors and the plant (firmware_sim.inject)
        if p.inject:          # the rig file's own [[inject]]
            from firmware_sim.inject import Injector, parse
            self.injector = Injector([parse(t.spec, self.n) for t in p.inject])
        self.support_until = p.plant.pretension_s
        self._ramp = None   # (start time, start angles) of the support bringing the disc straight
        self.support(True)
        mujoco.mj_forward(self.model, self.data)

    # --- the board's view --------------------------------------------------------------------
    # [s] stick and slip are decided this often (the levels once a call): 2 ms and 1 ms give the
    # same 50 s metrics on both screws (tracking to 3 digits, tensions within 0.3 N, vertex jumps
    # within 2%), at 25% less CPU per period
    FRICTION_UPDATE_S = 0.002

    def advance(self, duty, nstep: int | None = None, powered=None) -> None:
        """Hold duty (one per cable in [-1, 1], positive winds the cable in) for one control period, or
        for nstep plant steps (a board's faster loop). powered[i] False: that motor's power stage
        is off (no voltage, no back-EMF braking: the motor free-wheels)."""
        nstep = self.substeps if nstep is None else nstep
        on = self._all_on if powered is None or powered == self._all_on else tuple(map(bool, powered))
        clip = 1
        if self.injector is not None:   # the motors' and cables' faults (firmware_sim.inject)
            t = self.time - self.p.plant.pretension_s
            duty, on = self.injector.duty(t, np.asarray(duty, dtype=float).clip(-1.0, 1.0), on)
            clip = 0   # what the fault gives is applied as it is
            self.injector.plant(t, self)
        self._power(on)
        # the duties clipped, zero where the power stage is off, the actuators' inputs and the
        # duties' sum for `sample` (firmware_sim/csrc/rig_steps.c)
        d = np.ascontiguousarray(duty, dtype=float)
        lib.rig_duty(self.n, ffi.from_buffer("double[]", d), clip, self._on, self._volts, nstep,
                     self._ctrl, self._duty_sum_c)
        # once per call (the tensions and the bends change little within a period): the nuts'
        # friction levels from the tensions at the nuts, the holes' capstan factors from the bends
        self.nut_friction.levels(self.capstan)
        self.capstan.bends()
        self._run(nstep)

    def _power(self, on: tuple) -> None:
        """The motors' power stages (True: on), their back-EMF braking with them."""
        if on != self._powered:
            self.model.actuator_biasprm[:self.n, 2] = [-self._back_emf if x else 0.0 for x in on]
            self._powered = on
            self._on = bytes(on)

    def board_slices(self, bank: tuple, duty: np.ndarray, nstep: int, powered, count: int) -> None:
        """count loop periods of boards whose tension loops read this plant's load cells, each
        nstep plant steps: what read_tension, the loops (bank: board_bank_step's loops, boards,
        feedforwards, count and set-points, firmware_sim.board_loop) and advance(duty, nstep,
        powered) do in turn, the part before the steps in one C call (rig_board_slice_in). duty
        (n, float64): the held duties, the loops' written into it. Not with faults injected (their
        hooks sit in read_tension and advance)."""
        if self.injector is not None:
            raise ValueError("board_slices: the injected faults need read_tension and advance")
        self._power(tuple(map(bool, powered)))
        n, cap = self.n, self.capstan
        keep = [np.empty(n), np.empty(n), np.empty(n, dtype=np.int64), ffi.from_buffer(self._on)]   # held while it runs
        s = ffi.new("rig_board_slice *", {
            "capstan": cap._c, "nut": self.nut_friction._c, "cell_at_nut": int(self._cell_at_nut),
            "inv_fs_per_N": self._cell[0], "nl_N": self._cell[1], "hy_N": self._cell[2],
            "code_per_N": self._code_per_N, "top_code": self._top, "hyst_N": self._hyst_c,
            "T_N": ffi.from_buffer("double[]", keep[0]), "cell_N": ffi.from_buffer("double[]", keep[1]),
            "codes": ffi.from_buffer("int64_t[]", keep[2]),
            "loop": bank[0], "board": bank[1], "ff_duty_per_N": bank[2], "count": bank[3], "setpoint_N": bank[4],
            "N_per_code": self.p.tension_N_per_code, "duty": ffi.from_buffer("double[]", duty), "on": keep[3],
            "volts": self._volts, "ctrl": self._ctrl, "duty_sum": self._duty_sum_c, "site_xpos": cap._xpos,
            "bend_a": cap._bends_c[0], "bend_h": cap._bends_c[1], "bend_b": cap._bends_c[2],
            "nbend": len(cap._cos), "cos_out": cap._cos_c})
        for _ in range(count):
            lib.rig_board_slice_in(s, self._noise(), nstep)
            cap.factors()
            self._run(nstep)

    def _run(self, nstep: int) -> None:
        """nstep plant steps under what advance has set: in chunks of FRICTION_UPDATE_S (stick or
        slip before each), a rope's break looked for after each."""
        capstan, nut_friction = self.capstan, self.nut_friction
        left = nstep
        while left > 0:
            # near a rope's breaking load, step by step, so a break is found within one plant step
            chunk = min(left, 1 if self._near_break else self._friction_chunk)
            # stick or slip every FRICTION_UPDATE_S, the wire's slide through the holes at every step
            top = capstan.chunk(nut_friction, chunk)
            left -= chunk
            self._near_break = top > self.NEAR_BREAK * self._breaking
            if not top <= self._breaking:
                self._break_ropes((self._steps + nstep - left) * self.p.plant.step_s, capstan.peak)
        self._duty_steps += nstep
        self._steps += nstep
        self.time = self._steps * self.p.plant.step_s

    NEAR_BREAK = 0.7   # of the breaking load: from there, a break is looked for after every plant step

    def _break_ropes(self, now: float, T: np.ndarray | None = None) -> None:
        """A rope whose tension has passed its breaking load ([cable] breaking_load_N) breaks: from
        then on it has no stiffness (and no tension), as a snapped cable (firmware_sim.inject's
        snap). Checked after every FRICTION_UPDATE_S of plant time, and after every plant step once
        a rope is past NEAR_BREAK of it (a load that moves to the others when one breaks rises by
        ~170 N in 4 ms), so the tension found passes the breaking load by what the cable gains in
        one step; `broken` says which and when."""
        if T is None:   # a rope breaks where its tension is highest, either side
            T = self.capstan.peak_tensions()
        self._near_break = bool(T.max() > self.NEAR_BREAK * self._breaking)
        if T.max() <= self._breaking:
            return
        for c in np.flatnonzero(T > self._breaking):
            self.cut(int(c))
            self.broken.append({"cable": int(c) + 1, "t_s": round(now - self.p.plant.pretension_s, 6),
                                "tension_N": round(float(T[c]), 1)})

    def cut(self, c: int) -> None:
        """Cable c (0-based) holds no more: no stiffness and no tension on either side of the holes
        (a broken rope, firmware_sim.inject's snap)."""
        self.capstan.cut(c)

    @property
    def rope_broken(self) -> np.ndarray:
        """Per cable, whether its rope no longer holds (broken at its breaking load, or snapped):
        `broken` says when and at what tension."""
        return self.capstan.intact == 0.0

    @property
    def locked(self) -> np.ndarray:
        """Which nuts static friction holds."""
        return self.nut_friction.held.copy()

    def read(self):
        """(encoder counts, tension ADC codes): integer arrays, one per cable, as the boards read them."""
        return self.counts(), self.read_tension()

    def counts(self) -> np.ndarray:
        """The motor encoders' counts (a drive's position input, read at its own rate too)."""
        c = np.floor(self.data.qpos[self._nut_q] / self._m_per_count).astype(np.int64)
        if self.injector is not None:
            c = self.injector.sensors(self.time - self.p.plant.pretension_s, "encoder", c.copy())
        return c

    def nut_velocity(self) -> np.ndarray:
        """The nuts' true velocities [m/s] (positive winds the cable in): what a servo drive's
        current loop acts against (the back-EMF), not a sensor."""
        return self.data.qvel[self._nut_dof]

    def read_tension(self):
        """The tension ADC codes alone (a board's force loop reads them at its own rate): the
        load cell's terminal-based non-linearity (a bow, zero at 0 and full scale, largest at
        mid-range) and hysteresis (a play of the bow's shape: the reading lags the load's
        direction), the amplifier's noise, the ADC's range and resolution."""
        if self.injector is None:   # the cells and the ADC in one C call
            codes = np.empty(self.n, dtype=np.int64)
            self._cell_output(codes)
            return codes
        codes = np.rint(self.tension_reading() * self._code_per_N)
        return np.minimum(np.maximum(codes, 0.0, out=codes), self._top, out=codes).astype(np.int64)

    def tension_reading(self) -> np.ndarray:
        """The load cells' outputs in newtons before any ADC (error budget and noise as in
        `read_tension`), the tension faults injected on them (firmware_sim.inject): what the
        boards' ADC and a drive's own analog input (firmware_sim.epos4) digitise."""
        out = self._cell_output()
        if self.injector is not None:
            out = self.injector.sensors(self.time - self.p.plant.pretension_s, "tension", out, self._fs)
        return out

    NOISE_BLOCK = 1000   # the amplifier's noise is drawn this many readings at a time (the same numbers)

    def _noise(self):
        """The amplifier's noise [N] of the next reading, one per cable (a C pointer into its block):
        drawn in blocks, which the generator gives as the same stream as one draw a reading."""
        if self._noise_next >= len(self._noise_block):
            self._noise_block = self._rng.normal(0.0, self.p.sensors.tension_noise_N, (self.NOISE_BLOCK, self.n))
            self._noise_c = ffi.from_buffer("double[]", self._noise_block)
            self._noise_next = 0
        self._noise_next += 1
        return self._noise_c + (self._noise_next - 1) * self.n

    def _cell_output(self, codes: np.ndarray | None = None) -> np.ndarray:
        """The load cells' outputs [N] (in C, firmware_sim/csrc/rig_steps.c); with codes (n int64),
        their ADC codes into it too."""
        noise = self._noise()
        out = np.empty(self.n)
        T = self.tension()
        lib.rig_load_cells(self.n, ffi.from_buffer("double[]", T), *self._cell, self._hyst_c, noise,
                           ffi.from_buffer("double[]", out), self._code_per_N, self._top,
                           ffi.NULL if codes is None else ffi.from_buffer("int64_t[]", codes))
        return out

    def sample(self):
        """The sensors read at a sample instant (a SYNC, a command frame, the myRIO tick), and
        the plant's truth at that same instant kept as `sampled` (with `applied`, the mean duty
        applied since the last sample): what a recorder lines up with this sample."""
        counts, codes = self.read()
        truth = self.truth()
        truth["applied"] = self._duty_sum / self._duty_steps if self._duty_steps else np.zeros(self.n)
        self._duty_sum.fill(0.0)   # in place: the C side holds it
        self._duty_steps = 0
        self.sampled = truth
        return counts, codes

    def support(self, on: bool) -> None:
        """Hold (True) or release (False) the straight pose, the calibration cylinder."""
        self.data.eq_active[self._support_eq] = 1 if on else 0

    SUPPORT_RAMP_S = 1.0   # [s] assumption: the cylinder brings a tilted disc back to straight in 1 s

    def support_for_pretension(self) -> None:
        """The calibration procedure starts again (a new run brings the drives up): the support goes
        back in, bringing the disc from wherever the last run left it to the straight pose over
        SUPPORT_RAMP_S (a snap would stretch the cables by millimetres in one step), and stays
        until [plant] pretension_s from now. The mechanism keeps everything else the last run left
        (nut positions, tensions); the run pretensions and zeroes anew."""
        self.support_until = self.time + self.p.plant.pretension_s
        self._ramp = (self.time, self.joint_angles().copy())
        self.support(True)

    def release_support_on_time(self) -> None:
        """The calibration cylinder of the rig's procedure: in until [plant] pretension_s, then out
        (every board that drives this plant calls it before each period)."""
        if self._ramp is not None:   # the support's target, from the disc's pose to straight
            t0, theta0 = self._ramp
            f = min(1.0, (self.time - t0) / self.SUPPORT_RAMP_S)
            self.model.eq_data[self._support_eq, 0] = theta0 * (1.0 - f)
            if f >= 1.0:
                self._ramp = None
        self.support(self.time < self.support_until)

    def push(self, torque_xy) -> None:
        """External torque [N m] about the base x and y axes, applied to the moving disc."""
        self.data.xfrc_applied[self._disc, :] = 0.0
        self.data.xfrc_applied[self._disc, 3:5] = torque_xy

    # --- what no sensor sees ----------------------------------------------------------------
    def tension(self) -> np.ndarray:
        """True cable tensions [N] where the load cells sit ([cable] load_cell_at; zero when slack)."""
        return self.capstan.side_tension(self._cell_at_nut)

    def nut_tension(self) -> np.ndarray:
        """True tensions [N] at the nuts: below the guide holes (what the screws carry)."""
        return self.capstan.side_tension(True)

    def disc_tension(self) -> np.ndarray:
        """True tensions [N] at the discs: above the guide holes (what moves the joints)."""
        return self.capstan.side_tension(False)

    def joint_angles(self) -> np.ndarray:
        """True joint angles (theta1, theta2 per segment, base to tip) [rad]."""
        return self.data.qpos[self._theta_q]

    def cable_lengths(self) -> np.ndarray:
        """True cable lengths between the discs [m]: from the base disc's guide hole through every
        hole above it to the attachment (the disc's side's tendon)."""
        return self.data.ten_length[self.n:2 * self.n].copy()

    def jacobian(self) -> np.ndarray:
        """The true cable-length Jacobian over the joints dl/dtheta (cables x joints) [m/rad], from
        MuJoCo's tendon Jacobian of the disc's sides (the nut's side does not depend on the joints)."""
        m = self.model
        mujoco.mju_sparse2dense(self._ten_J, self.data.ten_J, m.ten_J_rownnz, m.ten_J_rowadr,
                                m.ten_J_colind)   # MuJoCo keeps the tendon Jacobian sparse
        return self._ten_J[self.n:2 * self.n][:, self._theta_dof]

    def stiffness(self, tensions, theta=None, h: float = 1e-5) -> np.ndarray:
        """The joints' stiffness matrix [N m/rad], (2N, 2N), at joint angles theta (default the
        straight pose) with every cable held at its tension [N] (nuts not moving): -d f/d theta
        of the joint torques f = -J^T T (the cables), the supports' -k theta and gravity, by
        central differences on a copy of the plant's state (the plant itself does not move)."""
        m, d = self.model, mujoco.MjData(self.model)
        T = np.asarray(tensions, dtype=float)
        th0 = np.zeros(len(self._theta_q)) if theta is None else np.asarray(theta, dtype=float)
        k_support = m.jnt_stiffness[[m.dof_jntid[i] for i in self._theta_dof]]
        J = np.zeros((m.ntendon, m.nv))

        def torques(th):
            d.qpos[:] = self.data.qpos
            d.qpos[self._theta_q] = th
            d.qvel[:] = 0.0
            mujoco.mj_forward(m, d)
            mujoco.mju_sparse2dense(J, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
            gravity = -d.qfrc_bias[self._theta_dof]
            return gravity - k_support * th - J[self.n:2 * self.n][:, self._theta_dof].T @ T
        K = np.empty((len(th0), len(th0)))
        for j in range(len(th0)):
            e = np.zeros(len(th0))
            e[j] = h
            K[:, j] = -(torques(th0 + e) - torques(th0 - e)) / (2 * h)
        return 0.5 * (K + K.T)

    def stability(self, tensions) -> dict:
        """Whether the chain stands with its cables at these tensions [N], at the straight pose:
        each segment's margin (the smallest eigenvalue of its own 2x2 block of `stiffness`) and
        the whole chain's (the smallest of the full matrix) [N m/rad], with the parts the
        supports, the tensions and gravity contribute to each segment's first axis."""
        K = self.stiffness(tensions)
        n_seg = self.p.n_seg
        K_support = np.diag(np.repeat([s.support_stiffness_Nm_per_rad for s in self.p.segments], JOINTS_PER_SEGMENT))
        K_cables = self.stiffness(tensions) - self.stiffness(np.zeros(self.n))   # the tensions' part
        K_gravity = self.stiffness(np.zeros(self.n)) - K_support
        own = [slice(JOINTS_PER_SEGMENT * j, JOINTS_PER_SEGMENT * (j + 1)) for j in range(n_seg)]
        first = [JOINTS_PER_SEGMENT * j for j in range(n_seg)]   # each segment's first axis
        return {"segment_margin_Nm_per_rad": [float(np.linalg.eigvalsh(K[q, q])[0]) for q in own],
                "chain_margin_Nm_per_rad": float(np.linalg.eigvalsh(K)[0]),
                "support_Nm_per_rad": [float(K_support[a, a]) for a in first],
                "tensions_Nm_per_rad": [float(K_cables[a, a]) for a in first],
                "gravity_Nm_per_rad": [float(K_gravity[a, a]) for a in first],
                "stands": bool(np.linalg.eigvalsh(K)[0] > 0)}

    def truth(self) -> dict:
        """What no sensor sees, for recording: joint angles, true lengths and tensions, and the
        Jacobian J from which antagonistic_force(J, Tt) gives the antagonistic force (computed in
        batches: an SVD per cycle would cost more than the plant's step)."""
        return {"theta": self.joint_angles().copy(), "lt": self.cable_lengths(),
                "Tt": self.tension(), "J": self.jacobian().ravel()}
