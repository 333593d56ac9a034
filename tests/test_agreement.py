"""The C double build (through the binding), the C float build (csrc/build/float/law_eval) and the
NumPy reference agree on random inputs; the golden vectors are current and the binding meets them."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from caic import AIC, AICParams
from reference import ReferenceAIC, law

ROOT = pathlib.Path(__file__).resolve().parent.parent
finite = dict(allow_nan=False, allow_infinity=False)
gains = st.fixed_dictionaries({
    "k": st.floats(0.0, 5.0, **finite), "Kbar": st.floats(0.1, 300.0, **finite),
    "Dbar": st.floats(0.1, 200.0, **finite), "gamma1": st.floats(0.1, 30.0, **finite),
    "gamma2": st.floats(0.1, 30.0, **finite)})


def batch(n):
    row = st.tuples(st.floats(-0.05, 0.05, **finite), st.floats(-0.5, 0.5, **finite),
                    *[st.floats(-10.0, 10.0, **finite)] * 3, st.floats(-500.0, 500.0, **finite))
    return st.lists(row, min_size=1, max_size=n).map(lambda r: np.array(r, dtype=float))


@pytest.fixture(scope="session")
def law_eval():
    """Both precisions of the C law evaluator, built by the core's own Makefile."""
    subprocess.run(["make", "-s", "-C", str(ROOT / "csrc"), "law-eval"], check=True,
                   stdout=subprocess.DEVNULL)

    def run(precision, p, rows):
        text = " ".join(str(p[k]) for k in ("k", "Kbar", "Dbar", "gamma1", "gamma2")) + \
            f" 0.01 {len(rows)}\n" + "\n".join(" ".join(repr(float(v)) for v in r) for r in rows)
        out = subprocess.run([str(ROOT / "csrc" / "build" / precision / "law_eval")], input=text,
                             capture_output=True, text=True, check=True).stdout
        res = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
        return res[:, 0], res[:, 1:]
    return run


@settings(max_examples=50, deadline=None)
@given(gains, batch(12))
def test_c_double_build_matches_numpy_reference(p, rows):
    aic = AIC(AICParams(**p), n=len(rows), dt=0.01, w0=rows[:, 2:])
    u, wdot = aic.law(rows[:, 0], rows[:, 1])
    ru, rwdot = law(p, rows[:, 0], rows[:, 1], rows[:, 2:])
    np.testing.assert_allclose(u, ru, rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(wdot, rwdot, rtol=1e-11, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(gains, batch(12))
def test_c_double_and_float_builds_match_reference(law_eval, p, rows):
    ru, rwdot = law(p, rows[:, 0], rows[:, 1], rows[:, 2:])
    du, dwdot = law_eval("double", p, rows)
    np.testing.assert_allclose(du, ru, rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(dwdot, rwdot, rtol=1e-11, atol=1e-9)
    fu, fwdot = law_eval("float", p, rows)
    # float: about 1e-7 relative per operation on terms up to max|term|; compare to that scale
    scale_u = 1.0 + np.abs(rows[:, 5]).max() * (1.0 + np.abs(ru).max())
    np.testing.assert_allclose(fu, ru, rtol=1e-4, atol=1e-5 * scale_u)
    np.testing.assert_allclose(fwdot, rwdot, rtol=1e-4, atol=1e-4 * (1.0 + np.abs(rwdot).max()))


@settings(max_examples=30, deadline=None)
@given(gains, st.integers(1, 5), st.integers(2, 30), st.integers(0, 2**32 - 1))
def test_step_sequences_match_numpy_reference(p, n, steps, seed):
    rng = np.random.default_rng(seed)
    w0 = rng.uniform(-1, 1, (n, 4))
    aic = AIC(AICParams(**p), n=n, dt=0.01, w0=w0)
    ref = ReferenceAIC(p, n, 0.01, w0)
    for _ in range(steps):
        x1, x2 = rng.uniform(-0.01, 0.01, n), rng.uniform(-0.1, 0.1, n)
        np.testing.assert_allclose(aic.step(x1, x2), ref.step(x1, x2), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(aic.w, ref.w, rtol=1e-9, atol=1e-9)


def test_golden_vectors_are_current():
    r = subprocess.run([sys.executable, str(ROOT / "tests" / "gen_golden.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_binding_reproduces_golden_vectors():
    g = json.loads((ROOT / "tests" / "golden" / "aic.json").read_text())
    p = {k: v for k, v in g["params"].items() if k != "dt"}
    lw = g["law"]
    aic = AIC(AICParams(**p), n=len(lw["x1"]), dt=g["params"]["dt"], w0=lw["w"])
    u, wdot = aic.law(lw["x1"], lw["x2"])
    np.testing.assert_allclose(u, lw["u"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(wdot, lw["wdot"], rtol=1e-12, atol=1e-12)
    sq = g["step"]
    aic = AIC(AICParams(**p), n=3, dt=g["params"]["dt"], w0=sq["w0"])
    for k in range(len(sq["x1"])):
        np.testing.assert_allclose(aic.step(sq["x1"][k], sq["x2"][k]), sq["u"][k], rtol=1e-12)
        np.testing.assert_allclose(aic.w, sq["w"][k], rtol=1e-12, atol=1e-12)


def test_step_is_second_order_against_the_continuous_law():
    """For a smooth x(t), the sampled estimate approaches the continuous one as dt^2."""
    p = {"k": 1.0, "Kbar": 170.0, "Dbar": 20.0, "gamma1": 20.0, "gamma2": 20.0}
    w0 = np.array([0.1, -0.2, 0.3, 5.0])

    def x(t):
        return 0.01 * np.sin(3 * t), 0.05 * np.cos(2 * t)

    def continuous(T, h=1e-4):
        w = w0.copy()
        for i in range(int(round(T / h))):
            t = i * h

            def f(t, w):
                return law(p, *x(t), w)[1]
            k1 = f(t, w)
            k2 = f(t + h / 2, w + h / 2 * k1)
            k3 = f(t + h / 2, w + h / 2 * k2)
            k4 = f(t + h, w + h * k3)
            w = w + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return w

    T = 0.4
    exact = continuous(T)
    errors = []
    for dt in (0.02, 0.01, 0.005):
        aic = AIC(AICParams(**p), n=1, dt=dt, w0=w0)
        for i in range(int(round(T / dt)) + 1):
            aic.step(*x(i * dt))
        errors.append(np.abs(aic.w[0] - exact).max())
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5, errors
