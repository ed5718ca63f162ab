"""Properties: random nominal traffic within the limits never trips; any out-of-limit
value, at any time, trips within its bound."""
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from .synth import Traffic, trip_delay

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(a=st.tuples(st.floats(0.0, 1.2), st.floats(0.0, 1.0), st.floats(0.0, 0.7)),
       w=st.tuples(st.floats(0.1, 2.5), st.floats(0.1, 3.0), st.floats(0.1, 3.0)),
       drop=st.sampled_from([0.0, 0.01, 0.05]), seed=st.integers(0, 2**16))
def test_nominal_within_limits_never_trips(a, w, drop, seed):
    # |q| < limits, |q'| = a*w < velocity limits (6, 4.5, 5 rad/s). Armed after 0.5 s of
    # traffic: the lossy timeouts need evidence of loss on the other inputs first (at 1 %
    # loss about 10 misses in 0.5 s; docs/safety.md, "Frame timeouts")
    tr = Traffic(seed=seed, drop=drop, amplitude=a, freq=w, arm_at=0.5)
    tr.run(2.0)
    assert tr.t_trip is None, tr.sup.first_cause()


QUANTITIES = {
    # name: (signal field, index, out-of-limit value, bound on the detection delay, s)
    "q1_high": ("q", 0, 1.31, 0.0101),
    "q2_low": ("q", 1, -1.11, 0.0101),
    "q3_high": ("q", 2, 0.81, 0.0101),
    "pa1_high": ("pa", 0, 31.6e6, 0.0021),
    "pb3_high": ("pb", 2, 32.0e6, 0.0021),
    "valve2_fault": ("valve_status", 1, 1, 0.0201),
    "enc3_alarm": ("enc_status", 2, 2, 0.0101),
    "pres2_fault": ("pres_status", 1, 2, 0.0021),
}


@SETTINGS
@given(which=st.sampled_from(sorted(QUANTITIES)), onset=st.floats(0.3, 1.0),
       drop=st.sampled_from([0.0, 0.05]), seed=st.integers(0, 2**16))
def test_out_of_limit_always_trips_within_bound(which, onset, drop, seed):
    field, j, value, bound = QUANTITIES[which]
    tr = Traffic(seed=seed, drop=drop)

    def apply(s):
        s[field][j] = value
    tr.at(onset, apply)
    tr.run(onset + 0.2, stop_on_trip=True)
    d = trip_delay(tr, onset)
    assert d is not None, which
    if drop:
        # a dropped sample delays detection by one sample of that input per drop
        assert d <= bound + 0.06
    else:
        assert d <= bound
        assert tr.sup.first_cause()["cause"] in ("position_limit", "pressure_limit", "valve_fault",
                                                 "sensor_status", "velocity_limit")
