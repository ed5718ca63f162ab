# cython: language_level=3
"""The controller as a CAN node: SYNC producer, process-data consumer, setpoint producer.

One object for every way the controller meets a bus:
  * lockstep HIL (`run_lockstep`): each substep sends SYNC, waits for exactly the frames
    the schedule says the devices answer with, runs the controller, sends the setpoints;
  * real time (`cycle_worker()`: `NodeWorker`, the loop's compiled worker; `io_and_step`
    is its Python path): the same substep, driven by the loop's absolute deadlines,
    draining whatever has arrived. Once the loop has begun and the controller is active
    and armed, the whole substep runs in C without the GIL (`rt_substep`).
Which frames it sends when is the bus profile's schedule (its codec and schedule say it:
hdfra_rt.can.profile): SYNC every substep (with a counter where the profile has one), the
Command frames (one shared setpoint frame, or each valve's RPDO1 with its control word)
and the controller heartbeat on their loop entries. The valves' control word is
DEVICE_MODE_ACTIVE until a trip, DISABLED after (level-triggered: in every frame that
carries it). Boot (CiA 301 / docs/hil.md "Device boot sequence"): the devices'
boot-up or heartbeat, then NMT START all (after SDO commissioning where the caller runs
it: hdfra_rt.commissioning); the controller is activated (bumpless) on the first substep
where every quantity has been received.
Every frame goes through one FrameIO (hdfra_rt.can.frameio; ``open_io``, after
commissioning has handed the python-can bus back): RawFrameIO where the bus has a socket
(SocketCAN, unixcan), PythonCanFrameIO otherwise (virtual). The real-time substep's I/O
(SYNC out, the wait for its answers with ``wait_rx``, ``recv_batch`` into a preallocated
CanFrame array, ``decode_into``) runs without the GIL on the raw path, and no Python
object is made per frame; the setpoint frames go out through ``io.send`` from C.
Before ``open_io`` (commissioning, the heartbeat bridge's first beat) frames go through
the CanBus. docs/can.md "Frame I/O".
"""
import time

cimport cython

import can
import numpy as np

from libc.stdint cimport uint8_t, uint16_t, uint32_t, uint64_t, int64_t
from libc.stdlib cimport malloc, free
from libc.string cimport memset
from libc.math cimport isfinite, NAN
from posix.time cimport clock_gettime, timespec, CLOCK_MONOTONIC

from hdfra_rt.io_types cimport Measurement, Command, FRESH_ENCODERS, FRESH_PRESSURES, FRESH_STRAINS, \
    FRESH_ENC_J1, FRESH_ENC_J2, FRESH_ENC_J3
from hdfra_rt.can.codec cimport ControllerCodec, RX_OK, CODEC_MAX_DLC, CODEC_MAX_TX, S_CONTROL_WORD
from hdfra_rt.core.controllers cimport Controller
from hdfra_rt.safety.supervisor cimport Supervisor, SAFETY_TRIPPED
from hdfra_rt.can.frameio cimport FrameIO, CanFrame, FRAMEIO_RX_BATCH
from hdfra_rt.core.controllers cimport Diagnostics
from hdfra_rt.rt.loop cimport PyWorkerAdapter, TimingRecord

from .errors import DeviceError

REJECT_REASONS = ("unknown_id", "wrong_dlc", "bad_crc", "repeated_counter", "counter_jump", "out_of_range")


def _choices(db, message, signal):
    """{name: code} of a DBC value table (the DBC is the only place codes are written)."""
    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    if not sig.choices:
        raise ValueError(f"DBC: {message}.{signal} has no value table")
    return {str(name): int(code) for code, name in sig.choices.items()}


#: a SYNC later than this behind the substep grid is counted (bus.sync_late.over_100us)
cdef double SYNC_LATE_REPORT_S = 100e-6

cdef enum:
    MAX_EXPECTED = 64             # answers one SYNC may expect (a bit each in a uint64 mask)
    MAX_CATCHUP = 10              # controller substeps run late after one overrun, at most (one
                                  # major cycle: a machine that cannot keep up must not spiral)


cdef inline double _mono_s() noexcept nogil:
    cdef timespec ts
    clock_gettime(CLOCK_MONOTONIC, &ts)
    return ts.tv_sec + ts.tv_nsec * 1e-9


cdef inline int64_t _mono_ns() noexcept nogil:
    cdef timespec ts
    clock_gettime(CLOCK_MONOTONIC, &ts)
    return <int64_t>ts.tv_sec * 1000000000 + ts.tv_nsec


cdef inline uint16_t _sat16(long x) noexcept nogil:
    return 0 if x < 0 else (65535 if x > 65535 else <uint16_t>x)


cdef int DIAG_DOUBLES = sizeof(Diagnostics) // sizeof(double)


cdef inline int _popcount(uint64_t m) noexcept nogil:
    cdef int n = 0
    while m:
        m &= m - 1
        n += 1
    return n

# the BusStats keys (hdfra_rt.can.bus) that a FrameIO counts too
_ADAPTER_KEYS = ("rx_frames", "rx_filtered", "rx_remote", "rx_error_frames", "rx_errors", "drain_limit_hits",
                 "tx_frames", "tx_buffer_full", "tx_errors", "bus_off", "error_passive")


cdef class ControllerNode:
    cdef ControllerCodec codec
    cdef Controller ctrl
    cdef Measurement meas
    cdef Command cmd
    cdef readonly object bus
    cdef readonly object schedule
    cdef object expected          # per substep of the hyperperiod: frozenset of frame ids
    cdef object tx_due            # per substep of the hyperperiod: tuple of Command-frame indices
    cdef object hb_due            # per substep of the hyperperiod: controller heartbeat due
    cdef long hb_period           # substeps between heartbeats (0: none in the schedule)
    cdef long k_last_hb           # substep of the last heartbeat
    cdef long k_last_tx           # substep whose loop frames were sent last (-1: none yet)
    cdef long k_last_sync         # substep whose SYNC was sent last (-1: none yet)
    cdef int sync_catchup_period  # devices count SYNCs: their phase period (0: they read the counter)
    cdef readonly long catchup_syncs   # SYNCs sent late for substeps an overrun skipped
    cdef double sync_origin_s     # the substep grid's origin on CLOCK_MONOTONIC, learnt from the
                                  # SYNC send times (their earliest t - k h); NaN: not yet
    cdef long k_origin            # the substep of the last SYNC timed (a smaller k: a new run)
    cdef readonly double sync_late_max_s   # the latest SYNC behind the grid (real time)
    cdef readonly long sync_late_count     # SYNCs sent more than SYNC_LATE_REPORT_S late
    cdef readonly long syncs_timed
    cdef double sync_late_last_s  # the last SYNC's lateness (s, clamped at a substep)
    cdef readonly long late_encoder_samples   # substeps run on encoder answers one SYNC late
    cdef readonly long catchup_substeps    # controller steps run late for them
    cdef int sync_grace           # how late the oldest catch-up SYNC went out (substeps)
    cdef long k_grace             # the substep that sent them (-1: none)
    cdef object own_ids           # frame ids this node sends (echoes are ignored)
    cdef int sync_overflow        # SYNC counter 1..overflow (0: SYNC without counter)
    cdef uint32_t id_sync
    cdef uint32_t id_nmt
    cdef uint32_t id_heartbeat
    cdef long estop_id            # external E-stop frame id (-1: the profile has none)
    cdef int hyper
    cdef int substeps
    cdef double substep_s
    cdef public long k            # substeps since the first SYNC
    cdef public long k_active     # substep of activation (-1: not yet)
    cdef readonly long substeps_run  # io_and_step calls so far (0: the loop has not begun)
    cdef readonly long frames_sent
    cdef readonly long frames_received
    cdef readonly long frames_rejected
    cdef readonly long missing_frames
    cdef readonly int last_status
    cdef readonly int status_any
    cdef uint8_t have_all
    cdef object on_substep        # optional callback(node) after each substep (Python: takes the GIL)
    cdef double[:, ::1] log_current   # record_into: the per-substep log, written from C
    cdef double[:, ::1] log_diag
    cdef int64_t[::1] log_status
    cdef long log_n                   # rows of the log (0: no log)
    cdef readonly long log_k_last     # the last substep logged (-1: none)
    cdef int hb_operational           # the heartbeat's NMT state code (OPERATIONAL)
    cdef object deferred_error        # raised under a `with gil:` of the nogil substep (None: none)
    cdef object diag_buf
    cdef Supervisor safety        # optional supervisor (hdfra_rt.safety), may be None
    cdef public double arm_delay_s  # arm the supervisor this long after activation
    cdef readonly double t_trip     # time the supervisor tripped (-1: never)
    cdef readonly bint dead         # emulated SIGKILL: nothing is sent any more
    cdef readonly dict cw         # control-word, NMT command and NMT state codes, from the DBC
    cdef readonly dict nmt_cmd
    cdef readonly dict nmt_state
    cdef public bint lockstep     # io_and_step waits for this SYNC's answers (simulated clock)
    cdef public double lockstep_timeout_s
    cdef public double answer_timeout_s
    cdef readonly long late_frames
    cdef public double burst_gap_s     # lockstep: quiet time that ends a SYNC's answer burst
    cdef public bint expect_losses     # lockstep: frames may be lost (faults injected): do not wait out a lost one
    cdef long quiet_substeps
    cdef readonly double burst_mean_s   # mean time from SYNC to its last answer (EWMA)
    cdef object clock
    cdef int cw_active
    cdef int cw_disabled
    # the frame I/O (None until open_io) and its C tables
    cdef FrameIO io
    cdef object capture_thread        # RingCaptureThread writing the CanBus's capture (or None)
    cdef CanFrame rxbuf[FRAMEIO_RX_BATCH]
    cdef uint8_t own[2048]            # standard ids this node sends (echoes are ignored)
    cdef uint32_t* exp_ids            # per substep of the hyperperiod: the ids its SYNC is answered with
    cdef int* exp_start               # exp_ids[exp_start[s]:exp_start[s + 1]] are substep s's
    cdef int* txd_idx                 # likewise the Command-frame indices due (tx_due)
    cdef int* txd_start
    cdef uint8_t* hbd                 # heartbeat due (hb_due)
    cdef uint32_t tx_id[CODEC_MAX_TX]  # Command frame i: its id and DLC
    cdef int tx_dlc[CODEC_MAX_TX]
    cdef uint64_t err_base            # error frames / bus-off / error passive counted by the
    cdef uint64_t busoff_base         # CanBus before open_io (commissioning)
    cdef uint64_t passive_base

    def __cinit__(self, *args, **kwargs):
        self.exp_ids = NULL
        self.exp_start = NULL
        self.txd_idx = NULL
        self.txd_start = NULL
        self.hbd = NULL

    def __dealloc__(self):
        free(self.exp_ids)
        free(self.exp_start)
        free(self.txd_idx)
        free(self.txd_start)
        free(self.hbd)

    def __init__(self, bus, controller, schedule, codec=None, on_substep=None, io=None):
        """``schedule``: the bus profile's schedule; ``codec``: the profile's
        ``ControllerCodec`` (default: the default controller configuration's); ``io``: a
        FrameIO already open on ``bus`` (default: ``open_io`` opens one when it is called,
        or at the first substep or boot)."""
        self.bus = bus
        self.ctrl = controller
        self.schedule = schedule
        if codec is None:
            from hdfra_rt.config.controller import load_controller_config

            b = load_controller_config().bus
            codec = ControllerCodec(b.profile(), bus=b)
        self.codec = codec
        prof = self.codec.profile
        self.substeps = controller.substeps
        self.substep_s = controller.substep_s
        self.hyper = schedule.hyperperiod_substeps()
        db = self.codec.db
        tx_index = {self.codec.tx_frame(i)[0]: i for i in range(self.codec.n_tx)}
        hb_msg = db.get_message_by_frame_id(self.codec.heartbeat_id).name
        sync_msg = db.get_message_by_frame_id(self.codec.sync_id).name
        exp, due, hb = [], [], []
        for kk in range(self.hyper):
            exp.append(frozenset(db.get_message_by_name(name).frame_id
                                 for name in schedule.due(kk, trigger="sync")))
            loop = schedule.due(kk, trigger="loop")
            unknown = [n for n in loop if n not in tx_index and n not in (hb_msg, sync_msg)]
            if unknown:
                raise ValueError(f"schedule: the controller does not know how to send {unknown}")
            due.append(tuple(tx_index[n] for n in loop if n in tx_index))
            hb.append(hb_msg in loop)
        self.expected = tuple(exp)
        self.tx_due = tuple(due)
        self.hb_due = tuple(hb)
        self.hb_period = self.hyper // sum(hb) if any(hb) else 0
        self.k_last_hb = 0           # the boot heartbeat stands for substep 0
        cwref = prof.require("valve.control_word", joint=1)
        self.cw = _choices(db, cwref.message, cwref.signal)
        nref = prof.require("nmt.command")
        self.nmt_cmd = _choices(db, nref.message, nref.signal)
        href = prof.require("heartbeat.state", node="Controller")
        self.nmt_state = _choices(db, href.message, href.signal)
        self.id_sync = self.codec.sync_id
        self.id_nmt = self.codec.nmt_id
        self.id_heartbeat = self.codec.heartbeat_id
        self.estop_id = -1 if self.codec.estop_id is None else self.codec.estop_id
        self.sync_overflow = prof.sync_counter_overflow if self.codec.sync_has_counter else 0
        self.own_ids = frozenset([self.id_sync] + [self.codec.tx_frame(i)[1] for i in range(self.codec.n_tx)])
        self._build_tables()
        self.io = None
        self.capture_thread = None
        if io is not None:
            self.open_io(io=io)
        self.cw_active = self.cw["DEVICE_MODE_ACTIVE"]
        self.cw_disabled = self.cw["DISABLED"]
        memset(&self.meas, 0, sizeof(Measurement))
        memset(&self.cmd, 0, sizeof(Command))
        self.k = 0
        self.k_last_tx = -1
        self.k_last_sync = -1
        self.sync_origin_s = NAN
        self.k_origin = -1
        self.catchup_syncs = 0
        self.catchup_substeps = 0
        self.sync_grace = 0
        self.k_grace = -1
        # CiA 301 devices (mapped PDOs) send a synchronous TPDO on every n-th SYNC they
        # receive: a SYNC the loop skips shifts their phase against the schedule for good
        self.sync_catchup_period = schedule.sync_phase_period() if prof.pdos else 0
        self.substeps_run = 0
        self.k_active = -1
        self.have_all = 0
        self.on_substep = on_substep
        self.log_n = 0
        self.log_k_last = -1
        self.hb_operational = self.nmt_state["OPERATIONAL"]
        self.deferred_error = None
        self.safety = None
        self.arm_delay_s = 0.05
        self.t_trip = -1.0
        self.dead = False
        self.lockstep = False
        self.lockstep_timeout_s = 2.0
        self.answer_timeout_s = 0.0008
        self.burst_gap_s = 0.005
        self.expect_losses = True
        self.quiet_substeps = 0
        self.burst_mean_s = 0.0
        self.clock = None

    def _build_tables(self):
        """The schedule's per-substep tuples as C arrays (read by the nogil substep)."""
        cdef int s, j, n_exp = 0, n_tx = 0
        memset(self.own, 0, sizeof(self.own))
        for j in range(self.codec.n_tx):
            self.tx_id[j] = self.codec.infos[self.codec.tx[j].msg].frame_id
            self.tx_dlc[j] = self.codec.msgs[self.codec.tx[j].msg].dlc
        for fid in self.own_ids:
            if 0 <= fid < 2048:
                self.own[fid] = 1
        for s in range(self.hyper):
            if len(self.expected[s]) > MAX_EXPECTED:
                raise ValueError(f"schedule: {len(self.expected[s])} answers to one SYNC (at most {MAX_EXPECTED})")
            n_exp += len(self.expected[s])
            n_tx += len(self.tx_due[s])
        self.exp_ids = <uint32_t*>malloc(max(n_exp, 1) * sizeof(uint32_t))
        self.exp_start = <int*>malloc((self.hyper + 1) * sizeof(int))
        self.txd_idx = <int*>malloc(max(n_tx, 1) * sizeof(int))
        self.txd_start = <int*>malloc((self.hyper + 1) * sizeof(int))
        self.hbd = <uint8_t*>malloc(self.hyper * sizeof(uint8_t))
        if not (self.exp_ids and self.exp_start and self.txd_idx and self.txd_start and self.hbd):
            raise MemoryError()
        n_exp = n_tx = 0
        for s in range(self.hyper):
            self.exp_start[s] = n_exp
            for fid in sorted(self.expected[s]):
                self.exp_ids[n_exp] = fid
                n_exp += 1
            self.txd_start[s] = n_tx
            for j in self.tx_due[s]:
                self.txd_idx[n_tx] = j
                n_tx += 1
            self.hbd[s] = 1 if self.hb_due[s] else 0
        self.exp_start[self.hyper] = n_exp
        self.txd_start[self.hyper] = n_tx

    def open_io(self, path="auto", io=None):
        """Take the bus over for the loop: every frame from now on goes through a FrameIO
        (raw on a socket, python-can otherwise; ``path`` as for open_frame_io). Call it once
        commissioning has handed the bus back (nothing else may read the socket after).
        A capture the CanBus was writing (``--capture``) continues from the FrameIO's
        capture ring (``close_io`` flushes and closes it). Idempotent."""
        from hdfra_rt.can.frameio import open_frame_io

        if self.io is not None:
            return self.io
        rx_ids = getattr(self.bus, "rx_ids", None)
        if rx_ids is None:
            rx_ids = tuple(self.codec.rx_ids) + (() if self.estop_id < 0 else (self.estop_id,))
        stats = getattr(self.bus, "stats", None)
        if stats is not None:
            self.err_base = int(stats.rx_error_frames)
            self.busoff_base = int(stats.bus_off)
            self.passive_base = int(stats.error_passive)
        cap = getattr(self.bus, "capture", None)
        self.io = io if io is not None else open_frame_io(self.bus, rx_ids=rx_ids, path=path)
        if cap is not None:
            from hdfra_rt.can.capture import start_ring_capture

            self.bus.capture = None       # the FrameIO's ring records from now on, into the same writer
            self.capture_thread = start_ring_capture(self.io, cap)
        return self.io

    def close_io(self):
        """Flush and close the capture (if any). The bus itself is its opener's to shut."""
        if self.capture_thread is not None:
            thread, self.capture_thread = self.capture_thread, None
            thread.stop()

    @property
    def io_path(self):
        """"raw", "python-can", or None before open_io."""
        return None if self.io is None else self.io.path

    @property
    def frame_io(self):
        return self.io

    def attach_supervisor(self, Supervisor sup):
        """Run `sup` every substep after the controller (the fixed output chain)."""
        self.safety = sup

    @property
    def supervisor(self):
        return self.safety

    def kill(self):
        """Emulate SIGKILL of the controller process (in-process HIL): from now on it
        sends nothing, not even the safe state; the amplifiers' watchdogs must act."""
        self.dead = True

    def send_named(self, name, values):
        """Encode and send a DBC message by name (E2E applied by the codec)."""
        cdef bytes data = bytes(self.codec.encode(name, values))
        self._send(<uint32_t>self.codec.frame_id(name), <const uint8_t*><char*>data, len(data))

    # ------------------------------------------------------------------ frames out
    cdef bint _send(self, uint32_t frame_id, const uint8_t* data, int n):
        if self.dead:
            return False
        if self.io is not None:
            return self._send_io(frame_id, data, n)
        # before open_io (commissioning, the heartbeat bridge's first beat): the CanBus
        msg = can.Message(arbitration_id=frame_id, data=bytes(<uint8_t[:n]>data) if n else b"",
                          is_extended_id=False)
        ok = self.bus.send(msg)
        if ok is None or ok:
            self.frames_sent += 1
            return True
        return False

    cdef bint _send_io(self, uint32_t frame_id, const uint8_t* data, int n) noexcept nogil:
        # a full queue or a failed send is the FrameIO's counter, never an exception
        if self.dead:
            return False
        if self.io.send(frame_id, data, n) == 1:
            self.frames_sent += 1
            return True
        return False

    def send_nmt(self, int command, int node_id=0):
        self.send_named(self.codec.db.get_message_by_frame_id(self.id_nmt).name, (command, node_id))

    cdef void _send_frame(self, int i):
        cdef uint8_t out[CODEC_MAX_DLC]
        if self.codec.encode_frame(i, &self.cmd, out) == RX_OK:
            self._send(self.codec.infos[self.codec.tx[i].msg].frame_id, out,
                       self.codec.msgs[self.codec.tx[i].msg].dlc)

    cdef void _send_frame_io(self, int i) noexcept nogil:
        cdef uint8_t out[CODEC_MAX_DLC]
        if self.codec.encode_frame(i, &self.cmd, out) == RX_OK:
            self._send_io(self.tx_id[i], out, self.tx_dlc[i])

    def send_control_words(self, int word):
        """Set every valve's control word and send each frame that carries one now (on a
        change: hdfra-e2e's control-word frame; cia's RPDO1s, with the current setpoints)."""
        cdef int j, i
        for j in range(3):
            self.cmd.control_word[j] = word
        for i in range(self.codec.n_tx):
            if not self.codec.tx[i].has_setpoint or self._carries_control_word(i):
                self._send_frame(i)

    cdef bint _carries_control_word(self, int i):
        cdef int d
        for d in range(self.codec.tx[i].n):
            if self.codec.tx[i].src[d] == S_CONTROL_WORD:
                return True
        return False

    def bridge_heartbeat(self):
        """The heartbeat bridge's beat (another thread): sent only while the loop has not
        begun. The check and the send run under the GIL, and the loop counts its first
        substep under the GIL before its I/O leaves it, so the two never send at once."""
        if self.substeps_run > 0:
            return False
        self.send_heartbeat()
        return True

    def send_heartbeat(self, state=None):
        cdef uint8_t out[CODEC_MAX_DLC]
        self.codec.encode_heartbeat(self.nmt_state["OPERATIONAL"] if state is None else state, out)
        self._send(self.id_heartbeat, out, self.codec.msgs[self.codec.i_heartbeat].dlc)

    def send_estop(self, bint active, int reason=0):
        """The E-stop frame (profiles with one; in the others the safe state reaches the
        valves through their control words and NMT: ``safe_stop``)."""
        cdef uint8_t out[CODEC_MAX_DLC]
        if self.codec.encode_estop(active, reason, out) != RX_OK:
            return False
        return self._send(<uint32_t>self.estop_id, out, self.codec.msgs[self.codec.i_estop].dlc)

    cdef void _send_sync(self) noexcept nogil:
        """This substep's SYNC. When an overrun skipped substeps and the devices count
        SYNCs, first the skipped substeps' SYNCs (modulo the devices' phase period, with
        their counters): every device stays in the schedule's phase, so the answers the
        loop waits for and the supervisor's synchronous window stay right. (Their answers
        arrive in this substep, late by what the overrun cost.)"""
        cdef long kk, s
        if self.sync_catchup_period > 0 and 0 <= self.k_last_sync < self.k - 1:
            s = (self.k - self.k_last_sync - 1) % self.sync_catchup_period
            for kk in range(self.k - s, self.k):
                self._send_sync_k(kk)
            self.catchup_syncs += s
            if s > 0:
                # their answers come now, s substeps after the schedule's SYNC: the
                # supervisor's synchronous window allows for that while they arrive
                self.sync_grace = <int>s
                self.k_grace = self.k
        self._send_sync_k(self.k)
        self.k_last_sync = self.k

    cdef void _time_sync(self, double t_sent) noexcept nogil:
        """How late this substep's SYNC went out behind the substep grid (the devices sample
        on its arrival; the observer moves the encoder samples back to the grid by it).
        The grid's origin is the earliest t - k h seen: the loop's wake-up is never early,
        so it converges on the loop's schedule plus its smallest latency within cycles."""
        cdef double base = t_sent - self.k * self.substep_s
        cdef double late
        if self.k < self.k_origin or not (base >= self.sync_origin_s):
            self.sync_origin_s = base      # the first SYNC, an earlier one, or a new run (k back)
        self.k_origin = self.k
        late = base - self.sync_origin_s
        if late > self.sync_late_max_s:
            self.sync_late_max_s = late
        if late > SYNC_LATE_REPORT_S:
            self.sync_late_count += 1
        self.syncs_timed += 1
        # beyond a substep the loop overran: the catch-up predicts that substep, and a
        # correction along the velocity is no longer small
        self.meas.sample_late_s = late if late < self.substep_s else self.substep_s
        self.sync_late_last_s = self.meas.sample_late_s

    cdef void _send_sync_k(self, long k) noexcept nogil:
        cdef uint8_t out[CODEC_MAX_DLC]
        cdef int n = self.codec.msgs[self.codec.i_sync].dlc
        self.codec.encode_sync(<uint8_t>(k % self.sync_overflow + 1) if self.sync_overflow else 0, out)
        self._send_io(self.id_sync, out, n)

    # ------------------------------------------------------------------ frames in
    cdef int _take(self, const CanFrame* f) noexcept nogil:
        """One received data frame into the measurement (or the supervisor); the codec's status."""
        cdef uint32_t fid = f.can_id
        cdef int status
        if fid < 2048 and self.own[fid]:
            return RX_OK                  # our own frames echoed by some interfaces
        if <long>fid == self.estop_id:
            # an external E-stop (another sender on the safety id): the supervisor's input
            if self.safety is not None and f.len > 0:
                self.safety.on_frame(fid, f.data, f.len, self.k * self.substep_s)
            self.frames_received += 1
            return RX_OK
        status = self.codec.decode_into(&self.meas, fid, f.data, f.len)
        self.frames_received += 1
        if status != RX_OK:
            self.frames_rejected += 1
        return status

    cdef int _drain_io(self, const uint32_t* ids, int n_ids, uint64_t* pending) noexcept nogil:
        """Every frame that has arrived, without waiting; clears the pending bit of each
        accepted frame among ids[0:n_ids]. Returns the number of data frames taken."""
        cdef int n, i, j, got = 0
        while True:
            n = self.io.recv_batch(self.rxbuf, FRAMEIO_RX_BATCH)
            for i in range(n):
                if self._take(&self.rxbuf[i]) == RX_OK and pending[0]:
                    for j in range(n_ids):
                        if ids[j] == self.rxbuf[i].can_id:
                            pending[0] &= ~((<uint64_t>1) << j)
                            break
            got += n
            if n < FRAMEIO_RX_BATCH:
                return got

    cdef bint _wait_ids(self, const uint32_t* ids, int n_ids, double timeout_s, bint count_missing,
                        double gap_s) noexcept nogil:
        """Receive until every id in ids[0:n_ids] has been accepted, or the timeout.

        gap_s >= 0: once a frame has arrived, wait at most gap_s for the next one (the
        devices answer a SYNC in one burst; a frame missing from a burst is late or lost,
        and waiting the whole timeout for it would stall a lockstep run)."""
        cdef uint64_t pending = ((<uint64_t>1) << n_ids) - 1 if n_ids < 64 else <uint64_t>0xFFFFFFFFFFFFFFFF
        cdef double t0 = _mono_s()
        cdef double deadline = t0 + timeout_s
        cdef double gap, left, now
        if n_ids == 0:
            pending = 0
        # the quiet gap adapts to how long this machine takes to answer a SYNC (an
        # emulated guest is 30 times slower than the host): 5 x the mean burst time
        gap = max(gap_s, 5.0 * self.burst_mean_s) if gap_s >= 0.0 else -1.0
        self._drain_io(ids, n_ids, &pending)
        while pending:
            now = _mono_s()
            left = deadline - now
            if left <= 0:
                if count_missing:
                    self.missing_frames += _popcount(pending)
                else:
                    self.late_frames += _popcount(pending)
                return False
            if self.io.wait_rx(<int64_t>(min(left, 0.05) * 1e9)) == 1:
                if self._drain_io(ids, n_ids, &pending) > 0 and gap >= 0.0:
                    deadline = min(deadline, _mono_s() + gap)
        if n_ids:
            self.burst_mean_s += 0.05 * ((_mono_s() - t0) - self.burst_mean_s)
        return True

    cdef bint _wait_substep(self, double timeout_s, bint count_missing, double gap_s) noexcept nogil:
        """Wait for this substep's SYNC answers (the schedule's)."""
        cdef int s = self.k % self.hyper
        cdef int a = self.exp_start[s]
        return self._wait_ids(self.exp_ids + a, self.exp_start[s + 1] - a, timeout_s, count_missing, gap_s)

    cdef void _rt_io(self) noexcept nogil:
        """Real time: SYNC, this SYNC's process data (up to answer_timeout_s), then
        whatever else has arrived. No GIL on the raw path."""
        cdef uint64_t none = 0
        # what is already queued answers earlier SYNCs (late answers): take it before this
        # SYNC goes out, so that it cannot stand in for this SYNC's answers below. Counted
        # in the wait, a late frame satisfied its id, the wait ended before that id's
        # fresh answer, and the controller ran one substep behind on it, substep after
        # substep (each answer arriving after the wait stood in for the next one)
        cdef uint32_t enc_frames = FRESH_ENC_J1 | FRESH_ENC_J2 | FRESH_ENC_J3
        cdef uint32_t late_enc
        cdef double late_prev = self.sync_late_last_s
        self._drain_io(NULL, 0, &none)
        # encoder answers taken here answer an earlier SYNC: held apart, so that this
        # SYNC's own answers are seen to come (or not)
        late_enc = self.meas.fresh_mask & (enc_frames | FRESH_ENCODERS)
        self.meas.fresh_mask &= ~(enc_frames | FRESH_ENCODERS)
        self._send_sync()
        self._time_sync(_mono_s())
        # the devices answer a SYNC within a few hundred microseconds: wait for this
        # SYNC's process data up to answer_timeout_s, then go on with what arrived
        # (a late frame is used in the next substep; the safety chain sees the gap).
        # Once tripped the nodes are stopped: nothing will answer, nothing to wait for
        if self.t_trip < 0:
            self._wait_substep(self.answer_timeout_s, False, -1.0)
        self._drain_io(NULL, 0, &none)
        if late_enc and (self.meas.fresh_mask & enc_frames) == 0:
            # none of this SYNC's encoder answers came: the late ones are the samples, of
            # the previous SYNC's time (taken for this substep's, at 1-2 rad/s they were
            # 1-2 mrad off, and the observer's correction carried that into the law)
            self.meas.fresh_mask |= late_enc
            self.meas.sample_late_s = late_prev - self.substep_s
            self.late_encoder_samples += 1

    def drain(self, int max_frames=256):
        """Take every frame that has arrived (max_frames: kept for callers; the FrameIO
        drains in batches of its own)."""
        cdef uint64_t none = 0
        self.open_io()
        self._drain_io(NULL, 0, &none)

    def wait_for(self, ids, double timeout_s, bint count_missing=True, double gap_s=-1.0):
        """Receive until every id in `ids` has been accepted, or the timeout (see _wait_ids)."""
        cdef uint32_t buf[MAX_EXPECTED]
        cdef int n = 0
        cdef bint ok
        self.open_io()
        for fid in sorted(ids):
            if n == MAX_EXPECTED:
                raise ValueError(f"at most {MAX_EXPECTED} ids")
            buf[n] = fid
            n += 1
        with nogil:
            ok = self._wait_ids(buf, n, timeout_s, count_missing, gap_s)
        return ok

    # ------------------------------------------------------------------ boot
    def boot(self, nodes_timeout_s=5.0, node_names=None, status=None, status_every_s=10.0):
        """Wait for every device's heartbeat, NMT START all, enable the valves.
        nodes_timeout_s 0: wait forever; status(missing names, waited s) is called every
        status_every_s while waiting."""
        t0 = time.perf_counter()
        deadline = t0 + nodes_timeout_s if nodes_timeout_s > 0 else float("inf")
        next_status = t0 + status_every_s
        wanted = set(node_names or [n for n in self.codec.node_names if n != "Controller"])
        seen = set()
        self.open_io()
        while seen != wanted:
            now = time.perf_counter()
            if now > deadline:
                raise DeviceError(f"no boot-up heartbeat within {nodes_timeout_s:g} s (--boot-timeout) from: "
                                    + ", ".join(sorted(wanted - seen)))
            if status is not None and now >= next_status:
                next_status += status_every_s
                status(sorted(wanted - seen), now - t0)
            if not self.io.wait(0.05):
                continue
            self.drain()
            health = self.codec.node_health()
            seen = {name for name in wanted if health["nodes"].get(name, {}).get("heartbeats", 0) > 0}
        self.send_nmt(self.nmt_cmd["START"], 0)
        self.send_heartbeat()
        # the valves are enabled from the first substep on, once setpoints flow: their
        # setpoint watchdog starts at enable, and the loop may start well after boot

    # ------------------------------------------------------------------ one substep
    cdef int _after_io(self):
        """Controller step on what arrived, then the setpoints (and periodic frames)."""
        cdef int status, j
        cdef bint ready
        if self.k_active < 0:
            ready = True
            for j in range(3):
                if not (isfinite(self.meas.joint_pos_rad[j]) and isfinite(self.meas.p_a_pa[j])):
                    ready = False
            self.have_all |= self.meas.fresh_mask & (FRESH_ENCODERS | FRESH_PRESSURES | FRESH_STRAINS)
            if ready and self.have_all == (FRESH_ENCODERS | FRESH_PRESSURES | FRESH_STRAINS):
                self.ctrl.activate(self._meas_dict(), self.k)
                self.k_active = self.k
        with nogil:
            status = self._step_and_send()
        self.raise_deferred()
        if self.on_substep is not None:
            self.on_substep(self)
        self.k += 1
        return status

    cdef int _step_and_send(self) noexcept nogil:
        """The substep after its I/O, once activation is settled: controller, safety
        chain, setpoints, heartbeat, the log. The GIL only for what is rare (arming the
        supervisor, a trip's safe frames)."""
        cdef int status = 0, j
        if self.k_active >= 0:
            status = self._catch_up()
            status |= self.ctrl.substep(&self.meas, &self.cmd)
        else:
            for j in range(3):
                self.cmd.valve_current_a[j] = 0.0
        self.last_status = status
        self.status_any |= status
        # the valves' control word: DEVICE_MODE_ACTIVE, DISABLED once tripped
        for j in range(3):
            self.cmd.control_word[j] = self.cw_active if self.t_trip < 0 else self.cw_disabled
        if self.safety is not None:
            self._safety_step(status)
        # the profile's loop frames of this substep (setpoints, control words; the
        # first substep sends every frame: the valves are enabled from it on)
        self._send_loop_frames()
        # on its substep, or late when an overrun skipped that substep (the valves'
        # consumer time counts from the last one they heard)
        if self.hbd[self.k % self.hyper] or (
                self.hb_period and self.k - self.k_last_hb >= self.hb_period):
            self._send_heartbeat_io()
            self.k_last_hb = self.k
        self.meas.fresh_mask = 0
        if self.log_n > 0:
            self._log_substep()
        return status

    def raise_deferred(self):
        """Raise (once) what a `with gil:` block of the nogil substep caught."""
        if self.deferred_error is not None:
            err, self.deferred_error = self.deferred_error, None
            raise err

    cdef void _defer(self, exc) noexcept:
        if self.deferred_error is None:
            self.deferred_error = exc

    cdef void _send_heartbeat_io(self) noexcept nogil:
        cdef uint8_t out[CODEC_MAX_DLC]
        self.codec.encode_heartbeat(<uint8_t>self.hb_operational, out)
        self._send_io(self.id_heartbeat, out, self.codec.msgs[self.codec.i_heartbeat].dlc)

    @cython.boundscheck(False)
    @cython.wraparound(False)
    cdef void _log_substep(self) noexcept nogil:
        """This substep's row of the log (record_into): the command, the diagnostics, the
        status. Substeps an overrun skipped sent no command (their catch-up steps ran
        inside this one): the valves held the last one, and so do their rows."""
        cdef long k = self.k, r
        cdef int j
        cdef const double* d = <const double*>&self.ctrl.diag
        if k < 0 or k >= self.log_n:
            return
        if 0 <= self.log_k_last < k - 1:
            for r in range(self.log_k_last + 1, k):
                for j in range(3):
                    self.log_current[r, j] = self.log_current[self.log_k_last, j]
                for j in range(DIAG_DOUBLES):
                    self.log_diag[r, j] = self.log_diag[self.log_k_last, j]
                self.log_status[r] = self.log_status[self.log_k_last]
        self.log_k_last = k
        for j in range(3):
            self.log_current[k, j] = self.cmd.valve_current_a[j]
        for j in range(DIAG_DOUBLES):
            self.log_diag[k, j] = d[j]
        self.log_status[k] = self.last_status

    def record_into(self, double[:, ::1] current, double[:, ::1] diag, int64_t[::1] status):
        """Log every substep from now on into these arrays, row = substep (C, no callback:
        a Python ``on_substep`` would take the GIL every substep). ``diag`` holds the
        controller's diagnostics (hdfra_rt.core.diag, DIAG_SIZE wide)."""
        n = current.shape[0]
        if current.shape[1] < 3 or diag.shape[0] != n or diag.shape[1] < DIAG_DOUBLES or status.shape[0] != n:
            raise ValueError(f"record_into: rows must agree, current n x 3, diag n x {DIAG_DOUBLES}")
        self.log_current, self.log_diag, self.log_status = current, diag, status
        self.log_k_last = -1
        self.log_n = n

    cdef bint _nogil_ready(self) noexcept nogil:
        """A real-time substep can run without the GIL: the loop has begun (its first
        substep counted under the GIL, for the heartbeat bridge), the FrameIO is open, the
        controller active, the supervisor (if any) armed, and no Python callback."""
        if self.lockstep or self.on_substep is not None or self.substeps_run <= 0 or self.k_active < 0:
            return False
        if self.io is None:
            return False
        if self.safety is not None and self.safety.s.state == 0:
            return False
        return True

    cdef int rt_substep(self, TimingRecord* rec, double t_sched_s) noexcept nogil:
        """io_and_step's real-time substep in C (NodeWorker): the same steps, no GIL."""
        cdef long sent0 = self.frames_sent, recv0 = self.frames_received, rej0 = self.frames_rejected
        self.k = <long>(t_sched_s / self.substep_s + 0.5)
        self.substeps_run += 1
        self._rt_io()
        rec.t_drained_ns = _mono_ns()
        self._step_and_send()
        self.k += 1
        rec.t_done_ns = _mono_ns()
        rec.frames_sent = _sat16(self.frames_sent - sent0)
        rec.frames_received = _sat16(self.frames_received - recv0)
        rec.frames_rejected = _sat16(self.frames_rejected - rej0)
        return -1 if self.deferred_error is not None else 0

    def cycle_worker(self):
        """This node as a compiled worker of hdfra_rt.rt.loop (what the Runtime runs)."""
        return NodeWorker(self)

    cdef int _catch_up(self) noexcept nogil:
        """The substeps an overrun skipped, stepped without a sample (predict only; a few
        microseconds each): the controller counts its time in substeps, and its reference,
        TD, observers and major cycle must stay on the bus's clock. Without it every
        skipped period put the reference one substep further behind the arm, for good.
        A gap of more than MAX_CATCHUP substeps moves the clock without stepping."""
        cdef long behind = self.k - self.ctrl.k_sub
        cdef int status = 0
        cdef uint32_t fresh = self.meas.fresh_mask
        if behind <= 0:
            return 0
        if behind > MAX_CATCHUP:
            self.ctrl.k_sub = self.k - MAX_CATCHUP
            behind = MAX_CATCHUP
        self.catchup_substeps += behind
        # no sample was taken in a skipped substep: the observers predict only. Stepped as
        # fresh, this substep's sample was fed to them once per skipped substep, as if the
        # arm had stood still there and jumped: one 3 ms stall put 8 mrad on joints 2-3
        self.meas.fresh_mask = 0
        while behind > 0:
            status |= self.ctrl.substep(&self.meas, &self.cmd)
            behind -= 1
        self.meas.fresh_mask = fresh
        return status

    cdef void _send_loop_frames(self) noexcept nogil:
        """The Command frames due in this substep and in every substep an overrun skipped
        since the last one sent (each frame once): a frame due on every other substep
        would otherwise never go out while overruns keep the loop on the other parity,
        and the valves' setpoint watchdog would trip."""
        cdef int i, s
        cdef long kk, first
        cdef uint8_t mark[CODEC_MAX_TX]
        if self.k == 0 or self.k_last_tx < 0:
            for i in range(self.codec.n_tx):
                self._send_frame_io(i)
        else:
            first = self.k_last_tx + 1
            if self.k - first >= self.hyper:
                first = self.k - self.hyper + 1
            elif first > self.k:          # the substep count went back (a new run): this one's
                first = self.k
            memset(mark, 0, sizeof(mark))
            for kk in range(first, self.k + 1):
                s = <int>(kk % self.hyper)
                for i in range(self.txd_start[s], self.txd_start[s + 1]):
                    mark[self.txd_idx[i]] = 1
            for i in range(self.codec.n_tx):
                if mark[i]:
                    self._send_frame_io(i)
        self.k_last_tx = self.k

    cdef void _bus_counters(self) noexcept nogil:
        """The supervisor's bus inputs: the CanBus's counts before open_io plus the FrameIO's."""
        self.safety.inp.bus_error_frames = self.err_base + self.io.c.rx_error_frames
        self.safety.inp.bus_off = self.busoff_base + self.io.c.bus_off
        self.safety.inp.error_passive = self.passive_base + self.io.c.error_passive

    cdef void _safety_step(self, int status) noexcept nogil:
        cdef double t = self.k * self.substep_s
        cdef int state
        self._bus_counters()
        if self.safety.s.state == 0 and self.k_active >= 0 \
                and t - self.k_active * self.substep_s >= self.arm_delay_s:
            self._arm_supervisor(t)
        self.safety.inp.t_s = t
        self.safety.inp.substep = self.k % 240
        self.safety.inp.fresh_mask = self.meas.fresh_mask
        self.safety.inp.ctrl_status = status
        # for as long as the window lets an answer take (then they are late by the device)
        self.safety.inp.sync_late_substeps = \
            self.sync_grace if 0 <= self.k - self.k_grace <= self.safety.p.sync_window else 0
        self._safety_demand()
        state = self.safety.check(&self.meas, &self.cmd)
        if state == SAFETY_TRIPPED:
            self.safety.safe_command(&self.cmd)
            if self.t_trip < 0:
                self.t_trip = t
                self._send_safe_frames(True)
            elif self.k % self.substeps == 0:
                # while tripped: the E-stop and the DISABLED control words again every
                # major cycle (not NMT: the nodes are stopped already)
                self._send_safe_frames(False)

    # (the GIL only in these two: a Python local in a nogil function would take it at every exit)
    cdef void _arm_supervisor(self, double t) noexcept with gil:
        try:
            self.safety.arm(t)
        except BaseException as exc:  # noqa: B036 - raised after the substep
            self._defer(exc)

    cdef void _send_safe_frames(self, bint with_nmt) noexcept with gil:
        try:
            for name, values in self.safety.safe_frames():
                if with_nmt or self.codec.frame_id(name) != self.id_nmt:
                    self.send_named(name, values)
        except BaseException as exc:  # noqa: B036 - raised after the substep
            self._defer(exc)

    cdef void _safety_demand(self) noexcept nogil:
        """The controller's position demand for the following-error rule: its TD output,
        computed at the latest SRS substep (or at activation)."""
        cdef long lag
        if self.k_active < 0:
            self.safety.set_demand(NULL, NULL, 0.0)
            return
        lag = (self.k - self.ctrl.sch.srs_substep) % self.substeps
        if lag < 0:
            lag += self.substeps
        self.safety.set_demand(self.ctrl.diag.xd, self.ctrl.diag.xd_dot,
                               max(self.k - lag, self.k_active) * self.substep_s)

    def _meas_dict(self):
        return {"joint_pos_rad": [self.meas.joint_pos_rad[j] for j in range(3)],
                "p_a_pa": [self.meas.p_a_pa[j] for j in range(3)],
                "p_b_pa": [self.meas.p_b_pa[j] for j in range(3)],
                "strain": [self.meas.strain[0], self.meas.strain[1]],
                "fresh_mask": int(self.meas.fresh_mask), "sample_late_s": self.meas.sample_late_s}

    def lockstep_substep(self, double timeout_s=2.0):
        """SYNC, wait for this SYNC's answers, step, send the setpoints."""
        self.open_io()
        self._send_sync()
        self._lockstep_wait(timeout_s)
        return self._after_io()

    cdef void _lockstep_wait(self, double timeout_s):
        cdef long missing0 = self.missing_frames
        cdef double first = timeout_s
        if not self.expect_losses and self.t_trip < 0:
            # nothing is lost on a bus without injected faults: every answer comes, however
            # slow the machine is (a loaded host must not turn into "missing frames")
            with nogil:
                self._wait_substep(timeout_s, True, -1.0)
            return
        # a dead or silent bus (a fault) is found once; after that, and in the safe
        # state, do not stall the run on frames that will not come
        if self.t_trip >= 0 or self.quiet_substeps > 0:
            first = min(timeout_s, 0.005 + 0.05 * (self.quiet_substeps < 3))
        elif self.k > 100:
            # once this machine's answer time is known, a burst whose every frame was lost
            # (a lossy bus: 5 % drops empty a one-frame substep now and then) must not cost
            # the whole timeout: 50 x the mean answer time, at least 20 ms
            first = min(timeout_s, max(0.02, 50.0 * self.burst_mean_s))
        with nogil:
            self._wait_substep(first, True, self.burst_gap_s)
        if self.missing_frames > missing0:
            self.quiet_substeps += 1
        else:
            self.quiet_substeps = 0

    def attach(self, clock, schedule):
        self.clock = clock

    def io_and_step(self, substep_index, major_index, t_sched_s):
        """Worker interface of hdfra_rt.rt.loop (PyWorkerAdapter).

        Real time: SYNC, drain what has arrived, step, send. Lockstep (simulated clock):
        SYNC, wait for this SYNC's answers, step, send; the record's drained/done times
        are the wake time plus the wall-clock durations of those two phases."""
        from hdfra_rt.rt.loop import StepResult

        sent0, recv0, rej0 = self.frames_sent, self.frames_received, self.frames_rejected
        # the substep count since the loop's start (the loop passes the index within the
        # major cycle; after an overrun the skipped periods are skipped here too)
        if self.io is None:
            self.open_io()
        self.k = <long>(t_sched_s / self.substep_s + 0.5)
        self.substeps_run += 1        # under the GIL: the heartbeat bridge stops sending here
        w0 = time.monotonic_ns()
        if self.lockstep:
            self._send_sync()
            self._lockstep_wait(self.lockstep_timeout_s)
        else:
            with nogil:
                self._rt_io()
        w1 = time.monotonic_ns()
        self._after_io()
        w2 = time.monotonic_ns()
        if self.lockstep and self.clock is not None:
            base = self.clock.now_ns()
            t_drained, t_done = base + (w1 - w0), base + (w2 - w0)
        else:
            t_drained, t_done = w1, w2
        return StepResult(self.frames_sent - sent0, self.frames_received - recv0,
                          self.frames_rejected - rej0, t_drained, t_done, 0)

    def safe_stop(self):
        """Zero setpoints, valves DISABLED (fail-safe spool), NMT STOP all."""
        cdef int j
        if self.dead:
            return
        for j in range(3):
            self.cmd.valve_current_a[j] = 0.0
        try:
            for j in range(self.codec.n_tx):      # zero setpoints, DISABLED control words
                self.cmd.control_word[0] = self.cmd.control_word[1] = self.cmd.control_word[2] = self.cw_disabled
                self._send_frame(j)
            self.send_nmt(self.nmt_cmd["STOP"], 0)
        except Exception:       # noqa: BLE001 - a dead bus must not hide the stop
            pass

    def progress_fields(self):
        return {"k": self.k, "active": self.k_active >= 0, "sent": self.frames_sent,
                "received": self.frames_received, "rejected": self.frames_rejected,
                "missing": self.missing_frames}

    # ------------------------------------------------------------------ state
    def diag_into(self, double[::1] out):
        self.ctrl.diag_into(out)

    @property
    def command_currents(self):
        return np.array([self.cmd.valve_current_a[j] for j in range(3)])

    @property
    def codec_obj(self):
        return self.codec

    def bus_stats(self):
        counts = dict(self.codec.counters)
        return {"frames_sent": int(self.frames_sent), "frames_received": int(self.frames_received),
                "frames_rejected": int(self.frames_rejected), "missing_frames": int(self.missing_frames),
                "late_frames": int(self.late_frames), "catchup_syncs": int(self.catchup_syncs),
                "catchup_substeps": int(self.catchup_substeps),
                # real time: how late the SYNCs went out behind the substep grid (the
                # observer compensates the encoder samples by it: docs/control.md)
                "sync_late": {"timed": int(self.syncs_timed), "max_us": round(self.sync_late_max_s * 1e6, 1),
                              "over_100us": int(self.sync_late_count),
                              "late_encoder_samples": int(self.late_encoder_samples)},
                "rejected_by_reason": counts, "io_path": self.io_path,
                "frame_io": self.io.counters() if self.io is not None else None}

    def adapter_stats(self):
        """The bus adapter's counters (BusStats keys, hdfra_rt.can.bus): the CanBus's
        (commissioning, before open_io) plus the FrameIO's (the loop)."""
        stats = getattr(self.bus, "stats", None)
        out = stats.as_dict() if stats is not None else {k: 0 for k in _ADAPTER_KEYS}
        if self.io is None:
            return out
        c = self.io.counters()
        for key in _ADAPTER_KEYS:
            out[key] = out.get(key, 0) + int(c[key])
        classes = dict(out.get("error_classes") or {})
        for name, n in c["error_classes"].items():
            classes[name] = classes.get(name, 0) + int(n)
        out["error_classes"] = classes
        out["path"] = c["path"]
        for key in ("rx_kernel_drops", "rx_bad_size", "rx_overflow", "tx_overflow", "capture_dropped",
                    "tx_last_errno", "rx_last_errno"):
            out[key] = c[key]
        return out


cdef class NodeWorker(PyWorkerAdapter):
    """A ControllerNode as the loop's compiled worker (``node.cycle_worker()``; the
    Runtime takes it for any node). Once the loop has begun and the controller is active
    and armed, every real-time substep runs in C without the GIL (``rt_substep``): the
    capture and timing-log writers, the heartbeat bridge and the progress line can no
    longer hold the substep up. Lockstep, the substeps before activation and arming, and a
    node with a Python ``on_substep`` take the Python path (``io_and_step`` under the GIL,
    as ``PyWorkerAdapter``). ``python_substeps`` counts those."""
    cdef ControllerNode node
    cdef readonly long python_substeps
    cdef readonly long nogil_substeps

    def __init__(self, ControllerNode node not None):
        PyWorkerAdapter.__init__(self, node)
        self.node = node
        self.python_substeps = 0
        self.nogil_substeps = 0

    cdef int substep(self, TimingRecord* rec) noexcept nogil:
        cdef int rc
        if self.node._nogil_ready():
            self.nogil_substeps += 1
            rc = self.node.rt_substep(rec, rec.cycle * self.period_s)
            if rc < 0:
                self._take_node_error()
            return rc
        self.python_substeps += 1
        return self._python_substep(rec)

    # (no Python local in substep itself: its exit would take the GIL every substep)
    cdef int _python_substep(self, TimingRecord* rec) noexcept with gil:
        return self.call(rec)

    cdef void _take_node_error(self) noexcept with gil:
        try:
            self.node.raise_deferred()
        except BaseException as exc:  # noqa: B036 - the runtime re-raises it
            self.error = exc
