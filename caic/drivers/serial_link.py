"""A custom motor board on a UART: the COBS protocol of caic.protocol.frame carried by pyserial.

Per cycle the host sends one command frame (a sequence number and a duty per actuator, or with
force_loop "board" a tension set-point for the board's own loop) and the board answers with one
feedback frame of the same sequence number (encoder counts, tension ADC codes, status); at
bring-up the host sends the gains of both of the board's tension loops, each answered the same
way (a board that refuses them answers with its FAULT bit). Bad frames are dropped and counted by the receiver, never raised; a cycle whose
feedback does not arrive before the deadline raises FeedbackTimeout. The board has no object
dictionary, so the scales come from the run file (or from the emulated board).
"""
from __future__ import annotations

import numpy as np
import serial

from caic.drivers import DUTY, FORCE_LOOPS, Feedback, FeedbackTimeout, Link, LinkError
from caic.protocol import check_loop_gains
from caic.protocol.frame import STATUS_ENABLED, STATUS_FAULT, STATUS_WATCHDOG, Receiver, encode_command, encode_gains


def state_of(status: int) -> str:
    if status & STATUS_FAULT:
        return "FAULT"
    if status & STATUS_WATCHDOG:
        return "QUICK STOP ACTIVE"
    return "OPERATION ENABLED" if status & STATUS_ENABLED else "SWITCH ON DISABLED"


class SerialLink(Link):
    @classmethod
    def from_run_file(cls, port, cfg, *, n: int, m_per_count: float, N_per_code: float,
                      board_gains: dict | None) -> SerialLink:
        """The link to one board of a run file's [link] (caic.run_file.SerialLinkConfig) on an open
        port: its n actuators, the scales (the run file's, or an emulated board's own)."""
        return cls(port, n=n, m_per_count=m_per_count, N_per_code=N_per_code, force_loop=cfg.force_loop,
                   board_gains=board_gains)

    def __init__(self, port, n: int, m_per_count: float, N_per_code: float, force_loop: str = "host",
                 board_gains: dict | None = None):
        """port: an open pyserial port (serial.Serial or serial_for_url), read timeouts short.
        force_loop "board": board_gains {loop: {gain: value}} for the loops "tension" and
        "pretension" (caic.protocol.frame.GAINS), sent at open."""
        if force_loop not in FORCE_LOOPS:
            raise ValueError(f"force_loop: one of {', '.join(FORCE_LOOPS)}, got {force_loop!r}")
        self.force_loop = force_loop
        self._board_gains = check_loop_gains(board_gains) if force_loop == "board" else {}
        self.port, self.n = port, n
        self.m_per_count, self.N_per_code = m_per_count, N_per_code
        self.rx = Receiver("feedback")
        self.seq = 0
        self._last = None  # (seq, Feedback): a second read in the same cycle returns it again

    def open(self) -> None:
        for loop, gains in self._board_gains.items():   # each answered by a feedback frame
            self._send(lambda seq: encode_gains(seq, loop, gains))
            try:
                self.read(0.5)
            except LinkError as exc:
                raise LinkError(f"serial board: its {loop} loop's gains: {exc}") from exc
        self.write(np.zeros(self.n))

    def write(self, cmd, kind: str = DUTY) -> None:
        kind = self._kind(kind)
        self._send(lambda seq: encode_command(seq, np.asarray(cmd, dtype=float), kind))

    def _send(self, frame) -> None:
        self.seq = (self.seq + 1) & 0xFF
        try:
            self.port.write(frame(self.seq))
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"serial board: the port failed: {exc}") from exc

    def _receive(self, wait_s: float) -> Feedback | None:
        if self._last is not None and self._last[0] == self.seq:
            return self._last[1]
        try:
            self.port.timeout = min(wait_s, 0.05)
            data = self.port.read(max(1, self.port.in_waiting)) if wait_s > 0 or self.port.in_waiting else b""
        except (serial.SerialException, OSError) as exc:  # e.g. the adapter was unplugged
            raise LinkError(f"serial board: the port failed: {exc}") from exc
        for f in self.rx.feed(data) if data else ():
            if f.seq == self.seq:
                return self._accept(f)
        return None

    def _accept(self, f) -> Feedback:
        if len(f.counts) != self.n:
            raise LinkError(f"serial board: {len(f.counts)} actuators, expected {self.n}")
        states = tuple(state_of(int(s)) for s in f.status)
        bad = [i for i, s in enumerate(states) if s != "OPERATION ENABLED"]
        if bad:
            raise LinkError(f"serial board: actuator {bad[0] + 1} is {states[bad[0]]} "
                            f"(status 0x{int(f.status[bad[0]]):02X})")
        fb = Feedback(f.counts, f.adc * self.N_per_code, states)
        self._last = (self.seq, fb)
        return fb

    def _timed_out(self, timeout_s: float) -> LinkError:
        return FeedbackTimeout(f"serial board: no feedback for frame {self.seq} within "
                               f"{timeout_s * 1e3:.0f} ms ({self.rx.counters})")

    def close(self) -> None:
        """Commands zero (the board's watchdog stops it anyway if that frame never arrives)."""
        try:
            self.port.write(encode_command((self.seq + 1) & 0xFF, np.zeros(self.n)))
            self.port.flush()
        except (serial.SerialException, OSError):
            pass
        finally:
            self.port.close()
