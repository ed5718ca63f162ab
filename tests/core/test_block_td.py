"""Tracking differentiator (paper eq. 35-37, Han's fhan)."""
import math

import numpy as np
import pytest

from hdfra_rt.core import blocks as B


def run_td(td, signal, n):
    x1, x2, fh = (np.empty(n) for _ in range(3))
    v = np.array([signal(k) for k in range(n)], dtype=float)
    td.run(v, x1, x2, fh)
    return v, x1, x2, fh


@pytest.mark.parametrize("h", [1e-3, 1e-4])
def test_unit_step_settles_in_about_2_sqrt_step_over_r_without_overshoot(h):
    r = 100.0
    td = B.TD(r, h, h)
    _, x1, x2, _ = run_td(td, lambda k: 1.0, int(0.6 / h))
    t_theory = 2.0 * math.sqrt(1.0 / r)  # bang-bang time of a rest-to-rest unit move
    settled = np.abs(x1 - 1.0) <= 1e-3
    t_settle = (np.argmax(settled)) * h
    assert settled[np.argmax(settled):].all()
    assert t_settle == pytest.approx(t_theory, rel=0.3)
    assert x1.max() - 1.0 < 1e-6
    assert x2.min() >= -1e-9  # monotone approach: never moves backwards


def test_step_respects_the_acceleration_limit():
    r, h = 100.0, 1e-3
    _, _, x2, fh = run_td(B.TD(r, h, h), lambda k: 1.0, 400)
    assert np.abs(fh).max() <= r * (1 + 1e-12)
    assert np.abs(np.diff(x2)).max() <= r * h * (1 + 1e-12)


def test_tracks_a_sine_and_its_derivative_after_the_transient():
    r, h, w = 200.0, 1e-3, 2.0
    n = 6000
    t = np.arange(n) * h
    _, x1, x2, fh = run_td(B.TD(r, h, h), lambda k: math.sin(w * k * h), n)
    late = t > 1.0
    assert np.abs(x1[late] - np.sin(w * t[late])).max() < 0.02
    assert np.abs(x2[late] - w * np.cos(w * t[late])).max() < 0.05 * w
    # fh (the xd'' estimate) is right on average but, with h0 = h, has isolated spikes
    # where fhan changes branch; a filter factor h0 > h removes them
    acc_err = np.abs(fh[late] + w * w * np.sin(w * t[late]))
    assert np.median(acc_err) < 0.05 * w * w
    _, _, _, fh = run_td(B.TD(r, h, 10 * h), lambda k: math.sin(w * k * h), n)
    assert np.abs(fh[late] + w * w * np.sin(w * t[late])).max() < 0.1 * w * w


def test_larger_filter_factor_smooths_more():
    h = 1e-3
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 1e-3, 4000)
    rough = []
    for h0 in (h, 10 * h):
        _, _, x2, _ = run_td(B.TD(100.0, h, h0), lambda k: 1.0 + noise[k], 4000)
        rough.append(np.std(x2[2000:]))
    assert rough[1] < 0.5 * rough[0]


def test_seed_gives_a_bumpless_start():
    td = B.TD(100.0, 1e-3, 1e-3)
    td.seed(0.7, 0.0)
    for _ in range(50):
        td.step(0.7)
    assert td.x1 == pytest.approx(0.7, abs=1e-15) and abs(td.x2) < 1e-12


def test_nan_input_is_flagged_and_state_held():
    td = B.TD(100.0, 1e-3, 1e-3)
    for _ in range(10):
        td.step(1.0)
    before = td.state()
    assert td.step(math.nan) == before["x1"]
    assert td.status == B.BAD_INPUT and td.state() == before
    td.step(math.inf)
    assert td.status == B.BAD_INPUT
    td.step(1.0)
    assert td.status == B.OK


def test_huge_input_stays_finite():
    td = B.TD(100.0, 1e-3, 1e-3)
    for v in (1e300, -1e300, 1e-300, 0.0):
        td.step(v)
        assert all(math.isfinite(x) for x in td.state().values())
