"""The controller's fast path: frames straight into Measurement, Command into frames."""
from __future__ import annotations

import math

import pytest

from hdfra_rt.can.codec import (FRESH_BITS, RX_OK, RX_OUT_OF_RANGE, Codec, CommandBuffer,
                                ControllerCodec, MeasurementBuffer)
from hdfra_rt.can.profile import load_profile
from hdfra_rt.config.controller import load_controller_config

E2E = load_profile("hdfra-e2e")   # these tests pin the E2E contract
DB = E2E.db
BUS = load_controller_config().bus
J = ("J1", "J2", "J3")


@pytest.fixture
def ctl():
    return ControllerCodec(E2E, bus=BUS)


@pytest.fixture
def devices():
    return {n.name: Codec(E2E, node=n.name) for n in DB.nodes if n.name != "Controller"}


def test_sensor_frames_land_in_their_measurement_fields(ctl, devices):
    buf = MeasurementBuffer()
    for i, j in enumerate(J):
        assert ctl.decode_to(buf, 0x1B0 + i, devices[f"Pressure{j}"].encode(
            f"Pressure{j}", {"Status": 0, "PressureA": 1e6 * (i + 1), "PressureB": 2e6 * (i + 1)})) == RX_OK
        assert ctl.decode_to(buf, 0x1A0 + i, devices[f"Encoder{j}"].encode(
            f"Encoder{j}", {"Status": 0, "Position": 2 * math.pi * (i - 1)})) == RX_OK
        assert ctl.decode_to(buf, 0x190 + i, devices[f"Valve{j}"].encode(
            f"ValveStatus{j}", {"StatusWord": 0x0F, "ActualCurrent": 0.01 * i, "SpoolPosition": -0.5})) == RX_OK
    assert ctl.decode_to(buf, 0x1C0, devices["StrainL3"].encode(
        "StrainL3", {"Status": 0, "Strain1": 1.5e-4, "Strain2": -2e-4})) == RX_OK
    m = buf.as_dict()
    assert m["p_a_pa"] == [1e6, 2e6, 3e6] and m["p_b_pa"] == [2e6, 4e6, 6e6]
    assert m["joint_pos_rad"] == [-2 * math.pi, 0.0, 2 * math.pi]
    assert m["valve_status"] == [0x0F] * 3
    assert m["valve_current_a"] == pytest.approx([0.0, 0.01, 0.02], abs=0.5e-5) and m["spool_pos_frac"] == [-0.5] * 3
    assert m["strain"] == pytest.approx([1.5e-4, -2e-4], abs=0.5e-7)   # 1e-7 per bit
    assert all(math.isnan(v) for v in m["joint_vel_rad_s"])      # not on the bus
    for bit in ("encoders", "pressures", "strains", "valve_status"):
        assert m["fresh_mask"] & FRESH_BITS[bit]


def test_group_fresh_bit_needs_every_frame_of_the_group(ctl, devices):
    buf = MeasurementBuffer()
    for i, j in enumerate(J[:2]):
        ctl.decode_to(buf, 0x1B0 + i, devices[f"Pressure{j}"].encode(
            f"Pressure{j}", {"Status": 0, "PressureA": 1e6, "PressureB": 1e6}))
    assert buf.fresh_mask & FRESH_BITS["pres_j1"] and buf.fresh_mask & FRESH_BITS["pres_j2"]
    assert not buf.fresh_mask & FRESH_BITS["pressures"]
    ctl.decode_to(buf, 0x1B2, devices["PressureJ3"].encode(
        "PressureJ3", {"Status": 0, "PressureA": 1e6, "PressureB": 1e6}))
    assert buf.fresh_mask & FRESH_BITS["pressures"]
    buf.clear_fresh()                    # the loop clears at substep start
    assert buf.fresh_mask == 0


def test_sensor_status_and_node_health(ctl, devices):
    buf = MeasurementBuffer()
    ctl.decode_to(buf, 0x1A1, devices["EncoderJ2"].encode("EncoderJ2", {"Status": 2, "Position": 0.0}))
    ctl.decode_to(buf, 0x721, devices["EncoderJ2"].encode("HeartbeatEncoderJ2", {"NmtState": 5}))
    ctl.decode_to(buf, 0x0B1, devices["PressureJ2"].encode(
        "EmcyPressureJ2", {"ErrorCode": 0x7300, "ErrorRegister": 0x81, "MfrCode": 1, "MfrData": 7}))
    h = ctl.node_health()
    assert h["encoder_status"] == [0, 2, 0]
    assert h["nodes"]["EncoderJ2"]["nmt_state"] == 5 and h["nodes"]["EncoderJ2"]["heartbeats"] == 1
    assert h["nodes"]["PressureJ2"]["emcy_code"] == 0x7300 and h["nodes"]["PressureJ2"]["emcy_count"] == 1
    assert h["nodes"]["ValveJ1"]["nmt_state"] is None


def test_encode_command_equals_cantools_and_device_decodes_it(ctl):
    cmd = CommandBuffer([0.0123, -0.1, 0.1], [7, 7, 3])
    st, frame = ctl.encode_frame_py(ctl.tx_frame_index("ValveSetpoints"), cmd)
    assert st == RX_OK
    m = DB.get_message_by_name("ValveSetpoints")
    ref = m.decode(frame, decode_choices=False)
    assert (ref["CurrentJ1"], ref["CurrentJ2"], ref["CurrentJ3"]) == (0.0123, -0.1, 0.1)
    valve = Codec(E2E, node="ValveJ2")
    d = valve.decode(0x210, frame)
    assert d.status == RX_OK and d.values["CurrentJ2"] == -0.1
    st, cw = ctl.encode_frame_py(ctl.tx_frame_index("ValveControlWords"), cmd)
    assert valve.decode(0x310, cw).values == {"ControlWordJ1": 7, "ControlWordJ2": 7, "ControlWordJ3": 3}


def test_command_counters_advance_per_frame(ctl):
    cmd = CommandBuffer()
    frames = [ctl.encode_frame_py(ctl.tx_frame_index("ValveSetpoints"), cmd)[1] for _ in range(3)]
    assert [f[1] & 0xF for f in frames] == [0, 1, 2]


def test_saturation_is_the_loops_job_the_codec_refuses(ctl):
    cmd = CommandBuffer([0.2, 0.0, 0.0])
    assert ctl.encode_frame_py(ctl.tx_frame_index("ValveSetpoints"), cmd) == (RX_OUT_OF_RANGE, None)
    cmd.set([math.nan, 0.0, 0.0])
    assert ctl.encode_frame_py(ctl.tx_frame_index("ValveSetpoints"), cmd) == (RX_OUT_OF_RANGE, None)


def test_sync_heartbeat_estop_frames(ctl):
    dev = Codec(E2E, node="ValveJ1")
    st, sync = ctl.encode_sync_py(17)
    assert sync == b"\x11" and dev.decode(0x080, sync).values == {"SyncCounter": 17}
    assert ctl.encode_sync_py(0)[0] == RX_OUT_OF_RANGE          # CiA 301 counter is 1..240
    st, hb = ctl.encode_heartbeat_py(5)
    assert dev.decode(0x701, hb).values == {"NmtState": 5}
    st, es = ctl.encode_estop_py(1, 3)
    assert dev.decode(0x101, es).values == {"Active": 1, "Reason": 3}


def test_decode_message_to_from_python_can_message(ctl, devices):
    import can

    buf = MeasurementBuffer()
    data = devices["StrainL3"].encode("StrainL3", {"Status": 0, "Strain1": 1e-3, "Strain2": 0})
    assert ctl.decode_message_to(buf, can.Message(arbitration_id=0x1C0, data=bytearray(data),
                                                  is_extended_id=False)) == RX_OK
    assert buf.as_dict()["strain"][0] == 1e-3
    err = can.Message(arbitration_id=0x1C0, is_error_frame=True, data=data)
    assert ctl.decode_message_to(buf, err) != RX_OK


def test_controller_consumes_exactly_the_frames_addressed_to_it(ctl):
    expected = {m.frame_id for m in DB.messages if "Controller" in m.receivers}
    assert set(ctl.rx_ids) == expected
    assert 0x1B0 in expected and 0x210 not in expected
