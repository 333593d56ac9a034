"""One emulated CiA 402 drive's own parts, what every kind of emulated drive has: the power state
machine (`Drive402`: controlword in, statusword out, its timed transitions) and the NMT slave whose
heartbeat runs on the drives' clock (`DriveNmt`, in a canopen.LocalNode built by `drive_node`),
with the CiA 301 codes they and the drives' SDO servers speak. The drives of one rig on one bus
are firmware_sim.bus_drives.BusDrives; the project's boards firmware_sim.boards, the EPOS4s
firmware_sim.epos4.
"""
from __future__ import annotations

import threading

import can
import canopen
import canopen.nmt

from caic.protocol.cia402 import SW_FOLLOWS, SW_MASK

SDO_VALUE_RANGE = 0x06090030   # CiA 301 abort codes: value range of parameter exceeded,
SDO_NOT_MAPPABLE = 0x06040041  # object cannot be mapped to the PDO,
SDO_INCOMPATIBLE = 0x06040043  # general parameter incompatibility,
SDO_DEVICE_STATE = 0x08000022  # data cannot be transferred because of the present device state

NMT_COB, NMT_START = 0x000, 0x01   # CiA 301: the NMT command and "start remote node"
HEARTBEAT_COB = 0x700              # + node id: the heartbeat and the boot-up message (CiA 301)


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
