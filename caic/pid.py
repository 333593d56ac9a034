"""The inner force loop for n actuators: a thin class over caic_pid."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from caic._native import Vector, check, dptr, ffi, lib
from caic.aic import count, number, numbers


@dataclass(frozen=True)
class PIDParams:
    """Gains and limits of the force PID (e = setpoint - measured, in N).

    kp [out/N], ki [out/(N s)], kd [out s/N] >= 0; tau_d [s] >= 0 is the time constant of the
    first-order filter on the derivative of the measurement (0: unfiltered); out_min < out_max
    bound the command (e.g. PWM duty in [-1, 1]).
    """

    kp: float = 1.0
    ki: float = 0.0
    kd: float = 0.0
    tau_d: float = 0.0
    out_min: float = -1.0
    out_max: float = 1.0


class ForcePID:
    """A bank of n force PIDs with one set of gains and period dt [s]; see caic_pid.h for the
    discrete form, the derivative filter and the anti-windup rule."""

    def __init__(self, params: PIDParams, n: int, dt: float):
        self.params = params
        self.n = count(n)
        p = numbers(params)
        self.dt = dt = number("dt", dt)
        cfg = {"kp": p["kp"], "ki": p["ki"], "kd": p["kd"], "tau_d_s": p["tau_d"],
               "out_min": p["out_min"], "out_max": p["out_max"], "dt_s": dt}
        self._cfg = ffi.new("caic_pid_cfg *", cfg)
        self._slots = np.zeros((2 * self.n, 4))  # caic_pid_slot: i_term, d_term, y_prev, out
        self._s = ffi.new("caic_pid *")
        self._cslots = ffi.cast("caic_pid_slot *", ffi.from_buffer(self._slots))
        check(lib.caic_pid_init(self._s, self._cfg, self.n, self._cslots))
        self._sp = Vector("setpoint", self.n)
        self._y = Vector("measured", self.n)
        self._sat = np.zeros(self.n, dtype=np.uint8)
        self._psat = ffi.from_buffer("uint8_t[]", self._sat)
        self._out = np.zeros(self.n)
        self._pout = dptr(self._out)

    def reset(self) -> None:
        """Zero integrators, filters and outputs; the next sample is a first one again."""
        lib.caic_pid_reset(self._s)

    @property
    def integrator(self) -> np.ndarray:
        """(n,) copy of the integrator terms."""
        half = self._s.cur * self.n
        return self._slots[half:half + self.n, 0].copy()

    def step(self, setpoint, measured, saturated=None) -> np.ndarray:
        """One sample: the command (n,). `saturated` (bool, scalar or (n,)) flags actuators that
        are saturated downstream, so their integrators stop growing in the output's direction."""
        a_sp, p_sp = self._sp.pointer(setpoint)
        a_y, p_y = self._y.pointer(measured)
        if saturated is None:
            p_sat = ffi.NULL
        else:
            try:
                self._sat[...] = np.asarray(saturated, dtype=bool)
            except ValueError as exc:
                raise ValueError(f"saturated: expected a bool or shape ({self.n},), got "
                                 f"{np.shape(saturated)}") from exc
            p_sat = self._psat
        st = lib.caic_pid_step(self._s, p_sp, p_y, p_sat, self._pout)
        if st:
            check(st, {"setpoint": a_sp, "measured": a_y})
        return self._out.copy()
