"""The closed forms against the paper's definitions: quadrature of eqs. (8)-(9), finite differences
of the partials, and eq. (16) satisfied by the C core's dw/dt."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from caic import AIC, AICParams
from reference import betas, law, partials

finite = dict(allow_nan=False, allow_infinity=False)
gains = st.fixed_dictionaries({
    "k": st.floats(0.0, 5.0, **finite), "Kbar": st.floats(0.1, 300.0, **finite),
    "Dbar": st.floats(0.1, 200.0, **finite), "gamma1": st.floats(0.1, 30.0, **finite),
    "gamma2": st.floats(0.1, 30.0, **finite)})
xs = st.tuples(st.floats(-0.1, 0.1, **finite), st.floats(-1.0, 1.0, **finite))
ws = st.lists(st.floats(-10.0, 10.0, **finite), min_size=4, max_size=4)


def quad_betas(p, x1, x2, w):
    """eqs. (8)-(9) by adaptive quadrature over chi in [0, x2]."""
    g1, g2 = p["gamma1"], p["gamma2"]
    b1 = [g1 * quad(lambda c, j=j: (1.0, x1, c)[j], 0.0, x2)[0] for j in range(3)]

    def b1_at(c):
        return g1 * np.array([c, x1 * c, c * c / 2])

    def integrand(c):
        return p["Kbar"] * x1 + p["Dbar"] * c + np.array([1.0, x1, c]) @ (np.asarray(w[:3]) + b1_at(c))

    b2 = g2 * quad(integrand, 0.0, x2, epsabs=1e-14, epsrel=1e-12)[0]
    return np.array(b1), b2


@settings(max_examples=60, deadline=None)
@given(gains, xs, ws)
def test_betas_match_quadrature_of_eqs_8_9(p, x, w):
    b1, b2 = betas(p, np.array(x[0]), np.array(x[1]), np.array(w))
    q1, q2 = quad_betas(p, x[0], x[1], w)
    np.testing.assert_allclose(b1, q1, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(b2, q2, rtol=1e-9, atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(gains, xs, ws)
def test_partials_match_finite_differences(p, x, w):
    x1, x2, w = np.array(x[0]), np.array(x[1]), np.array(w, float)

    def beta(x1, x2, w):
        b1, b2 = betas(p, x1, x2, w)
        return np.append(b1, b2)

    dx1, dx2, dw = partials(p, x1, x2, w)
    h = 1e-6
    fd1 = (beta(x1 + h, x2, w) - beta(x1 - h, x2, w)) / (2 * h)
    fd2 = (beta(x1, x2 + h, w) - beta(x1, x2 - h, w)) / (2 * h)
    scale = 1 + np.abs(beta(x1, x2, w)).max()
    np.testing.assert_allclose(dx1, fd1, atol=1e-6 * scale)
    np.testing.assert_allclose(dx2, fd2, atol=1e-6 * scale)
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        np.testing.assert_allclose(dw[:, j], (beta(x1, x2, w + e) - beta(x1, x2, w - e)) / (2 * h),
                                   atol=1e-6 * scale)
    # I + dbeta/dw is unit lower-triangular (Remark 4)
    assert np.all(np.triu(dw) == 0)


@settings(max_examples=60, deadline=None)
@given(gains, xs, ws)
def test_c_update_satisfies_eq_16_and_c_u_is_eq_13(p, x, w):
    x1, x2 = x
    aic = AIC(AICParams(**p), n=1, dt=0.01, w0=w)
    u, wdot = aic.law(x1, x2)
    q1, q2 = quad_betas(p, x1, x2, w)
    s = p["Kbar"] * x1 + p["Dbar"] * x2 + np.array([1.0, x1, x2]) @ (np.asarray(w[:3]) + q1)
    assert u[0] == pytest.approx(-(w[3] + q2) * s, rel=1e-8, abs=1e-9)
    dx1, dx2, dw = partials(p, np.array(x1), np.array(x2), np.array(w, float))
    v1, v2 = -p["k"] * x1 + x2, p["Kbar"] * x1 + p["Dbar"] * x2
    residual = (np.eye(4) + dw) @ wdot[0] + dx1 * v1 - dx2 * v2
    np.testing.assert_allclose(residual, 0.0, atol=1e-9 * (1 + np.abs(wdot).max()))


def test_reference_law_is_vectorised_like_the_scalar_case():
    p = {"k": 0.5, "Kbar": 170.0, "Dbar": 20.0, "gamma1": 20.0, "gamma2": 20.0}
    rng = np.random.default_rng(3)
    x1, x2, w = rng.normal(0, 0.01, 5), rng.normal(0, 0.1, 5), rng.normal(0, 1, (5, 4))
    u, wd = law(p, x1, x2, w)
    for i in range(5):
        ui, wdi = law(p, x1[i], x2[i], w[i])
        assert u[i] == ui
        np.testing.assert_array_equal(wd[i], wdi)
