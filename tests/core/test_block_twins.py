"""Compiled blocks and their pure-Python twins (pyref) agree to 1e-12 on random inputs.

pyref is the golden reference: same algorithm, same operation order, plain floats.
"""
import math

from hypothesis import given, settings, strategies as st

from hdfra_rt.core import blocks as B
from hdfra_rt.core import pyref as P

SETTINGS = settings(max_examples=60, deadline=None)


def pos(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


# inputs: ordinary values, zeros of both signs, tiny and huge magnitudes, and NaN/inf
# now and then, so the guards and the rollbacks are compared too
SPECIAL = st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, math.nan, math.inf])
SIGNAL = st.one_of(pos(-10.0, 10.0), pos(-10.0, 10.0), pos(-10.0, 10.0), SPECIAL)


def close(a, b):
    if isinstance(a, int) and isinstance(b, int):
        return a == b
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)


def agree(compiled, python, inputs):
    for args in inputs:
        out_c = compiled.step(*args)
        out_p = python.step(*args)
        assert compiled.status == python.status, args
        assert close(out_c, out_p), (args, out_c, out_p)
        sc, sp = compiled.state(), python.state()
        assert sc.keys() == sp.keys()
        for k in sc:
            assert close(sc[k], sp[k]), (k, args, sc[k], sp[k])


def seq(width, n=40):
    return st.lists(st.tuples(*([SIGNAL] * width)), min_size=1, max_size=n)


def twins(name, **kw):
    return getattr(B, name)(**kw), getattr(P, name)(**kw)


@SETTINGS
@given(r=pos(1.0, 1e4), h=pos(1e-4, 1e-2), k=pos(1.0, 20.0), inputs=seq(1))
def test_td(r, h, k, inputs):
    agree(*twins("TD", r=r, h=h, h0=h * k), inputs)


@SETTINGS
@given(w=pos(0.1, 5e3), b0=pos(-50.0, 50.0), h=pos(1e-4, 1e-2), inputs=seq(2))
def test_leso2_and_leso3(w, b0, h, inputs):
    agree(*twins("LESO2", omega=w, b0=b0, h=h), inputs)
    agree(*twins("LESO3", omega=w, b0=b0, h=h), inputs)


@SETTINGS
@given(w=pos(0.1, 2e3), theta=pos(0.05, 4.0), eta=pos(0.0, 5.0), xr=pos(1e-4, 1.0),
       tau=pos(1e-3, 10.0), gmax=pos(0.0, 20.0), b0=pos(-50.0, 50.0), h=pos(1e-4, 1e-2),
       inputs=seq(2))
def test_beso(w, theta, eta, xr, tau, gmax, b0, h, inputs):
    agree(*twins("BESO", omega0=w, theta=theta, eta=eta, xi_ref=xr, tau_gamma=tau,
                 gamma_max=gmax, b0=b0, h=h), inputs)


REACH = st.fixed_dictionaries(dict(
    k1=pos(1e-3, 10.0), k2=pos(0.0, 10.0), k3=pos(0.0, 10.0), alpha0=pos(0.01, 0.99),
    beta0=pos(0.01, 3.0), c=pos(0.01, 10.0), phi=st.one_of(st.just(0.0), pos(1e-4, 1.0))))


@SETTINGS
@given(reach=REACH, inputs=seq(2))
def test_reaching_law(reach, inputs):
    agree(*twins("ReachingLaw", **reach), inputs)


@SETTINGS
@given(reach=REACH, alpha=pos(0.0, 5.0), beta=pos(0.01, 10.0), q=pos(1.0, 99.0),
       pq=pos(1.01, 1.99), extra=pos(0.01, 1.0), nu_max=st.one_of(st.just(math.inf),
                                                                    pos(0.1, 100.0)),
       inputs=seq(4))
def test_aftsm(reach, alpha, beta, q, pq, extra, nu_max, inputs):
    p = pq * q
    ab = pq + extra
    agree(*twins("AFTSM", alpha=alpha, beta=beta, a=ab * 7.0, b=7.0, p=p, q=q,
                 nu_max=nu_max, **reach), inputs)


@SETTINGS
@given(A=pos(-10.0, 2e3), C=pos(-10.0, 10.0), lam=pos(0.0, 100.0), lam3=pos(0.0, 1e5),
       eps1=pos(1e-4, 1.0), h=pos(1e-4, 1e-2), inputs=seq(3))
def test_smo(A, C, lam, lam3, eps1, h, inputs):
    agree(*twins("SMO", A=A, C=C, lam=lam, lam3=lam3, eps1=eps1, h=h), inputs)


@SETTINGS
@given(A=pos(-10.0, 2e3), C=st.one_of(pos(0.1, 10.0), pos(-10.0, -0.1)), lam1=pos(0.0, 50.0),
       lam2=pos(0.0, 50.0), eps2=pos(1e-3, 1.0), h=pos(1e-4, 1e-2), lim=pos(0.1, 100.0),
       inputs=seq(5))
def test_ismc(A, C, lam1, lam2, eps2, h, lim, inputs):
    agree(*twins("ISMC", A=A, C=C, lam1=lam1, lam2=lam2, eps2=eps2, h=h, u_min=-lim,
                 u_max=lim), inputs)


@SETTINGS
@given(kp=pos(0.0, 200.0), ki=pos(0.0, 100.0), kd=pos(0.0, 20.0), tau_d=pos(0.0, 0.1),
       aw=pos(0.0, 1.0), h=pos(1e-4, 1e-2), lim=pos(0.1, 100.0), inputs=seq(2))
def test_pid(kp, ki, kd, tau_d, aw, h, lim, inputs):
    agree(*twins("PID", kp=kp, ki=ki, kd=kd, tau_d=tau_d, kaw=aw / h, h=h, u_min=-lim,
                 u_max=lim), inputs)


@SETTINGS
@given(k1=pos(0.0, 200.0), k2=pos(0.0, 50.0), a1=pos(0.05, 2.0), a2=pos(0.05, 2.0),
       delta=pos(1e-4, 1.0), u_max=st.one_of(st.just(math.inf), pos(0.1, 100.0)),
       inputs=seq(2))
def test_nlsef(k1, k2, a1, a2, delta, u_max, inputs):
    agree(*twins("NLSEF", k1=k1, k2=k2, a1=a1, a2=a2, delta=delta, u_max=u_max), inputs)


@SETTINGS
@given(x=SIGNAL, y=SIGNAL, r=pos(0.01, 3.0), d=pos(1e-4, 1.0))
def test_helpers(x, y, r, d):
    assert close(B.py_sig_pow(x, r), P.sig_pow(x, r))
    assert close(B.py_sat(x), P.sat(x))
    assert close(B.py_sgn(x), P.sgn(x))
    assert close(B.py_fal(x, r, d), P.fal(x, r, d))
    assert close(B.py_switch_fn(x, d), P.switch_fn(x, d))
    if math.isfinite(x) and math.isfinite(y):
        assert close(B.py_fhan(x, y, 1.0 / d, d), P.fhan(x, y, 1.0 / d, d))
    assert all(close(a, b) for a, b in zip(B.py_eso2_gains(1.0 / d, r, d * 0.01),
                                           P.eso2_gains(1.0 / d, r, d * 0.01)))
    assert all(close(a, b) for a, b in zip(B.py_eso3_gains(1.0 / d, d), P.eso3_gains(1.0 / d, d)))
