"""The plant in this process, read and driven as a board would be: the link `caic sim rig` uses.

Like the emulated CAN drives and the serial board it samples the sensors when asked, holds each
command for one control period and keeps the calibration support in for the rig's pretension time.

`io_delay_cycles` states when a command acts relative to the sample it was computed from: 0 is the
paper's myRIO rig (sensing and output in the same 10 ms tick: the command computed from sample k
acts over [k, k+1]); 1 is a SYNC-based drive (it samples at SYNC k and applies the command that
arrived before it, so the command computed from SYNC k's sample acts from SYNC k+1, and the period
[k, k+1] runs on the command before). The samples are always current; the commands queue.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from caic.drivers import Feedback, Link
from firmware_sim.rig import Rig


class DirectLink(Link):
    def __init__(self, rig: Rig, io_delay_cycles: int = 0):
        if isinstance(io_delay_cycles, bool) or not isinstance(io_delay_cycles, int) or io_delay_cycles < 0:
            raise ValueError(f"io_delay_cycles: an integer >= 0, got {io_delay_cycles!r}")
        self.rig, self.n = rig, rig.p.n_cables
        self.io_delay_cycles = io_delay_cycles
        self.m_per_count = rig.p.encoder_m_per_count
        self._N_per_code = rig.p.tension_N_per_code
        self._states = ("OPERATION ENABLED",) * self.n
        # the commands received and not yet applied (a drive applies zero before its first)
        self._queued = deque(np.zeros(self.n) for _ in range(io_delay_cycles))

    def open(self) -> None:
        pass

    def _receive(self, wait_s: float) -> Feedback:
        counts, codes = self.rig.read()
        return Feedback(counts, codes * self._N_per_code, self._states)

    def write(self, cmd) -> None:
        cmd = np.asarray(cmd, dtype=float)
        if self.io_delay_cycles:
            self._queued.append(cmd)
            cmd = self._queued.popleft()
        self.rig.release_support_on_time()
        self.rig.advance(cmd)

    def close(self) -> None:
        pass
