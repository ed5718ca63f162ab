# cython: language_level=3
"""SyntheticWorker: a compiled cycle worker doing representative work.

Per substep: send SYNC (0x080, 1-byte counter) and drain the bus with recv(timeout=0)
(GIL held: python-can), then a compiled busy computation of about busy_us without the
GIL (stands in for the controller step), then optionally one setpoint frame and, on a
virtual bus, an in-process "plant" that answers each SYNC with `respond` frames which
the next substep drains. It is the loop bench's default worker and the `run --worker
synthetic` bring-up worker (SYNC + drain only, no setpoints, on a real bus).

It is also the worked example of a compiled worker for the lead: cimport CycleWorker
and TimingRecord from hdfra_rt/rt/loop.pxd, override substep().
"""
from libc.math cimport sin, cos
from libc.stdint cimport int64_t, uint16_t

from hdfra_rt.rt.loop cimport CycleWorker, TimingRecord, Clock

SYNC_ID = 0x080
NMT_ID = 0x000


cdef double _busy(long iters, double x) noexcept nogil:
    cdef long i
    for i in range(iters):
        x = x * 0.999999 + 1e-3 * sin(x) * cos(0.5 * x)
    return x


cdef class SyntheticWorker(CycleWorker):
    cdef object bus
    cdef object plant_bus
    cdef object sync_msg
    cdef object setpoint_msg
    cdef list responses
    cdef readonly long busy_iters
    cdef readonly double busy_us
    cdef double sink
    cdef readonly bint send_setpoints
    cdef readonly long total_sent
    cdef readonly long total_received
    cdef readonly long errors
    cdef readonly int sync_counter
    cdef public list safe_frames
    cdef readonly bint stopped
    cdef public object last_error

    def __init__(self, bus=None, double busy_us=8.0, plant_bus=None, int respond=3,
                 bint send_setpoints=True):
        self.bus = bus
        self.plant_bus = plant_bus
        self.busy_us = busy_us
        self.send_setpoints = send_setpoints
        self.responses = []
        self.safe_frames = []
        import can
        self.sync_msg = can.Message(arbitration_id=SYNC_ID, is_extended_id=False, data=[0])
        self.setpoint_msg = can.Message(arbitration_id=0x201, is_extended_id=False,
                                        data=[0, 0, 0, 0, 0, 0, 0, 0])
        for node in range(1, respond + 1):
            self.responses.append(can.Message(arbitration_id=0x180 + node, is_extended_id=False,
                                              data=[node, 0, 0, 0, 0, 0, 0, 0]))

    def attach(self, Clock clock, schedule):
        CycleWorker.attach(self, clock, schedule)
        self.calibrate()

    def calibrate(self, int rounds=5):
        """Size the busy computation to busy_us (best of a few timed runs)."""
        import time
        cdef long iters = 2000
        cdef double best = 1e30
        cdef int k
        self.sink = _busy(iters, 0.3)  # warm up
        for k in range(rounds):
            t0 = time.perf_counter_ns()
            self.sink = _busy(iters, self.sink)
            dt = time.perf_counter_ns() - t0
            if dt < best:
                best = dt
        per_iter_ns = best / iters
        self.busy_iters = max(0, <long>(self.busy_us * 1e3 / per_iter_ns)) if self.busy_us > 0 else 0
        return self.busy_iters

    cdef int substep(self, TimingRecord* rec) noexcept nogil:
        cdef int rc
        with gil:
            rc = self._io_in(rec)
        if rc < 0:
            return rc
        rec.t_drained_ns = self.clock.c_now_ns()
        self.sink = _busy(self.busy_iters, self.sink)
        rec.t_done_ns = self.clock.c_now_ns()
        with gil:
            rc = self._io_out(rec)
        return rc

    cdef int _io_in(self, TimingRecord* rec) noexcept:
        cdef int n = 0
        try:
            if self.bus is None:
                return 0
            self.sync_counter = (self.sync_counter % 240) + 1
            self.sync_msg.data[0] = self.sync_counter
            self.bus.send(self.sync_msg)
            rec.frames_sent += 1
            while True:
                msg = self.bus.recv(0.0)
                if msg is None:
                    break
                n += 1
            rec.frames_received = <uint16_t>(n if n < 65535 else 65535)
            self.total_received += n
            self.total_sent += 1
            return 0
        except BaseException as exc:  # noqa: B036
            self.last_error = exc
            self.errors += 1
            return -1

    cdef int _io_out(self, TimingRecord* rec) noexcept:
        try:
            if self.bus is None:
                return 0
            if self.send_setpoints:
                self.bus.send(self.setpoint_msg)
                rec.frames_sent += 1
                self.total_sent += 1
            if self.plant_bus is not None:
                got_sync = False
                while True:
                    msg = self.plant_bus.recv(0.0)
                    if msg is None:
                        break
                    if msg.arbitration_id == SYNC_ID:
                        got_sync = True
                if got_sync:
                    for m in self.responses:
                        self.plant_bus.send(m)
            return 0
        except BaseException as exc:  # noqa: B036
            self.last_error = exc
            self.errors += 1
            return -1

    def safe_stop(self):
        """Zero setpoint, then NMT stop (all nodes); recorded in safe_frames."""
        if self.stopped:
            return
        self.stopped = True
        import can
        frames = [
            can.Message(arbitration_id=0x201, is_extended_id=False, data=[0] * 8),
            can.Message(arbitration_id=NMT_ID, is_extended_id=False, data=[0x02, 0x00]),
        ]
        if not self.send_setpoints:
            frames = frames[1:]
        for m in frames:
            if self.bus is not None:
                self.bus.send(m)
            self.safe_frames.append(m)

    def progress_fields(self):
        return {"tx": str(self.total_sent), "rx": str(self.total_received),
                "bus errors": str(self.errors)}
