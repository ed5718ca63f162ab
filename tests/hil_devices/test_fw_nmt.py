"""Common CANopen behaviour (CiA 301): one test per NMT transition, boot-up, heartbeat
production and consumption, and what each NMT state allows."""
from __future__ import annotations

import pytest

from firmware_model.canopen import HeartbeatConsumer, HeartbeatProducer, Nmt
from firmware_model.encoder import EncoderNode
from firmware_model.valve import ValveConfig, ValveNode


@pytest.fixture
def ctl():
    from hdfra_rt.can.codec import Codec

    return Codec("hdfra-e2e", node="Controller")


@pytest.fixture
def enc(e2e, node_ids):
    return EncoderNode("EncoderJ3", e2e, node_ids["EncoderJ3"], 2)


def nmt_frame(ctl, command: str, node: int = 0):
    from firmware_model.signals import value_table

    code = value_table(ctl.db, "Nmt", "Command").code(command)
    return ctl.frame_id("Nmt"), ctl.encode("Nmt", {"Command": code, "NodeId": node})


def hb_states(node, ctl):
    out = []
    for fid, data in node.tx_hb:
        d = ctl.decode(fid, data)
        assert d.status == 0, d.reason
        out.append(node.nmt_states.name(int(d.values["NmtState"])))
    node.tx_hb.clear()
    return out


def booted(node, ctl, state="PRE_OPERATIONAL"):
    node.boot(0.0)
    hb_states(node, ctl)
    if state == "OPERATIONAL":
        node.on_frame(*nmt_frame(ctl, "START"), 0.0)
    elif state == "STOPPED":
        node.on_frame(*nmt_frame(ctl, "STOP"), 0.0)
    assert node.nmt.state == state
    node.nmt.transitions.clear()
    return node


def last(node):
    tr = node.nmt.transitions[-1]
    return tr.old, tr.new


# ----------------------------------------------------------------------------- transitions

def test_power_on_sends_boot_up_then_pre_operational(enc, ctl):
    assert enc.nmt.state == "BOOT_UP"
    enc.boot(0.0)
    assert hb_states(enc, ctl) == ["BOOT_UP"]
    assert (enc.nmt.transitions[-1].old, enc.nmt.transitions[-1].new) == ("BOOT_UP", "PRE_OPERATIONAL")


def test_pre_operational_to_operational_on_start(enc, ctl):
    booted(enc, ctl).on_frame(*nmt_frame(ctl, "START"), 0.0)
    assert last(enc) == ("PRE_OPERATIONAL", "OPERATIONAL")


def test_operational_to_pre_operational(enc, ctl):
    booted(enc, ctl, "OPERATIONAL").on_frame(*nmt_frame(ctl, "ENTER_PRE_OPERATIONAL"), 0.0)
    assert last(enc) == ("OPERATIONAL", "PRE_OPERATIONAL")


def test_operational_to_stopped(enc, ctl):
    booted(enc, ctl, "OPERATIONAL").on_frame(*nmt_frame(ctl, "STOP"), 0.0)
    assert last(enc) == ("OPERATIONAL", "STOPPED")


def test_pre_operational_to_stopped(enc, ctl):
    booted(enc, ctl).on_frame(*nmt_frame(ctl, "STOP"), 0.0)
    assert last(enc) == ("PRE_OPERATIONAL", "STOPPED")


def test_stopped_to_operational(enc, ctl):
    booted(enc, ctl, "STOPPED").on_frame(*nmt_frame(ctl, "START"), 0.0)
    assert last(enc) == ("STOPPED", "OPERATIONAL")


def test_stopped_to_pre_operational(enc, ctl):
    booted(enc, ctl, "STOPPED").on_frame(*nmt_frame(ctl, "ENTER_PRE_OPERATIONAL"), 0.0)
    assert last(enc) == ("STOPPED", "PRE_OPERATIONAL")


@pytest.mark.parametrize("state", ["PRE_OPERATIONAL", "OPERATIONAL", "STOPPED"])
def test_reset_node_reboots_and_resets_the_application(e2e, node_ids, ctl, state):
    v = ValveNode("ValveJ1", e2e, node_ids["ValveJ1"], 0)
    booted(v, ctl, state)
    v.amp.estop(True, 0.0)
    v.tx_emcy.clear()
    v.on_frame(*nmt_frame(ctl, "RESET_NODE"), 0.5)
    assert [(t.old, t.new) for t in v.nmt.transitions] == [(state, "BOOT_UP"), ("BOOT_UP", "PRE_OPERATIONAL")]
    assert hb_states(v, ctl) == ["BOOT_UP"]
    assert v.amp.state == "DISABLED" and not v.amp.causes          # application reset


@pytest.mark.parametrize("state", ["PRE_OPERATIONAL", "OPERATIONAL", "STOPPED"])
def test_reset_communication_reboots_and_keeps_the_application(e2e, node_ids, ctl, state):
    v = ValveNode("ValveJ1", e2e, node_ids["ValveJ1"], 0)
    booted(v, ctl, state)
    v.amp.estop(True, 0.0)
    v.on_frame(*nmt_frame(ctl, "RESET_COMMUNICATION"), 0.5)
    assert [(t.old, t.new) for t in v.nmt.transitions] == [(state, "BOOT_UP"), ("BOOT_UP", "PRE_OPERATIONAL")]
    assert hb_states(v, ctl) == ["BOOT_UP"]
    assert v.amp.state == "FAULT_DISABLED"                           # application kept


def test_reset_communication_forgets_received_counters(e2e, node_ids, ctl):
    v = ValveNode("ValveJ1", e2e, node_ids["ValveJ1"], 0)
    booted(v, ctl, "OPERATIONAL")
    fid = ctl.frame_id("ValveSetpoints")
    first = ctl.encode("ValveSetpoints", [0.001, 0, 0], counter=3)
    v.on_frame(fid, first, 0.0)
    v.on_frame(*nmt_frame(ctl, "RESET_COMMUNICATION"), 0.0)
    v.on_frame(*nmt_frame(ctl, "START"), 0.0)
    v.on_frame(fid, first, 0.0)                       # same counter again: accepted after the reset
    assert v.rejected_frames == 0


def test_nmt_to_another_node_is_ignored(enc, ctl, node_ids):
    booted(enc, ctl).on_frame(*nmt_frame(ctl, "START", node_ids["EncoderJ1"]), 0.0)
    assert enc.nmt.state == "PRE_OPERATIONAL"
    enc.on_frame(*nmt_frame(ctl, "START", node_ids["EncoderJ3"]), 0.0)
    assert enc.nmt.state == "OPERATIONAL"


def test_commands_without_a_transition_change_nothing():
    n = Nmt()
    n.boot()
    n.command("ENTER_PRE_OPERATIONAL")
    assert n.state == "PRE_OPERATIONAL" and len(n.transitions) == 1
    n.command("START")
    n.command("START")
    assert n.state == "OPERATIONAL" and len(n.transitions) == 2


# ----------------------------------------------------------------------------- heartbeats

def test_heartbeat_every_period_with_the_current_state(enc, ctl):
    booted(enc, ctl)
    seen = []
    for k in range(1, 401):
        t = k * 1e-3
        if k == 150:
            enc.on_frame(*nmt_frame(ctl, "START"), t)
        if k == 250:
            enc.on_frame(*nmt_frame(ctl, "STOP"), t)
        enc.timers(t)
        for s in hb_states(enc, ctl):
            seen.append((k, s))
    assert seen == [(100, "PRE_OPERATIONAL"), (200, "OPERATIONAL"), (300, "STOPPED"), (400, "STOPPED")]


def test_heartbeat_producer_does_not_drift_or_burst():
    p = HeartbeatProducer(0.1)
    p.start(0.0)
    beats = [k for k in range(1, 1001) if p.due(k * 1e-3)]
    assert beats == list(range(100, 1001, 100))
    p.due(5.0)                           # after a stall: one beat, then one period later
    assert not p.due(5.05) and p.due(5.1)


def test_heartbeat_consumer_arms_on_first_beat_and_expires_once():
    c = HeartbeatConsumer(0.3)
    assert not c.check(10.0)             # never heard: not armed
    c.feed(10.0)
    assert not c.check(10.29)
    assert c.check(10.3)
    assert not c.check(10.5)
    assert c.feed(10.6) is True          # recovered


def test_consumer_timeout_sends_emcy_goes_pre_operational_and_faults_the_valve(e2e, node_ids, ctl):
    v = ValveNode("ValveJ3", e2e, node_ids["ValveJ3"], 2, ValveConfig(heartbeat_consumer_timeout_s=0.3))
    booted(v, ctl, "OPERATIONAL")
    v.on_frame(ctl.frame_id("ValveControlWords"), ctl.encode("ValveControlWords", [7, 7, 7]), 0.0)
    v.on_frame(ctl.frame_id("HeartbeatController"), ctl.encode("HeartbeatController", {"NmtState": 5}), 0.0)
    v.timers(0.299)
    assert v.nmt.state == "OPERATIONAL" and not v.tx_emcy
    v.timers(0.3)
    assert v.nmt.state == "PRE_OPERATIONAL"
    assert v.amp.state == "FAULT_DISABLED"
    codes = [ctl.decode(f, d).values["ErrorCode"] for f, d in v.tx_emcy]
    assert v.emcy_codes.code("HEARTBEAT_TIMEOUT") in codes


# ----------------------------------------------------------------------------- allowed services

def test_pdos_only_in_operational(plant_params):
    from hil.rig.devices import DeviceSet, PlantTruth

    ds = DeviceSet(plant_params, profile="hdfra-e2e")
    ds.boot(0.0)
    truth = PlantTruth()
    assert ds.sync(0, truth, 0.0).fresh == ()                 # PRE_OPERATIONAL
    ds.nmt("START")
    assert ds.sync(2, truth, 0.002).fresh == ("PressureJ1", "PressureJ2", "PressureJ3")
    ds.nmt("STOP", ds.node("PressureJ2").node_id)
    assert ds.sync(4, truth, 0.004).fresh == ("PressureJ1", "PressureJ3")


def test_emcy_not_sent_when_stopped(enc, ctl):
    booted(enc, ctl, "STOPPED")
    enc.enc.set_alarm(True)
    enc.sample(0.0, 0.0)
    assert enc.tx_emcy == [] and enc.emcy_log[-1].code == "SENSOR"
    booted(enc, ctl, "PRE_OPERATIONAL")
    enc.enc.set_alarm(True)
    enc.sample(0.0, 0.001)
    assert len(enc.tx_emcy) == 1


def test_leaving_operational_disables_an_enabled_valve(e2e, node_ids, ctl):
    v = ValveNode("ValveJ1", e2e, node_ids["ValveJ1"], 0)
    booted(v, ctl, "OPERATIONAL")
    v.on_frame(ctl.frame_id("ValveControlWords"), ctl.encode("ValveControlWords", [7, 7, 7]), 0.0)
    assert v.amp.state == "DEVICE_MODE_ACTIVE"
    v.on_frame(*nmt_frame(ctl, "ENTER_PRE_OPERATIONAL"), 0.01)
    assert v.amp.state == "DISABLED" and v.amp.current_a == 0.0
