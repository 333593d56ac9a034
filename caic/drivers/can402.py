"""CiA 402 cable drives over CAN: canopen's BaseNode402 on a python-can bus.

Set-up by SDO (the drive's tension and travel scales, its RPDO timeout, cyclic synchronous torque
mode), NMT to OPERATIONAL, the 402 state machine to OPERATION ENABLED, then per cycle: the RPDOs
(controlword, target torque) and a SYNC; each drive answers with TPDO1 (statusword, position,
cable tension) and, every 10th SYNC, TPDO2 (velocity, torque); see devices/caic_drive.eds (the
drive's object dictionary and PDO mapping) and devices/caic_drive.dbc (the traffic, for tools). A fault stops the run in a defined way: an EMCY, a
missing heartbeat, or a drive leaving OPERATION ENABLED raises LinkError naming the node and the
code, after every drive has been commanded to quick stop.
"""
from __future__ import annotations

import logging
import pathlib
import struct
import threading
import time

import can
import canopen
import numpy as np
from canopen.profiles.p402 import BaseNode402

from caic.drivers import Feedback, FeedbackTimeout, Link, LinkError, describe

EDS = pathlib.Path(__file__).resolve().parent / "devices" / "caic_drive.eds"  # the drive, CiA 306
log = logging.getLogger("caic.can")
CW_ENABLE, CW_QUICK_STOP = 0x0F, 0x02
# the byte layouts of the EDS's PDO mappings, for both ends of the wire (struct formats)
RPDO1 = struct.Struct("<Hh")   # 1600: controlword, target torque [per mille]
TPDO1 = struct.Struct("<HiH")  # 1A00: statusword, position actual [counts], cable tension [code]
TPDO2 = struct.Struct("<ih")   # 1A01: velocity actual [counts/s], torque actual [per mille]
CST = 10  # modes of operation: cyclic synchronous torque


def open_bus(bus_kwargs: dict) -> can.BusABC:
    """A python-can bus from keyword arguments (interface=, channel=, bitrate=, ...), or the
    user's can.conf with none; LinkError naming them when it cannot be opened."""
    try:
        return can.Bus(**bus_kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise LinkError(f"cannot open the CAN bus {bus_kwargs or '(can.conf)'}: {describe(exc)}") from exc


class CanLink(Link):
    def __init__(self, bus: can.BusABC | None = None, node_ids=(1, 2, 3), eds=EDS,
                 heartbeat_timeout: float = 0.5, rpdo_timeout_ms: int = 100,
                 sync_during_bringup: float = 0.01, **bus_kwargs):
        """bus: an injected python-can bus; without one, a bus is built from python-can keyword
        arguments (interface=, channel=, bitrate=, ...) or, with none given, the user's can.conf."""
        if bus is None:
            bus = open_bus(bus_kwargs)
        self.ids = tuple(node_ids)
        self.n = len(self.ids)
        logging.getLogger("canopen.profiles.p402").setLevel(logging.ERROR)  # op mode is set by SDO
        self.network = canopen.Network(bus)
        self.nodes = [BaseNode402(nid, canopen.import_od(str(eds), nid)) for nid in self.ids]
        for node in self.nodes:
            self.network.add_node(node)
        self.heartbeat_timeout = heartbeat_timeout
        self.rpdo_timeout_ms = rpdo_timeout_ms
        self._bringup_period = sync_during_bringup
        self._lock = threading.Lock()  # the notifier thread (bring-up, close) against the cycle
        self._got = set()   # node ids whose TPDO1 arrived since the last SYNC
        self._values = {}
        self._fault = None
        self._last_hb = {}
        self.m_per_count = None
        self.N_per_code = None
        self.opened = False
        self._bus_ok = True  # False once the bus itself failed: nothing more is sent on it
        self._rpdo_cob = []  # the drives' RPDO1 COB-IDs, once read from the EDS
        self.pump = None  # lock-step with the drives in this thread: read() runs them first

    # --- callbacks (the network's notifier thread) ----------------------------------------------
    def _on_tpdo(self, nid, which, pdo_map):
        # the layouts of the EDS: 1A00 (statusword, position, tension) every SYNC, 1A01 (velocity,
        # torque) every 10th; a cycle waits for TPDO1 of every drive
        if which == 1:
            sw, pos, tension = TPDO1.unpack_from(pdo_map.data)
            vals = {0x6041: sw, 0x6064: pos, 0x2100: tension}
        else:
            vel, torque = TPDO2.unpack_from(pdo_map.data)
            vals = {0x606C: vel, 0x6077: torque}
        with self._lock:
            self._values.update({(nid, index): v for index, v in vals.items()})
            if which == 1:
                self._got.add(nid)

    def _on_emcy(self, nid, err):
        with self._lock:
            if err.code != 0 and self._fault is None:
                self._fault = f"node {nid}: EMCY 0x{err.code:04X} ({err.get_desc() or 'drive fault'})"
                log.error(self._fault)

    def _on_heartbeat(self, nid, state):
        self._last_hb[nid] = time.monotonic()

    # --- Link -------------------------------------------------------------------------------------
    def open(self) -> None:
        """Brings the drives up; a drive that does not answer raises LinkError naming it and the step."""
        self._step = "connecting to the bus"
        try:
            self.network.connect()
            self._bring_up()
        except LinkError:
            raise
        except (canopen.nmt.NmtError, canopen.SdoAbortedError, canopen.SdoCommunicationError, RuntimeError,
                ValueError, can.CanError, OSError) as exc:
            # drives already enabled are stopped too: a failed bring-up leaves nothing pulling
            raise self._fail(f"bring-up failed {self._step}: {describe(exc)}") from exc

    def _bring_up(self) -> None:
        for node in self.nodes:
            nid = node.id
            node.tpdo.read(from_od=True)
            node.rpdo.read(from_od=True)
            node.setup_402_state_machine(read_pdos=False)
            node.tpdo[1].add_callback(lambda m, nid=nid: self._on_tpdo(nid, 1, m))
            node.tpdo[2].add_callback(lambda m, nid=nid: self._on_tpdo(nid, 2, m))
            node.emcy.add_callback(lambda e, nid=nid: self._on_emcy(nid, e))
            node.nmt.add_heartbeat_callback(lambda s, nid=nid: self._on_heartbeat(nid, s))
        for node in self.nodes:
            self._step = f"at node {node.id}: waiting 2 s for its heartbeat (is it powered, on the bus, id {node.id}?)"
            node.nmt.wait_for_heartbeat(timeout=2.0)
            self._step = f"at node {node.id}: SDO set-up (0x6060 mode, 0x2103 RPDO timeout)"
            node.sdo[0x6060].raw = CST
            node.sdo[0x2103].raw = self.rpdo_timeout_ms
        # each drive's own scales (n,): travel per count, tension per ADC code
        self._step = "reading the drives' scales (0x2101, 0x2102)"
        self.m_per_count = np.array([n.sdo[0x2102].raw for n in self.nodes])
        self.N_per_code = np.array([n.sdo[0x2101].raw for n in self.nodes])
        for node in self.nodes:
            node.rpdo[1]["Target torque"].raw = 0
        self._rpdo_cob = [node.rpdo[1].cob_id for node in self.nodes]
        self._step = "switching the network to OPERATIONAL"
        self.network.nmt.state = "OPERATIONAL"
        time.sleep(0.05)
        # canopen's 402 state machine sets the controlword in the (synchronous) RPDO and waits for
        # statuswords, which come on SYNC: keep RPDOs and SYNC running while it does
        for node in self.nodes:
            node.rpdo[1].start(self._bringup_period)
        self.network.sync.start(self._bringup_period)
        try:
            for node in self.nodes:
                self._step = f"at node {node.id}: 402 state machine to OPERATION ENABLED"
                node.state = "OPERATION ENABLED"
        finally:
            self.network.sync.stop()
            for node in self.nodes:
                node.rpdo[1].stop()
        for node in self.nodes:  # from here on the cycle decodes the TPDOs itself (_on_tpdo)
            for m in (node.tpdo[1], node.tpdo[2]):
                if node.on_TPDOs_update_callback in m.callbacks:
                    m.callbacks.remove(node.on_TPDOs_update_callback)
        # from here on the cycle's own thread reads the bus: one thread hand-off less per cycle
        self.network.notifier.stop(self.network.NOTIFIER_SHUTDOWN_TIMEOUT)
        self.network.notifier = None
        self._listener = self.network.listeners[0]
        self.opened = True
        self._step = "the first exchange"
        self.write(np.zeros(self.n))  # one exchange, so the first read has feedback

    def write(self, cmd) -> None:
        cmd = np.clip(np.asarray(cmd, dtype=float), -1.0, 1.0)
        with self._lock:
            self._got.clear()
        try:
            for cob, c in zip(self._rpdo_cob, cmd):
                self.network.send_message(cob, RPDO1.pack(CW_ENABLE, int(round(c * 1000))))
            self.network.sync.transmit()
        except (can.CanError, OSError) as exc:
            raise self._bus_failed(exc) from exc

    def read(self, timeout: float) -> Feedback:
        try:
            self._receive(timeout)
        except FeedbackTimeout:
            self._check_faults()  # drives that fell silent: a fault or a lost heartbeat says why
            raise
        except (can.CanError, OSError) as exc:
            raise self._bus_failed(exc) from exc
        values = self._check_faults()
        states = []
        for node in self.nodes:
            sw = values[(node.id, 0x6041)]
            state = next((s for s, (mask, bits) in canopen.profiles.p402.State402.SW_MASK.items()
                          if sw & mask == bits), "UNKNOWN")
            states.append(state)
            if state != "OPERATION ENABLED":
                raise self._fail(f"node {node.id}: left OPERATION ENABLED (statusword 0x{sw:04X}, {state})")
        counts = np.array([values[(nid, 0x6064)] for nid in self.ids], dtype=np.int64)
        codes = np.array([values[(nid, 0x2100)] for nid in self.ids], dtype=float)
        return Feedback(counts, codes * self.N_per_code, tuple(states))

    def _check_faults(self) -> dict:
        """Raises LinkError (after the quick stop) for an EMCY or a heartbeat older than the
        timeout; returns the latest TPDO values."""
        with self._lock:
            fault = self._fault
            values = dict(self._values)
        if fault is not None:
            raise self._fail(fault, logged=True)
        now = time.monotonic()
        for nid in self.ids:
            if now - self._last_hb.get(nid, now) > self.heartbeat_timeout:
                raise self._fail(f"node {nid}: heartbeat missing for more than {self.heartbeat_timeout:g} s")
        return values

    def _receive(self, timeout: float) -> None:
        """Dispatches frames until TPDO1 of every drive is in (or a fault), then whatever else is
        queued; FeedbackTimeout past the deadline."""
        need = set(self.ids)
        deadline = time.monotonic() + timeout
        bus = self.network.bus
        while not need <= self._got and self._fault is None:
            left = deadline - time.monotonic()
            if left <= 0:
                # the deadline passed: take what has arrived meanwhile (this process may have been
                # the one held up) before calling the feedback missing
                while not need <= self._got and (msg := bus.recv(0)) is not None:
                    self._listener.on_message_received(msg)
                if need <= self._got:
                    break
                missing = sorted(need - self._got)
                raise FeedbackTimeout(f"no feedback from node(s) {missing} within {timeout * 1e3:.0f} ms")
            if self.pump is not None:
                self.pump()
            msg = bus.recv(left)
            if msg is not None:
                self._listener.on_message_received(msg)  # canopen's dispatch, in this thread
        while (msg := bus.recv(0)) is not None:  # and whatever else is queued: EMCY, heartbeats
            self._listener.on_message_received(msg)

    def _fail(self, msg: str, logged: bool = False) -> LinkError:
        """The defined stop: quick stop on every drive, the reason logged, the error to raise."""
        self._stop_all()
        if not logged:
            log.error(msg)
        return LinkError(msg)

    def _bus_failed(self, exc: BaseException) -> LinkError:
        err = self._fail(f"CAN bus failed: {describe(exc)}")
        self._bus_ok = False
        return err

    def _stop_all(self) -> None:
        """Quick stop on every drive (RPDO with the quick-stop controlword and a SYNC)."""
        if not self._bus_ok or not self._rpdo_cob:
            return
        try:
            for cob in self._rpdo_cob:
                self.network.send_message(cob, RPDO1.pack(CW_QUICK_STOP, 0))
            self.network.sync.transmit()
        except (can.CanError, OSError) as exc:  # the bus itself may be what failed
            self._bus_ok = False
            log.error("quick stop not sent (the drives stop on their own after %d ms without RPDOs): %s",
                      self.rpdo_timeout_ms, describe(exc))

    def close(self) -> None:
        if self.opened:
            self._stop_all()
            self.opened = False
            if self._bus_ok:
                self.network.notifier = can.Notifier(self.network.bus, self.network.listeners, 1.0)
        if self._bus_ok:
            try:
                self.network.nmt.state = "PRE-OPERATIONAL"
            except (can.CanError, OSError, RuntimeError):  # RuntimeError: never connected
                pass
        self.network.disconnect()
