"""Parameters are validated at the Python boundary: ValueError naming the parameter."""
import math

import pytest

from hdfra_rt.core import blocks as B
from hdfra_rt.core import pyref as P

REACH = dict(k1=0.01, k2=0.02, k3=0.05, alpha0=0.5, beta0=0.5, c=2.0, phi=0.01)
SURF = dict(alpha=1.0, beta=5.0, a=51, b=35, p=37, q=35)
GOOD = {
    "TD": dict(r=100.0, h=1e-3, h0=1e-3),
    "LESO2": dict(omega=40.0, b0=1.0, h=1e-3),
    "LESO3": dict(omega=40.0, b0=1.0, h=1e-3),
    "BESO": dict(omega0=4.0, theta=0.5, eta=0.7, xi_ref=0.01, tau_gamma=0.1, gamma_max=4.0,
                 b0=1.0, h=1e-3),
    "ReachingLaw": REACH,
    "AFTSM": dict(SURF, **REACH),
    "SMO": dict(A=100.0, C=2.0, lam=20.0, lam3=8.0, eps1=0.01, h=1e-3),
    "ISMC": dict(A=100.0, C=2.0, lam1=15.0, lam2=10.0, eps2=0.1, h=1e-3),
    "PID": dict(kp=107.0, ki=50.0, kd=10.0, tau_d=0.01, kaw=10.0, h=1e-3),
    "NLSEF": dict(k1=100.0, k2=10.0, a1=0.75, a2=1.5, delta=0.01),
}
BAD = [
    ("TD", "r", 0.0, "r must be > 0"),
    ("TD", "h", -1e-3, "h must be > 0"),
    ("TD", "h0", 5e-4, "h0 must be >= h"),
    ("TD", "r", math.nan, "r must not be NaN"),
    ("TD", "r", math.inf, "r must be finite"),
    ("LESO2", "omega", -1.0, "omega must be > 0"),
    ("LESO3", "h", 0.0, "h must be > 0"),
    ("BESO", "theta", 0.0, "theta must be > 0"),
    ("BESO", "eta", -0.1, "eta must be >= 0"),
    ("BESO", "xi_ref", 0.0, "xi_ref must be > 0"),
    ("BESO", "b0", "x", "b0 must be a number"),
    ("ReachingLaw", "alpha0", 1.0, "alpha0 must be < 1"),
    ("ReachingLaw", "alpha0", 0.0, "alpha0 must be > 0"),
    ("ReachingLaw", "k1", 0.0, "k1 must be > 0"),
    ("ReachingLaw", "phi", -0.1, "phi must be >= 0"),
    ("AFTSM", "p", 35, "1 < p/q < 2"),
    ("AFTSM", "p", 71, "1 < p/q < 2"),
    ("AFTSM", "a", 36, "a/b must be > p/q"),
    ("AFTSM", "beta", 0.0, "beta must be > 0"),
    ("AFTSM", "alpha0", 1.5, "alpha0 must be < 1"),
    ("SMO", "eps1", 0.0, "eps1 must be > 0"),
    ("SMO", "lam", -1.0, "lam must be >= 0"),
    ("ISMC", "C", 0.0, "C must be != 0"),
    ("ISMC", "eps2", 0.0, "eps2 must be > 0"),
    ("ISMC", "u_max", -math.inf, "u_min must be < u_max"),
    ("PID", "kaw", 2000.0, "kaw must be <= 1/h"),
    ("PID", "tau_d", -0.01, "tau_d must be >= 0"),
    ("NLSEF", "delta", 0.0, "delta must be > 0"),
    ("NLSEF", "a1", 2.5, "a1 must be <= 2"),
]


@pytest.mark.parametrize("mod", [B, P], ids=["compiled", "pyref"])
@pytest.mark.parametrize("name", sorted(GOOD))
def test_good_parameters_are_accepted(mod, name):
    getattr(mod, name)(**GOOD[name])


@pytest.mark.parametrize("mod", [B, P], ids=["compiled", "pyref"])
@pytest.mark.parametrize("name,key,value,msg", BAD)
def test_bad_parameter_raises_value_error_naming_it(mod, name, key, value, msg):
    kwargs = dict(GOOD[name], **{key: value})
    with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace("/", "/")):
        getattr(mod, name)(**kwargs)


def test_table4_exponents_satisfy_the_surface_bounds():
    v = P.validate_aftsm(**SURF)
    assert 1 < v["p"] / v["q"] < 2 and v["a"] / v["b"] > v["p"] / v["q"]


def test_status_bits_are_the_same_in_both_twins():
    assert (B.OK, B.BAD_INPUT, B.BAD_OUTPUT, B.SATURATED) == (
        P.OK, P.BAD_INPUT, P.BAD_OUTPUT, P.SATURATED) == (0, 1, 2, 4)


@pytest.mark.parametrize("mod", [B, P], ids=["compiled", "pyref"])
@pytest.mark.parametrize("name", sorted(GOOD))
def test_reset_returns_the_state_to_its_initial_values(mod, name):
    blk = getattr(mod, name)(**GOOD[name])
    initial = blk.state()
    nargs = {"TD": 1, "LESO2": 2, "LESO3": 2, "BESO": 2, "ReachingLaw": 2, "AFTSM": 4,
             "SMO": 3, "ISMC": 5, "PID": 2, "NLSEF": 2}[name]
    for k in range(5):
        blk.step(*([0.3 + 0.1 * k] * nargs))
    assert blk.state() != initial
    blk.reset()
    assert blk.state() == initial and blk.status == mod.OK
