"""Lifecycle and behaviour of the controllers, as specifications (one test per transition
and per fault). Each runs on the compiled controller and on its pure-Python twin.

configure (constructor) -> set_reference -> activate(measurement) -> substeps -> reset
"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.core import controllers as C
from hdfra_rt.core import pyref_controllers as P
from hdfra_rt.io_types_py import FRESH_ENCODERS, FRESH_PRESSURES, FRESH_STRAINS

ALL_FRESH = FRESH_ENCODERS | FRESH_PRESSURES | FRESH_STRAINS
IMPLS = {"compiled": C.make_controller, "python": P.make_py_controller}
CTRL_NONFINITE_INPUT, CTRL_SATURATED, CTRL_NO_REFERENCE, CTRL_NOT_ACTIVE = 1, 4, 8, 16


@pytest.fixture(scope="module")
def cfg():
    return load_controller_config()


def rest_table(pos, n=200):
    table = np.zeros((n, 3, 3))
    table[:, :, 0] = pos
    return table


def plant_at_rest(gamma0):
    """The real plant at rest at gamma0 and the measurement the sensors would give."""
    from hil.plant.model import Plant

    plant = Plant()
    plant.reset(gamma0)
    pa, pb = plant.sim.pressures
    return {"joint_pos_rad": np.array(gamma0, dtype=float), "p_a_pa": np.array(pa), "p_b_pa": np.array(pb),
            "strain": np.zeros(2), "fresh_mask": ALL_FRESH}


def make(impl, name, cfg, pos=(0.0, 0.0, 0.0)):
    c = IMPLS[impl](name, cfg)
    c.set_reference(rest_table(pos), cfg.substep_s)
    return c


# ---------------------------------------------------------------- (a) bumpless activation
@pytest.mark.parametrize("impl", IMPLS)
def test_activate_seeds_td_and_observers_bumpless(impl, cfg):
    """At rest at the measured position, with the reference at rest there: the TD and
    the observer start at the measurement, the sliding variable is 0, and the first
    torque reference is the measured torque (no step in the torque loop). On the real
    plant at rest (whose static torques the nominal model matches to ~1e-6 relative)."""
    gamma0 = (0.3, 0.4, -0.2)
    m = plant_at_rest(gamma0)
    c = make(impl, "cc", cfg, gamma0)
    c.activate(m)
    assert c.is_active
    cur, status = c.step(m)
    assert status & (CTRL_NOT_ACTIVE | CTRL_NONFINITE_INPUT) == 0
    d = c.diagnostics()
    np.testing.assert_array_equal(d["xd"], gamma0)
    np.testing.assert_array_equal(d["xd_dot"], 0.0)
    np.testing.assert_array_equal(d["gamma_hat"], gamma0)
    np.testing.assert_array_equal(d["gamma_dot_hat"], 0.0)
    np.testing.assert_allclose(d["x3_hat"], 0.0, atol=1e-3)    # at most the model's static mismatch
    np.testing.assert_array_equal(d["s"], 0.0)
    np.testing.assert_allclose(d["torque_ref_nm"], d["torque_meas_nm"], rtol=1e-4, atol=1e-6)
    assert np.all(np.abs(cur) < 0.01 * cfg["limits.valve_current_max_a"])


@pytest.mark.parametrize("impl", IMPLS)
def test_activate_bumpless_when_the_load_differs_from_nominal(impl, cfg):
    gamma0 = (0.3, 0.4, -0.2)
    m = plant_at_rest(gamma0)
    m["p_a_pa"] = m["p_a_pa"] * 1.05            # a heavier load than the nominal model's
    c = make(impl, "cc", cfg, gamma0)
    c.activate(m)
    c.step(m)
    d = c.diagnostics()
    np.testing.assert_allclose(d["torque_ref_nm"], d["torque_meas_nm"], rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("name", ["pid"])
def test_pid_activation_is_bumpless(impl, name, cfg):
    m = plant_at_rest((0.1, 0.2, 0.3))
    c = make(impl, name, cfg, (0.1, 0.2, 0.3))
    c.activate(m)
    cur, status = c.step(m)
    assert status == 0
    np.testing.assert_array_equal(cur, 0.0)


# ---------------------------------------------------------------- (b) not active
@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("name", ["cc", "adrc", "pid"])
def test_step_before_activate_is_not_active_and_zero(impl, name, cfg):
    c = make(impl, name, cfg)
    m = plant_at_rest((0.0, 0.0, 0.0))
    assert not c.is_active
    cur, status = c.step(m)
    assert status == CTRL_NOT_ACTIVE
    np.testing.assert_array_equal(cur, 0.0)
    out = np.full(3, 7.0)
    assert c.step_arrays(m["joint_pos_rad"], m["p_a_pa"], m["p_b_pa"], m["strain"], ALL_FRESH, out) == CTRL_NOT_ACTIVE
    np.testing.assert_array_equal(out, 0.0)


@pytest.mark.parametrize("impl", IMPLS)
def test_activate_needs_a_reference(impl, cfg):
    c = IMPLS[impl]("cc", cfg)
    with pytest.raises(RuntimeError, match="set_reference"):
        c.activate(plant_at_rest((0.0, 0.0, 0.0)))


@pytest.mark.parametrize("impl", IMPLS)
def test_activate_refuses_a_nonfinite_measurement(impl, cfg):
    c = make(impl, "cc", cfg)
    m = plant_at_rest((0.0, 0.0, 0.0))
    m["p_b_pa"] = np.array([1e6, math.nan, 1e6])
    with pytest.raises(ValueError, match="non-finite"):
        c.activate(m)
    assert not c.is_active


# ---------------------------------------------------------------- (c) non-finite input
@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("name", ["cc", "adrc", "pid"])
@pytest.mark.parametrize("field,index", [("joint_pos_rad", 1), ("p_a_pa", 0), ("p_b_pa", 2), ("strain", 1)])
def test_nonfinite_measurement_holds_the_last_current(impl, name, field, index, cfg):
    gamma0 = (0.1, 0.2, 0.3)
    m = plant_at_rest(gamma0)
    c = IMPLS[impl](name, cfg)
    table = rest_table(gamma0)
    table[:, :, 0] += 0.05                     # a step: the laws produce non-zero currents
    c.set_reference(table, cfg.substep_s)
    c.activate(m)
    for _ in range(12):
        last, status = c.step(m)
    assert np.any(last != 0.0)
    bad = {k: np.array(v, dtype=float) if k != "fresh_mask" else v for k, v in m.items()}
    for value in (math.nan, math.inf, -math.inf):
        bad[field] = np.array(m[field], dtype=float)
        bad[field][index] = value
        cur, status = c.step(bad)
        assert status == CTRL_NONFINITE_INPUT
        np.testing.assert_array_equal(cur, last)
    # and it recovers on the next good sample
    cur, status = c.step(m)
    assert status & CTRL_NONFINITE_INPUT == 0
    assert np.all(np.isfinite(cur))


# ---------------------------------------------------------------- (d) current limits
finite = st.floats(-1e7, 1e7, allow_nan=False, allow_infinity=False)
angle = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
pressure = st.floats(0.0, 3.5e7, allow_nan=False, allow_infinity=False)
sample = st.tuples(st.tuples(angle, angle, angle), st.tuples(pressure, pressure, pressure),
                   st.tuples(pressure, pressure, pressure), st.tuples(finite, finite),
                   st.integers(0, 7))


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("name", ["cc", "adrc", "pid"])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seq=st.lists(sample, min_size=1, max_size=40), i_max=st.sampled_from([0.001, 0.025, 0.2]),
       offset=st.floats(-2.0, 2.0))
def test_currents_never_exceed_the_limit(impl, name, seq, i_max, offset):
    """Whatever the measurements (arbitrary angles, pressures, strains, fresh masks) and
    the reference, every current is finite and within +-limits.valve_current_max_a, and
    a current at the limit is reported as CTRL_SATURATED."""
    # the valve characteristic (cia: the current of a 100 % setpoint) must hold the limit
    cfg = load_controller_config(overrides={"limits.valve_current_max_a": i_max,
                                            "bus.valve_full_scale_current_a": max(i_max, 0.025)})
    c = IMPLS[impl](name, cfg)
    table = rest_table((0.0, 0.0, 0.0), n=30)
    table[:, :, 0] += offset
    c.set_reference(table, cfg.substep_s)
    pos, pa, pb, strain, _ = seq[0]
    c.activate({"joint_pos_rad": pos, "p_a_pa": pa, "p_b_pa": pb, "strain": strain})
    out = np.zeros(3)
    for pos, pa, pb, strain, fresh in seq:
        status = c.step_arrays(np.array(pos), np.array(pa), np.array(pb), np.array(strain), fresh, out)
        assert np.all(np.isfinite(out))
        assert np.all(np.abs(out) <= i_max)
        if np.any(np.abs(out) == i_max):
            assert status & CTRL_SATURATED


@pytest.mark.parametrize("name", ["cc", "adrc", "pid"])
def test_currents_within_limit_on_the_closed_loop(name):
    from hil.recording import record_closed_loop

    cfg = load_controller_config(overrides={"limits.valve_current_max_a": 0.01})
    rec = record_closed_loop(C.make_controller(name, cfg), cfg, duration_s=0.5, keep_diag=False)
    assert np.all(np.abs(rec["current"]) <= 0.01)
    at_limit = np.any(np.abs(rec["current"]) == 0.01, axis=1)
    assert at_limit.any()                                  # the limit was reached ...
    assert np.all(rec["status"][at_limit] & CTRL_SATURATED)  # ... and reported


# ---------------------------------------------------------------- (e) reset
@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("name", ["cc", "adrc", "pid"])
def test_reset_makes_it_inactive(impl, name, cfg):
    m = plant_at_rest((0.1, 0.2, 0.3))
    c = make(impl, name, cfg, (0.15, 0.2, 0.3))
    c.activate(m)
    for _ in range(5):
        c.step(m)
    c.reset()
    assert not c.is_active
    cur, status = c.step(m)
    assert status == CTRL_NOT_ACTIVE
    np.testing.assert_array_equal(cur, 0.0)
    for v in c.diagnostics().values():
        np.testing.assert_array_equal(v, 0.0)
    # and it can be activated again (the reference is kept)
    c.activate(m)
    assert c.is_active
    cur, status = c.step(m)
    assert status & CTRL_NOT_ACTIVE == 0
    assert c.diagnostics()["t_s"][0] == 0.0


@pytest.mark.parametrize("impl", IMPLS)
def test_reactivation_repeats_the_run(impl, cfg):
    m = plant_at_rest((0.1, 0.2, 0.3))
    c = make(impl, "cc", cfg, (0.15, 0.25, 0.3))
    runs = []
    for _ in range(2):
        c.reset()
        c.activate(m)
        runs.append(np.array([c.step(m)[0] for _ in range(25)]))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("impl", IMPLS)
def test_past_the_reference_end_holds_and_flags(impl, cfg):
    m = plant_at_rest((0.0, 0.0, 0.0))
    c = IMPLS[impl]("cc", cfg)
    c.set_reference(rest_table((0.0, 0.0, 0.0), n=3), cfg.substep_s)   # covers t <= 2 ms
    c.activate(m)
    flags = [c.step(m)[1] & CTRL_NO_REFERENCE for _ in range(5)]
    assert flags == [0, 0, 0, CTRL_NO_REFERENCE, CTRL_NO_REFERENCE]


# ---------------------------------------------------------------- (f) reference validation
@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("table,dt,match", [
    (np.zeros((1, 3, 3)), 0.001, "shape"),
    (np.zeros((10, 3)), 0.001, "shape"),
    (np.zeros((10, 2, 3)), 0.001, "shape"),
    (np.zeros((10, 3, 2)), 0.001, "shape"),
    (np.zeros((10, 3, 3, 1)), 0.001, "shape"),
    (np.zeros((10, 3, 3)), 0.0, "dt"),
    (np.zeros((10, 3, 3)), -0.001, "dt"),
])
def test_set_reference_rejects_bad_tables(impl, table, dt, match, cfg):
    c = IMPLS[impl]("cc", cfg)
    with pytest.raises(ValueError, match=match):
        c.set_reference(table, dt)


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_set_reference_rejects_nonfinite(impl, bad, cfg):
    c = IMPLS[impl]("cc", cfg)
    table = np.zeros((10, 3, 3))
    table[4, 2, 1] = bad
    with pytest.raises(ValueError, match="NaN or Inf"):
        c.set_reference(table, 0.001)
    with pytest.raises(RuntimeError, match="set_reference"):
        c.activate(plant_at_rest((0.0, 0.0, 0.0)))   # nothing was stored
