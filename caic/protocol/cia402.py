"""The cable drive on CAN: CiA 402 in cyclic synchronous torque mode, as its EDS describes it.

Both ends use these: the master (caic.drivers.can402) and the emulated drives (firmware_sim.boards).
Per cycle the master sends RPDO1 (controlword, target torque) and a SYNC; each drive answers with
TPDO1 (statusword, position, cable tension) every SYNC and TPDO2 (velocity, torque) every 10th.
"""
from __future__ import annotations

import pathlib
import struct

import can
from canopen.profiles.p402 import State402

DEVICES = pathlib.Path(__file__).resolve().parent / "devices"
EDS = DEVICES / "caic_drive.eds"   # the drive's object dictionary and PDO mapping (CiA 306)
DBC = DEVICES / "caic_drive.dbc"   # the same traffic for cantools and bus tools

# the byte layouts of the EDS's PDO mappings (struct formats; tests check them against the EDS)
RPDO1 = struct.Struct("<Hh")   # 1600: controlword, target torque [per mille]
TPDO1 = struct.Struct("<HiH")  # 1A00: statusword, position actual [counts], cable tension [code]
TPDO2 = struct.Struct("<ih")   # 1A01: velocity actual [counts/s], torque actual [per mille]

CST = 10                                        # 0x6060 modes of operation: cyclic synchronous torque
CW_ENABLE = State402.CW_OPERATION_ENABLED       # 0x000F
CW_QUICK_STOP = State402.CW_QUICK_STOP          # 0x0002
SW_MASK = State402.SW_MASK                      # state -> (statusword mask, bits)
SYNC_COB = 0x80


def state_of(statusword: int) -> str:
    """The 402 state a statusword reports (canopen's masks), or 'UNKNOWN'."""
    return next((s for s, (mask, bits) in SW_MASK.items() if statusword & mask == bits), "UNKNOWN")


class Feed(can.Listener):
    """Hands every frame a python-can Notifier reads to canopen through `Network.notify`, the
    stack's public entry for a reader it does not own (so that a cycle can later read the same
    bus in its own thread and feed canopen the same way)."""

    def __init__(self, network):
        self.network = network

    def on_message_received(self, msg: can.Message) -> None:
        self.network.notify(msg.arbitration_id, msg.data, msg.timestamp)


def dispatch_pending(bus: can.BusABC, network) -> None:
    """Feed canopen every frame already queued on bus, without waiting."""
    while (msg := bus.recv(0)) is not None:
        network.notify(msg.arbitration_id, msg.data, msg.timestamp)
