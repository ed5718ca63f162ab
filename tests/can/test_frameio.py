"""Frame I/O (hdfra_rt/can/frameio.pyx), back to back. The raw path needs a socket: here
a unixcan pair (the local transport between processes), inside the guest two sockets on
vcan0 (tests/vcan/test_vcan_frameio.py collects the tests that take ``endpoints`` again
with HDFRA_TEST_BUS=socketcan:vcan0)."""
from __future__ import annotations

import time

import can
import pytest

frameio = pytest.importorskip("hdfra_rt.can.frameio", reason="compiled frame I/O not built "
                              "(HDFRA_EXT=hdfra_rt.can python3 setup.py build_ext --inplace)")
from hdfra_rt.can.bus import CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_PROT, BusStats, CanBus  # noqa: E402
from hdfra_rt.can.frameio import (CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG, CaptureRing,  # noqa: E402
                                  PythonCanFrameIO, RawFrameIO, open_frame_io)
from hdfra_rt.can.canframe import FRAME  # noqa: E402
from hdfra_rt.can.interfaces.unixcan import open_pair  # noqa: E402


@pytest.fixture
def endpoints(bus_spec):
    """Two python-can endpoints of one bus: (the controller's, another node's)."""
    if bus_spec.startswith("socketcan:"):
        iface = bus_spec.split(":", 1)[1].split(",", 1)[0]
        a = can.Bus(interface="socketcan", channel=iface)
        b = can.Bus(interface="socketcan", channel=iface)
    else:
        a, b = open_pair(names=("controller", "device"))
    yield a, b
    a.shutdown()
    b.shutdown()


def receive(io, n, timeout=2.0, max_frames=64):
    got, t_end = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < t_end:
        if io.wait(0.05):
            got += io.recv_frames(max_frames)
    return got


def test_struct_can_frame_layout():
    """The C struct is Linux's 16-byte struct can_frame, as the unixcan datagrams are."""
    lay = frameio.frame_layout()
    assert lay == {"size": 16, "can_id": 0, "len": 4, "len8_dlc": 7, "data": 8}
    assert FRAME.size == 16 and frameio.CAN_FRAME_SIZE == 16
    assert frameio.capture_entry_size() == frameio.CAPTURE_DTYPE.itemsize == 32


def test_frame_from_another_socket_arrives_with_id_dlc_and_data(endpoints):
    a, b = endpoints
    io = RawFrameIO(a)
    sent = [can.Message(arbitration_id=0x1B1, data=bytes([1, 2, 3, 4, 5, 6]), is_extended_id=False),
            can.Message(arbitration_id=0x18FF1234, data=bytes(range(8)), is_extended_id=True),
            can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)]
    for m in sent:
        b.send(m)
    got = receive(io, 3)
    assert got == [(0x1B1, bytes([1, 2, 3, 4, 5, 6])), (0x18FF1234 | CAN_EFF_FLAG, bytes(range(8))),
                   (0x080, b"")]
    c = io.counters()
    assert c["path"] == "raw" and c["rx_frames"] == 3 and c["rx_errors"] == 0 and c["rx_bad_size"] == 0


def test_raw_frames_reach_a_python_can_node(endpoints):
    a, b = endpoints
    io = RawFrameIO(a)
    assert io.send_frame(0x210, bytes([9, 8, 7, 6, 5, 4, 3, 2]))
    assert io.send_frame(0x000, bytes([1, 0]))
    m1, m2 = b.recv(2.0), b.recv(2.0)
    assert (m1.arbitration_id, bytes(m1.data), m1.dlc, m1.is_extended_id) == (0x210, bytes([9, 8, 7, 6, 5, 4, 3, 2]),
                                                                              8, False)
    assert (m2.arbitration_id, bytes(m2.data)) == (0x000, bytes([1, 0]))
    assert io.counters()["tx_frames"] == 2
    with pytest.raises(ValueError):
        io.send_frame(0x210, bytes(9))


ERROR_FRAMES = [
    can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)),
    can.Message(arbitration_id=CAN_ERR_CRTL, is_error_frame=True, data=bytes([0, 0x20, 0, 0, 0, 0, 0, 0])),
    can.Message(arbitration_id=CAN_ERR_CRTL | CAN_ERR_PROT, is_error_frame=True,
                data=bytes([0, 0x01, 0, 0, 0, 0, 0, 0])),
]


def _bus_stats_of(messages) -> BusStats:
    """How hdfra_rt/can/bus.py classifies the same error frames."""
    class Fake:
        def __init__(self):
            self.queue = list(messages)

        def recv(self, timeout=None):
            return self.queue.pop(0) if self.queue else None

    bus = CanBus(Fake(), "fake:0", "fake", "0")
    bus.drain()
    return bus.stats


@pytest.mark.parametrize("path", ["raw", "python-can"])
def test_error_frames_are_counted_and_classified_like_the_bus_adapter(endpoints, path):
    a, b = endpoints
    io = open_frame_io(a, path=path)
    for m in ERROR_FRAMES:
        b.send(m)
    b.send(can.Message(arbitration_id=0x1C0, data=bytes(6), is_extended_id=False))
    assert receive(io, 1) == [(0x1C0, bytes(6))]
    c = io.counters()
    ref = _bus_stats_of(ERROR_FRAMES)
    assert c["rx_error_frames"] == ref.rx_error_frames == 3
    assert c["bus_off"] == ref.bus_off == 1 and c["error_passive"] == ref.error_passive == 1
    assert c["error_classes"] == ref.error_classes == {"bus_off": 1, "controller": 2, "protocol": 1}
    assert c["rx_overflow"] == 1 and c["rx_frames"] == 1


def test_adapter_filter_and_remote_frames(endpoints):
    a, b = endpoints
    io = RawFrameIO(a, rx_ids=[0x1B0])
    b.send(can.Message(arbitration_id=0x1B5, data=b"\x01", is_extended_id=False))
    b.send(can.Message(arbitration_id=0x1B0, is_remote_frame=True, dlc=6, is_extended_id=False))
    b.send(can.Message(arbitration_id=0x1B0, data=b"\x02", is_extended_id=False))
    assert receive(io, 1) == [(0x1B0, b"\x02")]
    c = io.counters()
    assert c["rx_filtered"] == 1 and c["rx_remote"] == 1
    assert CAN_RTR_FLAG and CAN_ERR_FLAG


def test_recv_batch_stops_at_max_frames_and_keeps_the_rest(endpoints):
    a, b = endpoints
    io = RawFrameIO(a)
    for i in range(10):
        b.send(can.Message(arbitration_id=0x100 + i, data=bytes([i]), is_extended_id=False))
    assert io.wait(2.0)
    time.sleep(0.2)                       # all ten queued
    first = io.recv_frames(4)
    assert [f[0] for f in first] == [0x100, 0x101, 0x102, 0x103]
    assert io.counters()["drain_limit_hits"] == 1
    rest = receive(io, 6)
    assert [f[0] for f in rest] == [0x100 + i for i in range(4, 10)]


def test_python_can_frame_io_has_the_same_contract(endpoints):
    a, b = endpoints
    io = PythonCanFrameIO(a, rx_ids=[0x1B1, 0x210])
    b.send(can.Message(arbitration_id=0x1B1, data=bytes([1, 2, 3]), is_extended_id=False))
    b.send(can.Message(arbitration_id=0x1B7, data=bytes([1]), is_extended_id=False))
    assert receive(io, 1) == [(0x1B1, bytes([1, 2, 3]))]
    assert io.send_frame(0x210, bytes(8))
    assert b.recv(2.0).arbitration_id == 0x210
    c = io.counters()
    assert c["path"] == "python-can" and c["rx_filtered"] == 1 and c["tx_frames"] == 1


def test_python_can_send_failure_is_a_counter(monkeypatch):
    import errno

    bus = can.Bus(interface="virtual", channel="hdfra-frameio-fail")
    try:
        io = PythonCanFrameIO(bus)

        def full(msg, timeout=None):
            raise can.CanOperationError("Transmit buffer full", errno.ENOBUFS)

        monkeypatch.setattr(bus, "send", full)
        assert not io.send_frame(0x080, b"\x01")

        def down(msg, timeout=None):
            raise can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)

        monkeypatch.setattr(bus, "send", down)
        assert not io.send_frame(0x080, b"\x01")
        c = io.counters()
        assert c["tx_buffer_full"] == 1 and c["tx_errors"] == 1 and c["tx_last_errno"] == "ENETDOWN"
    finally:
        bus.shutdown()


def test_virtual_bus_has_no_raw_path():
    bus = can.Bus(interface="virtual", channel="hdfra-frameio-virtual")
    try:
        assert isinstance(open_frame_io(bus), PythonCanFrameIO)
        with pytest.raises(ValueError, match="no socket"):
            RawFrameIO(bus)
    finally:
        bus.shutdown()


def test_wait_times_out_on_a_quiet_bus(endpoints):
    a, _b = endpoints
    io = RawFrameIO(a)
    t0 = time.monotonic()
    assert not io.wait(0.05)
    assert time.monotonic() - t0 >= 0.04
    assert io.recv_frames() == []


def test_full_peer_queue_is_counted_and_the_loop_goes_on():
    """A peer that stops reading fills its queue: sends fail with EAGAIN, counted as
    tx_buffer_full; the loop runs every cycle anyway (simulated clock: no timing)."""
    from hdfra_rt.rt import loop
    from hdfra_rt.bench.workers import FrameReplayWorker
    from hdfra_rt.rt.runtime import Runtime
    from hdfra_rt.rt.schedule import Schedule

    a, b = open_pair(names=("controller", "device"))      # b never reads
    try:
        io = RawFrameIO(a)
        worker = FrameReplayWorker(io, None, cycles=600)
        res = Runtime(Schedule(), lambda s: worker, clock=loop.SimClock(), max_cycles=600).run()
        c = io.counters()
        assert res.stop_reason == "done" and res.records == 600
        assert c["tx_buffer_full"] > 0 and c["tx_last_errno"] == "EAGAIN"
        from hdfra_rt.bench.loop import replay_tx_frames

        lo, hi = replay_tx_frames(600)        # SYNC + the profile's Command frames, then the safe stop
        assert lo <= c["tx_frames"] + c["tx_buffer_full"] <= hi
    finally:
        a.shutdown()
        b.shutdown()


# ------------------------------------------------------------------ capture
def test_capture_ring_records_both_directions_off_the_hot_path(tmp_path):
    from hdfra_rt.can.capture import start_ring_capture

    a, b = open_pair(names=("controller", "device"))
    try:
        io = RawFrameIO(a)
        path = tmp_path / "cap.log"
        thread = start_ring_capture(io, path, capacity=64, interval_s=0.01)
        io.send_frame(0x210, bytes(8))
        b.send(can.Message(arbitration_id=0x1C0, data=bytes([1, 2, 3, 4, 5, 6]), is_extended_id=False))
        b.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
        assert receive(io, 1) == [(0x1C0, bytes([1, 2, 3, 4, 5, 6]))]
        written = thread.stop()
    finally:
        a.shutdown()
        b.shutdown()
    lines = path.read_text().splitlines()
    assert written == 3 and len(lines) == 3
    assert "210#0000000000000000 T" in lines[0]
    assert "1C0#010203040506 R" in lines[1]
    assert " 2000" in lines[2]          # the error frame (python-can's candump writer: CAN_ERR_FLAG | class)


def test_full_capture_ring_drops_and_counts_never_blocks():
    ring = CaptureRing(4)
    assert all(ring.push_frame(0x100 + i, b"\x01") for i in range(4))
    assert not ring.push_frame(0x200, b"")
    assert ring.dropped == 1 and ring.pending == 4
    taken = ring.take()
    assert [int(x) for x in taken["can_id"]] == [0x100, 0x101, 0x102, 0x103]
    assert ring.pending == 0 and ring.push_frame(0x300, b"\x02\x03")
    e = ring.take()[0]
    assert int(e["can_id"]) == 0x300 and int(e["len"]) == 2 and list(e["data"][:2]) == [2, 3]
