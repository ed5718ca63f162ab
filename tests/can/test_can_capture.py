"""Interop: a candump .log capture written with python-can's Logger decodes with
`cantools decode can_dbc/hdfra.dbc`."""
from __future__ import annotations

import subprocess
import sys
import time

from hdfra_rt.can.bus import open_bus
from hdfra_rt.can.capture import CaptureWriter, write_capture
from hdfra_rt.can.codec import Codec, ControllerCodec, CommandBuffer
from hdfra_rt.can.dbc import E2E_DBC_PATH as DBC_PATH
from hdfra_rt.can.profile import load_profile
from hdfra_rt.config.controller import load_controller_config

E2E = load_profile("hdfra-e2e")   # these tests pin the E2E contract
DB = E2E.db
BUS = load_controller_config().bus


def cantools_decode(path):
    with open(path) as fh:
        return subprocess.run([sys.executable, "-m", "cantools", "decode", str(DBC_PATH)],
                              stdin=fh, capture_output=True, text=True, check=True).stdout


def test_capture_of_every_cyclic_frame_decodes_with_cantools(tmp_path):
    codec = Codec(E2E)
    sched = E2E.schedule()
    frames = []
    for i, e in enumerate(sched.entries):
        values = {s: 1 if s == "SyncCounter" else 0 for s in codec.signal_names(e.message)}
        frames.append((0.001 * i, codec.frame_id(e.message), codec.encode(e.message, values)))
    path = tmp_path / "capture.log"
    assert write_capture(path, frames) == len(frames)
    out = cantools_decode(path)
    for e in sched.entries:
        assert f"{e.message}(" in out, e.message
    assert "Unknown" not in out


def test_bus_capture_writes_sent_and_received_frames(tmp_path, bus_spec):
    path = tmp_path / "rig.log"
    ctl_codec = ControllerCodec(E2E, bus=BUS)
    ctl = open_bus(bus_spec, rx_ids=ctl_codec.rx_ids, capture=CaptureWriter(path))
    dev = open_bus(bus_spec)
    try:
        st, sp = ctl_codec.encode_frame_py(ctl_codec.tx_frame_index("ValveSetpoints"), CommandBuffer([0.01, 0.02, -0.03]))
        ctl.send_frame(0x210, sp)
        dev.send_frame(0x1C0, Codec(E2E).encode("StrainL3", {"Status": 0, "Strain1": 1e-4, "Strain2": 0}))
        t_end = time.monotonic() + 2
        while not ctl.drain() and time.monotonic() < t_end:
            time.sleep(0.001)
    finally:
        ctl.shutdown()
        dev.shutdown()
    out = cantools_decode(path)
    assert "ValveSetpoints(" in out and "CurrentJ3: -0.03" in out
    assert " T ::" in out and " R ::" in out          # direction: sent and received
    assert "StrainL3(" in out


class _Ring:
    """A CaptureRing stand-in: take() hands over a prepared batch once."""

    def __init__(self, entries):
        self.entries = entries

    def take(self):
        out, self.entries = self.entries, self.entries[:0]
        return out


def _ring_entries(frames):
    import numpy as np

    from hdfra_rt.can.frameio import CAPTURE_DTYPE, DIRECTION_RX, DIRECTION_TX

    e = np.zeros(len(frames), dtype=CAPTURE_DTYPE)
    for i, (t_ns, can_id, data, rx) in enumerate(frames):
        e[i]["t_ns"], e[i]["can_id"], e[i]["len"] = t_ns, can_id, len(data)
        e[i]["direction"] = DIRECTION_RX if rx else DIRECTION_TX
        e[i]["data"][:len(data)] = list(data)
    return e


def test_a_ring_batch_is_written_as_python_can_writes_it_frame_by_frame(tmp_path):
    """The capture thread formats a batch of data frames in one string (it holds the GIL
    meanwhile: a real-time loop waited behind the per-frame Messages); the lines are the
    ones python-can's candump writer makes, timestamps that go back included."""
    from hdfra_rt.can.capture import RingCaptureThread

    frames = [(1_700_000_000_123_456_000, 0x080, b"", False),
              (1_700_000_000_123_500_000, 0x1A1, bytes([1, 2, 3, 4]), True),
              (1_700_000_000_123_400_000, 0x210, bytes(range(8)), False),
              (1_700_000_000_123_000_000, 0x211, bytes([9]), False),            # before the first: held
              (1_700_000_000_124_000_000, 0x80000000 | 0x18FF50E5, b"\xab\xcd", True)]
    paths = {}
    for name, fast in (("fast", True), ("per_frame", False)):
        paths[name] = tmp_path / f"{name}.log"
        thread = RingCaptureThread(_Ring(_ring_entries(frames)), CaptureWriter(paths[name], "vcan0"))
        if fast:
            assert thread.flush() == 5
        else:
            thread._flush_messages(thread.ring.take())
        thread.writer.close()
    assert paths["fast"].read_text() == paths["per_frame"].read_text()
    assert paths["fast"].read_text().count("\n") == 5


def test_remote_and_error_frames_in_a_batch_take_the_per_frame_path(tmp_path):
    from hdfra_rt.can.capture import CAN_ERR_FLAG, RingCaptureThread

    frames = [(1_000_000_000, 0x1A1, bytes([1]), True), (1_000_100_000, CAN_ERR_FLAG | 0x088, bytes(8), True)]
    path = tmp_path / "err.log"
    thread = RingCaptureThread(_Ring(_ring_entries(frames)), CaptureWriter(path, "vcan0"))
    assert thread.flush() == 2
    thread.writer.close()
    lines = path.read_text().splitlines()
    assert lines[0].endswith("1A1#01 R") and "20000080#" in lines[1]
