"""python-can interface ``unixcan``: a CAN bus between two processes of one host, for
machines without kernel CAN (docs/can.md "The unixcan transport").

Every datagram is one 16-byte Linux ``struct can_frame`` (host byte order: u32 can_id
with the EFF/RTR/ERR flag bits, u8 len, 3 pad bytes, u8 data[8]) -- exactly what a
SocketCAN ``CAN_RAW`` socket carries -- so the controller's compiled frame I/O
(``hdfra_rt.can.frameio.RawFrameIO``) reads and writes this socket with the same code as
SocketCAN, and anything python-can (the plant simulator) reaches it as
``can.Bus(interface="unixcan", channel=DIR, local=NAME, peer=NAME)``.

Addressing: a bus is a private directory (mode 0700, ``make_bus_dir()``) holding one
socket per endpoint, ``DIR/<local>.sock``; an endpoint sends to ``DIR/<peer>.sock``.
A bus has exactly two endpoints (the controller and the plant): CAN is a broadcast
bus, but a pair of datagram sockets is a broadcast bus of two, with no hub process
and no extra hop. A third listener (a capture) records on either end instead.

Handshake: Linux queues at most ``net.unix.max_dgram_qlen`` (10) datagrams for a
receiver that is not connected back to the sender; two sockets connected to each other
are limited only by the sender's buffer (~280 frames at the default SO_SNDBUF). So
each endpoint connects to its peer: the endpoint that binds second connects at once
and sends HELLO (an empty datagram); the first one connects back on reading it and
answers ACK (one byte 0x06). A struct can_frame is always 16 bytes, so neither can be
mistaken for a frame. A peer that restarts simply says HELLO again. Until the peer
exists, frames sent to its path are lost and counted (like CAN frames nobody ACKs).

Timestamps: ``Message.timestamp`` is the kernel's receive time (SO_TIMESTAMPNS, epoch
seconds), as python-can's socketcan gives it: when the frame reached the socket, not
when Python got round to reading it (the plant simulator samples its sensors at a SYNC's
arrival; docs/hil.md "Real time"). Without the option: the time of the read.

Errors: a full peer queue (EAGAIN) raises ``CanOperationError("Transmit buffer full")``
with the errno, as python-can's socketcan does for ENOBUFS; a missing or dead peer
(ENOENT, ECONNREFUSED) raises ``CanOperationError`` too. ``hdfra_rt.can.bus.CanBus``
counts both (``tx_buffer_full``, ``tx_errors``).
"""
from __future__ import annotations

import errno
import os
import select
import socket
import stat
import struct
import tempfile
import time
from typing import Any

import can
from can import BusABC, CanInitializationError, CanOperationError, Message
from can.typechecking import CanFilters

from ..canframe import CAN_EFF_FLAG, FRAME, FRAME_SIZE, pack_frame, unpack_frame  # noqa: F401 (re-exported)

#: linux/asm-generic/socket.h (SCM_TIMESTAMPNS is the same number); not in Python's socket
SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")
_ANC_SIZE = socket.CMSG_SPACE(_TIMESPEC.size)

HELLO = b""
ACK = b"\x06"
#: the longest AF_UNIX path (sun_path is 108 bytes with its terminating NUL)
MAX_PATH = 107


def _receive_time(ancillary) -> float:
    """The kernel's receive timestamp in a recvmsg's ancillary data (epoch s), else now."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(data)
            return sec + nsec * 1e-9
    return time.time()


def make_bus_dir(prefix: str = "hdfra-unixcan-") -> str:
    """A new private directory (0700) for one bus, under the temp dir."""
    return tempfile.mkdtemp(prefix=prefix)


def endpoint_path(directory: str, name: str) -> str:
    path = os.path.join(os.fspath(directory), f"{name}.sock")
    if len(os.fsencode(path)) > MAX_PATH:
        raise CanInitializationError(f"unixcan: socket path longer than {MAX_PATH} bytes: {path}")
    return path


def _remove_stale(path: str) -> None:
    """Unlink a socket file nobody is bound to any more (a crashed endpoint's); refuse
    to take over a live one or to remove anything that is not a socket."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise CanInitializationError(f"unixcan: {path} exists and is not a socket")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        probe.connect(path)
    except ConnectionRefusedError:
        os.unlink(path)
        return
    except OSError:
        return
    finally:
        probe.close()
    raise CanInitializationError(f"unixcan: endpoint {path} is in use by another process")


class UnixCanBus(BusABC):
    """One endpoint of a unixcan bus. See the module docstring.

    channel   the bus directory (``make_bus_dir()``)
    local     this endpoint's name (socket ``<channel>/<local>.sock``)
    peer      the other endpoint's name
    sndbuf    SO_SNDBUF in bytes (None: the kernel default, ~280 frames in flight)
    handshake_timeout  how long the second endpoint waits for the peer's ACK (s)
    """

    def __init__(self, channel: str, local: str = "a", peer: str = "b", can_filters: CanFilters | None = None,
                 receive_own_messages: bool = False, sndbuf: int | None = None,
                 handshake_timeout: float = 2.0, **kwargs: Any) -> None:
        if receive_own_messages:
            raise CanInitializationError("unixcan: receive_own_messages is not supported (a bus of two)")
        directory = os.fspath(channel)
        if not os.path.isdir(directory):
            raise CanInitializationError(f"unixcan: bus directory {directory!r} does not exist "
                                         "(make_bus_dir() creates one)")
        local, peer = str(local), str(peer)
        if local == peer or not local or not peer or "/" in local + peer:
            raise CanInitializationError(f"unixcan: endpoint names {local!r}, {peer!r} must differ "
                                         "and contain no '/'")
        self.channel = directory
        self.channel_info = f"unixcan {directory} ({local} -> {peer})"
        self.local_address = endpoint_path(directory, local)
        self.peer_address = endpoint_path(directory, peer)
        self.peer_connected = False
        self.peer_acked = False
        self.hellos = 0
        self.bad_datagrams = 0
        self._closed = False
        self.socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            if sndbuf:
                self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, int(sndbuf))
            _remove_stale(self.local_address)
            self.socket.bind(self.local_address)
            self._inode = os.stat(self.local_address).st_ino
            try:
                self.socket.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self.kernel_timestamps = True
            except OSError:
                self.kernel_timestamps = False
        except OSError as exc:
            self.socket.close()
            raise CanInitializationError(f"unixcan: cannot bind {self.local_address}: {exc}") from exc
        except CanInitializationError:
            self.socket.close()
            raise
        self._protocol = can.CanProtocol.CAN_20
        super().__init__(channel=directory, can_filters=can_filters, **kwargs)
        if os.path.exists(self.peer_address):
            self._connect_peer()
            if self.peer_connected:
                self._sendraw(HELLO)
                self._await_ack(handshake_timeout)

    # ------------------------------------------------------------------ handshake
    def _connect_peer(self) -> None:
        try:
            self.socket.connect(self.peer_address)
        except OSError:
            self.peer_connected = False      # not there (yet) or dead: sendto its path meanwhile
        else:
            self.peer_connected = True

    def _sendraw(self, data: bytes) -> int:
        flags = socket.MSG_DONTWAIT
        if self.peer_connected:
            return self.socket.send(data, flags)
        return self.socket.sendto(data, flags, self.peer_address)

    def _on_control(self, data: bytes) -> None:
        if data == HELLO:
            # the peer (re)bound and connected to us: connect back, confirm
            self.hellos += 1
            self._connect_peer()
            try:
                self._sendraw(ACK)
            except OSError:
                pass
        elif data == ACK:
            self.peer_acked = True
        else:
            self.bad_datagrams += 1

    def _await_ack(self, timeout: float) -> None:
        """Second endpoint: wait until the peer has connected back (its ACK), reading
        only control datagrams; a frame in the queue ends the wait (left for recv)."""
        deadline = time.monotonic() + max(0.0, timeout)
        while not self.peer_acked:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.socket], [], [], left)[0]:
                return
            try:
                head = self.socket.recv(FRAME_SIZE, socket.MSG_DONTWAIT | socket.MSG_PEEK)
            except OSError:
                return
            if len(head) == FRAME_SIZE:
                return
            self._on_control(self.socket.recv(FRAME_SIZE, socket.MSG_DONTWAIT))

    def accept_peer(self, timeout: float = 2.0) -> bool:
        """First endpoint, when nobody else reads it (tests, the bench): handle the peer's
        HELLO now. True once connected to the peer."""
        deadline = time.monotonic() + timeout
        while not self.peer_connected:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.socket], [], [], left)[0]:
                break
            data = self.socket.recv(FRAME_SIZE + 1, socket.MSG_DONTWAIT | socket.MSG_PEEK)
            if len(data) == FRAME_SIZE:
                break
            self._on_control(self.socket.recv(FRAME_SIZE + 1, socket.MSG_DONTWAIT))
        return self.peer_connected

    # ------------------------------------------------------------------ python-can hooks
    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                data, anc, _flags, _addr = self.socket.recvmsg(FRAME_SIZE + 1, _ANC_SIZE, socket.MSG_DONTWAIT)
            except BlockingIOError:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None, False
                try:
                    ready = select.select([self.socket], [], [], left)[0]
                except (OSError, ValueError) as exc:
                    raise CanOperationError(f"unixcan: select failed: {exc}") from exc
                if not ready:
                    return None, False
                continue
            except OSError as exc:
                raise CanOperationError(f"unixcan: receive failed: {exc.strerror}", exc.errno) from exc
            if len(data) == FRAME_SIZE:
                return unpack_frame(data, _receive_time(anc), self.channel), False
            self._on_control(data)

    def send(self, msg: Message, timeout: float | None = None) -> None:
        data = pack_frame(msg)
        deadline = time.monotonic() + (timeout or 0.0)
        while True:
            try:
                self._sendraw(data)
                return
            except (BlockingIOError, InterruptedError) as exc:
                if time.monotonic() < deadline:
                    time.sleep(min(1e-4, max(0.0, deadline - time.monotonic())))
                    continue
                raise CanOperationError("Transmit buffer full (the peer is not reading)",
                                        exc.errno or errno.EAGAIN) from exc
            except OSError as exc:
                if exc.errno == errno.ENOBUFS:
                    raise CanOperationError("Transmit buffer full", exc.errno) from exc
                if exc.errno in (errno.ECONNREFUSED, errno.ENOTCONN) and self.peer_connected:
                    self.peer_connected = False       # the peer went away: address its path
                raise CanOperationError(f"unixcan: no peer at {self.peer_address}: {exc.strerror}",
                                        exc.errno) from exc

    def fileno(self) -> int:
        return self.socket.fileno()

    def shutdown(self) -> None:
        """Close the socket and remove its file (if it is still ours). Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            super().shutdown()
        finally:
            try:
                if os.stat(self.local_address).st_ino == self._inode:
                    os.unlink(self.local_address)
            except OSError:
                pass
            self.socket.close()

    @staticmethod
    def _detect_available_configs() -> list:
        return []


def open_pair(directory: str | None = None, names: tuple[str, str] = ("a", "b"),
              **kwargs: Any) -> tuple[UnixCanBus, UnixCanBus]:
    """Both endpoints of a bus in this process (tests, the loop bench), handshake done."""
    directory = directory or make_bus_dir()
    a = UnixCanBus(directory, local=names[0], peer=names[1], **kwargs)
    try:
        b = UnixCanBus(directory, local=names[1], peer=names[0], handshake_timeout=0.0, **kwargs)
    except BaseException:
        a.shutdown()
        raise
    a.accept_peer(1.0)
    b._await_ack(1.0)
    return a, b
