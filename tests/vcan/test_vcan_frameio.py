"""The raw frame path on the kernel's SocketCAN (inside ``python -m hil.vm``).

The back-to-back frame I/O tests of tests/can/test_frameio.py (every test that takes
the ``endpoints`` fixture) are collected again here with ``bus_spec`` =
``socketcan:vcan0``: RawFrameIO on python-can's SocketcanBus fd. Plus what only a kernel
interface has: kernel filters, ENOBUFS from a full device queue (a tbf qdisc on vcan1
that holds two frames), and that the loop runs on through it.
"""
from __future__ import annotations

import importlib.util
import inspect
import os
import shutil
import subprocess
from pathlib import Path

import can
import pytest

pytest.importorskip("hdfra_rt.can.frameio", reason="compiled frame I/O not built")
from hdfra_rt.can.bus import open_bus  # noqa: E402
from hdfra_rt.can.frameio import PythonCanFrameIO, RawFrameIO  # noqa: E402
from hil.vm.guest import BUS2_ENV, iface_of  # noqa: E402

SOURCE = Path(__file__).resolve().parents[1] / "can" / "test_frameio.py"


def _reuse() -> list[str]:
    spec = importlib.util.spec_from_file_location("hdfra_vcan_reuse_frameio", SOURCE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    g = globals()
    g["endpoints"] = mod.endpoints
    g["receive"] = mod.receive
    taken = []
    for name, fn in vars(mod).items():
        if name.startswith("test_") and callable(fn) and "endpoints" in inspect.signature(fn).parameters:
            g[name] = fn
            taken.append(name)
    return taken


REUSED = _reuse()


def test_reused_frameio_tests_are_collected():
    assert {"test_frame_from_another_socket_arrives_with_id_dlc_and_data",
            "test_error_frames_are_counted_and_classified_like_the_bus_adapter",
            "test_recv_batch_stops_at_max_frames_and_keeps_the_rest"} <= set(REUSED), REUSED


def test_raw_path_reads_the_socketcan_fd_with_its_kernel_filters(vcan_spec):
    ctl = open_bus(vcan_spec, rx_ids=[0x1B0])
    dev = can.Bus(interface="socketcan", channel=iface_of(vcan_spec))
    try:
        io = RawFrameIO(ctl)
        assert type(ctl.bus).__name__ == "SocketcanBus" and io.fd == ctl.bus.socket.fileno()
        dev.send(can.Message(arbitration_id=0x1B5, data=b"\x01", is_extended_id=False))
        dev.send(can.Message(arbitration_id=0x1B0, data=b"\x02\x03", is_extended_id=False))
        assert receive(io, 1) == [(0x1B0, b"\x02\x03")]
        assert io.counters()["rx_filtered"] == 0          # the kernel dropped 0x1B5, not the adapter
    finally:
        ctl.shutdown()
        dev.shutdown()


@pytest.fixture
def full_device_queue():
    """vcan1 behind a tbf qdisc of 32 bytes at 1 kbit/s: two frames queue, the rest is
    refused with ENOBUFS (what a CAN controller with a full TX queue gives)."""
    spec = os.environ.get(BUS2_ENV, "")
    if not spec.startswith("socketcan:") or not shutil.which("tc"):
        pytest.skip(f"needs {BUS2_ENV}=socketcan:vcan1 and tc (iproute2)")
    iface = iface_of(spec)
    subprocess.run(["modprobe", "sch_tbf"], check=False)
    subprocess.run(["tc", "qdisc", "replace", "dev", iface, "root", "tbf", "rate", "1kbit", "burst", "32",
                    "limit", "32"], check=True)
    try:
        yield iface
    finally:
        subprocess.run(["tc", "qdisc", "del", "dev", iface, "root"], check=False)


def test_enobufs_is_counted_and_the_loop_goes_on(full_device_queue):
    from hdfra_rt.rt import loop
    from hdfra_rt.bench.workers import FrameReplayWorker
    from hdfra_rt.rt.runtime import Runtime
    from hdfra_rt.rt.schedule import Schedule

    bus = can.Bus(interface="socketcan", channel=full_device_queue)
    try:
        io = RawFrameIO(bus)
        worker = FrameReplayWorker(io, None, cycles=300)
        res = Runtime(Schedule(), lambda s: worker, clock=loop.SimClock(), max_cycles=300).run()
        c = io.counters()
        print("\nraw path on a full vcan1 queue:", {k: c[k] for k in ("tx_frames", "tx_buffer_full", "tx_errors",
                                                                      "tx_last_errno")})
        assert res.stop_reason == "done" and res.records == 300
        assert c["tx_buffer_full"] > 0 and c["tx_last_errno"] == "ENOBUFS"
        from hdfra_rt.bench.loop import replay_tx_frames

        lo, hi = replay_tx_frames(300)      # SYNC + the profile's Command frames, then the safe stop
        assert lo <= c["tx_frames"] + c["tx_buffer_full"] <= hi
    finally:
        bus.shutdown()


def test_enobufs_on_the_python_can_path_is_counted_too(full_device_queue):
    bus = can.Bus(interface="socketcan", channel=full_device_queue)
    try:
        io = PythonCanFrameIO(bus)
        results = [io.send_frame(0x080, b"\x01") for _ in range(20)]
        c = io.counters()
        assert not all(results) and c["tx_buffer_full"] == results.count(False) and c["tx_errors"] == 0
    finally:
        bus.shutdown()
