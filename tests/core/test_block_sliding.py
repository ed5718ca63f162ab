"""Adaptive reaching law (eq. 41), NFTSM surface (eq. 43) and AFTSM-ADRC (eq. 45-47)."""
import math

import numpy as np
import pytest

from hdfra_rt.core import blocks as B

# Table 4 surface exponents and gains
SURF = dict(alpha=1.0, beta=5.0, a=51, b=35, p=37, q=35)
TABLE4_REACH = dict(k1=0.01, k2=0.02, k3=0.05, alpha0=0.5, beta0=0.5, c=2.0, phi=0.01)
ODD = [0.0, -0.0, 1e-300, -1e-300, 1e-8, -1e-8, 0.3, -0.3, 7.0, -7.0, 1e6, -1e6]


def aftsm(nu_max=math.inf, **reach):
    return B.AFTSM(**SURF, **(reach or TABLE4_REACH), nu_max=nu_max)


def test_sig_pow_is_odd_and_finite_for_negative_bases():
    for x in ODD:
        for r in (0.5, 37 / 35, 51 / 35, 2 - 37 / 35):
            y = B.py_sig_pow(x, r)
            assert math.isfinite(y)
            assert y == pytest.approx(-B.py_sig_pow(-x, r))
            assert y == pytest.approx(math.copysign(abs(x) ** r, x))


def test_reaching_law_has_the_sign_of_s_and_is_zero_at_zero():
    law = B.ReachingLaw(**TABLE4_REACH)
    for s in ODD:
        for edot in ODD:
            R = law.step(s, edot)
            assert math.isfinite(R) and law.status == B.OK
            assert R * s >= 0.0
    assert law.step(0.0, 3.0) == 0.0


def test_switching_gain_is_k2_tanh_c_abs_edot():
    law = B.ReachingLaw(**TABLE4_REACH)
    for edot in (0.0, 0.1, -0.5, 10.0):
        law.step(1.0, edot)
        assert law.eps == pytest.approx(0.02 * math.tanh(2.0 * abs(edot)))
    assert law.eps == pytest.approx(0.02)  # saturates at k2 for a large error rate


def reach_time(law, s0, edot, h, width):
    s, t = s0, 0.0
    while abs(s) > width:
        s -= h * law.step(s, edot)
        t += h
        assert t < 100.0
    return t, s


@pytest.mark.parametrize("edot", [0.0, 0.5, -3.0])
@pytest.mark.parametrize("s0", [2.0, -0.7])
def test_reaching_law_reaches_the_boundary_layer_before_the_power_law_bound(edot, s0):
    k1, alpha0, phi = 2.0, 0.5, 1e-3
    law = B.ReachingLaw(k1=k1, k2=0.5, k3=0.5, alpha0=alpha0, beta0=0.5, c=2.0, phi=phi)
    h = 1e-5
    # s' = -k1 |s|^alpha0 sign(s) alone reaches 0 at T = |s0|^(1-alpha0) / (k1 (1-alpha0));
    # the two other terms have the sign of s and only shorten it
    t_bound = abs(s0) ** (1 - alpha0) / (k1 * (1 - alpha0))
    t, _ = reach_time(law, s0, edot, h, width=phi)
    assert t <= t_bound
    # and it stays in a neighbourhood of width ~ phi (no chattering out of it)
    s = math.copysign(phi, s0)
    worst = 0.0
    for _ in range(20000):
        s -= h * law.step(s, edot)
        worst = max(worst, abs(s))
    assert worst <= phi


def test_power_term_alone_matches_the_finite_time_formula():
    law = B.ReachingLaw(k1=2.0, k2=0.0, k3=0.0, alpha0=0.5, beta0=0.5, c=2.0, phi=0.0)
    t, _ = reach_time(law, 1.0, 0.0, 1e-5, width=1e-8)
    assert t == pytest.approx(1.0 / (2.0 * 0.5), rel=1e-3)


def test_surface_matches_eq_43_and_is_finite_everywhere():
    c = aftsm()
    for e in ODD:
        for edot in ODD:
            s = c.surface(e, edot)
            want = e + math.copysign(abs(e) ** (51 / 35), e) + 5 * math.copysign(
                abs(edot) ** (37 / 35), edot)
            assert s == pytest.approx(want, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("e", ODD)
@pytest.mark.parametrize("edot", ODD)
def test_virtual_control_is_finite_at_zero_and_negative_bases(e, edot):
    c = aftsm()
    nu = c.step(e, edot, 0.3, -0.2)
    assert c.status == B.OK and math.isfinite(nu)
    assert all(math.isfinite(v) for v in c.state().values())


def test_virtual_control_matches_the_closed_form():
    c = aftsm()
    e, edot, xdd, z2 = 0.2, -0.4, 1.5, 0.3
    ab, pq = 51 / 35, 37 / 35
    s = e + e ** ab + 5 * -(0.4 ** pq)
    R = 0.01 * math.copysign(abs(s) ** 0.5, s) + 0.02 * math.tanh(2 * 0.4) * math.tanh(
        s / 0.01) + 0.05 * 0.4 ** 0.5 * s
    nu_eq = xdd - z2 + (35 / (5 * 37)) * -(0.4 ** (2 - pq)) * (1 + ab * e ** (ab - 1))
    assert c.step(e, edot, xdd, z2) == pytest.approx(nu_eq + R, rel=1e-12)
    assert c.s == pytest.approx(s) and c.R == pytest.approx(R)


def test_nu_saturates_and_flags():
    c = aftsm(nu_max=2.0)
    assert c.step(3.0, 3.0, 50.0, 0.0) == 2.0 and c.status == B.SATURATED
    assert c.step(-3.0, -3.0, -50.0, 0.0) == -2.0 and c.status == B.SATURATED


def test_nan_input_flagged_and_output_held():
    c = aftsm()
    nu = c.step(0.1, 0.1, 0.0, 0.0)
    for bad in [(math.nan, 0, 0, 0), (0, math.inf, 0, 0), (0, 0, -math.inf, 0), (0, 0, 0, math.nan)]:
        assert c.step(*bad) == nu and c.status == B.BAD_INPUT


def test_huge_inputs_never_produce_a_non_finite_command():
    c = aftsm(nu_max=100.0)
    c.step(0.1, 0.1, 0.0, 0.0)
    for big in (1e150, -1e150, 1e300, -1e300):
        nu = c.step(big, big, 0.0, 0.0)
        assert math.isfinite(nu)
        assert c.status in (B.SATURATED, B.BAD_OUTPUT)


def closed_loop(k1, alpha0, zmax, h=1e-4, t_end=4.0):
    """x'' = nu + x3(t), observer error z2 - x3 = z~(t) with |z~| <= zmax, xd = sin t."""
    c = B.AFTSM(**SURF, k1=k1, k2=0.5, k3=0.5, alpha0=alpha0, beta0=0.5, c=2.0, phi=0.01)
    x3 = lambda t: 1.0 + 0.5 * math.sin(2 * t)  # noqa: E731
    zt = lambda t: zmax * math.sin(7 * t)  # noqa: E731
    x, v = 0.5, 0.0
    n = int(t_end / h)
    s = np.empty(n)
    for k in range(n):
        t = k * h
        nu = c.step(math.sin(t) - x, math.cos(t) - v, -math.sin(t), x3(t) + zt(t))
        s[k] = c.s
        # RK4 of the plant with nu held over the step
        def f(tt, xx, vv):
            return vv, nu + x3(tt)
        a1 = f(t, x, v)
        a2 = f(t + h / 2, x + h / 2 * a1[0], v + h / 2 * a1[1])
        a3 = f(t + h / 2, x + h / 2 * a2[0], v + h / 2 * a2[1])
        a4 = f(t + h, x + h * a3[0], v + h * a3[1])
        x += h / 6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0])
        v += h / 6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1])
    return np.arange(n) * h, s


def test_lyapunov_function_decreases_outside_the_theorem_1_bound():
    k1, alpha0, zmax = 2.0, 0.5, 0.1
    t, s = closed_loop(k1, alpha0, zmax)
    bound = (zmax / k1) ** (1 / alpha0)  # Theorem 1: |s| <= (|z~|max / k1)^(1/alpha0)
    V = 0.5 * s * s
    outside = np.abs(s[:-1]) > 1.5 * bound
    assert outside.sum() > 100  # the test did start far from the surface
    assert np.all(np.diff(V)[outside] <= 1e-12)
    # finite time: s enters a small neighbourhood and stays there
    k = np.argmax(np.abs(s) <= 2 * bound)
    assert 0 < t[k] < 1.0
    assert np.abs(s[k:]).max() <= 2 * bound


def test_equivalent_control_cancels_the_surface_dynamics():
    """With z2 = x3 exactly, s' = -beta (p/q) |e'|^(p/q-1) R(s): compare to finite differences."""
    c = aftsm(**dict(TABLE4_REACH, k1=1.0))
    h = 1e-7
    x, v, x3 = 0.3, -0.2, 0.8
    t = 0.4
    nu = c.step(math.sin(t) - x, math.cos(t) - v, -math.sin(t), x3)
    s0, R = c.s, c.R
    # advance plant and reference by h with nu held
    x1 = x + h * v + 0.5 * h * h * (nu + x3)
    v1 = v + h * (nu + x3)
    s1 = c.surface(math.sin(t + h) - x1, math.cos(t + h) - v1)
    edot = math.cos(t) - v
    pred = -5 * (37 / 35) * abs(edot) ** (37 / 35 - 1) * R
    assert (s1 - s0) / h == pytest.approx(pred, rel=1e-4)


def test_reaching_law_nan_flagged_and_held():
    law = B.ReachingLaw(**TABLE4_REACH)
    R = law.step(0.5, 0.1)
    assert law.step(math.nan, 0.1) == R and law.status == B.BAD_INPUT
    assert law.step(0.5, -math.inf) == R and law.status == B.BAD_INPUT
