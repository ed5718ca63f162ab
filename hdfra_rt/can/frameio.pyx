# cython: language_level=3
"""Frame I/O for the real-time loop: one interface, two paths (docs/can.md "Frame I/O").

* ``RawFrameIO``: ``struct can_frame`` (16 bytes) read with ``recvmmsg`` and written with
  ``send``/``sendmmsg`` on a socket's file descriptor, non-blocking (``MSG_DONTWAIT``),
  without the GIL, without allocation, without a Python object per frame. python-can
  opens and configures the socket (SocketCAN: interface, kernel filters, error-frame
  mask, timestamps); this reads and writes its fd and keeps the bus object alive. The
  same code serves the ``unixcan`` transport (hdfra_rt/can/interfaces/unixcan.py), whose
  datagrams are exactly that struct.
* ``PythonCanFrameIO``: python-can's ``send``/``recv(timeout=0)``, the GIL taken inside,
  for ``virtual`` and every other interface.

Both count and classify the same way (error-frame classes as hdfra_rt/can/bus.py, ENOBUFS
or EAGAIN as ``tx_buffer_full``); nothing raises on the hot path. Capture is a
preallocated ring (``CaptureRing``) the hot path appends to without the GIL; a Python
thread (hdfra_rt/can/capture.py ``RingCaptureThread``) drains it into the candump writer.
A FrameIO is used by one thread at a time (the loop's).
"""
import errno as _errno
import os
import socket as _socket

import numpy as np

from libc.errno cimport errno, EAGAIN, EINTR, ENOBUFS, EINVAL
from libc.stdint cimport uint8_t, uint32_t, uint64_t, int64_t, int32_t
from libc.stdlib cimport calloc, free
from libc.string cimport memset, memcpy
from posix.time cimport clock_gettime, timespec, CLOCK_REALTIME

from .bus import _ERROR_CLASSES

cdef extern from *:
    """
    #include <sys/socket.h>
    #include <sys/un.h>
    #include <poll.h>
    #include <errno.h>
    #include <string.h>
    #include <time.h>
    #include <linux/can.h>
    #include <linux/can/error.h>

    #ifndef SO_RXQ_OVFL
    #define SO_RXQ_OVFL 40
    #endif
    _Static_assert(sizeof(struct can_frame) == 16, "struct can_frame is 16 bytes");

    #define HDFRA_RX_BATCH 64
    /* room for SO_TIMESTAMPNS (struct timespec) and SO_RXQ_OVFL (uint32) per frame */
    #define HDFRA_CTRL_SIZE (CMSG_SPACE(sizeof(struct timespec)) + CMSG_SPACE(sizeof(uint32_t)) + 16)

    typedef struct {
        struct mmsghdr rx_msgs[HDFRA_RX_BATCH];
        struct iovec rx_iov[HDFRA_RX_BATCH];
        struct can_frame rx_frames[HDFRA_RX_BATCH];
        char rx_ctrl[HDFRA_RX_BATCH][HDFRA_CTRL_SIZE];
        struct mmsghdr tx_msgs[HDFRA_RX_BATCH];
        struct iovec tx_iov[HDFRA_RX_BATCH];
        struct sockaddr_un peer;
        socklen_t peer_len;
    } hdfra_raw_state;

    static void hdfra_raw_init(hdfra_raw_state *s) {
        int i;
        memset(s, 0, sizeof *s);
        for (i = 0; i < HDFRA_RX_BATCH; i++) {
            s->rx_iov[i].iov_base = &s->rx_frames[i];
            s->rx_iov[i].iov_len = sizeof(struct can_frame);
            s->rx_msgs[i].msg_hdr.msg_iov = &s->rx_iov[i];
            s->rx_msgs[i].msg_hdr.msg_iovlen = 1;
            s->tx_msgs[i].msg_hdr.msg_iov = &s->tx_iov[i];
            s->tx_msgs[i].msg_hdr.msg_iovlen = 1;
        }
    }

    /* recvmmsg of up to n frames; the kernel overwrites msg_controllen, so reset it. */
    static int hdfra_raw_recv(hdfra_raw_state *s, int fd, int n) {
        int i;
        for (i = 0; i < n; i++) {
            s->rx_msgs[i].msg_hdr.msg_control = s->rx_ctrl[i];
            s->rx_msgs[i].msg_hdr.msg_controllen = HDFRA_CTRL_SIZE;
            s->rx_msgs[i].msg_hdr.msg_flags = 0;
            s->rx_msgs[i].msg_len = 0;
        }
        return recvmmsg(fd, s->rx_msgs, (unsigned int)n, MSG_DONTWAIT, NULL);
    }

    /* Receive timestamp (CLOCK_REALTIME ns, 0 if none) and the kernel's cumulative drop
       count (SO_RXQ_OVFL, left unchanged if absent) of message i. */
    static int64_t hdfra_raw_meta(hdfra_raw_state *s, int i, uint64_t *drops) {
        struct msghdr *h = &s->rx_msgs[i].msg_hdr;
        struct cmsghdr *c;
        int64_t ts = 0;
        for (c = CMSG_FIRSTHDR(h); c != NULL; c = CMSG_NXTHDR(h, c)) {
            if (c->cmsg_level != SOL_SOCKET) continue;
            if (c->cmsg_type == SCM_TIMESTAMPNS) {
                struct timespec t;
                memcpy(&t, CMSG_DATA(c), sizeof t);
                ts = (int64_t)t.tv_sec * 1000000000LL + t.tv_nsec;
            } else if (c->cmsg_type == SO_RXQ_OVFL) {
                uint32_t d;
                memcpy(&d, CMSG_DATA(c), sizeof d);
                *drops = d;
            }
        }
        return ts;
    }
    static int hdfra_raw_len(hdfra_raw_state *s, int i) { return (int)s->rx_msgs[i].msg_len; }
    static int hdfra_raw_truncated(hdfra_raw_state *s, int i) {
        return (s->rx_msgs[i].msg_hdr.msg_flags & MSG_TRUNC) != 0;
    }
    static struct can_frame *hdfra_raw_frame(hdfra_raw_state *s, int i) { return &s->rx_frames[i]; }

    static int hdfra_raw_set_peer(hdfra_raw_state *s, const char *path, size_t n) {
        if (n == 0 || n >= sizeof(s->peer.sun_path)) return -1;
        memset(&s->peer, 0, sizeof s->peer);
        s->peer.sun_family = AF_UNIX;
        memcpy(s->peer.sun_path, path, n);
        s->peer_len = (socklen_t)(offsetof(struct sockaddr_un, sun_path) + n + 1);
        return 0;
    }
    static int hdfra_raw_connect_peer(hdfra_raw_state *s, int fd) {
        return connect(fd, (struct sockaddr *)&s->peer, s->peer_len);
    }
    /* one frame: send() when connected (or on CAN_RAW), sendto(peer) otherwise */
    static ssize_t hdfra_raw_send(hdfra_raw_state *s, int fd, const void *buf, size_t n, int to_peer) {
        if (to_peer)
            return sendto(fd, buf, n, MSG_DONTWAIT | MSG_NOSIGNAL, (struct sockaddr *)&s->peer, s->peer_len);
        return send(fd, buf, n, MSG_DONTWAIT | MSG_NOSIGNAL);
    }
    static int hdfra_raw_sendmmsg(hdfra_raw_state *s, int fd, const struct can_frame *frames, int n, int to_peer) {
        int i;
        for (i = 0; i < n; i++) {
            s->tx_iov[i].iov_base = (void *)&frames[i];
            s->tx_iov[i].iov_len = sizeof(struct can_frame);
            s->tx_msgs[i].msg_hdr.msg_name = to_peer ? (void *)&s->peer : NULL;
            s->tx_msgs[i].msg_hdr.msg_namelen = to_peer ? s->peer_len : 0;
            s->tx_msgs[i].msg_len = 0;
        }
        return sendmmsg(fd, s->tx_msgs, (unsigned int)n, MSG_DONTWAIT | MSG_NOSIGNAL);
    }
    /* 1 if a datagram is queued (MSG_PEEK) */
    static int hdfra_raw_more(int fd) {
        char b[16];
        return recv(fd, b, sizeof b, MSG_DONTWAIT | MSG_PEEK | MSG_TRUNC) >= 0;
    }
    static int hdfra_raw_wait(int fd, int64_t timeout_ns) {
        struct pollfd p;
        struct timespec t;
        int rc;
        if (timeout_ns < 0) timeout_ns = 0;
        p.fd = fd; p.events = POLLIN; p.revents = 0;
        t.tv_sec = timeout_ns / 1000000000LL;
        t.tv_nsec = timeout_ns % 1000000000LL;
        rc = ppoll(&p, 1, &t, NULL);
        return rc > 0 && (p.revents & POLLIN) ? 1 : 0;
    }

    static inline uint64_t hdfra_fio_load_acquire(uint64_t *p) { return __atomic_load_n(p, __ATOMIC_ACQUIRE); }
    static inline void hdfra_fio_store_release(uint64_t *p, uint64_t v) { __atomic_store_n(p, v, __ATOMIC_RELEASE); }
    static const uint32_t HDFRA_CAN_EFF_FLAG = CAN_EFF_FLAG;
    static const uint32_t HDFRA_CAN_RTR_FLAG = CAN_RTR_FLAG;
    static const uint32_t HDFRA_CAN_ERR_FLAG = CAN_ERR_FLAG;
    static const uint32_t HDFRA_CAN_ERR_MASK = CAN_ERR_MASK;
    static const uint32_t HDFRA_CAN_EFF_MASK = CAN_EFF_MASK;
    """
    ctypedef struct hdfra_raw_state:
        pass
    void hdfra_raw_init(hdfra_raw_state* s) noexcept nogil
    int hdfra_raw_recv(hdfra_raw_state* s, int fd, int n) noexcept nogil
    int64_t hdfra_raw_meta(hdfra_raw_state* s, int i, uint64_t* drops) noexcept nogil
    int hdfra_raw_len(hdfra_raw_state* s, int i) noexcept nogil
    int hdfra_raw_truncated(hdfra_raw_state* s, int i) noexcept nogil
    CanFrame* hdfra_raw_frame(hdfra_raw_state* s, int i) noexcept nogil
    int hdfra_raw_set_peer(hdfra_raw_state* s, const char* path, size_t n) noexcept nogil
    int hdfra_raw_connect_peer(hdfra_raw_state* s, int fd) noexcept nogil
    ssize_t hdfra_raw_send(hdfra_raw_state* s, int fd, const void* buf, size_t n, int to_peer) noexcept nogil
    int hdfra_raw_sendmmsg(hdfra_raw_state* s, int fd, const CanFrame* frames, int n, int to_peer) noexcept nogil
    int hdfra_raw_more(int fd) noexcept nogil
    int hdfra_raw_wait(int fd, int64_t timeout_ns) noexcept nogil
    uint64_t hdfra_fio_load_acquire(uint64_t* p) noexcept nogil
    void hdfra_fio_store_release(uint64_t* p, uint64_t v) noexcept nogil
    const uint32_t HDFRA_CAN_EFF_FLAG
    const uint32_t HDFRA_CAN_RTR_FLAG
    const uint32_t HDFRA_CAN_ERR_FLAG
    const uint32_t HDFRA_CAN_ERR_MASK
    const uint32_t HDFRA_CAN_EFF_MASK
    int SO_RXQ_OVFL
    int EWOULDBLOCK

# linux/can.h flags, for Python callers and tests
CAN_EFF_FLAG = HDFRA_CAN_EFF_FLAG
CAN_RTR_FLAG = HDFRA_CAN_RTR_FLAG
CAN_ERR_FLAG = HDFRA_CAN_ERR_FLAG
CAN_FRAME_SIZE = sizeof(CanFrame)
#: CaptureEntry.direction
DIRECTION_RX = CAPTURE_RX
DIRECTION_TX = CAPTURE_TX

# data[1] of a CAN_ERR_CRTL error frame (linux/can/error.h)
cdef enum:
    CAN_ERR_BUSOFF_BIT = 0x040
    CAN_ERR_CRTL_BIT = 0x004
    CRTL_RX_OVERFLOW = 0x01
    CRTL_TX_OVERFLOW = 0x02
    CRTL_RX_PASSIVE = 0x10
    CRTL_TX_PASSIVE = 0x20

# unixcan handshake datagrams (hdfra_rt/can/interfaces/unixcan.py): a struct can_frame is
# always 16 bytes, so a 0-byte HELLO and a 1-byte ACK cannot be mistaken for a frame
cdef enum:
    UNIXCAN_HELLO_LEN = 0
    UNIXCAN_ACK_LEN = 1
cdef uint8_t UNIXCAN_ACK_BYTE = 0x06

ERROR_CLASS_NAMES = tuple(name for _bit, name in _ERROR_CLASSES) + ("unspecified",)
assert len(ERROR_CLASS_NAMES) == N_ERROR_CLASSES
assert all(bit == 1 << i for i, (bit, _name) in enumerate(_ERROR_CLASSES)), \
    "error classes must be the bits 0..8 of linux/can/error.h in order"

CAPTURE_DTYPE = np.dtype([("t_ns", "<i8"), ("direction", "u1"), ("pad", "V7"),
                          ("can_id", "<u4"), ("len", "u1"), ("pad2", "u1"), ("res0", "u1"),
                          ("len8_dlc", "u1"), ("data", "u1", (8,))])


cdef inline int64_t _realtime_ns() noexcept nogil:
    cdef timespec ts
    clock_gettime(CLOCK_REALTIME, &ts)
    return <int64_t>ts.tv_sec * 1000000000 + ts.tv_nsec


cdef inline void _fill(CanFrame* f, uint32_t can_id, const uint8_t* data, int dlc) noexcept nogil:
    memset(f, 0, sizeof(CanFrame))
    f.can_id = can_id
    f.len = <uint8_t>dlc
    if dlc > 0:
        memcpy(f.data, data, dlc)


def frame_layout():
    """{field: byte offset} and size of the struct can_frame used here (tests check it
    against Linux's layout and the unixcan packing)."""
    cdef CanFrame f
    cdef char* b = <char*>&f
    return {"size": sizeof(CanFrame), "can_id": <char*>&f.can_id - b, "len": <char*>&f.len - b,
            "len8_dlc": <char*>&f.len8_dlc - b, "data": <char*>&f.data[0] - b}


def capture_entry_size():
    return sizeof(CaptureEntry)


# --------------------------------------------------------------------------- capture ring
cdef class CaptureRing:
    """Preallocated ring of (CLOCK_REALTIME ns, direction, frame). The hot path pushes
    without the GIL and never waits: when the ring is full the entry is dropped and
    counted (``dropped``). A Python thread takes entries with ``take()``."""

    def __init__(self, capacity=1 << 14):
        cdef uint64_t cap = 1
        if capacity < 2:
            raise ValueError("capture ring capacity must be >= 2")
        while cap < <uint64_t>capacity:
            cap <<= 1
        if CAPTURE_DTYPE.itemsize != sizeof(CaptureEntry):
            raise RuntimeError(f"CAPTURE_DTYPE itemsize {CAPTURE_DTYPE.itemsize} != {sizeof(CaptureEntry)}")
        self.array = np.zeros(cap, dtype=CAPTURE_DTYPE)   # touched now: no page faults in the loop
        cdef uint64_t addr = self.array.ctypes.data
        self.base = <CaptureEntry*>addr
        self.capacity = cap
        self.mask = cap - 1
        self.head = 0
        self.tail = 0
        self.dropped = 0

    cdef bint push(self, int64_t t_ns, uint8_t direction, const CanFrame* f) noexcept nogil:
        cdef uint64_t h = self.head
        cdef CaptureEntry* e
        if h - hdfra_fio_load_acquire(&self.tail) >= self.capacity:
            self.dropped += 1
            return False
        e = self.base + (h & self.mask)
        e.t_ns = t_ns
        e.direction = direction
        e.frame = f[0]
        hdfra_fio_store_release(&self.head, h + 1)
        return True

    def take(self, max_entries=None):
        """Copy the entries published so far (oldest first) and release their slots."""
        cdef uint64_t t = self.tail
        cdef uint64_t h = hdfra_fio_load_acquire(&self.head)
        cdef uint64_t n = h - t
        if max_entries is not None and n > <uint64_t>max_entries:
            n = <uint64_t>max_entries
        if n == 0:
            return self.array[:0].copy()
        i0 = t & self.mask
        i1 = i0 + n
        if i1 <= self.capacity:
            out = self.array[i0:i1].copy()
        else:
            out = np.concatenate((self.array[i0:], self.array[: i1 - self.capacity]))
        hdfra_fio_store_release(&self.tail, t + n)
        return out

    def push_frame(self, uint32_t can_id, data=b"", int direction=CAPTURE_TX, t_ns=None):
        """Test helper: push one frame from Python."""
        cdef CanFrame f
        cdef bytes b = bytes(data)
        _fill(&f, can_id, <const uint8_t*><char*>b, len(b))
        return self.push(_realtime_ns() if t_ns is None else t_ns, direction, &f)

    @property
    def capacity(self):
        return self.capacity

    @property
    def dropped(self):
        return self.dropped

    @property
    def pending(self):
        return hdfra_fio_load_acquire(&self.head) - self.tail


# --------------------------------------------------------------------------- base
cdef class FrameIO:
    """The interface the loop sees (see frameio.pxd for the C methods). Python wrappers
    (``send_frame``, ``recv_frames``, ``wait``) exist for tests and commissioning."""

    def __init__(self, *args, **kwargs):
        raise TypeError("FrameIO is abstract: use RawFrameIO or PythonCanFrameIO (or open_frame_io)")

    cdef void _setup(self, object owner, object rx_ids, CaptureRing ring, str path) except *:
        self.owner = owner
        self.ring = ring
        self.path = path
        self.closed = False
        memset(&self.c, 0, sizeof(FrameIOCounters))
        memset(self.wanted, 0, sizeof(self.wanted))
        self.filtering = rx_ids is not None
        if rx_ids is not None:
            for i in rx_ids:
                if not 0 <= int(i) < 2048:
                    raise ValueError(f"rx id {i!r} is not a standard (11-bit) id")
                self.wanted[int(i)] = 1

    cdef int send(self, uint32_t can_id, const uint8_t* data, int dlc) noexcept nogil:
        cdef CanFrame f
        if dlc < 0 or dlc > 8:
            self.c.tx_errors += 1
            self.c.tx_last_errno = EINVAL
            return 0
        _fill(&f, can_id, data, dlc)
        return self._transmit(&f)

    cdef int _transmit(self, const CanFrame* f) noexcept nogil:
        return 0

    cdef int send_frames(self, const CanFrame* frames, int n) noexcept nogil:
        cdef int i, sent = 0
        for i in range(n):
            sent += self._transmit(frames + i)
        return sent

    cdef int recv_batch(self, CanFrame* out, int max_frames) noexcept nogil:
        return 0

    cdef int wait_rx(self, int64_t timeout_ns) noexcept nogil:
        return 0

    cdef int _accept(self, const CanFrame* f, int64_t t_ns) noexcept nogil:
        cdef uint32_t cid = f.can_id
        if self.ring is not None:
            if not self.ring.push(t_ns if t_ns != 0 else _realtime_ns(), CAPTURE_RX, f):
                self.c.capture_dropped += 1
        if cid & HDFRA_CAN_ERR_FLAG:
            self._count_error_frame(f)
            return 0
        if cid & HDFRA_CAN_RTR_FLAG:
            self.c.rx_remote += 1
            return 0
        if self.filtering and ((cid & HDFRA_CAN_EFF_FLAG) or not self.wanted[cid & 0x7FF]):
            self.c.rx_filtered += 1
            return 0
        return 1

    cdef void _count_error_frame(self, const CanFrame* f) noexcept nogil:
        # the same classes and derived counts as hdfra_rt/can/bus.py CanBus._on_error_frame
        cdef uint32_t cls = f.can_id & HDFRA_CAN_ERR_MASK
        cdef int i
        cdef uint8_t crtl
        self.c.rx_error_frames += 1
        if (cls & 0x1FF) == 0:
            self.c.error_class[ERR_UNSPECIFIED] += 1
        for i in range(N_ERROR_CLASSES - 1):
            if cls & (1 << i):
                self.c.error_class[i] += 1
        if cls & CAN_ERR_BUSOFF_BIT:
            self.c.bus_off += 1
        if (cls & CAN_ERR_CRTL_BIT) and f.len > 1:
            crtl = f.data[1]
            if crtl & (CRTL_RX_PASSIVE | CRTL_TX_PASSIVE):
                self.c.error_passive += 1
            if crtl & CRTL_RX_OVERFLOW:
                self.c.rx_overflow += 1
            if crtl & CRTL_TX_OVERFLOW:
                self.c.tx_overflow += 1

    cdef void _captured_tx(self, const CanFrame* f) noexcept nogil:
        if self.ring is not None:
            if not self.ring.push(_realtime_ns(), CAPTURE_TX, f):
                self.c.capture_dropped += 1

    # ------------------------------------------------------------------ Python side
    def send_frame(self, uint32_t can_id, data=b""):
        """Send one frame from Python (tests, commissioning); True if queued."""
        cdef bytes b = bytes(data)
        cdef int n = len(b)
        cdef int rc
        cdef const uint8_t* p = <const uint8_t*><char*>b
        if n > 8:
            raise ValueError("classic CAN carries at most 8 data bytes")
        with nogil:
            rc = self.send(can_id, p, n)
        return rc == 1

    def recv_frames(self, int max_frames=64):
        """Data frames received since the last call: a list of (can_id, bytes)."""
        cdef CanFrame buf[FRAMEIO_RX_BATCH]
        cdef int n, i
        if max_frames > FRAMEIO_RX_BATCH:
            max_frames = FRAMEIO_RX_BATCH
        with nogil:
            n = self.recv_batch(buf, max_frames)
        return [(buf[i].can_id, (<char*>buf[i].data)[:buf[i].len]) for i in range(n)]

    def wait(self, double timeout_s):
        """Wait up to timeout_s for something to read; True if readable."""
        cdef int rc
        cdef int64_t ns = <int64_t>(timeout_s * 1e9)
        with nogil:
            rc = self.wait_rx(ns)
        return rc == 1

    def counters(self):
        """Every counter as a dict (the BusStats names where they exist)."""
        c = self.c
        return {
            "path": self.path,
            "tx_frames": c.tx_frames, "tx_buffer_full": c.tx_buffer_full, "tx_errors": c.tx_errors,
            "tx_last_errno": _errno.errorcode.get(c.tx_last_errno, c.tx_last_errno) if c.tx_last_errno else None,
            "rx_frames": c.rx_frames, "rx_filtered": c.rx_filtered, "rx_remote": c.rx_remote,
            "rx_errors": c.rx_errors,
            "rx_last_errno": _errno.errorcode.get(c.rx_last_errno, c.rx_last_errno) if c.rx_last_errno else None,
            "rx_bad_size": c.rx_bad_size, "rx_kernel_drops": c.rx_kernel_drops,
            "rx_error_frames": c.rx_error_frames, "bus_off": c.bus_off, "error_passive": c.error_passive,
            "rx_overflow": c.rx_overflow, "tx_overflow": c.tx_overflow,
            "error_classes": {ERROR_CLASS_NAMES[i]: c.error_class[i] for i in range(N_ERROR_CLASSES)
                              if c.error_class[i]},
            "drain_limit_hits": c.drain_limit_hits, "capture_dropped": c.capture_dropped,
            "peer_hellos": c.peer_hellos, "peer_acks": c.peer_acks,
        }

    @property
    def capture_ring(self):
        return self.ring

    def attach_capture(self, CaptureRing ring):
        """Record every frame sent and received into ``ring`` (None: stop recording).
        Attach before the loop starts: the hot path reads this without a lock."""
        self.ring = ring

    def close(self):
        """Shut the python-can bus (or close the socket) this reads. Idempotent."""
        if self.closed:
            return
        self.closed = True
        owner = self.owner
        if owner is None:
            return
        for name in ("shutdown", "close"):
            fn = getattr(owner, name, None)
            if fn is not None:
                fn()
                return

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --------------------------------------------------------------------------- raw
def _fd_of(bus):
    """The socket fd behind a python-can bus (SocketcanBus, UnixCanBus), a CanBus, a
    socket object or an int; None if there is none (virtual and other interfaces)."""
    if isinstance(bus, int):
        return bus
    inner = getattr(bus, "bus", None)          # hdfra_rt.can.bus.CanBus
    if inner is not None and not isinstance(bus, _socket.socket):
        bus = inner
    sock = getattr(bus, "socket", None)
    if isinstance(sock, _socket.socket):
        return sock.fileno()
    if isinstance(bus, _socket.socket):
        return bus.fileno()
    fileno = getattr(bus, "fileno", None)
    if fileno is not None:
        try:
            fd = fileno()
        except (NotImplementedError, OSError, ValueError, TypeError):
            return None
        return fd if isinstance(fd, int) and fd >= 0 else None
    return None


cdef class RawFrameIO(FrameIO):
    """struct can_frame on a socket fd: recvmmsg / send / sendmmsg, MSG_DONTWAIT, no GIL.

    ``bus``: the python-can bus that opened and configured the socket (SocketcanBus:
    filters, error-frame mask and timestamps are its settings; UnixCanBus: the peer
    address and handshake), an ``hdfra_rt.can.bus.CanBus`` around one, a socket, or an
    fd. The bus stays referenced (``owner``) and ``close()`` shuts it down; from now on
    only this object should read the socket. ``rx_ids``: standard ids to keep (an
    adapter filter on top of any kernel filter; None keeps all)."""

    def __cinit__(self):
        self._state = calloc(1, sizeof(hdfra_raw_state))
        if self._state == NULL:
            raise MemoryError()
        hdfra_raw_init(<hdfra_raw_state*>self._state)
        self.fd = -1

    def __dealloc__(self):
        if self._state != NULL:
            free(self._state)
            self._state = NULL

    def __init__(self, bus, rx_ids=None, CaptureRing capture=None, bint kernel_drops=True):
        fd = _fd_of(bus)
        if fd is None:
            raise ValueError(f"{type(bus).__name__} has no socket file descriptor: use PythonCanFrameIO")
        self._setup(bus, rx_ids, capture, "raw")
        self.fd = fd
        inner = getattr(bus, "bus", bus)
        peer = getattr(inner, "peer_address", None)
        self.has_peer = False
        self.connected = False
        if peer:
            raw = os.fsencode(peer)
            if hdfra_raw_set_peer(<hdfra_raw_state*>self._state, raw, len(raw)) != 0:
                raise ValueError(f"unix socket path too long ({len(raw)} bytes): {peer!r}")
            self.has_peer = True
            self.connected = bool(getattr(inner, "peer_connected", False))
        if kernel_drops:
            # the kernel then reports, with every frame, how many it dropped on this
            # socket because its receive buffer was full (a slow reader)
            try:
                _socket.socket(fileno=os.dup(fd)).setsockopt(_socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            except OSError:
                pass

    cdef int _transmit(self, const CanFrame* f) noexcept nogil:
        cdef hdfra_raw_state* s = <hdfra_raw_state*>self._state
        cdef ssize_t rc = hdfra_raw_send(s, self.fd, f, sizeof(CanFrame), self.has_peer and not self.connected)
        cdef int e
        if rc == <ssize_t>sizeof(CanFrame):
            self.c.tx_frames += 1
            self._captured_tx(f)
            return 1
        e = errno
        if e == ENOBUFS or e == EAGAIN or e == EWOULDBLOCK:
            self.c.tx_buffer_full += 1
        else:
            self.c.tx_errors += 1
            if self.connected and e != EINTR:
                # unixcan: the peer is gone (ECONNREFUSED) and the kernel dropped the
                # connection; address the peer's path from now on (it may come back)
                self.connected = False
        self.c.tx_last_errno = e
        return 0

    cdef int send_frames(self, const CanFrame* frames, int n) noexcept nogil:
        cdef hdfra_raw_state* s = <hdfra_raw_state*>self._state
        cdef int done = 0, sent = 0, k, i, chunk
        while done < n:
            chunk = n - done
            if chunk > FRAMEIO_RX_BATCH:
                chunk = FRAMEIO_RX_BATCH
            k = hdfra_raw_sendmmsg(s, self.fd, frames + done, chunk, self.has_peer and not self.connected)
            if k < 0:
                k = 0
            for i in range(k):
                self.c.tx_frames += 1
                self._captured_tx(frames + done + i)
            sent += k
            done += k
            if k < chunk:
                # frame `done` failed: one plain write counts it by its errno; go on
                sent += self._transmit(frames + done)
                done += 1
        return sent

    cdef void _on_control(self, int length) noexcept nogil:
        """unixcan handshake: a HELLO means the peer (re)bound its socket and connected
        to ours; connect back (lifts the kernel's 10-datagram queue limit on us) and ACK."""
        cdef hdfra_raw_state* s = <hdfra_raw_state*>self._state
        if length == UNIXCAN_HELLO_LEN and self.has_peer:
            self.c.peer_hellos += 1
            if hdfra_raw_connect_peer(s, self.fd) == 0:
                self.connected = True
            hdfra_raw_send(s, self.fd, &UNIXCAN_ACK_BYTE, 1, not self.connected)
        elif length == UNIXCAN_ACK_LEN and self.has_peer:
            self.c.peer_acks += 1
        else:
            self.c.rx_bad_size += 1

    cdef int recv_batch(self, CanFrame* out, int max_frames) noexcept nogil:
        cdef hdfra_raw_state* s = <hdfra_raw_state*>self._state
        cdef int got = 0, want, n, i, length, e
        cdef int rounds = 4                  # bounds the work under a flood of unwanted frames
        cdef int64_t ts
        cdef uint64_t drops = self.c.rx_kernel_drops
        cdef CanFrame* f
        if max_frames <= 0:
            return 0
        while got < max_frames and rounds > 0:
            rounds -= 1
            want = max_frames - got
            if want > FRAMEIO_RX_BATCH:
                want = FRAMEIO_RX_BATCH
            n = hdfra_raw_recv(s, self.fd, want)
            if n < 0:
                e = errno
                if e != EAGAIN and e != EWOULDBLOCK and e != EINTR:
                    self.c.rx_errors += 1
                    self.c.rx_last_errno = e
                break
            for i in range(n):
                length = hdfra_raw_len(s, i)
                if length != <int>sizeof(CanFrame) or hdfra_raw_truncated(s, i):
                    if length < <int>sizeof(CanFrame) and not hdfra_raw_truncated(s, i):
                        self._on_control(length)
                    else:
                        self.c.rx_bad_size += 1
                    continue
                ts = hdfra_raw_meta(s, i, &drops)
                f = hdfra_raw_frame(s, i)
                if self._accept(f, ts):
                    out[got] = f[0]
                    got += 1
            if n < want:
                break                        # the queue is empty
        self.c.rx_kernel_drops = drops
        self.c.rx_frames += got
        if got == max_frames and hdfra_raw_more(self.fd):
            self.c.drain_limit_hits += 1
        return got

    cdef int wait_rx(self, int64_t timeout_ns) noexcept nogil:
        return hdfra_raw_wait(self.fd, timeout_ns)


# --------------------------------------------------------------------------- python-can
cdef class PythonCanFrameIO(FrameIO):
    """python-can's send / recv(timeout=0) behind the FrameIO interface (the GIL is taken
    inside each call): ``virtual`` and every interface without a socket fd. ``bus``: a
    python-can bus or an ``hdfra_rt.can.bus.CanBus`` (its python-can bus is used; its
    own counters and capture are bypassed: this object counts and captures)."""

    def __init__(self, bus, rx_ids=None, CaptureRing capture=None):
        import can

        from .canframe import pack_frame, unpack_frame

        self._setup(bus, rx_ids, capture, "python-can")
        self.bus = getattr(bus, "bus", bus) if not hasattr(bus, "_recv_internal") else bus
        self.pack = pack_frame
        self.unpack = unpack_frame
        self.operation_error = can.CanOperationError
        self.has_pending = False

    cdef int _transmit(self, const CanFrame* f) noexcept nogil:
        return self._send_gil(f)

    cdef int _send_gil(self, const CanFrame* f) noexcept with gil:
        try:
            self.bus.send(self.unpack((<char*>f)[:sizeof(CanFrame)], is_rx=False), timeout=None)
        except self.operation_error as exc:
            code = getattr(exc, "error_code", None) or 0
            if code in (_errno.ENOBUFS, _errno.EAGAIN) or "buffer full" in str(exc).lower():
                self.c.tx_buffer_full += 1
                self.c.tx_last_errno = code or ENOBUFS
            else:
                self.c.tx_errors += 1
                self.c.tx_last_errno = code
            return 0
        except BaseException as exc:  # noqa: BLE001 - any backend failure is a counter
            self.c.tx_errors += 1
            self.c.tx_last_errno = getattr(exc, "errno", None) or 0
            return 0
        self.c.tx_frames += 1
        self._captured_tx(f)
        return 1

    cdef int _take_message(self, object msg, CanFrame* out) except -1:
        """python-can message -> CanFrame, then the common bookkeeping; 1 = a data frame."""
        cdef bytes raw
        try:
            raw = self.pack(msg)
        except ValueError:              # CAN FD or more than 8 bytes
            self.c.rx_bad_size += 1
            return 0
        memcpy(out, <char*>raw, sizeof(CanFrame))
        ts = msg.timestamp
        return self._accept(out, <int64_t>(ts * 1e9) if ts else 0)

    cdef int _recv_gil(self, CanFrame* out, int max_frames) noexcept with gil:
        cdef int got = 0
        cdef int budget = 4 * max_frames
        if self.has_pending and max_frames > 0:
            out[0] = self.pending
            self.has_pending = False
            got = 1
        try:
            while got < max_frames and budget > 0:
                budget -= 1
                msg = self.bus.recv(timeout=0)
                if msg is None:
                    break
                got += self._take_message(msg, out + got)
            else:
                if got == max_frames:
                    self.c.drain_limit_hits += 1
        except BaseException as exc:  # noqa: BLE001 - a counter, never an exception in the loop
            self.c.rx_errors += 1
            self.c.rx_last_errno = getattr(exc, "error_code", None) or getattr(exc, "errno", None) or 0
        self.c.rx_frames += got
        return got

    cdef int recv_batch(self, CanFrame* out, int max_frames) noexcept nogil:
        if max_frames <= 0:
            return 0
        return self._recv_gil(out, max_frames)

    cdef int _wait_gil(self, int64_t timeout_ns) noexcept with gil:
        import time

        if self.has_pending:
            return 1
        deadline = time.monotonic() + timeout_ns * 1e-9
        try:
            while True:
                left = deadline - time.monotonic()
                msg = self.bus.recv(timeout=max(left, 0.0))
                if msg is None:
                    return 0
                if self._take_message(msg, &self.pending):
                    self.has_pending = True
                    return 1
                if left <= 0:
                    return 0
        except BaseException as exc:  # noqa: BLE001
            self.c.rx_errors += 1
            self.c.rx_last_errno = getattr(exc, "error_code", None) or getattr(exc, "errno", None) or 0
            return 0

    cdef int wait_rx(self, int64_t timeout_ns) noexcept nogil:
        return self._wait_gil(timeout_ns)


# --------------------------------------------------------------------------- choice
def open_frame_io(bus, rx_ids=None, CaptureRing capture=None, path="auto"):
    """The FrameIO for ``bus``: raw on a socket (SocketCAN, unixcan), python-can otherwise.
    ``path``: "auto", "raw" (an error if the bus has no socket) or "python-can"."""
    if path not in ("auto", "raw", "python-can"):
        raise ValueError(f"path {path!r}: expected auto, raw or python-can")
    if path == "python-can" or (path == "auto" and _fd_of(bus) is None):
        return PythonCanFrameIO(bus, rx_ids, capture)
    return RawFrameIO(bus, rx_ids, capture)
