# The loop's one frame I/O interface, at C level: the Linux `struct can_frame`, the
# counters, the capture ring and the FrameIO base class with its two implementations
# (RawFrameIO: struct can_frame on a socket fd, no GIL; PythonCanFrameIO: python-can,
# GIL taken inside). Declared once here; a compiled worker does
#     from hdfra_rt.can.frameio cimport FrameIO, CanFrame
# and calls io.send(...) / io.recv_batch(...) inside its nogil substep. docs/can.md.
from libc.stdint cimport uint8_t, uint32_t, uint64_t, int64_t, int32_t

cdef extern from "<linux/can.h>":
    # the 16-byte classic CAN frame of SocketCAN's CAN_RAW (and of the unixcan transport):
    # u32 can_id (11/29-bit id | CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG), u8 len
    # (payload 0..8), u8 __pad, u8 __res0, u8 len8_dlc, u8 data[8]
    cdef struct can_frame:
        uint32_t can_id
        uint8_t len
        uint8_t len8_dlc
        uint8_t data[8]
ctypedef can_frame CanFrame

# Error-frame classes (linux/can/error.h: the class bits of can_id, bit i = index i) as
# indices into FrameIOCounters.error_class; the names are hdfra_rt.can.bus._ERROR_CLASSES.
cdef enum:
    N_ERROR_CLASSES = 10          # 9 classes + "unspecified" (class bits all zero)
    ERR_UNSPECIFIED = 9
    FRAMEIO_RX_BATCH = 64         # frames per recvmmsg/sendmmsg call (preallocated)

cdef enum CaptureDirection:
    CAPTURE_RX = 0
    CAPTURE_TX = 1

# Everything a FrameIO counts; never an exception on the hot path. Readable from Python
# (FrameIO.counters()) and from C (io.c.<field>).
cdef struct FrameIOCounters:
    uint64_t tx_frames            # frames handed to the kernel / python-can
    uint64_t tx_buffer_full       # ENOBUFS (device queue full) or EAGAIN (socket buffer / peer queue full)
    uint64_t tx_errors            # any other send failure (ENETDOWN, ECONNREFUSED: peer gone, EINVAL ...)
    int32_t tx_last_errno
    int32_t rx_last_errno
    uint64_t rx_frames            # data frames returned by recv_batch
    uint64_t rx_filtered          # dropped by the adapter's id table
    uint64_t rx_remote            # remote frames (not used by the protocol)
    uint64_t rx_errors            # read failures other than "nothing there"
    uint64_t rx_bad_size          # datagrams that are not one struct can_frame (CAN FD MTU, truncated)
    uint64_t rx_kernel_drops      # frames the kernel dropped on this socket (SO_RXQ_OVFL: receive buffer full)
    uint64_t rx_error_frames
    uint64_t error_class[N_ERROR_CLASSES]
    uint64_t bus_off
    uint64_t error_passive        # controller error-passive (rx or tx)
    uint64_t rx_overflow          # controller reported an RX overflow (frames lost in the CAN controller)
    uint64_t tx_overflow
    uint64_t drain_limit_hits     # recv_batch stopped at max_frames with frames left
    uint64_t capture_dropped      # capture ring full: entries not recorded (the loop never waits)
    uint64_t peer_hellos          # unixcan: handshakes answered (the peer (re)appeared)
    uint64_t peer_acks

# One captured frame: when, which way, what (32 bytes).
cdef struct CaptureEntry:
    int64_t t_ns                  # CLOCK_REALTIME ns (candump timestamps are wall clock)
    uint8_t direction             # CaptureDirection
    uint8_t pad[7]
    CanFrame frame


cdef class CaptureRing:
    """Single-producer (the loop) / single-consumer (a Python thread) ring of frames."""
    cdef object array             # numpy structured array (CAPTURE_DTYPE), owns the memory
    cdef CaptureEntry* base
    cdef uint64_t capacity        # power of two
    cdef uint64_t mask
    cdef uint64_t head            # entries published (atomic, loop -> reader)
    cdef uint64_t tail            # entries consumed (atomic, reader -> loop)
    cdef uint64_t dropped
    cdef bint push(self, int64_t t_ns, uint8_t direction, const CanFrame* f) noexcept nogil


cdef class FrameIO:
    cdef FrameIOCounters c
    cdef CaptureRing ring         # None: no capture
    cdef uint8_t wanted[2048]     # adapter filter on standard ids (used when `filtering`)
    cdef bint filtering
    cdef readonly object owner    # the python-can bus (or socket) this reads: kept alive, shut down by close()
    cdef readonly str path        # "raw" or "python-can"
    cdef bint closed
    cdef void _setup(self, object owner, object rx_ids, CaptureRing ring, str path) except *
    # Send one data frame (can_id may carry CAN_EFF_FLAG/CAN_RTR_FLAG/CAN_ERR_FLAG).
    # 1 = queued, 0 = not sent (counted: tx_buffer_full or tx_errors). Never blocks.
    cdef int send(self, uint32_t can_id, const uint8_t* data, int dlc) noexcept nogil
    # One prepared frame out (the implementation's part of send/send_frames).
    cdef int _transmit(self, const CanFrame* f) noexcept nogil
    # Send n prepared frames; returns how many were queued (the others are counted).
    cdef int send_frames(self, const CanFrame* frames, int n) noexcept nogil
    # Up to max_frames data frames received since the last call, without waiting.
    # Error frames are counted and classified, remote/unwanted frames counted, none returned.
    cdef int recv_batch(self, CanFrame* out, int max_frames) noexcept nogil
    # Wait up to timeout_ns for something to read: 1 readable, 0 timeout (or a signal).
    cdef int wait_rx(self, int64_t timeout_ns) noexcept nogil
    # Bookkeeping of one received frame (capture, classification, filter): 1 = a data frame for the caller.
    cdef int _accept(self, const CanFrame* f, int64_t t_ns) noexcept nogil
    cdef void _count_error_frame(self, const CanFrame* f) noexcept nogil
    cdef void _captured_tx(self, const CanFrame* f) noexcept nogil


cdef class RawFrameIO(FrameIO):
    cdef readonly int fd
    cdef void* _state             # RawState (frameio.pyx): preallocated mmsghdr/iovec/frames/control buffers
    cdef readonly bint connected  # unixcan: connected to the peer (send() instead of sendto())
    cdef bint has_peer            # unixcan: a peer address is known (sendto / handshake)
    cdef void _on_control(self, int length) noexcept nogil


cdef class PythonCanFrameIO(FrameIO):
    cdef object bus               # the python-can BusABC
    cdef object pack                # hdfra_rt.can.canframe.pack_frame / unpack_frame
    cdef object unpack
    cdef object operation_error
    cdef CanFrame pending         # one data frame taken by wait_rx, returned first by recv_batch
    cdef bint has_pending
    cdef int _send_gil(self, const CanFrame* f) noexcept with gil
    cdef int _recv_gil(self, CanFrame* out, int max_frames) noexcept with gil
    cdef int _wait_gil(self, int64_t timeout_ns) noexcept with gil
    cdef int _take_message(self, object msg, CanFrame* out) except -1
