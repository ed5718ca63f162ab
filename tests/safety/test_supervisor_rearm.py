"""Safe state, re-arm rules and the event log."""
import math
from pathlib import Path

import pytest

from hdfra_rt.can.codec import CommandBuffer, ControllerCodec, MeasurementBuffer
from hdfra_rt.safety.supervisor import (CAUSE_EXTERNAL, SAFETY_ARMED, SAFETY_INACTIVE, SAFETY_TRIPPED,
                                        Supervisor)

from .synth import Traffic, db, profile, BUS


def _value(msg, sig, name):
    return {str(v): int(k) for k, v in db().get_message_by_name(msg).get_signal_by_name(sig).choices.items()}[name]


def test_safe_command_zero_current_and_disabled():
    tr = Traffic()
    tr.silence(["PressureJ2"], 1.0)
    tr.run(1.1, stop_on_trip=True)
    cmd = CommandBuffer((0.01, -0.02, 0.03), (7, 7, 7))
    tr.sup.safe_command_py(cmd)
    assert cmd.valve_current_a == [0.0, 0.0, 0.0]
    assert cmd.control_word == [_value("ValveControlWords", "ControlWordJ1", "DISABLED")] * 3
    # check_py applies the safe command itself once tripped
    assert tr.cmd.valve_current_a == [0.0, 0.0, 0.0]


def test_safe_frames_order_and_encodable():
    tr = Traffic()
    tr.silence(["EncoderJ2"], 1.0)
    tr.run(1.1, stop_on_trip=True)
    frames = tr.sup.safe_frames()
    assert [n for n, _ in frames] == ["EStop", "ValveControlWords", "ValveSetpoints", "Nmt"]
    assert frames[0][1] == (1, _value("EStop", "Reason", "WATCHDOG"))
    assert frames[3][1] == (_value("Nmt", "Command", "STOP"), 0)
    cc = ControllerCodec(profile(), bus=BUS)
    for name, values in frames + tr.sup.rearm_frames():
        assert len(cc.encode(name, values)) == cc.info(name).dlc


def test_rearm_refused_while_cause_persists_then_succeeds():
    tr = Traffic()
    tr.silence(["EncoderJ1"], 1.0, 1.5)
    tr.run(1.2)
    assert tr.sup.state == SAFETY_TRIPPED
    ok, why = tr.sup.rearm(tr.t)
    assert not ok and "timeout" in why
    tr.run(1.6)                                    # data back
    ok, why = tr.sup.rearm(tr.t)
    assert ok, why
    assert tr.sup.state == SAFETY_ARMED
    tr.run(2.5)
    assert tr.sup.state == SAFETY_ARMED
    kinds = [e["kind"] for e in tr.sup.events()]
    assert kinds.count("trip") == 1 and "refused" in kinds and "rearm" in kinds


def test_rearm_only_from_tripped_and_arm_only_from_inactive():
    tr = Traffic()
    tr.run(0.3)
    assert tr.sup.rearm(tr.t) == (False, ["state is armed"])
    assert tr.sup.arm(tr.t)[0] is False


def test_event_causes_hold_rearm_briefly():
    tr = Traffic()
    tr.at(1.0, lambda s: s["emcy"].append(("ValveJ1", 0x2310)), end=1.0005)
    tr.run(1.05)
    assert not tr.sup.rearm(tr.t)[0]
    tr.run(1.2)
    assert tr.sup.rearm(tr.t)[0]


def test_further_causes_logged_once_each_while_tripped():
    tr = Traffic()
    tr.silence(["PressureJ1", "EncoderJ1"], 1.0)
    tr.run(1.5)
    ev = tr.sup.events()
    trips = [e for e in ev if e["kind"] == "trip"]
    causes = [e for e in ev if e["kind"] == "cause"]
    assert len(trips) == 1 and trips[0]["target"] == "PressureJ1"
    # the EncoderJ1 timeout is the same cause (not logged again); the heartbeat loss that
    # follows is a new cause, logged once (for the first node only)
    assert [(e["cause"], e["target"]) for e in causes] == [("heartbeat", "EncoderJ1")]
    assert tr.sup.trips == 1


def test_event_format():
    tr = Traffic()
    tr.silence(["StrainL3"], 1.0)
    tr.run(1.1)
    e = [x for x in tr.sup.events() if x["kind"] == "trip"][0]
    assert set(e) == {"t_s", "kind", "cause", "target", "code", "value", "limit", "text"}
    assert e["t_s"] == pytest.approx(1.015, abs=0.0011)
    assert "StrainL3" in e["text"] and "ms" in e["text"]
    res = tr.sup.results()
    assert res["tripped"] is True and res["first"]["cause"] == "timeout"
    assert res["events"][-1] == tr.sup.events()[-1]
    import json
    json.dumps(res)


def test_manual_trip():
    tr = Traffic()
    tr.run(0.5)
    tr.sup.trip("operator button")
    f = tr.sup.first_cause()
    assert f["cause"] == "external" and f["target"] == "operator button"
    assert tr.sup.estop_reason() == _value("EStop", "Reason", "OPERATOR")


def test_event_ring_overflow_counts_drops():
    sup = Supervisor(profile=profile())
    m = MeasurementBuffer()
    for i in range(600):                   # alternate lossy on/off events cheaply: not needed;
        sup.trip("x", i * 0.001)           # INACTIVE: no events
    assert sup.events() == []
    sup.check_py(0.0, 0, m)
    for i in range(300):
        sup.on_emcy_py("ValveJ1", 0x1000)
        sup.check_py(0.001 * (i + 1), i + 1, m)
    assert sup.events_dropped == 0
    sup.set_inputs(rx_errors=0)
    for i in range(300):
        sup.set_inputs(rx_errors=i + 1)
        sup.check_py(1.0 + 1.0 * i, 1000 + i, m)   # far apart: one warning each
    assert len(sup.events()) == 256
    assert sup.events_dropped == 300 - 256


def test_no_codec_python_inputs():
    sup = Supervisor(profile=profile())
    with pytest.raises(KeyError):
        sup.on_heartbeat_py("Nope", 5)
    sup2 = Supervisor(codec=ControllerCodec(profile(), bus=BUS))
    with pytest.raises(RuntimeError):
        sup2.on_emcy_py("ValveJ1", 1)


def test_check_bench_measures_and_leaves_the_supervisor_reset():
    """The cost itself is a figure of `hdfra-rt bench` (core.safety_check_ns, ~0.3 us
    measured), not a timed assertion."""
    sup = Supervisor(profile=profile())
    ns = sup.bench(2000)
    assert 0 < ns < float("inf")
    assert sup.state_name == "inactive" and sup.trips == 0
