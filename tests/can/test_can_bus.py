"""Bus adapter, back to back. The bus comes from HDFRA_TEST_BUS (default: a fresh
virtual channel), so these tests run unchanged on socketcan:vcan0."""
from __future__ import annotations

import errno
import time

import can
import pytest

from hdfra_rt.can.bus import BusStats, CAN_ERR_BUSOFF, CAN_ERR_CRTL, open_bus, parse_spec
from hdfra_rt.can.codec import RX_OK, Codec, ControllerCodec, MeasurementBuffer
from hdfra_rt.can.profile import load_profile
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.errors import DeviceError

E2E = load_profile("hdfra-e2e")   # these tests pin the E2E contract
DB = E2E.db
BUS = load_controller_config().bus


def drain_until(bus, n, timeout=2.0, max_frames=64):
    got, t_end = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < t_end:
        got += bus.drain(max_frames)
        if len(got) < n:
            time.sleep(0.0005)
    return got


@pytest.fixture
def pair(bus_spec):
    ctl_codec = ControllerCodec(E2E, bus=BUS)
    ctl = open_bus(bus_spec, rx_ids=ctl_codec.rx_ids)
    dev = open_bus(bus_spec)
    yield ctl, dev, ctl_codec
    ctl.shutdown()
    dev.shutdown()


def test_parse_spec():
    assert parse_spec("virtual:hdfra") == ("virtual", "hdfra", {})
    assert parse_spec("socketcan:can0,bitrate=1000000,receive_own_messages=true,x=1.5,fd=off") == (
        "socketcan", "can0", {"bitrate": 1_000_000, "receive_own_messages": True, "x": 1.5, "fd": False})
    for bad in ("virtual", ":x", "virtual:", "socketcan:vcan0,oops"):
        with pytest.raises(DeviceError):
            parse_spec(bad)


def test_unknown_interface_is_one_line_device_error():
    with pytest.raises(DeviceError, match="not available|cannot open"):
        open_bus("nosuchinterface:x")


def test_frames_cross_back_to_back_and_decode_into_measurement(pair):
    ctl, dev, ctl_codec = pair
    pres = Codec(E2E, node="PressureJ2")
    for k in range(5):
        assert dev.send_frame(0x1B1, pres.encode("PressureJ2", {
            "Status": 0, "PressureA": 1e6 + 500 * k, "PressureB": 2e6}))
    got = drain_until(ctl, 5)
    assert [m.arbitration_id for m in got] == [0x1B1] * 5
    buf = MeasurementBuffer()
    assert [ctl_codec.decode_message_to(buf, m) for m in got] == [RX_OK] * 5
    assert buf.as_dict()["p_a_pa"][1] == 1e6 + 2000
    assert ctl.stats.rx_frames == 5 and dev.stats.tx_frames == 5


def test_controller_only_receives_the_ids_it_consumes(pair):
    ctl, dev, _ = pair
    dev.send_frame(0x210, bytes(8))           # a controller frame echoed by someone: not for us
    dev.send_frame(0x555, bytes(2))           # not in the DBC
    dev.send_frame(0x1C0, bytes(6))
    got = drain_until(ctl, 1)
    time.sleep(0.01)
    got += ctl.drain()
    assert [m.arbitration_id for m in got] == [0x1C0]
    assert ctl.filtering in ("kernel", "adapter")


def test_drain_respects_max_frames_and_keeps_the_rest(pair):
    ctl, dev, _ = pair
    for _ in range(10):
        dev.send_frame(0x1C0, bytes(6))
    time.sleep(0.02)
    first = ctl.drain(max_frames=4)
    assert len(first) == 4 and ctl.stats.drain_limit_hits == 1
    rest = drain_until(ctl, 6)
    assert len(rest) == 6


def test_drain_on_empty_bus_returns_at_once(pair):
    ctl, _, _ = pair
    t0 = time.perf_counter()
    assert ctl.drain() == []
    assert time.perf_counter() - t0 < 0.005


def test_send_failure_is_a_counter_not_an_exception(pair, monkeypatch):
    ctl, _, _ = pair

    def full(msg, timeout=None):
        raise can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS)

    monkeypatch.setattr(ctl.bus, "send", full)
    assert ctl.send_frame(0x210, bytes(8)) is False
    assert ctl.stats.tx_buffer_full == 1 and ctl.stats.events[-1].kind == "tx_buffer_full"

    def broken(msg, timeout=None):
        raise can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)

    monkeypatch.setattr(ctl.bus, "send", broken)
    assert ctl.send_frame(0x210, bytes(8)) is False
    assert ctl.stats.tx_errors == 1

    def weird(msg, timeout=None):
        raise RuntimeError("backend bug")

    monkeypatch.setattr(ctl.bus, "send", weird)
    assert ctl.send_frame(0x210, bytes(8)) is False
    assert ctl.stats.tx_errors == 2 and ctl.stats.tx_frames == 0


def test_receive_exception_is_a_counter_not_an_exception(pair, monkeypatch):
    ctl, _, _ = pair

    def boom(timeout=None):
        raise can.CanOperationError("Error receiving: Network is down", errno.ENETDOWN)

    monkeypatch.setattr(ctl.bus, "recv", boom)
    assert ctl.drain() == []
    assert ctl.stats.rx_errors == 1 and ctl.stats.events[-1].kind == "rx_error"


def test_error_frames_become_counters_and_events(pair, monkeypatch):
    """Error frames as the kernel delivers them (bus-off, controller error-passive)."""
    ctl, _, _ = pair
    queue = [
        can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)),
        can.Message(arbitration_id=CAN_ERR_CRTL, is_error_frame=True, data=bytes([0, 0x20, 0, 0, 0, 0, 0, 0])),
        can.Message(arbitration_id=0x1C0, data=bytes(6), is_extended_id=False),
    ]
    monkeypatch.setattr(ctl.bus, "recv", lambda timeout=None: queue.pop(0) if queue else None)
    got = ctl.drain()
    assert [m.arbitration_id for m in got] == [0x1C0]
    s = ctl.stats
    assert s.rx_error_frames == 2 and s.bus_off == 1 and s.error_passive == 1
    assert s.error_classes == {"bus_off": 1, "controller": 1}
    assert [e.kind for e in s.events] == ["error_frame", "error_frame"]


def test_error_frame_over_virtual_bus(bus_spec):
    if not bus_spec.startswith("virtual:"):
        pytest.skip("only python-can virtual lets a test put an error frame on the bus")
    a = open_bus(bus_spec, rx_ids=[0x1C0])
    b = open_bus(bus_spec)
    try:
        b.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
        drain_until(a, 1, timeout=0.05)
        assert a.stats.rx_error_frames == 1 and a.stats.bus_off == 1
    finally:
        a.shutdown()
        b.shutdown()


def test_events_are_bounded():
    s = BusStats(max_events=3)
    for i in range(5):
        s.event("x", str(i))
    assert [e.detail for e in s.events] == ["2", "3", "4"] and s.events_dropped == 2
    assert s.as_dict()["events_dropped"] == 2


def test_shutdown_is_idempotent(bus_spec):
    b = open_bus(bus_spec)
    b.shutdown()
    b.shutdown()


@pytest.mark.vcan
def test_kernel_filters_installed_on_socketcan(bus_spec):
    if not bus_spec.startswith("socketcan:"):
        pytest.skip("needs HDFRA_TEST_BUS=socketcan:vcan0 (real kernel CAN)")
    ctl = open_bus(bus_spec, rx_ids=[0x1B0, 0x1C0])
    try:
        assert ctl.filtering == "kernel" and ctl.bus._is_filtered
    finally:
        ctl.shutdown()
