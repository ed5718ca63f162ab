"""Theorem 1 of the paper, checked on closed-loop runs: V = s^2/2 of each SRS joint
decreases whenever |s| is outside the theorem's bound.

What the code does (controllers.pyx, CompositeController._srs_step + blocks.aftsm_step):
per joint, with e = xd - gamma and e' = xd' - gamma' against the TD reference,

    s  = e + alpha sig(e)^(a/b) + beta sig(e')^(p/q)
    nu = nu_eq + R(s, e') + k_lin s,
    nu_eq = xd'' - x3_law + (q/(beta p)) sig(e')^(2 - p/q) (1 + alpha (a/b) |e|^(a/b - 1)),
    R = k1 |s|^alpha0 sgn(s) + k2 tanh(c|e'|) tanh(s/phi) + k3 |e'|^beta0 s,

and the joint moves as gamma'' = nu + x3 (x3: the lumped disturbance, by definition the
true acceleration minus the applied virtual acceleration; the harness records it as
x3_true). x3_law is what the law compensates of it: the observer's slow part plus the
torque loop's measured deficit through a low-pass (docs/control.md, point 3; the
diagnostics' x3_law). Differentiating s and substituting (the nu_eq term cancels
e'(1 + ...)):

    s' = -g(e') (R(s, e') + k_lin s + x3 - x3_law),   g(e') = beta (p/q) |e'|^(p/q - 1) >= 0

so V' = s s' = -g s (R + k_lin s + z~) with z~ = x3 - x3_law. Every term of R has the
sign of s, hence V' < 0 as soon as k1 |s|^alpha0 + k_lin |s| > |z~| (dropping the k2
and k3 terms, which only help). The paper's bound |s| <= (z~max/k1)^(1/alpha0) is this
with k_lin = 0; with the lead's linear term the bound is the s* solving
k1 s*^alpha0 + k_lin s* = z~max. The "derivative gain" g multiplies both the reaching
terms and z~, so it cancels from the bound: z~max is taken in acceleration units
(rad/s^2), unscaled, exactly as in the paper's eq. (51).

The discrete check (the SRS law runs once per major cycle T = 10 ms): at every major
cycle k where |s_k| > s*(z~_k), with z~_k = max |x3_true - x3_law_k| over the substeps
of that cycle (the estimation error that acts until the next law update), |s_{k+1}| <
|s_k|. Cycles where a clip was active (CTRL_SATURATED in the cycle: nu or the torque
reference clipped, so nu_applied != nu of the law and the cancellation above fails) are
left out.

Which s. The theorem is about the sliding variable of the closed-loop system, i.e. s on
the *true* joint state. test_real_plant takes xd, xd' from the controller's diagnostics
and gamma, gamma' from the plant at the same sample. The controller's own diagnostic
'diag s' uses the observer's velocity z2 in place of gamma' (the measured position in
place of gamma); test_diag_s_is_the_surface_on_the_estimates pins that.

The loop is hil.recording.record_closed_loop: hil.transports.direct.run_direct's loop
(same sensors, amplifiers, x3_true), which also records the true plant state.

Measured (paper trajectory, nominal scenario, 6 s, direct loop on the real plant; pytest
-s prints the figures):
  * true s, per-cycle bound (and outside the sampled law's quasi-sliding band
    (k1 T)^(1/(1-alpha0)) = 1.7e-4 rad): outside at 121 cycles (joints 1/2/3: 18/39/64),
    |s| decreased at the next cycle in 116 of them: 95.9 % -- asserted >= 90 % with at
    least 30 cycles checked (packaged configuration, k1 = 1.3, k_lin = 350). Before the
    observer took the measured torque (x3_law was the lagging lumped estimate) it was
    29 of 35, 82.9 %: one J1 episode at t = 4.26-4.35 s grew while the estimate lagged;
  * true s, the theorem's literal global bound (z~max = the run's worst |x3_true - x3_law|
    outside the clipped cycles = 5.2/34/54 rad/s^2, from the substep-level flexible-mode
    and torque-loop content of x3_true): s* = 0.014/0.095/0.154, exceeded at one cycle
    (|s| is ~1e-4..1e-3), where it decreased;
  * the controller's 'diag s' with the per-cycle bound: outside at 107 cycles, decreased
    at 102 (95 %). It uses the observer's velocity in place of the true one, so it is not
    the theorem's s. Reported, not asserted.
test_idealised_double_integrator shows the statement without estimation noise, timing or
flexibility: the same AFTSM law (pyref) + linear term on a double integrator with a
bounded disturbance and a bounded, known estimation error (100 % of the steps outside the
bound decrease V).
"""
import math

import numpy as np
import pytest

from hil.recording import record_closed_loop
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.core import pyref as R
from hdfra_rt.core.controllers import diag_slices, make_controller

CTRL_SATURATED = 4
# Theorem 1 holds for the continuous reduced SRS; on the real plant the law is sampled at
# 10 ms and the fast (hydraulic, flexible) dynamics are unmodelled, so a few cycles outside
# the bound may not decrease (pytest -s prints the measured fraction); the bar leaves
# room for the noise of other seeds and tunings.
MIN_FRACTION = 0.90


def s_bound(z, k1, alpha0, k_lin):
    """The s* >= 0 with k1 s*^alpha0 + k_lin s* = z (bisection; monotone in s)."""
    if z <= 0.0:
        return 0.0
    lo, hi = 0.0, 1.0
    while k1 * hi ** alpha0 + k_lin * hi < z:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if k1 * mid ** alpha0 + k_lin * mid < z:
            lo = mid
        else:
            hi = mid
    return hi


def sig(x, r):
    return np.sign(x) * np.abs(x) ** r


def surface(v, e, edot):
    return e + v["srs.alpha"] * sig(e, v["srs.a"] / v["srs.b"]) + v["srs.beta_s"] * sig(edot, v["srs.p"] / v["srs.q"])


def quasi_sliding_band(v):
    """The sampled power-rate term k1 |s|^alpha0 sgn(s), held over a period T, overshoots
    s = 0 once |s| < (k1 T)^(1 / (1 - alpha0)): the quasi-sliding band of a discrete
    reaching law (Gao, Wang, Homaifa, IEEE TIE 42(2), 1995). Theorem 1 is continuous in
    time; inside this band the sampled law cannot make |s| decrease every period."""
    return (v["srs.k1"] * v["schedule.major_period_s"]) ** (1.0 / (1.0 - v["srs.alpha0"]))


def decrease_outside_bound(s, ztilde, v, excluded):
    """Per joint: (number of cycles k with |s_k| > max(s*(z~_k), quasi-sliding band), of
    them with |s_{k+1}| < |s_k|)."""
    k1, a0, kl = v["srs.k1"], v["srs.alpha0"], v["srs.k_linear_1_s2"]
    band = quasi_sliding_band(v)
    out = []
    for j in range(s.shape[1]):
        b = np.array([max(s_bound(z, k1, a0, kl), band) for z in ztilde[:-1, j]])
        outside = (np.abs(s[:-1, j]) > b) & ~excluded[:-1]
        dec = np.abs(s[1:, j]) < np.abs(s[:-1, j])
        out.append((int(outside.sum()), int((outside & dec).sum())))
    return out


@pytest.fixture(scope="module")
def run():
    cfg = load_controller_config()
    rec = record_closed_loop(make_controller("cc", cfg), cfg, duration_s=6.0)
    n, m = rec["fresh"].size, cfg.substeps
    majors = np.arange(1, n - m, m)                      # the SRS substep of each cycle
    return cfg, rec, majors


def _cycle_quantities(cfg, rec, majors):
    sl, d, m = diag_slices(), rec["diag"], cfg.substeps
    ztilde = np.array([np.max(np.abs(rec["x3_true"][k:k + m] - d[k, sl["x3_law"]]), axis=0) for k in majors])
    sat = np.array([bool(np.bitwise_or.reduce(rec["status"][k:k + m + 1]) & CTRL_SATURATED) for k in majors])
    e = d[majors][:, sl["xd"]] - rec["q_true"][majors, :3]
    edot = d[majors][:, sl["xd_dot"]] - rec["qd_true"][majors, :3]
    return ztilde, sat, surface(cfg.values, e, edot)


def test_real_plant(run):
    cfg, rec, majors = run
    v = cfg.values
    ztilde, sat, s_true = _cycle_quantities(cfg, rec, majors)
    per_joint = decrease_outside_bound(s_true, ztilde, v, sat)
    checked = sum(c for c, _ in per_joint)
    decreased = sum(dn for _, dn in per_joint)
    frac = decreased / checked if checked else math.nan
    # the literal statement, with the run's worst estimation error (reported)
    zmax = ztilde[~sat].max(axis=0)
    glob = decrease_outside_bound(s_true, np.broadcast_to(zmax, ztilde.shape), v, sat)
    s_diag = rec["diag"][majors][:, diag_slices()["s"]]
    own = decrease_outside_bound(s_diag, ztilde, v, sat)
    print(f"\nTheorem 1 on the real plant ({majors.size} major cycles, {int(sat.sum())} with a clip left out):"
          f"\n  true s, per-cycle bound: outside {[c for c, _ in per_joint]}, decreased "
          f"{[dn for _, dn in per_joint]} -> {100 * frac:.1f} %"
          f"\n  true s, global bound (z~max {np.round(zmax, 1)} rad/s^2, s* "
          f"{[round(s_bound(z, v['srs.k1'], v['srs.alpha0'], v['srs.k_linear_1_s2']), 3) for z in zmax]}):"
          f" outside {[c for c, _ in glob]}"
          f"\n  diag s, per-cycle bound: outside {[c for c, _ in own]}, decreased {[dn for _, dn in own]}")
    assert checked >= 30, per_joint
    assert frac >= MIN_FRACTION, per_joint
    assert all(dn == c == 0 for c, dn in glob) or sum(dn for _, dn in glob) >= MIN_FRACTION * sum(c for c, _ in glob)


def test_diag_s_is_the_surface_on_the_estimates(run):
    """diag 's' = the AFTSM surface on (xd - measured position, xd' - observer velocity)."""
    cfg, rec, majors = run
    sl, d = diag_slices(), rec["diag"]
    e = d[majors][:, sl["xd"]] - rec["pos"][majors]           # encoders are fresh at the SRS substep
    edot = d[majors][:, sl["xd_dot"]] - d[majors][:, sl["gamma_dot_hat"]]
    assert np.all(rec["fresh"][majors] & 1)
    np.testing.assert_allclose(d[majors][:, sl["s"]], surface(cfg.values, e, edot), rtol=1e-9, atol=1e-15)


def test_idealised_double_integrator():
    """gamma'' = nu + x3 per joint, x3 bounded (|x3| <= 2 rad/s^2), the observer's error
    bounded and known (|z~| <= z_max = 0.5 rad/s^2), the law of CC (pyref.AFTSM with the
    configured gains + k_lin s) at h = 0.1 ms with exact ZOH integration: at every step
    where |s| > s*(z_max), V = s^2/2 decreases at the next step."""
    v = load_controller_config().values
    k1, a0, kl = v["srs.k1"], v["srs.alpha0"], v["srs.k_linear_1_s2"]
    law = R.AFTSM(v["srs.alpha"], v["srs.beta_s"], v["srs.a"], v["srs.b"], v["srs.p"], v["srs.q"], k1,
                  v["srs.k2"], v["srs.k3"], a0, v["srs.beta0"], v["srs.c"], v["srs.boundary_layer"])
    h, n, z_max = 1e-4, 30000, 0.5
    bound = s_bound(z_max, k1, a0, kl)
    rng = np.random.default_rng(11)
    x, xdot = 0.3, -0.5                      # start well off the surface
    s_prev, checked, decreased = None, 0, 0
    for k in range(n):
        t = k * h
        xd, xd_dot, xd_ddot = 0.5 * math.sin(1.5 * t), 0.75 * math.cos(1.5 * t), -1.125 * math.sin(1.5 * t)
        x3 = 1.5 * math.sin(0.7 * t) + 0.5 * math.cos(5.0 * t)
        x3_hat = x3 - z_max * math.sin(17.0 * t + rng.uniform(-0.1, 0.1))
        e, edot = xd - x, xd_dot - xdot
        law.step(e, edot, xd_ddot, x3_hat)
        s = law.s
        if s_prev is not None and abs(s_prev) > bound:
            checked += 1
            decreased += abs(s) < abs(s_prev)
        s_prev = s
        acc = law.nu + kl * s + x3
        x += h * xdot + 0.5 * h * h * acc
        xdot += h * acc
    frac = decreased / checked
    print(f"\nidealised double integrator: s* = {bound:.4g}, {checked} steps outside, {100 * frac:.2f} % decreased")
    assert checked > 1000
    assert frac >= 0.99
