"""Proposition 1 on simulated plants with known parameters: U(z) = z' Lambda^-1 z never increases
along a finely integrated continuous-time closed loop of eq. (6) with the C law, and x -> 0."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from caic import AIC, AICParams
from reference import betas

finite = dict(allow_nan=False, allow_infinity=False)


def true_parameters(M, D, K, G, ld, Mbar, Dbar, Kbar, k):
    """omega_1, omega_2 of eq. (7) as corrected in PAPER_NOTES item 1."""
    dM, dD, dK = M - Mbar, D - Dbar, K - Kbar
    om1 = np.array([-(K * ld + G) / dM, -k * k + k * dD / dM - dK / dM, k - dD / dM])
    return om1, 1.0 / dM


def closed_loop(plant, gains, x0, w0, T=4.0, h=1e-3):
    k = gains["k"]
    om1, om2 = true_parameters(**plant, Dbar=gains["Dbar"], Kbar=gains["Kbar"], k=k)
    aic = AIC(AICParams(**gains), n=1, dt=h, w0=w0)
    g1, g2 = gains["gamma1"], gains["gamma2"]

    def f(y):
        aic.reset(y[2:])
        u, wdot = aic.law(y[0], y[1])
        return np.concatenate(([-k * y[0] + y[1], om2 * u[0] + om1 @ (1.0, y[0], y[1])], wdot[0]))

    def U(y):
        b1, b2 = betas(gains, np.array(y[0]), np.array(y[1]), y[2:])
        z1 = y[2:5] - om1 + b1
        z2 = y[5] - 1.0 / om2 + b2
        return z1 @ z1 / g1 + z2 * z2 * om2 / g2

    y = np.array([*x0, *w0], dtype=float)
    us = [U(y)]
    peak = np.hypot(y[0], y[1])
    for _ in range(int(round(T / h))):
        k1 = f(y)
        k2 = f(y + h / 2 * k1)
        k3 = f(y + h / 2 * k2)
        k4 = f(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        us.append(U(y))
        peak = max(peak, np.hypot(y[0], y[1]))
    return np.array(us), y, peak


@st.composite
def scenarios(draw):
    M = draw(st.floats(1.0, 10.0, **finite))
    plant = {"M": M, "D": draw(st.floats(0.0, 100.0, **finite)),
             "K": draw(st.floats(0.0, 4000.0, **finite)), "G": draw(st.floats(-20.0, 20.0, **finite)),
             "ld": draw(st.floats(-0.01, 0.01, **finite)),
             "Mbar": M * draw(st.floats(0.05, 0.5, **finite))}  # M > Mbar: omega_2 > 0
    gains = {"k": draw(st.floats(0.5, 5.0, **finite)), "Kbar": draw(st.floats(50.0, 300.0, **finite)),
             "Dbar": draw(st.floats(10.0, 50.0, **finite)),
             "gamma1": draw(st.floats(5.0, 30.0, **finite)),
             "gamma2": draw(st.floats(5.0, 30.0, **finite))}
    # an initial error of 5 to 30 mm, either sign (a start at x = 0 exactly shows nothing)
    e0 = draw(st.floats(0.005, 0.03, **finite)) * draw(st.sampled_from([-1.0, 1.0]))
    x0 = (e0, draw(st.floats(-0.1, 0.1, **finite)))
    w0 = draw(st.lists(st.floats(-1.0, 1.0, **finite), min_size=4, max_size=4))
    return plant, gains, x0, w0


@settings(max_examples=12, deadline=None)
@given(scenarios())
def test_lyapunov_function_never_increases_and_state_converges(scenario):
    plant, gains, x0, w0 = scenario
    us, y, peak = closed_loop(plant, gains, x0, w0)
    rises = np.diff(us)
    assert rises.max() <= 1e-10 * us[0] + 1e-12, f"U rose by {rises.max():.3g} (U0 {us[0]:.3g})"
    # LaSalle gives no rate; within 4 s every drawn case has decayed to a tenth of its peak
    # (most to 1e-10 of it), which a law with a wrong sign or gain never does
    x_end = np.hypot(y[0], y[1])
    assert x_end <= 0.1 * peak, f"|x(T)| = {x_end:.3g} against a peak of {peak:.3g}"


def test_lyapunov_check_detects_a_wrong_update(monkeypatch):
    """The same check on a deliberately wrong update (dw/dt halved) sees U rise: it can fail."""
    plant = {"M": 5.0, "D": 100.0, "K": 4000.0, "G": -10.0, "ld": 0.0, "Mbar": 0.5}
    gains = {"k": 1.0, "Kbar": 200.0, "Dbar": 20.0, "gamma1": 20.0, "gamma2": 20.0}
    original = AIC.law

    def halved(self, x1, x2):
        u, wdot = original(self, x1, x2)
        return u, 0.5 * wdot

    monkeypatch.setattr(AIC, "law", halved)
    us, _, _ = closed_loop(plant, gains, (0.025, 0.0), (0.0, 0.0, 0.0, 0.0), T=1.0)
    assert np.diff(us).max() > 1e-6 * us[0]
