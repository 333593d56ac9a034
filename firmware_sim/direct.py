"""The plant in this process, read and driven as a board would be: the link `caic sim rig` uses.

Like the emulated CAN drives and the serial board it samples the sensors when asked, holds each
command for one control period and keeps the calibration support in for the rig's pretension time.
"""
from __future__ import annotations

import numpy as np

from caic.drivers import Feedback, Link
from firmware_sim.rig import Rig


class DirectLink(Link):
    def __init__(self, rig: Rig):
        self.rig, self.n = rig, rig.p.n_cables
        self.m_per_count = rig.p.encoder_m_per_count
        self._N_per_code = rig.p.tension_N_per_code
        self._states = ("OPERATION ENABLED",) * self.n

    def open(self) -> None:
        pass

    def _receive(self, wait_s: float) -> Feedback:
        counts, codes = self.rig.read()
        return Feedback(counts, codes * self._N_per_code, self._states)

    def write(self, cmd) -> None:
        self.rig.release_support_on_time()
        self.rig.advance(np.asarray(cmd, dtype=float))

    def close(self) -> None:
        pass
