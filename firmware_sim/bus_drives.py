"""The emulated drives of one rig on a canopen network (`BusDrives`), what every kind shares: the
bus reading (a reader thread, or the caller's thread after `detach`), NMT start as a new session,
the plant's clock (advanced at each SYNC, or on a thread of its own), the drives' heartbeats on
it, their own protection (current limit, travel) and a watchdog for their timed checks. The kinds
are firmware_sim.boards.EmulatedBoards (the project's boards) and firmware_sim.epos4.EmulatedEpos4.
a host that dies does not leave the cables pulling.

The drives' clock (BusDrives): every timer a drive keeps (the RPDO watchdog, an EPOS4's heartbeat
consumer, the quick stop ramp) counts the plant's time. In lock-step the plant stands still
between SYNCs, so a host whose thread pauses (its heartbeat thread still sending) stops time for
the drives too, and each frame counts as come at the plant time it was sent at, however late it is
handled; on the wall clock a frame counts as come when it came off the bus (its receive
timestamp), not when the drive got to it.
"""
from __future__ import annotations

import threading
import time

import can
import canopen
import numpy as np

from caic.protocol.cia402 import Feed, dispatch_pending
from firmware_sim.drive402 import HEARTBEAT_COB, NMT_START
from firmware_sim.rig import Rig

ARRIVAL_MAX_AGE_S = 5.0   # [s] a receive timestamp older than this (or ahead) is not this machine's clock
EMCY_OVER_CURRENT = 0x2310      # CiA 402 error codes: continuous over-current (the current limit held),
EMCY_FOLLOWING_ERROR = 0x8611   # following error (here: the nut outside its travel)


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

    From `detach` (own_clock False: the drives in the caller's thread) the drives' own heartbeats
    (0x1017) come from their SYNCs, every 0x1017 ms of the plant's time (DriveNmt), drive k's
    first k SYNCs after the first (as drives powered up one after another: an assumption, their
    phases are whatever their power-up left), not from a thread of the wall clock: the bus then
    carries the same frames every run, and a host that times them on its cycles' clock
    (caic.drivers.LockStep) hears them at their period whatever the plant's speed; `attach`
    gives them back to the thread (the host's close, with the plant standing still again)."""

    WATCH_S = 0.05   # [s] the watchdog's longest sleep (a drive enabled meanwhile waits this long)

    def __init__(self, rig: Rig, network: canopen.Network, *, node_ids,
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
        (lock-step in one thread: no hand-off between threads per cycle), and the heartbeats come
        from the SYNCs on the plant's time. With hold_until_detached what the bring-up left queued
        (its last SYNC) is handled still held, whichever thread got to it, and the plant runs from
        the next SYNC: the host's first cycle."""
        if self._reader is not None:
            self._reader.stop(1.0)
            self._reader = None
        if not self.own_clock:
            with self._lock:
                self._plant_heartbeats(True)
        if self._held:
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
