"""The compiled codec agrees bit for bit with cantools on every message, round-trips,
reproduces the golden frames, and applies the E2E trailer."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from signal_ranges import raw_range
from hdfra_rt.can import e2e
from hdfra_rt.can.codec import Codec, CodecError, RX_OK, RX_OUT_OF_RANGE, RX_UNKNOWN_ID
from hdfra_rt.can.profile import load_profile

CRC_SIGNAL, COUNTER_SIGNAL = "CRC", "AliveCounter"

E2E = load_profile("hdfra-e2e")   # these tests pin the E2E contract
DB = E2E.db
MESSAGES = sorted(DB.messages, key=lambda m: m.frame_id)
GOLDEN = json.loads((Path(__file__).parent / "golden_frames.json").read_text())
E2E_NAMES = (CRC_SIGNAL, COUNTER_SIGNAL)
HSET = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def data_signals(m):
    return [s for s in m.signals if s.name not in E2E_NAMES]


def on_grid(m):
    """Strategy: physical values exactly on the raw grid within the DBC range."""
    return st.fixed_dictionaries({
        s.name: st.integers(*raw_range(s)).map(lambda r, s=s: r * s.scale + s.offset)
        for s in data_signals(m)})


def in_range(m):
    """Strategy: any float within [min, max] (exercises the rounding rule)."""
    return st.fixed_dictionaries({
        s.name: st.floats(s.minimum, s.maximum, allow_nan=False) for s in data_signals(m)})


def cantools_frame(m, values, data):
    """cantools' encoding of the same physical values, with the E2E values we sent."""
    full = dict(values)
    if m.signals and any(s.name == CRC_SIGNAL for s in m.signals):
        full[COUNTER_SIGNAL] = data[1] & 0x0F
        full[CRC_SIGNAL] = data[m.get_signal_by_name(CRC_SIGNAL).start // 8]
    return m.encode(full, scaling=True, strict=True)


@pytest.mark.parametrize("m", MESSAGES, ids=lambda m: m.name)
@HSET
@given(data=st.data())
def test_encode_equals_cantools_and_round_trips(m, data):
    codec_tx, codec_rx = Codec(E2E), Codec(E2E)
    values = data.draw(on_grid(m))
    counter = data.draw(st.integers(0, 15))
    info = codec_tx.info(m.name)
    frame = codec_tx.encode(m.name, values, counter=counter if info.e2e else None)
    assert len(frame) == m.length
    assert frame == cantools_frame(m, values, frame)
    dec = codec_rx.decode(m.frame_id, frame)
    assert dec.status == RX_OK, dec.reason
    ref = m.decode(frame, decode_choices=False)
    for name, v in dec.values.items():
        assert v == ref[name], name                       # bit for bit, as doubles
        assert v == values[name], name                    # round trip on the grid
    if info.e2e:
        assert dec.counter == counter == ref[COUNTER_SIGNAL]
        crc_byte = m.get_signal_by_name(CRC_SIGNAL).start // 8
        assert frame[crc_byte] == e2e.e2e_crc(m.frame_id, frame, crc_byte)


@pytest.mark.parametrize("m", MESSAGES, ids=lambda m: m.name)
@HSET
@given(data=st.data())
def test_rounding_of_off_grid_values_equals_cantools(m, data):
    values = data.draw(in_range(m))
    codec = Codec(E2E)
    frame = codec.encode(m.name, values, counter=3 if codec.info(m.name).e2e else None)
    assert frame == cantools_frame(m, values, frame)
    dec = Codec(E2E).decode(m.frame_id, frame)
    assert dec.status == RX_OK
    for s in data_signals(m):
        assert abs(dec.values[s.name] - values[s.name]) <= abs(s.scale) / 2 * (1 + 1e-9)


@pytest.mark.parametrize("g", GOLDEN, ids=lambda g: g["name"])
def test_golden_frames(g):
    m = DB.get_message_by_name(g["name"])
    codec = Codec(E2E)
    frame = codec.encode(g["name"], g["values"], counter=g["counter"])
    assert frame.hex().upper() == g["hex"]
    # cantools agrees on the same bytes, and the CRC matches the reference E2E module
    assert m.encode({**m.decode(frame, decode_choices=False)}, strict=True) == frame
    if g["counter"] is not None:
        crc_byte = m.get_signal_by_name(CRC_SIGNAL).start // 8
        assert frame[crc_byte] == e2e.e2e_crc(g["id"], frame, crc_byte)
    dec = Codec(E2E).decode(g["id"], bytes.fromhex(g["hex"]))
    assert dec.status == RX_OK and dec.values == pytest.approx(g["values"], rel=0, abs=0)


def test_golden_values_by_hand():
    """A few frames decoded by hand from the DBC layout (little endian, CANopen)."""
    codec = Codec(E2E)
    sp = codec.encode("ValveSetpoints", {"CurrentJ1": 0.075, "CurrentJ2": -0.06, "CurrentJ3": 0.0},
                      counter=5)
    assert sp[1] == 0x05 and sp[2:4] == (7500).to_bytes(2, "little")
    assert sp[4:6] == (-6000).to_bytes(2, "little", signed=True) and sp[6:8] == b"\0\0"
    enc = codec.encode("EncoderJ1", {"Status": 0, "Position": 3 * 2 * math.pi}, counter=0)
    assert enc[2:6] == (3 * 2 ** 20).to_bytes(4, "little")      # counts
    assert codec.encode("Sync", [1]) == b"\x01"


def test_alive_counter_advances_per_transmission_and_wraps():
    codec = Codec(E2E, node="PressureJ2")
    counters = [codec.encode("PressureJ2", {"Status": 0, "PressureA": 1e6, "PressureB": 2e6})[1] & 0xF
                for _ in range(18)]
    assert counters == [i % 16 for i in range(18)]


def test_explicit_counter_does_not_move_the_endpoint_counter():
    codec = Codec(E2E)
    codec.encode("StrainL3", {"Status": 0, "Strain1": 0, "Strain2": 0}, counter=9)
    assert codec.next_counter("StrainL3") == 0


def test_encode_rejects_out_of_range_and_nan_without_sending():
    codec = Codec(E2E)
    for bad in (0.1000001 + 1e-5, -0.2, math.nan, math.inf):
        with pytest.raises(CodecError) as exc:
            codec.encode("ValveSetpoints", {"CurrentJ1": bad, "CurrentJ2": 0, "CurrentJ3": 0})
        assert exc.value.reason == "out_of_range"
    assert codec.next_counter("ValveSetpoints") == 0     # nothing was sent
    # the edges themselves are valid
    codec.encode("ValveSetpoints", {"CurrentJ1": 0.1, "CurrentJ2": -0.1, "CurrentJ3": 0})


def test_encode_into_is_non_raising():
    import numpy as np

    codec = Codec(E2E)
    out = np.zeros(8, dtype=np.uint8)
    k = codec.index("ValveSetpoints")
    assert codec.encode_into(k, np.array([0.5, 0.0, 0.0]), out) == RX_OUT_OF_RANGE
    assert codec.encode_into(k, np.array([0.01, 0.0, 0.0]), out) == RX_OK
    assert codec.encode_into(999, np.array([0.0]), out) == RX_UNKNOWN_ID


def test_endpoint_only_sends_its_own_frames():
    dev = Codec(E2E, node="EncoderJ1")
    assert set(dev.tx_names) == {"EncoderJ1", "HeartbeatEncoderJ1", "EmcyEncoderJ1", "SdoTxEncoderJ1"}
    assert "Sync" in dev.rx_names and "ValveSetpoints" not in dev.rx_names
    with pytest.raises(CodecError):
        dev.encode("EncoderJ2", {"Status": 0, "Position": 0.0})


def test_unsupported_dbc_fails_at_construction(tmp_path):
    bad = tmp_path / "bad.dbc"
    text = (Path(__file__).parents[2] / "can_dbc" / "hdfra.dbc").read_text()
    # a CRC that is not a whole byte is rejected when the codec is built, not at run time
    text = text.replace(" SG_ CRC : 0|8@1+ (1,0) [0|255] \"\" Controller\n SG_ AliveCounter : 8|4@1+ (1,0) [0|15] \"\" Controller\n SG_ Status : 12|4@1+ (1,0) [0|2]",
                        " SG_ CRC : 0|7@1+ (1,0) [0|127] \"\" Controller\n SG_ AliveCounter : 8|4@1+ (1,0) [0|15] \"\" Controller\n SG_ Status : 12|4@1+ (1,0) [0|2]", 1)
    bad.write_text(text)
    with pytest.raises(ValueError, match="CRC"):
        Codec(str(bad), e2e=E2E.e2e)


def test_big_endian_signals_are_supported_like_cantools():
    """The layouts are generic: a Motorola signal matches cantools too."""
    import cantools
    from cantools.database.can import Message, Signal

    sigs = [Signal("A", start=7, length=12, byte_order="big_endian", is_signed=True,
                   conversion=cantools.database.conversion.LinearConversion(0.5, -3.0, False),
                   minimum=-1000, maximum=1000),
            Signal("B", start=19, length=20, byte_order="big_endian", minimum=0, maximum=2 ** 20 - 1),
            Signal("C", start=40, length=24, byte_order="little_endian", is_signed=True,
                   minimum=-(2 ** 23), maximum=2 ** 23 - 1)]
    msg = Message(0x123, "Mixed", 8, sigs, senders=["X"])
    db = cantools.database.can.Database(messages=[msg], nodes=[cantools.database.can.Node("X")])
    codec = Codec(db)
    for vals in ({"A": -2.5, "B": 123456, "C": -77}, {"A": 400.0, "B": 1, "C": 2 ** 23 - 1}):
        frame = codec.encode("Mixed", vals)
        assert frame == msg.encode(vals)
        assert codec.decode(0x123, frame).values == msg.decode(frame, decode_choices=False)
