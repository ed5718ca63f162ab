"""Extended state observers: LESO2, LESO3 (ADRC baseline) and the BESO (paper eq. 40)."""
import math

import numpy as np
import pytest

from hdfra_rt.core import blocks as B

H = 1e-3
B0 = 2.0


def velocity_plant(obs, d_of_t, n, u_of_t=lambda t: math.sin(5 * t), h=H, noise=None):
    """v' = d(t) + b0 u, u held over each step; returns z2 history and d history."""
    v, u_prev = 0.0, 0.0
    z2, d = np.empty(n), np.empty(n)
    for k in range(n):
        t = k * h
        y = v + (noise[k] if noise is not None else 0.0)
        obs.step(y, u_prev)
        z2[k], d[k] = obs.z2, d_of_t(t)
        u = u_of_t(t)
        # exact for constant d, midpoint otherwise
        v += h * (d_of_t(t + 0.5 * h) + B0 * u)
        u_prev = u
    return z2, d


def make_beso(omega0=40.0, theta=0.5, eta=0.7, h=H):
    return B.BESO(omega0=omega0, theta=theta, eta=eta, xi_ref=0.01, tau_gamma=0.1,
                  gamma_max=4.0, b0=B0, h=h)


def settle_index(err, tol):
    bad = np.nonzero(np.abs(err) > tol)[0]
    return 0 if bad.size == 0 else bad[-1] + 1


@pytest.mark.parametrize("make", [lambda: B.LESO2(40.0, B0, H), make_beso],
                         ids=["LESO2", "BESO"])
def test_converges_on_a_constant_disturbance(make):
    d = 3.0
    z2, _ = velocity_plant(make(), lambda t: d, 2000)
    # within 1 % after a few time constants (1/omega = 25 ms), then exact
    k = settle_index(z2 - d, 0.01 * d)
    assert k * H < 0.25
    assert z2[-1] == pytest.approx(d, rel=1e-9)


@pytest.mark.parametrize("make", [lambda: B.LESO2(40.0, B0, H), make_beso],
                         ids=["LESO2", "BESO"])
def test_tracks_a_slowly_varying_disturbance(make):
    d_of_t = lambda t: 1.0 + 0.5 * math.sin(1.0 * t)  # noqa: E731
    z2, d = velocity_plant(make(), d_of_t, 5000)
    # lag of a 2nd-order observer ~ (2/omega) * d' = 0.025 here
    assert np.abs(z2[1000:] - d[1000:]).max() < 0.05


def test_leso3_converges_from_position_measurement():
    obs = B.LESO3(40.0, B0, H)
    x = xd = u_prev = 0.0
    d = -2.5
    for k in range(1500):
        obs.step(x, u_prev)
        assert obs.z1 == pytest.approx(x, abs=0.05)
        u = math.sin(5 * k * H)
        a = d + B0 * u
        x += H * xd + 0.5 * H * H * a
        xd += H * a
        u_prev = u
    obs.step(x, u_prev)
    assert obs.z3 == pytest.approx(d, rel=1e-6)
    assert obs.z2 == pytest.approx(xd, abs=1e-6)


def position_plant(obs, d, n, h=H):
    """y'' = d + b0 u for LESO3, u held over each step; returns the last z3."""
    x = xd = u_prev = 0.0
    for k in range(n):
        obs.step(x, u_prev)
        u = math.sin(5 * k * h)
        a = d + B0 * u
        x += h * xd + 0.5 * h * h * a
        xd += h * a
        u_prev = u
    return obs.z3


@pytest.mark.parametrize("omega_h", [0.05, 0.5, 1.0, 3.0])
def test_discrete_observers_stay_stable_at_large_omega_h(omega_h):
    # forward Euler diverges for omega h > 2 (REFERENCE.md); the pole-placed forms do not
    w = omega_h / H
    for obs in (B.LESO2(w, B0, H), make_beso(omega0=w, theta=1.0), make_beso(omega0=w)):
        z2, _ = velocity_plant(obs, lambda t: 1.0, 800)
        assert np.all(np.isfinite(z2)) and abs(z2[-1] - 1.0) < 1e-6
    assert position_plant(B.LESO3(w, B0, H), 1.0, 800) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("theta", [0.5, 1.0, 2.0])
def test_eso2_gains_put_the_poles_at_the_image_of_the_continuous_ones(theta):
    w, h = 40.0, 1e-3
    l1, l2 = B.py_eso2_gains(w, theta, h)
    ad = np.array([[1.0, h], [0.0, 1.0]])
    m = (np.eye(2) - np.array([[l1], [l2]]) @ np.array([[1.0, 0.0]])) @ ad
    got = np.sort_complex(np.linalg.eigvals(m))
    want = np.sort_complex(np.exp(np.roots([1.0, 2 * theta * w, theta * w * w]) * h))
    assert np.allclose(got, want, atol=1e-7)


def test_eso3_gains_put_a_triple_pole_at_exp_minus_omega_h():
    w, h = 40.0, 1e-3
    l = np.array(B.py_eso3_gains(w, h)).reshape(3, 1)
    ad = np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    m = (np.eye(3) - l @ np.array([[1.0, 0.0, 0.0]])) @ ad
    # a triple root is ill-conditioned: check the characteristic polynomial instead
    assert np.allclose(np.poly(m), np.poly([math.exp(-w * h)] * 3), atol=1e-12)


def test_small_omega_h_gains_match_the_continuous_bandwidth_form():
    w, h = 4.0, 1e-5
    l1, l2 = B.py_eso2_gains(w, 1.0, h)
    assert l1 / h == pytest.approx(2 * w, rel=1e-4)
    assert l2 / h == pytest.approx(w * w, rel=1e-4)


def test_beso_bandwidth_rises_with_the_error_and_relaxes_back():
    obs = make_beso(omega0=10.0)
    d_of_t = lambda t: 0.0 if t < 0.5 else 5.0  # noqa: E731  step disturbance at 0.5 s
    v, u_prev, omega, t_hist = 0.0, 0.0, [], []
    for k in range(3000):
        t = k * H
        obs.step(v, u_prev)
        omega.append(obs.omega)
        v += H * (d_of_t(t + 0.5 * H) + B0 * 0.0)
    omega = np.array(omega)
    t = np.arange(3000) * H
    assert omega[t < 0.5].max() == pytest.approx(10.0)        # quiet: base bandwidth
    assert omega[(t > 0.5) & (t < 0.7)].max() > 2.0 * 10.0    # transient: it opens up
    assert omega[-1] < 10.0 * 1.01                            # and relaxes back
    assert omega.max() <= 10.0 * (1 + 4.0) + 1e-12            # never beyond gamma_max


def test_beso_adaptation_speeds_up_the_transient_and_keeps_steady_noise_low():
    """The point of the dual bandwidth: fast like a wide observer in the transient,
    quiet like a narrow one in steady state."""
    rng = np.random.default_rng(7)
    n = 3000
    noise = rng.normal(0.0, 1e-3, n)  # velocity measurement noise
    d_of_t = lambda t: 0.0 if t < 1.0 else 2.0  # noqa: E731

    def beso(omega0, eta):
        return B.BESO(omega0=omega0, theta=0.5, eta=eta, xi_ref=0.002, tau_gamma=0.1,
                      gamma_max=9.0, b0=B0, h=H)

    narrow, _ = velocity_plant(beso(10.0, 0.0), d_of_t, n, noise=noise)
    adapt, _ = velocity_plant(beso(10.0, 0.7), d_of_t, n, noise=noise)
    wide, _ = velocity_plant(beso(100.0, 0.0), d_of_t, n, noise=noise)
    t = np.arange(n) * H
    win = (t > 1.0) & (t < 1.3)
    quiet = (t > 0.3) & (t < 1.0)
    assert np.abs(adapt[win] - 2.0).mean() < 0.7 * np.abs(narrow[win] - 2.0).mean()
    assert np.std(adapt[quiet]) < 1.2 * np.std(narrow[quiet])
    assert np.std(wide[quiet]) > 3.0 * np.std(adapt[quiet])


def test_seeded_observer_starts_without_a_bump():
    obs = B.LESO2(40.0, B0, H)
    # seed with the sample of now; step() from the next sample on
    obs.seed(1.5, 0.25)
    v = 1.5
    for _ in range(100):
        v += H * 0.25
        obs.step(v, 0.0)
        assert obs.z2 == pytest.approx(0.25, abs=1e-12)
        assert obs.z1 == pytest.approx(v, abs=1e-12)


@pytest.mark.parametrize("make", [lambda: B.LESO2(40.0, B0, H), lambda: B.LESO3(40.0, B0, H),
                                  make_beso], ids=["LESO2", "LESO3", "BESO"])
def test_nan_measurement_is_flagged_and_state_held(make):
    obs = make()
    obs.step(0.1, 0.0)
    before = obs.state()
    obs.step(math.nan, 0.0)
    assert obs.status == B.BAD_INPUT and obs.state() == before
    obs.step(0.1, math.inf)
    assert obs.status == B.BAD_INPUT and obs.state() == before


def test_overflow_is_flagged_and_rolled_back():
    obs = B.LESO2(40.0, 1e300, H)
    obs.step(0.0, 0.0)
    before = obs.state()
    obs.step(0.0, 1e300)  # b0 u overflows to inf
    assert obs.status == B.BAD_OUTPUT and obs.state() == before
