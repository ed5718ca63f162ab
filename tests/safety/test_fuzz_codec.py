"""Fuzzing the codec and the supervisor's frame input: random identifiers and bytes never
raise on the receive path (only RX_* statuses); the encoder raises only the documented
CodecError (out_of_range) for values it cannot carry."""
import math

import can
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hdfra_rt.can.codec import (REASONS, Codec, CodecError, CommandBuffer, ControllerCodec,
                                MeasurementBuffer)
from hdfra_rt.safety.supervisor import Supervisor

from .synth import db, profile, BUS

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
GENERIC = Codec(profile())
CTRL = ControllerCodec(profile(), bus=BUS)
SUP = Supervisor(codec=ControllerCodec(profile(), bus=BUS))
IDS = [m.frame_id for m in db().messages]
ids = st.one_of(st.sampled_from(IDS), st.integers(-5, 5000), st.integers(-2**63, 2**63 - 1))
payloads = st.binary(max_size=12)
statuses = set(range(len(REASONS)))


@FUZZ
@given(fid=ids, data=payloads)
def test_generic_decode_never_raises(fid, data):
    d = GENERIC.decode(fid, data)
    assert d.status in statuses
    assert (d.values is None) == (d.status != 0)
    out = np.zeros(12)
    assert GENERIC.decode_values(fid, data, out) in statuses


@FUZZ
@given(fid=ids, data=payloads, as_bytearray=st.booleans())
def test_controller_decode_never_raises(fid, data, as_bytearray):
    m = MeasurementBuffer()
    assert CTRL.decode_to(m, fid, bytearray(data) if as_bytearray else data) in statuses
    for v in m.as_dict()["joint_pos_rad"] + m.as_dict()["p_a_pa"]:
        assert math.isfinite(v)


@FUZZ
@given(fid=st.integers(0, 0x1FFFFFFF), data=payloads, ext=st.booleans(), err=st.booleans(),
       rtr=st.booleans())
def test_controller_decode_message_never_raises(fid, data, ext, err, rtr):
    if not ext:
        fid &= 0x7FF
    msg = can.Message(arbitration_id=fid, data=data[:8], is_extended_id=ext, is_error_frame=err,
                      is_remote_frame=rtr and not err)
    assert CTRL.decode_message_to(MeasurementBuffer(), msg) in statuses


@FUZZ
@given(fid=ids, data=payloads, t=st.floats(0, 1e6))
def test_supervisor_frame_input_never_raises(fid, data, t):
    r = SUP.on_frame_py(fid, data, t)
    assert r in (True, False)


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**40, 2**40))


@FUZZ
@given(name=st.sampled_from([m.name for m in db().messages]), data=st.data())
def test_encode_only_codec_error(name, data):
    n = len(GENERIC.signal_names(name))
    values = data.draw(st.lists(finite_or_not, min_size=n, max_size=n))
    counter = data.draw(st.one_of(st.none(), st.integers(0, 255)))
    try:
        out = GENERIC.encode(name, values, counter=counter)
    except CodecError as exc:
        assert exc.reason == "out_of_range"
        return
    assert len(out) == GENERIC.info(name).dlc
    d = Codec(profile()).decode(GENERIC.frame_id(name), out)
    assert d.status == 0 or d.reason == "counter_jump"


@FUZZ
@given(index=st.integers(-3, 80), values=st.lists(finite_or_not, max_size=14), size=st.integers(0, 10))
def test_encode_into_never_raises(index, values, size):
    v = np.array([float(x) for x in values], dtype=float)
    out = np.zeros(size, dtype=np.uint8)
    assert GENERIC.encode_into(index, v, out) in statuses


@FUZZ
@given(currents=st.lists(finite_or_not, min_size=3, max_size=3),
       words=st.lists(st.integers(0, 65535), min_size=3, max_size=3))
def test_controller_encode_paths_return_status(currents, words):
    cmd = CommandBuffer([float(c) for c in currents], words)
    for status, out in (CTRL.encode_frame_py(0, cmd), CTRL.encode_frame_py(1, cmd)):
        assert status in statuses and (out is None) == (status != 0)
