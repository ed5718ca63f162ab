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
