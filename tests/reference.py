"""A pure-NumPy reference of the AIC law, written from the paper's integrals, not from the C code.

beta1 and beta2 are the integrals of eqs. (8)-(9) expanded by hand; dw/dt solves eq. (16) with the
lower-triangular I + dbeta/dw by forward substitution. `step` uses the same discretisation as the C
core (Heun over the period just ended, x linear between samples) so the two can be compared to
rounding. It is vectorised over actuators: arrays of shape (n,) and (n, 4).
"""
from __future__ import annotations

import numpy as np


def betas(p, x1, x2, w):
    """beta1 (n, 3) and beta2 (n,) of eqs. (8)-(9)."""
    g1, g2 = p["gamma1"], p["gamma2"]
    b1 = g1 * np.stack([x2, x1 * x2, x2**2 / 2], axis=-1)
    b2 = g2 * (p["Kbar"] * x1 * x2 + p["Dbar"] * x2**2 / 2
               + w[..., 0] * x2 + w[..., 1] * x1 * x2 + w[..., 2] * x2**2 / 2
               + g1 * (x2**2 / 2 + x1**2 * x2**2 / 2 + x2**4 / 8))
    return b1, b2


def partials(p, x1, x2, w):
    """dbeta/dx1 (n, 4), dbeta/dx2 (n, 4), dbeta/dw (n, 4, 4)."""
    g1, g2, Kb, Db = p["gamma1"], p["gamma2"], p["Kbar"], p["Dbar"]
    b1, _ = betas(p, x1, x2, w)
    phi = np.stack([np.ones_like(x1), x1, x2], axis=-1)
    s = Kb * x1 + Db * x2 + np.sum(phi * (w[..., :3] + b1), axis=-1)
    z = np.zeros_like(x1)
    dx1 = np.stack([z, g1 * x2, z, g2 * (Kb * x2 + w[..., 1] * x2 + g1 * x1 * x2**2)], axis=-1)
    dx2 = np.concatenate([g1 * phi, (g2 * s)[..., None]], axis=-1)
    dw = np.zeros(x1.shape + (4, 4))
    dw[..., 3, 0] = g2 * x2
    dw[..., 3, 1] = g2 * x1 * x2
    dw[..., 3, 2] = g2 * x2**2 / 2
    return dx1, dx2, dw


def law(p, x1, x2, w):
    """u (n,) of eq. (13) and dw/dt (n, 4) of eq. (12)."""
    x1 = np.asarray(x1, float)
    x2 = np.asarray(x2, float)
    w = np.asarray(w, float)
    b1, b2 = betas(p, x1, x2, w)
    phi = np.stack([np.ones_like(x1), x1, x2], axis=-1)
    s = p["Kbar"] * x1 + p["Dbar"] * x2 + np.sum(phi * (w[..., :3] + b1), axis=-1)
    u = -(w[..., 3] + b2) * s
    dx1, dx2, dw = partials(p, x1, x2, w)
    v1 = -p["k"] * x1 + x2
    v2 = p["Kbar"] * x1 + p["Dbar"] * x2
    rhs = -(dx1 * v1[..., None] - dx2 * v2[..., None])
    wdot = np.empty_like(rhs)
    wdot[..., :3] = rhs[..., :3]  # rows 1-3 of I + dbeta/dw are unit rows
    wdot[..., 3] = rhs[..., 3] - np.sum(dw[..., 3, :3] * wdot[..., :3], axis=-1)
    return u, wdot


class ReferenceAIC:
    """The same interface as caic.AIC, in NumPy: for cross-checks and the speed comparison."""

    def __init__(self, p: dict, n: int, dt: float, w0=(0.0, 0.0, 0.0, 0.0)):
        self.p, self.n, self.dt = dict(p), n, dt
        self.reset(w0)

    def reset(self, w0):
        self.w = np.broadcast_to(np.asarray(w0, float), (self.n, 4)).copy()
        self.wdot = None

    def law(self, x1, x2):
        return law(self.p, np.broadcast_to(x1, (self.n,)), np.broadcast_to(x2, (self.n,)), self.w)

    def step(self, x1, x2):
        x1 = np.broadcast_to(np.asarray(x1, float), (self.n,))
        x2 = np.broadcast_to(np.asarray(x2, float), (self.n,))
        if self.wdot is not None:
            _, k2 = law(self.p, x1, x2, self.w + self.dt * self.wdot)
            self.w = self.w + self.dt / 2 * (self.wdot + k2)
        u, self.wdot = law(self.p, x1, x2, self.w)
        return u
