"""How long a CAN 2.0A frame holds the bus: its bits on the wire, stuff bits counted from the
frame's own bits, and a bus's load from the traffic on it. Both ends speak this (the host's
planned load, the emulated bus's timing in firmware_sim.canbus, a CAN log read back).

Source: Bosch, CAN Specification version 2.0 (1991), part A (standard format; ISO 11898-1:2015
section 10 says the same of the classical base frame):
  - a data frame is START OF FRAME (1 dominant bit), the ARBITRATION FIELD (11-bit identifier,
    RTR), the CONTROL FIELD (IDE, r0, the 4-bit DATA LENGTH CODE), the DATA FIELD (0..8 bytes,
    most significant bit first), the CRC FIELD (15-bit CRC SEQUENCE and the CRC DELIMITER), the
    ACK FIELD (ACK SLOT, ACK DELIMITER) and END OF FRAME (7 recessive bits) (part A section 3.1.1);
    frames are separated by INTERFRAME SPACE, whose INTERMISSION is 3 bits (section 3.1.5);
  - the CRC SEQUENCE is the remainder of the destuffed bits from START OF FRAME to the end of the
    DATA FIELD times x^15, divided by x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1 (0x4599),
    the register starting at 0 (section 3.1.1, CRC FIELD);
  - START OF FRAME through the CRC SEQUENCE are bit-stuffed: after 5 consecutive bits of one
    value the transmitter inserts a bit of the other value, which counts towards the next run
    (section 5, BIT STREAM CODING); CRC DELIMITER, ACK FIELD and END OF FRAME are not stuffed.
So a frame of n data bytes is 34 + 8n stuffed bits, at most floor((34 + 8n - 1) / 4) stuff bits
(Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN) schedulability analysis: refuted,
revisited and revised", Real-Time Systems 35, 2007, eq. 3), and 13 more (CRC delimiter, ACK slot
and delimiter, EOF, intermission): 47 + 8n + stuff bits, 135 at most for 8 bytes.
"""
from __future__ import annotations

CRC15_POLY = 0x4599
FIXED_TAIL_BITS = 1 + 1 + 1 + 7 + 3   # CRC delimiter, ACK slot, ACK delimiter, EOF, intermission
HEADER_BITS = 1 + 11 + 1 + 1 + 1 + 4  # SOF, identifier, RTR, IDE, r0, DLC


def _crc15_table() -> list:
    table = []
    for byte in range(256):
        crc = byte << 7
        for _ in range(8):
            crc = ((crc << 1) ^ CRC15_POLY) if crc & 0x4000 else crc << 1
        table.append(crc & 0x7FFF)
    return table


_CRC15 = _crc15_table()


def crc15(message: bytes) -> int:
    """The CAN CRC-15 of whole bytes, MSB first, the register starting at 0 (leading zero bits do
    not change it, so a bit string is padded in front to whole bytes)."""
    crc = 0
    for b in message:
        crc = ((crc << 8) & 0x7FFF) ^ _CRC15[((crc >> 7) ^ b) & 0xFF]
    return crc


def stuffed_bits(arbitration_id: int, data: bytes = b"", remote: bool = False) -> str:
    """The bits START OF FRAME..CRC SEQUENCE of a CAN 2.0A frame, before stuffing, as '0'/'1'."""
    if not 0 <= arbitration_id <= 0x7FF:
        raise ValueError(f"arbitration_id: an 11-bit identifier, got 0x{arbitration_id:X}")
    n = len(data)
    if n > 8:
        raise ValueError(f"data: at most 8 bytes in CAN 2.0, got {n}")
    # SOF 0, id, RTR, IDE 0, r0 0, DLC (a remote frame carries the DLC, no data)
    header = (arbitration_id << 7) | (int(remote) << 6) | n
    body = b"" if remote else bytes(data)
    value = (header << (8 * len(body))) | int.from_bytes(body, "big")
    width = HEADER_BITS + 8 * len(body)
    pad = (-width) % 8   # zeros in front: whole bytes, same CRC
    crc = crc15(value.to_bytes((width + pad) // 8, "big"))
    return format(value, f"0{width}b") + format(crc, "015b")


def stuff_count(bits: str) -> int:
    """Stuff bits a transmitter inserts into `bits` (after every 5 equal bits one of the other
    value, which starts the next run)."""
    count, i, n = 0, 0, len(bits)
    run_bit, run = None, 0
    while i < n:
        b = bits[i]
        if b == run_bit:
            run += 1
        else:
            run_bit, run = b, 1
        i += 1
        if run == 5:
            count += 1
            run_bit, run = ("1" if b == "0" else "0"), 1   # the stuff bit begins the next run
    return count


def _stuff_step(state: int, bit: int) -> tuple[int, int]:
    """One bit through the stuffing rule: state = last bit * 5 + its run (0..4); (state, stuffed)."""
    last, run = divmod(state, 5)
    run = run + 1 if bit == last else 1
    if run == 5:
        return (1 - bit) * 5 + 1, 1   # the stuff bit, of the other value, begins the next run
    return bit * 5 + run, 0


def _stuff_table() -> list:
    """Per state and byte (MSB first): the state after it and the stuff bits it took."""
    table = []
    for state in range(10):
        row = []
        for byte in range(256):
            st, n = state, 0
            for k in range(7, -1, -1):
                st, c = _stuff_step(st, (byte >> k) & 1)
                n += c
            row.append((st, n))
        table.append(row)
    return table


_STUFF = _stuff_table()


def _lead_table() -> list:
    """Per value of a frame's first two bits (START OF FRAME, the identifier's first; 34 + 8n
    stuffed bits leave two in front of whole bytes): the state after them from the state before
    START OF FRAME, and the stuff bits they took."""
    table = []
    for bits in range(4):
        st, n = 5, 0
        for k in (1, 0):
            st, c = _stuff_step(st, (bits >> k) & 1)
            n += c
        table.append((st, n))
    return table


_LEAD = _lead_table()


def frame_bits(arbitration_id: int, data: bytes = b"", remote: bool = False) -> int:
    """Bits a CAN 2.0A frame holds the bus for, stuff bits and the 3-bit intermission included
    (stuffed_bits and stuff_count, byte by byte through a table: the emulated bus counts every
    frame it carries)."""
    if not 0 <= arbitration_id <= 0x7FF:
        raise ValueError(f"arbitration_id: an 11-bit identifier, got 0x{arbitration_id:X}")
    n = len(data)
    if n > 8:
        raise ValueError(f"data: at most 8 bytes in CAN 2.0, got {n}")
    header = (arbitration_id << 7) | (int(remote) << 6) | n
    body = b"" if remote else bytes(data)
    nbytes = len(body)
    value = (header << (8 * nbytes)) | int.from_bytes(body, "big")
    width = HEADER_BITS + 8 * nbytes
    # the CRC over the bits padded in front to whole bytes (19 header bits: 5 zeros)
    crc = crc15(value.to_bytes((width + 7) // 8, "big"))
    value = (value << 15) | crc
    width += 15
    # from "last bit 1, run 0" (the first bit, SOF 0, starts a run), the two bits in front of
    # whole bytes (width is 34 + 8n) through _LEAD, then byte by byte
    state, count = _LEAD[value >> (width - 2)]
    table = _STUFF
    for byte in (value & ((1 << (width - 2)) - 1)).to_bytes((width - 2) // 8, "big"):
        state, c = table[state][byte]
        count += c
    return width + count + FIXED_TAIL_BITS


def worst_case_bits(dlc: int) -> int:
    """The most bits a frame of dlc data bytes can take (every stuff bit it can have)."""
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def load(bits_per_period: float, period_s: float, bitrate: float) -> float:
    """Bus load: the share of the bus's time the frames of one period hold it."""
    return bits_per_period / (bitrate * period_s)
