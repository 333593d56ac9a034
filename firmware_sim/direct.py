"""The plant in this process, read and driven as a board would be: the link `caic sim rig` uses.

Like the emulated CAN drives and the serial board it samples the sensors when asked, holds each
command for one control period (firmware_sim.board_loop: a duty, or with force_loop "board" a
tension set-point that each board's own 1 kHz loop follows) and keeps the calibration support in
for the rig's pretension time.

`io_delay_cycles` states when a command acts relative to the sample it was computed from: 0 is the
paper's myRIO rig (sensing and output in the same 10 ms tick: the command computed from sample k
acts over [k, k+1]); 1 is a SYNC-based drive (it samples at SYNC k and applies the command that
arrived before it, so the command computed from SYNC k's sample acts from SYNC k+1, and the period
[k, k+1] runs on the command before). The samples are always current; the commands queue.

`drive` names what drives each motor: "hbridge" (the paper's PWM H-bridge, duties), or a servo
drive with its own loops (the plant's [servo] table, firmware_sim.board_loop.ServoDrives) in
cyclic synchronous velocity ("csv") or torque ("cst") mode, commanded by the host's force loop.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from caic.drivers import DUTY, FORCE_LOOPS, TORQUE, VELOCITY, Feedback, Link
from caic.protocol import check_loop_gains
from firmware_sim.board_loop import Boards
from firmware_sim.rig import Rig


DRIVES = {"hbridge": DUTY, "csv": VELOCITY, "cst": TORQUE}   # what drives a motor -> the host's command


class DirectLink(Link):
    def __init__(self, rig: Rig, io_delay_cycles: int = 0, force_loop: str = "host",
                 board_gains: dict | None = None, drive: str = "hbridge"):
        """board_gains: {kind: {gain: value}} for the boards' loops (firmware_sim.board_loop.LOOPS);
        drive: one of DRIVES."""
        if drive not in DRIVES:
            raise ValueError(f"drive: one of {', '.join(DRIVES)}, got {drive!r}")
        if drive != "hbridge" and force_loop != "host":
            raise ValueError(f"drive {drive!r}: a servo drive's own loops take velocity or torque; the force "
                             f"loop runs on the host (force_loop 'host')")
        if drive != "hbridge" and rig.p.servo is None:
            raise ValueError(f"drive {drive!r}: the rig file has no [servo] table")
        if isinstance(io_delay_cycles, bool) or not isinstance(io_delay_cycles, int) or io_delay_cycles < 0:
            raise ValueError(f"io_delay_cycles: an integer >= 0, got {io_delay_cycles!r}")
        if force_loop not in FORCE_LOOPS:
            raise ValueError(f"force_loop: one of {', '.join(FORCE_LOOPS)}, got {force_loop!r}")
        self.rig, self.n = rig, rig.p.n_cables
        self.io_delay_cycles = io_delay_cycles
        self.force_loop = force_loop
        self.drive, self.command = drive, DRIVES[drive]
        self.boards = Boards(rig)
        # what a host's bring-up writes to each board
        self.boards.configure(check_loop_gains(board_gains) if force_loop == "board" else {})
        self.m_per_count = rig.p.encoder_m_per_count
        self._N_per_code = rig.p.tension_N_per_code
        self._states = ("OPERATION ENABLED",) * self.n
        # the commands received and not yet applied (a drive applies zero duty before its first)
        self._queued = deque((np.zeros(self.n), self.command) for _ in range(io_delay_cycles))
        self._fb = None   # this period's sample, once read

    def open(self) -> None:
        pass

    def _receive(self, wait_s: float) -> Feedback:
        # the Link contract: the sample of this period, taken once; a second read before the next
        # write returns it again (the sensors are sampled at the period's instant, as a SYNC does)
        if self._fb is None:
            counts, codes = self.rig.sample()
            self._fb = Feedback(counts, codes * self._N_per_code, self._states)
        return self._fb

    def write(self, cmd, kind: str = DUTY) -> None:
        kind = self._kind(kind)
        cmd = np.asarray(cmd, dtype=float)
        if self.io_delay_cycles:
            self._queued.append((cmd, kind))
            cmd, kind = self._queued.popleft()
        self.boards.latch_all(kind, cmd)
        self.boards.run_period()
        self._fb = None   # the period has run: the next read samples its end

    def close(self) -> None:
        pass
