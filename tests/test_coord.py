"""caic.CAIC: the coordinator is exactly its parts (rate filter, AIC bank, preload - u, force PID),
and its monitor and errors behave as documented."""
import numpy as np
import pytest

from caic import AIC, CAIC, AICParams, ConfigError, ForcePID, NonFiniteError, PIDParams
from caic.coord import CMD_SAT, LOAD_SUM, TENSION_LOW

AIC_P = AICParams(k=0.0, Kbar=170.0, Dbar=170.0, gamma1=20.0, gamma2=20.0)
PID_P = PIDParams(kp=1e-3, ki=1e-4, kd=1e-5, tau_d=0.02, out_min=-1.0, out_max=1.0)
W0 = (0.0, 0.0, 0.0, 300.0)


def test_coordinator_equals_its_parts_over_a_random_sequence():
    dt, tau_v, n = 0.01, 0.02, 3
    ctl = CAIC(AIC_P, PID_P, n=n, dt=dt, preload=[100.0, 90.0, 110.0], w0=W0, tau_v=tau_v)
    aic = AIC(AIC_P, n=n, dt=dt, w0=W0)
    pid = ForcePID(PID_P, n=n, dt=dt)
    rng = np.random.default_rng(7)
    a = tau_v / (tau_v + dt)
    v = l_prev = None
    for k in range(60):
        l = 0.03 + rng.normal(0, 2e-4, n)
        T = 100 + rng.normal(0, 5, n)
        ld = np.full(n, 0.03 + 1e-4 * np.sin(k / 5))
        ld_dot = np.full(n, 1e-4 / 5 / dt * np.cos(k / 5))
        out = ctl.step(l, T, ld, ld_dot)
        v = ld_dot if v is None else a * v + (1 - a) * (l - l_prev) / dt
        l_prev = l
        e, edot = l - ld, v - ld_dot
        u = aic.step(e, AIC_P.k * e + edot)
        cmd = pid.step(np.array([100.0, 90.0, 110.0]) - u, T)
        np.testing.assert_allclose(out.e, e, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(out.edot, edot, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out.u, u, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(out.T_nom, [100.0, 90.0, 110.0] - u, rtol=1e-12)
        np.testing.assert_allclose(out.cmd, cmd, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ctl.w, aic.w, rtol=1e-9)


def test_monitor_flags_low_tension_load_sum_and_saturation():
    ctl = CAIC(AIC_P, PIDParams(kp=0.01), n=3, dt=0.01, preload=100.0, w0=W0)
    out = ctl.step(0.03, [5.0, 400.0, 400.0], 0.03, 0.0)
    assert out.flags[0] & TENSION_LOW and not out.flags[1] & TENSION_LOW
    assert all(f & LOAD_SUM for f in out.flags)
    assert out.flags[1] & CMD_SAT and out.cmd[1] == -1.0


def test_nonfinite_measurement_raises_and_changes_nothing():
    a = CAIC(AIC_P, PID_P, n=3, dt=0.01, preload=100.0, w0=W0)
    b = CAIC(AIC_P, PID_P, n=3, dt=0.01, preload=100.0, w0=W0)
    for c in (a, b):
        c.step([0.031, 0.03, 0.029], 100.0, 0.03, 0.0)
    with pytest.raises(NonFiniteError, match=r"T\[2\]"):
        a.step([0.031, 0.03, 0.029], [100.0, 100.0, np.nan], 0.03, 0.0)
    np.testing.assert_array_equal(a.step(0.0305, 101.0, 0.03, 0.0).cmd,
                                  b.step(0.0305, 101.0, 0.03, 0.0).cmd)


@pytest.mark.parametrize("kwargs, field", [
    ({"tau_v": -1.0}, "tau_v"), ({"torque_tol": -1.0}, "torque_tol"),
    ({"preload": [100.0, np.nan, 100.0]}, "preload"), ({"n": 37}, "n"), ({"w0": (0, 0)}, "w0")])
def test_bad_configuration_is_named(kwargs, field):
    args = {"n": 3, "dt": 0.01, "preload": 100.0, "w0": W0, **kwargs}
    with pytest.raises(ConfigError, match=field):
        CAIC(AIC_P, PID_P, **args)
