"""Every bad frame is rejected with a counted reason and never raises; random bytes on
every id never crash the decoder (fuzz)."""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

from hdfra_rt.can.codec import (REASONS, RX_BAD_CRC, RX_COUNTER_JUMP, RX_OK, RX_OUT_OF_RANGE,
                                RX_REPEATED_COUNTER, RX_UNKNOWN_ID, RX_WRONG_DLC, Codec,
                                ControllerCodec, MeasurementBuffer)
from hdfra_rt.can.profile import load_profile
from hdfra_rt.config.controller import load_controller_config

CRC_SIGNAL = "CRC"
from hdfra_rt.can.e2e import protect

E2E = load_profile("hdfra-e2e")   # these tests pin the E2E contract
DB = E2E.db
BUS = load_controller_config().bus
PRESSURE = {"Status": 0, "PressureA": 5e6, "PressureB": 7e6}


@pytest.fixture
def dev():
    return Codec(E2E, node="PressureJ1")


@pytest.fixture
def ctl():
    return ControllerCodec(E2E, bus=BUS)


def frame(dev, counter=None, **over):
    return dev.encode("PressureJ1", {**PRESSURE, **over}, counter=counter)


def only(ctl, reason, n=1):
    """The counters show exactly ``n`` rejections, all for ``reason``."""
    counts = ctl.counters
    assert counts[reason] == n, counts
    assert ctl.rejected == n, counts


def test_reason_names_are_the_contract():
    assert REASONS == ("ok", "unknown_id", "wrong_dlc", "bad_crc", "repeated_counter",
                       "counter_jump", "out_of_range")


def test_wrong_dlc_rejected_and_measurement_untouched(dev, ctl):
    buf = MeasurementBuffer()
    good = frame(dev)
    for data in (good[:-1], good + b"\x00", b""):
        assert ctl.decode_to(buf, 0x1B0, data) == RX_WRONG_DLC
    only(ctl, "wrong_dlc", 3)
    assert buf.as_dict()["p_a_pa"][0] == 0.0 and buf.fresh_mask == 0
    assert ctl.counters_by_message()["PressureJ1"]["wrong_dlc"] == 3


def test_unknown_id_rejected(ctl):
    buf = MeasurementBuffer()
    assert ctl.decode_to(buf, 0x555, bytes(8)) == RX_UNKNOWN_ID           # not in the DBC
    assert ctl.decode_to(buf, 0x210, bytes(8)) == RX_UNKNOWN_ID           # in the DBC, not consumed
    assert ctl.decode(0x7FFF, bytes(2)).reason == "unknown_id"            # beyond 11 bits
    only(ctl, "unknown_id", 3)


def test_bad_crc_rejected(dev, ctl):
    good = bytearray(frame(dev))
    for i in range(len(good)):
        bad = bytearray(good)
        bad[i] ^= 0x10                       # any single flipped bit, CRC byte included
        assert ctl.decode(0x1B0, bytes(bad)).status == RX_BAD_CRC
    only(ctl, "bad_crc", len(good))


def test_frame_of_another_id_fails_the_crc(ctl):
    """Same payload replayed under another id: the data ID makes the CRC differ."""
    p2 = Codec(E2E).encode("PressureJ2", PRESSURE, counter=1)
    assert ctl.decode(0x1B0, p2).status == RX_BAD_CRC


def test_repeated_counter_rejected(dev, ctl):
    f = frame(dev, counter=4)
    assert ctl.decode(0x1B0, f).status == RX_OK
    assert ctl.decode(0x1B0, f).status == RX_REPEATED_COUNTER
    assert ctl.decode(0x1B0, frame(dev, counter=5)).status == RX_OK      # sequence goes on
    only(ctl, "repeated_counter")


def test_counter_jump_rejected_then_resynchronised(dev, ctl):
    assert ctl.decode(0x1B0, frame(dev, counter=0)).status == RX_OK
    assert ctl.decode(0x1B0, frame(dev, counter=2)).status == RX_OK       # one lost frame: tolerated
    assert ctl.decode(0x1B0, frame(dev, counter=9)).status == RX_COUNTER_JUMP
    assert ctl.decode(0x1B0, frame(dev, counter=10)).status == RX_OK      # resynchronised
    only(ctl, "counter_jump")


def test_counter_state_is_per_receiver_and_per_message(dev):
    a, b = ControllerCodec(E2E, bus=BUS), ControllerCodec(E2E, bus=BUS)
    f = frame(dev, counter=3)
    assert a.decode(0x1B0, f).status == RX_OK
    assert b.decode(0x1B0, f).status == RX_OK          # b has its own state
    p2 = Codec(E2E).encode("PressureJ2", PRESSURE, counter=3)
    assert a.decode(0x1B1, p2).status == RX_OK         # another id, its own counter


def test_strict_max_delta(dev):
    ctl = ControllerCodec(E2E, max_delta_counter=1)
    assert ctl.decode(0x1B0, frame(dev, counter=0)).status == RX_OK
    assert ctl.decode(0x1B0, frame(dev, counter=2)).status == RX_COUNTER_JUMP


def test_out_of_range_value_rejected(ctl):
    # raw 64001 * 500 Pa = 32.0005 MPa > DBC max 32 MPa; CRC and counter are valid
    raw = bytearray(6)
    raw[1] = 0x00
    raw[2:4] = (64001).to_bytes(2, "little")
    raw[4:6] = (1000).to_bytes(2, "little")
    bad = protect(0x1B0, bytes(raw))
    buf = MeasurementBuffer()
    assert ctl.decode_to(buf, 0x1B0, bad) == RX_OUT_OF_RANGE
    # a status nibble outside its value table is out of range too
    raw[1] = 0x71
    raw[2:4] = (1000).to_bytes(2, "little")
    assert ctl.decode_to(buf, 0x1B0, protect(0x1B0, bytes(raw))) == RX_OUT_OF_RANGE
    only(ctl, "out_of_range", 2)
    assert buf.fresh_mask == 0 and buf.as_dict()["p_a_pa"] == [0.0, 0.0, 0.0]


def test_encoder_position_beyond_four_turns_rejected(ctl):
    raw = bytearray(6)
    raw[2:6] = (4 * 2 ** 20 + 1).to_bytes(4, "little", signed=True)
    assert ctl.decode(0x1A0, protect(0x1A0, bytes(raw))).reason == "out_of_range"


def test_rejections_never_raise_and_are_all_counted(dev, ctl):
    buf = MeasurementBuffer()
    frames = [(0x1B0, frame(dev)), (0x1B0, frame(dev)[:3]), (0x123, b"\x01"),
              (0x1B0, b"\xFF" * 6), (0x1B0, bytes(6))]
    statuses = [ctl.decode_to(buf, fid, d) for fid, d in frames]
    assert statuses[0] == RX_OK and all(s != RX_OK for s in statuses[1:])
    c = ctl.counters
    assert c["ok"] == 1 and sum(c.values()) == len(frames)


# ---------------------------------------------------------------------------- fuzz

IDS = sorted(m.frame_id for m in DB.messages)


@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.sampled_from(IDS), st.integers(0, 0x7FF), st.integers(-5, 1 << 30)),
       st.binary(min_size=0, max_size=12))
def test_fuzz_random_bytes_never_crash_the_decoder(frame_id, data):
    gen = Codec(E2E)
    ctl = ControllerCodec(E2E, bus=BUS)
    buf = MeasurementBuffer()
    d = gen.decode(frame_id, data)
    assert d.status in range(len(REASONS))
    s = ctl.decode_to(buf, frame_id, data)
    assert s in range(len(REASONS))
    if not 0 <= frame_id <= 0x7FF:
        assert d.status == s == RX_UNKNOWN_ID
    if d.status == RX_OK:
        # an accepted frame is a valid encoding: re-encoding its values reproduces every
        # signal bit but the CRC's (the CRC also covers the unused bits, which the sender
        # may set and the encoder writes as 0), and the re-encoded frame is accepted too
        info = gen.info(frame_id)
        again = gen.encode(info.name, d.values, counter=d.counter)
        m = DB.get_message_by_frame_id(frame_id)
        used = 0
        for sig in m.signals:
            if sig.name != CRC_SIGNAL:
                used |= ((1 << sig.length) - 1) << sig.start
        mask = used.to_bytes(8, "little")[: len(data)]
        assert bytes(a & b for a, b in zip(again, mask)) == bytes(a & b for a, b in zip(data, mask))
        d2 = Codec(E2E).decode(frame_id, again)        # a fresh receiver: the counter is new
        assert d2.status == RX_OK and d2.values == d.values
        for v in d.values.values():
            assert math.isfinite(v)


@pytest.mark.parametrize("fid", IDS)
def test_fuzz_every_id_with_every_length(fid):
    import random

    rng = random.Random(fid)
    ctl = ControllerCodec(E2E, bus=BUS)
    buf = MeasurementBuffer()
    for n in range(0, 10):
        for _ in range(200):
            data = bytes(rng.getrandbits(8) for _ in range(n))
            assert ctl.decode_to(buf, fid, data) in range(len(REASONS))
    assert sum(ctl.counters.values()) == 2000
    for v in buf.as_dict()["p_a_pa"] + buf.as_dict()["strain"] + buf.as_dict()["joint_pos_rad"]:
        assert math.isfinite(v)
