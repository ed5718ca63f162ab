# The contract of the real-time loop: the per-substep timing record, the clock, the
# record ring and the cycle-worker base class. Declared once here; a compiled worker
# does `from hdfra_rt.rt.loop cimport CycleWorker, TimingRecord, Clock` and overrides
# `substep`. See docs/timing_log.md (record layout) and hdfra_rt/rt/__init__.py.
from libc.stdint cimport int64_t, uint64_t, int32_t, uint32_t, uint16_t, uint8_t

# TimingRecord.flags bits. Bits 5..7 (FLAG_WORKER_0..2) are free for the worker.
cdef enum RecordFlag:
    FLAG_WORKER_ERROR = 1     # the worker returned < 0 (exception / fault)
    FLAG_WORKER_STOP = 2      # the worker returned > 0 (asked for a clean stop)
    FLAG_TIMER_LATE = 4       # the timer woke after the deadline: the spin tail did not cover it
    FLAG_RING_FULL = 8        # the writer lagged a full ring behind (drop policy): records lost
    FLAG_FIRST = 16           # first cycle of the run
    FLAG_WORKER_0 = 32
    FLAG_WORKER_1 = 64
    FLAG_WORKER_2 = 128

# Why FixedStepLoop.run() returned.
cdef enum StopReason:
    STOP_NONE = 0
    STOP_DONE = 1             # duration elapsed or cycle budget used
    STOP_SIGNAL = 2           # SIGINT / SIGTERM (C handler installed by the runtime)
    STOP_REQUEST = 3          # request_stop() from another thread
    STOP_WORKER = 4           # the worker returned > 0
    STOP_ERROR = 5            # the worker returned < 0

# One record per executed substep, 80 bytes, natural alignment (no padding), written
# to the file little-endian exactly as in memory. Times are CLOCK_MONOTONIC ns (or the
# simulated clock's ns). Field order must match hdfra_rt.rt.timing_log.RECORD_DTYPE.
cdef struct TimingRecord:
    uint64_t seq              # record number, 0.. (gaps only if records were lost)
    uint64_t cycle            # substep grid index n: t_sched = start + n*period (skipped periods leave gaps)
    int64_t t_sched_ns        # absolute deadline of this substep
    int64_t t_wake_ns         # first clock read at/after the deadline (after sleep + spin)
    int64_t t_drained_ns      # worker: bus drained (SYNC sent, rx queue empty), 0 = not reported
    int64_t t_done_ns         # worker: compute done (setpoints ready), loop fills t_end if 0
    int64_t t_end_ns          # loop: worker returned (setpoints sent), used for overrun detection
    uint32_t major            # major cycle index = cycle // substeps
    int32_t worker_rc         # worker return code
    uint16_t substep          # substep within the major cycle = cycle % substeps
    uint16_t frames_sent
    uint16_t frames_received
    uint16_t frames_rejected
    int32_t timer_wake_rel_ns # when clock_nanosleep returned, relative to the deadline (saturated)
    uint16_t skipped          # overrun: periods skipped after this cycle (saturated at 65535)
    uint8_t overrun           # 1 if t_end > next deadline
    uint8_t flags             # RecordFlag bits


cdef class Clock:
    cdef int64_t c_now_ns(self) noexcept nogil
    # Sleep until deadline_ns: absolute timer to (deadline - spin_ns), then spin to the
    # deadline. Stores when the timer returned in timer_wake_ns, returns the wake time.
    # Returns early (before the deadline) only when a stop signal arrived.
    cdef int64_t c_sleep_until(self, int64_t deadline_ns, int64_t spin_ns,
                               int64_t* timer_wake_ns) noexcept nogil


cdef class MonotonicClock(Clock):
    pass


cdef class SimClock(Clock):
    cdef int64_t t_ns
    cdef int64_t wake_latency_ns


cdef class RecordRing:
    cdef object array                 # numpy structured array (RECORD_DTYPE), owns the memory
    cdef TimingRecord* base
    cdef uint64_t capacity            # power of two
    cdef uint64_t mask
    cdef uint64_t head                # records published (atomic, loop -> writer)
    cdef uint64_t tail                # records consumed (atomic, writer -> loop)
    cdef TimingRecord* slot(self, uint64_t seq) noexcept nogil


cdef class CycleWorker:
    cdef readonly Clock clock         # set by attach(); use clock.c_now_ns() for timestamps
    cdef readonly object schedule     # hdfra_rt.rt.schedule.Schedule, set by attach()
    cdef readonly int64_t period_ns
    cdef readonly int substeps
    # One substep. Called right after the deadline with rec.seq/cycle/major/substep/
    # t_sched_ns/t_wake_ns filled and the rest zero. Send SYNC first, drain the bus,
    # decode, step, encode, send. Fill frames_* and t_drained_ns/t_done_ns.
    # Return 0 to continue, > 0 for a clean stop, < 0 for an error (-> safe_stop).
    # Never raise, sleep or allocate here; take the GIL (`with gil:`) only for python-can.
    cdef int substep(self, TimingRecord* rec) noexcept nogil


cdef class PyWorkerAdapter(CycleWorker):
    cdef readonly object target
    cdef public object error
    cdef double period_s
    cdef int call(self, TimingRecord* rec) noexcept
