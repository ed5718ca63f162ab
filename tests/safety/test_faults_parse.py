"""Fault specifications: the grammar, good and bad specs (one-line UserError), against
the hdfra-e2e profile (E2E faults) and the cia profile (no CRC, no counter, no E-stop frame)."""
import pytest

from hdfra_rt.errors import UserError
from hil.rig.faults import KINDS, parse_fault, parse_faults

E2E = "hdfra-e2e"


@pytest.mark.parametrize("spec, kind, onset, duration, prob, target", [
    ("drop:0.05", "drop", 0.0, None, 0.05, None),
    ("drop:EncoderJ2@2.0s+0.5s", "drop", 2.0, 0.5, 1.0, "EncoderJ2"),
    ("drop:0x1A1@2s+500ms", "drop", 2.0, 0.5, 1.0, "EncoderJ2"),
    ("drop:EncoderJ2@2s,p=0.3", "drop", 2.0, None, 0.3, "EncoderJ2"),
    ("delay:5ms@2s", "delay", 2.0, None, None, None),
    ("duplicate:0.1", "duplicate", 0.0, None, 0.1, None),
    ("reorder:0.05", "reorder", 0.0, None, 0.05, None),
    ("crc:PressureJ1@2s", "crc", 2.0, None, 1.0, "PressureJ1"),
    ("stuck-counter:EncoderJ3@2s", "stuck-counter", 2.0, None, None, "EncoderJ3"),
    ("encoder-timeout:J2@2.0s", "timeout", 2.0, None, None, "EncoderJ2"),
    ("pressure-timeout:J3@1s", "timeout", 1.0, None, None, "PressureJ3"),
    ("strain-timeout@1s", "timeout", 1.0, None, None, "StrainL3"),
    ("timeout:ValveStatusJ1@3", "timeout", 3.0, None, None, "ValveStatusJ1"),
    ("sensor-stuck:pressure-J1@2s", "sensor-stuck", 2.0, None, None, "pressure-J1"),
    ("sensor-nan:encoder-J1@2s", "sensor-nan", 2.0, None, None, "encoder-J1"),
    ("sensor-range:pressure-J2@2s", "sensor-range", 2.0, None, None, "pressure-J2"),
    ("sensor-range:strain@2s,value=4e-3", "sensor-range", 2.0, None, None, "strain"),
    ("node-silence:ValveJ1@2s", "node-silence", 2.0, None, None, "ValveJ1"),
    ("amp-fault:J3@2s", "amp-fault", 2.0, None, None, "ValveJ3"),
    ("estop@2s", "estop", 2.0, None, None, None),
    ("estop@2s+1s,reason=SAFETY_LIMIT", "estop", 2.0, 1.0, None, None),
    ("bus-error@2s+0.1s", "bus-error", 2.0, 0.1, 0.0, None),
    ("bus-error@2s+100ms,rate=3,p=0.5", "bus-error", 2.0, 0.1, 0.5, None),
    ("kill-plant@2s", "kill-plant", 2.0, None, None, None),
    ("kill-controller@2s", "kill-controller", 2.0, None, None, None),
])
def test_good_specs(spec, kind, onset, duration, prob, target):
    f = parse_fault(spec, E2E)
    assert (f.kind, f.onset_s, f.duration_s, f.probability, f.target) == pytest.approx(
        (kind, onset, duration, prob, target)) if prob else (kind, onset, duration, prob, target) == \
        (f.kind, f.onset_s, f.duration_s, f.probability, f.target)
    assert f.spec == spec


def test_node_silence_covers_every_frame_of_the_node():
    f = parse_fault("node-silence:EncoderJ1@1s", E2E)
    assert set(f.frame_ids) == {0x0A0, 0x1A0, 0x5A0, 0x720}       # EMCY, TPDO1, SDO answers, heartbeat


@pytest.mark.parametrize("spec, words", [
    ("", "empty"),
    ("explode:0.1", "unknown fault kind"),
    ("drop", "needs a probability or a target"),
    ("drop:1.5", "outside 0..1"),
    ("drop:-0.1", "outside 0..1"),
    ("drop:NoSuchMsg@2s", "no DBC message"),
    ("drop:ValveSetpoints@2s", "sent by the controller"),
    ("drop:0x7FF", "no DBC message"),
    ("drop:0.1@soon", "not a time"),
    ("drop:0.1@2s+0s", "duration must be > 0"),
    ("drop:0.1,q=1", "unknown parameter 'q'"),
    ("drop:0.1,p", "not KEY=VALUE"),
    ("delay@2s", "needs a duration"),
    ("delay:fast@2s", "not a time"),
    ("crc:EmcyValveJ1@2s", "no E2E CRC"),
    ("stuck-counter:EmcyValveJ1@2s", "no alive counter"),
    ("encoder-timeout:J4@2s", "not a joint"),
    ("node-silence:Controller@2s", "not a device node"),
    ("sensor-stuck:valve-J1@2s", "not a sensor"),
    ("sensor-range:pressure-J1@2s,value=nan", "finite"),
    ("amp-fault:J1@2s,code=NOPE", "not an EMCY error code"),
    ("estop", "needs an onset"),
    ("estop:now@2s", "takes no argument"),
    ("estop@2s,reason=NONE", "EStopReason"),
    ("kill-plant", "needs an onset"),
    ("bus-error@2s,rate=0", "rate must be"),
])
def test_bad_specs_one_line_naming_the_spec(spec, words):
    with pytest.raises(UserError) as ei:
        parse_fault(spec, E2E)
    msg = str(ei.value)
    assert "\n" not in msg and words in msg
    assert repr(spec.strip() if spec else spec) in msg or spec == ""


@pytest.mark.parametrize("spec, words", [
    ("crc:0.01", "has no E2E CRC"),
    ("crc:PressureJ1@2s", "has no E2E CRC"),
    ("stuck-counter:EncoderJ3@2s", "no alive counter"),
    ("estop@2s,reason=OPERATOR", "no E-stop frame"),
    ("drop:ValveCommandJ2@2s", "sent by the controller"),
])
def test_e2e_faults_are_refused_on_the_cia_profile(spec, words):
    with pytest.raises(UserError) as ei:
        parse_fault(spec, "cia")
    assert "\n" not in str(ei.value) and words in str(ei.value)


def test_cia_faults_target_the_standard_frames():
    assert parse_fault("drop:EncoderJ2@2s", "cia").frame_ids == (0x1A1,)
    assert parse_fault("estop@2s", "cia").kind == "estop"
    assert set(parse_fault("node-silence:ValveJ1@1s", "cia").frame_ids) == {0x090, 0x190, 0x590, 0x710}


def test_parse_faults_list_and_kinds():
    fs = parse_faults(["drop:0.05", "estop@1s"])
    assert [f.kind for f in fs] == ["drop", "estop"]
    assert parse_faults(None) == []
    assert len(KINDS) >= 16
