"""Emulated maxon EPOS4 drives on canopen.LocalNode, one per cable, sharing one rig plant: the drive
the host reaches through caic.drivers.epos4 (force loop on the host, the drive's own loops below).

Each drive's object dictionary is the EPOS4 object list (caic.protocol.epos4, with its source),
and it behaves as the EPOS4 firmware specification describes, as far as this project uses it:
- SDO as the drive answers it (its DCF, in the object list): a const or ro object written aborts
  with 0x06010002, a sub-index the drive lacks with 0x06090011 (the canopen stack's), a value
  outside the object's limits with 0x06090030; defaults as the drive ships them (0x1017 = 0: no
  heartbeat until a host writes one; transmission types 255; 0x605A = 6; 0x6007 = 3).
- PDOs as the host maps them: communication and mapping objects written by SDO only in
  PRE-OPERATIONAL (abort 0x08000022 otherwise), only objects the list marks mappable in that
  direction (0x06040041), at most 12 entries and 64 bits (0x06040042); a PDO is received or sent
  as its mapping says once it is enabled, a TPDO at the SYNCs of its transmission type (1-240;
  the event-driven 254/255 are not emulated). SYNC COB-ID 0x80 (const); 0x60C2 must state the
  plant's control period.
- On every SYNC (transmission type 1): the RPDO received before it is latched, the 402 state
  machine runs on its controlword (firmware_sim.drive402.Drive402, with 0x605A), the inputs are
  sampled at the SYNC (position in increments, velocity in rpm, torque actual in per mille of
  0x6076, analog input 1: the tension amplifier's voltage on a +-10 V 12-bit input, in mV) and
  sent, then the plant runs one control period under the latched target: CSV (9) 0x60FF [rpm] for
  the drive's velocity loop, CST (10) 0x6071 [per mille] as its current demand
  (firmware_sim.board_loop.ServoDrives: the plant's [servo] table, its output at most 0.9 V_CC,
  its current derated by I2t to 0x3001:01 instead of faulting). A quick stop (and a fault
  reaction, 0x605E = 2) brakes on the velocity loop, its target ramped from the speed it began
  at down to 0 at 0x6085 (quick stop deceleration, rpm/s; 0x6084 for 0x605A 1 and 5), then per
  0x605A; a power stage that is off free-wheels.
- Commissioned for the rig file's motor: 0x3001:01 its nominal current, :02 its current limit,
  :04 its winding's thermal time constant, :05 its torque constant, 0x6076 = :05 x :01 (as the
  DCF's own values are: 18675 uNm/A x 7.35 A = 137261 uNm).
- Analog input 1 reads the amplifier's voltage plus the input's own offset ([servo]
  analog_offset_mV, each drive within analog_offset_spread_mV of it: tens of mV, as Motor1.dcf's
  -53 and -48 mV), digitised, then adjusted by 0x3163 (assumption, its text not read here:
  reading = (input + 0x3163:01 [mV]) x 0x3163:02 / 10000); an SDO read of 0x3160:01 samples
  the input then (a host zeroing it at bring-up, caic.drivers.epos4).
- The host's heartbeat is consumed (0x1016:01, node id and time; watching starts with the first
  heartbeat, CiA 301): when it is late the drive acts per 0x6007 (1: fault, EMCY 0x8130;
  2: disable voltage; 3: quick stop). No check the drive does not have in CSV and CST: no
  following error (0x8611 is CSP's and PPM's), no over-current trip at the current limit (the
  EPOS4's 0x2310 is its power stage's short-circuit detection, 40 A on the 50/8: its hardware
  reference); a software position limit only once 0x607D is written (min < max; the DCF's
  defaults 0 and 0 are read as off, an assumption): outside it the drive faults, EMCY 0x8A82.
- Each drive on its own: one that is not OPERATIONAL takes no RPDO and sends no TPDO, the others
  go on answering SYNC (and the plant runs while any is OPERATIONAL).
- Its timers count the plant's time in lock-step (firmware_sim.bus_drives.BusDrives): the consumer
  time runs at each SYNC from the plant time the heartbeat came at, so a host whose thread pauses
  (no SYNC meanwhile) is never late. A host's heartbeat must then come on the plant's clock too: a
  lock-step plant runs at whatever speed the machine gives (5.7 x real time here, 0.5 x beside
  two busy processes), so a heartbeat thread's 50 ms may be 285 ms of the plant's.
  caic.drivers.epos4 sends one from its cycle every host_heartbeat_ms of cycle time as well. On
  the wall clock (own_clock) the watchdog thread times it from when it came off the bus.
"""
from __future__ import annotations

import math
import struct
import time

import canopen
import canopen.sdo
import numpy as np
from canopen.objectdictionary import ODRecord

from caic.drivers import TORQUE, VELOCITY
from caic.protocol import epos4
from caic.protocol.cia402 import SW_FOLLOWS, SYNC_COB, interpolation_period
from firmware_sim.board_loop import Boards, ServoDrives
from firmware_sim.bus_drives import BusDrives
from firmware_sim.drive402 import (NMT_COB, SDO_DEVICE_STATE, SDO_INCOMPATIBLE, SDO_NOT_MAPPABLE,
                                   SDO_VALUE_RANGE, Drive402, drive_node)
from firmware_sim.rig import Rig

SDO_PDO_LENGTH = 0x06040042    # the number and length of the objects to be mapped exceeds the PDO length
SDO_READ_ONLY = 0x06010002     # attempt to write a read only object (const and ro alike)
_FORMAT = {"INTEGER8": "b", "INTEGER16": "h", "INTEGER32": "i", "UNSIGNED8": "B", "UNSIGNED16": "H",
           "UNSIGNED32": "I"}
_KIND_OF_MODE = {epos4.CSV: VELOCITY, epos4.CST: TORQUE}
_COMM = {**{0x1400 + k: ("rx", k + 1) for k in range(4)}, **{0x1800 + k: ("tx", k + 1) for k in range(4)}}
_MAPPING = {**{0x1600 + k: ("rx", k + 1) for k in range(4)}, **{0x1A00 + k: ("tx", k + 1) for k in range(4)}}
_BRAKING = ("QUICK STOP ACTIVE", "FAULT REACTION ACTIVE")


class _Pdo:
    """One PDO of a drive as its objects configure it: COB-ID, valid, transmission type, mapping."""

    def __init__(self, cob: int, trans: int):
        self.cob, self.valid, self.trans = cob & 0x7FF, not cob & 0x80000000, trans
        self.entries = []   # (index, sub) in order
        self.struct = struct.Struct("<")

    def remap(self, entries) -> None:
        objs = epos4.objects()
        self.entries = list(entries)
        self.struct = struct.Struct("<" + "".join(_FORMAT[objs[e].type] for e in self.entries))


class EmulatedEpos4(BusDrives):
    """The EPOS4 drives of one rig on a canopen network (node ids as the run file's [link] says)."""

    def __init__(self, rig: Rig, network: canopen.Network, *, node_ids, own_clock: bool = False,
                 hold_until_detached: bool = False):
        if rig.p.servo is None:
            raise ValueError("the rig file has no [servo] table: no EPOS4 parameters to emulate")
        super().__init__(rig, network, node_ids=node_ids, own_clock=own_clock, hold_until_detached=hold_until_detached)
        p, sv = rig.p, rig.p.servo
        self.boards = Boards(rig)
        self.boards.servo = ServoDrives(rig)   # the drives' current and velocity loops, their I2t
        # each drive's analog input 1 offset [mV] (its own, drawn once per node id from the sensors' seed)
        self.analog_offset_mV = [sv.analog_offset_mV + sv.analog_offset_spread_mV *
                                 float(np.random.default_rng([p.sensors.seed, nid]).uniform(-1.0, 1.0))
                                 for nid in self.ids]
        self.position_limit_faults = 0   # EMCY 0x8A82 sent (software position limit)
        self._ramp = [None] * len(self.ids)   # a braking drive's (start time, start speed [rpm], rpm/s)
        self._code = [0] * len(self.ids)      # analog input 1's last sample [codes], before 0x3163
        self.values = []   # per drive: (index, sub) -> value, the objects the firmware itself keeps
        for nid in self.ids:
            node = drive_node(nid, epos4.object_dictionary(nid))
            network.add_node(node)
            self.nodes.append(node)
            od = node.object_dictionary
            v = {(index, sub): (od[index][sub] if isinstance(od[index], ODRecord) else od[index]).default
                 for index, sub in epos4.objects()}
            # the drive as commissioned for this motor (EPOS Studio's start-up and tuning)
            v[(0x3001, 1)] = int(round(p.motor.nominal_current_A * 1000))
            v[(0x3001, 2)] = int(round(p.motor.current_limit_A * 1000))
            v[(0x3001, 4)] = int(round(p.motor.thermal_time_constant_winding_s * 10))
            v[(0x3001, 5)] = int(round(p.motor.torque_constant_Nm_per_A * 1e6))
            v[(0x30A2, 1)] = int(round(sv.velocity_kp_A_s_per_rad * 1e6))
            v[(0x30A2, 2)] = int(round(sv.velocity_ki_A_per_rad * 1e6))
            v[(0x6076, 0)] = int(round(v[(0x3001, 5)] * v[(0x3001, 1)] / 1000))   # [uNm/A] x [mA]
            v[(0x6080, 0)] = int(round(p.no_load_speed_rad_s * 60 / (2 * math.pi)))
            self.values.append(v)
        self.drives = [Drive402(v[(0x605A, 0)]) for v in self.values]
        for d in self.drives:
            d.RAMP_S = 0.0   # each drive's own braking time, set when it begins (_brake)
        self._rx = [{k: _Pdo(v[(0x1400 + k - 1, 1)], v[(0x1400 + k - 1, 2)]) for k in range(1, 5)}
                    for v in self.values]
        self._tx = [{k: _Pdo(v[(0x1800 + k - 1, 1)], v[(0x1800 + k - 1, 2)]) for k in range(1, 5)}
                    for v in self.values]
        self._subscribed = {}   # cob -> (drive, pdo number)
        self._latched = [dict() for _ in self.ids]   # the RPDO values received since the last SYNC
        self._rpm_to_cmd = 2 * math.pi / 60 / p.no_load_speed_rad_s   # rpm -> normalised velocity
        self._stall_A = p.stall_current_A
        self._N_per_mV = sv.analog_N_per_V / 1000.0
        self._mV_per_code = 2 * sv.analog_range_V * 1000 / (2 ** sv.analog_bits)
        self._range_mV = sv.analog_range_V * 1000
        self._period = p.plant.control_period_s
        self._period_obj = interpolation_period(self._period)
        self._hb_last = [None] * len(self.ids)   # the consumed heartbeat: when it last came (timers' clock)
        self.heartbeat_reaction = [None] * len(self.ids)   # (what, seconds after the last heartbeat)
        self._hb_cobs = set()   # the heartbeat COB-IDs listened to
        for i, node in enumerate(self.nodes):
            node.add_write_callback(lambda index, subindex, od, data, i=i: self._on_write(i, index, subindex, od, data))
            node.add_read_callback(lambda index, subindex, od, i=i: self._on_read(i, index, subindex))
        network.subscribe(SYNC_COB, self._on_sync)
        network.subscribe(NMT_COB, self._on_nmt)

    # --- SDO ---------------------------------------------------------------------------------
    def _on_read(self, i: int, index: int, sub: int):
        if (index, sub) == (0x3160, 1):   # the input as it reads now (the drive samples it at 2.5 kHz)
            with self._lock:
                self._analog(i, float(self.rig.tension_reading()[i]))
        return self.values[i].get((index, sub))

    def _analog(self, i: int, tension_N: float | None = None) -> None:
        """0x3160:01 [mV] of drive i: the amplifier's voltage for tension_N plus the input's offset,
        digitised (+-range, bits), then adjusted by 0x3163:01 (offset, mV) and :02 (gain, 1/10000);
        without tension_N the last sample adjusted anew (0x3163 written)."""
        v = self.values[i]
        if tension_N is not None:
            mV = tension_N / self._N_per_mV + self.analog_offset_mV[i]
            self._code[i] = min(max(round(mV / self._mV_per_code), -2 ** 11), 2 ** 11 - 1)
        adjusted = (self._code[i] * self._mV_per_code + v[(0x3163, 1)]) * v[(0x3163, 2)] / 10000.0
        v[(0x3160, 1)] = int(max(-32768, min(32767, round(adjusted))))

    def _on_write(self, i: int, index: int, sub: int, od, data: bytes) -> None:
        value = od.decode_raw(data)
        v, node = self.values[i], self.nodes[i]
        objs = epos4.objects()
        entry = objs.get((index, sub))
        if entry is not None and entry.access != "rw":
            raise canopen.sdo.SdoAbortedError(SDO_READ_ONLY)
        if entry is not None and ((entry.low is not None and value < entry.low)
                                  or (entry.high is not None and value > entry.high)):
            raise canopen.sdo.SdoAbortedError(SDO_VALUE_RANGE)
        if index in _COMM or index in _MAPPING:
            if node.nmt.state != "PRE-OPERATIONAL":
                raise canopen.sdo.SdoAbortedError(SDO_DEVICE_STATE)
            if index in _MAPPING and sub >= 1:
                key = ((value >> 16) & 0xFFFF, (value >> 8) & 0xFF)
                e = objs.get(key)
                direction = _MAPPING[index][0]
                if e is None or e.pdo != direction or epos4.BITS[epos4._TYPES[e.type]] != value & 0xFF:
                    raise canopen.sdo.SdoAbortedError(SDO_NOT_MAPPABLE)
            if index in _MAPPING and sub == 0 and value:
                entries = [v.get((index, k), 0) for k in range(1, value + 1)]
                if any(not e for e in entries):
                    raise canopen.sdo.SdoAbortedError(SDO_INCOMPATIBLE)
                if sum(e & 0xFF for e in entries) > 64:
                    raise canopen.sdo.SdoAbortedError(SDO_PDO_LENGTH)
        elif index == 0x60C2 and value != self._period_obj[sub - 1]:
            raise canopen.sdo.SdoAbortedError(SDO_VALUE_RANGE)
        elif index == 0x6060 and value not in _KIND_OF_MODE:
            raise canopen.sdo.SdoAbortedError(SDO_VALUE_RANGE)   # the emulation has CSV and CST only
        elif index == 0x605A and not 0 <= value <= 8:
            raise canopen.sdo.SdoAbortedError(SDO_VALUE_RANGE)
        elif index == 0x6007 and value not in epos4.ABORT_OPTIONS:
            raise canopen.sdo.SdoAbortedError(SDO_VALUE_RANGE)
        with self._lock:
            v[(index, sub)] = value
            if index == 0x6060:
                v[(0x6061, 0)] = value
            elif index == 0x605A:
                self.drives[i].quick_stop_option = value
            elif index == 0x3163 and sub in (1, 2):   # the input's adjustment applies to what it reads now
                self._analog(i)
            elif index == 0x1016 and sub == 1:   # the producer to watch: listen to its heartbeat
                self._hb_last[i] = None
                cob = 0x700 + ((value >> 16) & 0x7F)
                if value and cob not in self._hb_cobs:
                    self._hb_cobs.add(cob)
                    self.network.subscribe(cob, self._on_heartbeat)
            if index in _COMM or (index in _MAPPING and sub == 0):
                self._configure(i)

    def _configure(self, i: int) -> None:
        """The drive's PDOs from its objects (after a write to them)."""
        v = self.values[i]
        for table, comm, mapping in ((self._rx[i], 0x1400, 0x1600), (self._tx[i], 0x1800, 0x1A00)):
            for k, pdo in table.items():
                cob = v[(comm + k - 1, 1)]
                pdo.cob, pdo.valid, pdo.trans = cob & 0x7FF, not cob & 0x80000000, v[(comm + k - 1, 2)]
                n = v[(mapping + k - 1, 0)]
                pdo.remap([((e >> 16) & 0xFFFF, (e >> 8) & 0xFF)
                           for e in (v[(mapping + k - 1, s)] for s in range(1, n + 1))])
        for cob, (j, _) in list(self._subscribed.items()):
            if j == i:
                self.network.unsubscribe(cob)
                del self._subscribed[cob]
        for k, pdo in self._rx[i].items():
            if pdo.valid and pdo.entries:
                self._subscribed[pdo.cob] = (i, k)
                self.network.subscribe(pdo.cob, self._on_rpdo)

    # --- the bus -----------------------------------------------------------------------------
    def _on_rpdo(self, can_id, data, timestamp) -> None:
        i, k = self._subscribed.get(can_id, (None, None))
        if i is None:
            return
        pdo = self._rx[i][k]
        if len(data) < pdo.struct.size or self.nodes[i].nmt.state != "OPERATIONAL":
            return   # PDOs only in OPERATIONAL (CiA 301)
        with self._lock:
            self._latched[i].update(zip(pdo.entries, pdo.struct.unpack_from(bytes(data))))

    def _on_heartbeat(self, can_id, data, timestamp) -> None:
        with self._lock:
            came = self._stamp(timestamp)
            for i, v in enumerate(self.values):
                consumer = v[(0x1016, 1)]
                if consumer and 0x700 + ((consumer >> 16) & 0x7F) == can_id:
                    self._hb_last[i] = came

    def _on_sync(self, can_id, data, timestamp) -> None:
        with self._lock:
            operational = [n.nmt.state == "OPERATIONAL" for n in self.nodes]
            if not any(operational):
                return
            self._new_session()
            for i, d in enumerate(self.drives):   # 1. the RPDO latched with this SYNC
                v = self.values[i]
                received = bool(self._latched[i])
                v.update(self._latched[i])
                self._latched[i].clear()
                if d.state in _BRAKING:   # a stop that began between SYNCs (a watcher's): its ramp from now
                    self._brake(i, d)
                d.tick(self.rig.time)
                if received:   # a controlword is a command when it arrives (none: the state holds)
                    d.command(v[(0x6040, 0)])
            self._timers_at_sync()
            held = self._held
            if held:   # the bring-up, held (BusDrives): the encoders as they stand, no analog sample
                counts, reading = self.rig.counts().tolist(), None
            else:
                counts, _ = self.rig.sample()           # 2. the inputs, sampled at the SYNC
                if self.on_sample is not None:
                    self.on_sample(self.rig)
                counts = counts.tolist()
                reading = self.rig.tension_reading().tolist()
            self.cycles += 1
            self.pdo_syncs += 1
            servo = self.boards.servo
            for i, (node, d) in enumerate(zip(self.nodes, self.drives)):
                v = self.values[i]
                current = servo.current[i] if servo else 0.0
                if reading is not None:
                    self._check_faults(i, node, d, False, counts[i])
                    self._analog(i, reading[i])
                v[(0x6041, 0)] = d.statusword & ~(0 if d.enabled else SW_FOLLOWS)
                v[(0x6064, 0)] = counts[i]
                v[(0x606C, 0)] = int(round((servo.speed[i] if servo else 0.0) * 60 / (2 * math.pi)))
                v[(0x6077, 0)] = int(max(-32768, min(32767, round(current * v[(0x3001, 5)] / v[(0x6076, 0)] * 1000))))
                if not operational[i]:   # a drive that is not sends no PDO
                    continue
                for pdo in self._tx[i].values():
                    if pdo.valid and pdo.entries and 1 <= pdo.trans <= 240 and self.pdo_syncs % pdo.trans == 0:
                        self.network.send_message(pdo.cob, pdo.struct.pack(*(v[e] for e in pdo.entries)))
            self._heartbeats_at_sync()
            self._period_commands()   # 3. the coming period under the latched targets
            if not (self.own_clock or held):
                self.boards.run_period()

    def _power_on(self, rig: Rig) -> None:
        super()._power_on(rig)
        self._ramp = [None] * len(self.ids)
        if not self.own_clock:   # the consumer watches again from the next heartbeat, on the new clock
            self._hb_last = [None] * len(self.ids)

    def _period_commands(self) -> None:
        """Each drive's latched target for the coming period: CSV's velocity or CST's current; a
        quick stop or fault reaction brakes on the velocity loop down its ramp; off, the motor
        free-wheels. Its motor data (0x3001) to its current loop and I2t."""
        servo = self.boards.servo
        for i, d in enumerate(self.drives):
            v = self.values[i]
            servo.nominal_A[i], servo.peak_A[i] = v[(0x3001, 1)] / 1000.0, v[(0x3001, 2)] / 1000.0
            servo.tau_s[i] = v[(0x3001, 4)] / 10.0
            if d.enabled:
                self._ramp[i] = None
                kind = _KIND_OF_MODE.get(v[(0x6060, 0)])
                target = (v[(0x60FF, 0)] * self._rpm_to_cmd if kind == VELOCITY else
                          v[(0x6071, 0)] / 1000.0 * v[(0x6076, 0)] / v[(0x3001, 5)] / self._stall_A)
                self.boards.latch(i, kind, target)
            elif d.state in _BRAKING:
                self.boards.latch(i, VELOCITY, self._brake(i, d) * self._rpm_to_cmd)
            else:
                self._ramp[i] = None
                self.boards.latch(i, None, 0.0)

    def _brake(self, i: int, d: Drive402) -> float:
        """Drive i's velocity target [rpm] on its braking ramp: from the speed it had when the quick
        stop (or fault reaction) began, down to 0 at 0x6085 rpm/s (0x6084 with 0x605A 1 or 5); the
        state machine's braking time (Drive402's RAMP_S, per drive) is how long that takes."""
        now = self.rig.time
        if self._ramp[i] is None:
            v = self.values[i]
            slow = d.state == "QUICK STOP ACTIVE" and d.quick_stop_option in (1, 5)
            decel = float(v[(0x6084, 0)] if slow else v[(0x6085, 0)])
            start = self.boards.servo.speed[i] * 60 / (2 * math.pi)
            self._ramp[i] = (now, start, decel)
            d.RAMP_S = abs(start) / decel
        t0, start, decel = self._ramp[i]
        return math.copysign(max(0.0, abs(start) - decel * (now - t0)), start)

    def _check_faults(self, i, node, d, saturated: bool, counts: int) -> None:
        """Drive i's own protection at a SYNC, as an EPOS4 has it in CSV and CST: its software
        position limit, once 0x607D is written (min < max), faults it outside (EMCY 0x8A82). Its
        current is derated by I2t (ServoDrives), never faulted at its limit."""
        v = self.values[i]
        low, high = v[(0x607D, 1)], v[(0x607D, 2)]
        if d.enabled and low < high and not low <= counts <= high:
            d.fault()
            self.position_limit_faults += 1
            node.emcy.send(epos4.EMCY_POSITION_LIMIT, 0x20)

    def _watch_once(self, now: float) -> float:
        """The heartbeat consumer: a drive whose host heartbeat is older than its consumer time
        (on the timers' clock) acts per 0x6007. Returns how long to sleep until the next check
        could matter."""
        wait = self.WATCH_S
        for i, (node, d) in enumerate(zip(self.nodes, self.drives)):
            consumer = self.values[i][(0x1016, 1)]
            timeout, last = (consumer & 0xFFFF) / 1000.0, self._hb_last[i]
            if not (d.enabled and timeout > 0 and last is not None):
                continue
            left = last + timeout - now
            if left >= 0:
                wait = min(wait, left + 1e-4)
                continue
            option = self.values[i][(0x6007, 0)]
            self.heartbeat_reaction[i] = (epos4.ABORT_OPTIONS[option], now - last)
            self._hb_last[i] = None
            if option == 1:
                d.fault()
                node.emcy.send(epos4.EMCY_HEARTBEAT, 0x10)
            elif option == 2:
                d.state = "SWITCH ON DISABLED"
            elif option == 3:
                d.quick_stop()
        return wait
