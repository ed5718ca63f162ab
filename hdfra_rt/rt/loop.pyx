# cython: language_level=3
"""The fixed-step real-time loop (absolute deadlines, spin tail, overrun skipping).

Everything between two deadlines runs without the GIL: the absolute sleep
(clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)), the spin tail, the record
bookkeeping and the ring publication. A compiled CycleWorker keeps the GIL released for
its compiled parts and takes it only around python-can calls; the Python adapter holds
it for the whole worker call.

Overruns are handled like ros2_control's controller manager: when a cycle ends after
the next deadline, the missed deadlines are skipped (ceil(late/period) of them) and the
loop stays on its grid start + n*period; it never runs the missed periods in a burst.
"""
import collections

cimport cython
from libc.errno cimport EINTR
from libc.stdint cimport int64_t, uint64_t, int32_t, uint32_t, uint16_t, uint8_t
from libc.string cimport memset
from posix.time cimport clock_gettime, clock_nanosleep, timespec, CLOCK_MONOTONIC, TIMER_ABSTIME

import numpy as np

cdef extern from *:
    """
    #include <signal.h>
    #include <string.h>
    #include <stdint.h>
    static volatile sig_atomic_t hdfra_stop_signal = 0;
    static struct sigaction hdfra_old_int, hdfra_old_term;
    static int hdfra_installed = 0;
    static void hdfra_on_signal(int signo) { hdfra_stop_signal = signo; }
    static int hdfra_install_signals(void) {
        struct sigaction sa;
        memset(&sa, 0, sizeof sa);
        sa.sa_handler = hdfra_on_signal;
        sigemptyset(&sa.sa_mask);
        sa.sa_flags = 0;  /* no SA_RESTART: a signal interrupts clock_nanosleep */
        if (hdfra_installed) return 0;
        if (sigaction(SIGINT, &sa, &hdfra_old_int) != 0) return -1;
        if (sigaction(SIGTERM, &sa, &hdfra_old_term) != 0) {
            sigaction(SIGINT, &hdfra_old_int, NULL);
            return -1;
        }
        hdfra_installed = 1;
        return 0;
    }
    static int hdfra_restore_signals(void) {
        if (!hdfra_installed) return 0;
        sigaction(SIGINT, &hdfra_old_int, NULL);
        sigaction(SIGTERM, &hdfra_old_term, NULL);
        hdfra_installed = 0;
        return 0;
    }
    static inline uint64_t hdfra_load_acquire(uint64_t *p) { return __atomic_load_n(p, __ATOMIC_ACQUIRE); }
    static inline void hdfra_store_release(uint64_t *p, uint64_t v) { __atomic_store_n(p, v, __ATOMIC_RELEASE); }
    static inline void hdfra_cpu_relax(void) {
    #if defined(__x86_64__) || defined(__i386__)
        __builtin_ia32_pause();
    #elif defined(__aarch64__)
        __asm__ __volatile__("yield");
    #endif
    }
    """
    int hdfra_stop_signal
    int hdfra_install_signals() nogil
    int hdfra_restore_signals() nogil
    uint64_t hdfra_load_acquire(uint64_t* p) noexcept nogil
    void hdfra_store_release(uint64_t* p, uint64_t v) noexcept nogil
    void hdfra_cpu_relax() noexcept nogil

STOP_REASONS = {
    STOP_NONE: "none",
    STOP_DONE: "done",
    STOP_SIGNAL: "signal",
    STOP_REQUEST: "request",
    STOP_WORKER: "worker-stop",
    STOP_ERROR: "worker-error",
}

FLAGS = {
    "worker_error": FLAG_WORKER_ERROR,
    "worker_stop": FLAG_WORKER_STOP,
    "timer_late": FLAG_TIMER_LATE,
    "ring_full": FLAG_RING_FULL,
    "first": FLAG_FIRST,
    "worker_0": FLAG_WORKER_0,
    "worker_1": FLAG_WORKER_1,
    "worker_2": FLAG_WORKER_2,
}

RECORD_SIZE = sizeof(TimingRecord)


def record_layout():
    """{field: byte offset} of the C TimingRecord (tests compare it with RECORD_DTYPE)."""
    cdef TimingRecord r
    cdef char* b = <char*>&r
    return {
        "seq": <char*>&r.seq - b, "cycle": <char*>&r.cycle - b,
        "t_sched_ns": <char*>&r.t_sched_ns - b, "t_wake_ns": <char*>&r.t_wake_ns - b,
        "t_drained_ns": <char*>&r.t_drained_ns - b, "t_done_ns": <char*>&r.t_done_ns - b,
        "t_end_ns": <char*>&r.t_end_ns - b, "major": <char*>&r.major - b,
        "worker_rc": <char*>&r.worker_rc - b, "substep": <char*>&r.substep - b,
        "frames_sent": <char*>&r.frames_sent - b, "frames_received": <char*>&r.frames_received - b,
        "frames_rejected": <char*>&r.frames_rejected - b,
        "timer_wake_rel_ns": <char*>&r.timer_wake_rel_ns - b, "skipped": <char*>&r.skipped - b,
        "overrun": <char*>&r.overrun - b, "flags": <char*>&r.flags - b,
    }

StepResult = collections.namedtuple(
    "StepResult",
    ["frames_sent", "frames_received", "frames_rejected", "t_drained_ns", "t_done_ns", "rc"],
    defaults=(0, 0, 0, 0, 0, 0),
)
StepResult.__doc__ = """What a Python worker's io_and_step() may return (or None).

t_drained_ns / t_done_ns are clock.now_ns() readings (0 = not reported); rc: 0
continue, > 0 clean stop, < 0 error."""


# --------------------------------------------------------------------------- signals
def install_signal_handlers():
    """Route SIGINT/SIGTERM to a C flag the loop checks every cycle (and that wakes
    the sleep). Python's handlers are saved and put back by restore_signal_handlers()."""
    clear_stop_signal()
    if hdfra_install_signals() != 0:
        raise OSError("sigaction failed")


def restore_signal_handlers():
    hdfra_restore_signals()


def pending_stop_signal():
    """The signal number that stopped (or will stop) the loop, 0 if none."""
    return hdfra_stop_signal


def clear_stop_signal():
    global hdfra_stop_signal
    hdfra_stop_signal = 0


# --------------------------------------------------------------------------- clocks
cdef inline int64_t _ts_ns(timespec* ts) noexcept nogil:
    return <int64_t>ts.tv_sec * 1000000000 + ts.tv_nsec


cdef class Clock:
    """Base clock. Subclasses: MonotonicClock (real), SimClock (tests)."""
    name = "abstract"

    cdef int64_t c_now_ns(self) noexcept nogil:
        return 0

    cdef int64_t c_sleep_until(self, int64_t deadline_ns, int64_t spin_ns,
                               int64_t* timer_wake_ns) noexcept nogil:
        timer_wake_ns[0] = deadline_ns
        return deadline_ns

    def now_ns(self):
        """Current time in ns."""
        return self.c_now_ns()

    def sleep_until(self, int64_t deadline_ns, int64_t spin_ns=0):
        """Python wrapper: returns (wake_ns, timer_wake_ns)."""
        cdef int64_t tw = 0, w
        with nogil:
            w = self.c_sleep_until(deadline_ns, spin_ns, &tw)
        return w, tw


cdef class MonotonicClock(Clock):
    """CLOCK_MONOTONIC; absolute clock_nanosleep to (deadline - spin), then a spin."""
    name = "CLOCK_MONOTONIC"

    cdef int64_t c_now_ns(self) noexcept nogil:
        cdef timespec ts
        clock_gettime(CLOCK_MONOTONIC, &ts)
        return _ts_ns(&ts)

    cdef int64_t c_sleep_until(self, int64_t deadline_ns, int64_t spin_ns,
                               int64_t* timer_wake_ns) noexcept nogil:
        cdef timespec ts
        cdef int64_t target = deadline_ns - (spin_ns if spin_ns > 0 else 0)
        cdef int64_t now = self.c_now_ns()
        cdef int rc
        if now < target:
            ts.tv_sec = target // 1000000000
            ts.tv_nsec = target % 1000000000
            while True:
                rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL)
                if rc == EINTR and hdfra_stop_signal == 0:
                    continue
                break
            now = self.c_now_ns()
        timer_wake_ns[0] = now
        while now < deadline_ns:
            if hdfra_stop_signal != 0:
                return now
            hdfra_cpu_relax()
            now = self.c_now_ns()
        return now


cdef class SimClock(Clock):
    """Simulated clock: sleeping jumps to the deadline (plus wake_latency_ns); time
    otherwise moves only through advance(). Deterministic, instant."""
    name = "simulated"

    def __init__(self, int64_t start_ns=1_000_000_000, int64_t wake_latency_ns=0):
        self.t_ns = start_ns
        self.wake_latency_ns = wake_latency_ns

    cdef int64_t c_now_ns(self) noexcept nogil:
        return self.t_ns

    cdef int64_t c_sleep_until(self, int64_t deadline_ns, int64_t spin_ns,
                               int64_t* timer_wake_ns) noexcept nogil:
        cdef int64_t target = deadline_ns - (spin_ns if spin_ns > 0 else 0)
        if self.t_ns < target:
            self.t_ns = target
        timer_wake_ns[0] = self.t_ns + self.wake_latency_ns
        if self.t_ns < deadline_ns:
            self.t_ns = deadline_ns
        self.t_ns += self.wake_latency_ns
        return self.t_ns

    def advance(self, int64_t ns):
        """Let simulated time pass (e.g. a worker's compute duration)."""
        if ns < 0:
            raise ValueError("time cannot go backwards")
        self.t_ns += ns

    property wake_latency_ns:
        def __get__(self):
            return self.wake_latency_ns

        def __set__(self, int64_t value):
            self.wake_latency_ns = value


# --------------------------------------------------------------------------- ring
cdef class RecordRing:
    """Preallocated single-producer (loop) / single-consumer (writer) record ring."""

    def __init__(self, capacity=1 << 16, dtype=None):
        cdef uint64_t cap = 1
        if capacity < 2:
            raise ValueError("ring capacity must be >= 2")
        while cap < <uint64_t>capacity:
            cap <<= 1
        if dtype is None:
            from hdfra_rt.rt.timing_log import RECORD_DTYPE as dtype
        if dtype.itemsize != sizeof(TimingRecord):
            raise RuntimeError(
                f"RECORD_DTYPE itemsize {dtype.itemsize} != sizeof(TimingRecord) {sizeof(TimingRecord)}")
        self.array = np.zeros(cap, dtype=dtype)  # touched now: no page faults in the loop
        cdef uint64_t addr = self.array.ctypes.data
        self.base = <TimingRecord*>addr
        self.capacity = cap
        self.mask = cap - 1
        self.head = 0
        self.tail = 0

    cdef TimingRecord* slot(self, uint64_t seq) noexcept nogil:
        return self.base + (seq & self.mask)

    @property
    def capacity(self):
        return self.capacity

    @property
    def head(self):
        """Records published by the loop so far."""
        return hdfra_load_acquire(&self.head)

    @property
    def tail(self):
        return hdfra_load_acquire(&self.tail)

    def consume(self, uint64_t upto):
        """Writer: records below `upto` are safely copied; the loop may reuse them."""
        hdfra_store_release(&self.tail, upto)

    def copy(self, uint64_t start, uint64_t stop):
        """Copy records [start, stop) (by seq) out of the ring, handling wrap-around."""
        cdef uint64_t n = stop - start
        if stop < start or n > self.capacity:
            raise ValueError("range larger than the ring")
        i0 = start & self.mask
        i1 = i0 + n
        if i1 <= self.capacity:
            return self.array[i0:i1].copy()
        return np.concatenate((self.array[i0:], self.array[: i1 - self.capacity]))


# --------------------------------------------------------------------------- workers
cdef class CycleWorker:
    """Base class of a cycle worker (compiled). Override `cdef int substep(self,
    TimingRecord* rec) noexcept nogil`; optionally attach() (preallocate, call super),
    safe_stop() and progress_fields(). The base substep does nothing (returns 0)."""

    def attach(self, Clock clock, schedule):
        """Called once before the first cycle: keep the clock, preallocate everything."""
        self.clock = clock
        self.schedule = schedule
        self.period_ns = schedule.substep_ns
        self.substeps = schedule.substeps

    cdef int substep(self, TimingRecord* rec) noexcept nogil:
        return 0

    def safe_stop(self):
        """Called once after the last cycle (stop, signal or error): command the safe
        state (zero valve currents, disable amplifiers, NMT stop). Must not raise if
        possible; a raised exception is reported after the log is closed."""
        return None

    def progress_fields(self):
        """Short strings for the progress line (e.g. node states). Called from another
        thread at ~2 Hz: read plain counters/attributes only, never touch the bus."""
        return {}

    def run_substep(self, uint64_t cycle=0, int64_t t_sched_ns=0):
        """Test helper: run one substep outside the loop; returns the record as a dict."""
        cdef TimingRecord rec
        memset(&rec, 0, sizeof(TimingRecord))
        rec.cycle = cycle
        if self.substeps > 0:
            rec.major = <uint32_t>(cycle // self.substeps)
            rec.substep = <uint16_t>(cycle % self.substeps)
        rec.t_sched_ns = t_sched_ns
        rec.t_wake_ns = t_sched_ns
        rc = self.substep(&rec)
        rec.worker_rc = rc
        return rec


cdef inline uint16_t _sat16(object v):
    cdef long x = int(v)
    if x < 0:
        return 0
    if x > 65535:
        return 65535
    return <uint16_t>x


cdef class PyWorkerAdapter(CycleWorker):
    """Runs a Python worker object inside the loop (holds the GIL for the call).

    The target implements io_and_step(substep_index, major_index, t_sched_s) returning
    None, a StepResult or a tuple in StepResult's field order; t_sched_s is the
    scheduled time since the loop start (cycle * substep period, exact). Optional:
    attach(clock, schedule), safe_stop(), progress_fields(). An exception stops the
    loop (safe_stop runs) and is re-raised by the runtime after the log is closed."""

    def __init__(self, target):
        if not callable(getattr(target, "io_and_step", None)):
            raise TypeError(f"{type(target).__name__} has no io_and_step()")
        self.target = target
        self.error = None

    def attach(self, Clock clock, schedule):
        CycleWorker.attach(self, clock, schedule)
        self.period_s = schedule.substep_ns * 1e-9
        fn = getattr(self.target, "attach", None)
        if fn is not None:
            fn(clock, schedule)

    def safe_stop(self):
        fn = getattr(self.target, "safe_stop", None)
        if fn is not None:
            return fn()
        return None

    def progress_fields(self):
        fn = getattr(self.target, "progress_fields", None)
        return fn() if fn is not None else {}

    cdef int substep(self, TimingRecord* rec) noexcept nogil:
        with gil:
            return self.call(rec)

    cdef int call(self, TimingRecord* rec) noexcept:
        cdef int rc = 0
        cdef Py_ssize_t n
        try:
            res = self.target.io_and_step(rec.substep, rec.major, rec.cycle * self.period_s)
            if res is None:
                return 0
            n = len(res)
            if n > 0:
                rec.frames_sent = _sat16(res[0])
            if n > 1:
                rec.frames_received = _sat16(res[1])
            if n > 2:
                rec.frames_rejected = _sat16(res[2])
            if n > 3:
                rec.t_drained_ns = int(res[3])
            if n > 4:
                rec.t_done_ns = int(res[4])
            if n > 5:
                rc = int(res[5])
            return rc
        except BaseException as exc:  # noqa: B036 - everything becomes a flag here
            self.error = exc
            return -1


# --------------------------------------------------------------------------- loop
cdef class FixedStepLoop:
    """The fixed-step loop. Construct, then run(start_ns) (blocks, GIL released).

    Counters are readable from other threads while it runs (display only)."""
    cdef Clock clock
    cdef CycleWorker worker
    cdef RecordRing ring
    cdef readonly int64_t period_ns
    cdef readonly int substeps
    cdef readonly int64_t spin_ns
    cdef readonly uint64_t max_records
    cdef readonly int64_t duration_ns
    cdef readonly bint block_when_full
    cdef readonly int64_t start_ns
    cdef readonly uint64_t records
    cdef readonly uint64_t cycle
    cdef readonly uint64_t overruns
    cdef readonly uint64_t skipped_periods
    cdef readonly uint64_t ring_full
    cdef readonly int64_t max_wake_latency_ns
    cdef readonly int64_t max_busy_ns
    cdef int64_t window_wake_ns
    cdef int64_t window_busy_ns
    cdef readonly int stop_code
    cdef readonly int stop_signal
    cdef int stop_requested
    cdef readonly bint running

    def __init__(self, Clock clock not None, CycleWorker worker not None, RecordRing ring not None,
                 int64_t period_ns, int substeps=1, int64_t spin_ns=0, uint64_t max_records=0,
                 int64_t duration_ns=0, bint block_when_full=False):
        if period_ns <= 0:
            raise ValueError("period must be > 0")
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        if spin_ns < 0 or spin_ns >= period_ns:
            raise ValueError("spin must be in [0, period)")
        self.clock = clock
        self.worker = worker
        self.ring = ring
        self.period_ns = period_ns
        self.substeps = substeps
        self.spin_ns = spin_ns
        self.max_records = max_records
        self.duration_ns = duration_ns
        self.block_when_full = block_when_full
        self.stop_code = STOP_NONE

    def request_stop(self):
        """Ask the loop to stop before its next cycle (any thread)."""
        self.stop_requested = 1

    @property
    def stop_reason(self):
        return STOP_REASONS.get(self.stop_code, str(self.stop_code))

    def take_window(self):
        """(max wake latency ns, max busy ns) since the previous call (display only)."""
        w, b = self.window_wake_ns, self.window_busy_ns
        self.window_wake_ns = 0
        self.window_busy_ns = 0
        return w, b

    def run(self, int64_t start_ns):
        """Run from the absolute start time until a stop condition. Returns the reason."""
        if self.running:
            raise RuntimeError("loop already running")
        self.start_ns = start_ns
        self.running = True
        try:
            with nogil:
                self.stop_code = self._run()
        finally:
            self.running = False
        return self.stop_reason

    cdef int _wait_ring_space(self, uint64_t seq) noexcept nogil:
        cdef timespec ts
        ts.tv_sec = 0
        ts.tv_nsec = 100000
        while seq - hdfra_load_acquire(&self.ring.tail) >= self.ring.capacity:
            if hdfra_stop_signal != 0 or self.stop_requested:
                return 1
            clock_nanosleep(CLOCK_MONOTONIC, 0, &ts, NULL)
        return 0

    cdef int _run(self) noexcept nogil:
        cdef uint64_t n = 0
        cdef uint64_t seq = 0
        cdef uint64_t skipped
        cdef int64_t t_sched, t_wake, t_timer = 0, t_end, next_deadline, late, rel, lat, busy
        cdef TimingRecord* rec
        cdef int rc
        cdef uint8_t ring_full
        cdef int64_t period = self.period_ns
        while True:
            if hdfra_stop_signal != 0:
                self.stop_signal = hdfra_stop_signal
                return STOP_SIGNAL
            if self.stop_requested:
                return STOP_REQUEST
            if self.max_records != 0 and seq >= self.max_records:
                return STOP_DONE
            t_sched = self.start_ns + <int64_t>n * period
            if self.duration_ns > 0 and t_sched - self.start_ns >= self.duration_ns:
                return STOP_DONE
            ring_full = 0
            if seq - hdfra_load_acquire(&self.ring.tail) >= self.ring.capacity:
                if self.block_when_full:
                    if self._wait_ring_space(seq):
                        continue
                else:
                    ring_full = 1
                    self.ring_full += 1
            t_wake = self.clock.c_sleep_until(t_sched, self.spin_ns, &t_timer)
            if hdfra_stop_signal != 0 and t_wake < t_sched:
                continue  # woken by a stop signal before the deadline: do not run early
            rec = self.ring.slot(seq)
            memset(rec, 0, sizeof(TimingRecord))
            rec.seq = seq
            rec.cycle = n
            rec.major = <uint32_t>(n // <uint64_t>self.substeps)
            rec.substep = <uint16_t>(n % <uint64_t>self.substeps)
            rec.t_sched_ns = t_sched
            rec.t_wake_ns = t_wake
            rel = t_timer - t_sched
            if rel > 2147483647:
                rel = 2147483647
            elif rel < -2147483647:
                rel = -2147483647
            rec.timer_wake_rel_ns = <int32_t>rel
            if t_timer > t_sched:
                rec.flags |= FLAG_TIMER_LATE
            if ring_full:
                rec.flags |= FLAG_RING_FULL
            if seq == 0:
                rec.flags |= FLAG_FIRST

            rc = self.worker.substep(rec)

            t_end = self.clock.c_now_ns()
            rec.t_end_ns = t_end
            if rec.t_done_ns == 0:
                rec.t_done_ns = t_end
            rec.worker_rc = rc
            if rc < 0:
                rec.flags |= FLAG_WORKER_ERROR
            elif rc > 0:
                rec.flags |= FLAG_WORKER_STOP
            next_deadline = t_sched + period
            skipped = 0
            if t_end > next_deadline:
                late = t_end - next_deadline
                skipped = <uint64_t>((late + period - 1) // period)
                rec.overrun = 1
                rec.skipped = <uint16_t>(skipped if skipped < 65535 else 65535)
                self.overruns += 1
                self.skipped_periods += skipped
            lat = t_wake - t_sched
            busy = t_end - t_wake
            if lat > self.max_wake_latency_ns:
                self.max_wake_latency_ns = lat
            if busy > self.max_busy_ns:
                self.max_busy_ns = busy
            if lat > self.window_wake_ns:
                self.window_wake_ns = lat
            if busy > self.window_busy_ns:
                self.window_busy_ns = busy
            seq += 1
            hdfra_store_release(&self.ring.head, seq)
            self.records = seq
            n += 1 + skipped
            self.cycle = n
            if rc < 0:
                return STOP_ERROR
            if rc > 0:
                return STOP_WORKER
