"""The unixcan python-can interface (hdfra_rt/can/interfaces/unixcan.py): packing,
addressing, the handshake, a restarting peer, full queues, the entry point."""
from __future__ import annotations

import errno
import os
import socket
import tomllib
from pathlib import Path

import can
import pytest

from hdfra_rt.can.bus import open_bus
from hdfra_rt.can.canframe import CAN_EFF_FLAG, FRAME, pack_frame, unpack_frame
from hdfra_rt.can.interfaces.unixcan import UnixCanBus, make_bus_dir, open_pair

ROOT = Path(__file__).resolve().parents[2]


def test_pack_and_unpack_are_inverse_and_match_struct_can_frame():
    msgs = [can.Message(arbitration_id=0x7FF, data=bytes(range(8)), is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDEF, data=b"\x01", is_extended_id=True),
            can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
            can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8), is_extended_id=False)]
    for m in msgs:
        raw = pack_frame(m)
        assert len(raw) == 16
        back = unpack_frame(raw)
        assert (back.arbitration_id, back.is_extended_id, back.is_remote_frame, back.is_error_frame, back.dlc) == \
            (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_error_frame, m.dlc)
        assert bytes(back.data) == (b"" if m.is_remote_frame else bytes(m.data))
    can_id, n, *_rest, data = FRAME.unpack(pack_frame(msgs[1]))
    assert can_id == 0x1ABCDEF | CAN_EFF_FLAG and n == 1 and data == b"\x01" + bytes(7)
    with pytest.raises(ValueError):
        pack_frame(can.Message(arbitration_id=1, data=bytes(12), is_fd=True))


def test_entry_point_is_declared_and_python_can_finds_the_interface():
    eps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]["can.interface"]
    assert eps == {"unixcan": "hdfra_rt.can.interfaces.unixcan:UnixCanBus"}
    assert "unixcan" in can.interfaces.BACKENDS, \
        "entry point not registered: reinstall the project (python3 -m pip install -e .)"
    d = make_bus_dir()
    a = can.Bus(interface="unixcan", channel=d, local="x", peer="y")
    try:
        assert isinstance(a, UnixCanBus) and os.path.exists(os.path.join(d, "x.sock"))
        assert oct(os.stat(d).st_mode & 0o777) == "0o700"     # a private directory
    finally:
        a.shutdown()
    assert not os.path.exists(os.path.join(d, "x.sock"))      # shutdown removes its socket


def test_both_endpoints_connect_to_each_other():
    """Connected both ways, the receiver's queue is not limited to net.unix.max_dgram_qlen
    (10): a burst of 100 frames passes without a full-queue error."""
    a, b = open_pair(names=("controller", "plant"))
    try:
        assert a.peer_connected and b.peer_connected and b.peer_acked and a.hellos == 1
        for i in range(100):
            b.send(can.Message(arbitration_id=0x100 + i % 64, data=bytes([i]), is_extended_id=False))
        got = [a.recv(1.0) for _ in range(100)]
        assert [bytes(m.data)[0] for m in got] == list(range(100))
    finally:
        a.shutdown()
        b.shutdown()


def test_a_restarted_peer_is_reached_again():
    d = make_bus_dir()
    a = UnixCanBus(d, local="controller", peer="plant")
    b = UnixCanBus(d, local="plant", peer="controller", handshake_timeout=0.0)
    try:
        assert a.accept_peer(1.0)
        b.shutdown()                       # the plant process dies ...
        with pytest.raises(can.CanOperationError):
            a.send(can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False))
        b = UnixCanBus(d, local="plant", peer="controller", handshake_timeout=0.0)   # ... and comes back
        assert a.recv(0.2) is None and a.hellos == 2 and a.peer_connected
        a.send(can.Message(arbitration_id=0x80, data=b"\x02", is_extended_id=False))
        assert bytes(b.recv(1.0).data) == b"\x02"
    finally:
        a.shutdown()
        b.shutdown()


def test_stale_socket_is_replaced_and_a_live_one_refused():
    d = make_bus_dir()
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    stale.bind(os.path.join(d, "plant.sock"))
    stale.close()                          # a crashed endpoint's file stays behind
    a = UnixCanBus(d, local="plant", peer="controller")
    try:
        with pytest.raises(can.CanInitializationError, match="in use"):
            UnixCanBus(d, local="plant", peer="controller")
    finally:
        a.shutdown()
    with pytest.raises(can.CanInitializationError, match="does not exist"):
        UnixCanBus(os.path.join(d, "nope"), local="a", peer="b")
    with pytest.raises(can.CanInitializationError, match="must differ"):
        UnixCanBus(d, local="a", peer="a")


def test_full_queue_and_missing_peer_are_counted_by_the_bus_adapter():
    d = make_bus_dir()
    ctl = open_bus(f"unixcan:{d},local=controller,peer=plant")
    try:
        ctl.send_frame(0x080, b"\x01")                         # nobody there yet
        assert ctl.stats.tx_errors == 1 and ctl.stats.tx_buffer_full == 0
        plant = UnixCanBus(d, local="plant", peer="controller", handshake_timeout=0.0)
        try:
            ctl.drain()                                         # the HELLO: connect back
            for _ in range(400):                                # the plant does not read
                ctl.send_frame(0x080, b"\x01")
            assert ctl.stats.tx_buffer_full > 0
            assert ctl.stats.tx_frames + ctl.stats.tx_buffer_full == 400
        finally:
            plant.shutdown()
    finally:
        ctl.shutdown()


def test_send_errors_carry_the_errno():
    d = make_bus_dir()
    a = UnixCanBus(d, local="a", peer="b")
    try:
        with pytest.raises(can.CanOperationError) as exc:
            a.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
        assert exc.value.error_code in (errno.ENOENT, errno.ECONNREFUSED)
    finally:
        a.shutdown()


def test_a_frames_timestamp_is_when_it_reached_the_socket_not_when_it_was_read():
    """As on SocketCAN (SO_TIMESTAMPNS): the plant simulator samples the arm at a SYNC's
    arrival, however late its Python loop reads the frame."""
    import time

    a, b = open_pair(names=("controller", "plant"))
    try:
        assert b.kernel_timestamps
        t_send = time.time()
        a.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
        time.sleep(0.05)
        msg = b.recv(1.0)
        t_read = time.time()
        assert msg is not None and msg.arbitration_id == 0x080
        assert t_send - 1e-3 <= msg.timestamp <= t_send + 0.02
        assert t_read - msg.timestamp >= 0.045
    finally:
        a.shutdown()
        b.shutdown()
