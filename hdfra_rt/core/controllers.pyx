# cython: language_level=3
"""Composite controller (CC) of the paper and the ADRC / PID baselines, compiled.

One interface for all three (the `Controller` base class):
  configure  -> the constructor: validated config frozen into C structs
  set_reference(table) -> the reference (pos, vel, acc per joint) sampled at dt
  activate(measurement) -> seeds TD and observers from the first measurement (bumpless)
  substep(measurement) -> one fast substep; the major-cycle laws run inside it at the
                          configured substep of each major cycle
  reset()  -> back to the configured, inactive state
The hot path (`substep`) is `noexcept nogil`, touches no Python object and returns a
status bit set (CtrlStatus). Equations and design choices: docs/control.md.
"""
from libc.math cimport fabs, sqrt, exp, expm1, isfinite, floor, copysign, INFINITY
from libc.string cimport memset, memcpy
import numpy as np
cimport numpy as cnp

from hdfra_rt.io_types cimport (Measurement, Command, FRESH_ENCODERS, FRESH_PRESSURES, FRESH_STRAINS,
                                FRESH_ENC_J1, FRESH_PRES_J1, FRESH_STRAIN_L3)
from hdfra_rt.core.nominal cimport (NominalModel, HydCoeffs, nominal_rigid, nominal_full_mass,
                                    hyd_coeffs, solve3, matvec3, fill_nominal)
from hdfra_rt.core.blocks cimport (fhan, clamp, sat, fal, eso3_gains, TDParams, AFTSMParams,
                                   AFTSMState, aftsm_step, aftsm_reset, SMOParams, SMOState,
                                   smo_step, smo_seed, ISMCParams, ISMCState, ismc_step,
                                   ismc_reset, PIDParams, PIDState, pid_step, pid_seed,
                                   pid_reset, NLSEFParams, NLSEFState, nlsef_step, nlsef_reset,
                                   LESOParams, LESO2State, leso2_step, leso2_seed, LESO3State,
                                   LESOParams, leso3_step, leso3_seed, BLK_SATURATED, BESOParams,
                                   BESOState, beso_step, beso_seed)

from .nominal import build_nominal

from .diag import DIAG_FIELDS, DIAG_SIZE, diag_slices  # noqa: F401 - re-exported


cdef inline bint _joint_fresh(unsigned int mask, unsigned int group, unsigned int j1_bit, int j) noexcept nogil:
    # joint j's sample is new: its own frame's bit, or the group bit (all frames of the
    # group; what callers without per-frame bits set)
    return (mask & group) != 0 or (mask & (j1_bit << j)) != 0


cdef inline bint _finite_measurement(const Measurement* m) noexcept nogil:
    cdef int j
    for j in range(3):
        if not (isfinite(m.joint_pos_rad[j]) and isfinite(m.p_a_pa[j]) and isfinite(m.p_b_pa[j])):
            return False
    return isfinite(m.strain[0]) and isfinite(m.strain[1])


# ======================================================================= tracking differentiator
# Han's fhan TD run on the reference's own error (x1 - v, x2 - v'), with v'' as
# feed-forward: the output converges to the trajectory in finite time with at most r of
# extra acceleration, and then follows it without the phase lag a plain TD has on a
# moving target. Trapezoidal position update (exact for constant acceleration).
ctypedef struct TDff:
    double x1[3]
    double x2[3]
    double r[3]        # per-joint acceleration margin (the TDParams r is unused)

cdef inline void tdff_step(const TDParams* p, TDff* st, const double* pos, const double* vel,
                           const double* acc, double* out_pos, double* out_vel, double* out_acc) noexcept nogil:
    cdef int j
    cdef double f
    for j in range(3):
        f = fhan(st.x1[j] - pos[j], st.x2[j] - vel[j], st.r[j], p.h0) + acc[j]
        out_pos[j] = st.x1[j]
        out_vel[j] = st.x2[j]
        out_acc[j] = f
        st.x1[j] += p.h * st.x2[j] + 0.5 * p.h * p.h * f
        st.x2[j] += p.h * f


# The TD of eqs. 35-37 as printed (td.form = paper): fhan on the reference position alone,
# Euler update; the outputs are x1, x2 and the fhan value (x2's rate).
cdef inline void tdpaper_step(const TDParams* p, TDff* st, const double* pos, double* out_pos,
                              double* out_vel, double* out_acc) noexcept nogil:
    cdef int j
    cdef double f
    for j in range(3):
        f = fhan(st.x1[j] - pos[j], st.x2[j], st.r[j], p.h0)
        out_pos[j] = st.x1[j]
        out_vel[j] = st.x2[j]
        out_acc[j] = f
        st.x1[j] += p.h * st.x2[j]
        st.x2[j] += p.h * f


cdef inline void td_any_step(bint paper, const TDParams* p, TDff* st, const double* pos, const double* vel,
                             const double* acc, double* out_pos, double* out_vel, double* out_acc) noexcept nogil:
    if paper:
        tdpaper_step(p, st, pos, out_pos, out_vel, out_acc)
    else:
        tdff_step(p, st, pos, vel, acc, out_pos, out_vel, out_acc)


cdef class Controller:
    """Common machinery; subclasses implement _law() (and _seed())."""

    def __init__(self, cfg):
        cdef int j
        fill_nominal(&self.nom, build_nominal(cfg))
        self.sch.major_period_s = cfg.major_period_s
        self.sch.substeps = cfg.substeps
        self.sch.substep_s = cfg.substep_s
        self.sch.srs_substep = 1 if cfg.substeps > 1 else 0
        self.i_max = cfg["limits.valve_current_max_a"]
        self.torque_frac = cfg["limits.torque_capacity_fraction"]
        self.active = False
        self.k_sub = 0
        self.ref.data = NULL
        self.ref.n = 0
        for j in range(3):
            self.last_current[j] = 0.0
        memset(&self.diag, 0, sizeof(Diagnostics))
        self.config = cfg

    # ------------------------------------------------------------------ reference
    def set_reference(self, table, double dt_s, double t0_s=0.0):
        """table: array (n, 3, 3) of [joint][pos, vel, acc], sampled every dt_s from t0_s."""
        arr = np.ascontiguousarray(table, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[1:] != (3, 3) or arr.shape[0] < 2:
            raise ValueError("reference table must have shape (n >= 2, 3, 3)")
        if not np.all(np.isfinite(arr)):
            raise ValueError("reference table contains NaN or Inf")
        if dt_s <= 0:
            raise ValueError("reference dt must be positive")
        cdef double[:, :, ::1] view = arr
        self._ref_keepalive = arr
        self.ref.data = &view[0, 0, 0]
        self.ref.n = arr.shape[0]
        self.ref.dt_s = dt_s
        self.ref.t0_s = t0_s

    cdef void ref_at(self, double t, double* pos, double* vel, double* acc) noexcept nogil:
        cdef double x = (t - self.ref.t0_s) / self.ref.dt_s
        cdef int i, j
        cdef double w
        cdef const double* a
        cdef const double* b
        if x <= 0.0:
            i = 0
            w = 0.0
        elif x >= self.ref.n - 1:
            i = self.ref.n - 2
            w = 1.0
        else:
            i = <int>floor(x)
            w = x - i
        a = self.ref.data + i * 9
        b = a + 9
        for j in range(3):
            pos[j] = (1.0 - w) * a[j * 3] + w * b[j * 3]
            vel[j] = (1.0 - w) * a[j * 3 + 1] + w * b[j * 3 + 1]
            acc[j] = (1.0 - w) * a[j * 3 + 2] + w * b[j * 3 + 2]

    # ------------------------------------------------------------------ lifecycle
    cdef void _seed(self, const Measurement* m) noexcept nogil:
        pass

    cdef int _law(self, const Measurement* m, Command* out) noexcept nogil:
        return CTRL_OK

    cdef int substep(self, const Measurement* m, Command* out) noexcept nogil:
        cdef int j, status = CTRL_OK
        if not self.active:
            for j in range(3):
                out.valve_current_a[j] = 0.0
            return CTRL_NOT_ACTIVE
        if not _finite_measurement(m):
            for j in range(3):
                out.valve_current_a[j] = self.last_current[j]
            self.k_sub += 1
            return CTRL_NONFINITE_INPUT
        self.diag.t_s = self.k_sub * self.sch.substep_s
        if self.diag.t_s > self.ref.t0_s + (self.ref.n - 1) * self.ref.dt_s:
            status |= CTRL_NO_REFERENCE
        status |= self._law(m, out)
        for j in range(3):
            if not isfinite(out.valve_current_a[j]):
                out.valve_current_a[j] = 0.0
                status |= CTRL_NONFINITE_OUTPUT
            if out.valve_current_a[j] >= self.i_max:
                out.valve_current_a[j] = self.i_max
                status |= CTRL_SATURATED
            elif out.valve_current_a[j] <= -self.i_max:
                out.valve_current_a[j] = -self.i_max
                status |= CTRL_SATURATED
            self.last_current[j] = out.valve_current_a[j]
            self.diag.current_a[j] = out.valve_current_a[j]
        self.k_sub += 1
        return status

    def activate(self, measurement, long k0=0):
        """Seed the TD and the observers from the first measurement (bumpless start).

        k0: the substep index of this measurement on the bus's time base (SYNC count since
        the start); the controller's time and the reference table then share it."""
        if self.ref.data == NULL:
            raise RuntimeError("set_reference() before activate()")
        if k0 < 0:
            raise ValueError("k0 must be >= 0")
        cdef Measurement m
        _fill_measurement(&m, measurement)
        if not _finite_measurement(&m):
            raise ValueError("cannot activate on a non-finite measurement")
        self.k_sub = k0
        self._seed(&m)
        self.active = True

    def reset(self):
        self.active = False
        self.k_sub = 0
        memset(&self.diag, 0, sizeof(Diagnostics))
        for j in range(3):
            self.last_current[j] = 0.0

    @property
    def is_active(self):
        return bool(self.active)

    @property
    def substep_s(self):
        return self.sch.substep_s

    @property
    def substeps(self):
        return self.sch.substeps

    def step(self, measurement):
        """One substep from Python (tests, the direct harness). Returns (currents, status)."""
        cdef Measurement m
        cdef Command c
        _fill_measurement(&m, measurement)
        cdef int status
        with nogil:
            status = self.substep(&m, &c)
        return np.array([c.valve_current_a[0], c.valve_current_a[1], c.valve_current_a[2]]), status

    def step_arrays(self, double[::1] pos, double[::1] pa, double[::1] pb, double[::1] strain,
                    unsigned int fresh_mask, double[::1] out_current, double[::1] vel=None,
                    double sample_late_s=0.0):
        """Allocation-free substep for the in-process harness; returns the status.
        vel: measured joint velocities (only the paper's BESO with velocity_input =
        measured reads them; the arm's encoders give positions)."""
        cdef Measurement m
        cdef Command c
        cdef int j, status
        memset(&m, 0, sizeof(Measurement))
        for j in range(3):
            m.joint_pos_rad[j] = pos[j]
            m.p_a_pa[j] = pa[j]
            m.p_b_pa[j] = pb[j]
            m.joint_vel_rad_s[j] = 0.0 if vel is None else vel[j]
        m.strain[0] = strain[0]
        m.strain[1] = strain[1]
        m.fresh_mask = fresh_mask
        m.sample_late_s = sample_late_s
        with nogil:
            status = self.substep(&m, &c)
        for j in range(3):
            out_current[j] = c.valve_current_a[j]
        return status

    def diag_into(self, double[::1] out):
        """Copy the diagnostics of the last substep into a flat vector (DIAG_SIZE)."""
        cdef double* src = <double*>&self.diag
        cdef int i
        if out.shape[0] < DIAG_SIZE:
            raise ValueError("diagnostics buffer too small")
        for i in range(DIAG_SIZE):
            out[i] = src[i]

    def diagnostics(self):
        buf = np.zeros(DIAG_SIZE)
        self.diag_into(buf)
        return {k: buf[s].copy() for k, s in diag_slices().items()}


cdef void _fill_measurement(Measurement* m, object d) except *:
    """dict-like {joint_pos_rad, p_a_pa, p_b_pa, strain, fresh_mask} -> struct."""
    cdef int j
    memset(m, 0, sizeof(Measurement))
    pos = d["joint_pos_rad"]
    pa = d["p_a_pa"]
    pb = d["p_b_pa"]
    strain = d.get("strain", (0.0, 0.0))
    vel = d.get("joint_vel_rad_s", (0.0, 0.0, 0.0))
    for j in range(3):
        m.joint_pos_rad[j] = pos[j]
        m.p_a_pa[j] = pa[j]
        m.p_b_pa[j] = pb[j]
        m.joint_vel_rad_s[j] = vel[j]
    m.strain[0] = strain[0]
    m.strain[1] = strain[1]
    m.fresh_mask = d.get("fresh_mask", FRESH_ENCODERS | FRESH_PRESSURES | FRESH_STRAINS)
    m.sample_late_s = d.get("sample_late_s", 0.0)


# ======================================================================= CC
# MIMO dual-bandwidth ESO on the encoder position, disturbance kept in joint-torque units
# (z_tau) and mapped to acceleration through the nominal inertia: x3 = G1^-1 z_tau.
ctypedef struct BESO3:
    double z1[3]
    double z2[3]
    double ztau[3]
    double gamma[3]
    double omega[3]
    double xi[3]

cdef class CompositeController(Controller):
    """The paper's CC: AFTSM-ADRC on the SRS (major cycle), a modal damping law on the
    SFS and SMO-ISMCC on the FHS (every substep)."""
    cdef TDParams tdp
    cdef TDff td
    cdef AFTSMParams ap
    cdef AFTSMState ast[3]
    cdef double k_lin, nu_max
    cdef double omega0, eta, xi_ref, tau_gamma
    cdef double gamma_max[3]
    cdef BESO3 eso
    cdef double G1[9]
    cdef double nu_applied[3]
    cdef double x3_hat[3]
    cdef double tau_ref[3]
    cdef double tau_ref_dot[3]
    cdef double t_srs
    cdef double t_enc
    cdef bint have_srs
    # SFS
    cdef bint sfs_on
    cdef double sfs_gain[2]
    cdef double sfs_zeta
    cdef double sfs_limit
    cdef LESOParams mop
    cdef LESO3State mst[2]
    cdef double modal_w[2]
    cdef double N3[6]              # 2 modes x 3 joints
    cdef double t_strain
    cdef bint have_strain
    # FHS
    cdef SMOParams smop
    cdef SMOState smo[3]
    cdef ISMCParams ismp
    cdef ISMCState ism[3]
    cdef double lam1_j[3]
    cdef double lam2_j[3]
    cdef double t_press
    cdef double i_sum[3]
    cdef int i_count[3]
    cdef bint have_press
    cdef bint use_smo_state
    cdef bint predict_age
    cdef bint late_comp            # encoder samples moved back to the grid by the SYNC's lateness
    cdef double pos_c[3]           # this substep's encoder positions at the grid time (rad)
    cdef int law_kind              # 0: AFTSM-ADRC (CC), 1: NLSEF (conventional ADRC)
    cdef bint eso_torque_frame     # disturbance estimated in torque units (CC) or accelerations
    cdef NLSEFParams nlp
    cdef NLSEFState nls[3]
    cdef double vel_ref_weight     # 1: flow feed-forward from the TD velocity, 0: from the estimate
    # torque-aided BESO: the measured actuator torque drives the observer's prediction, so
    # the ESO estimates only what the torque does not explain (slow); the torque loop's
    # deficit tau_meas - tau_ref is measured every substep and added to the estimate
    cdef bint torque_aided         # any joint's weight above 0
    cdef double torque_weight[3]   # per joint: 1 = measured torque drives the prediction, 0 = reference
    cdef double deficit_a          # per-substep pole exp(-omega h) of the deficit low-pass
    cdef double dtau[3]            # measured torque minus the SRS torque reference (N m)
    cdef double dtau_v[3]          # its integral since the last observer update (N m s)
    cdef double dtau_p[3]          # its double integral (N m s^2)
    cdef double dflt[9]            # triple low-pass of dtau, 3 stages per joint (N m)
    cdef double x3_law[3]          # the disturbance the SRS law compensates (rad/s^2)
    # the paper's forms of the blocks (docs/control.md, "The paper's scheme as printed")
    cdef bint td_paper             # TD of eqs. 35-37 on the reference alone
    cdef bint phi_ff               # torque reference G1 nu + Phi1 (else G1 nu: Phi1 left in x3)
    cdef bint beso_paper           # BESO of eq. 40 on the velocity, x3 in accelerations
    cdef bint vel_measured         # its velocity: measured (else the encoders' backward difference)
    cdef double theta
    cdef BESOParams bp[3]
    cdef BESOState bst[3]
    cdef double y_last[3]          # last encoder sample per joint and its time (backward difference)
    cdef double t_last[3]
    cdef bint sfs_paper            # SFS law of eqs. 56-57 (the SRS law on the modes)
    cdef AFTSMState sfs_ast[2]
    cdef double nu_modal[2]        # modal accelerations the SFS torques ask for (observer input)
    cdef bint dh_ff                # the SMO's d1 estimate fed forward in the ISMC (eq. 64)
    cdef double scale[3]           # unit of the FHS state per actuator (stall torque or 1 N m)
    cdef double eq15_c[3]          # eq. 15's constant C per joint (0: the valve linearisation)

    def __init__(self, cfg):
        super().__init__(cfg)
        v = cfg.values
        T = self.sch.major_period_s
        self.tdp.r = 0.0
        for j in range(3):
            self.td.r[j] = v["td.r_rad_s2"][j]
        self.tdp.h = T
        self.tdp.h0 = v["td.h0_s"]
        self.td_paper = v["td.form"] == "paper"
        self.ap.alpha = v["srs.alpha"]
        self.ap.beta = v["srs.beta_s"]
        self.ap.a = v["srs.a"]
        self.ap.b = v["srs.b"]
        self.ap.p = v["srs.p"]
        self.ap.q = v["srs.q"]
        self.ap.nu_max = INFINITY
        self.ap.reach.k1 = v["srs.k1"]
        self.ap.reach.k2 = v["srs.k2"]
        self.ap.reach.k3 = v["srs.k3"]
        self.ap.reach.alpha0 = v["srs.alpha0"]
        self.ap.reach.beta0 = v["srs.beta0"]
        self.ap.reach.c = v["srs.c"]
        self.ap.reach.phi = v["srs.boundary_layer"]
        self.k_lin = v["srs.k_linear_1_s2"]
        self.nu_max = v["srs.nu_max_rad_s2"]
        self.phi_ff = v["srs.rigid_feedforward"]
        self.omega0 = v["beso.omega0_rad_s"]
        self.eta = v["beso.eta"]
        self.xi_ref = v["beso.xi_ref_rad"]
        self.tau_gamma = v["beso.tau_gamma_s"]
        for j in range(3):
            self.gamma_max[j] = v["beso.gamma_max"][j]
        self.beso_paper = v["beso.form"] == "paper"
        self.theta = v["beso.theta"]
        self.vel_measured = v["beso.velocity_input"] == "measured"
        self.sfs_on = v["sfs.enabled"]
        self.sfs_paper = v["sfs.form"] == "paper"
        self.sfs_gain[0] = v["sfs.mode_gain"][0]
        self.sfs_gain[1] = v["sfs.mode_gain"][1]
        self.sfs_zeta = v["sfs.damping_ratio_target"]
        self.sfs_limit = v["sfs.torque_limit_nm"]
        self.mop.omega = v["sfs.observer_omega_rad_s"]
        self.mop.b0 = 1.0 if self.sfs_paper else 0.0
        self.mop.h = 2.0 * self.sch.substep_s
        arm = build_nominal(cfg)["arm"]
        # modal frequencies of the nominal beam (joints locked): sqrt(K_i / M_ii)
        self.modal_w[0] = sqrt(arm[22] / arm[17])
        self.modal_w[1] = sqrt(arm[23] / arm[19])
        self.smop.lam = v["fhs.lambda"]
        self.smop.lam3 = v["fhs.lambda3"]
        self.smop.eps1 = v["fhs.epsilon1"]
        self.smop.h = self.sch.substep_s
        for j in range(3):
            self.lam1_j[j] = v["fhs.lambda1"][j]
            self.lam2_j[j] = v["fhs.lambda2"][j]
        self.ismp.eps2 = v["fhs.epsilon2"]
        self.ismp.h = self.sch.substep_s
        self.ismp.u_min = -self.i_max
        self.ismp.u_max = self.i_max
        self.ismp.integral = 1 if v["fhs.integral"] else 0
        self.vel_ref_weight = v["fhs.velocity_feedforward_weight"]
        self.use_smo_state = v["fhs.use_observer_state"]
        self.predict_age = v["fhs.predict_sample_age"]
        self.late_comp = v["beso.sample_time_compensation"]
        self.dh_ff = v["fhs.disturbance_feedforward"]
        eq15_c = build_nominal(cfg)["eq15_c"]
        for j in range(3):
            self.scale[j] = self.nom.act[j].torque_scale_nm if v["fhs.torque_unit"] == "per_unit" else 1.0
            self.eq15_c[j] = eq15_c[j]
        self.law_kind = 0
        self.eso_torque_frame = True
        self.torque_aided = False
        for j in range(3):
            self.torque_weight[j] = v["beso.measured_torque_weight"][j]
            self.torque_aided |= self.torque_weight[j] > 0.0
        self.deficit_a = exp(-v["beso.deficit_omega_rad_s"] * self.sch.substep_s)

    cdef void _seed(self, const Measurement* m) noexcept nogil:
        cdef int j
        cdef double zero3[3]
        cdef double Phi[3]
        cdef double mismatch[3]
        cdef HydCoeffs hc
        for j in range(3):
            zero3[j] = 0.0
            self.td.x1[j] = m.joint_pos_rad[j]
            self.td.x2[j] = 0.0
            self.eso.z1[j] = m.joint_pos_rad[j]
            self.eso.z2[j] = 0.0
            self.eso.ztau[j] = 0.0
            self.eso.gamma[j] = 0.0
            self.eso.omega[j] = self.omega0
            self.eso.xi[j] = 0.0
            self.nu_applied[j] = 0.0
            self.x3_hat[j] = 0.0
            self.tau_ref_dot[j] = 0.0
            self.dtau[j] = 0.0
            self.dtau_v[j] = 0.0
            self.dtau_p[j] = 0.0
            self.dflt[3 * j] = 0.0
            self.dflt[3 * j + 1] = 0.0
            self.dflt[3 * j + 2] = 0.0
            aftsm_reset(&self.ast[j])
            ismc_reset(&self.ism[j])
            self.i_sum[j] = 0.0
        nominal_rigid(&self.nom, m.joint_pos_rad, zero3, self.G1, Phi)
        # the arm is at rest: the torque reference starts at the measured torque, so the
        # first torque-loop error is zero (bumpless), and the observers start there too
        for j in range(3):
            hyd_coeffs(&self.nom, j, m.joint_pos_rad[j], m.p_a_pa[j], m.p_b_pa[j], &hc)
            self.tau_ref[j] = hc.torque_nm
            smo_seed(&self.smo[j], hc.torque_nm / self.scale[j], 0.0)
            # at rest the actuators hold the true static load: what the nominal model does
            # not explain of it is the initial lumped disturbance (so tau_ref = tau_meas)
            mismatch[j] = (Phi[j] if self.phi_ff else 0.0) - hc.torque_nm
        if self.beso_paper:
            solve3(self.G1, mismatch, self.x3_hat)
            for j in range(3):
                self.bp[j].omega0 = self.omega0
                self.bp[j].theta = self.theta
                self.bp[j].eta = self.eta
                self.bp[j].xi_ref = self.xi_ref
                self.bp[j].tau_gamma = self.tau_gamma
                self.bp[j].gamma_max = self.gamma_max[j]
                self.bp[j].b0 = 1.0
                self.bp[j].h = self.sch.major_period_s
                beso_seed(&self.bp[j], &self.bst[j], 0.0, self.x3_hat[j])
                self.y_last[j] = m.joint_pos_rad[j]
                self.t_last[j] = self.k_sub * self.sch.substep_s
        elif self.eso_torque_frame:
            for j in range(3):
                self.eso.ztau[j] = mismatch[j]
            solve3(self.G1, self.eso.ztau, self.x3_hat)
        else:
            solve3(self.G1, mismatch, self.eso.ztau)
            for j in range(3):
                self.x3_hat[j] = self.eso.ztau[j]
        for j in range(3):
            self.x3_law[j] = self.x3_hat[j]
        for j in range(2):
            leso3_seed(&self.mst[j], 0.0, 0.0, 0.0)
            aftsm_reset(&self.sfs_ast[j])
            self.nu_modal[j] = 0.0
        self._modal_from_strain(m)
        for j in range(2):
            leso3_seed(&self.mst[j], self.diag.modal_hat[j], 0.0, 0.0)
        self.have_srs = False
        self.have_strain = False
        self.have_press = False
        for j in range(3):
            self.i_count[j] = 0
        self.t_srs = self.k_sub * self.sch.substep_s
        self.t_enc = self.t_srs
        self.t_press = self.t_srs
        self.t_strain = self.t_srs

    cdef inline void _modal_from_strain(self, const Measurement* m) noexcept nogil:
        cdef const double* M = self.nom.strain_to_modal
        self.diag.modal_hat[0] = M[0] * m.strain[0] + M[1] * m.strain[1]
        self.diag.modal_hat[1] = M[2] * m.strain[0] + M[3] * m.strain[1]

    # ---------------------------------------------------------------- SRS (major cycle)
    cdef void _beso_update(self, const double* y, const int* fresh, double T) noexcept nogil:
        cdef int j
        cdef double acc, z1p, z2p, l1, l2, l3
        cdef double w[3]
        cdef double dtau[3]
        cdef double dp[3]
        cdef double dv[3]
        for j in range(3):
            dp[j] = 0.0
            dv[j] = 0.0
        if self.torque_aided:
            # what the measured torque did beyond the reference since the last update
            solve3(self.G1, self.dtau_p, dp)
            solve3(self.G1, self.dtau_v, dv)
            for j in range(3):
                self.dtau_p[j] = 0.0
                self.dtau_v[j] = 0.0
        for j in range(3):
            acc = self.nu_applied[j] + self.x3_hat[j]
            z1p = self.eso.z1[j] + T * self.eso.z2[j] + 0.5 * T * T * acc + dp[j]
            z2p = self.eso.z2[j] + T * acc + dv[j]
            if fresh[j]:
                self.eso.xi[j] = z1p - y[j]
            else:
                self.eso.xi[j] = 0.0          # no sample of this joint: predict only
            eso3_gains(self.eso.omega[j], T, &l1, &l2, &l3)
            self.eso.z1[j] = z1p - l1 * self.eso.xi[j]
            self.eso.z2[j] = z2p - l2 * self.eso.xi[j]
            w[j] = -l3 * self.eso.xi[j]
            # dual bandwidth: the gain rises with the observation error, relaxes without it
            self.eso.gamma[j] += T * (self.eta * fabs(self.eso.xi[j]) / self.xi_ref - self.eso.gamma[j] / self.tau_gamma)
            self.eso.gamma[j] = clamp(self.eso.gamma[j], 0.0, self.gamma_max[j])
            self.eso.omega[j] = self.omega0 * (1.0 + self.eso.gamma[j])
        if self.eso_torque_frame:
            matvec3(self.G1, w, dtau)         # correction in torque units (previous G1)
            for j in range(3):
                self.eso.ztau[j] += dtau[j]
        else:
            for j in range(3):                # conventional: x3 itself is the state
                self.eso.ztau[j] += w[j]

    cdef void _beso_update_paper(self, const Measurement* m, const int* fresh, double T, double t) noexcept nogil:
        # eq. 40 per joint on the velocity (measured, or the encoder's backward difference),
        # disturbance in joint accelerations; the commanded acceleration is its g(x) I.
        # A joint without a sample is predicted.
        cdef int j
        cdef double v
        for j in range(3):
            self.bp[j].h = T
            if fresh[j]:
                if self.vel_measured:
                    v = m.joint_vel_rad_s[j]
                else:
                    v = (m.joint_pos_rad[j] - self.y_last[j]) / (t - self.t_last[j])
                beso_step(&self.bp[j], &self.bst[j], v, self.nu_applied[j])
                self.y_last[j] = m.joint_pos_rad[j]
                self.t_last[j] = t
                self.eso.z1[j] = m.joint_pos_rad[j]
            else:
                self.eso.z1[j] += T * self.eso.z2[j]
                self.bst[j].z1 += T * (self.bst[j].z2 + self.nu_applied[j])
            self.eso.z2[j] = self.bst[j].z1
            self.x3_hat[j] = self.bst[j].z2
            self.eso.gamma[j] = self.bst[j].gamma
            self.eso.omega[j] = self.bst[j].omega

    cdef int _srs_step(self, const Measurement* m) noexcept nogil:
        cdef double T = self.sch.major_period_s
        cdef double t = self.diag.t_s
        cdef double pos[3]
        cdef double vel[3]
        cdef double acc[3]
        cdef double Phi[3]
        cdef double nu[3]
        cdef double tau[3]
        cdef double tmp[3]
        cdef double dacc[3]
        cdef double cap, e, edot, nuj
        cdef int j, status = CTRL_OK
        cdef HydCoeffs hc
        cdef bint fresh
        self.ref_at(t, pos, vel, acc)
        td_any_step(self.td_paper, &self.tdp, &self.td, pos, vel, acc, self.diag.xd, self.diag.xd_dot,
                    self.diag.xd_ddot)
        # nominal rigid model at the estimated state (G1 is also the observer's map)
        nominal_rigid(&self.nom, self.eso.z1, self.eso.z2, self.G1, Phi)
        if not self.phi_ff:
            for j in range(3):
                Phi[j] = 0.0          # eq. 34: Phi1 is part of f(x), left to the observer
        if self.beso_paper:
            pass                      # x3_hat is the BESO's own (accelerations)
        elif self.eso_torque_frame:
            solve3(self.G1, self.eso.ztau, self.x3_hat)
        else:
            for j in range(3):
                self.x3_hat[j] = self.eso.ztau[j]
        if self.torque_aided:
            # the law compensates the torque loop's deficit on the slow time scale only:
            # at once, it closes an integral loop around the torque loop (measured: diverges)
            for j in range(3):
                tmp[j] = self.dflt[3 * j + 2]
            solve3(self.G1, tmp, dacc)
            for j in range(3):
                self.x3_law[j] = self.x3_hat[j] + dacc[j]
        else:
            for j in range(3):
                self.x3_law[j] = self.x3_hat[j]
        for j in range(3):
            fresh = _joint_fresh(m.fresh_mask, FRESH_ENCODERS, FRESH_ENC_J1, j)
            e = self.diag.xd[j] - (self.pos_c[j] if fresh else self.eso.z1[j])
            edot = self.diag.xd_dot[j] - self.eso.z2[j]
            if self.law_kind == 0:
                aftsm_step(&self.ap, &self.ast[j], e, edot, self.diag.xd_ddot[j], self.x3_law[j])
                nuj = self.ast[j].nu + self.k_lin * self.ast[j].s
                self.diag.s[j] = self.ast[j].s
            else:
                # Han's NLSEF on (e, e') plus the reference acceleration, minus x3
                nlsef_step(&self.nlp, &self.nls[j], e, edot)
                nuj = self.diag.xd_ddot[j] + self.nls[j].u0 - self.x3_law[j]
                self.diag.s[j] = 0.0
            nu[j] = clamp(nuj, -self.nu_max, self.nu_max)
        matvec3(self.G1, nu, tau)
        for j in range(3):
            tau[j] += Phi[j]
            # clip to the actuator's stall capacity in the commanded direction
            hyd_coeffs(&self.nom, j, self.eso.z1[j], self.nom.ps_pa, self.nom.ps_pa, &hc)
            if tau[j] >= 0.0:
                cap = self.torque_frac * hc.arm * self.nom.ps_pa * self.nom.act[j].area_a
            else:
                cap = self.torque_frac * hc.arm * self.nom.ps_pa * self.nom.act[j].area_b
            if fabs(tau[j]) > cap:
                tau[j] = copysign(cap, tau[j])
                status |= CTRL_SATURATED
        # the observers are told what was really asked for (anti-windup)
        for j in range(3):
            tmp[j] = tau[j] - Phi[j]
        solve3(self.G1, tmp, self.nu_applied)
        for j in range(3):
            if self.have_srs:
                self.tau_ref_dot[j] = (tau[j] - self.tau_ref[j]) / T
            else:
                self.tau_ref_dot[j] = 0.0
            self.tau_ref[j] = tau[j]
            self.diag.nu[j] = self.nu_applied[j]
            self.diag.x3_hat[j] = self.x3_hat[j]
            self.diag.x3_law[j] = self.x3_law[j]
            self.diag.gamma_hat[j] = self.eso.z1[j]
            self.diag.gamma_dot_hat[j] = self.eso.z2[j]
        self._coupling_update()
        self.have_srs = True
        self.t_srs = t
        return status

    cdef void _coupling_update(self) noexcept nogil:
        # N3 = rows p of D^-1 (nominal, at the estimated pose, p = 0): how joint torques
        # accelerate the modal coordinates (the paper's N3 of eq. 22 / 33)
        cdef double q[5]
        cdef double D[25]
        cdef double inv[25]
        cdef int i, j, k, piv
        cdef double f, best
        for i in range(3):
            q[i] = self.eso.z1[i]
        q[3] = 0.0
        q[4] = 0.0
        nominal_full_mass(&self.nom, q, D)
        for i in range(5):
            for j in range(5):
                inv[i * 5 + j] = 1.0 if i == j else 0.0
        # Gauss-Jordan with partial pivoting (5x5, once per major cycle)
        for k in range(5):
            piv = k
            best = fabs(D[k * 5 + k])
            for i in range(k + 1, 5):
                if fabs(D[i * 5 + k]) > best:
                    best = fabs(D[i * 5 + k])
                    piv = i
            if best < 1e-300:
                return
            if piv != k:
                for j in range(5):
                    f = D[k * 5 + j]
                    D[k * 5 + j] = D[piv * 5 + j]
                    D[piv * 5 + j] = f
                    f = inv[k * 5 + j]
                    inv[k * 5 + j] = inv[piv * 5 + j]
                    inv[piv * 5 + j] = f
            f = 1.0 / D[k * 5 + k]
            for j in range(5):
                D[k * 5 + j] *= f
                inv[k * 5 + j] *= f
            for i in range(5):
                if i != k:
                    f = D[i * 5 + k]
                    for j in range(5):
                        D[i * 5 + j] -= f * D[k * 5 + j]
                        inv[i * 5 + j] -= f * inv[k * 5 + j]
        for i in range(2):
            for j in range(3):
                self.N3[i * 3 + j] = inv[(3 + i) * 5 + j]

    # ---------------------------------------------------------------- SFS (fast)
    cdef void _sfs_step(self, const Measurement* m) noexcept nogil:
        cdef int i, j
        cdef double nu_p, n2, tau
        for j in range(3):
            self.diag.torque_sfs_nm[j] = 0.0
        if (m.fresh_mask & (FRESH_STRAINS | FRESH_STRAIN_L3)) != 0:
            self._modal_from_strain(m)
            for i in range(2):
                leso3_step(&self.mop, &self.mst[i], self.diag.modal_hat[i],
                           self.nu_modal[i] if self.sfs_paper else 0.0)
                self.diag.modal_dot_hat[i] = self.mst[i].z2
        if not self.sfs_on or not self.have_srs:
            return
        if self.sfs_paper:
            self._sfs_paper()
            return
        # damping injection on each active mode: p'' = N3 tau, asked p'' = -2 zeta w p'
        for i in range(2):
            if self.sfs_gain[i] == 0.0:
                continue
            nu_p = -self.sfs_gain[i] * 2.0 * self.sfs_zeta * self.modal_w[i] * self.diag.modal_dot_hat[i]
            n2 = self.N3[i * 3 + 1] * self.N3[i * 3 + 1] + self.N3[i * 3 + 2] * self.N3[i * 3 + 2]
            if n2 <= 0.0:
                continue
            for j in range(1, 3):
                tau = self.N3[i * 3 + j] * nu_p / n2
                self.diag.torque_sfs_nm[j] += tau
        for j in range(1, 3):
            self.diag.torque_sfs_nm[j] = clamp(self.diag.torque_sfs_nm[j], -self.sfs_limit, self.sfs_limit)

    cdef void _sfs_paper(self) noexcept nogil:
        # eqs. 56-57: the SRS's AFTSM-ADRC law on each active mode, regulated to zero, then
        # the joint-2/3 torques that give those modal accelerations through N3 (minimum norm
        # over the active modes)
        cdef int i
        cdef double n2, det, t2 = 0.0, t3 = 0.0
        cdef double nu[2]
        cdef const double* N3 = self.N3
        for i in range(2):
            nu[i] = 0.0
            if self.sfs_gain[i] == 0.0:
                continue
            aftsm_step(&self.ap, &self.sfs_ast[i], -self.diag.modal_hat[i], -self.diag.modal_dot_hat[i], 0.0,
                       self.mst[i].z3)
            nu[i] = self.sfs_gain[i] * self.sfs_ast[i].nu
        if self.sfs_gain[0] != 0.0 and self.sfs_gain[1] != 0.0:
            det = N3[1] * N3[5] - N3[2] * N3[4]
            if det != 0.0:
                t2 = (N3[5] * nu[0] - N3[2] * nu[1]) / det
                t3 = (N3[1] * nu[1] - N3[4] * nu[0]) / det
        else:
            for i in range(2):
                n2 = N3[i * 3 + 1] * N3[i * 3 + 1] + N3[i * 3 + 2] * N3[i * 3 + 2]
                if self.sfs_gain[i] != 0.0 and n2 > 0.0:
                    t2 = N3[i * 3 + 1] * nu[i] / n2
                    t3 = N3[i * 3 + 2] * nu[i] / n2
        self.diag.torque_sfs_nm[1] = clamp(t2, -self.sfs_limit, self.sfs_limit)
        self.diag.torque_sfs_nm[2] = clamp(t3, -self.sfs_limit, self.sfs_limit)
        # what the clamped torques ask of each mode: the modal observer's input
        for i in range(2):
            self.nu_modal[i] = N3[i * 3 + 1] * self.diag.torque_sfs_nm[1] + N3[i * 3 + 2] * self.diag.torque_sfs_nm[2]

    cdef inline void _hyd(self, int j, double gamma, double pa, double pb, HydCoeffs* hc) noexcept nogil:
        # the nominal linearisation, with eq. 15's constant C when the model is the paper's
        hyd_coeffs(&self.nom, j, gamma, pa, pb, hc)
        if self.eq15_c[j] != 0.0:
            hc.C_pos = self.eq15_c[j]
            hc.C_neg = self.eq15_c[j]

    # ---------------------------------------------------------------- FHS (fast)
    cdef int _fhs_step(self, const Measurement* m, Command* out) noexcept nogil:
        cdef int j, status = CTRL_OK
        cdef double scale, dt, dte, vel, x_now, xref, xref_dot, known, hold, i_avg, a, dh, age, g, c_in
        cdef double dv[3]
        cdef double dacc[3]
        cdef HydCoeffs hc
        cdef ISMCState trial
        cdef bint fresh_p
        cdef double h = self.sch.substep_s
        dt = self.diag.t_s - self.t_srs          # time since the SRS law ran
        dte = self.diag.t_s - self.t_enc         # age of the observer's state
        for j in range(3):
            self.i_sum[j] += self.last_current[j]
            self.i_count[j] += 1
            dv[j] = 0.0
        if self.torque_aided:
            solve3(self.G1, self.dtau_v, dv)
        for j in range(3):
            fresh_p = _joint_fresh(m.fresh_mask, FRESH_PRESSURES, FRESH_PRES_J1, j)
            scale = self.scale[j]
            vel = ((1.0 - self.vel_ref_weight) * (self.eso.z2[j] + dte * (self.nu_applied[j] + self.x3_hat[j]) + dv[j])
                   + self.vel_ref_weight * (self.diag.xd_dot[j] + dt * self.diag.xd_ddot[j]))
            self._hyd(j, self.eso.z1[j] + dte * self.eso.z2[j], m.p_a_pa[j], m.p_b_pa[j], &hc)
            self.diag.torque_meas_nm[j] = hc.torque_nm
            if self.torque_aided:
                # the deficit acts over this substep: integrate it for the observer
                if fresh_p:                   # a stale sample holds the last deficit
                    self.dtau[j] = self.torque_weight[j] * (hc.torque_nm - self.tau_ref[j])
                self.dtau_p[j] += h * self.dtau_v[j] + 0.5 * h * h * self.dtau[j]
                self.dtau_v[j] += h * self.dtau[j]
                a = self.deficit_a
                self.dflt[3 * j] = a * self.dflt[3 * j] + (1.0 - a) * self.dtau[j]
                self.dflt[3 * j + 1] = a * self.dflt[3 * j + 1] + (1.0 - a) * self.dflt[3 * j]
                self.dflt[3 * j + 2] = a * self.dflt[3 * j + 2] + (1.0 - a) * self.dflt[3 * j + 1]
            known = -hc.B * vel / scale
            self.smop.A = hc.A
            if fresh_p:
                # the SMO runs on each pressure sample, with the mean current since the last
                i_avg = self.i_sum[j] / self.i_count[j]
                self.smop.C = hc.C_pos / scale if i_avg >= 0.0 else hc.C_neg / scale
                self.smop.h = h * self.i_count[j]
                smo_step(&self.smop, &self.smo[j], hc.torque_nm / scale, i_avg, known)
                self.i_sum[j] = 0.0
                self.i_count[j] = 0
            # torque now: the observer's estimate or the measurement, both of the last
            # pressure sample; optionally predicted over its age (on the shipped schedules
            # every other substep's is 1 ms old, and A is ~1/ms). Predicted, the torque
            # loop tracks 6x closer, but the arm does worse (docs/control.md): off
            x_now = self.smo[j].xh if self.use_smo_state else hc.torque_nm / scale
            if self.predict_age and self.i_count[j] > 0:
                age = h * self.i_count[j]
                i_avg = self.i_sum[j] / self.i_count[j]
                c_in = hc.C_pos / scale if i_avg >= 0.0 else hc.C_neg / scale
                g = age if hc.A == 0.0 else -expm1(-hc.A * age) / hc.A
                x_now = exp(-hc.A * age) * x_now + g * (c_in * i_avg + known + self.smo[j].dh)
            xref = (self.tau_ref[j] + self.tau_ref_dot[j] * dt + self.diag.torque_sfs_nm[j]) / scale
            xref_dot = self.tau_ref_dot[j] / scale
            dh = self.smo[j].dh if self.dh_ff else 0.0
            self.ismp.A = hc.A
            self.ismp.lam1 = self.lam1_j[j]
            self.ismp.lam2 = self.lam2_j[j]
            # pick the valve's flow gain for the direction the law asks for
            trial = self.ism[j]
            self.ismp.C = hc.C_pos / scale
            if ismc_step(&self.ismp, &trial, xref, xref_dot, x_now, known, dh) & BLK_SATURATED:
                status |= CTRL_SATURATED
            if trial.u < 0.0:
                trial = self.ism[j]
                self.ismp.C = hc.C_neg / scale
                ismc_step(&self.ismp, &trial, xref, xref_dot, x_now, known, dh)
            self.ism[j] = trial
            out.valve_current_a[j] = trial.u
            self.diag.torque_ref_nm[j] = xref * scale
            self.diag.d1_hat[j] = self.smo[j].dh
        if self.torque_aided:
            # the lumped disturbance now: the ESO's slow part plus the measured deficit
            solve3(self.G1, self.dtau, dacc)
            for j in range(3):
                self.diag.x3_hat[j] = self.x3_hat[j] + dacc[j]
        return status

    cdef int _law(self, const Measurement* m, Command* out) noexcept nogil:
        cdef int status = CTRL_OK
        cdef int j_in_cycle = self.k_sub % self.sch.substeps
        cdef int fresh[3]
        cdef int j, any_fresh = 0
        cdef bint update = False
        # the observer runs on every encoder sample (once per major cycle on the default
        # bus schedule; every substep if the encoders are sampled that fast); a joint whose
        # frame is missing is predicted, the others corrected
        for j in range(3):
            fresh[j] = _joint_fresh(m.fresh_mask, FRESH_ENCODERS, FRESH_ENC_J1, j)
            any_fresh |= fresh[j]
            # the encoders sampled when the SYNC arrived: a late SYNC (the loop woke late)
            # is a sample of a later time; moved back along the observer's velocity, the
            # sample is the grid time's, which the reference and the observer count in
            self.pos_c[j] = m.joint_pos_rad[j]
            if self.late_comp and m.sample_late_s != 0.0:
                self.pos_c[j] -= m.sample_late_s * self.eso.z2[j]
        if any_fresh and self.diag.t_s > self.t_enc:
            update = True
        elif j_in_cycle == self.sch.srs_substep and self.diag.t_s > self.t_enc:
            # the law's substep without any encoder sample (lost, late, or a substep an
            # overrun skipped): the observer predicts to now, no correction. The law on the
            # last sample's state instead (10 ms old) kicked the arm by 13 mrad on joint 3
            # for one lost sample set (docs/control.md, "A missing sample at the law's substep")
            fresh[0] = 0
            fresh[1] = 0
            fresh[2] = 0
            update = True
        if update:
            if self.beso_paper:
                self._beso_update_paper(m, fresh, self.diag.t_s - self.t_enc, self.diag.t_s)
            else:
                self._beso_update(self.pos_c, fresh, self.diag.t_s - self.t_enc)
            self.t_enc = self.diag.t_s
        if j_in_cycle == self.sch.srs_substep or not self.have_srs:
            status |= self._srs_step(m)
        self._sfs_step(m)
        status |= self._fhs_step(m, out)
        return status


# ======================================================================= ADRC baseline
cdef class ADRCController(CompositeController):
    """Conventional ADRC in the SRS slot: TD + linear ESO (fixed bandwidth, disturbance
    in joint accelerations) + Han's NLSEF, with the same nominal rigid model and the same
    hydraulic torque loop as CC. Gains aligned with CC's linearised SRS loop, as the
    paper says. (A single-loop ADRC that drives the valves from the 100 Hz encoders was
    measured to diverge on joints 1-2: docs/control.md.)"""

    def __init__(self, cfg):
        super().__init__(cfg)
        v = cfg.values
        self.law_kind = 1
        self.eso_torque_frame = False
        self.torque_aided = False
        self.omega0 = v["adrc.omega0_rad_s"]
        for j in range(3):
            self.gamma_max[j] = 0.0
        self.eta = 0.0
        self.sfs_on = False
        self.nlp.k1 = v["adrc.k1"]
        self.nlp.k2 = v["adrc.k2"]
        self.nlp.a1 = v["adrc.a1"]
        self.nlp.a2 = v["adrc.a2"]
        self.nlp.delta = v["adrc.delta"]
        self.nlp.u_max = INFINITY

    cdef void _seed(self, const Measurement* m) noexcept nogil:
        cdef int j
        CompositeController._seed(self, m)
        for j in range(3):
            nlsef_reset(&self.nls[j])


# ======================================================================= PID baseline
cdef class PIDController(Controller):
    """PID per joint at the major cycle on the TD reference, valve current out
    (Kp 107, Ki 50, Kd 10 read as mA per rad: docs/control.md), back-calculation
    anti-windup."""
    cdef TDParams tdp
    cdef TDff td
    cdef PIDParams pp
    cdef PIDState pst[3]
    cdef double held[3]
    cdef bint have
    cdef bint td_paper
    cdef bint on_trajectory        # the PID's reference: the trajectory itself (else the TD output)

    def __init__(self, cfg):
        super().__init__(cfg)
        v = cfg.values
        self.tdp.r = 0.0
        for j in range(3):
            self.td.r[j] = v["td.r_rad_s2"][j]
        self.tdp.h = self.sch.major_period_s
        self.tdp.h0 = v["td.h0_s"]
        self.td_paper = v["td.form"] == "paper"
        self.on_trajectory = v["pid.reference"] == "trajectory"
        self.pp.kp = v["pid.kp_ma_rad"] * 1e-3
        self.pp.ki = v["pid.ki_ma_rad_s"] * 1e-3
        self.pp.kd = v["pid.kd_ma_s_rad"] * 1e-3
        self.pp.tau_d = v["pid.tau_d_s"]
        self.pp.kaw = v["pid.kaw_1_s"]
        self.pp.h = self.sch.major_period_s
        self.pp.u_min = -self.i_max
        self.pp.u_max = self.i_max

    cdef void _seed(self, const Measurement* m) noexcept nogil:
        cdef int j
        for j in range(3):
            self.td.x1[j] = m.joint_pos_rad[j]
            self.td.x2[j] = 0.0
            pid_reset(&self.pst[j])
            pid_seed(&self.pst[j], m.joint_pos_rad[j], 0.0)
            self.held[j] = 0.0
        self.have = False

    cdef int _law(self, const Measurement* m, Command* out) noexcept nogil:
        cdef int j
        cdef double pos[3]
        cdef double vel[3]
        cdef double acc[3]
        if self.k_sub % self.sch.substeps == self.sch.srs_substep or not self.have:
            self.ref_at(self.diag.t_s, pos, vel, acc)
            if self.on_trajectory:
                for j in range(3):
                    self.diag.xd[j] = pos[j]
                    self.diag.xd_dot[j] = vel[j]
                    self.diag.xd_ddot[j] = acc[j]
            else:
                td_any_step(self.td_paper, &self.tdp, &self.td, pos, vel, acc, self.diag.xd, self.diag.xd_dot,
                            self.diag.xd_ddot)
            for j in range(3):
                pid_step(&self.pp, &self.pst[j], self.diag.xd[j], m.joint_pos_rad[j])
                self.held[j] = self.pst[j].u
            self.have = True
        for j in range(3):
            out.valve_current_a[j] = self.held[j]
        return CTRL_OK


CONTROLLERS = {"cc": CompositeController, "adrc": ADRCController, "pid": PIDController}


def make_controller(name, cfg):
    """The controller class by name ('cc', 'adrc', 'pid'), configured from cfg."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}") from None
    return cls(cfg)
