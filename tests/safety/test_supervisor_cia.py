"""The supervisor on the cia profile: no E-stop frame, no E2E; the safe state reaches the
valves through their control words (each valve's RPDO1) and NMT. (An external E-stop in cia is an E-stop relay master's
NMT STOP: the nodes' heartbeats leave OPERATIONAL; tests/hil covers it end to end.)"""
from __future__ import annotations

from hdfra_rt.can.codec import CommandBuffer, ControllerCodec
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.safety.supervisor import Supervisor

BUS = load_controller_config().bus
CIA = BUS.profile()
CW = {str(v): int(k) for k, v in CIA.db.get_message_by_name("ValveCommandJ1")
      .get_signal_by_name("ControlWord").choices.items()}


def test_monitors_the_profiles_process_data():
    sup = Supervisor(profile=CIA)
    assert sup.params()["inputs"] == ["EncoderJ1", "EncoderJ2", "EncoderJ3", "PressureJ1", "PressureJ2",
                                      "PressureJ3", "StrainL3", "ValveStatusJ1", "ValveStatusJ2", "ValveStatusJ3"]
    assert sup.params()["period_substeps"][0] == 10 and sup.params()["period_substeps"][7] == 20


def test_safe_state_through_control_words_and_nmt():
    sup = Supervisor(profile=CIA)
    sup.trip("test", 1.0)
    assert sup.estop_reason() is None                       # there is no E-stop frame to send
    frames = sup.safe_frames()
    assert frames == [("ValveCommandJ1", (CW["DISABLED"], 0)), ("ValveCommandJ2", (CW["DISABLED"], 0)),
                      ("ValveCommandJ3", (CW["DISABLED"], 0)), ("Nmt", (2, 0))]
    cc = ControllerCodec(CIA, bus=BUS)
    for name, values in frames:                             # every one encodes in the profile
        assert len(cc.encode(name, values)) == CIA.db.get_message_by_name(name).length
    cmd = CommandBuffer((0.01, 0.02, 0.0), (7, 7, 7))
    sup.safe_command_py(cmd)
    assert cmd.control_word == [CW["DISABLED"]] * 3 and cmd.valve_current_a == [0.0, 0.0, 0.0]


def test_rearm_frames_restart_and_reset_the_valves():
    sup = Supervisor(profile=CIA)
    sup.trip("test", 1.0)
    assert sup.rearm_frames() == [("Nmt", (1, 0))] + [(f"ValveCommandJ{j}", (CW["RESET_FAULT"], 0)) for j in (1, 2, 3)]


def test_no_estop_frame_is_consumed():
    sup = Supervisor(profile=CIA)
    assert sup.on_frame_py(0x101, b"\x00\x11\x01", 0.0) is False
