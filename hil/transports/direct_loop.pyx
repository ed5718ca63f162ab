# cython: language_level=3
"""The direct transport's closed loop, compiled: devices, plant and controller per substep
in one GIL-free C loop.

It does, operation for operation, what the Python path of ``hil.transports.direct.run_direct``
does (``DeviceSet.sync`` / ``advance`` / ``set_setpoints``, ``CompiledPlant.step``,
``Controller.step_arrays``), for the state the devices are in on the direct transport:
every node OPERATIONAL, every valve DEVICE_MODE_ACTIVE from t = 0 with its setpoint
watchdog. Per substep k at node time t = k * dt:

  1. SYNC: the valves latch the setpoint received in substep k-1 and run the watchdog;
     the sensors the schedule sends in substep k sample the plant (encoder counts,
     pressure noise + resolution + range, strain G p + noise + resolution + range,
     valve status), quantised as the DBC signal; TPDO loss (``hil.transports.loss``)
     decides which of them reach the controller's held measurement and fresh bits;
  2. the controller steps on the held measurement (before its activation: the valves'
     latched setpoints are repeated);
  3. the current loops advance over the substep (exact first-order response, interval
     mean to the plant), the disturbance of substep k is set, the true lumped SRS
     disturbance is taken from the plant derivative, and the plant takes its RK4 steps;
  4. the setpoints are quantised like the ValveSetpoints frame (latched at SYNC k+1).

Every number comes from a booted ``hil.rig.devices.DeviceSet``: configs, DBC quantisation,
status codes, the schedule, the gauge matrix; the noise from the devices' own seeded
generators (``firmware_model.signals.node_rng``), drawn up front in the same order. The
Python device models stay the reference (tests/hil_devices/test_direct_loop.py compares
the two bit for bit). What this loop does not model -- another plant class, a device not
in the state above, a fault other than TPDO loss -- it names in ``unsupported_reason``,
and the caller runs the Python path instead.
"""
from libc.math cimport exp, fabs, floor, rint, isfinite, M_PI, NAN
from libc.string cimport memset, memcpy
from libc.stdint cimport uint16_t, uint32_t, int64_t

import numpy as np

from hdfra_rt.io_types cimport (Measurement, Command, FRESH_ENCODERS, FRESH_PRESSURES, FRESH_STRAINS,
                                FRESH_ENC_J1, FRESH_PRES_J1, FRESH_STRAIN_L3, FRESH_VALVE_J1)
from hdfra_rt.core.controllers cimport (Controller, Diagnostics, CTRL_NONFINITE_INPUT, CTRL_NONFINITE_OUTPUT,
                                        CTRL_SATURATED, CTRL_NO_REFERENCE, CTRL_NOT_ACTIVE)
from hil.plant.integrator cimport CompiledPlant, PlantModel, plant_rk4, plant_derivative, NY, IY_QD, IY_XV, IY_PA, IY_PB

from .loss import due_slots

cdef enum:
    N_SLOTS = 10
    S_ENC = 0          # slots 0-2: EncoderJ1..3
    S_PRES = 3         # 3-5: PressureJ1..3
    S_STRAIN = 6
    S_VALVE = 7        # 7-9: ValveStatusJ1..3
    MAX_LOSS = 8
    V_ACTIVE = 0
    V_FAULT_HOLD = 1
    V_FAULT_DISABLED = 2

# loop results
cdef enum:
    LOOP_DONE = 0
    LOOP_ACTIVATE = 1      # every quantity held once: activate the controller at substep k
    LOOP_NONFINITE = 2     # the plant state became non-finite

#: the controller status bits the loop records per substep (RunResult.status), by name
STATUS_BITS = {"NONFINITE_INPUT": CTRL_NONFINITE_INPUT, "NONFINITE_OUTPUT": CTRL_NONFINITE_OUTPUT,
               "SATURATED": CTRL_SATURATED, "NO_REFERENCE": CTRL_NO_REFERENCE, "NOT_ACTIVE": CTRL_NOT_ACTIVE}

cdef double EPS_S = 1e-9   # firmware_model.canopen.EPS_S (checked at construction)
cdef double TWO_PI = 2.0 * M_PI


cdef struct Quant:         # firmware_model.signals.SignalQuant
    double scale
    double offset
    double raw_lo
    double raw_hi

cdef inline double _quant(const Quant* q, double v) noexcept nogil:
    cdef double r
    if v != v:
        r = q.raw_lo
    else:
        r = rint((v - q.offset) / q.scale)        # half to even, as Python's round()
        if r < q.raw_lo:
            r = q.raw_lo
        elif r > q.raw_hi:
            r = q.raw_hi
    return r * q.scale + q.offset


cdef struct Valve:         # firmware_model.valve.ValveAmplifier in and after DEVICE_MODE_ACTIVE
    int state
    double setpoint
    double pending
    int has_pending
    double current
    double command
    double last_setpoint_t
    double limit
    double tau
    double hold
    double fail_safe
    double watchdog_s
    int reaction
    int64_t limited
    int64_t watchdog_trips
    double spool_max
    Quant q_set
    Quant q_cur
    Quant q_spool
    uint16_t sw[3]         # status word per state

cdef struct Encoder:       # firmware_model.encoder.JointEncoder + EncoderNode
    double cpr
    double bus_cpr
    double lim
    int floor_mode
    double max_speed
    double last_counts
    int have_last
    double last_t
    Quant q_pos
    uint16_t st_ok
    uint16_t st_warning
    uint16_t st_alarm

cdef struct Sensor2:       # pressure transducer pair or strain-gauge pair
    double sigma
    double res
    double lo
    double hi
    Quant q[2]
    uint16_t st_ok
    uint16_t st_over
    const double* noise
    int64_t n_noise
    int64_t i_noise


cdef inline void _valve_update_command(Valve* v) noexcept nogil:
    if v.state == V_ACTIVE:
        v.command = v.limit if v.setpoint > v.limit else (-v.limit if v.setpoint < -v.limit else v.setpoint)
    elif v.state == V_FAULT_HOLD:
        v.command = v.hold
    else:
        v.command = v.fail_safe
        v.current = v.command


cdef inline void _valve_sync(Valve* v, double t) noexcept nogil:
    cdef double idle
    if v.has_pending:
        v.setpoint = v.pending
        v.has_pending = 0
        v.last_setpoint_t = t
        if fabs(v.setpoint) > v.limit:
            v.limited += 1
    if v.state == V_ACTIVE and v.watchdog_s > 0.0:
        idle = t - v.last_setpoint_t
        if idle + EPS_S >= v.watchdog_s:
            v.watchdog_trips += 1
            v.state = v.reaction
    _valve_update_command(v)


cdef inline double _valve_advance(Valve* v, double dt) noexcept nogil:
    cdef double c = v.command, i0, a
    if v.state == V_FAULT_DISABLED:
        v.current = c
        return c
    i0 = v.current
    a = exp(-dt / v.tau)
    v.current = c + (i0 - c) * a
    return c + (i0 - c) * (1.0 - a) * v.tau / dt


cdef inline double _encoder_sample(Encoder* e, double angle, double t, uint16_t* status) noexcept nogil:
    cdef double x = angle / TWO_PI * e.cpr
    cdef double c = floor(x) if e.floor_mode else rint(x)
    cdef double speed = 0.0, raw
    cdef int out_of_range = c > e.lim or c < -e.lim
    if out_of_range:
        c = e.lim if c > 0 else -e.lim
    if e.have_last and t > e.last_t:
        speed = fabs(c - e.last_counts) * TWO_PI / e.cpr / (t - e.last_t)
    e.last_counts = c
    e.last_t = t
    e.have_last = 1
    if out_of_range:
        status[0] = e.st_alarm
    elif speed > e.max_speed:
        status[0] = e.st_warning
    else:
        status[0] = e.st_ok
    raw = c if e.cpr == e.bus_cpr else rint(c * e.bus_cpr / e.cpr)
    if raw < e.q_pos.raw_lo:
        raw = e.q_pos.raw_lo
    elif raw > e.q_pos.raw_hi:
        raw = e.q_pos.raw_hi
    return raw * e.q_pos.scale + e.q_pos.offset


cdef inline double _sensor_one(Sensor2* s, double x, int* over) noexcept nogil:
    cdef double v
    if s.sigma > 0.0:
        if s.i_noise < s.n_noise:
            x = x + s.sigma * s.noise[s.i_noise]
        s.i_noise += 1
    v = rint(x / s.res) * s.res
    if v < s.lo:
        over[0] = 1
        return s.lo
    if v > s.hi:
        over[0] = 1
        return s.hi
    return v


cdef inline uint16_t _sensor_sample(Sensor2* s, double x0, double x1, double* out) noexcept nogil:
    cdef int over_a = 0, over_b = 0
    cdef double a = _sensor_one(s, x0, &over_a)
    cdef double b = _sensor_one(s, x1, &over_b)
    out[0] = _quant(&s.q[0], a)
    out[1] = _quant(&s.q[1], b)
    return s.st_over if (over_a or over_b) else s.st_ok


def _quant_of(q):
    return (float(q.scale), float(q.offset), float(q.raw_lo), float(q.raw_hi))


cdef void _set_quant(Quant* dst, tuple v):
    dst.scale, dst.offset, dst.raw_lo, dst.raw_hi = v


def unsupported_reason(devices, plant_sim, controller, faults=()):
    """Why the compiled loop cannot run this case (a sentence), or None if it can."""
    from firmware_model.canopen import EPS_S as eps_model

    if type(plant_sim) is not CompiledPlant:
        return f"the plant {type(plant_sim).__name__} is not hil.plant.integrator.CompiledPlant"
    if not isinstance(controller, Controller):
        return f"the controller {type(controller).__name__} is not a compiled hdfra_rt controller"
    if eps_model != EPS_S:
        return "firmware_model.canopen.EPS_S changed"
    for f in faults or ():
        if f.kind != "drop":
            return f"fault {f.spec!r} ({f.kind}) needs the Python device models"
    if len([f for f in faults or () if f.kind == "drop"]) > MAX_LOSS:
        return f"more than {MAX_LOSS} drop faults"
    if not devices.booted:
        return "the devices are not booted"
    if getattr(devices, "mapped", False):
        return (f"bus profile {devices.profile.name}: the compiled loop models the fixed hdfra-e2e devices, "
                "not CiA 301 mapped PDOs")
    for node in devices.nodes:
        if node.nmt.state != "OPERATIONAL":
            return f"{node.name} is {node.nmt.state}, not OPERATIONAL"
        if "sample" in vars(node):
            return f"{node.name} has a replaced sample() (a fault hook)"
    for v in devices.valves:
        a = v.amp
        if a.state != "DEVICE_MODE_ACTIVE" or a.causes or a.pending_a is not None:
            return f"{v.name} is {a.state} (causes {sorted(a.causes)}), not DEVICE_MODE_ACTIVE without faults"
    for e in devices.encoders:
        if e.enc.alarm_injected or e.enc._last_counts is not None:
            return f"{e.name} has sampled already or has an injected alarm"
    for p in [*devices.pressures, devices.strain]:
        if p.dev.fault_injected:
            return f"{p.name} has an injected fault"
        if p.dev.noise is None:
            return f"{p.name} has no noise generator"
    try:
        due_slots(devices)
    except KeyError as exc:
        return f"the schedule sends {exc.args[0]}, which the compiled loop does not model"
    return None


cdef class DirectLoop:
    """One direct-transport run in compiled code. Build with the booted ``DeviceSet``,
    the ``CompiledPlant`` (reset to its start), the controller (reference set), the
    substep, the substep count ``n``, the disturbance table (n, 6), the ``TpdoLoss``
    (or None) and the output arrays; then ``run(k_end)`` until it returns ``"done"``.
    ``run`` stops early with ``"activate"`` when every quantity has been received once:
    the caller activates the controller on ``measurement()`` at substep ``k`` and calls
    ``run`` again, which resumes inside that substep."""

    cdef CompiledPlant plant
    cdef Controller ctrl
    cdef Valve valve[3]
    cdef Encoder enc[3]
    cdef Sensor2 pres[3]
    cdef Sensor2 strain
    cdef double G[4]
    cdef Measurement m
    cdef uint16_t enc_status[3]
    cdef uint16_t pres_status[3]
    cdef uint16_t strain_status
    cdef uint16_t valve_status[3]
    cdef double valve_current[3]
    cdef double spool_frac[3]
    cdef int hyper
    cdef int[:, ::1] due          # (hyperperiod, N_SLOTS): slots in schedule order, -1 ends
    cdef double dt
    cdef int nsub
    cdef long n
    cdef public long k            # next substep (or the one waiting for activation)
    cdef bint waiting             # run() stopped after the SYNC of substep k
    cdef public bint active
    cdef int nu_off
    cdef uint32_t fresh
    cdef int status_any
    # TPDO loss
    cdef int n_loss
    cdef double loss_on[MAX_LOSS]
    cdef double loss_end[MAX_LOSS]
    cdef double loss_p[MAX_LOSS]
    cdef uint32_t loss_mask[MAX_LOSS]
    cdef const double* loss_u[MAX_LOSS]
    cdef int64_t loss_n
    cdef int64_t loss_used[MAX_LOSS]
    cdef int64_t loss_dropped[MAX_LOSS]
    # inputs and outputs (kept alive by the Python references below)
    cdef double[:, ::1] dist
    cdef double[:, ::1] gamma
    cdef double[:, ::1] modal
    cdef double[:, ::1] current
    cdef double[:, ::1] diag
    cdef double[:, ::1] x3_true
    cdef double[:, ::1] d_acc
    cdef int[::1] status
    cdef object _keep

    def __init__(self, devices, CompiledPlant plant not None, Controller ctrl not None, double substep_s,
                 long n, double[:, ::1] disturbance, loss, double[:, ::1] gamma, double[:, ::1] modal,
                 double[:, ::1] current, double[:, ::1] diag, double[:, ::1] x3_true,
                 double[:, ::1] d_acc, int[::1] status):
        from firmware_model.signals import node_rng
        from hdfra_rt.core.diag import DIAG_SIZE, diag_slices

        cdef int j, i, kk
        reason = unsupported_reason(devices, plant, ctrl, loss.faults if loss is not None else ())
        if reason is not None:
            raise ValueError(f"the compiled direct loop cannot run this case: {reason}")
        if sizeof(Diagnostics) != DIAG_SIZE * sizeof(double):
            raise ValueError("Diagnostics struct and hdfra_rt.core.diag layout differ")
        if disturbance.shape[0] < n or disturbance.shape[1] != 6:
            raise ValueError("disturbance table must be (n, 6)")
        for shape, w in ((gamma.shape, 3), (modal.shape, 2), (current.shape, 3), (diag.shape, DIAG_SIZE),
                         (x3_true.shape, 3), (d_acc.shape, 3)):
            if shape[0] < n or shape[1] != w:
                raise ValueError("output array shape mismatch")
        if status.shape[0] < n:
            raise ValueError("status array too short")
        nsub = <int>(substep_s / plant.h + 0.5)
        if nsub < 1 or fabs(nsub * plant.h - substep_s) > 1e-9 * substep_s:
            raise ValueError(f"dt={substep_s} is not a positive multiple of the integrator step {plant.h}")
        self.plant, self.ctrl = plant, ctrl
        self.dt, self.nsub, self.n = substep_s, nsub, n
        self.dist, self.gamma, self.modal, self.current = disturbance, gamma, modal, current
        self.diag, self.x3_true, self.d_acc, self.status = diag, x3_true, d_acc, status
        self.nu_off = diag_slices()["nu"].start
        self.k, self.waiting, self.active = 0, False, False
        self.status_any = 0
        keep = []

        # valves: the amplifier state after boot(start_operational=True)
        for v in devices.valves:
            j = v.joint
            a, cfg = v.amp, v.amp.cfg
            self.valve[j].state = V_ACTIVE
            self.valve[j].setpoint = a.setpoint_a
            self.valve[j].pending = 0.0
            self.valve[j].has_pending = 0
            self.valve[j].current = a.current_a
            self.valve[j].command = a.command_a
            self.valve[j].last_setpoint_t = a.last_setpoint_t
            self.valve[j].limit = cfg.current_limit_a
            self.valve[j].tau = cfg.current_time_constant_s
            self.valve[j].hold = cfg.hold_current_a
            self.valve[j].fail_safe = cfg.fail_safe_current_a
            self.valve[j].watchdog_s = cfg.setpoint_watchdog_s
            self.valve[j].reaction = V_FAULT_HOLD if cfg.watchdog_reaction == "FAULT_HOLD" else V_FAULT_DISABLED
            self.valve[j].limited = a.limited
            self.valve[j].watchdog_trips = a.watchdog_trips
            self.valve[j].spool_max = v.spool_max_m
            _set_quant(&self.valve[j].q_set, _quant_of(devices.q_setpoint[j]))
            _set_quant(&self.valve[j].q_cur, _quant_of(v.q_current))
            _set_quant(&self.valve[j].q_spool, _quant_of(v.q_spool))
            self.valve[j].sw[V_ACTIVE] = v.status_words.code("DEVICE_MODE_ACTIVE")
            self.valve[j].sw[V_FAULT_HOLD] = v.status_words.code("FAULT_HOLD")
            self.valve[j].sw[V_FAULT_DISABLED] = v.status_words.code("FAULT_DISABLED")
        for e in devices.encoders:
            j = e.joint
            cfg = e.enc.cfg
            self.enc[j].cpr = cfg.counts_per_rev
            self.enc[j].bus_cpr = e.bus_counts_per_rev
            self.enc[j].lim = int(cfg.range_rev * cfg.counts_per_rev)
            self.enc[j].floor_mode = cfg.rounding == "floor"
            self.enc[j].max_speed = cfg.max_speed_rad_s
            self.enc[j].have_last = 0
            self.enc[j].last_counts = 0.0
            self.enc[j].last_t = 0.0
            _set_quant(&self.enc[j].q_pos, _quant_of(e.q_pos))
            self.enc[j].st_ok = e.status_table.code("OK")
            self.enc[j].st_warning = e.status_table.code("WARNING")
            self.enc[j].st_alarm = e.status_table.code("ALARM")

        # schedule and the noise each sensor node will draw over n substeps
        table = due_slots(devices)
        hyper = len(table)
        due = np.full((hyper, N_SLOTS), -1, dtype=np.intc)
        count = np.zeros(N_SLOTS, dtype=np.int64)
        for kk in range(hyper):
            slots = table[kk]
            due[kk, :len(slots)] = slots
            reps = len(range(kk, n, hyper))
            for s in slots:
                count[s] += reps
        self.due, self.hyper = due, hyper
        keep.append(due)
        for p in devices.pressures:
            j = p.joint
            cfg = p.dev.cfg
            noise = node_rng(devices.seed, p.node_id).standard_normal(int(2 * count[S_PRES + j]) + 1)
            keep.append(noise)
            self._init_sensor(&self.pres[j], cfg.noise_sigma_pa, cfg.resolution_pa, cfg.range_min_pa,
                              cfg.range_max_pa, _quant_of(p.q_a), _quant_of(p.q_b), p.status_table, noise)
        s = devices.strain
        cfg = s.dev.cfg
        noise = node_rng(devices.seed, s.node_id).standard_normal(int(2 * count[S_STRAIN]) + 1)
        keep.append(noise)
        self._init_sensor(&self.strain, cfg.noise_sigma, cfg.resolution, -cfg.range_strain, cfg.range_strain,
                          _quant_of(s.q1), _quant_of(s.q2), s.status_table, noise)
        for i in range(4):
            self.G[i] = s.dev.g[i]

        # TPDO loss
        self.n_loss = 0
        self.loss_n = 0
        if loss is not None and len(loss):
            u = np.ascontiguousarray(loss.uniforms, dtype=float)
            keep.append(u)
            self._init_loss(loss, u)
        self._keep = keep

        # the held measurement (NaN until the first frame), as step_arrays builds it
        memset(&self.m, 0, sizeof(Measurement))
        for j in range(3):
            self.m.joint_pos_rad[j] = NAN
            self.m.p_a_pa[j] = NAN
            self.m.p_b_pa[j] = NAN
            self.valve_current[j] = NAN
            self.spool_frac[j] = NAN
            self.enc_status[j] = 0
            self.pres_status[j] = 0
            self.valve_status[j] = 0
        self.m.strain[0] = NAN
        self.m.strain[1] = NAN
        self.strain_status = 0

    cdef void _init_sensor(self, Sensor2* s, double sigma, double res, double lo, double hi, tuple qa, tuple qb,
                           table, double[::1] noise):
        s.sigma, s.res, s.lo, s.hi = sigma, res, lo, hi
        _set_quant(&s.q[0], qa)
        _set_quant(&s.q[1], qb)
        s.st_ok = table.code("OK")
        s.st_over = table.code("OVER_RANGE")
        s.noise = &noise[0]
        s.n_noise = noise.shape[0]
        s.i_noise = 0

    cdef void _init_loss(self, loss, double[:, ::1] u):
        cdef int i
        self.n_loss = len(loss)
        self.loss_n = u.shape[1]
        for i in range(self.n_loss):
            self.loss_on[i] = loss.onset[i]
            self.loss_end[i] = loss.end[i]
            self.loss_p[i] = loss.p[i]
            self.loss_mask[i] = loss.mask[i]
            self.loss_u[i] = &u[i, 0]
            self.loss_used[i] = 0
            self.loss_dropped[i] = 0

    # ------------------------------------------------------------------ one substep
    cdef inline bint _keep_frame(self, int slot, double t) noexcept nogil:
        cdef int i
        cdef double u
        for i in range(self.n_loss):
            if not (self.loss_mask[i] >> slot) & 1:
                continue
            if not (self.loss_on[i] - 1e-9 <= t < self.loss_end[i] - 1e-9):
                continue
            if self.loss_p[i] >= 1.0:
                self.loss_dropped[i] += 1
                return False
            u = self.loss_u[i][self.loss_used[i]] if self.loss_used[i] < self.loss_n else 1.0
            self.loss_used[i] += 1
            if u < self.loss_p[i]:
                self.loss_dropped[i] += 1
                return False
        return True

    cdef void _sync(self, long k) noexcept nogil:
        cdef double t = k * self.dt
        cdef const double* y = self.plant.y
        cdef int i, slot, j
        cdef uint16_t st
        cdef double v2[2]
        cdef double e1, e2, pos
        cdef uint32_t fresh = 0
        cdef int all_enc = 1, all_pres = 1, strain_in = 0
        for j in range(3):
            _valve_sync(&self.valve[j], t)
        for i in range(N_SLOTS):
            slot = self.due[k % self.hyper, i]
            if slot < 0:
                break
            if slot < S_PRES:
                j = slot - S_ENC
                pos = _encoder_sample(&self.enc[j], y[j], t, &st)
                if self._keep_frame(slot, t):
                    self.m.joint_pos_rad[j] = pos
                    self.enc_status[j] = st
                    fresh |= FRESH_ENC_J1 << j
            elif slot < S_STRAIN:
                j = slot - S_PRES
                st = _sensor_sample(&self.pres[j], y[IY_PA + j], y[IY_PB + j], v2)
                if self._keep_frame(slot, t):
                    self.m.p_a_pa[j] = v2[0]
                    self.m.p_b_pa[j] = v2[1]
                    self.pres_status[j] = st
                    fresh |= FRESH_PRES_J1 << j
            elif slot == S_STRAIN:
                e1 = self.G[0] * y[3] + self.G[1] * y[4]
                e2 = self.G[2] * y[3] + self.G[3] * y[4]
                st = _sensor_sample(&self.strain, e1, e2, v2)
                if self._keep_frame(slot, t):
                    self.m.strain[0] = v2[0]
                    self.m.strain[1] = v2[1]
                    self.strain_status = st
                    fresh |= FRESH_STRAIN_L3
            else:
                j = slot - S_VALVE
                if self._keep_frame(slot, t):
                    self.valve_status[j] = self.valve[j].sw[self.valve[j].state]
                    self.valve_current[j] = _quant(&self.valve[j].q_cur, self.valve[j].current)
                    self.spool_frac[j] = _quant(&self.valve[j].q_spool, y[IY_XV + j] / self.valve[j].spool_max)
                    fresh |= FRESH_VALVE_J1 << j
        # group bits: every frame of the group arrived (hil.transports.direct.fresh_mask_of)
        for j in range(3):
            if not fresh & (FRESH_ENC_J1 << j):
                all_enc = 0
            if not fresh & (FRESH_PRES_J1 << j):
                all_pres = 0
        if all_enc:
            fresh |= FRESH_ENCODERS
        if all_pres:
            fresh |= FRESH_PRESSURES
        if fresh & FRESH_STRAIN_L3:
            fresh |= FRESH_STRAINS
        self.fresh = fresh

    cdef inline bint _measured_all(self) noexcept nogil:
        cdef int j
        for j in range(3):
            if not (isfinite(self.m.joint_pos_rad[j]) and isfinite(self.m.p_a_pa[j])):
                return False
        return isfinite(self.m.strain[0]) and isfinite(self.m.strain[1])

    cdef int _step(self, long k) noexcept nogil:
        cdef Measurement mm
        cdef Command cmd
        cdef double i_eff[3]
        cdef double ydot[19]
        cdef double t = k * self.dt
        cdef double* y = self.plant.y
        cdef PlantModel* model = &self.plant.model
        cdef int j, st = 0
        if self.active:
            # what Controller.step_arrays hands the controller
            memset(&mm, 0, sizeof(Measurement))
            for j in range(3):
                mm.joint_pos_rad[j] = self.m.joint_pos_rad[j]
                mm.p_a_pa[j] = self.m.p_a_pa[j]
                mm.p_b_pa[j] = self.m.p_b_pa[j]
            mm.strain[0] = self.m.strain[0]
            mm.strain[1] = self.m.strain[1]
            mm.fresh_mask = self.fresh
            st = self.ctrl.substep(&mm, &cmd)
            self.status_any |= st
            memcpy(&self.diag[k, 0], &self.ctrl.diag, sizeof(Diagnostics))
        else:
            for j in range(3):
                cmd.valve_current_a[j] = self.valve[j].setpoint
        self.status[k] = st
        for j in range(3):
            i_eff[j] = _valve_advance(&self.valve[j], self.dt)
            model.d_acc[j] = self.dist[k, j]
            model.d_torque_rate[j] = self.dist[k, 3 + j]
        plant_derivative(model, y, i_eff, ydot, NULL)
        for j in range(3):
            self.x3_true[k, j] = ydot[IY_QD + j] - self.diag[k, self.nu_off + j]
            self.plant.i_hold[j] = i_eff[j]
        plant_rk4(model, y, i_eff, self.plant.h, self.nsub)
        self.plant.t += self.nsub * self.plant.h
        for j in range(NY):
            if not isfinite(y[j]):
                return LOOP_NONFINITE
        for j in range(3):
            self.valve[j].pending = _quant(&self.valve[j].q_set, cmd.valve_current_a[j])
            self.valve[j].has_pending = 1
            self.gamma[k, j] = y[j]
            self.current[k, j] = cmd.valve_current_a[j]
            self.d_acc[k, j] = self.dist[k, j]
        self.modal[k, 0] = y[3]
        self.modal[k, 1] = y[4]
        return LOOP_DONE

    cdef int _run(self, long k_end) noexcept nogil:
        cdef int r
        while self.k < k_end:
            if not self.waiting:
                self._sync(self.k)
                if not self.active and self._measured_all():
                    self.waiting = True
                    return LOOP_ACTIVATE
            self.waiting = False
            r = self._step(self.k)
            if r != LOOP_DONE:
                return r
            self.k += 1
        return LOOP_DONE

    # ------------------------------------------------------------------ Python side
    def run(self, long k_end):
        """Advance to substep ``k_end`` (at most n): "done", or "activate" (see the class)."""
        cdef int r
        if k_end > self.n:
            k_end = self.n
        with nogil:
            r = self._run(k_end)
        if r == LOOP_NONFINITE:
            raise FloatingPointError(f"plant state became non-finite at t={self.plant.t:.6f} s")
        return "activate" if r == LOOP_ACTIVATE else "done"

    def activated(self):
        """The controller was activated on the held measurement of substep k."""
        self.active = True

    def measurement(self):
        """The held measurement and fresh mask (the dict Controller.activate takes)."""
        return {"joint_pos_rad": np.array([self.m.joint_pos_rad[j] for j in range(3)]),
                "p_a_pa": np.array([self.m.p_a_pa[j] for j in range(3)]),
                "p_b_pa": np.array([self.m.p_b_pa[j] for j in range(3)]),
                "strain": np.array([self.m.strain[0], self.m.strain[1]]),
                "fresh_mask": int(self.fresh)}

    def held(self):
        """Everything the controller side holds (Measured field names), for comparisons."""
        d = self.measurement()
        del d["fresh_mask"]
        d["encoder_status"] = np.array([self.enc_status[j] for j in range(3)], dtype=np.int64)
        d["pressure_status"] = np.array([self.pres_status[j] for j in range(3)], dtype=np.int64)
        d["strain_status"] = int(self.strain_status)
        d["valve_status"] = np.array([self.valve_status[j] for j in range(3)], dtype=np.int64)
        d["valve_current_a"] = np.array([self.valve_current[j] for j in range(3)])
        d["spool_pos_frac"] = np.array([self.spool_frac[j] for j in range(3)])
        return d

    @property
    def status_any(self):
        return int(self.status_any)

    @property
    def setpoints(self):
        return np.array([self.valve[j].setpoint for j in range(3)])

    @property
    def actual_currents(self):
        return np.array([self.valve[j].current for j in range(3)])

    @property
    def watchdog_trips(self):
        return [int(self.valve[j].watchdog_trips) for j in range(3)]

    @property
    def noise_used(self):
        """Noise draws consumed per pressure node and by the strain node."""
        return [int(self.pres[j].i_noise) for j in range(3)] + [int(self.strain.i_noise)]

    def loss_counts(self):
        """(draws used, frames dropped) per drop fault."""
        return ([int(self.loss_used[i]) for i in range(self.n_loss)],
                [int(self.loss_dropped[i]) for i in range(self.n_loss)])
