"""E2E protection: CRC-8 SAE J1850 over data ID + payload, 4-bit alive counter."""
from __future__ import annotations

from hypothesis import given, strategies as st

from hdfra_rt.can import e2e
from hdfra_rt.can.codec import crc8


def test_crc8_sae_j1850_check_value():
    # CRC-8/SAE-J1850 catalogue check value (poly 0x1D, init 0xFF, xorout 0xFF)
    assert e2e.crc8_j1850(b"123456789") == 0x4B
    assert crc8(b"123456789") == 0x4B


def test_crc8_known_vectors():
    # AUTOSAR SWS CRC library, Crc_CalculateCRC8 (SAE J1850) examples
    assert e2e.crc8_j1850(bytes([0x00, 0x00, 0x00, 0x00])) == 0x59
    assert e2e.crc8_j1850(bytes([0xF2, 0x01, 0x83])) == 0x37
    assert e2e.crc8_j1850(bytes([0x0F, 0xAA, 0x00, 0x55])) == 0x79
    assert e2e.crc8_j1850(bytes([0xFF, 0xFF, 0xFF, 0xFF])) == 0x74


@given(st.binary(min_size=0, max_size=8), st.integers(0, 0x7FF), st.integers(-1, 7))
def test_compiled_crc_equals_reference(data, frame_id, skip):
    ref_body = bytes(b for i, b in enumerate(data) if i != skip)
    ref = e2e.crc8_j1850(bytes((frame_id & 0xFF, frame_id >> 8)) + ref_body)
    assert crc8(data, frame_id=frame_id, skip=skip) == ref
    if 0 <= skip < len(data):
        assert e2e.e2e_crc(frame_id, data, skip) == ref


def test_data_id_is_part_of_the_crc():
    payload = bytes([0, 5, 1, 2, 3, 4])
    assert e2e.e2e_crc(0x1B0, payload, 0) != e2e.e2e_crc(0x1B1, payload, 0)


def test_counter_check_rules():
    c = e2e.CounterCheck(bits=4, max_delta=2)
    assert c.check(14) == "ok"             # first frame: accepted
    assert c.check(14) == "repeated_counter"
    assert c.check(15) == "ok"
    assert c.check(1) == "ok"              # wrap 15 -> 1: one lost frame, tolerated
    assert c.check(5) == "counter_jump"
    assert c.check(6) == "ok"              # resynchronised
