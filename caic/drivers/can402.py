"""CiA 402 cable drives over CAN: canopen's BaseNode402 on a python-can bus.

Set-up by SDO in PRE-OPERATIONAL (a drive heard in another NMT state, as a master killed mid-run
leaves it, is sent there by NMT first; then the PDO mapping downloaded and read back, the SYNC COB-ID, the
interpolation period 0x60C2, cyclic synchronous torque mode and its display 0x6061 read back, the
drive's tension and travel scales, its RPDO timeout, and with force_loop "board" the gains of
each board's tension loop), NMT to OPERATIONAL, the 402 state machine to OPERATION ENABLED (one
step a SYNC, the same SYNCs every bring-up), then per cycle: the RPDOs (controlword, mode, target
torque or target tension) and a SYNC; each drive answers with TPDO1 (statusword, position, cable
tension) and, every 10th SYNC, TPDO2 (velocity, torque); see caic.protocol.cia402 and its
devices/caic_drive.eds (the drive's object dictionary and PDO mapping) and caic_drive.dbc (the
traffic, for tools). A fault stops the run in a defined way: an EMCY, a missing heartbeat, or a
drive leaving OPERATION ENABLED raises LinkError naming the node and the code, after every drive
has been commanded to quick stop.
"""
from __future__ import annotations

import logging
import threading
import time

import can
import canopen
import numpy as np
from canopen.profiles.p402 import BaseNode402, State402

from caic.drivers import DUTY, FORCE_LOOPS, Feedback, FeedbackTimeout, Link, LinkError, describe
from caic.protocol import check_loop_gains
from caic.protocol.cia402 import (CST, CW_ENABLE, CW_QUICK_STOP, EDS, LOOP_GAINS, LOOP_OBJECTS,
                                  PDO_OBJECTS, RPDO1, SW_FOLLOWS, SYNC_COB, TENSION_MAX_N, TENSION_MODES,
                                  TENSION_UNIT_N, TPDO1, Feed, dispatch_pending, interpolation_period,
                                  state_of)
from caic.stop import STOP, Terminated

log = logging.getLogger("caic.can")


def open_bus(bus_kwargs: dict) -> can.BusABC:
    """A python-can bus from keyword arguments (interface=, channel=, bitrate=, ...), or the
    user's can.conf with none; LinkError naming them when it cannot be opened. A socketcand server
    is reached once first (python-can's client retries for 10 s, logging every attempt)."""
    if bus_kwargs.get("interface") == "socketcand":
        import socket
        where = (bus_kwargs.get("host", "127.0.0.1"), int(bus_kwargs.get("port", 29536)))
        try:
            socket.create_connection(where, timeout=1.0).close()
        except OSError as exc:
            raise LinkError(f"cannot reach the socketcand server at {where[0]}:{where[1]} (is `caic hub` "
                            f"running there?): {describe(exc)}") from None
    try:
        if bus_kwargs.get("interface") == "socketcand":
            return _socketcand_bus(**{k: v for k, v in bus_kwargs.items() if k != "interface"})
        if bus_kwargs.get("interface") == "udp_multicast":   # caic.drivers.multicast: without its own frames
            from caic.drivers.multicast import multicast_bus
            return multicast_bus(**bus_kwargs)
        return can.Bus(**bus_kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
        raise LinkError(f"cannot open the CAN bus {bus_kwargs or '(can.conf)'}: {describe(exc)}") from exc


def _socketcand_bus(**kwargs) -> can.BusABC:
    """python-can's socketcand client, but one that sees the server go. The stock client reads an
    orderly end of the TCP connection (recv() giving b"") as "no frame" and returns at once, so
    every reader polling it spins at full CPU for ever (README, `caic hub`). This one raises
    can.CanOperationError there, as for a reset connection: the link then stops as for any bus
    that fails."""
    import select
    import socket

    from can.interfaces.socketcand import SocketCanDaemonBus

    class Socketcand(SocketCanDaemonBus):
        def _recv_internal(self, timeout):
            msg, filtered = super()._recv_internal(timeout)
            if msg is None and self._closed_by_peer():
                raise can.CanOperationError("the socketcand server closed the connection")
            return msg, filtered

        def _closed_by_peer(self) -> bool:
            sock = self._SocketCanDaemonBus__socket   # the stock client's own socket
            try:
                ready, _, _ = select.select([sock], [], [], 0)
                return bool(ready) and sock.recv(1, socket.MSG_PEEK) == b""
            except (OSError, ValueError):   # reset, or closed on this side
                return True

    return Socketcand(**kwargs)


class CanLink(Link):
    def __init__(self, bus: can.BusABC | None = None, node_ids=(1, 2, 3), eds=EDS,
                 heartbeat_timeout: float = 0.5, rpdo_timeout_ms: int = 100,
                 sync_during_bringup: float = 0.05, force_loop: str = "host",
                 board_gains: dict | None = None, period_s: float = 0.01, quick_stop_option: int = 6,
                 **bus_kwargs):
        """bus: an injected python-can bus; without one, a bus is built from python-can keyword
        arguments (interface=, channel=, bitrate=, ...) or, with none given, the user's can.conf.
        force_loop "board": the boards run their tension loops (modes -1, -2) with board_gains
        {kind: {gain: value}} (kinds "tension", "pretension"; gains caic.protocol.cia402.LOOP_GAINS),
        written to each board's 0x2111 and 0x2112 at bring-up."""
        if force_loop not in FORCE_LOOPS:
            raise ValueError(f"force_loop: one of {', '.join(FORCE_LOOPS)}, got {force_loop!r}")
        self.force_loop = force_loop
        self._board_gains = check_loop_gains(board_gains) if force_loop == "board" else {}
        self._interpolation = interpolation_period(period_s)   # 0x60C2: the SYNC period the drives expect
        if isinstance(quick_stop_option, bool) or quick_stop_option not in range(9):
            raise ValueError(f"quick_stop_option: a CiA 402 option code 0..8, got {quick_stop_option!r}")
        self.quick_stop_option = quick_stop_option
        if bus is None:
            bus = open_bus(bus_kwargs)
        self.ids = tuple(node_ids)
        self.n = len(self.ids)
        logging.getLogger("canopen.profiles.p402").setLevel(logging.ERROR)  # op mode is set by SDO
        # no Network.connect(): this link owns the reading. During bring-up and close a notifier
        # thread feeds canopen (Feed -> Network.notify); per cycle the cycle's own thread does.
        self.network = canopen.Network(bus)
        self._reader = None
        self.nodes = [BaseNode402(nid, self._object_dictionary(eds, nid)) for nid in self.ids]
        for node in self.nodes:
            self.network.add_node(node)
        self.heartbeat_timeout = heartbeat_timeout
        self.rpdo_timeout_ms = rpdo_timeout_ms
        # [s] the shortest interval between the SYNCs of the walk to OPERATION ENABLED
        # (_walk_to_enabled): it only sets how fast that goes, one step a SYNC; at 10 ms the drives of
        # a machine at load average 18 (2 cores) fell seconds behind canopen's own walk
        self._bringup_period = sync_during_bringup
        self._lock = threading.Lock()  # the notifier thread (bring-up, close) against the cycle
        self._got = set()   # node ids whose TPDO1 arrived since the last SYNC
        self._tpdo1 = {}    # node id -> (statusword, position [counts], tension [code])
        self._fault = None
        self._last_hb = {}
        self.m_per_count = None
        self.N_per_code = None
        self.opened = False
        self._bus_ok = True  # False once the bus itself failed: nothing more is sent on it
        self._rpdo_cob = []  # the drives' RPDO1 COB-IDs, once read from the EDS
        self.pump = None  # lock-step with the drives in this thread: read() runs them first
        self.period_s = period_s
        self._cycle_s = None   # this link's clock on the cycles' time (on_cycle_clock), else None: the wall's

    def _object_dictionary(self, eds, nid: int):
        """The drive's object dictionary as this host knows it (its EDS)."""
        return canopen.import_od(str(eds), nid)

    # the frames of this drive profile: TPDO1 (statusword, position, tension reading), the quick stop
    TPDO1 = TPDO1

    def _quick_stop_frame(self) -> bytes:
        return RPDO1.pack(CW_QUICK_STOP, CST, 0, 0)

    def _tension_N(self, readings: np.ndarray) -> np.ndarray:
        """TPDO1's tension readings (ADC codes here) in newtons."""
        return readings * self.N_per_code

    # --- callbacks (the bring-up reader's thread, then the cycle's) ------------------------------
    def _on_tpdo1(self, nid, data):
        # the layout of the drive's TPDO1 (caic.protocol.cia402.TPDO1); a cycle waits for every drive's
        with self._lock:
            self._tpdo1[nid] = self.TPDO1.unpack_from(data)
            self._got.add(nid)

    def _on_emcy(self, nid, err):
        with self._lock:
            if err.code != 0 and self._fault is None:
                self._fault = f"node {nid}: EMCY 0x{err.code:04X} ({err.get_desc() or 'drive fault'})"
                log.error(self._fault)

    def _now(self) -> float:
        """The clock this link's own timers count [s]: the cycles' time (on_cycle_clock) or the wall's."""
        return time.monotonic() if self._cycle_s is None else self._cycle_s

    def on_cycle_clock(self, pump) -> None:
        """Lock-step with emulated drives in this thread (pump: what runs them, before each read),
        or back to the wall clock (None). The plant advances one period per SYNC, and the drives'
        timers and heartbeats count its time; from here this link's own timers count the cycles'
        time (period_s a write) as well: the drives' heartbeat age, and on a profile that has one
        this host's heartbeat (sent from the cycle). So a machine that pauses this thread or runs
        the plant at any speed changes nothing on the bus, frame for frame."""
        self.pump = pump
        with self._lock:
            if pump is None:
                self._cycle_s = None
            elif self._cycle_s is None:
                self._cycle_s = 0.0
            now = self._now()
            self._last_hb = {nid: now for nid in self._last_hb}   # each heard, on the new clock, now

    def _on_heartbeat(self, nid, state):
        self._last_hb[nid] = self._now()
        if self.opened and state == 0:   # a boot-up message mid-run (NMT state 0): the drive reset
            with self._lock:
                if self._fault is None:
                    self._fault = f"node {nid}: boot-up mid-run: the drive reset (now PRE-OPERATIONAL, not enabled)"
                    log.error(self._fault)

    # every step of the bring-up is named before it runs (for the message if it fails); naming it
    # is also where a signal is honoured (caic.stop): between two steps, never inside canopen
    _step_name = "connecting to the bus"

    @property
    def _step(self) -> str:
        return self._step_name

    @_step.setter
    def _step(self, name: str) -> None:
        STOP.check()
        self._step_name = name

    def _wait_for_heartbeat(self, node, timeout_s: float) -> None:
        """canopen's wait for a heartbeat (NmtError without one in timeout_s), in slices that a
        signal ends."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                node.nmt.wait_for_heartbeat(timeout=min(0.1, max(deadline - time.monotonic(), 0.0)))
                return
            except canopen.nmt.NmtError:
                if time.monotonic() >= deadline:
                    raise
                STOP.check()

    # --- Link -------------------------------------------------------------------------------------
    def open(self) -> None:
        """Brings the drives up; a drive that does not answer raises LinkError naming it and the step."""
        try:
            self._step = "connecting to the bus"
            self._start_reader()
            self._bring_up()
        except LinkError:
            raise
        except (KeyboardInterrupt, Terminated):
            self._stop_all()   # a signal mid-bring-up: drives already enabled are stopped too
            raise
        except (canopen.nmt.NmtError, canopen.SdoAbortedError, canopen.SdoCommunicationError, RuntimeError,
                ValueError, can.CanError, OSError) as exc:
            # drives already enabled are stopped too: a failed bring-up leaves nothing pulling
            raise self._fail(f"bring-up failed {self._step}: {describe(exc)}") from exc

    # the mode every drive is set to (0x6060, read back in 0x6061), and its name for messages
    _mode_code, _mode_label = CST, "CST"

    def _bring_up(self) -> None:
        """In PRE-OPERATIONAL, per drive: its PDOs as this host speaks them (`_configure_pdos`),
        downloaded and read back (`_check_mapping`), the SYNC COB-ID, the period, the quick stop
        option and the mode with its display read back, then the profile's own objects
        (`_set_up_node`); then what the profile reads of all drives (`_after_set_up`) and NMT to
        OPERATIONAL, every drive to OPERATION ENABLED (`_enable`)."""
        for node in self.nodes:
            nid = node.id
            self._configure_pdos(node)
            node.setup_402_state_machine(read_pdos=False)
            node.emcy.add_callback(lambda e, nid=nid: self._on_emcy(nid, e))
            node.nmt.add_heartbeat_callback(lambda s, nid=nid: self._on_heartbeat(nid, s))
        self._start_producing()
        for node in self.nodes:
            self._step = f"at node {node.id}: waiting 2 s for its heartbeat (is it powered, on the bus, id {node.id}?)"
            self._wait_for_heartbeat(node, 2.0)
            self._to_pre_operational(node)
            # in PRE-OPERATIONAL: the PDO mapping this host speaks is downloaded, not assumed
            self._step = f"at node {node.id}: downloading its PDO mapping"
            node.rpdo.save()
            node.tpdo.save()
            self._step = f"at node {node.id}: reading its PDO mapping back"
            self._check_mapping(node)
            self._step = f"at node {node.id}: SDO set-up (0x1005 SYNC, 0x60C2 period, 0x605A quick stop, 0x6060 mode)"
            self._sync_cob(node)
            node.sdo[0x60C2][1].raw, node.sdo[0x60C2][2].raw = self._interpolation
            node.sdo[0x605A].raw = self.quick_stop_option
            node.sdo[0x6060].raw = self._mode_code
            if node.sdo[0x6061].raw != self._mode_code:
                raise LinkError(f"node {node.id}: 0x6061 reads mode {node.sdo[0x6061].raw} after 0x6060 = "
                                f"{self._mode_code} ({self._mode_label})")
            self._set_up_node(node)
        self._after_set_up()
        self._enable()

    PRE_OPERATIONAL_S = 2.0   # [s] a drive sent to PRE-OPERATIONAL reports it in its next heartbeat

    def _to_pre_operational(self, node) -> None:
        """A drive this host did not leave in PRE-OPERATIONAL (its last master was killed, the
        drive still OPERATIONAL, or STOPPED) is sent there by NMT, and its heartbeat awaited until
        it reports the state: a PDO mapping is written only in PRE-OPERATIONAL (CiA 301; abort
        0x08000022 otherwise)."""
        if node.nmt.state == "PRE-OPERATIONAL":   # as its last heartbeat reported
            return
        self._step = (f"at node {node.id}: bringing it from {node.nmt.state} back to PRE-OPERATIONAL "
                      f"(NMT enter pre-operational, {self.PRE_OPERATIONAL_S:g} s for its heartbeat to say so)")
        log.info("node %d is %s (a master before this one left it so): NMT to PRE-OPERATIONAL",
                 node.id, node.nmt.state)
        node.nmt.state = "PRE-OPERATIONAL"
        deadline = time.monotonic() + self.PRE_OPERATIONAL_S
        state = "silent"
        while state != "PRE-OPERATIONAL":   # a heartbeat sent before the command may still say the old state
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkError(f"node {node.id}: still {state} {self.PRE_OPERATIONAL_S:g} s after NMT enter "
                                f"pre-operational")
            try:
                state = node.nmt.wait_for_heartbeat(timeout=min(left, 0.2))
            except canopen.nmt.NmtError:   # none in this slice
                pass
            STOP.check()   # a signal ends the wait at its slice

    def _sync_cob(self, node) -> None:
        """0x1005, the SYNC COB-ID the drive listens to (a profile whose drive has it const reads it)."""
        node.sdo[0x1005].raw = SYNC_COB

    def _configure_pdos(self, node) -> None:
        """The PDO maps this host speaks, before they are downloaded: the EDS's."""
        node.tpdo.read(from_od=True)
        node.rpdo.read(from_od=True)

    def _start_producing(self) -> None:
        """What the host starts sending before the drives are set up (nothing on this profile)."""

    def _set_up_node(self, node) -> None:
        """This project's board: its RPDO timeout and, with force_loop "board", the gains of its
        tension loops."""
        self._step = f"at node {node.id}: SDO set-up (0x2103 RPDO timeout)"
        node.sdo[0x2103].raw = self.rpdo_timeout_ms
        for kind, gains in self._board_gains.items():
            index = LOOP_OBJECTS[kind]
            for name, value in gains.items():
                self._step = f"at node {node.id}: writing its {kind} loop's {name} (0x{index:04X})"
                node.sdo[index][LOOP_GAINS[name]].raw = value

    def _after_set_up(self) -> None:
        """Each drive's own scales (n,): travel per count, tension per ADC code; the RPDO's first
        values."""
        self._step = "reading the drives' scales (0x2101, 0x2102)"
        self.m_per_count = np.array([n.sdo[0x2102].raw for n in self.nodes])
        self.N_per_code = np.array([n.sdo[0x2101].raw for n in self.nodes])
        for node in self.nodes:
            node.rpdo[1]["Modes of operation"].raw = CST
            node.rpdo[1]["Target torque"].raw = 0
            node.rpdo[1]["Target tension"].raw = 0

    ENABLE_S = 10.0   # [s] for every drive to reach OPERATION ENABLED (canopen's own walk: 4 s a drive)
    # [s] a SYNC of the walk waits this long for every drive's TPDO1: on a machine at load average
    # 18 (2 cores) the drives' answers to the bring-up's SYNCs came later than canopen's 0.2 s, in
    # every snake run
    ANSWER_S = 2.0

    def _enable(self) -> None:
        """NMT to OPERATIONAL, every drive to OPERATION ENABLED (`_walk_to_enabled`), then the
        cycle's own routing."""
        self._rpdo_cob = [node.rpdo[1].cob_id for node in self.nodes]
        self._step = "switching the network to OPERATIONAL"
        self.network.nmt.state = "OPERATIONAL"
        time.sleep(0.05)
        # From here on the TPDOs come to this link (canopen's own PDO maps, which decode every mapped
        # object for BaseNode402's cache, cost about 60 us a cycle and are not needed: the walk below
        # reads the statuswords from this link's own TPDO1): Network.unsubscribe/subscribe, canopen's
        # public routing. TPDO2 (velocity, torque every 10th SYNC) is on the bus for tools and logs;
        # the cycle does not use it.
        for node in self.nodes:
            for pdo in (node.tpdo[1], node.tpdo[2]):
                self.network.unsubscribe(pdo.cob_id, pdo.on_message)
            self.network.subscribe(node.tpdo[1].cob_id,
                                   lambda can_id, data, ts, nid=node.id: self._on_tpdo1(nid, data))
        # and the cycle's own thread reads the bus: one thread hand-off less per cycle
        self._stop_reader()
        self._walk_to_enabled()
        self.opened = True
        self._step = "the first exchange"
        self.write(np.zeros(self.n), self.command)  # one exchange, so the first read has feedback

    def _walk_to_enabled(self) -> None:
        """Every drive's 402 state machine to SWITCH ON DISABLED, then to OPERATION ENABLED, all
        at once, one step per SYNC as a synchronous master drives them: each SYNC goes after the
        RPDOs with each drive's next controlword (canopen's transition table, State402, from the
        state its last TPDO1 reported: a drive that a master before this one left enabled, killed
        mid-run, is disabled first, so that this master's controlwords walk it up; a drive in
        FAULT is reset; a drive there keeps enable operation while the others walk, as a drive
        whose RPDO comes after its SYNC, host_tx_buffers > 1, lags a SYNC a step), and the next
        SYNC only once every drive answered this one (or ANSWER_S passed), at least
        sync_during_bringup apart. So the drives see the same SYNCs, as many,
        every bring-up, however the machine schedules the processes (4 for drives in SWITCH ON
        DISABLED): a lock-step plant in another process (`caic boards`), which advances one
        period at each SYNC from the NMT start, meets the run's first cycle in the same state
        every run. canopen's own walk (BaseNode402.state) sent SYNC and RPDOs from two threads of
        the wall clock and waited for the statuswords in a third: its count of SYNCs varied with
        the load (a run_hub plant 1.57-1.61e-4 m in tracking over five runs)."""
        want = {nid: "SWITCH ON DISABLED" for nid in self.ids}
        state = {nid: state_of(0) for nid in self.ids}   # none heard yet: as canopen's cache starts
        heard = set(self.ids)   # the drives that answered the last SYNC (none sent yet: all)
        bus, net = self.network.bus, self.network
        deadline = time.monotonic() + self.ENABLE_S
        while True:
            for nid in self.ids:
                if state[nid] == want[nid] == "SWITCH ON DISABLED":
                    want[nid] = "OPERATION ENABLED"
            if all(state[nid] == "OPERATION ENABLED" for nid in self.ids):
                return
            self._step = ("walking the drives' 402 state machines to OPERATION ENABLED (now "
                          + ", ".join(f"node {nid} {state[nid]}" if nid in heard else f"node {nid} silent"
                                      for nid in self.ids) + ")")
            if time.monotonic() > deadline:
                raise RuntimeError(f"not every drive in OPERATION ENABLED after {self.ENABLE_S:g} s")
            for node in self.nodes:
                s, goal = state[node.id], want[node.id]
                if s == goal:   # there (OPERATION ENABLED): it keeps its controlword while others walk
                    cw = State402.CW_OPERATION_ENABLED
                else:
                    step = goal if (s, goal) in State402.TRANSITIONTABLE else State402.next_state_indirect(s)
                    cw = State402.TRANSITIONTABLE.get((s, step), State402.CW_DISABLE_VOLTAGE)
                node.rpdo_pointers[0x6040].raw = cw
            with self._lock:
                self._got.clear()
            pace = time.monotonic() + self._bringup_period
            for node in self.nodes:
                node.rpdo_pointers[0x6040].pdo_parent.transmit()
            net.sync.transmit()
            until = time.monotonic() + self.ANSWER_S
            while not set(self.ids) <= self._got:
                msg = bus.recv(max(until - time.monotonic(), 0.0))
                if msg is None:
                    break
                net.notify(msg.arbitration_id, msg.data, msg.timestamp)
            dispatch_pending(bus, net)
            with self._lock:
                heard = set(self._got)
                for nid in heard:
                    state[nid] = state_of(self._tpdo1[nid][0])
            while (left := pace - time.monotonic()) > 0:   # the walk's SYNCs no faster than its period
                STOP.check()
                time.sleep(min(left, 0.1))

    PDO_VALID = 0x80000000   # a PDO COB-ID's bit 31: set, the PDO is not valid (disabled)

    def _check_mapping(self, node) -> None:
        """The PDO communication and mapping objects read back from the drive by SDO, against the
        EDS this host speaks: every COB-ID enabled with the EDS's identifier, the rest equal."""
        od = node.object_dictionary
        want = {}
        for comm, mapping in PDO_OBJECTS:
            want[(comm, 1)] = (od[comm][1].default & 0x7FF, self.PDO_VALID | 0x7FF)
            want[(comm, 2)] = (od[comm][2].default, None)
            for sub in range(od[mapping][0].default + 1):
                want[(mapping, sub)] = (od[mapping][sub].default, None)
        self._read_back(node, want)

    def _read_back(self, node, want: dict) -> None:
        """Objects read back by SDO against want {(index, sub): (value, mask or None: all bits)};
        LinkError naming the first that differs."""
        for (index, sub), (value, mask) in want.items():
            got = node.sdo[index][sub].raw
            if (got & mask) != (value & mask) if mask is not None else got != value:
                raise LinkError(f"node {node.id}: 0x{index:04X}:{sub:02X} reads 0x{got & 0xFFFFFFFF:X} "
                                f"after the PDO download, 0x{value:X} expected"
                                + (" (and the PDO enabled)" if mask is not None and mask & self.PDO_VALID else ""))

    def _frames(self, cmd, kind: str) -> list:
        """RPDO1 of every drive for this cycle's commands."""
        if kind == DUTY:
            return [RPDO1.pack(CW_ENABLE, CST, int(round(c * 1000)), 0)
                    for c in np.clip(np.asarray(cmd, dtype=float), -1.0, 1.0)]
        mode = TENSION_MODES[kind]   # a tension set-point for the boards' loop of this kind
        return [RPDO1.pack(CW_ENABLE, mode, 0, int(round(c / TENSION_UNIT_N)))
                for c in np.clip(np.asarray(cmd, dtype=float), -TENSION_MAX_N, TENSION_MAX_N)]

    def write(self, cmd, kind: str = DUTY) -> None:
        frames = self._frames(cmd, self._kind(kind))
        with self._lock:
            self._got.clear()
            if self._cycle_s is not None:
                self._cycle_s += self.period_s
        try:
            for cob, frame in zip(self._rpdo_cob, frames):
                self.network.send_message(cob, frame)
            self.network.sync.transmit()
        except (can.CanError, OSError) as exc:
            raise self._bus_failed(exc) from exc

    def _start_reader(self) -> None:
        if self._reader is None:
            self._reader = can.Notifier(self.network.bus, [Feed(self.network)], 1.0)

    def _stop_reader(self) -> None:
        if self._reader is not None:
            self._reader.stop(1.0)
            self._reader = None

    def _feedback(self) -> Feedback:
        """Every drive's TPDO1 is in: the state check, then the values canopen has cached."""
        self._check_faults()
        with self._lock:
            values = [self._tpdo1[nid] for nid in self.ids]
        states = []
        for nid, (sw, _, _) in zip(self.ids, values):
            state = state_of(sw)
            states.append(state)
            if state != "OPERATION ENABLED":
                raise self._fail(f"node {nid}: left OPERATION ENABLED (statusword 0x{sw:04X}, {state})")
            if not sw & SW_FOLLOWS:
                raise self._fail(f"node {nid}: does not follow the command value (statusword 0x{sw:04X}, bit 12 clear)")
        counts = np.array([v[1] for v in values], dtype=np.int64)
        readings = np.array([v[2] for v in values], dtype=float)
        return Feedback(counts, self._tension_N(readings), tuple(states))

    def _check_faults(self) -> None:
        """Raises LinkError (after the quick stop) for an EMCY or a heartbeat older than the
        timeout."""
        with self._lock:
            fault = self._fault
        if fault is not None:
            raise self._fail(fault, logged=True)
        now = self._now()
        for nid in self.ids:
            if now - self._last_hb.get(nid, now) > self.heartbeat_timeout:
                raise self._fail(f"node {nid}: heartbeat missing for more than {self.heartbeat_timeout:g} s")

    def _receive(self, wait_s: float) -> Feedback | None:
        """Feeds canopen the frames that arrive within wait_s until TPDO1 of every drive is in (or
        a fault), then whatever else is queued (EMCY, heartbeats); the feedback once complete."""
        need = set(self.ids)
        deadline = time.monotonic() + wait_s
        bus, net = self.network.bus, self.network
        try:
            while not need <= self._got and self._fault is None:
                if self.pump is not None:
                    self.pump()
                msg = bus.recv(max(deadline - time.monotonic(), 0.0))
                if msg is None:
                    break
                net.notify(msg.arbitration_id, msg.data, msg.timestamp)
            dispatch_pending(bus, net)
        except (can.CanError, OSError) as exc:
            raise self._bus_failed(exc) from exc
        if self._fault is not None or need <= self._got:
            return self._feedback()
        return None

    def _timed_out(self, timeout_s: float) -> LinkError:
        self._check_faults()  # drives that fell silent: a fault or a lost heartbeat says why
        missing = sorted(set(self.ids) - self._got)
        return FeedbackTimeout(f"no feedback from node(s) {missing} within {timeout_s * 1e3:.0f} ms")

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
                self.network.send_message(cob, self._quick_stop_frame())
            self.network.sync.transmit()
        except (can.CanError, OSError) as exc:  # the bus itself may be what failed
            self._bus_ok = False
            log.error("quick stop not sent (the drives stop on their own after %d ms without RPDOs): %s",
                      self.rpdo_timeout_ms, describe(exc))

    def close(self) -> None:
        if self.opened:
            self._stop_all()
            self.opened = False
        self._stop_reader()
        if self._bus_ok:
            try:
                self.network.nmt.state = "PRE-OPERATIONAL"
            except (can.CanError, OSError, RuntimeError):  # RuntimeError: never connected
                pass
        self.network.disconnect()
