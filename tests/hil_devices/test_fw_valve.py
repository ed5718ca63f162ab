"""Valve amplifier (CiA 408 style): one test per state-machine transition, the current
loop, the setpoint watchdog and its fault reaction, and the adapter to the DBC frames."""
from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.valve import CONTROL_WORDS, STATES, ValveAmplifier, ValveConfig, ValveNode

DT = 1e-3


def amp_in(state: str, cfg: ValveConfig | None = None, t: float = 0.0) -> ValveAmplifier:
    """An amplifier brought to ``state`` by the regular path."""
    a = ValveAmplifier(cfg or ValveConfig())
    a.tick(t)                       # NOT_READY -> INIT
    a.tick(t)                       # INIT -> DISABLED
    if state in ("HOLD", "DEVICE_MODE_ACTIVE", "FAULT_HOLD"):
        a.control_word("HOLD", t)
    if state in ("DEVICE_MODE_ACTIVE", "FAULT_HOLD"):
        a.control_word("DEVICE_MODE_ACTIVE", t)
    if state == "FAULT_HOLD":
        a = _watchdog_trip(a, t)
    if state == "FAULT_DISABLED":
        a.estop(True, t)
        a.estop(False, t)
    assert a.state == state
    a.transitions.clear()
    a.emcy_out.clear()
    return a


def _watchdog_trip(a: ValveAmplifier, t: float) -> ValveAmplifier:
    cfg = ValveConfig(watchdog_reaction="FAULT_HOLD")
    a.cfg = cfg
    a.sync(t + cfg.setpoint_watchdog_s)
    return a


def last(a: ValveAmplifier):
    assert a.transitions, "no transition happened"
    tr = a.transitions[-1]
    return tr.old, tr.new


# ----------------------------------------------------------------------------- transitions

def test_not_ready_to_init_on_power_on():
    a = ValveAmplifier()
    assert a.state == "NOT_READY"
    a.tick(0.0)
    assert last(a) == ("NOT_READY", "INIT")


def test_init_to_disabled_after_self_test_time():
    a = ValveAmplifier(ValveConfig(init_time_s=0.005))
    a.tick(0.0)
    a.tick(0.004)
    assert a.state == "INIT"
    a.tick(0.005)
    assert last(a) == ("INIT", "DISABLED")


def test_init_to_fault_disabled_when_a_fault_is_present():
    a = ValveAmplifier(ValveConfig(init_time_s=0.005))
    a.tick(0.0)
    a.estop(True, 0.001)
    assert a.state == "INIT"
    a.tick(0.005)
    assert last(a) == ("INIT", "FAULT_DISABLED")


def test_control_words_are_ignored_before_disabled():
    a = ValveAmplifier()
    a.control_word("DEVICE_MODE_ACTIVE", 0.0)
    assert a.state == "NOT_READY"
    a.tick(0.0)
    a.control_word("DEVICE_MODE_ACTIVE", 0.0)
    assert a.state == "INIT"


def test_disabled_to_hold_on_cw_hold():
    a = amp_in("DISABLED")
    a.control_word("HOLD", 0.0)
    assert last(a) == ("DISABLED", "HOLD")


def test_disabled_to_active_through_hold_on_cw_active():
    a = amp_in("DISABLED")
    a.control_word("DEVICE_MODE_ACTIVE", 0.0)
    assert [(t.old, t.new) for t in a.transitions] == [("DISABLED", "HOLD"), ("HOLD", "DEVICE_MODE_ACTIVE")]


def test_hold_to_active_on_cw_active():
    a = amp_in("HOLD")
    a.control_word("DEVICE_MODE_ACTIVE", 0.0)
    assert last(a) == ("HOLD", "DEVICE_MODE_ACTIVE")


@pytest.mark.parametrize("cw", ["DISABLED", "OFF"])
def test_hold_to_disabled(cw):
    a = amp_in("HOLD")
    a.control_word(cw, 0.0)
    assert last(a) == ("HOLD", "DISABLED")


def test_active_to_hold_on_cw_hold():
    a = amp_in("DEVICE_MODE_ACTIVE")
    a.control_word("HOLD", 0.0)
    assert last(a) == ("DEVICE_MODE_ACTIVE", "HOLD")


@pytest.mark.parametrize("cw", ["DISABLED", "OFF"])
def test_active_to_disabled(cw):
    a = amp_in("DEVICE_MODE_ACTIVE")
    a.control_word(cw, 0.0)
    assert last(a) == ("DEVICE_MODE_ACTIVE", "DISABLED")


@pytest.mark.parametrize("state", ["HOLD", "DEVICE_MODE_ACTIVE"])
def test_lost_enable_disables(state):
    a = amp_in(state)
    a.lost_enable(0.0)
    assert last(a) == (state, "DISABLED")
    assert a.emcy_out == []


def test_active_to_fault_disabled_on_watchdog():
    a = amp_in("DEVICE_MODE_ACTIVE")
    a.sync(0.020)
    assert last(a) == ("DEVICE_MODE_ACTIVE", "FAULT_DISABLED")
    assert [e.code for e in a.emcy_out] == ["RPDO_TIMEOUT"]


def test_active_to_fault_hold_on_watchdog_when_configured():
    a = amp_in("DEVICE_MODE_ACTIVE", ValveConfig(watchdog_reaction="FAULT_HOLD", hold_current_a=0.002))
    a.sync(0.020)
    assert last(a) == ("DEVICE_MODE_ACTIVE", "FAULT_HOLD")
    assert a.command_a == 0.002


@pytest.mark.parametrize("state", ["DISABLED", "HOLD", "DEVICE_MODE_ACTIVE", "FAULT_HOLD"])
def test_estop_to_fault_disabled(state):
    a = amp_in(state)
    a.estop(True, 0.0, reason=1)
    assert last(a) == (state, "FAULT_DISABLED")
    assert [(e.code, e.mfr_code) for e in a.emcy_out] == [("ESTOP_RECEIVED", 1)]


@pytest.mark.parametrize("state", ["DISABLED", "HOLD", "DEVICE_MODE_ACTIVE"])
def test_heartbeat_loss_to_fault(state):
    a = amp_in(state)
    a.heartbeat_lost(0.0)
    assert last(a) == (state, "FAULT_DISABLED")
    assert [e.code for e in a.emcy_out] == ["HEARTBEAT_TIMEOUT"]


def test_device_fault_to_fault_disabled():
    a = amp_in("DEVICE_MODE_ACTIVE")
    a.device_fault("OUTPUT_CURRENT_HIGH", 0.0, "CURRENT")
    assert last(a) == ("DEVICE_MODE_ACTIVE", "FAULT_DISABLED")
    assert [(e.code, e.register) for e in a.emcy_out] == [("OUTPUT_CURRENT_HIGH", "CURRENT")]


@pytest.mark.parametrize("cw", ["DISABLED", "OFF"])
def test_fault_hold_to_fault_disabled_on_cw(cw):
    a = amp_in("FAULT_HOLD")
    a.control_word(cw, 0.0)
    assert last(a) == ("FAULT_HOLD", "FAULT_DISABLED")


def test_fault_hold_to_fault_disabled_on_a_disabling_fault():
    a = amp_in("FAULT_HOLD")
    a.estop(True, 0.0)
    assert last(a) == ("FAULT_HOLD", "FAULT_DISABLED")


@pytest.mark.parametrize("state", ["FAULT_HOLD", "FAULT_DISABLED"])
def test_reset_fault_to_disabled(state):
    a = amp_in(state)
    a.control_word("RESET_FAULT", 0.0)
    assert last(a) == (state, "DISABLED")
    assert [e.code for e in a.emcy_out] == ["ERROR_RESET"]
    assert not a.causes


def test_reset_fault_refused_while_estop_active():
    a = amp_in("DEVICE_MODE_ACTIVE")
    a.estop(True, 0.0)
    a.control_word("RESET_FAULT", 0.001)
    assert a.state == "FAULT_DISABLED"
    a.estop(False, 0.002)
    a.control_word("RESET_FAULT", 0.003)
    assert a.state == "DISABLED"


def test_reset_fault_refused_while_heartbeat_missing():
    a = amp_in("DEVICE_MODE_ACTIVE")
    a.heartbeat_lost(0.0)
    a.control_word("RESET_FAULT", 0.001)
    assert a.state == "FAULT_DISABLED"
    a.heartbeat_back(0.002)
    a.control_word("RESET_FAULT", 0.003)
    assert a.state == "DISABLED"


def test_fault_states_ignore_enable():
    for state in ("FAULT_HOLD", "FAULT_DISABLED"):
        a = amp_in(state)
        a.control_word("DEVICE_MODE_ACTIVE", 0.0)
        a.control_word("HOLD", 0.0)
        assert a.state in ("FAULT_HOLD", "FAULT_DISABLED")
        assert a.state != "DEVICE_MODE_ACTIVE"


def test_one_emcy_per_fault_not_per_sync():
    a = amp_in("DEVICE_MODE_ACTIVE")
    a.sync(0.020)
    a.sync(0.021)
    a.sync(0.050)
    a.estop(True, 0.06)
    a.estop(True, 0.07)
    assert [e.code for e in a.emcy_out] == ["RPDO_TIMEOUT", "ESTOP_RECEIVED"]


def test_every_state_and_control_word_is_in_the_dbc(db):
    from firmware_model.signals import value_table

    sw = value_table(db, "ValveStatusJ1", "StatusWord")
    cw = value_table(db, "ValveControlWords", "ControlWordJ1")
    assert set(STATES) - {"INIT"} <= set(sw.code_of)
    assert set(CONTROL_WORDS) <= set(cw.code_of)


# ----------------------------------------------------------------------------- output

def test_setpoint_acts_only_when_active():
    for state in ("DISABLED", "HOLD", "FAULT_DISABLED", "FAULT_HOLD"):
        a = amp_in(state)
        a.receive_setpoint(0.02, 0.0)
        a.sync(0.001)
        a.advance(DT)
        assert a.command_a == 0.0 and a.current_a == 0.0, state
    a = amp_in("DEVICE_MODE_ACTIVE")
    a.receive_setpoint(0.02, 0.0)
    assert a.command_a == 0.0                   # not before the next SYNC
    a.sync(0.001)
    assert a.command_a == 0.02


def test_current_loop_is_first_order_with_exact_mean():
    tau = 1e-3
    a = amp_in("DEVICE_MODE_ACTIVE", ValveConfig(current_time_constant_s=tau))
    a.receive_setpoint(0.01, 0.0)
    a.sync(0.0)
    means, ends = [], []
    for k in range(5):
        means.append(a.advance(DT))
        ends.append(a.current_a)
        a.receive_setpoint(0.01, k * DT)
        a.sync((k + 1) * DT)
    t = np.arange(1, 6) * DT
    np.testing.assert_allclose(ends, 0.01 * (1 - np.exp(-t / tau)), rtol=1e-12)
    # mean over each interval = (integral of the exponential) / dt
    t0 = t - DT
    exact = 0.01 * (1 - tau / DT * (np.exp(-t0 / tau) - np.exp(-t / tau)))
    np.testing.assert_allclose(means, exact, rtol=1e-12)


def test_current_limit_clamps():
    a = amp_in("DEVICE_MODE_ACTIVE", ValveConfig(current_limit_a=0.03))
    a.receive_setpoint(0.08, 0.0)
    a.sync(0.001)
    assert a.command_a == 0.03 and a.limited == 1
    a.receive_setpoint(-0.08, 0.001)
    a.sync(0.002)
    assert a.command_a == -0.03


def test_output_stage_off_drops_current_at_once():
    a = amp_in("DEVICE_MODE_ACTIVE")
    for k in range(10):
        a.receive_setpoint(0.02, k * DT)
        a.sync(k * DT)
        a.advance(DT)
    assert a.current_a > 0.019
    a.control_word("DISABLED", 0.01)
    assert a.current_a == 0.0 and a.advance(DT) == 0.0


# ----------------------------------------------------------------------------- watchdog

def test_watchdog_trips_exactly_at_the_configured_time():
    cfg = ValveConfig(setpoint_watchdog_s=0.020)
    a = amp_in("DEVICE_MODE_ACTIVE", cfg)
    k_last = 30
    for k in range(200):
        if k <= k_last:
            a.receive_setpoint(0.01, k * DT)      # received in substep k, latched at SYNC k+1
        a.sync((k + 1) * DT)
        a.advance(DT)
        if a.state != "DEVICE_MODE_ACTIVE":
            break
    t_latched = (k_last + 1) * DT
    assert a.state == "FAULT_DISABLED"
    assert math.isclose((k + 1) * DT - t_latched, cfg.setpoint_watchdog_s, abs_tol=1e-12)
    assert [e.code for e in a.emcy_out] == ["RPDO_TIMEOUT"]
    assert a.emcy_out[0].mfr_data == 20                    # ms without a setpoint
    assert a.current_a == cfg.fail_safe_current_a == 0.0


def test_watchdog_starts_when_enabled():
    a = amp_in("HOLD")
    a.sync(1.0)                                           # HOLD: not monitored
    assert a.state == "HOLD"
    a.control_word("DEVICE_MODE_ACTIVE", 1.0)
    a.sync(1.019)
    assert a.state == "DEVICE_MODE_ACTIVE"
    a.sync(1.020)
    assert a.state == "FAULT_DISABLED"


def test_watchdog_fault_reaction_moves_the_plant_spool_to_fail_safe(plant_params):
    """With the plant: setpoints stop, the amplifier faults within the watchdog time
    (EMCY sent), the current is the fail-safe current at once, and the plant's spool is
    back at its centre (within 2 % of travel) 10 ms later."""
    from hil.plant.model import Plant
    from hil.rig.devices import DeviceSet, PlantTruth

    plant = Plant(plant_params)
    plant.reset()
    ds = DeviceSet(plant_params, profile="hdfra-e2e")
    ds.boot(0.0, start_operational=True)
    truth = PlantTruth()
    cfg = ds.configs.valve
    spool_max = plant_params["hydraulics.spool_max_m"]
    k_stop = 50
    trip_k = None
    spool_at = {}
    for k in range(120):
        t = k * DT
        res = ds.sync(k, truth.read(plant.sim), t)
        emcy = [f for f in res.frames if 0x90 <= f[0] <= 0x92]
        if emcy and trip_k is None:
            trip_k = k
            assert sorted(f[0] for f in emcy) == [0x90, 0x91, 0x92]
            assert ds.valve_states == ("FAULT_DISABLED",) * 3
            assert ds.command_currents.tolist() == [0.0, 0.0, 0.0]
        plant.sim.step(ds.advance(DT), DT)
        spool_at[k + 1] = plant.sim.spool.copy()
        if k < k_stop:
            ds.set_setpoints([0.02, 0.02, -0.02], t)
    assert spool_at[k_stop][0] > 0.5 * spool_max               # the valves were open
    assert trip_k is not None
    assert (trip_k - k_stop) * DT <= cfg.setpoint_watchdog_s + 1e-12
    k_safe = trip_k + 10
    assert np.all(np.abs(spool_at[k_safe]) < 0.02 * spool_max)
    codes = {(n, c) for _t, n, c, _r in ds.emcy_log()}
    assert codes == {(f"ValveJ{j}", "RPDO_TIMEOUT") for j in (1, 2, 3)}


# ----------------------------------------------------------------------------- adapter

@pytest.fixture
def valve(e2e, node_ids):
    node = ValveNode("ValveJ2", e2e, node_ids["ValveJ2"], 1, ValveConfig())
    node.boot(0.0)
    node.tx_hb.clear()
    node.nmt_command("START", 0.0)
    return node


@pytest.fixture
def ctl():
    from hdfra_rt.can.codec import Codec

    return Codec("hdfra-e2e", node="Controller")


def test_adapter_control_word_and_setpoint_frames(valve, ctl):
    cw = valve.control_words
    valve.on_frame(ctl.frame_id("ValveControlWords"),
                   ctl.encode("ValveControlWords", [0, cw.code("DEVICE_MODE_ACTIVE"), 0]), 0.0)
    assert valve.amp.state == "DEVICE_MODE_ACTIVE"
    valve.on_frame(ctl.frame_id("ValveSetpoints"), ctl.encode("ValveSetpoints", [0.05, -0.0123, 0.07]), 0.0)
    valve.sync(0.001)
    assert valve.amp.setpoint_a == pytest.approx(-0.0123, abs=1e-12)     # its own joint (J2)


def test_adapter_rejects_a_bad_crc(valve, ctl):
    cw = valve.control_words
    valve.on_frame(ctl.frame_id("ValveControlWords"),
                   ctl.encode("ValveControlWords", [0, cw.code("DEVICE_MODE_ACTIVE"), 0]), 0.0)
    data = bytearray(ctl.encode("ValveSetpoints", [0.0, 0.02, 0.0]))
    data[0] ^= 0x55
    valve.on_frame(ctl.frame_id("ValveSetpoints"), bytes(data), 0.0)
    valve.sync(0.001)
    assert valve.amp.setpoint_a == 0.0 and valve.rejected_frames == 1


def test_adapter_ignores_pdos_unless_operational(valve, ctl):
    valve.nmt_command("ENTER_PRE_OPERATIONAL", 0.0)
    valve.on_frame(ctl.frame_id("ValveControlWords"), ctl.encode("ValveControlWords", [7, 7, 7]), 0.0)
    assert valve.amp.state == "DISABLED"


def test_adapter_estop_frame_faults_and_sends_emcy(valve, ctl):
    valve.on_frame(ctl.frame_id("ValveControlWords"), ctl.encode("ValveControlWords", [7, 7, 7]), 0.0)
    valve.on_frame(ctl.frame_id("EStop"), ctl.encode("EStop", {"Active": 1, "Reason": 2}), 0.01)
    assert valve.amp.state == "FAULT_DISABLED"
    (fid, data), = valve.tx_emcy
    d = ctl.decode(fid, data)
    assert d.name == "EmcyValveJ2" and d.values["ErrorCode"] == valve.emcy_codes.code("ESTOP_RECEIVED")
    assert d.values["MfrCode"] == 2


def test_adapter_status_frame_reports_state_current_and_spool(valve, ctl):
    valve.on_frame(ctl.frame_id("ValveControlWords"), ctl.encode("ValveControlWords", [7, 7, 7]), 0.0)
    valve.on_frame(ctl.frame_id("ValveSetpoints"), ctl.encode("ValveSetpoints", [0, 0.01, 0]), 0.0)
    valve.sync(0.001)
    valve.amp.advance(0.01)
    vals = valve.status_values(0.001)                      # spool at half its 2 mm travel
    d = ctl.decode(*valve.frame(vals))
    assert d.status == 0
    assert d.values["StatusWord"] == valve.status_words.code("DEVICE_MODE_ACTIVE")
    assert d.values["ActualCurrent"] == vals[1] == pytest.approx(valve.amp.current_a, abs=5e-6)
    assert d.values["SpoolPosition"] == vals[2] == pytest.approx(0.5, abs=1 / 32768)


def test_init_reports_not_ready_status_word(e2e, node_ids):
    node = ValveNode("ValveJ1", e2e, node_ids["ValveJ1"], 0, ValveConfig(init_time_s=0.01))
    node.boot(0.0)
    assert node.amp.state == "INIT"
    assert node.status_code() == node.status_words.code("NOT_READY")
