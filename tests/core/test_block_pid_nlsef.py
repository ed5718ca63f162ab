"""Baseline blocks: PID with anti-windup, Han's NLSEF."""
import math

import numpy as np
import pytest

from hdfra_rt.core import blocks as B

H = 1e-3


def first_order(y, u, d, h=H):
    """y' = -y + u + d, exact for u and d held over the step."""
    ea = math.exp(-h)
    return ea * y + (1.0 - ea) * (u + d)


def naive_pid(kp, ki, kd, tau_d, u_lim):
    """The same PID with a free-running integral: what anti-windup is measured against."""
    st = {"i": 0.0, "d": 0.0, "y": None}

    def step(r, y):
        yp = y if st["y"] is None else st["y"]
        e = r - y
        st["d"] = (tau_d * st["d"] - kd * (y - yp)) / (tau_d + H)
        u = max(-u_lim, min(u_lim, kp * e + st["i"] + st["d"]))
        st["i"] += H * ki * e
        st["y"] = y
        return u

    return step


def overshoot_after_long_saturation(step):
    # a load d = -5 that |u| <= 2 cannot hold for 5 s, then it goes away
    y, ys = 0.0, []
    for k in range(15000):
        d = -5.0 if k < 5000 else 0.0
        y = first_order(y, step(1.0, y), d)
        ys.append(y)
    post = np.array(ys[5000:])
    return post.max() - 1.0, abs(post[-1] - 1.0)


@pytest.mark.parametrize("gains", [(2.0, 5.0, 0.1), (107.0, 50.0, 10.0)], ids=["mild", "table"])
@pytest.mark.parametrize("kaw", [0.0, 10.0, 1.0 / H])
def test_anti_windup_bounds_the_recovery_overshoot(gains, kaw):
    kp, ki, kd = gains
    pid = B.PID(kp, ki, kd, 0.01, kaw, H, -2.0, 2.0)
    over, err_end = overshoot_after_long_saturation(pid.step)
    over_naive, _ = overshoot_after_long_saturation(naive_pid(kp, ki, kd, 0.01, 2.0))
    assert over_naive > 0.9  # the wound-up integral pins u at the limit: y -> 2
    assert over < 0.25 and over < 0.3 * over_naive
    assert err_end < 1e-3


def test_back_calculation_bleeds_the_integral_while_saturated():
    pid = B.PID(0.05, 1.0, 0.0, 0.0, 100.0, H, -1.0, 1.0)
    for _ in range(3000):
        pid.step(10.0, 0.0)
    assert pid.status == B.SATURATED
    # at rest under saturation: ki e + kaw (u_max - kp e - I) = 0  ->  I = 0.6
    assert pid.integ == pytest.approx(0.6, rel=1e-9)


def test_integral_is_kept_in_the_output_range():
    # with a large kp, back-calculation alone would drive I to u_max - kp e = -9
    pid = B.PID(1.0, 10.0, 0.0, 0.0, 100.0, H, -1.0, 1.0)
    for _ in range(3000):
        pid.step(10.0, 0.0)
    assert pid.integ == -1.0 and pid.u == 1.0


def test_derivative_acts_on_the_measurement_only():
    pid = B.PID(0.0, 0.0, 1.0, 0.01, 0.0, H)
    pid.step(0.0, 0.0)
    assert pid.step(5.0, 0.0) == 0.0  # a set-point step gives no derivative kick
    u = pid.step(5.0, 1e-3)  # y rising at 1 /s
    assert u == pytest.approx(-1.0 * 1e-3 / (0.01 + H))


def test_derivative_filter_converges_to_kd_times_the_slope():
    pid = B.PID(0.0, 0.0, 2.0, 0.01, 0.0, H)
    for k in range(500):
        u = pid.step(0.0, 3.0 * k * H)
    assert u == pytest.approx(-2.0 * 3.0, rel=1e-9)


def test_pid_bumpless_seed_and_first_step():
    pid = B.PID(2.0, 5.0, 1.0, 0.01, 10.0, H)
    pid.seed(0.5, 0.8)
    assert pid.step(0.5, 0.5) == pytest.approx(0.8)
    fresh = B.PID(2.0, 5.0, 1.0, 0.01, 10.0, H)
    assert fresh.step(0.0, 3.0) == pytest.approx(-6.0)  # no kick from y_prev = 0


def test_pid_nan_flagged_and_held():
    pid = B.PID(2.0, 5.0, 1.0, 0.01, 10.0, H, -1, 1)
    u = pid.step(0.3, 0.0)
    before = pid.state()
    assert pid.step(math.nan, 0.0) == u and pid.status == B.BAD_INPUT
    assert pid.state() == before


def test_fal_is_linear_inside_delta_power_outside_and_continuous():
    d = 0.01
    for a in (0.25, 0.5, 0.75, 1.5):
        assert B.py_fal(0.004, a, d) == pytest.approx(0.004 / d ** (1 - a))
        assert B.py_fal(-2.0, a, d) == pytest.approx(-(2.0 ** a))
        assert B.py_fal(d, a, d) == pytest.approx(B.py_fal(d * (1 + 1e-12), a, d), rel=1e-9)
    assert B.py_fal(0.0, 0.5, d) == 0.0


def test_nlsef_combines_two_fal_terms_and_saturates():
    c = B.NLSEF(k1=100.0, k2=10.0, a1=0.75, a2=1.5, delta=0.01, u_max=50.0)
    u = c.step(0.2, -0.3)
    assert u == pytest.approx(100 * 0.2 ** 0.75 - 10 * 0.3 ** 1.5)
    assert c.status == B.OK
    assert c.step(10.0, 10.0) == 50.0 and c.status == B.SATURATED
    assert c.step(math.nan, 0.0) == 50.0 and c.status == B.BAD_INPUT
    for e in (0.0, -0.0, 1e-300, -1e300):
        assert math.isfinite(c.step(e, e))
