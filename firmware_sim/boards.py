"""Emulated CiA 402 cable boards on canopen.LocalNode, sharing one rig plant.

Each board is a LocalNode built from the shipped EDS (caic/protocol/devices/caic_drive.eds), so
its object dictionary, PDO mapping and SDO server are the real canopen stack's. On every SYNC (the
PDOs are synchronous, transmission type 1), as a SYNC-based drive does it:
  1. each board takes the RPDO that arrived before this SYNC (controlword, mode, targets) and runs
     its 402 state machine on the controlword;
  2. it samples its inputs (encoder counts, tension ADC code) at the SYNC and sends TPDO1
     (statusword, position, tension), every 10th SYNC TPDO2 (velocity, torque);
  3. then the plant runs one control period under the latched command (firmware_sim.board_loop):
     mode CST the target torque in per mille as the H-bridge duty of the rig's PWM drive, modes
     -1 and -2 the target tension as the set-point of the board's own 1 kHz tension loop with
     its tracking or its calibration gains.
So a command computed from SYNC k's sample acts from SYNC k+1: one period between sample and
actuation (the paper's myRIO rig has none; caic sim rig models that, see firmware_sim.direct).
Faults: an EMCY and the FAULT state on a sustained current limit (0x2310) or a nut outside
its travel (0x8611); a board whose RPDOs stop arriving for longer than 0x2103 [ms] quick-stops, so
a host that dies does not leave the cables pulling.

The drives' clock (BusDrives): every timer a drive keeps (the RPDO watchdog, an EPOS4's heartbeat
consumer, the quick stop ramp) counts the plant's time. In lock-step the plant stands still
between SYNCs, so a host whose thread pauses (its heartbeat thread still sending) stops time for
the drives too, and each frame counts as come at the plant time it was sent at, however late it is
handled; on the wall clock a frame counts as come when it came off the bus (its receive
timestamp), not when the drive got to it.
"""
from __future__ import annotations

import struct
import threading
import time

import can
import canopen
import canopen.nmt
import canopen.sdo
import numpy as np

from caic.drivers import DUTY
# the published device description the drive implements, its PDO layouts and 402 states
from caic.protocol.cia402 import (CST, EDS, LOOP_GAINS, LOOP_OBJECTS, LOOP_PERIOD_SUB, PDO_OBJECTS, RPDO1,
                                  SW_FOLLOWS, SW_MASK, SYNC_COB, TENSION_MODES, TENSION_UNIT_N, TPDO1, TPDO2,
                                  Feed, dispatch_pending, interpolation_period)
from firmware_sim.board_loop import Boards
from firmware_sim.rig import Rig

SDO_VALUE_RANGE = 0x06090030   # CiA 301 abort codes: value range of parameter exceeded,
SDO_NOT_MAPPABLE = 0x06040041  # object cannot be mapped to the PDO,
SDO_INCOMPATIBLE = 0x06040043  # general parameter incompatibility,
SDO_DEVICE_STATE = 0x08000022  # data cannot be transferred because of the present device state
_GAIN_OF_SUB = {sub: name for name, sub in LOOP_GAINS.items()}
_KIND_OF_OBJECT = {index: kind for kind, index in LOOP_OBJECTS.items()}
_KIND_OF_MODE = {CST: DUTY, **{mode: kind for kind, mode in TENSION_MODES.items()}}

NMT_COB, NMT_START = 0x000, 0x01   # CiA 301: the NMT command and "start remote node"
HEARTBEAT_COB = 0x700              # + node id: the heartbeat and the boot-up message (CiA 301)
ARRIVAL_MAX_AGE_S = 5.0   # [s] a receive timestamp older than this (or ahead) is not this machine's clock
EMCY_OVER_CURRENT = 0x2310
EMCY_FOLLOWING_ERROR = 0x8611
RATED_TORQUE_NM = 0.0856   # RE30 nominal torque (data sheet), the unit of 0x6071/0x6077 per mille


def arrival(timestamp) -> float:
    """When a frame came off the bus, as time.monotonic(): python-can stamps a received frame with
    time.time() (the virtual bus when it was sent, socketcan when the kernel took it), so its age is
    taken off now. A timestamp not on this machine's clock (none, a device's own, older than
    ARRIVAL_MAX_AGE_S or ahead of now) counts as now."""
    now = time.monotonic()
    if not timestamp:
        return now
    age = time.time() - timestamp
    return now - age if 0.0 <= age <= ARRIVAL_MAX_AGE_S else now


class Drive402:
    """The CiA 402 power state machine of one drive (controlword in, statusword out), with its
    timed transitions (`tick`, at each SYNC on the plant's clock): a quick stop brakes for
    RAMP_S and then, per the quick stop option code 0x605A, goes to SWITCH ON DISABLED (options
    0-4; 0 at once) or stays in QUICK STOP ACTIVE (5-8); a fault brakes for RAMP_S in FAULT
    REACTION ACTIVE, then FAULT."""

    RAMP_S = 0.1   # [s] the quick stop ramp / fault reaction: braking, power on

    def __init__(self, quick_stop_option: int = 2):
        self.state = "SWITCH ON DISABLED"
        self.quick_stop_option = quick_stop_option
        self._last_cw = 0
        self._since = None   # when the state with a timed exit began [s]

    def tick(self, now: float) -> None:
        if self.state in ("QUICK STOP ACTIVE", "FAULT REACTION ACTIVE"):
            if self._since is None:
                self._since = now
            ramp = 0.0 if self.quick_stop_option == 0 and self.state == "QUICK STOP ACTIVE" else self.RAMP_S
            if now - self._since >= ramp - 1e-9:
                if self.state == "FAULT REACTION ACTIVE":
                    self.state = "FAULT"
                elif self.quick_stop_option <= 4:
                    self.state = "SWITCH ON DISABLED"
        if self.state not in ("QUICK STOP ACTIVE", "FAULT REACTION ACTIVE"):
            self._since = None

    def command(self, cw: int) -> None:
        s = self.state
        if s == "FAULT REACTION ACTIVE":
            return                                         # no command until it is done
        if s == "FAULT":
            if cw & 0x80 and not self._last_cw & 0x80:   # fault reset, rising edge
                self.state = "SWITCH ON DISABLED"
        elif not cw & 0x02:                                # disable voltage
            self.state = "SWITCH ON DISABLED"
        elif not cw & 0x04 and s in ("OPERATION ENABLED", "QUICK STOP ACTIVE"):
            self.state = "QUICK STOP ACTIVE"               # quick stop
        elif not cw & 0x04:
            self.state = "SWITCH ON DISABLED"
        elif cw & 0x0F == 0x06:                            # shutdown
            if s in ("SWITCH ON DISABLED", "SWITCHED ON", "OPERATION ENABLED"):
                self.state = "READY TO SWITCH ON"
        elif cw & 0x0F == 0x07:                            # switch on
            if s in ("READY TO SWITCH ON", "OPERATION ENABLED"):
                self.state = "SWITCHED ON"
        elif cw & 0x0F == 0x0F:                            # enable operation (from QUICK STOP
            if s == "SWITCHED ON" or (s == "QUICK STOP ACTIVE" and self.quick_stop_option >= 5):
                self.state = "OPERATION ENABLED"              # ACTIVE only with options 5-8)
        self._last_cw = cw

    def fault(self) -> None:
        self.state = "FAULT REACTION ACTIVE"
        self._since = None

    def quick_stop(self) -> None:
        if self.state == "OPERATION ENABLED":
            self.state = "QUICK STOP ACTIVE"

    @property
    def statusword(self) -> int:
        """The state's bits, voltage enabled (bit 4) with the power stage on, and in OPERATION
        ENABLED bit 12 (cyclic synchronous modes: the drive follows the command value)."""
        return (SW_MASK[self.state][1]
                | (0x10 if self.state in ("SWITCHED ON", "OPERATION ENABLED", "QUICK STOP ACTIVE",
                                         "FAULT REACTION ACTIVE") else 0)
                | (SW_FOLLOWS if self.state == "OPERATION ENABLED" else 0))

    @property
    def enabled(self) -> bool:
        return self.state == "OPERATION ENABLED"


class DriveNmt(canopen.nmt.NmtSlave):
    """canopen's NMT slave with its heartbeat (0x1017 ms, the NMT state) on the drives' clock:
    sent by a thread every 0x1017 ms of wall time, as canopen's own, until `plant_clock` is set;
    then the drives send it at their SYNCs every 0x1017 ms of the plant's time (BusDrives,
    lock-step), and the thread is stopped and waited for (python-can's cyclic task stops without
    waiting: its thread may be about to send one more)."""

    plant_clock = False
    period_ms = 0      # 0x1017 as last set (0: no heartbeat)
    _task = None       # the thread's cyclic task (python-can's)

    def start_heartbeat(self, heartbeat_time_ms: int) -> None:
        self._stop_thread()
        self.period_ms = heartbeat_time_ms
        if heartbeat_time_ms > 0 and not self.plant_clock:
            self._task = self.network.bus.send_periodic(self._frame(), heartbeat_time_ms / 1000.0)

    def stop_heartbeat(self) -> None:
        self._stop_thread()
        self.period_ms = 0

    def update_heartbeat(self) -> None:
        if self._task is not None:
            self._task.modify_data(self._frame())

    def on_plant_clock(self, on: bool) -> None:
        """The heartbeat from the drives' SYNCs on the plant's time (True), or from the thread."""
        if on == self.plant_clock:
            return
        self.plant_clock = on
        if on:
            self._stop_thread()
        else:
            self.start_heartbeat(self.period_ms)

    def send_heartbeat(self) -> None:
        self.network.send_message(HEARTBEAT_COB + self.id, [self._state])

    def _frame(self) -> can.Message:
        return can.Message(arbitration_id=HEARTBEAT_COB + self.id, data=[self._state], is_extended_id=False)

    def _stop_thread(self) -> None:
        task, self._task = self._task, None
        if task is None:
            return
        task.stop()
        thread = getattr(task, "thread", None)   # python-can's ThreadBasedCyclicSendTask
        if thread is not None and thread is not threading.current_thread():
            thread.join(task.period + 1.0)


def drive_node(nid: int, od) -> canopen.LocalNode:
    """An emulated drive's canopen node, its NMT slave a DriveNmt (the same object, its class
    narrowed: canopen's LocalNode builds its NMT slave itself and registers its callbacks)."""
    node = canopen.LocalNode(nid, od)
    node.nmt.__class__ = DriveNmt
    return node


class BusDrives:
    """Emulated drives of one rig on a canopen network, what every kind shares: the bus reading
    (the network is not connected by the caller: a notifier thread feeding `Network.notify`, or
    `pump` in the caller's thread after `detach`), NMT start as a new session (the calibration
    support goes back in), and a watchdog thread (`_watch_once`, the subclass's timed checks).
    `on_sample(rig)`, if set, is called at every SYNC once the sensors were sampled (the truth
    recorder of `caic boards`).

    The plant's clock: with own_clock False (lock-step, and `caic boards` by default) the plant
    advances one control period at each SYNC, after the sample; with own_clock True (a wall-clock
    run) it advances on its own thread every control period of wall time under whatever commands
    are latched, and a SYNC only latches, samples and answers. So a host that dies leaves its last
    command acting until each drive's own watchdog reacts, as on the real rig (the hazard the
    watchdog exists for). `on_period(rig)`, if set, is called after each of those periods.

    The drives' timers (`_watch_once(now)`, the subclass's) count the same clock: with own_clock
    False they run at each SYNC on the plant's time (`_stamp` gives a frame the plant time it came
    at), so nothing a drive times can run out while the plant stands still (a host that pauses or
    dies in lock-step stops the plant with it); with own_clock True a watchdog thread runs them on
    the wall clock, a frame stamped when it came off the bus. A drive that is not OPERATIONAL takes
    no PDO and sends none; the others go on answering SYNC, and the plant runs while any is.

    hold_until_detached (lock-step in one thread, `caic run --lockstep`): the host's bring-up
    sends SYNCs of its own (caic.drivers.can402 walks the drives to OPERATION ENABLED one step a
    SYNC, the same SYNCs every run: what lets a plant that counts them, `caic boards` in another
    process, start every run alike). Until `detach` (the host's cycle takes over) a SYNC answers
    (states, TPDOs with the encoders as they stand and the last analog reading) but neither
    samples the sensors (their noise draws) nor advances the plant: a run's figures do not depend
    on its bring-up.
    From `detach` the drives' own heartbeats (0x1017) come from their SYNCs, every 0x1017 ms of
    the plant's time (DriveNmt), drive k's first k SYNCs after the first (as drives powered up one
    after another: an assumption, their phases are whatever their power-up left), not from a
    thread of the wall clock: the bus then carries the same frames every run; `attach` gives
    them back to the thread (the host's close, with the plant standing still again)."""

    WATCH_S = 0.05   # [s] the watchdog's longest sleep (a drive enabled meanwhile waits this long)

    def __init__(self, rig: Rig, network: canopen.Network, node_ids=(1, 2, 3),
                 over_current_s: float = 0.5, travel_m: float | None = None, own_clock: bool = False,
                 hold_until_detached: bool = False):
        self.rig, self.network = rig, network
        self.ids = tuple(node_ids)
        self.own_clock = own_clock
        self._held = hold_until_detached and not own_clock   # the bring-up: the plant stands still
        self.on_period = None
        self.late_periods = 0   # own clock: periods that started more than a period late
        self._sat_cycles = [0] * len(self.ids)   # periods each drive has been at its current limit
        self._over_current_cycles = int(round(over_current_s / rig.p.plant.control_period_s))
        self._travel = rig.p.screw.travel_m if travel_m is None else travel_m   # [screw] travel_m
        self.nodes = []
        self.drives = []
        self.cycles = 0
        self.pdo_syncs = 0   # SYNCs counted for the TPDOs' transmission types (from the run's first, see detach)
        self.on_sample = None
        self._reader = None
        self.sessions = 0           # bring-ups seen (NMT start): each after the first starts from the
        self._started = False       # calibration state (_new_session); a start not yet acted on
        self.power_on = None        # () -> a plant as at power-on, for each run after the first
        self._lock = threading.Lock()
        self._hb_plant = False      # the heartbeats from the SYNCs on the plant's clock (detach)
        self._hb_due = []           # per drive: its next heartbeat [s, plant time]
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="drive-watchdog", daemon=True)
        self._clock = threading.Thread(target=self._run_clock, name="plant-clock", daemon=True)
        # a heartbeat or boot-up with one of these ids that this process did not send (nothing it
        # sends comes back to it): another device has the id, and SDO answers from both would collide
        self.duplicate = None   # the first such node id, once heard
        for nid in self.ids:
            network.subscribe(HEARTBEAT_COB + nid, lambda can_id, data, ts, nid=nid: self._on_foreign_heartbeat(nid))

    def _on_foreign_heartbeat(self, nid: int) -> None:
        if self.duplicate is None:
            self.duplicate = nid

    def listen(self, seconds: float) -> int | None:
        """Reads the bus for `seconds` before announcing any drive (call before `start`): the node
        id of another device already heartbeating with one of these ids, or None. `duplicate` keeps
        being set while the drives run (two processes that started together both hear the other)."""
        self.attach()
        until = time.monotonic() + seconds
        while self.duplicate is None and time.monotonic() < until:
            time.sleep(0.01)
        return self.duplicate

    def heartbeat_s(self) -> float:
        """The drives' heartbeat period (0x1017) [s]: how long a listener needs to hear one."""
        return max(node.sdo[0x1017].raw for node in self.nodes) / 1000.0

    def start(self) -> None:
        """Boot the drives into PRE-OPERATIONAL (their heartbeat starts at 0x1017 ms), start reading
        the bus and the watchdog."""
        self.attach()
        for node in self.nodes:
            node.nmt.state = "PRE-OPERATIONAL"
        if self.own_clock:   # lock-step: the timers run at each SYNC, on the plant's time
            self._watchdog.start()
            self._clock.start()

    def detach(self) -> None:
        """Stop the reader thread: from now on `pump` delivers the frames, in the caller's thread
        (lock-step in one thread: no hand-off between threads per cycle). With hold_until_detached
        what the bring-up left queued (its last SYNC) is handled still held, whichever thread got
        to it, and the plant runs from the next SYNC: the host's first cycle."""
        if self._reader is not None:
            self._reader.stop(1.0)
            self._reader = None
        if self._held:
            with self._lock:
                self._plant_heartbeats(True)
            self.pump()
            self._held = False
            self.pdo_syncs = 0   # a TPDO of type n goes at the run's n-th SYNC, whatever the bring-up took

    def attach(self) -> None:
        """Back to a reader thread (undoes `detach`), the heartbeats on their threads again."""
        with self._lock:
            self._plant_heartbeats(False)
        if self._reader is None:
            self._reader = can.Notifier(self.network.bus, [Feed(self.network)], 1.0)

    def _plant_heartbeats(self, on: bool) -> None:
        """The drives' heartbeats from their SYNCs on the plant's time (on) or from their threads."""
        if on == self._hb_plant:
            return
        self._hb_plant = on
        self._hb_due = [None] * len(self.nodes)
        for node in self.nodes:
            node.nmt.on_plant_clock(on)

    def _heartbeats_at_sync(self) -> None:
        """At a SYNC (under the lock), on the plant's clock: the heartbeat of each drive due, its
        first drive k's k SYNCs after the first SYNC on this clock."""
        if not self._hb_plant or self._held:   # a held SYNC (the bring-up's last, which `detach`
            return                              # may or may not handle): the plant's clock starts after
        now = self.rig.time
        for k, node in enumerate(self.nodes):
            period = node.nmt.period_ms / 1000.0
            if period <= 0 or node.nmt.state == "INITIALISING":
                self._hb_due[k] = None
                continue
            due = self._hb_due[k]
            if due is None:
                due = now + (k % max(1, round(period / self.rig.p.plant.control_period_s))) \
                    * self.rig.p.plant.control_period_s
            if now >= due - 1e-9:
                node.nmt.send_heartbeat()
                due = max(due + period, now + 0.5 * period)
            self._hb_due[k] = due

    @property
    def bus_error(self) -> BaseException | None:
        """What stopped the reader thread (the bus failed under the drives), if anything."""
        return None if self._reader is None else self._reader.exception

    def pump(self) -> None:
        """Handle every frame queued for the drives (after `detach`)."""
        dispatch_pending(self.network.bus, self.network)

    def stop(self) -> None:
        self._stop.set()
        self.detach()
        for node in self.nodes:
            node.nmt.stop_heartbeat()

    def _on_nmt(self, can_id, data, timestamp) -> None:
        if len(data) >= 2 and data[0] == NMT_START and data[1] in (0, *self.ids):
            with self._lock:
                self._started = True

    def _resets(self) -> None:
        """Injected board resets due now (firmware_sim.inject): the drive reboots (boot-up message,
        PRE-OPERATIONAL, its state machine back to SWITCH ON DISABLED)."""
        injector = self.rig.injector
        if injector is None:
            return
        for i in injector.resets(self.rig.time - self.rig.p.plant.pretension_s):
            if i < len(self.nodes):
                self.nodes[i].nmt.state = "INITIALISING"      # boot-up: 0x700 + id, [0x00]
                self.nodes[i].nmt.state = "PRE-OPERATIONAL"
                self.drives[i].state = "SWITCH ON DISABLED"

    def _new_session(self) -> None:
        """At a SYNC (under the lock): a master that has brought the drives up (NMT start) starts
        a new run, which starts from the calibration state, as on the real rig: with `power_on`
        set (caic boards) the mechanism as at power-on (`_power_on`), else the support back in
        under the mechanism as the last run left it (Rig.support_for_pretension)."""
        if self._started:
            self._started = False
            self.sessions += 1
            if self.sessions > 1:
                if self.power_on is not None:
                    self._power_on(self.power_on())
                else:
                    self.rig.support_for_pretension()
            self._sat_cycles = [0] * len(self.ids)

    def _power_on(self, rig: Rig) -> None:
        """A new plant, as at power-on (the cables slack at their assembled lengths, the disc
        straight on its support, the sensors' noise from its seed), under these drives: what they
        measure and integrate of the plant (encoder counts, the current and velocity loops, the
        braking ramps) starts from it; what the master wrote (PDO mapping, gains, timeouts,
        0x605A, the analog adjustment) stays."""
        self.rig = rig
        self.boards.rig = rig
        if self.boards.servo is not None:
            self.boards.servo = type(self.boards.servo)(rig)
        self.boards.kinds = [None] * len(self.ids)
        self.boards.targets = np.zeros(len(self.ids))
        for d in self.drives:
            d._since = None   # a timed transition counted on the old plant's clock starts anew

    def _check_faults(self, i, node, d, saturated: bool, counts: int) -> None:
        """Drive i's own protection at a SYNC: its current limit held for longer than
        over_current_s (EMCY 0x2310) or its nut outside the travel (0x8611) faults it."""
        if not d.enabled:
            self._sat_cycles[i] = 0
            return
        self._sat_cycles[i] = self._sat_cycles[i] + 1 if saturated else 0
        code = None
        if self._sat_cycles[i] > self._over_current_cycles:
            code = EMCY_OVER_CURRENT
        elif abs(counts * self.rig.p.encoder_m_per_count) > self._travel:
            code = EMCY_FOLLOWING_ERROR
        if code is not None:
            d.fault()
            node.emcy.send(code, 0x01)

    def _run_clock(self) -> None:
        """The plant on its own clock, in slices of the boards' loop period (1 ms) of wall time
        (absolute deadlines; a slice that starts late is counted and run at once), so that a SYNC
        samples the plant as it is and its commands act from the next slice, as on the real rig
        (whole 10 ms periods would add up to a period of delay the hardware does not have: with it
        tension-based CAIC oscillated in wall-clock runs); the drives' timed transitions on the
        plant's clock, once the network is OPERATIONAL. on_period after each whole period."""
        period = self.rig.p.plant.control_period_s
        tick = self.boards.tick_s
        per = max(1, round(period / tick))
        k = 0
        next_t = time.perf_counter()
        while not self._stop.is_set():
            next_t += tick
            wait = next_t - time.perf_counter()
            if wait > 0:
                if self._stop.wait(wait):
                    return
            elif -wait > period:
                self.late_periods += 1
                next_t = time.perf_counter()
            with self._lock:
                if not any(n.nmt.state == "OPERATIONAL" for n in self.nodes):
                    continue
                for d in self.drives:
                    d.tick(self.rig.time)
                self._period_commands()
                self.boards.run_period(1)
                k += 1
                if k % per == 0 and self.on_period is not None:
                    self.on_period(self.rig)

    def _period_commands(self) -> None:
        """What each drive's power stage does over the coming period (the subclass's)."""

    def _stamp(self, timestamp) -> float:
        """When a frame came (its receive timestamp), on the clock the drives' timers count: the
        plant's in lock-step (the plant stands still between SYNCs, so its time now is its time
        when the frame was sent), else this machine's monotonic clock at the frame's arrival."""
        return arrival(timestamp) if self.own_clock else self.rig.time

    def _timers_at_sync(self) -> None:
        """Lock-step (under the lock, at a SYNC once its RPDOs are taken): the drives' timers on
        the plant's time."""
        if not self.own_clock:
            self._watch_once(self.rig.time)

    def _watch(self) -> None:
        """Sleeps until the earliest moment a timed check could fire (at most WATCH_S), then
        checks: one wake-up per timeout while the master is alive, not a poll every few ms."""
        wait = self.WATCH_S
        while not self._stop.wait(wait):
            with self._lock:
                wait = self._watch_once(time.monotonic())

    def _watch_once(self, now: float) -> float:
        """The drives' timed checks at `now` (the timers' clock, see _stamp); how long the watchdog
        thread may sleep until one could fire."""
        return self.WATCH_S

    def states(self) -> list:
        return [d.state for d in self.drives]


class EmulatedBoards(BusDrives):
    """The project's own cable boards (their EDS, caic_drive.eds; node ids 1..3 by default)."""

    def __init__(self, rig: Rig, network: canopen.Network, node_ids=(1, 2, 3),
                 over_current_s: float = 0.5, travel_m: float | None = None, own_clock: bool = False,
                 hold_until_detached: bool = False):
        super().__init__(rig, network, node_ids, over_current_s, travel_m, own_clock, hold_until_detached)
        p = rig.p
        self.boards = Boards(rig)   # each board's latched command and tension loop
        for nid, loop in zip(self.ids, self.boards.loops):
            node = drive_node(nid, canopen.import_od(str(EDS), nid))
            network.add_node(node)
            node.sdo[0x2101].raw = p.tension_N_per_code
            node.sdo[0x2102].raw = p.encoder_m_per_count
            for kind, index in LOOP_OBJECTS.items():
                node.sdo[index][LOOP_PERIOD_SUB].raw = loop[kind].period_s
            node.rpdo.read(from_od=True)
            node.tpdo.read(from_od=True)
            self.nodes.append(node)
        # the quick stop option code until a host writes one: the EDS's
        self.drives = [Drive402(node.object_dictionary[0x605A].default) for node in self.nodes]
        self._target = np.zeros(len(self.ids))
        self._mode = [CST] * len(self.ids)
        self._cw = [0] * len(self.ids)
        self._last_rpdo = [self._stamp(None)] * len(self.ids)   # when each last came (see _stamp)
        self.quick_stop_delay = [None] * len(self.ids)  # [s] last RPDO to watchdog quick stop (timers' clock)
        nut_N_per_Nm = p.screw_ratio_rad_per_m   # nut force per motor torque (before the screw's friction)
        self._fmax = nut_N_per_Nm * p.motor.torque_constant_Nm_per_A * p.motor.current_limit_A
        self._N_per_rated_torque = nut_N_per_Nm * RATED_TORQUE_NM
        counts, codes = rig.read()
        self._counts_prev, self._codes_prev = counts.tolist(), codes.tolist()
        self._period = p.plant.control_period_s
        self._tpdo_cob = [(node.tpdo[1].cob_id, node.tpdo[2].cob_id) for node in self.nodes]
        self._tpdo2_every = self.nodes[0].tpdo[2].trans_type
        self._rpdo_timeout = [node.sdo[0x2103].raw / 1000.0 for node in self.nodes]
        # what this firmware implements: its PDOs as its EDS maps them, its SYNC, its period
        self._fixed = []   # per board: (index, sub) -> the value its firmware implements
        for node in self.nodes:
            od, fixed = node.object_dictionary, {}
            for comm, mapping in PDO_OBJECTS:
                fixed[(comm, 1)] = od[comm][1].default & 0x7FF   # the COB-ID (valid bit aside)
                fixed[(comm, 2)] = od[comm][2].default
                for sub in range(od[mapping][0].default + 1):
                    fixed[(mapping, sub)] = od[mapping][sub].default
            self._fixed.append(fixed)
        self._period_obj = interpolation_period(p.plant.control_period_s)
        for i, node in enumerate(self.nodes):
            node.rpdo[1].add_callback(lambda m, i=i: self._on_rpdo(i, m))
            node.add_write_callback(lambda index, subindex, od, data, i=i: self._on_write(i, index, subindex, od, data))
            node.add_read_callback(lambda index, subindex, od, i=i: self._on_read(i, index))
        network.subscribe(SYNC_COB, self._on_sync)
        network.subscribe(NMT_COB, self._on_nmt)

    # --- the bus side --------------------------------------------------------------------------
    def _on_read(self, i: int, index: int):
        if index == 0x6061:   # modes of operation display: the mode the board runs
            return self._mode[i]
        return None

    def _on_write(self, i: int, index: int, subindex: int, od, data: bytes) -> None:
        """SDO writes the firmware checks: its fixed PDO mapping (changed only in PRE-OPERATIONAL,
        and only to what it implements), its SYNC COB-ID, its interpolation period."""
        value = od.decode_raw(data)
        if (index, subindex) in self._fixed[i]:
            if self.nodes[i].nmt.state != "PRE-OPERATIONAL":
                raise canopen.sdo.SdoAbortedError(SDO_DEVICE_STATE)
            fixed = self._fixed[i][(index, subindex)]
            if subindex == 1 and index in (c for c, _ in PDO_OBJECTS):
                ok = value & 0x7FF == fixed                        # the COB-ID, enabled or not
            elif subindex == 0:
                ok = value in (0, fixed)                            # disabled while mapping, or whole
            else:
                ok = value == fixed
            if not ok:
                raise canopen.sdo.SdoAbortedError(SDO_NOT_MAPPABLE if index >= 0x1600 else SDO_INCOMPATIBLE)
        elif index == 0x1005 and od.decode_raw(data) & 0x7FF != SYNC_COB:
            raise canopen.sdo.SdoAbortedError(SDO_INCOMPATIBLE)     # it listens to 0x80 only
        elif index == 0x60C2 and value != self._period_obj[subindex - 1]:
            raise canopen.sdo.SdoAbortedError(SDO_VALUE_RANGE)       # its control period is fixed
        if index == 0x605A:  # the quick stop option code
            if not 0 <= value <= 8:
                raise canopen.sdo.SdoAbortedError(SDO_VALUE_RANGE)
            with self._lock:
                self.drives[i].quick_stop_option = value
        if index == 0x6060:  # the mode, set by SDO (it also comes in every RPDO)
            with self._lock:
                self._mode[i] = value
        if index == 0x2103:  # the RPDO timeout, set by SDO
            self._rpdo_timeout[i] = struct.unpack("<H", data)[0] / 1000.0
        elif index in _KIND_OF_OBJECT and subindex in _GAIN_OF_SUB:   # a tension-loop gain
            value = struct.unpack("<f", data)[0]
            with self._lock:
                try:
                    self.boards.loops[i][_KIND_OF_OBJECT[index]].configure(**{_GAIN_OF_SUB[subindex]: value})
                except ValueError:   # refused: the SDO aborts, the loop keeps its gains
                    raise canopen.sdo.SdoAbortedError(SDO_VALUE_RANGE) from None

    def _on_rpdo(self, i: int, pdo_map) -> None:
        cw, mode, torque, tension = RPDO1.unpack_from(pdo_map.data)
        with self._lock:
            self._cw[i] = cw
            self._mode[i] = mode
            self._target[i] = torque / 1000.0 if mode == CST else tension * TENSION_UNIT_N
            self._last_rpdo[i] = self._stamp(pdo_map.timestamp)

    def _on_sync(self, can_id, data, timestamp) -> None:
        with self._lock:
            if not any(n.nmt.state == "OPERATIONAL" for n in self.nodes):
                return
            self._resets()
            self._new_session()
            for i, d in enumerate(self.drives):   # 1. the RPDO latched with this SYNC
                d.tick(self.rig.time)
                if self.nodes[i].nmt.state == "OPERATIONAL":   # a drive not OPERATIONAL takes no PDO
                    d.command(self._cw[i])
            self._timers_at_sync()
            held = self._held
            if held:   # the bring-up, held: the encoders as they stand, the last tension codes
                counts, codes = self.rig.counts().tolist(), self._codes_prev
            else:
                counts, codes = self.rig.sample()      # 2. the inputs, sampled at the SYNC
                if self.on_sample is not None:
                    self.on_sample(self.rig)
                counts, codes = counts.tolist(), codes.tolist()   # Python ints: cheaper per drive
            self.cycles += 1
            self.pdo_syncs += 1
            force = self.rig.data.actuator_force[:len(self.ids)].tolist()
            tpdo2 = self.pdo_syncs % self._tpdo2_every == 0
            for i, (node, d) in enumerate(zip(self.nodes, self.drives)):
                if not held:
                    self._check_faults(i, node, d, abs(force[i]) >= 0.999 * self._fmax, counts[i])
                if node.nmt.state != "OPERATIONAL":   # a drive that is not sends no PDO
                    continue
                # the TPDO layouts of the EDS: 1A00 every SYNC, 1A01 every 10th (1801 type 10)
                self.network.send_message(self._tpdo_cob[i][0], TPDO1.pack(d.statusword, counts[i], codes[i]))
                if tpdo2:
                    vel = round((counts[i] - self._counts_prev[i]) / self._period)
                    per_mille = round(force[i] / self._N_per_rated_torque * 1000)
                    self.network.send_message(self._tpdo_cob[i][1], TPDO2.pack(
                        min(max(vel, -2**31), 2**31 - 1), min(max(per_mille, -32768), 32767)))
            self._counts_prev, self._codes_prev = counts, codes
            self._heartbeats_at_sync()
            self._period_commands()   # 3. the coming period under the latched commands
            if not (self.own_clock or held):
                self.boards.run_period()

    def _power_on(self, rig: Rig) -> None:
        super()._power_on(rig)
        counts, codes = rig.read()
        self._counts_prev, self._codes_prev = counts.tolist(), codes.tolist()
        if not self.own_clock:   # the RPDOs' arrival on the new plant's clock: now
            self._last_rpdo = [rig.time] * len(self.ids)

    def _period_commands(self) -> None:
        """Each drive's latched command for the coming period (firmware_sim.board_loop): a mode
        the board does not have leaves the power stage off; a quick stop brakes (zero volts
        across the winding, power on) until the state machine disables it."""
        for i, d in enumerate(self.drives):
            if d.enabled:
                self.boards.latch(i, _KIND_OF_MODE.get(self._mode[i]), self._target[i])
            else:
                braking = d.state in ("QUICK STOP ACTIVE", "FAULT REACTION ACTIVE")
                self.boards.latch(i, DUTY if braking else None, 0.0)

    def _watch_once(self, now: float) -> float:
        """The RPDO watchdog: a drive without RPDOs for longer than 0x2103 quick-stops (the time
        on the timers' clock: the plant's in lock-step, see BusDrives)."""
        wait = self.WATCH_S
        for i, d in enumerate(self.drives):
            timeout = self._rpdo_timeout[i]
            if not (d.enabled and timeout > 0):
                continue
            left = self._last_rpdo[i] + timeout - now
            if left < 0:
                d.quick_stop()
                self._target[i] = 0.0
                self.quick_stop_delay[i] = now - self._last_rpdo[i]
            else:
                wait = min(wait, left + 1e-4)
        return wait
