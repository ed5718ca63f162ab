# cython: language_level=3
"""Timing kernels for ``hdfra_rt.bench.codec``: the compiled codec called the way the
loop calls it (cimported cdef methods, nogil), timed with CLOCK_MONOTONIC per batch."""
from libc.stdint cimport uint8_t, uint32_t, int64_t
from posix.time cimport clock_gettime, timespec, CLOCK_MONOTONIC

from hdfra_rt.io_types cimport Measurement, Command
from hdfra_rt.can.codec cimport Codec, ControllerCodec, CODEC_MAX_SIGNALS, CODEC_MAX_DLC, RX_OK


cdef inline int64_t _now_ns() noexcept nogil:
    cdef timespec ts
    clock_gettime(CLOCK_MONOTONIC, &ts)
    return <int64_t>ts.tv_sec * 1000000000 + ts.tv_nsec


def time_decode(Codec codec, const uint32_t[::1] ids, const uint8_t[:, ::1] data,
                const int[::1] dlc, double[::1] out_ns):
    """Each batch decodes all frames once; out_ns[b] = ns per frame. Returns the number
    of frames not accepted (must be 0: the bench measures the accepting path)."""
    cdef Py_ssize_t b, i, n = ids.shape[0]
    cdef double vals[CODEC_MAX_SIGNALS]
    cdef int k
    cdef long bad = 0
    cdef int64_t t0
    with nogil:
        for b in range(out_ns.shape[0]):
            t0 = _now_ns()
            for i in range(n):
                if codec.decode_c(ids[i], &data[i, 0], dlc[i], vals, &k) != RX_OK:
                    bad += 1
            out_ns[b] = <double>(_now_ns() - t0) / n
    return bad


def time_decode_into(ControllerCodec codec, const uint32_t[::1] ids, const uint8_t[:, ::1] data,
                     const int[::1] dlc, double[::1] out_ns):
    cdef Py_ssize_t b, i, n = ids.shape[0]
    cdef Measurement meas
    cdef long bad = 0
    cdef int64_t t0
    meas.fresh_mask = 0
    with nogil:
        for b in range(out_ns.shape[0]):
            t0 = _now_ns()
            for i in range(n):
                if codec.decode_into(&meas, ids[i], &data[i, 0], dlc[i]) != RX_OK:
                    bad += 1
            out_ns[b] = <double>(_now_ns() - t0) / n
    return bad


def time_encode(Codec codec, const int[::1] msg_index, const double[:, ::1] values,
                double[::1] out_ns):
    """Each batch encodes every row once (alive counter and CRC applied)."""
    cdef Py_ssize_t b, i, n = msg_index.shape[0]
    cdef uint8_t out[CODEC_MAX_DLC]
    cdef long bad = 0
    cdef int64_t t0
    with nogil:
        for b in range(out_ns.shape[0]):
            t0 = _now_ns()
            for i in range(n):
                if codec.encode_c(msg_index[i], &values[i, 0], out) != RX_OK:
                    bad += 1
            out_ns[b] = <double>(_now_ns() - t0) / n
    return bad


def time_substep(ControllerCodec codec, const uint32_t[:, ::1] ids, const uint8_t[:, :, ::1] data,
                 const int[:, ::1] dlc, const int[::1] tx_frames, double[::1] currents, double[::1] out_ns):
    """One batch = one fast substep: clear freshness, decode_into every input frame of
    the substep (row b % rows, so alive counters stay in sequence), then encode SYNC
    and the Command frames ``tx_frames`` (the profile's setpoint frames of that
    substep). out_ns[b] = ns for the whole substep."""
    cdef Py_ssize_t b, i, r, rows = ids.shape[0], n = ids.shape[1], ntx = tx_frames.shape[0]
    cdef Measurement meas
    cdef Command cmd
    cdef uint8_t out_sync[CODEC_MAX_DLC]
    cdef uint8_t out_sp[CODEC_MAX_DLC]
    cdef long bad = 0
    cdef int64_t t0
    for i in range(3):
        cmd.valve_current_a[i] = currents[i]
        cmd.control_word[i] = 7
    with nogil:
        for b in range(out_ns.shape[0]):
            r = b % rows
            t0 = _now_ns()
            meas.fresh_mask = 0
            for i in range(n):
                if codec.decode_into(&meas, ids[r, i], &data[r, i, 0], dlc[r, i]) != RX_OK:
                    bad += 1
            if codec.encode_sync(<uint8_t>(b % 240 + 1), out_sync) != RX_OK:
                bad += 1
            for i in range(ntx):
                if codec.encode_frame(tx_frames[i], &cmd, out_sp) != RX_OK:
                    bad += 1
            out_ns[b] = <double>(_now_ns() - t0)
    return bad
