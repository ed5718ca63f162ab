# cython: language_level=3
"""The controller as a CAN node: SYNC producer, process-data consumer, setpoint producer.

One object for every way the controller meets a bus:
  * lockstep HIL (`run_lockstep`): each substep sends SYNC, waits for exactly the frames
    the schedule says the devices answer with, runs the controller, sends the setpoints;
  * real time (`io_and_step`, the worker interface of hdfra_rt.rt.loop): the same
    substep, driven by the loop's absolute deadlines, draining whatever has arrived.
Which frames it sends when is the bus profile's schedule (its codec and schedule say it:
hdfra_rt.can.profile): SYNC every substep (with a counter where the profile has one), the
Command frames (one shared setpoint frame, or each valve's RPDO1 with its control word)
and the controller heartbeat on their loop entries. The valves' control word is
DEVICE_MODE_ACTIVE until a trip, DISABLED after (level-triggered: in every frame that
carries it). Boot (CiA 301 / docs/hil.md "Device boot sequence"): the devices'
boot-up or heartbeat, then NMT START all (after SDO commissioning where the caller runs
it: hdfra_rt.commissioning); the controller is activated (bumpless) on the first substep
where every quantity has been received.
The decode -> controller -> encode path works on C structs; python-can calls hold the GIL.
"""
import time

import can
import numpy as np

from libc.stdint cimport uint8_t, uint32_t
from libc.string cimport memset
from libc.math cimport isfinite

from hdfra_rt.io_types cimport Measurement, Command, FRESH_ENCODERS, FRESH_PRESSURES, FRESH_STRAINS
from hdfra_rt.can.codec cimport ControllerCodec, RX_OK, CODEC_MAX_DLC, S_CONTROL_WORD
from hdfra_rt.core.controllers cimport Controller
from hdfra_rt.safety.supervisor cimport Supervisor, SAFETY_TRIPPED

from .errors import NotReadyError

REJECT_REASONS = ("unknown_id", "wrong_dlc", "bad_crc", "repeated_counter", "counter_jump", "out_of_range")


def _choices(db, message, signal):
    """{name: code} of a DBC value table (the DBC is the only place codes are written)."""
    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    if not sig.choices:
        raise ValueError(f"DBC: {message}.{signal} has no value table")
    return {str(name): int(code) for code, name in sig.choices.items()}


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
    cdef object on_substep        # optional callback(node) after each substep (logging)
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

    def __init__(self, bus, controller, schedule, codec=None, on_substep=None):
        """``schedule``: the bus profile's schedule; ``codec``: the profile's
        ``ControllerCodec`` (default: the default controller configuration's)."""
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
        self.cw_active = self.cw["DEVICE_MODE_ACTIVE"]
        self.cw_disabled = self.cw["DISABLED"]
        memset(&self.meas, 0, sizeof(Measurement))
        memset(&self.cmd, 0, sizeof(Command))
        self.k = 0
        self.substeps_run = 0
        self.k_active = -1
        self.have_all = 0
        self.on_substep = on_substep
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
        data = self.codec.encode(name, values)
        msg = can.Message(arbitration_id=self.codec.frame_id(name), data=data, is_extended_id=False)
        if not self.dead and self.bus.send(msg) is not False:
            self.frames_sent += 1

    # ------------------------------------------------------------------ frames out
    cdef bint _send(self, uint32_t frame_id, const uint8_t* data, int n):
        if self.dead:
            return False
        msg = can.Message(arbitration_id=frame_id, data=bytes(<uint8_t[:n]>data) if n else b"",
                          is_extended_id=False)
        ok = self.bus.send(msg)
        if ok is None or ok:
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

    cdef void _send_sync(self):
        cdef uint8_t out[CODEC_MAX_DLC]
        cdef int n = self.codec.msgs[self.codec.i_sync].dlc
        self.codec.encode_sync(<uint8_t>(self.k % self.sync_overflow + 1) if self.sync_overflow else 0, out)
        self._send(self.id_sync, out, n)

    # ------------------------------------------------------------------ frames in
    cdef int _take(self, object msg):
        cdef int status
        cdef Py_ssize_t n
        cdef const uint8_t[::1] view
        if msg.arbitration_id in self.own_ids:
            return RX_OK                  # our own frames echoed by some interfaces
        if msg.arbitration_id == self.estop_id:
            # an external E-stop (another sender on the safety id): the supervisor's input
            if self.safety is not None and len(msg.data) > 0:
                raw = bytes(msg.data)
                view = raw
                self.safety.on_frame(<uint32_t>msg.arbitration_id, &view[0], <int>len(raw),
                                     self.k * self.substep_s)
            self.frames_received += 1
            return RX_OK
        status = self.codec.decode_message_into(&self.meas, msg)
        self.frames_received += 1
        if status != RX_OK:
            self.frames_rejected += 1
        return status

    def drain(self, int max_frames=256):
        for msg in self.bus.drain(max_frames):
            self._take(msg)

    def wait_for(self, frozenset ids, double timeout_s, bint count_missing=True, double gap_s=-1.0):
        """Receive until every id in `ids` has been accepted, or the timeout.

        gap_s >= 0: once a frame has arrived, wait at most gap_s for the next one (the
        devices answer a SYNC in one burst; a frame missing from a burst is late or lost,
        and waiting the whole timeout for it would stall a lockstep run)."""
        cdef set pending = set(ids)
        cdef double gap
        t0 = time.perf_counter()
        deadline = t0 + timeout_s
        # the quiet gap adapts to how long this machine takes to answer a SYNC (an
        # emulated guest is 30 times slower than the host): 5 x the mean burst time
        gap = max(gap_s, 5.0 * self.burst_mean_s) if gap_s >= 0.0 else -1.0
        while pending:
            now = time.perf_counter()
            left = deadline - now
            if left <= 0:
                if count_missing:
                    self.missing_frames += len(pending)
                else:
                    self.late_frames += len(pending)
                return False
            msg = self.bus.recv(min(left, 0.05))
            if msg is None:
                continue
            if self._take(msg) == RX_OK:
                pending.discard(msg.arbitration_id)
            if gap >= 0.0:
                deadline = min(deadline, time.perf_counter() + gap)
        if ids:
            self.burst_mean_s += 0.05 * ((time.perf_counter() - t0) - self.burst_mean_s)
        return True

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
        while seen != wanted:
            now = time.perf_counter()
            if now > deadline:
                raise NotReadyError(f"no boot-up heartbeat within {nodes_timeout_s:g} s (--boot-timeout) from: "
                                    + ", ".join(sorted(wanted - seen)))
            if status is not None and now >= next_status:
                next_status += status_every_s
                status(sorted(wanted - seen), now - t0)
            msg = self.bus.recv(0.05)
            if msg is None:
                continue
            self._take(msg)
            health = self.codec.node_health()
            seen = {name for name in wanted if health["nodes"].get(name, {}).get("heartbeats", 0) > 0}
        self.send_nmt(self.nmt_cmd["START"], 0)
        self.send_heartbeat()
        # the valves are enabled from the first substep on, once setpoints flow: their
        # setpoint watchdog starts at enable, and the loop may start well after boot

    # ------------------------------------------------------------------ one substep
    cdef int _after_io(self):
        """Controller step on what arrived, then the setpoints (and periodic frames)."""
        cdef int status = 0, j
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
        if self.k_active >= 0:
            with nogil:
                status = self.ctrl.substep(&self.meas, &self.cmd)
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
        for i in (range(self.codec.n_tx) if self.k == 0 else self.tx_due[self.k % self.hyper]):
            self._send_frame(i)
        # on its substep, or late when an overrun skipped that substep (the valves'
        # consumer time counts from the last one they heard)
        if self.hb_due[self.k % self.hyper] or (
                self.hb_period and self.k - self.k_last_hb >= self.hb_period):
            self.send_heartbeat()
            self.k_last_hb = self.k
        self.meas.fresh_mask = 0
        if self.on_substep is not None:
            self.on_substep(self)
        self.k += 1
        return status

    cdef void _safety_step(self, int status):
        cdef Supervisor sup = self.safety
        cdef double t = self.k * self.substep_s
        cdef int state
        sup.set_bus_counters(self.bus.stats)
        if sup.s.state == 0 and self.k_active >= 0 \
                and t - self.k_active * self.substep_s >= self.arm_delay_s:
            sup.arm(t)
        sup.inp.t_s = t
        sup.inp.substep = self.k % 240
        sup.inp.fresh_mask = self.meas.fresh_mask
        sup.inp.ctrl_status = status
        self._safety_demand(sup)
        with nogil:
            state = sup.check(&self.meas, &self.cmd)
        if state == SAFETY_TRIPPED:
            sup.safe_command(&self.cmd)
            if self.t_trip < 0:
                self.t_trip = t
                for name, values in sup.safe_frames():
                    self.send_named(name, values)
            elif self.k % self.substeps == 0:
                # while tripped: the E-stop and the DISABLED control words again every
                # major cycle (not NMT: the nodes are stopped already)
                for name, values in sup.safe_frames():
                    if self.codec.frame_id(name) != self.id_nmt:
                        self.send_named(name, values)

    cdef void _safety_demand(self, Supervisor sup):
        """The controller's position demand for the following-error rule: its TD output,
        computed at the latest SRS substep (or at activation)."""
        cdef long lag
        if self.k_active < 0:
            sup.set_demand(NULL, NULL, 0.0)
            return
        lag = (self.k - self.ctrl.sch.srs_substep) % self.substeps
        if lag < 0:
            lag += self.substeps
        sup.set_demand(self.ctrl.diag.xd, self.ctrl.diag.xd_dot,
                       max(self.k - lag, self.k_active) * self.substep_s)

    def _meas_dict(self):
        return {"joint_pos_rad": [self.meas.joint_pos_rad[j] for j in range(3)],
                "p_a_pa": [self.meas.p_a_pa[j] for j in range(3)],
                "p_b_pa": [self.meas.p_b_pa[j] for j in range(3)],
                "strain": [self.meas.strain[0], self.meas.strain[1]],
                "fresh_mask": int(self.meas.fresh_mask)}

    def lockstep_substep(self, double timeout_s=2.0):
        """SYNC, wait for this SYNC's answers, step, send the setpoints."""
        self._send_sync()
        self._lockstep_wait(timeout_s)
        return self._after_io()

    cdef void _lockstep_wait(self, double timeout_s):
        cdef long missing0 = self.missing_frames
        cdef double first = timeout_s
        if not self.expect_losses and self.t_trip < 0:
            # nothing is lost on a bus without injected faults: every answer comes, however
            # slow the machine is (a loaded host must not turn into "missing frames")
            self.wait_for(self.expected[self.k % self.hyper], timeout_s, True, -1.0)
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
        self.wait_for(self.expected[self.k % self.hyper], first, True, self.burst_gap_s)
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
        self.k = <long>(t_sched_s / self.substep_s + 0.5)
        self.substeps_run += 1
        w0 = time.monotonic_ns()
        self._send_sync()
        if self.lockstep:
            self._lockstep_wait(self.lockstep_timeout_s)
        else:
            # the devices answer a SYNC within a few hundred microseconds: wait for this
            # SYNC's process data up to answer_timeout_s, then go on with what arrived
            # (a late frame is used in the next substep; the safety chain sees the gap)
            self.wait_for(self.expected[self.k % self.hyper], self.answer_timeout_s, False)
            self.drain()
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
                "late_frames": int(self.late_frames),
                "rejected_by_reason": counts}
