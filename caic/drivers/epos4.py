"""A maxon EPOS4 per cable over CAN, the host running AIC and force loop (force_loop "host"): the
drive's own loops do the rest, cyclic synchronous velocity (CSV, the drive's velocity PI around its
current loop: the host's force loop commands motor speed) or torque (CST, a current source).

Only objects an EPOS4 has (caic.protocol.epos4, its object list with the source): in
PRE-OPERATIONAL the host downloads its PDO mapping (disable, map, enable; caic.protocol.epos4's
layouts: transmission types 1 and 10 where the drive ships 255, no TPDO inhibit time where it ships
1 ms) and reads every entry back, writes 0x1017 (each drive's heartbeat, 100 ms: the drive ships
none), reads 0x1005 (the SYNC COB-ID, const 0x80 on the drive), writes 0x60C2 (the control period),
0x605A (quick stop option), 0x6007 (what the drive does when this host falls silent) and 0x1016:01
(it consumes this host's heartbeat, which the link produces from open to close: that replaces the
project board's RPDO watchdog; a thread sends it every host_heartbeat_ms of wall time, and the
cycle every host_heartbeat_ms of cycle time, so that a drive whose timers count the plant's time,
as an emulated one in lock-step does, hears it at that period whatever the plant's speed; in
lock-step in one thread, `on_cycle_clock`, the cycle alone sends it: the bus then carries the same
frames every run), sets
0x6060 and reads 0x6061 back, and reads 0x6076 (the rated torque, the base of 0x6071; a CST
command is clipped to 0x6071's +-3750 per mille), writes 0x6085 (the quick stop deceleration its
quick stop and fault reaction brake down, the drive's 10000 rpm/s unless the run file says), and
where the run file asks for them: the analog input's zero (zero_analog: with the cables slack at
bring-up, 0x3163:01 written 0 and :02 10000, 0x3160:01 read ANALOG_ZERO_READS times, their mean
refused past ANALOG_ZERO_MAX_MV as a load rather than an offset, and 0x3163:01 written minus it,
so the drive reads 0 at no load: a real input reads tens of mV open, 25 N at 0.5 N/mV) and a
software position limit (0x607D, +-travel_limit_m around the drive's position at power-up: the
only travel check an EPOS4 has in CSV and CST). Nothing const or ro is written. The drive's
tuning (current and velocity loops, current limit) is the drive's own, as its commissioning left
it; the host reads 0x3001:02 for the record.

The host's commands are normalised (caic.drivers.VELOCITY, TORQUE): 1.0 is `full_scale_rpm` in
CSV and `torque_full_scale_mNm` in CST, from the run file with their derivation. The feedback's
units come from the run file too: `m_per_count` (the position's increments), `tension_N_per_mV`
and `tension_offset_mV` (the amplifier on analog input 1).
"""
from __future__ import annotations

import threading

import can
import numpy as np

from caic.drivers import DUTY, LinkError, TORQUE, VELOCITY
from caic.drivers.can402 import CanLink, common_args
from caic.protocol import epos4
from caic.protocol.cia402 import CW_ENABLE, CW_QUICK_STOP, SYNC_COB

HEARTBEAT_COB = 0x700   # + node id (CiA 301)
NMT_OPERATIONAL = 0x05
ANALOG_ZERO_READS = 8        # 0x3160:01 reads averaged for the input's zero (4.9 mV a code, 1.2 mV noise)
ANALOG_ZERO_MAX_MV = 200.0   # [mV] a zero reading past this is a load (100 N), not an input's offset (tens of mV)
QUICK_STOP_DECEL = 10000     # [rpm/s] 0x6085 as the drive ships it (Motor1.dcf)


class Epos4Link(CanLink):
    EMCY_MEANING = {}   # maxon's codes: canopen's class names (the firmware specification names each)
    TPDO1 = epos4.TPDO1

    @classmethod
    def from_run_file(cls, bus, cfg, *, period_s: float, board_gains: dict | None = None) -> Epos4Link:
        """The link a run file's [link] (profile "epos4") and [link.epos4] describe, on the host's
        bus (the force loop on the host: no board gains)."""
        e = cfg.epos4
        return cls(bus, mode=e.mode, m_per_count=e.m_per_count, tension_N_per_mV=e.tension_N_per_mV,
                   tension_offset_mV=e.tension_offset_mV, full_scale_rpm=e.full_scale_rpm,
                   torque_full_scale_mNm=e.torque_full_scale_mNm, host_node_id=e.host_node_id,
                   host_heartbeat_ms=e.host_heartbeat_ms, consumer_heartbeat_ms=e.consumer_heartbeat_ms,
                   abort_option=e.abort_option, quick_stop_decel_rpm_per_s=e.quick_stop_decel_rpm_per_s,
                   zero_analog=e.zero_analog, travel_limit_m=e.travel_limit_m, **common_args(cfg, period_s))

    def __init__(self, bus=None, *, node_ids, eds=None, mode: str = "csv",
                 m_per_count: float, tension_N_per_mV: float, tension_offset_mV: float = 0.0,
                 full_scale_rpm: float, torque_full_scale_mNm: float, host_node_id: int = 127,
                 host_heartbeat_ms: int = 50, consumer_heartbeat_ms: int = 150, abort_option: int = 3,
                 quick_stop_decel_rpm_per_s: int = QUICK_STOP_DECEL, zero_analog: bool = False,
                 travel_limit_m: float = 0.0, **kwargs):
        """eds: maxon's EDS of the drive, or None for the project's object list (the same objects).
        mode "csv" or "cst"; the heartbeat this host produces every host_heartbeat_ms (COB-ID
        0x700 + host_node_id), which each drive expects within consumer_heartbeat_ms, reacting
        per abort_option (0x6007: 1 fault, 2 disable voltage, 3 quick stop) when it does not come;
        quick_stop_decel_rpm_per_s (0x6085), zero_analog (0x3163 from the input at bring-up),
        travel_limit_m (0x607D; 0: none written, the drive has no travel check)."""
        if mode not in epos4.MODES:
            raise ValueError(f"mode: one of {', '.join(epos4.MODES)}, got {mode!r}")
        if kwargs.get("force_loop", "host") != "host":
            raise ValueError("force_loop: an EPOS4 runs no tension loop of its own; the force loop runs on the "
                             "host (force_loop 'host')")
        if abort_option not in epos4.ABORT_OPTIONS:
            raise ValueError(f"abort_option: one of {sorted(epos4.ABORT_OPTIONS)} (0x6007), got {abort_option!r}")
        if not 1 <= host_node_id <= 127 or host_node_id in node_ids:
            raise ValueError(f"host_node_id: 1..127 and not a drive's, got {host_node_id!r}")
        if not 0 < host_heartbeat_ms < consumer_heartbeat_ms <= 0xFFFF:
            raise ValueError(f"heartbeat: the host's period ({host_heartbeat_ms} ms) must be shorter than the "
                             f"drives' consumer time ({consumer_heartbeat_ms} ms)")
        if isinstance(quick_stop_decel_rpm_per_s, bool) or quick_stop_decel_rpm_per_s not in range(1, 2 ** 32):
            raise ValueError(f"quick_stop_decel_rpm_per_s: 1..4294967295 (0x6085), got {quick_stop_decel_rpm_per_s!r}")
        if not (np.isfinite(travel_limit_m) and travel_limit_m >= 0):
            raise ValueError(f"travel_limit_m: must be >= 0 (0: no software position limit), got {travel_limit_m!r}")
        for name, v in (("m_per_count", m_per_count), ("tension_N_per_mV", tension_N_per_mV),
                        ("full_scale_rpm", full_scale_rpm), ("torque_full_scale_mNm", torque_full_scale_mNm)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v!r}")
        travel_inc = int(round(travel_limit_m / m_per_count))
        if travel_inc > 2 ** 31 - 1:
            raise ValueError(f"travel_limit_m: {travel_limit_m} m is past 0x607D's INTEGER32 of increments")
        self.mode = mode
        self.command = VELOCITY if mode == "csv" else TORQUE
        self._mode_code, self._mode_label = epos4.MODES[mode], mode.upper()
        self.what = f"EPOS4 {self._mode_label} over CANopen"
        self._eds = eds
        super().__init__(bus, node_ids=node_ids, eds=eds, **kwargs)
        self.m_per_count = m_per_count
        self._N_per_mV, self._offset_mV = tension_N_per_mV, tension_offset_mV
        self._rpm, self._torque_mNm = full_scale_rpm, torque_full_scale_mNm
        self._per_mille = None   # per mille of 0x6076 per unit command, once 0x6076 is read
        self.host_node_id, self._hb_ms, self._consumer_ms = host_node_id, host_heartbeat_ms, consumer_heartbeat_ms
        self.abort_option = abort_option
        self._heartbeat = None
        # the cycle's own heartbeat: every this many writes (host_heartbeat_ms of cycle time)
        self._hb_every = max(1, int(host_heartbeat_ms / 1000.0 / kwargs.get("period_s", 0.01) + 1e-9))
        self._writes = 0
        self.current_limit_mA = None   # 0x3001:02 as read at bring-up, per drive
        self.quick_stop_decel = quick_stop_decel_rpm_per_s
        self.zero_analog = zero_analog
        self.analog_zero_mV = []   # per drive: the input's mean reading at bring-up, when zeroed
        self._travel_inc = travel_inc

    def _object_dictionary(self, eds, nid: int):
        return epos4.object_dictionary(nid) if eds is None else super()._object_dictionary(eds, nid)

    def _quick_stop_frame(self) -> bytes:
        return epos4.RPDO1.pack(CW_QUICK_STOP, 0, 0)

    def _tension_N(self, readings: np.ndarray) -> np.ndarray:
        return (readings - self._offset_mV) * self._N_per_mV

    def _frames(self, cmd, kind: str) -> list:
        c = np.clip(np.asarray(cmd, dtype=float), -1.0, 1.0)
        if kind == VELOCITY:
            return [epos4.RPDO1.pack(CW_ENABLE, int(round(x * self._rpm)), 0) for x in c]
        top = epos4.TORQUE_LIMIT_PER_MILLE   # 0x6071's limits on the drive
        return [epos4.RPDO1.pack(CW_ENABLE, 0, int(np.clip(round(x * self._per_mille), -top, top))) for x in c]

    def write(self, cmd, kind: str = DUTY) -> None:
        """This cycle's commands (CanLink.write), after this host's heartbeat every
        host_heartbeat_ms of cycle time."""
        self._writes += 1
        if self._writes % self._hb_every == 0:
            try:
                self.network.send_message(HEARTBEAT_COB + self.host_node_id, bytes([NMT_OPERATIONAL]))
            except (can.CanError, OSError) as exc:
                raise self._bus_failed(exc) from exc
        super().write(cmd, kind)

    def _map(self, pdo, layout, trans_type: int) -> None:
        pdo.clear()
        for index, sub, _ in layout:
            pdo.add_variable(index, sub)
        pdo.trans_type = trans_type   # the drive ships 255 (event-driven): this host's are synchronous
        if pdo.com_record.od.index >= 0x1800:
            pdo.inhibit_time = 0      # none between synchronous TPDOs (the drive ships 10: 1 ms)
        pdo.enabled = True

    def _configure_pdos(self, node) -> None:
        """The PDO layouts this host speaks (caic.protocol.epos4); the other PDOs off."""
        node.rpdo.read(from_od=True)
        node.tpdo.read(from_od=True)
        for k, pdo in node.rpdo.map.items():
            if k > 1:
                pdo.clear()
                pdo.enabled = False
        for k, pdo in node.tpdo.map.items():
            if k > 2:
                pdo.clear()
                pdo.enabled = False
        self._map(node.rpdo[1], epos4.RPDO1_MAP, 1)
        self._map(node.tpdo[1], epos4.TPDO1_MAP, 1)
        self._map(node.tpdo[2], epos4.TPDO2_MAP, epos4.TPDO2_EVERY)

    def _start_producing(self) -> None:
        """The host's heartbeat, consumed by every drive from here on (CiA 301: a consumer starts
        watching with the first heartbeat it receives)."""
        for node in self.nodes:   # the drive ships 0x1017 = 0: no heartbeat until a host asks for one
            self._step = (f"at node {node.id}: writing 0x1017 (producer heartbeat time, "
                          f"{epos4.PRODUCER_HEARTBEAT_MS} ms)")
            node.sdo[0x1017].raw = epos4.PRODUCER_HEARTBEAT_MS
        self._step = "starting this host's heartbeat"
        self._heartbeat = self.network.bus.send_periodic(
            can.Message(arbitration_id=HEARTBEAT_COB + self.host_node_id, data=[NMT_OPERATIONAL],
                        is_extended_id=False), self._hb_ms / 1000.0)
        self.current_limit_mA = []
        self.analog_zero_mV = []

    def _stop_heartbeat_thread(self) -> None:
        """The heartbeat thread stopped, and done: python-can's cyclic task stops without waiting
        for its thread, which may be about to send one more."""
        task, self._heartbeat = self._heartbeat, None
        if task is None:
            return
        try:
            task.stop()
        except Exception:   # noqa: BLE001 - a bus already gone has no task to stop
            pass
        thread = getattr(task, "thread", None)   # python-can's ThreadBasedCyclicSendTask
        if thread is not None and thread is not threading.current_thread():
            thread.join(self._hb_ms / 1000.0 + 1.0)

    def on_cycle_clock(self, on: bool) -> None:
        """CanLink.on_cycle_clock; lock-step: this host's heartbeat from the cycle alone (every
        host_heartbeat_ms of cycle time), its thread of the wall clock stopped."""
        super().on_cycle_clock(on)
        if on:
            self._stop_heartbeat_thread()

    def _sync_cob(self, node) -> None:
        """0x1005 is const on an EPOS4 (0x80): read and checked, never written."""
        cob = node.sdo[0x1005].raw
        if cob & 0x7FF != SYNC_COB:
            raise LinkError(f"node {node.id}: 0x1005 (COB-ID SYNC) reads 0x{cob:08X}, this host sends SYNC on "
                            f"0x{SYNC_COB:03X}")

    def _set_up_node(self, node) -> None:
        """What a drive does without this host (0x6007), whose heartbeat it consumes (0x1016:01),
        its rated torque (0x6076, the base of 0x6071) and current limit (0x3001:02)."""
        self._step = f"at node {node.id}: SDO set-up (0x6007 abort connection, 0x1016 heartbeat consumer)"
        node.sdo[0x6007].raw = self.abort_option
        node.sdo[0x1016][1].raw = (self.host_node_id << 16) | self._consumer_ms
        self._step = f"at node {node.id}: reading 0x6076 (motor rated torque) and 0x3001:02 (current limit)"
        rated = node.sdo[0x6076].raw
        if rated <= 0:
            raise LinkError(f"node {node.id}: 0x6076 (motor rated torque) reads {rated}: the drive's motor "
                            f"data are not set")
        per_mille = self._torque_mNm * 1e6 / rated   # [uNm] / [uNm] * 1000
        if self._per_mille is not None and abs(per_mille - self._per_mille) > 1e-9 * per_mille:
            raise LinkError(f"node {node.id}: 0x6076 = {rated} uNm differs from the other drives'")
        self._per_mille = per_mille
        self.current_limit_mA.append(node.sdo[0x3001][2].raw)
        self._step = f"at node {node.id}: writing 0x6085 (quick stop deceleration, {self.quick_stop_decel} rpm/s)"
        node.sdo[0x6085].raw = self.quick_stop_decel
        if self._travel_inc:
            self._step = f"at node {node.id}: writing 0x607D (software position limit, +-{self._travel_inc} inc)"
            node.sdo[0x607D][1].raw = -self._travel_inc
            node.sdo[0x607D][2].raw = self._travel_inc
        if self.zero_analog:
            self._zero_analog(node)

    def _zero_analog(self, node) -> None:
        """Analog input 1's zero, the cable slack: adjustment cleared, the input read
        ANALOG_ZERO_READS times, minus their mean written to 0x3163:01."""
        self._step = f"at node {node.id}: zeroing analog input 1 (0x3163, 0x3160:01)"
        node.sdo[0x3163][1].raw = 0
        node.sdo[0x3163][2].raw = 10000
        mean = sum(node.sdo[0x3160][1].raw for _ in range(ANALOG_ZERO_READS)) / ANALOG_ZERO_READS
        if abs(mean) > ANALOG_ZERO_MAX_MV:
            raise LinkError(f"node {node.id}: analog input 1 reads {mean:.0f} mV at bring-up, past the "
                            f"{ANALOG_ZERO_MAX_MV:.0f} mV an input's offset can be: a load on the cable "
                            f"({mean * self._N_per_mV:.0f} N)? Slacken it, or set zero_analog = false")
        node.sdo[0x3163][1].raw = -int(round(mean))
        self.analog_zero_mV.append(mean)

    def _after_set_up(self) -> None:
        for node in self.nodes:
            node.rpdo[1]["Controlword"].raw = 0

    def _check_mapping(self, node) -> None:
        """Every entry of the PDOs this host uses, read back (CanLink._read_back): the counts, the
        entries and transmission types downloaded, each COB-ID enabled."""
        want = {}
        for comm, mapping, layout, trans in ((0x1400, 0x1600, epos4.RPDO1_MAP, 1),
                                            (0x1800, 0x1A00, epos4.TPDO1_MAP, 1),
                                            (0x1801, 0x1A01, epos4.TPDO2_MAP, epos4.TPDO2_EVERY)):
            want.update({(mapping, 0): (len(layout), None), (comm, 2): (trans, None), (comm, 1): (0, self.PDO_VALID),
                         **{(mapping, k): (epos4.mapping_entry(*e), None) for k, e in enumerate(layout, 1)}})
            if comm >= 0x1800:
                want[(comm, 3)] = (0, None)   # no inhibit time
        self._read_back(node, want)

    def close(self) -> None:
        if self.opened:
            self._stop_all()
            self.opened = False
        self._stop_heartbeat_thread()   # after the quick stop: the drives saw this host to the end
        super().close()
