# cython: language_level=3
"""Compiled cycle workers of the loop bench (and the `run --worker synthetic` bring-up).

FrameReplayWorker: the loop bench's worker. Per substep, all without the GIL on the raw
path: SYNC out, the frames received since the last substep drained (FrameIO.recv_batch),
the compiled composite controller stepped on the next measurement of a recorded
sequence, the frames the bus profile's loop schedule has the controller send this
substep (setpoints, control words) encoded by the compiled codec and sent. The bench's
stand-in devices (EchoNode: a second FrameIO endpoint on the same bus, in a thread of
its own that holds no GIL and runs SCHED_OTHER like the log writer) answer every SYNC
with the 3 pressure frames of the profile, as devices would, so the loop's records hold the controller's work only.
Given a PythonCanFrameIO the worker runs the same code over python-can (the GIL taken
inside each I/O call): --compare-python-path.

SyntheticWorker: a compiled cycle worker doing representative work.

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
from libc.stdint cimport int64_t, uint8_t, uint16_t, uint32_t, uint64_t
from libc.string cimport memset

from hdfra_rt.rt.loop cimport CycleWorker, TimingRecord, Clock
from hdfra_rt.can.frameio cimport FrameIO, CanFrame, FRAMEIO_RX_BATCH
from hdfra_rt.can.codec cimport ControllerCodec, CODEC_MAX_TX, CODEC_MAX_DLC
from hdfra_rt.core.controllers cimport Controller
from hdfra_rt.io_types cimport Measurement, Command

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


#: the longest loop-schedule hyperperiod the replay worker holds (substeps)
DEF MAX_HYPER = 256


def bench_frames(profile, codec, major_period_s, substeps):
    """(echo frames, Command frames) of the bench for a bus profile: the three pressure
    frames the stand-in devices answer each SYNC with, as (id, dlc); and per substep of
    the loop schedule's hyperperiod the Command-frame indices the controller sends
    (``codec``: the profile's ControllerCodec)."""
    echo = []
    for j in (1, 2, 3):
        info = codec.info(profile.require("pressure.a", joint=j).message)
        echo.append((info.frame_id, info.dlc))
    sched = profile.schedule(major_period_s, substeps)
    tx = {codec.tx_frame(i)[0]: i for i in range(codec.n_tx)}
    hyper = sched.hyperperiod_substeps()
    due = [[tx[n] for n in sched.due(k, trigger="loop") if n in tx] for k in range(hyper)]
    return echo, due


cdef class EchoNode:
    """Stand-in devices for the loop bench: answer each SYNC with the echo frames, in a
    thread of their own (``run``), without the GIL on a raw FrameIO."""
    cdef FrameIO io
    cdef CanFrame rx[FRAMEIO_RX_BATCH]
    cdef CanFrame echo[8]
    cdef int n_echo
    cdef uint32_t sync_id
    cdef int halt
    cdef readonly long answered
    cdef readonly long syncs
    cdef object avoid_cpu

    def __init__(self, FrameIO io not None, uint32_t sync_id, echo, avoid_cpu=None):
        """``echo``: (frame id, dlc) of each answer to a SYNC (zero data)."""
        cdef int i
        self.io = io
        self.sync_id = sync_id
        self.avoid_cpu = avoid_cpu
        memset(self.echo, 0, sizeof(self.echo))
        self.n_echo = min(len(echo), 8)
        for i in range(self.n_echo):
            self.echo[i].can_id = echo[i][0]
            self.echo[i].len = echo[i][1]

    def run(self):
        from hdfra_rt.rt.timing_log import _demote_current_thread

        _demote_current_thread(self.avoid_cpu)      # another node: not the loop's priority or CPU
        with nogil:
            self._serve()

    cdef void _serve(self) noexcept nogil:
        cdef int n, i
        cdef bint saw_sync
        while not self.halt:
            if not self.io.wait_rx(20000000):        # 20 ms: re-check halt
                continue
            n = self.io.recv_batch(self.rx, FRAMEIO_RX_BATCH)
            saw_sync = False
            for i in range(n):
                if self.rx[i].can_id == self.sync_id:
                    saw_sync = True
                    self.syncs += 1
            if saw_sync:
                self.answered += self.io.send_frames(self.echo, self.n_echo)

    def stop(self):
        self.halt = 1


cdef class FrameReplayWorker(CycleWorker):
    """See the module docstring. ``io``: the controller's FrameIO; ``plant_io``: the
    stand-in plant's (None: no echo, e.g. a real bus with real devices would answer)."""
    cdef FrameIO io
    cdef Controller ctrl
    cdef ControllerCodec codec
    cdef double[:, ::1] pos
    cdef double[:, ::1] pa
    cdef double[:, ::1] pb
    cdef double[:, ::1] strain
    cdef unsigned int[::1] fresh
    cdef Measurement meas
    cdef Command cmd
    cdef CanFrame rx[FRAMEIO_RX_BATCH]
    cdef readonly EchoNode echo_node
    cdef object echo_thread
    cdef tuple _echo_ids
    cdef uint32_t sync_id
    cdef int sync_dlc
    cdef uint32_t tx_id[CODEC_MAX_TX]
    cdef int tx_dlc[CODEC_MAX_TX]
    cdef int n_due[MAX_HYPER]
    cdef int due[MAX_HYPER][CODEC_MAX_TX]
    cdef int hyper
    cdef long n
    cdef readonly object recording
    cdef readonly long total_sent
    cdef readonly long total_received
    cdef readonly int status_any
    cdef readonly bint stopped

    def __init__(self, FrameIO io not None, FrameIO plant_io=None, long cycles=10000, config=None):
        from hdfra_rt.bench.core import synthetic_recording
        from hdfra_rt.config.controller import load_controller_config
        from hdfra_rt.core.controllers import make_controller
        import numpy as np

        cdef int i
        cfg = config or load_controller_config()
        rec = synthetic_recording(cfg, duration_s=min(cycles, 20_000) * cfg.substep_s + 0.02)
        self.recording = rec
        self.pos = np.ascontiguousarray(rec["pos"])
        self.pa = np.ascontiguousarray(rec["pa"])
        self.pb = np.ascontiguousarray(rec["pb"])
        self.strain = np.ascontiguousarray(rec["strain"])
        self.fresh = np.ascontiguousarray(rec["fresh"], dtype=np.uintc)
        self.n = self.fresh.shape[0]
        self.ctrl = make_controller("cc", cfg)
        self.ctrl.set_reference(rec["table"], cfg.substep_s)
        self.ctrl.activate(rec["meas0"])
        prof = cfg.bus.profile()
        self.codec = ControllerCodec(prof, bus=cfg.bus)
        self.io = io
        self.sync_id = self.codec.sync_id
        self.sync_dlc = self.codec.msgs[self.codec.i_sync].dlc
        for i in range(self.codec.n_tx):
            _name, fid, dlc, _sp = self.codec.tx_frame(i)
            self.tx_id[i], self.tx_dlc[i] = fid, dlc
        echo, due = bench_frames(prof, self.codec, cfg.major_period_s, cfg.substeps)
        if len(due) > MAX_HYPER:
            raise ValueError(f"bus profile {prof.name}: loop schedule of {len(due)} substeps, "
                             f"the replay worker holds {MAX_HYPER}")
        self.hyper = len(due)
        for k in range(self.hyper):
            self.n_due[k] = len(due[k])
            for j in range(len(due[k])):
                self.due[k][j] = due[k][j]
        memset(&self.meas, 0, sizeof(Measurement))
        memset(&self.cmd, 0, sizeof(Command))
        self._echo_ids = tuple(fid for fid, _dlc in echo)
        self.echo_node = EchoNode(plant_io, self.sync_id, echo) if plant_io is not None else None

    def attach(self, Clock clock, schedule):
        import threading

        CycleWorker.attach(self, clock, schedule)
        if self.echo_node is not None and self.echo_thread is None:
            self.echo_thread = threading.Thread(target=self.echo_node.run, name="hdfra-bench-devices",
                                                daemon=True)
            self.echo_thread.start()

    @property
    def echo_ids(self):
        return self._echo_ids

    @property
    def controller_rx_ids(self):
        """What the controller's endpoint must receive (kernel filters on SocketCAN)."""
        return self.echo_ids

    @property
    def plant_rx_ids(self):
        return (self.sync_id,) + tuple(self.tx_id[i] for i in range(self.codec.n_tx))

    cdef int substep(self, TimingRecord* rec) noexcept nogil:
        cdef long k = <long>(rec.cycle % <uint64_t>self.n)
        cdef int h = <int>(rec.cycle % <uint64_t>self.hyper)
        cdef uint8_t sync[CODEC_MAX_DLC]
        cdef uint8_t out[CODEC_MAX_TX][CODEC_MAX_DLC]
        cdef int got, sent, j, i
        self.codec.encode_sync(<uint8_t>(rec.cycle % 240 + 1), sync)
        sent = self.io.send(self.sync_id, sync, self.sync_dlc)
        got = self.io.recv_batch(self.rx, FRAMEIO_RX_BATCH)
        rec.t_drained_ns = self.clock.c_now_ns()
        for j in range(3):
            self.meas.joint_pos_rad[j] = self.pos[k, j]
            self.meas.p_a_pa[j] = self.pa[k, j]
            self.meas.p_b_pa[j] = self.pb[k, j]
        self.meas.strain[0] = self.strain[k, 0]
        self.meas.strain[1] = self.strain[k, 1]
        self.meas.fresh_mask = self.fresh[k]
        self.status_any |= self.ctrl.substep(&self.meas, &self.cmd)
        for j in range(self.n_due[h]):
            self.codec.encode_frame(self.due[h][j], &self.cmd, out[j])
        rec.t_done_ns = self.clock.c_now_ns()
        for j in range(self.n_due[h]):
            i = self.due[h][j]
            sent += self.io.send(self.tx_id[i], out[j], self.tx_dlc[i])
        rec.frames_sent = <uint16_t>sent
        rec.frames_received = <uint16_t>got
        self.total_sent += sent
        self.total_received += got
        return 0

    def safe_stop(self):
        """Zero set-points in every Command frame (control words as the codec builds them
        from a zero command)."""
        cdef uint8_t out[CODEC_MAX_DLC]
        cdef int j
        if self.stopped:
            return
        self.stopped = True
        for j in range(3):
            self.cmd.valve_current_a[j] = 0.0
        for j in range(self.codec.n_tx):
            self.codec.encode_frame(j, &self.cmd, out)
            self.io.send(self.tx_id[j], out, self.tx_dlc[j])
        if self.echo_thread is not None:
            self.echo_node.stop()
            self.echo_thread.join(2.0)

    def progress_fields(self):
        return {"tx": str(self.total_sent), "rx": str(self.total_received), "path": self.io.path}
