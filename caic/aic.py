"""The adaptive impedance controller of Proposition 1 for n actuators: a thin class over caic_aic."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from caic._native import Vector, check, dptr, ffi, lib
from caic.errors import ConfigError


@dataclass(frozen=True)
class AICParams:
    """Gains of the law (eqs. 8-13). Units for a cable actuator: e in m, u in N.

    k [1/s] >= 0 shapes x2 = k*e + de/dt; Kbar [N/m] and Dbar [N s/m] > 0 set the target impedance
    of eq. (27); gamma1, gamma2 > 0 the adaptation gains of eqs. (8)-(9). Mbar does not enter the
    law: it only defines what w2 estimates (M - Mbar).
    """

    k: float = 0.0
    Kbar: float = 200.0
    Dbar: float = 20.0
    gamma1: float = 20.0
    gamma2: float = 20.0


def number(name: str, value) -> float:
    """value as a float, else ConfigError naming it (range checks are the C core's)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: must be a number, got {value!r}") from None


def numbers(params) -> dict:
    """The dataclass fields as floats, each through `number`."""
    return {f.name: number(f.name, getattr(params, f.name)) for f in fields(params)}


def estimates(w0, n: int) -> np.ndarray:
    """w0 of shape (4,) or (n, 4) as a fresh (n, 4) float64 array, else ConfigError naming w0."""
    w = np.empty((n, 4))
    try:
        w[...] = np.asarray(w0, dtype=np.float64)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"w0: expected shape (4,) or ({n}, 4), got {np.shape(w0)}") from exc
    return w


def count(n) -> int:
    """The actuator count as an int >= 1, else ConfigError."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"n: the actuator count must be an integer >= 1, got {n!r}")
    return int(n)


class AIC:
    """A bank of n adaptive impedance controllers sharing one set of gains and one period dt [s].

    `law` evaluates eqs. (12)-(13) at the current estimate; `step` advances the estimate to this
    sample (Heun over the period just ended, exact for held x; see csrc/include/caic/caic_aic.h)
    and returns u for the coming period. Inputs are x1 = e and x2 = k*e + de/dt, scalars or (n,).
    """

    def __init__(self, params: AICParams, n: int, dt: float, w0=(0.0, 0.0, 0.0, 0.0)):
        self.params = params
        self.n = count(n)
        p = numbers(params)
        self.dt = dt = number("dt", dt)
        self._cfg = ffi.new("caic_aic_cfg *", {**p, "dt_s": dt})
        self._slots = ffi.new("caic_aic_slot[]", 2 * self.n)  # caller-owned, two halves
        self._s = ffi.new("caic_aic *")
        check(lib.caic_aic_init(self._s, self._cfg, self.n, self._slots, dptr(estimates(w0, self.n))))
        self._x1 = Vector("x1", self.n)
        self._x2 = Vector("x2", self.n)
        self._u = np.zeros(self.n)
        self._wdot = np.zeros((self.n, 4))
        self._pu = dptr(self._u)
        self._pwdot = dptr(self._wdot)

    @property
    def w(self) -> np.ndarray:
        """(n, 4) copy of the current estimates (w11, w12, w13, w2)."""
        w = np.empty((self.n, 4))
        check(lib.caic_aic_estimates(self._s, dptr(w)))
        return w

    def reset(self, w0) -> None:
        """Back to the estimates w0, shape (4,) or (n, 4); the next step is a first one again."""
        check(lib.caic_aic_reset(self._s, dptr(estimates(w0, self.n))))

    def law_at(self, w, x1, x2):
        """u (n,) and dw/dt (n, 4) of eqs. (12)-(13) at the estimates w (shape (4,) or (n, 4)),
        a pure function of its arguments and the gains: no state is read or changed (for
        integrators of the continuous-time law and for tests)."""
        wa = estimates(w, self.n)
        a1, p1 = self._x1.pointer(x1)
        a2, p2 = self._x2.pointer(x2)
        st = lib.caic_aic_law_at(self._cfg, self.n, dptr(wa), p1, p2, self._pu, self._pwdot)
        if st:
            check(st, {"w": wa, "x1": a1, "x2": a2})
        return self._u.copy(), self._wdot.copy()

    def law(self, x1, x2):
        """u (n,) and dw/dt (n, 4) of eqs. (12)-(13) at the current estimate; no state change."""
        a1, p1 = self._x1.pointer(x1)
        a2, p2 = self._x2.pointer(x2)
        st = lib.caic_aic_law(self._s, p1, p2, self._pu, self._pwdot)
        if st:
            check(st, {"x1": a1, "x2": a2})
        return self._u.copy(), self._wdot.copy()

    def step(self, x1, x2) -> np.ndarray:
        """One control period: advance the estimates to this sample and return u (n,) [N]."""
        a1, p1 = self._x1.pointer(x1)
        a2, p2 = self._x2.pointer(x2)
        st = lib.caic_aic_step(self._s, p1, p2, self._pu)
        if st:
            check(st, {"x1": a1, "x2": a2})
        return self._u.copy()
