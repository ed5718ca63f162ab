"""Sliding-mode observer (eq. 59-60) and integral sliding-mode control (eq. 61-64)
on the first-order plant x' = -A x + C u + known + d."""
import math

import numpy as np
import pytest

from hdfra_rt.core import blocks as B

H = 1e-3


def plant_step(x, u, d, A, C, known=0.0, h=H):
    """Exact for u, known, d held over the step."""
    g = h if A == 0 else -math.expm1(-A * h) / A
    return math.exp(-A * h) * x + g * (C * u + known + d)


def observe(smo, A, C, d_of_t, n, u_of_t=lambda t: math.sin(3 * t), known=0.0):
    x, u_prev, dh = 0.0, 0.0, np.empty(n)
    for k in range(n):
        t = k * H
        smo.step(x, u_prev, known)
        dh[k] = smo.dh
        u = u_of_t(t)
        x = plant_step(x, u, d_of_t(t), A, C, known)
        u_prev = u
    return dh


@pytest.mark.parametrize("A", [0.0, 100.0, 1000.0])
def test_smo_converges_on_a_constant_disturbance(A):
    # lam3 chosen for a ~0.1 s estimate; see docs on the paper's lam3 = 8
    smo = B.SMO(A=A, C=2.0, lam=20.0, lam3=1e5, eps1=0.01, h=H)
    dh = observe(smo, A, 2.0, lambda t: 5.0, 2000, known=0.7)
    bad = np.nonzero(np.abs(dh - 5.0) > 0.05)[0]
    assert (bad[-1] + 1) * H < 0.5
    assert dh[-1] == pytest.approx(5.0, rel=1e-9)
    assert abs(smo.eo) < 1e-9


def test_smo_with_table4_gains_is_stable_at_a_stiff_pole_but_slow():
    """lam = 20, lam3 = 8, eps1 = 0.01 at A = 1e3 1/s and h = 1 ms: no chattering or
    divergence (implicit injection), but inside the boundary layer the disturbance
    estimate moves with the time constant (A + lam/eps1)/lam3 = 375 s."""
    smo = B.SMO(A=1000.0, C=2.0, lam=20.0, lam3=8.0, eps1=0.01, h=H)
    dh = observe(smo, 1000.0, 2.0, lambda t: 5.0, 3000)
    assert np.all(np.isfinite(dh)) and np.all(np.diff(dh) >= -1e-15)  # monotone, no chatter
    assert 0.0 < dh[-1] < 5.0
    assert abs(smo.eo) < 0.01  # inside the boundary layer


def test_smo_injection_never_overshoots_the_measurement():
    # a big jump of x: the explicit switching term would overshoot by lam h per step
    smo = B.SMO(A=0.0, C=1.0, lam=1e4, lam3=0.0, eps1=1e-3, h=H)
    smo.step(1.0, 0.0, 0.0)
    assert 0.0 < smo.xh <= 1.0
    for _ in range(5):
        smo.step(1.0, 0.0, 0.0)
        assert 0.0 <= smo.eo


def test_smo_nan_flagged_and_held():
    smo = B.SMO(A=100.0, C=2.0, lam=20.0, lam3=1e4, eps1=0.01, h=H)
    smo.step(0.1, 0.0)
    before = smo.state()
    smo.step(math.nan, 0.0)
    assert smo.status == B.BAD_INPUT and smo.state() == before


def run_ismc(A, C, d, xref, xref_dot, n, u_min=-math.inf, u_max=math.inf, lam3=1e4):
    smo = B.SMO(A=A, C=C, lam=5.0, lam3=lam3, eps1=0.05, h=H)
    ctl = B.ISMC(A=A, C=C, lam1=15.0, lam2=10.0, eps2=0.1, h=H, u_min=u_min, u_max=u_max)
    x, u_prev = 0.0, 0.0
    e, u, status = np.empty(n), np.empty(n), np.empty(n, dtype=int)
    for k in range(n):
        t = k * H
        smo.step(x, u_prev, 0.0)
        u[k] = ctl.step(xref(t), xref_dot(t), x, 0.0, smo.dh)
        e[k], status[k] = ctl.e1, ctl.status
        x = plant_step(x, u[k], d(t), A, C)
        u_prev = u[k]
    return e, u, status


def test_ismc_with_smo_tracks_a_ramp_with_zero_steady_state_error():
    e, _, status = run_ismc(100.0, 2.0, lambda t: 5.0, lambda t: 0.5 * t, lambda t: 0.5, 5000)
    assert np.abs(e[-1000:]).max() < 1e-9
    assert np.all(status == B.OK)


def test_ismc_integral_removes_a_model_mismatch_the_observer_misses():
    # no observer (dh = 0) and a wrong plant pole: at a set point the lumped error
    # 3 - (A_true - A_model) x is constant, so s1 settles at a constant inside the
    # boundary layer and the integral in s1 drives e1 to zero
    A_true, A_model, C = 120.0, 100.0, 2.0
    ctl = B.ISMC(A=A_model, C=C, lam1=15.0, lam2=10.0, eps2=0.1, h=H)
    x = 0.0
    for _ in range(5000):
        u = ctl.step(0.3, 0.0, x, 0.0, 0.0)
        x = plant_step(x, u, 3.0, A_true, C)
    assert abs(ctl.e1) < 1e-9
    assert abs(ctl.s1) > 1e-3  # the integral carries the correction


def test_ismc_saturates_flags_and_freezes_the_integral():
    A, C = 10.0, 1.0
    ctl = B.ISMC(A=A, C=C, lam1=15.0, lam2=10.0, eps2=0.1, h=H, u_min=-1.0, u_max=1.0)
    x = 0.0
    for _ in range(2000):  # unreachable reference: x_ss = u_max / A = 0.1 < 1
        u = ctl.step(1.0, 0.0, x, 0.0, 0.0)
        x = plant_step(x, u, 0.0, A, C)
        assert u <= 1.0
    assert ctl.status & B.SATURATED
    assert abs(ctl.integ) < 0.01  # frozen (it would be ~1.8 after 2 s of e1 ~ 0.9)


def naive_ismc_step(st, A, C, xref, x, u_max, lam1=15.0, lam2=10.0, eps2=0.1):
    """The same law with an always-running integral (no anti-windup), for comparison."""
    e1 = xref - x
    st["integ"] += H * e1
    s1 = e1 + lam1 * st["integ"]
    u = (A * x + lam1 * e1 + lam2 * max(-1.0, min(1.0, s1 / eps2))) / C
    return max(-u_max, min(u_max, u))


def test_ismc_recovers_from_a_long_saturation_better_than_a_winding_integral():
    A, C, u_max = 10.0, 1.0, 1.0

    def run(step):
        # a load d = -5 the limited command cannot hold for 2 s, then it goes away
        x, over = 0.0, 0.0
        for k in range(6000):
            d = -5.0 if k < 2000 else 0.0
            x = plant_step(x, step(0.05, x), d, A, C)
            if k > 2000:
                over = max(over, x - 0.05)
        return over, 0.05 - x

    ctl = B.ISMC(A=A, C=C, lam1=15.0, lam2=10.0, eps2=0.1, h=H, u_min=-u_max, u_max=u_max)
    over, e_end = run(lambda ref, x: ctl.step(ref, 0.0, x, 0.0, 0.0))
    st = {"integ": 0.0}
    over_naive, _ = run(lambda ref, x: naive_ismc_step(st, A, C, ref, x, u_max))
    assert abs(e_end) < 1e-6
    assert over_naive > 0.03  # the wound-up integral holds u at the limit for a while
    assert over < 0.2 * over_naive
    assert ctl.status == B.OK


def test_ismc_nan_and_overflow_are_flagged_and_the_command_held():
    ctl = B.ISMC(A=10.0, C=1.0, lam1=15.0, lam2=10.0, eps2=0.1, h=H, u_min=-5, u_max=5)
    u0 = ctl.step(0.1, 0.0, 0.0, 0.0, 0.0)
    assert ctl.step(math.nan, 0.0, 0.0) == u0 and ctl.status == B.BAD_INPUT
    assert ctl.step(0.1, 0.0, 0.0, 0.0, math.inf) == u0 and ctl.status == B.BAD_INPUT
    assert ctl.step(0.1, 0.0, 1e308, -1e308, 0.0) == u0 and ctl.status == B.BAD_OUTPUT
