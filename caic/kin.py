"""Cable kinematics of a chain of 2-DOF segments: a thin class over caic_kin (csrc/)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from caic._native import check, dptr, ffi, lib
from caic.errors import ConfigError


@dataclass(frozen=True)
class Segment:
    """A universal joint of half-length L [m] with a moving disc of radius R [m] whose first cable
    sits at angle phi [rad] from x; the three cables are 120 degrees apart (eqs. 1, 33-35)."""

    R: float
    L: float
    phi: float = 0.0


class Chain:
    """Segments stacked base to tip. Joint angles theta are (theta1, theta2) per segment,
    shape (2*n_seg,); cables are 3 per segment, segment by segment, shape (3*n_seg,). The cables
    of segment j end on disc j and pass through guide holes in discs 0..j-1 (see caic_kin.h)."""

    def __init__(self, segments):
        segments = list(segments)
        if not 1 <= len(segments) <= lib.CAIC_KIN_MAX_SEG:
            raise ConfigError(f"segments: a chain has 1 to {lib.CAIC_KIN_MAX_SEG} segments, "
                              f"got {len(segments)}")
        self.segments = tuple(segments)
        self.n_seg = len(segments)
        self.n_joints = 2 * self.n_seg
        self.n_cables = 3 * self.n_seg
        segs = ffi.new("caic_kin_segment[]", self.n_seg)
        for i, s in enumerate(segments):
            if not isinstance(s, Segment):
                raise ConfigError(f"segments[{i}]: expected a caic.Segment, got {type(s).__name__}")
            for name in ("R", "L", "phi"):
                value = getattr(s, name)
                if not isinstance(value, (int, float, np.floating, np.integer)) \
                        or not math.isfinite(value):
                    raise ConfigError(f"segments[{i}].{name}: must be a finite number, got {value!r}")
            segs[i].R_m, segs[i].L_m, segs[i].phi_rad = float(s.R), float(s.L), float(s.phi)
        self._c = ffi.new("caic_kin_chain *")
        try:
            check(lib.caic_kin_init(self._c, segs, self.n_seg))
        except ConfigError as exc:
            raise ConfigError(f"segments: {exc}") from None

    def _joints(self, name, v) -> np.ndarray:
        a = np.ascontiguousarray(v, dtype=np.float64)
        if a.shape != (self.n_joints,):
            raise ValueError(f"{name}: expected shape ({self.n_joints},), got {a.shape}")
        return a

    def cable_lengths(self, theta) -> np.ndarray:
        """Cable lengths [m] at joint angles theta [rad]."""
        th = self._joints("theta", theta)
        out = np.empty(self.n_cables)
        check(lib.caic_kin_lengths(self._c, dptr(th), dptr(out)), {"theta": th})
        return out

    def cable_rates(self, theta, theta_dot) -> np.ndarray:
        """Cable length rates [m/s]: the analytic Jacobian at theta times theta_dot [rad/s]."""
        return self.lengths_and_rates(theta, theta_dot)[1]

    def lengths_and_rates(self, theta, theta_dot):
        """(cable_lengths, cable_rates) from one evaluation of the chain's frames."""
        th = self._joints("theta", theta)
        td = self._joints("theta_dot", theta_dot)
        l, ld = np.empty(self.n_cables), np.empty(self.n_cables)
        check(lib.caic_kin_rates(self._c, dptr(th), dptr(td), dptr(l), dptr(ld)),
              {"theta": th, "theta_dot": td})
        return l, ld

    def jacobian(self, theta) -> np.ndarray:
        """dl/dtheta [m/rad], shape (3*n_seg, 2*n_seg)."""
        th = self._joints("theta", theta)
        J = np.empty((self.n_cables, self.n_joints))
        check(lib.caic_kin_jacobian(self._c, dptr(th), dptr(J)), {"theta": th})
        return J

    def disc_poses(self, theta) -> np.ndarray:
        """Every moving disc's frame in the base frame, (n_seg, 4, 4): for disc j the homogeneous
        transform T_1 ... T_j of eq. (1), its origin at the disc's centre in its cable plane [m]."""
        th = self._joints("theta", theta)
        T = np.empty((self.n_seg, 4, 4))
        check(lib.caic_kin_poses(self._c, dptr(th), dptr(T)), {"theta": th})
        return T

    def tip_position(self, theta) -> np.ndarray:
        """The last disc's centre in the base frame [m], (3,)."""
        return self.disc_poses(theta)[-1, :3, 3].copy()
