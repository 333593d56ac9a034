"""Cable kinematics of a chain of 2-DOF segments: a thin class over caic_kin (csrc/)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from caic._native import check, dptr, ffi, lib
from caic.errors import ConfigError

#: the topology, named once in caic_kin.h: each segment's cables (120 degrees apart), cable c of
#: segment j at index CABLES_PER_SEGMENT * j + c, and its joints (theta1, theta2), at
#: JOINTS_PER_SEGMENT * j + 0, 1. Every size and index of caic's arrays follows from these.
CABLES_PER_SEGMENT = int(lib.CAIC_KIN_CABLES_PER_SEG)
JOINTS_PER_SEGMENT = int(lib.CAIC_KIN_JOINTS_PER_SEG)


def segment_cables(j: int) -> slice:
    """Segment j's (0-based) cables, as a slice of an array in cable order."""
    return slice(CABLES_PER_SEGMENT * j, CABLES_PER_SEGMENT * (j + 1))


def segment_joints(j: int) -> slice:
    """Segment j's (0-based) joints, as a slice of an array in joint order."""
    return slice(JOINTS_PER_SEGMENT * j, JOINTS_PER_SEGMENT * (j + 1))


#: [m/s^2] the gravity of the controller's statics model: its belief, as the plant's [mechanism]
#: gravity_mps2
GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class Statics:
    """The controller's statics model of one segment: its joint's support stiffness [N m/rad]
    (both axes), its moving disc's mass [kg] and centre of mass above the disc's cable plane [m],
    the joint cross's mass [kg] (at the joint centre)."""

    support_Nm_per_rad: float = 0.0
    disc_mass_kg: float = 0.0
    disc_com_m: float = 0.0
    cross_mass_kg: float = 0.0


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
        self.n_joints = JOINTS_PER_SEGMENT * self.n_seg
        self.n_cables = CABLES_PER_SEGMENT * self.n_seg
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
        self._fit_work = None   # caic_kin_fit's work memory, made on the first fit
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

    def fit(self, lengths, theta, iterations: int = 1):
        """The pose fit (caic_kin_fit): `iterations` Gauss-Newton steps on the normal equations
        from the estimate theta [rad] toward the pose whose cable lengths are `lengths` [m].
        Returns (theta, residual): the new estimate and the lengths' residual after the last step
        to first order [m] (the part of the length error no pose explains). CaicError for a
        singular pose, NonFiniteError for a non-finite input or result; nothing is returned then."""
        l = np.ascontiguousarray(lengths, dtype=np.float64)
        if l.shape != (self.n_cables,):
            raise ValueError(f"lengths: expected shape ({self.n_cables},), got {l.shape}")
        th = self._joints("theta", theta).copy()
        if not isinstance(iterations, (int, np.integer)) or not 1 <= iterations <= lib.CAIC_KIN_FIT_MAX_ITER:
            raise ValueError(f"iterations: must be an integer in 1..{lib.CAIC_KIN_FIT_MAX_ITER}, got {iterations!r}")
        r = np.empty(self.n_cables)
        if self._fit_work is None:
            self._fit_work = ffi.new("caic_kin_fit_work *")
        check(lib.caic_kin_fit(self._c, dptr(l), int(iterations), dptr(th), dptr(r), self._fit_work),
              {"lengths": l, "theta": th})
        return th, r

    def static_torques(self, theta, statics, gravity_mps2: float = GRAVITY_MPS2) -> np.ndarray:
        """The joint torques [N m] the cables must give to hold the chain still at theta
        (caic_kin_static_torques): at rest J'T = tau = gravity's generalised force - K theta.
        statics: one caic.kin.Statics per segment."""
        th = self._joints("theta", theta)
        st = list(statics)
        if len(st) != self.n_seg or not all(isinstance(x, Statics) for x in st):
            raise ValueError(f"statics: one caic.kin.Statics per segment ({self.n_seg}), got {len(st)}")
        key = (tuple(st), float(gravity_mps2))
        if getattr(self, "_statics", (None,))[0] != key:   # built once for a model used every cycle
            m = ffi.new("caic_kin_statics *")
            for j, x in enumerate(st):
                m.support_Nm_per_rad[j], m.disc_mass_kg[j] = x.support_Nm_per_rad, x.disc_mass_kg
                m.disc_com_m[j], m.cross_mass_kg[j] = x.disc_com_m, x.cross_mass_kg
            m.gravity_mps2 = gravity_mps2
            self._statics = (key, m)
        m = self._statics[1]
        tau = np.empty(self.n_joints)
        status = lib.caic_kin_static_torques(self._c, m, dptr(th), dptr(tau))
        if status == lib.CAIC_ERR_COUNT:
            raise ConfigError("statics: masses, supports and gravity must be finite and >= 0")
        check(status, {"theta": th})
        return tau

    def motion_space(self, theta, tau=None, tension=None):
        """(dT, P) at theta (caic_kin_motion_space): P (3n, 3n) the projector onto the range of
        J (the motion space; its complement holds the preloads), and with tau [N m] and tension
        [N] given, dT [N] the smallest tension change in it that makes J'(tension + dT) = tau
        (else None)."""
        th = self._joints("theta", theta)
        P = np.empty((self.n_cables, self.n_cables))
        if self._fit_work is None:
            self._fit_work = ffi.new("caic_kin_fit_work *")
        if tau is None:
            check(lib.caic_kin_motion_space(self._c, dptr(th), ffi.NULL, ffi.NULL, ffi.NULL, dptr(P),
                                            self._fit_work), {"theta": th})
            return None, P
        tq = self._joints("tau", tau)
        T = np.ascontiguousarray(tension, dtype=np.float64)
        if T.shape != (self.n_cables,):
            raise ValueError(f"tension: expected shape ({self.n_cables},), got {T.shape}")
        dT = np.empty(self.n_cables)
        check(lib.caic_kin_motion_space(self._c, dptr(th), dptr(tq), dptr(T), dptr(dT), dptr(P),
                                        self._fit_work), {"theta": th, "tau": tq, "tension": T})
        return dT, P

    def disc_poses(self, theta) -> np.ndarray:
        """Every moving disc's frame in the base frame, (n_seg, 4, 4): for disc j the homogeneous
        transform T_1 ... T_j of eq. (1), its origin at the disc's centre in its cable plane [m]."""
        th = self._joints("theta", theta)
        T = np.empty((self.n_seg, 4, 4))
        check(lib.caic_kin_poses(self._c, dptr(th), dptr(T)), {"theta": th})
        return T

    def hole_bends(self, theta) -> np.ndarray:
        """Each cable's bend over its guide holes [rad], (3n,) (caic_kin_hole_bends): at the base's
        hole from the axis (the wire comes up from its nut along it) to the run to the next disc,
        and at every disc it passes the angle between the run into and the run out of its hole,
        summed; what the capstan e^(mu sum) of the holes' friction acts over (firmware_sim's plant
        lumps it so)."""
        th = self._joints("theta", theta)
        T = np.empty((self.n_seg, 4, 4))   # the C function's work memory: the discs' frames
        out = np.empty(self.n_cables)
        check(lib.caic_kin_hole_bends(self._c, dptr(th), dptr(T), dptr(out)), {"theta": th})
        return out

    def tip_position(self, theta) -> np.ndarray:
        """The last disc's centre in the base frame [m], (3,)."""
        return self.disc_poses(theta)[-1, :3, 3].copy()

    # numerical step [rad] of the Hessians below: central differences of the analytic Jacobian
    # (error ~h^2 times the third derivative: ~1e-9 of the result at 1e-5 rad)
    HESSIAN_STEP_RAD = 1e-5

    def length_hessians(self, theta) -> np.ndarray:
        """d2 l_c / dtheta2 [m/rad^2] of every cable, shape (3*n_seg, 2*n_seg, 2*n_seg), from
        central differences of the analytic Jacobian."""
        th = self._joints("theta", theta)
        h = self.HESSIAN_STEP_RAD
        H = np.empty((self.n_cables, self.n_joints, self.n_joints))
        for k in range(self.n_joints):
            e = np.zeros(self.n_joints)
            e[k] = h
            H[:, :, k] = (self.jacobian(th + e) - self.jacobian(th - e)) / (2 * h)
        return 0.5 * (H + H.transpose(0, 2, 1))

    def geometric_stiffness(self, theta, tension) -> np.ndarray:
        """The joint stiffness [N m/rad] the cables' tensions add, (2*n_seg, 2*n_seg): with every
        cable held at its tension T_c [N] (the nut does not move), the joint torque is -J^T T and
        its stiffness sum_c T_c d2 l_c / dtheta2. Negative where a tension destabilises: at the
        straight pose of a segment with R = 33.5 mm, L = 15 mm the three lengths' sum has
        d2/dtheta2 = -0.0225 m/rad^2 about each axis, so each newton on every cable through a
        joint takes 0.0075 N m/rad from it."""
        T = np.asarray(tension, dtype=float)
        if T.shape != (self.n_cables,):
            raise ValueError(f"tension: expected shape ({self.n_cables},), got {T.shape}")
        return np.einsum("c,cij->ij", T, self.length_hessians(theta))

    def segment_margins(self, theta, tension, support_Nm_per_rad) -> np.ndarray:
        """Each segment's stability margin [N m/rad], (n_seg,): the smallest eigenvalue of its own
        2x2 block of support stiffness (a number, or one per segment) plus the geometric stiffness
        of every tension through it. Below zero that segment buckles with the others held; the
        whole chain's margin is `chain_margin`."""
        K = self.geometric_stiffness(theta, tension) + np.diag(self._support(support_Nm_per_rad))
        return np.array([np.linalg.eigvalsh(K[segment_joints(j), segment_joints(j)])[0] for j in range(self.n_seg)])

    def chain_margin(self, theta, tension, support_Nm_per_rad) -> float:
        """The smallest eigenvalue [N m/rad] of the whole chain's stiffness (supports plus the
        tensions' geometric term): below zero the chain does not stand, whatever holds one joint."""
        K = self.geometric_stiffness(theta, tension) + np.diag(self._support(support_Nm_per_rad))
        return float(np.linalg.eigvalsh(K)[0])

    def _support(self, k) -> np.ndarray:
        k = np.broadcast_to(np.asarray(k, dtype=float), (self.n_seg,)) if np.ndim(k) == 0 else np.asarray(k, float)
        if k.shape != (self.n_seg,):
            raise ValueError(f"support stiffness: a number or {self.n_seg} values, got shape {k.shape}")
        return np.repeat(k, JOINTS_PER_SEGMENT)

    def tip_jacobian(self, theta) -> np.ndarray:
        """d(tip position)/dtheta [m/rad], (3, 2*n_seg), by central differences of the poses."""
        th = self._joints("theta", theta)
        h = self.HESSIAN_STEP_RAD
        Jt = np.empty((3, self.n_joints))
        for k in range(self.n_joints):
            e = np.zeros(self.n_joints)
            e[k] = h
            Jt[:, k] = (self.tip_position(th + e) - self.tip_position(th - e)) / (2 * h)
        return Jt

    def tip_ik(self, targets, theta0=None, damping: float = 1e-3, iterations: int = 50,
               tol_m: float = 1e-7) -> np.ndarray:
        """Damped least-squares inverse kinematics of the tip: for each target tip position
        (K, 3) [m], in order, joint angles (K, 2*n_seg) [rad], each solve starting from the last
        (theta0 for the first, default straight) so that a path gives a smooth joint trajectory.
        Each step is dtheta = J^T (J J^T + damping^2 I)^-1 e. ValueError naming the target for one
        not reached within tol_m (out of reach, or too few iterations)."""
        P = np.asarray(targets, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or not np.isfinite(P).all():
            raise ValueError(f"targets: expected finite (K, 3) tip positions, got shape {P.shape}")
        if not (math.isfinite(damping) and damping >= 0):
            raise ValueError(f"damping: must be >= 0, got {damping!r}")
        th = np.zeros(self.n_joints) if theta0 is None else self._joints("theta0", theta0).copy()
        out = np.empty((len(P), self.n_joints))
        for k, p in enumerate(P):
            for _ in range(iterations):
                e = p - self.tip_position(th)
                if np.linalg.norm(e) < tol_m:
                    break
                J = self.tip_jacobian(th)
                th = th + J.T @ np.linalg.solve(J @ J.T + damping ** 2 * np.eye(3), e)
            err = np.linalg.norm(p - self.tip_position(th))
            if err >= tol_m:
                raise ValueError(f"targets[{k}] = {p.tolist()}: not reached ({err:.2e} m off after "
                                 f"{iterations} iterations; out of reach?)")
            out[k] = th
        return out

