# cython: language_level=3
"""The safety supervisor: a fixed check after every controller substep.

Per substep the caller fills ``inp`` (time, substep index, fresh bits, controller status;
with a ``ControllerCodec`` attached the node health and rejection counters are gathered
from it) and calls ``check(&meas, &cmd)`` (``noexcept nogil``, no allocation). The first
cause found while ARMED trips: the state becomes TRIPPED, the cause, time and values are
kept, an event is written to a preallocated ring, and from then on the caller applies
``safe_command`` (zero currents, DISABLED control words) and sends the safe-state frames
(``safe_frames()``: EStop, control words, setpoints, NMT stop). Leaving the safe state
takes ``rearm()``, which succeeds only when no cause persists; the caller then
re-activates the controller (bumpless: seeded from the current measurement).

Rules, thresholds and detection bounds: docs/safety.md; defaults: safety.toml.
"""
import math

from libc.math cimport exp, fabs, rint, isfinite, INFINITY
from libc.stdint cimport uint8_t, uint16_t, uint32_t, uint64_t, int32_t, int64_t
from libc.string cimport memset

from hdfra_rt.io_types cimport Measurement, Command
from hdfra_rt.can.codec cimport Codec, ControllerCodec, NodeHealth, N_STATUS, CODEC_MAX_SIGNALS
from hdfra_rt.can.codec cimport MeasurementBuffer, CommandBuffer

from .config import SafetyConfig, load_safety_config

# controller status bits (hdfra_rt/core/controllers.pxd CtrlStatus; a test keeps them equal)
cdef enum:
    CTRL_NONFINITE_INPUT = 1
    CTRL_NONFINITE_OUTPUT = 2
    CTRL_SATURATED = 4
    CTRL_NOT_ACTIVE = 16

#: event causes (EMCY, E2E, late frame, ...) block a re-arm for this long after the last one
cdef double EVENT_HOLD_S = 0.1
cdef double EPS_T = 1e-9
CTRL_BITS = {"CTRL_NONFINITE_INPUT": CTRL_NONFINITE_INPUT, "CTRL_NONFINITE_OUTPUT": CTRL_NONFINITE_OUTPUT,
             "CTRL_SATURATED": CTRL_SATURATED, "CTRL_NOT_ACTIVE": CTRL_NOT_ACTIVE}

#: the monitored inputs, in SafetyParams order: the message carrying each role (per joint)
INPUT_ROLES = (("encoder.position", 1), ("encoder.position", 2), ("encoder.position", 3),
               ("pressure.a", 1), ("pressure.a", 2), ("pressure.a", 3), ("strain.gauge1", None),
               ("valve.status_word", 1), ("valve.status_word", 2), ("valve.status_word", 3))
_FRESH = ("enc_j1", "enc_j2", "enc_j3", "pres_j1", "pres_j2", "pres_j3", "strain_l3",
          "valve_j1", "valve_j2", "valve_j3")

CAUSE_NAMES = {
    CAUSE_NONE: "none", CAUSE_TIMEOUT: "timeout", CAUSE_HEARTBEAT: "heartbeat",
    CAUSE_NODE_STATE: "node_state", CAUSE_VALVE_FAULT: "valve_fault",
    CAUSE_VALVE_STATE: "valve_state", CAUSE_EMCY: "emcy", CAUSE_ESTOP: "estop",
    CAUSE_SENSOR_STATUS: "sensor_status", CAUSE_POSITION_LIMIT: "position_limit",
    CAUSE_VELOCITY_LIMIT: "velocity_limit", CAUSE_PRESSURE_LIMIT: "pressure_limit",
    CAUSE_NONFINITE_INPUT: "nonfinite_input", CAUSE_NONFINITE_OUTPUT: "nonfinite_output",
    CAUSE_SATURATION: "saturation", CAUSE_E2E_ERRORS: "e2e_errors",
    CAUSE_LATE_FRAME: "late_frame", CAUSE_BUS_ERRORS: "bus_errors",
    CAUSE_SENSOR_STUCK: "sensor_stuck", CAUSE_EXTERNAL: "external", CAUSE_NOT_SEEN: "not_seen",
    CAUSE_FOLLOWING_ERROR: "following_error",
}
CAUSE_TEXT = {
    CAUSE_NONE: "no cause",
    CAUSE_TIMEOUT: "{target}: no frame for {value_ms:.1f} ms (timeout {limit_ms:.1f} ms)",
    CAUSE_HEARTBEAT: "{target}: no heartbeat for {value_ms:.0f} ms (timeout {limit_ms:.0f} ms)",
    CAUSE_NODE_STATE: "{target}: heartbeat reports NMT state {code}, not OPERATIONAL",
    CAUSE_VALVE_FAULT: "{target}: status word {code} is a fault state",
    CAUSE_VALVE_STATE: "{target}: status word {code}, expected DEVICE_MODE_ACTIVE",
    CAUSE_EMCY: "{target}: EMCY error code 0x{code:04X}",
    CAUSE_ESTOP: "E-stop active (reason {code})",
    CAUSE_SENSOR_STATUS: "{target}: sensor status {code}",
    CAUSE_POSITION_LIMIT: "{target}: position {value:.4g} rad outside the limit {limit:.4g} rad",
    CAUSE_VELOCITY_LIMIT: "{target}: speed {value:.4g} rad/s above {limit:.4g} rad/s",
    CAUSE_PRESSURE_LIMIT: "{target}: pressure {value_mpa:.3f} MPa beyond {limit_mpa:.3f} MPa",
    CAUSE_NONFINITE_INPUT: "{target}: non-finite measurement",
    CAUSE_NONFINITE_OUTPUT: "{target}: non-finite controller output",
    CAUSE_SATURATION: "controller output saturated for {value_ms:.0f} ms (limit {limit_ms:.0f} ms)",
    CAUSE_E2E_ERRORS: "{target}: {value:.0f} E2E rejections within {limit_ms:.0f} ms",
    CAUSE_LATE_FRAME: "{target}: frame {code} substeps after its SYNC (window {limit:.0f}), late frame {value:.0f} within the late window",
    CAUSE_BUS_ERRORS: "CAN bus errors: {value:.0f} ({target})",
    CAUSE_SENSOR_STUCK: "{target}: reading repeated for {code} samples after moving",
    CAUSE_EXTERNAL: "trip requested: {target}",
    CAUSE_NOT_SEEN: "{target}: never received",
    CAUSE_FOLLOWING_ERROR: "{target}: following error {value:.4g} rad beyond the window {limit:.4g} rad for {code} ms",
}
EVENT_KINDS = {EV_TRIP: "trip", EV_CAUSE: "cause", EV_WARNING: "warning", EV_ARM: "arm",
               EV_REARM: "rearm", EV_REFUSED: "refused", EV_LOSSY_ON: "lossy_on",
               EV_LOSSY_OFF: "lossy_off"}
STATE_NAMES = {SAFETY_INACTIVE: "inactive", SAFETY_ARMED: "armed", SAFETY_TRIPPED: "tripped"}
#: EStop Reason the supervisor sends for a trip cause (DBC table EStopReason)
_ESTOP_REASON_OF = {
    CAUSE_TIMEOUT: "WATCHDOG", CAUSE_HEARTBEAT: "WATCHDOG", CAUSE_NODE_STATE: "DEVICE_FAULT",
    CAUSE_VALVE_FAULT: "DEVICE_FAULT", CAUSE_VALVE_STATE: "DEVICE_FAULT", CAUSE_EMCY: "DEVICE_FAULT",
    CAUSE_SENSOR_STATUS: "DEVICE_FAULT", CAUSE_SENSOR_STUCK: "DEVICE_FAULT",
    CAUSE_E2E_ERRORS: "BUS_FAULT", CAUSE_LATE_FRAME: "BUS_FAULT", CAUSE_BUS_ERRORS: "BUS_FAULT",
    CAUSE_EXTERNAL: "OPERATOR",
}
_IS_EVENT = {CAUSE_EMCY, CAUSE_VELOCITY_LIMIT, CAUSE_NONFINITE_OUTPUT, CAUSE_E2E_ERRORS,
             CAUSE_LATE_FRAME, CAUSE_BUS_ERRORS, CAUSE_EXTERNAL}

# cause bit masks
cdef uint32_t EVENT_MASK = ((1u << CAUSE_EMCY) | (1u << CAUSE_VELOCITY_LIMIT) |
                            (1u << CAUSE_NONFINITE_OUTPUT) | (1u << CAUSE_E2E_ERRORS) |
                            (1u << CAUSE_LATE_FRAME) | (1u << CAUSE_BUS_ERRORS) |
                            (1u << CAUSE_EXTERNAL))
# level causes that do not block a re-arm (the enable sequence follows it; the controller's
# bumpless re-activation after the re-arm seeds its demand from the measured position)
cdef uint32_t NONBLOCKING_MASK = (1u << CAUSE_VALVE_STATE) | (1u << CAUSE_FOLLOWING_ERROR)


def _choices(db, message, signal):
    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    if not sig.choices:
        raise ValueError(f"DBC: {message}.{signal} has no value table")
    return {str(v): int(k) for k, v in sig.choices.items()}


def _code(table, name, message, signal):
    if name not in table:
        raise ValueError(f"DBC: {message}.{signal} lacks the value {name!r} the supervisor needs")
    return table[name]


cdef inline void _stuck_update(SafetyState* s, int m, int ch, double v) noexcept nogil:
    cdef double d
    if s.have_val[m] & (1 << ch):
        d = fabs(v - s.val[m][ch])
        if d == 0.0:
            s.same[m][ch] += 1
        else:
            s.same[m][ch] = 0
            s.act[m][ch] += 0.5 * (d - s.act[m][ch])
    else:
        s.have_val[m] |= <uint8_t>(1 << ch)
        s.same[m][ch] = 0
        s.act[m][ch] = 0.0
    s.val[m][ch] = v


cdef inline int _window_push(double* ring, int32_t* n, double t, int count, int need,
                             double window) noexcept nogil:
    """Record ``count`` occurrences at ``t`` in a time ring; returns how many of the
    last ``need`` fall within ``window`` of ``t`` (``need`` if the threshold is met)."""
    cdef int i, k, hits = 0
    for i in range(count if count < SAFETY_WIN else SAFETY_WIN):
        ring[n[0] % SAFETY_WIN] = t
        n[0] += 1
    k = n[0] if n[0] < need else need
    for i in range(k):
        if t - ring[(n[0] - 1 - i) % SAFETY_WIN] <= window + EPS_T:
            hits += 1
    return hits


cdef class Supervisor:
    """The compiled safety supervisor (see the module docstring and docs/safety.md).

    ``Supervisor(config=None, *, codec=None, profile=None, major_period_s=0.01, substeps=10,
    current_limit_a=None)``: ``config`` a ``SafetyConfig``, a TOML path or None
    (packaged ``safety.toml``); ``profile`` the bus profile (default: the codec's, else the
    default profile); ``codec`` an optional ``ControllerCodec`` to gather node
    health and rejection counters from (its alive-counter tolerance for the monitored
    inputs and heartbeats is set to ``e2e.max_delta_counter``); ``current_limit_a``
    overrides ``output.current_limit_a`` (pass the controller's
    ``limits.valve_current_max_a``).
    """

    def __init__(self, config=None, *, codec=None, profile=None, double major_period_s=0.01,
                 int substeps=10, current_limit_a=None):
        from hdfra_rt.can.codec import FRESH_BITS
        from hdfra_rt.can.profile import load_profile

        cdef int m, j
        if isinstance(config, SafetyConfig):
            cfg = config
        else:
            cfg = load_safety_config(config)
        self.config = cfg
        prof = codec.profile if codec is not None else load_profile(profile)
        self.profile = prof
        db = prof.db
        self.db = db
        sched = prof.schedule(major_period_s, substeps)
        substep_s = sched.substep_s
        v = cfg.values
        memset(&self.p, 0, sizeof(SafetyParams))
        p = &self.p
        kinds = ("encoder",) * 3 + ("pressure",) * 3 + ("strain",) + ("valve_status",) * 3
        self.input_names = tuple(prof.require(role, joint=j).message for role, j in INPUT_ROLES)
        for m in range(SAFETY_N_MON):
            name = self.input_names[m]
            e = sched.entry(name)
            p.period_k[m] = sched.period_substeps(e)
            p.phase_k[m] = e.phase
            p.period_s[m] = p.period_k[m] * substep_s
            p.fresh_bit[m] = FRESH_BITS[_FRESH[m]]
            p.timeout_s[m] = v[f"timeouts.{kinds[m]}_s"]
            p.timeout_lossy_s[m] = v[f"timeouts.{kinds[m]}_lossy_s"]
            sk = {"encoder": "encoder", "pressure": "pressure", "strain": "strain"}.get(kinds[m])
            if sk is not None:
                p.stuck_n[m] = v[f"stuck.{sk}_samples"]
                p.stuck_act[m] = v["stuck.strain_activity" if sk == "strain" else f"stuck.{sk}_activity_" + ("rad" if sk == "encoder" else "pa")]
            if p.timeout_s[m] <= p.period_s[m]:
                from ..errors import ConfigError
                raise ConfigError(cfg.source, f"timeouts.{kinds[m]}_s",
                                  f"{p.timeout_s[m]:g} s does not exceed the {name} period {p.period_s[m]:g} s")
        p.sync_window = v["sync_window.substeps"]
        p.late_max = v["sync_window.max_late"]
        p.late_window_s = v["sync_window.late_window_s"]
        for m in range(SAFETY_N_MON):
            # a stream late frame after frame must reach late_max within the window
            if p.period_k[m] > 1 and p.late_window_s + 1e-9 < (p.late_max - 1) * p.period_s[m]:
                from ..errors import ConfigError
                raise ConfigError(cfg.source, "sync_window.late_window_s",
                                  f"{p.late_window_s:g} s is shorter than {p.late_max - 1} period{'s' if p.late_max > 2 else ''} of "
                                  f"{self.input_names[m]} ({p.period_s[m]:g} s): a delayed {self.input_names[m]} "
                                  f"would never trip")
        p.hb_timeout_s = v["timeouts.heartbeat_s"]
        p.hb_timeout_lossy_s = v["timeouts.heartbeat_lossy_s"]
        p.loss_tau_s = v["loss.time_constant_s"]
        p.corroboration = v["loss.corroboration_misses"]
        for j in range(3):
            p.pos_min[j] = v["limits.position_min_rad"][j]
            p.pos_max[j] = v["limits.position_max_rad"][j]
            p.vel_max[j] = v["limits.velocity_max_rad_s"][j]
        p.p_max = v["limits.pressure_max_pa"]
        p.p_min = v["limits.pressure_min_pa"]
        p.p_min_persist_s = v["limits.pressure_min_persist_s"]
        p.i_limit = float(current_limit_a) if current_limit_a is not None else v["output.current_limit_a"]
        if not (p.i_limit > 0 and math.isfinite(p.i_limit)):
            raise ValueError("current_limit_a must be > 0")
        p.sat_max_s = v["output.saturation_max_s"]
        p.e2e_max = v["e2e.max_errors"]
        p.e2e_window_s = v["e2e.window_s"]
        p.buserr_max = v["bus.error_frames_max"]
        p.buserr_window_s = v["bus.window_s"]
        p.require_active = 1 if v["valves.require_active"] else 0
        p.grace_s = v["valves.enable_grace_s"]
        p.fe_enabled = 1 if v["following_error.enabled"] else 0
        for j in range(3):
            p.fe_window[j] = v["following_error.window_rad"][j]
            p.fe_time[j] = v["following_error.time_s"][j]
        p.substep_s = substep_s

        # codes from the DBC value tables of the profile's roles (never hand-coded)
        def table(role, **kw):
            ref = prof.require(role, **kw)
            return _choices(db, ref.message, ref.signal), ref

        def code(role, name, **kw):
            t, ref = table(role, **kw)
            return _code(t, name, ref.message, ref.signal)

        p.sw_active = code("valve.status_word", "DEVICE_MODE_ACTIVE", joint=1)
        p.sw_fault_hold = code("valve.status_word", "FAULT_HOLD", joint=1)
        p.sw_fault_disabled = code("valve.status_word", "FAULT_DISABLED", joint=1)
        nodes = tuple(prof.device_nodes())
        if len(nodes) > SAFETY_MAX_NODES:
            raise ValueError(f"more than {SAFETY_MAX_NODES} device nodes in the DBC")
        self.node_names = nodes
        p.n_nodes = len(nodes)
        p.nmt_operational = code("heartbeat.state", "OPERATIONAL", node=nodes[0])
        # status values the profile may not carry (cia: sensor faults come as EMCY):
        # 0xFF never matches a status byte the codec stores
        p.enc_alarm = code("encoder.status", "ALARM", joint=1) if prof.has("encoder.status") else 0xFF
        if prof.has("pressure.status"):
            p.sensor_fault = code("pressure.status", "FAULT", joint=1)
            p.sensor_over_range = code("pressure.status", "OVER_RANGE", joint=1)
        else:
            p.sensor_fault = p.sensor_over_range = 0xFF
        cw, _ = table("valve.control_word", joint=1)
        self.cw_disabled = _code(cw, "DISABLED", "valve.control_word", "")
        self._cw = cw
        self._nmt_commands = _choices(db, prof.require("nmt.command").message, prof.require("nmt.command").signal)
        # frames the safe state and the re-arm are made of: every message carrying a
        # control word or a setpoint role, with the slots of both per data signal
        e2e = prof.e2e
        frames = []
        for role in ("valve.control_word", "valve.setpoint"):
            for j in (1, 2, 3):
                ref = prof.require(role, joint=j)
                if ref.message not in [f[0] for f in frames]:
                    sigs = [s.name for s in db.get_message_by_name(ref.message).signals
                            if e2e is None or s.name not in (e2e.crc, e2e.counter)]
                    frames.append((ref.message, tuple(sigs), {}))
                for f in frames:
                    if f[0] == ref.message:
                        f[2][ref.signal] = role
        self._command_frames = tuple(frames)
        # E-stop frames from an external source (profiles with an E-stop frame only)
        if prof.has("estop.active"):
            estop_msg = db.get_message_by_name(prof.require("estop.active").message)
            receivers = set()
            for sg in estop_msg.signals:
                receivers.update(sg.receivers)
            self.estop_codec = Codec(prof, node=sorted(receivers)[0] if receivers else None)
            self.estop_id = estop_msg.frame_id
            self._estop_reasons = _choices(db, estop_msg.name, prof.require("estop.reason").signal)
        else:
            self.estop_codec = None
            self.estop_id = 0xFFFFFFFF
            self._estop_reasons = {}
        self.codec = None
        self.h = NULL
        self.reset()
        if codec is not None:
            self.attach_codec(codec)

    # ------------------------------------------------------------------ setup
    def attach_codec(self, ControllerCodec codec not None, bint configure=True):
        """Gather node health and rejection counters from ``codec`` in every check.
        With ``configure``, set its alive-counter tolerance (``e2e.max_delta_counter``)
        for the monitored inputs and the heartbeats: losses are the timeouts' business,
        so a counter jump means a reordered or corrupted stream (docs/safety.md)."""
        cdef int m, d
        for m in range(SAFETY_N_MON):
            self.c_msg[m] = codec.index(self.input_names[m])
        for d in range(SAFETY_MAX_NODES):
            self.c_node[d] = -1
        for d, name in enumerate(self.node_names):
            if name not in codec.node_names:
                raise ValueError(f"codec lacks node {name}")
            self.c_node[d] = codec.node_names.index(name)
        if configure:
            k = int(self.config["e2e.max_delta_counter"])
            hb = tuple(self.profile.require("heartbeat.state", node=n).message for n in self.node_names)
            for name in self.input_names + hb:
                if codec.info(name).e2e:
                    codec.set_max_delta_counter(name, k)
        self.codec = codec
        self.h = &codec.health
        self.c_counts = &codec.counts[0]
        self.c_by_msg = &codec.counts_by_msg[0][0]

    def reset(self):
        """Back to INACTIVE with no history (a new run)."""
        cdef int i
        memset(&self.s, 0, sizeof(SafetyState))
        memset(&self.inp, 0, sizeof(SafetyIn))
        memset(self.ring, 0, sizeof(self.ring))
        self.n_events = 0
        self.last_refused = 0
        for i in range(SAFETY_MAX_NODES):
            self.inp.nmt_state[i] = 0xFF
        for i in range(SAFETY_N_CAUSES):
            self.s.recent_t[i] = -INFINITY
        for i in range(6):
            self.s.low_since[i] = -1.0
        for i in range(3):
            self.s.fe_since[i] = -1.0
        self.s.sat_since = -1.0
        self.s.state = SAFETY_INACTIVE

    # ------------------------------------------------------------------ hot path
    cdef void gather(self) noexcept nogil:
        cdef const NodeHealth* h = self.h
        cdef int j, m, d, k, st
        cdef uint64_t e
        if h == NULL:
            return
        for j in range(3):
            self.inp.encoder_status[j] = h.encoder_status[j]
            self.inp.pressure_status[j] = h.pressure_status[j]
        self.inp.strain_status = h.strain_status
        e = 0
        for st in range(2, N_STATUS):
            e += self.c_counts[st]
        self.inp.rx_errors = e
        for m in range(SAFETY_N_MON):
            k = self.c_msg[m]
            e = 0
            for st in range(2, N_STATUS):
                e += self.c_by_msg[k * N_STATUS + st]
            self.inp.rx_bad[m] = e
        for d in range(self.p.n_nodes):
            k = self.c_node[d]
            self.inp.hb_count[d] = h.heartbeats[k]
            self.inp.nmt_state[d] = h.nmt_state[k]
            self.inp.emcy_count[d] = h.emcy_count[k]
            self.inp.emcy_code[d] = h.emcy_code[k]

    cdef void _event(self, int kind, int cause, int index, int code, double value, double limit,
                     double t_s) noexcept nogil:
        cdef SafetyEvent* ev = &self.ring[self.n_events % SAFETY_EVENT_CAP]
        ev.t_s = t_s
        ev.kind = kind
        ev.cause = cause
        ev.index = index
        ev.code = code
        ev.value = value
        ev.limit = limit
        self.n_events += 1

    cdef void _warn(self, int cause, int index, int code, double value, double limit) noexcept nogil:
        """An occurrence below its rule's trip threshold: logged and counted, no trip."""
        self.s.warnings[cause] += 1
        self._event(EV_WARNING, cause, index, code, value, limit, self.inp.t_s)

    cdef void _cause(self, int cause, int index, int code, double value, double limit) noexcept nogil:
        cdef SafetyState* s = &self.s
        cdef double t = self.inp.t_s
        cdef uint32_t bit = 1u << cause
        s.recent_t[cause] = t
        if not (bit & (EVENT_MASK | NONBLOCKING_MASK)):
            s.block_mask |= bit
        if s.state == SAFETY_ARMED:
            s.state = SAFETY_TRIPPED
            s.first_cause = cause
            s.first_index = index
            s.first_code = code
            s.first_t = t
            s.first_value = value
            s.first_limit = limit
            s.trips += 1
            s.logged_mask = bit
            self._event(EV_TRIP, cause, index, code, value, limit, t)
        elif s.state == SAFETY_TRIPPED and not (s.logged_mask & bit):
            s.logged_mask |= bit
            self._event(EV_CAUSE, cause, index, code, value, limit, t)

    cdef void trip_c(self, int cause, int index, int code, double value, double limit,
                     double t_s) noexcept nogil:
        cdef double keep = self.inp.t_s
        self.inp.t_s = t_s
        self._cause(cause, index, code, value, limit)
        self.inp.t_s = keep

    cdef void on_estop(self, int active, int reason, double t_s) noexcept nogil:
        self.s.estop_active = 1 if active else 0
        self.s.estop_reason = <uint8_t>reason
        if active:
            self.trip_c(CAUSE_ESTOP, -1, reason, 1.0, 0.0, t_s)

    cdef int on_frame(self, uint32_t frame_id, const uint8_t* data, int dlc, double t_s) noexcept nogil:
        """Frames the ControllerCodec does not decode: the EStop. Returns 1 if consumed."""
        cdef double v[CODEC_MAX_SIGNALS]
        cdef int k, status
        if frame_id != self.estop_id or self.estop_codec is None:
            return 0
        status = self.estop_codec.decode_c(frame_id, data, dlc, v, &k)
        if status == 0:
            self.on_estop(<int>v[0], <int>v[1], t_s)
        else:
            # a corrupted E-stop frame: an integrity error like any other
            self.inp.rx_errors += 1
        return 1

    cdef uint32_t _persisting(self, double t) noexcept nogil:
        cdef uint32_t mask = self.s.block_mask
        cdef int c
        for c in range(SAFETY_N_CAUSES):
            if (EVENT_MASK & (1u << c)) and t - self.s.recent_t[c] <= EVENT_HOLD_S + EPS_T:
                mask |= 1u << c
        if self.s.estop_active:
            mask |= 1u << CAUSE_ESTOP
        return mask

    cdef int check(self, const Measurement* meas, const Command* cmd) noexcept nogil:
        cdef SafetyState* s = &self.s
        cdef const SafetyParams* p = &self.p
        cdef SafetyIn* inp = &self.inp
        cdef double t, dec, gap, nm, total, lim, x, vel, v2
        cdef int m, j, ch, d, late, c, nerr, hits, sat, armed_grace
        cdef uint32_t fm = inp.fresh_mask
        cdef int64_t kk
        cdef uint64_t de
        if self.h != NULL:
            self.gather()
        t = inp.t_s
        s.block_mask = 0
        if not s.started:
            s.started = 1
            s.t_prev = t
            for d in range(p.n_nodes):
                s.hb_prev[d] = inp.hb_count[d]
                s.emcy_prev[d] = inp.emcy_count[d]
                if inp.hb_count[d] > 0:
                    s.hb_seen[d] = 1
                    s.hb_last_t[d] = t
            s.rx_errors_prev = inp.rx_errors
            for m in range(SAFETY_N_MON):
                s.rx_bad_prev[m] = inp.rx_bad[m]
            s.buserr_prev = inp.bus_error_frames
            s.busoff_prev = inp.bus_off
            s.passive_prev = inp.error_passive
        if t > s.t_prev:
            dec = exp(-(t - s.t_prev) / p.loss_tau_s)
            for m in range(SAFETY_N_MON):
                s.miss[m] *= dec
        armed_grace = s.state == SAFETY_ARMED and t >= s.t_arm + p.grace_s - EPS_T

        # ---- the devices' own diagnosis first (the root cause when several rules fire)
        for d in range(p.n_nodes):
            if inp.emcy_count[d] != s.emcy_prev[d]:
                s.emcy_prev[d] = inp.emcy_count[d]
                if inp.emcy_code[d] != 0:
                    self._cause(CAUSE_EMCY, d, inp.emcy_code[d], inp.emcy_code[d], 0.0)
        for j in range(3):
            if s.seen[j] or (fm & p.fresh_bit[j]):
                if inp.encoder_status[j] == p.enc_alarm:
                    self._cause(CAUSE_SENSOR_STATUS, j, inp.encoder_status[j], inp.encoder_status[j], 0.0)
            if s.seen[3 + j] or (fm & p.fresh_bit[3 + j]):
                c = inp.pressure_status[j]
                if c == p.sensor_fault or c == p.sensor_over_range:
                    self._cause(CAUSE_SENSOR_STATUS, 3 + j, c, c, 0.0)
        if s.seen[6] or (fm & p.fresh_bit[6]):
            c = inp.strain_status
            if c == p.sensor_fault or c == p.sensor_over_range:
                self._cause(CAUSE_SENSOR_STATUS, 6, c, c, 0.0)

        # ---- fresh cyclic inputs: gaps (misses), synchronous window, stuck, speed
        for m in range(SAFETY_N_MON):
            if not (fm & p.fresh_bit[m]):
                continue
            if s.seen[m]:
                gap = t - s.last_t[m]
                nm = rint(gap / p.period_s[m]) - 1.0
                if nm > 0.0:
                    s.miss[m] += nm
            late = 0
            if p.period_k[m] > 1:
                kk = (inp.substep - p.phase_k[m]) % p.period_k[m]
                if kk < 0:
                    kk += p.period_k[m]
                late = <int>kk
                # an answer to a SYNC the loop sent late (after its own overrun) is late
                # by the loop, not by the device: the overrun is the timing log's to show
                if late > p.sync_window + inp.sync_late_substeps:
                    # one late frame warns (a real device would have dropped it: a loss);
                    # late_max of one input within the window trip (docs/safety.md)
                    hits = _window_push(&s.late_t[m][0], &s.late_n[m], t, 1, p.late_max, p.late_window_s)
                    if hits >= p.late_max:
                        self._cause(CAUSE_LATE_FRAME, m, late, hits, p.sync_window)
                    else:
                        self._warn(CAUSE_LATE_FRAME, m, late, hits, p.sync_window)
            s.last_t[m] = t
            s.seen[m] = 1
            if m < 3:
                j = m
                x = meas.joint_pos_rad[j]
                if s.enc_have[j] and t > s.enc_t[j] and isfinite(x):
                    vel = (x - s.enc_q[j]) / (t - s.enc_t[j])
                    if fabs(vel) > p.vel_max[j]:
                        self._cause(CAUSE_VELOCITY_LIMIT, j, 0, vel, p.vel_max[j])
                s.enc_q[j] = x
                s.enc_t[j] = t
                s.enc_have[j] = 1
                _stuck_update(s, m, 0, x)
                # sampled at the SYNC it answers (a late frame answers an earlier one)
                self._following_error(j, t - late * p.substep_s, x)
            elif m < 6:
                j = m - 3
                _stuck_update(s, m, 0, meas.p_a_pa[j])
                _stuck_update(s, m, 1, meas.p_b_pa[j])
                for ch in range(2):
                    x = meas.p_a_pa[j] if ch == 0 else meas.p_b_pa[j]
                    if x < p.p_min:
                        if s.low_since[2 * j + ch] < 0:
                            s.low_since[2 * j + ch] = t
                    else:
                        s.low_since[2 * j + ch] = -1.0
            elif m == 6:
                _stuck_update(s, m, 0, meas.strain[0])
                _stuck_update(s, m, 1, meas.strain[1])

        # ---- loss corroboration: misses seen on the inputs
        total = 0.0
        for m in range(SAFETY_N_MON):
            total += s.miss[m]
        if not s.lossy and total >= p.corroboration:
            s.lossy = 1
            self._event(EV_LOSSY_ON, CAUSE_NONE, -1, 0, total, p.corroboration, t)
        elif s.lossy and total < 0.5 * p.corroboration:
            s.lossy = 0
            self._event(EV_LOSSY_OFF, CAUSE_NONE, -1, 0, total, p.corroboration, t)

        # ---- frame timeouts (strict on a clean bus, lossy when the others lose frames)
        for m in range(SAFETY_N_MON):
            if not s.seen[m]:
                s.block_mask |= 1u << CAUSE_NOT_SEEN
                continue
            lim = p.timeout_lossy_s[m] if total - s.miss[m] >= p.corroboration else p.timeout_s[m]
            gap = t - s.last_t[m]
            if gap > lim + EPS_T:
                self._cause(CAUSE_TIMEOUT, m, 0, gap, lim)

        # ---- following error: an excursion beyond the window that lasts its time trips,
        # checked every substep (a lost sample does not stretch the bound)
        if p.fe_enabled:
            for j in range(3):
                if s.fe_since[j] >= 0.0:
                    x = t - s.fe_since[j]
                    if s.state == SAFETY_ARMED and x > s.fe_over_max[j]:
                        s.fe_over_max[j] = x
                    if x + EPS_T >= p.fe_time[j]:
                        self._cause(CAUSE_FOLLOWING_ERROR, j, <int>rint(x * 1e3), s.fe_last[j], p.fe_window[j])

        # ---- heartbeats, node states, EMCY
        lim = p.hb_timeout_lossy_s if total >= p.corroboration else p.hb_timeout_s
        for d in range(p.n_nodes):
            if inp.hb_count[d] != s.hb_prev[d]:
                s.hb_prev[d] = inp.hb_count[d]
                s.hb_seen[d] = 1
                s.hb_last_t[d] = t
                if armed_grace and inp.nmt_state[d] != p.nmt_operational:
                    self._cause(CAUSE_NODE_STATE, d, inp.nmt_state[d], inp.nmt_state[d], p.nmt_operational)
            if not s.hb_seen[d]:
                s.block_mask |= 1u << CAUSE_NOT_SEEN
            else:
                if inp.nmt_state[d] != p.nmt_operational:
                    s.block_mask |= 1u << CAUSE_NODE_STATE
                gap = t - s.hb_last_t[d]
                if gap > lim + EPS_T:
                    self._cause(CAUSE_HEARTBEAT, d, 0, gap, lim)

        # ---- held values: valve status, sensor status, limits, finiteness, stuck
        for j in range(3):
            if s.seen[7 + j]:
                c = meas.valve_status[j]
                if c == p.sw_fault_hold or c == p.sw_fault_disabled:
                    self._cause(CAUSE_VALVE_FAULT, 7 + j, c, c, p.sw_active)
                elif p.require_active and armed_grace and c != p.sw_active:
                    self._cause(CAUSE_VALVE_STATE, 7 + j, c, c, p.sw_active)
            if s.seen[j]:
                x = meas.joint_pos_rad[j]
                if not isfinite(x):
                    self._cause(CAUSE_NONFINITE_INPUT, j, 0, x, 0.0)
                elif x < p.pos_min[j]:
                    self._cause(CAUSE_POSITION_LIMIT, j, 0, x, p.pos_min[j])
                elif x > p.pos_max[j]:
                    self._cause(CAUSE_POSITION_LIMIT, j, 0, x, p.pos_max[j])
            if s.seen[3 + j]:
                for ch in range(2):
                    x = meas.p_a_pa[j] if ch == 0 else meas.p_b_pa[j]
                    if not isfinite(x):
                        self._cause(CAUSE_NONFINITE_INPUT, 3 + j, ch, x, 0.0)
                    elif x > p.p_max:
                        self._cause(CAUSE_PRESSURE_LIMIT, 3 + j, ch, x, p.p_max)
                    elif s.low_since[2 * j + ch] >= 0 and t - s.low_since[2 * j + ch] + EPS_T >= p.p_min_persist_s:
                        self._cause(CAUSE_PRESSURE_LIMIT, 3 + j, ch, x, p.p_min)
        if s.seen[6]:
            for ch in range(2):
                if not isfinite(meas.strain[ch]):
                    self._cause(CAUSE_NONFINITE_INPUT, 6, ch, meas.strain[ch], 0.0)
        for m in range(7):
            if p.stuck_n[m] > 0 and s.seen[m]:
                for ch in range(2 if m >= 3 else 1):
                    if s.same[m][ch] >= p.stuck_n[m] and s.act[m][ch] >= p.stuck_act[m]:
                        self._cause(CAUSE_SENSOR_STUCK, m, s.same[m][ch], s.val[m][ch], s.act[m][ch])

        # ---- controller output: finite, not saturated too long
        if cmd != NULL and not (inp.ctrl_status & CTRL_NOT_ACTIVE):
            if inp.ctrl_status & CTRL_NONFINITE_INPUT:
                self._cause(CAUSE_NONFINITE_INPUT, -1, inp.ctrl_status, 0.0, 0.0)
            sat = 1 if inp.ctrl_status & CTRL_SATURATED else 0
            for j in range(3):
                x = cmd.valve_current_a[j]
                if not isfinite(x):
                    self._cause(CAUSE_NONFINITE_OUTPUT, j, inp.ctrl_status, x, 0.0)
                elif fabs(x) >= p.i_limit * (1.0 - 1e-9):
                    sat = 1
            if inp.ctrl_status & CTRL_NONFINITE_OUTPUT:
                self._cause(CAUSE_NONFINITE_OUTPUT, -1, inp.ctrl_status, 0.0, 0.0)
            if sat:
                if s.sat_since < 0:
                    s.sat_since = t
                elif t - s.sat_since + EPS_T >= p.sat_max_s:
                    self._cause(CAUSE_SATURATION, -1, 0, t - s.sat_since, p.sat_max_s)
            else:
                s.sat_since = -1.0
        else:
            s.sat_since = -1.0

        # ---- E2E integrity errors (CRC, counter, DLC, range) and bus errors
        if inp.rx_errors != s.rx_errors_prev:
            de = inp.rx_errors - s.rx_errors_prev if inp.rx_errors > s.rx_errors_prev else 1
            s.rx_errors_prev = inp.rx_errors
            j = -1
            for m in range(SAFETY_N_MON):
                if inp.rx_bad[m] != s.rx_bad_prev[m]:
                    j = m
            hits = _window_push(s.e2e_t, &s.e2e_n, t, <int>(de if de < SAFETY_WIN else SAFETY_WIN),
                                p.e2e_max, p.e2e_window_s)
            if hits >= p.e2e_max:
                self._cause(CAUSE_E2E_ERRORS, j, <int>de, hits, p.e2e_window_s)
            else:
                self._warn(CAUSE_E2E_ERRORS, j, <int>de, hits, p.e2e_window_s)
        for m in range(SAFETY_N_MON):
            s.rx_bad_prev[m] = inp.rx_bad[m]
        if inp.bus_off != s.busoff_prev or inp.error_passive != s.passive_prev:
            self._cause(CAUSE_BUS_ERRORS, -1, 1 if inp.bus_off != s.busoff_prev else 2,
                        <double>(inp.bus_off + inp.error_passive), 0.0)
            s.busoff_prev = inp.bus_off
            s.passive_prev = inp.error_passive
        if inp.bus_error_frames != s.buserr_prev:
            de = inp.bus_error_frames - s.buserr_prev if inp.bus_error_frames > s.buserr_prev else 1
            s.buserr_prev = inp.bus_error_frames
            hits = _window_push(s.buserr_t, &s.buserr_n, t, <int>(de if de < SAFETY_WIN else SAFETY_WIN),
                                p.buserr_max, p.buserr_window_s)
            if hits >= p.buserr_max:
                self._cause(CAUSE_BUS_ERRORS, -1, 0, hits, p.buserr_max)

        # ---- E-stop (level while active)
        if s.estop_active:
            self._cause(CAUSE_ESTOP, -1, s.estop_reason, 1.0, 0.0)

        s.t_prev = t
        s.checks += 1
        return s.state

    cdef void safe_command(self, Command* cmd) noexcept nogil:
        cdef int j
        for j in range(3):
            cmd.valve_current_a[j] = 0.0
            cmd.control_word[j] = self.cw_disabled

    cdef void set_demand(self, const double* pos_rad, const double* rate_rad_s, double t_s) noexcept nogil:
        """The controller's position demand (its tracking differentiator's output) and
        its rate at t_s, before check(); pos_rad == NULL: no demand (not active)."""
        cdef int j
        if pos_rad == NULL:
            self.inp.demand_valid = 0
            return
        for j in range(3):
            self.inp.demand_rad[j] = pos_rad[j]
            self.inp.demand_rate_rad_s[j] = rate_rad_s[j] if rate_rad_s != NULL else 0.0
        self.inp.demand_t_s = t_s
        self.inp.demand_valid = 1

    cdef void _following_error(self, int j, double t_sample, double x) noexcept nogil:
        """Joint j's encoder sample x taken at t_sample: the demand at that time (the
        demand extrapolated by its rate from when it was computed) minus x, against the
        window. Without a demand (controller not active) nothing is tracked."""
        cdef SafetyState* s = &self.s
        cdef double e, ae
        if not self.p.fe_enabled or not self.inp.demand_valid or not isfinite(x):
            s.fe_since[j] = -1.0
            return
        e = (self.inp.demand_rad[j] + self.inp.demand_rate_rad_s[j] * (t_sample - self.inp.demand_t_s)) - x
        ae = fabs(e)
        s.fe_last[j] = e
        if s.state == SAFETY_ARMED and ae > s.fe_peak[j]:
            s.fe_peak[j] = ae
        if ae > self.p.fe_window[j]:
            if s.fe_since[j] < 0.0:
                s.fe_since[j] = t_sample
        else:
            s.fe_since[j] = -1.0

    # ------------------------------------------------------------------ Python API
    def check_py(self, double t_s, long long substep, MeasurementBuffer meas not None,
                 CommandBuffer cmd=None, int ctrl_status=0, fresh_mask=None, int sync_late_substeps=0):
        """Python-level check (tests, tools): sets ``t_s``, ``substep``, ``ctrl_status``,
        ``sync_late_substeps`` and the fresh mask (default: the measurement's), runs
        ``check``; returns the state (SAFETY_*). With ``cmd`` and a trip, ``cmd`` is
        overwritten by the safe command."""
        cdef int st
        self.inp.sync_late_substeps = sync_late_substeps
        self.inp.t_s = t_s
        self.inp.substep = substep
        self.inp.ctrl_status = ctrl_status
        self.inp.fresh_mask = meas.m.fresh_mask if fresh_mask is None else <uint32_t>fresh_mask
        if cmd is None:
            st = self.check(&meas.m, NULL)
        else:
            st = self.check(&meas.m, &cmd.c)
            if st == SAFETY_TRIPPED:
                self.safe_command(&cmd.c)
        return st

    def set_inputs(self, *, encoder_status=None, pressure_status=None, strain_status=None,
                   bus_error_frames=None, bus_off=None, error_passive=None, rx_errors=None):
        """Inputs without a codec (or the CanBus counters, which no codec has)."""
        cdef int j
        if encoder_status is not None:
            for j in range(3):
                self.inp.encoder_status[j] = int(encoder_status[j])
        if pressure_status is not None:
            for j in range(3):
                self.inp.pressure_status[j] = int(pressure_status[j])
        if strain_status is not None:
            self.inp.strain_status = int(strain_status)
        if bus_error_frames is not None:
            self.inp.bus_error_frames = int(bus_error_frames)
        if bus_off is not None:
            self.inp.bus_off = int(bus_off)
        if error_passive is not None:
            self.inp.error_passive = int(error_passive)
        if rx_errors is not None:
            self.inp.rx_errors = int(rx_errors)

    def set_bus_counters(self, stats):
        """From an ``hdfra_rt.can.bus.BusStats``: error frames, bus-off, error passive."""
        self.inp.bus_error_frames = int(stats.rx_error_frames)
        self.inp.bus_off = int(stats.bus_off)
        self.inp.error_passive = int(stats.error_passive)

    def _node(self, node):
        if isinstance(node, str):
            if node not in self.node_names:
                raise KeyError(f"unknown node {node!r}; nodes: {self.node_names}")
            return self.node_names.index(node)
        d = int(node)
        if not 0 <= d < len(self.node_names):
            raise KeyError(f"node index {d} outside 0..{len(self.node_names) - 1}")
        return d

    def on_heartbeat_py(self, node, int nmt_state):
        """A heartbeat (without a codec): node name or index, CiA 301 state code.
        Takes effect at the next check (its time)."""
        if self.h != NULL:
            raise RuntimeError("a codec is attached: heartbeats are gathered from it")
        d = self._node(node)
        self.inp.hb_count[d] += 1
        self.inp.nmt_state[d] = nmt_state

    def on_emcy_py(self, node, int code):
        """An EMCY (without a codec): node name or index, error code."""
        if self.h != NULL:
            raise RuntimeError("a codec is attached: EMCYs are gathered from it")
        d = self._node(node)
        self.inp.emcy_count[d] += 1
        self.inp.emcy_code[d] = code

    def on_estop_py(self, bint active, double t_s, int reason=0):
        """An EStop frame's content (Active, Reason) received at ``t_s``."""
        self.on_estop(1 if active else 0, reason, t_s)

    def on_frame_py(self, long long frame_id, data, double t_s):
        """A received frame the ControllerCodec does not decode (the EStop); True if consumed."""
        cdef bytes b = bytes(data)
        if not 0 <= frame_id < 2048:
            return False
        return bool(self.on_frame(<uint32_t>frame_id, <const uint8_t*><const char*>b, len(b), t_s))

    def trip(self, str reason="application", double t_s=math.nan):
        """Trip now (CAUSE_EXTERNAL), e.g. from the operator or the application."""
        if t_s != t_s:
            t_s = self.inp.t_s
        self._ext_reason = reason
        self.trip_c(CAUSE_EXTERNAL, -1, 0, 0.0, 0.0, t_s)

    def persisting(self):
        """Causes that block arm/rearm now, as names."""
        cdef uint32_t mask = self._persisting(self.s.t_prev)
        return [CAUSE_NAMES[c] for c in range(SAFETY_N_CAUSES) if mask & (1u << c)]

    def _arm(self, int kind, double t_s):
        cdef uint32_t mask
        cdef int j
        if not self.s.started:
            return False, ["not_seen (no check yet)"]
        mask = self._persisting(self.s.t_prev)
        if mask:
            if mask != self.last_refused:      # one event per distinct refusal, not per poll
                self._event(EV_REFUSED, CAUSE_NONE, -1, <int>mask, 0.0, 0.0, t_s)
            self.last_refused = mask
            return False, [CAUSE_NAMES[c] for c in range(SAFETY_N_CAUSES) if mask & (1u << c)]
        self.last_refused = 0
        self.s.state = SAFETY_ARMED
        self.s.t_arm = t_s
        self.s.sat_since = -1.0
        if kind == EV_REARM:
            for j in range(3):        # the controller re-activates from the measured position
                self.s.fe_since[j] = -1.0
        self.s.logged_mask = 0
        self._event(kind, CAUSE_NONE, -1, 0, 0.0, 0.0, t_s)
        return True, []

    def arm(self, double t_s):
        """INACTIVE -> ARMED when every input and heartbeat has been seen and no cause
        persists. Returns (ok, [persisting cause names])."""
        if self.s.state != SAFETY_INACTIVE:
            return False, [f"state is {STATE_NAMES[self.s.state]}"]
        return self._arm(EV_ARM, t_s)

    def rearm(self, double t_s):
        """TRIPPED -> ARMED when no cause persists (send ``rearm_frames()`` first and
        wait for fresh data). The caller then enables the valves and re-activates the
        controller (bumpless). Returns (ok, [persisting cause names])."""
        if self.s.state != SAFETY_TRIPPED:
            return False, [f"state is {STATE_NAMES[self.s.state]}"]
        return self._arm(EV_REARM, t_s)

    def safe_command_py(self, CommandBuffer cmd not None):
        self.safe_command(&cmd.c)

    @property
    def state(self):
        return self.s.state

    @property
    def state_name(self):
        return STATE_NAMES[self.s.state]

    @property
    def tripped(self):
        return self.s.state == SAFETY_TRIPPED

    @property
    def trips(self):
        return int(self.s.trips)

    @property
    def lossy(self):
        return bool(self.s.lossy)

    @property
    def estop_active(self):
        return bool(self.s.estop_active)

    def target_name(self, int cause, int index):
        if index < 0:
            if cause == CAUSE_EXTERNAL:
                return self._ext_reason or "application"
            if cause in (CAUSE_NONFINITE_OUTPUT, CAUSE_NONFINITE_INPUT):
                return "controller"
            return None
        if cause in (CAUSE_HEARTBEAT, CAUSE_NODE_STATE, CAUSE_EMCY):
            return self.node_names[index] if index < len(self.node_names) else str(index)
        if cause in (CAUSE_VELOCITY_LIMIT, CAUSE_POSITION_LIMIT, CAUSE_FOLLOWING_ERROR) or (
                cause == CAUSE_NONFINITE_OUTPUT and index < 3):
            return f"J{index + 1}"
        if index < SAFETY_N_MON:
            return self.input_names[index]
        return str(index)

    def _describe(self, double t_s, int kind, int cause, int index, int code, double value, double limit):
        target = self.target_name(cause, index)
        d = {"t_s": t_s, "kind": EVENT_KINDS.get(kind, str(kind)), "cause": CAUSE_NAMES.get(cause, str(cause)),
             "target": target, "code": code, "value": value, "limit": limit}
        if kind == EV_REFUSED:
            d["text"] = "refused: " + ", ".join(CAUSE_NAMES[c] for c in range(SAFETY_N_CAUSES) if code & (1 << c))
        elif kind in (EV_LOSSY_ON, EV_LOSSY_OFF):
            d["text"] = (f"inputs {'lose' if kind == EV_LOSSY_ON else 'no longer lose'} frames "
                         f"(misses {value:.1f}, threshold {limit:g}): lossy timeouts "
                         f"{'on' if kind == EV_LOSSY_ON else 'off'}")
        elif kind in (EV_ARM, EV_REARM):
            d["text"] = EVENT_KINDS[kind]
        else:
            tmpl = CAUSE_TEXT.get(cause, "{cause}")
            try:
                d["text"] = tmpl.format(target=target, code=code, value=value, limit=limit,
                                        value_ms=value * 1e3, limit_ms=limit * 1e3,
                                        value_mpa=value * 1e-6, limit_mpa=limit * 1e-6, cause=cause)
            except (ValueError, TypeError):
                d["text"] = f"{CAUSE_NAMES.get(cause)} {target} {code} {value} {limit}"
        return d

    def events(self):
        """The event log, oldest first: dicts {t_s, kind, cause, target, code, value,
        limit, text}. The ring keeps the last SAFETY_EVENT_CAP events (``events_dropped``)."""
        cdef uint64_t i, start
        cdef SafetyEvent* e
        start = self.n_events - SAFETY_EVENT_CAP if self.n_events > SAFETY_EVENT_CAP else 0
        out = []
        for i in range(start, self.n_events):
            e = &self.ring[i % SAFETY_EVENT_CAP]
            out.append(self._describe(e.t_s, e.kind, e.cause, e.index, e.code, e.value, e.limit))
        return out

    @property
    def events_dropped(self):
        return int(self.n_events - SAFETY_EVENT_CAP) if self.n_events > SAFETY_EVENT_CAP else 0

    def first_cause(self):
        """The cause of the latest trip (dict as an event, kind 'trip'), or None."""
        if self.s.trips == 0:
            return None
        s = &self.s
        return self._describe(s.first_t, EV_TRIP, s.first_cause, s.first_index, s.first_code,
                              s.first_value, s.first_limit)

    def status(self):
        return {"state": STATE_NAMES[self.s.state], "tripped": self.s.state == SAFETY_TRIPPED,
                "trips": int(self.s.trips), "first": self.first_cause(), "lossy": bool(self.s.lossy),
                "persisting": self.persisting(), "checks": int(self.s.checks)}

    def results(self):
        """The run JSON's ``safety`` object: {tripped, trips, first, events, events_dropped,
        warnings, following_error, config} (config: the TOML it ran with)."""
        return {"tripped": self.s.trips > 0, "trips": int(self.s.trips), "state": STATE_NAMES[self.s.state],
                "first": self.first_cause(), "events": self.events(), "events_dropped": self.events_dropped,
                "warnings": self.warnings(), "following_error": self.following_error(),
                "config": self.config.source}

    def warnings(self):
        """Occurrences below their rule's trip threshold, per cause (a single late frame,
        a single integrity error): {cause: count}, the causes that had any."""
        cdef int c
        return {CAUSE_NAMES[c]: int(self.s.warnings[c]) for c in range(SAFETY_N_CAUSES) if self.s.warnings[c]}

    def following_error(self):
        """The following-error rule's figures (what its margins are chosen from): window
        and time per joint, the largest |error| and the longest excursion beyond the
        window seen while armed, and the latest error."""
        cdef int j
        return {"enabled": bool(self.p.fe_enabled),
                "window_rad": [self.p.fe_window[j] for j in range(3)],
                "time_s": [self.p.fe_time[j] for j in range(3)],
                "peak_rad": [self.s.fe_peak[j] for j in range(3)],
                "longest_excursion_s": [self.s.fe_over_max[j] for j in range(3)],
                "last_rad": [self.s.fe_last[j] for j in range(3)]}

    def set_demand_py(self, pos_rad=None, rate_rad_s=(0.0, 0.0, 0.0), double t_s=0.0):
        """The controller's position demand for the next check (tests, tools); None: no demand."""
        cdef double pos[3]
        cdef double rate[3]
        cdef int j
        if pos_rad is None:
            self.set_demand(NULL, NULL, 0.0)
            return
        for j in range(3):
            pos[j] = float(pos_rad[j])
            rate[j] = float(rate_rad_s[j])
        self.set_demand(pos, rate, t_s)

    def estop_reason(self):
        """EStop Reason code (DBC table) the controller sends for the current trip, or
        None when the trip is an external E-stop (the id already carries it: one sender
        per id), not tripped, or the profile has no E-stop frame."""
        if self.s.state != SAFETY_TRIPPED or self.s.first_cause == CAUSE_ESTOP or not self._estop_reasons:
            return None
        name = _ESTOP_REASON_OF.get(self.s.first_cause, "SAFETY_LIMIT")
        return self._estop_reasons.get(name, self._estop_reasons.get("SAFETY_LIMIT", 2))

    def _command_frames_with(self, int word):
        """Every control-word / setpoint frame of the profile with control word ``word``
        and zero setpoints, as (message, values in data-signal order): control-word-only
        frames first."""
        out = []
        for name, sigs, roles in sorted(self._command_frames, key=lambda f: "valve.setpoint" in f[2].values()):
            out.append((name, tuple(word if roles.get(sg) == "valve.control_word" else 0 for sg in sigs)))
        return out

    def safe_frames(self):
        """The safe-state frames, in sending order, as (DBC message name, values in
        ``Codec.signal_names`` order) for the controller's codec to encode:

        1. the E-stop frame, Active (reason from the cause), in profiles that have one
           (hdfra-e2e) -- unless the trip is an external E-stop; every amplifier acts on
           it in any NMT state (FAULT_DISABLED: fail-safe spool);
        2. every control-word frame DISABLED (hdfra-e2e: ValveControlWords; cia: each
           valve's RPDO1, control word DISABLED with a zero setpoint), also every major
           cycle while tripped;
        3. the setpoint frames at 0 (where they are separate: every substep while tripped);
        4. Nmt STOP to all nodes (0): last, since a stopped node ignores PDOs; a CiA 408
           valve leaving OPERATIONAL disables its output stage (fail-safe spool).
        """
        out = []
        r = self.estop_reason()
        if r is not None:
            out.append((self.profile.require("estop.active").message, (1, r)))
        out.extend(self._command_frames_with(self.cw_disabled))
        out.append((self.profile.require("nmt.command").message, (self._nmt_commands["STOP"], 0)))
        return out

    def rearm_frames(self):
        """Frames that prepare a re-arm (send, then wait until ``persisting()`` is empty,
        then ``rearm()``): the E-stop released (if the supervisor sent one), NMT START all,
        control words RESET_FAULT. Enabling (HOLD, DEVICE_MODE_ACTIVE) follows rearm()."""
        out = []
        if self.s.trips and self.s.first_cause != CAUSE_ESTOP and self._estop_reasons:
            out.append((self.profile.require("estop.active").message, (0, self._estop_reasons.get("NONE", 0))))
        out.append((self.profile.require("nmt.command").message, (self._nmt_commands["START"], 0)))
        out.extend(self._command_frames_with(self._cw["RESET_FAULT"]))
        return out

    def params(self):
        """The frozen C parameters (for reports and tests)."""
        p = &self.p
        return {
            "timeout_s": [p.timeout_s[m] for m in range(SAFETY_N_MON)],
            "timeout_lossy_s": [p.timeout_lossy_s[m] for m in range(SAFETY_N_MON)],
            "period_s": [p.period_s[m] for m in range(SAFETY_N_MON)],
            "period_substeps": [p.period_k[m] for m in range(SAFETY_N_MON)],
            "phase_substeps": [p.phase_k[m] for m in range(SAFETY_N_MON)],
            "inputs": list(self.input_names), "nodes": list(self.node_names),
            "current_limit_a": p.i_limit, "sw_active": p.sw_active,
            "sw_faults": [p.sw_fault_hold, p.sw_fault_disabled], "nmt_operational": p.nmt_operational,
        }

    def bench(self, int n=100000):
        """Mean ns per check (nogil loop) on quiet synthetic input, without codec gather.
        Resets the supervisor before and after."""
        import time
        cdef MeasurementBuffer mb = MeasurementBuffer()
        cdef CommandBuffer cb = CommandBuffer()
        cdef int i
        cdef const NodeHealth* saved = self.h
        self.h = NULL
        self.reset()
        t0 = time.perf_counter()
        with nogil:
            for i in range(n):
                self.inp.t_s = i * 1e-3
                self.inp.substep = i
                self.inp.fresh_mask = 0x3FF00
                self.check(&mb.m, &cb.c)
        tot = time.perf_counter() - t0
        self.h = saved
        self.reset()
        return tot / n * 1e9


# constants for Python callers
for _e in (SafetyStateCode, SafetyCause, SafetyEventKind):
    for _member in _e:
        globals()[_member.name] = int(_member)
del _e, _member
