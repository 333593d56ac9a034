"""The single actuator of the paper's Section V: eq. (2) with the unknown load of the text.

    M l'' + D l' + K l + G = Fe(t) + u,      regulated to l^d = 0, so the error is e = l.

M = 5 kg, D = 100 N s/m (the paper prints "Nm/s", PAPER_NOTES item 7), K = 4000 N/m, G = -10 N,
Fe(t) = 5 sin(20 pi t) + cos(10 pi t - pi/9) N for 2 <= t < 3 s and zero otherwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Section5Plant:
    M: float = 5.0             # [kg]
    D: float = 100.0           # [N s/m]
    K: float = 4000.0          # [N/m]
    G: float = -10.0           # [N] the unknown gravity term
    load_from: float = 2.0     # [s] the load acts for load_from <= t < load_until
    load_until: float = 3.0    # [s]
    e0: float = 0.025          # [m] initial error
    edot0: float = 0.0         # [m/s]

    def load(self, t: float) -> float:
        """The unknown external load Fe(t) [N]."""
        if self.load_from <= t < self.load_until:
            return 5.0 * math.sin(20.0 * math.pi * t) + math.cos(10.0 * math.pi * t - math.pi / 9.0)
        return 0.0

    def accel(self, t: float, e: float, edot: float, u: float) -> float:
        """d^2e/dt^2 [m/s^2] under actuation force u [N]."""
        return (self.load(t) + u - self.D * edot - self.K * e - self.G) / self.M
