# cython: language_level=3
"""Fixed-step RK4 integration of the HDFRA plant, compiled, GIL-free.

The caller advances the plant by one controller substep at a time with the valve
currents held (zero-order hold); inside, `n` RK4 steps of `h` seconds are taken. The
mechanical part comes from the sympy-generated hdfra_rt/core/arm_dynamics.h (the
controller's own model header, compiled here with the plant's parameters); the hydraulic part is
written here (two-chamber continuity, underlapped four-way valve with square-root
orifices, first-order spool). Equations and every parameter choice: docs/model.md.
"""
from libc.math cimport sqrt, sin, cos, fabs, pow, isfinite, expm1
from libc.string cimport memcpy
from hil.plant.spd_solve cimport cholesky_solve5
import numpy as np
cimport numpy as cnp

from hdfra_rt.core.arm_dynamics cimport arm_dynamics
from hil.plant.arm_model cimport arm_mass_matrix_of, arm_bias_of, arm_energy_of


cdef inline double _pos(double x) noexcept nogil:
    return x if x > 0.0 else 0.0


cdef inline double _orifice(double dp, double plam) noexcept nogil:
    # signed sqrt(|dp|) with a laminar (linear) region below plam: keeps the Jacobian
    # finite at dp = 0, which a fixed-step integrator needs
    return dp / sqrt(sqrt(dp * dp + plam * plam))


# pressure scale over which a draining chamber's effective bulk modulus collapses near
# the cavitation floor (gas/vapour release) and a filling chamber's relief valve opens
cdef double P_KNEE = 1.0e5


cdef inline double _limit_factor(double p, double pdot, double pmin, double pmax) noexcept nogil:
    # one-sided: a draining chamber near the floor, or a filling one near the relief
    # setting, sees its pressure rate scaled by 1 - exp(-distance / P_KNEE), so the
    # pressure approaches the limit asymptotically; refilling (or bleeding) is unscaled.
    # exactly 1.0 more than ~75 knees (7.5 MPa) from the limit, i.e. at working pressures
    if pdot < 0.0:
        if p <= pmin:
            return 0.0
        if p - pmin < 75.0 * P_KNEE:
            return -expm1(-(p - pmin) / P_KNEE)
    elif pdot > 0.0:
        if p >= pmax:
            return 0.0
        if pmax - p < 75.0 * P_KNEE:
            return -expm1(-(pmax - p) / P_KNEE)
    return 1.0


cdef void plant_derivative(const PlantModel* m, const double* y, const double* i_cmd,
                           double* ydot, ActuatorOut* out) noexcept nogil:
    cdef double D[25]
    cdef double h[5]
    cdef double rhs[5]
    cdef double Q[5]
    cdef const double* q = y
    cdef const double* qd = y + IY_QD
    cdef const double* hyd = m.hyd
    cdef int j
    cdef double ps = hyd[H_PS], pt = hyd[H_PT], beta = hyd[H_BETA]
    cdef double kq = hyd[H_CD] * hyd[H_W] * sqrt(2.0 / hyd[H_RHO])
    cdef double u0 = hyd[H_UNDERLAP], plam = hyd[H_PLAM], leak = hyd[H_LEAK]
    cdef double xv, pa, pb, xs, open_pa, open_pb, qa, qb, va, vb, rate, arm_len
    cdef double s2, chi, a, b, cyl_len, area_a, area_b, tq, fric, xcmd

    arm_dynamics(q, qd, m.arm, D, h)

    for j in range(5):
        Q[j] = 0.0
    # hydraulics, one actuator per joint
    for j in range(3):
        xv = y[IY_XV + j]
        pa = y[IY_PA + j]
        pb = y[IY_PB + j]
        area_a = m.act[j][A_AREA_A]
        area_b = m.act[j][A_AREA_B]
        if m.act[j][A_KIND] == 0.0:
            arm_len = 1.0                      # motor: "length" is the shaft angle
            va = m.act[j][A_VOL0]
            vb = m.act[j][A_VOL0]
            xs = 0.0
        else:
            a = m.act[j][A_BASE]
            b = m.act[j][A_ROD]
            chi = m.act[j][A_CHI0] + q[j]
            cyl_len = sqrt(a * a + b * b - 2.0 * a * b * cos(chi))
            arm_len = a * b * sin(chi) / cyl_len
            xs = cyl_len - (a - b)             # from the retracted stop
            va = m.act[j][A_VOL0] + area_a * _pos(xs)
            vb = m.act[j][A_VOL0] + area_b * _pos(m.act[j][A_STROKE] - xs)
        rate = arm_len * qd[j]                 # piston speed (m/s) or shaft speed (rad/s)
        open_pa = _pos(u0 + xv)                # P->A and B->T metering edges
        open_pb = _pos(u0 - xv)                # P->B and A->T
        qa = kq * (open_pa * _orifice(ps - pa, plam) - open_pb * _orifice(pa - pt, plam))
        qb = kq * (open_pb * _orifice(ps - pb, plam) - open_pa * _orifice(pb - pt, plam))
        ydot[IY_PA + j] = beta / va * (qa - area_a * rate - leak * (pa - pb))
        ydot[IY_PB + j] = beta / vb * (qb + area_b * rate + leak * (pa - pb))
        # injected torque-rate disturbance d1 (paper eq. 58), split over both chambers
        if m.d_torque_rate[j] != 0.0:
            ydot[IY_PA + j] += m.d_torque_rate[j] / (2.0 * arm_len * area_a)
            ydot[IY_PB + j] -= m.d_torque_rate[j] / (2.0 * arm_len * area_b)
        # cavitation floor and relief as part of the ODE (not only a projection), so
        # that derivative() -- solve_ivp, linearisation -- integrates the same model
        ydot[IY_PA + j] *= _limit_factor(pa, ydot[IY_PA + j], hyd[H_PMIN], hyd[H_PRELIEF])
        ydot[IY_PB + j] *= _limit_factor(pb, ydot[IY_PB + j], hyd[H_PMIN], hyd[H_PRELIEF])
        # spool: first-order lag to Ge*i, clamped at the travel limit
        xcmd = hyd[H_GE] * i_cmd[j]
        if xcmd > hyd[H_XMAX]:
            xcmd = hyd[H_XMAX]
        elif xcmd < -hyd[H_XMAX]:
            xcmd = -hyd[H_XMAX]
        ydot[IY_XV + j] = (xcmd - xv) / hyd[H_TAUV]
        tq = arm_len * (pa * area_a - pb * area_b)
        fric = m.act[j][A_FRIC] * arm_len * arm_len * qd[j]
        if out != NULL:
            out.torque[j] = tq
            out.moment_arm[j] = arm_len
            out.piston[j] = xs if m.act[j][A_KIND] != 0.0 else 0.0
        if m.actuators_on:
            Q[j] = tq - fric
    # modal damping
    if m.actuators_on:
        Q[3] = -m.modal_c[0] * qd[3]
        Q[4] = -m.modal_c[1] * qd[4]
    # joint acceleration disturbance d (paper eq. 34): a generalised force D[:, :3] d
    for j in range(5):
        rhs[j] = Q[j] - h[j] + D[j * 5 + 0] * m.d_acc[0] + D[j * 5 + 1] * m.d_acc[1] + D[j * 5 + 2] * m.d_acc[2]
    cholesky_solve5(D, rhs)
    for j in range(5):
        ydot[j] = qd[j]
        ydot[IY_QD + j] = rhs[j]


cdef inline void _clamp_pressures(const PlantModel* m, double* y) noexcept nogil:
    cdef int j
    cdef double lo = m.hyd[H_PMIN], hi = m.hyd[H_PRELIEF]
    for j in range(IY_PA, NY):
        if y[j] < lo:
            y[j] = lo
        elif y[j] > hi:
            y[j] = hi


cdef void plant_rk4(const PlantModel* m, double* y, const double* i_cmd, double h, int n) noexcept nogil:
    cdef double k1[19]
    cdef double k2[19]
    cdef double k3[19]
    cdef double k4[19]
    cdef double tmp[19]
    cdef int s, i
    for s in range(n):
        plant_derivative(m, y, i_cmd, k1, NULL)
        for i in range(NY):
            tmp[i] = y[i] + 0.5 * h * k1[i]
        plant_derivative(m, tmp, i_cmd, k2, NULL)
        for i in range(NY):
            tmp[i] = y[i] + 0.5 * h * k2[i]
        plant_derivative(m, tmp, i_cmd, k3, NULL)
        for i in range(NY):
            tmp[i] = y[i] + h * k3[i]
        plant_derivative(m, tmp, i_cmd, k4, NULL)
        for i in range(NY):
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        _clamp_pressures(m, y)


cdef class CompiledPlant:
    """The compiled plant. Construct from PlantParams (hil.plant.params).

    step(currents, dt): advance by dt with the currents held; dt must be a multiple of
    the integrator step. advance(currents, dt): any dt (a shorter last step). State is exposed as numpy views (q, qd, spool, pa, pb).
    """
    def __init__(self, params, bint actuators_on=True):
        cdef int i, j
        arm = np.asarray(params.arm_vector(), dtype=float)
        hyd = np.asarray(params.hydraulic_vector(), dtype=float)
        act = np.asarray(params.actuator_table(), dtype=float)
        mc = np.asarray(params.modal_damping(), dtype=float)
        if arm.shape[0] != N_ARM or hyd.shape[0] != N_HYD or act.shape != (3, N_ACT):
            raise ValueError("parameter vectors do not match the compiled layout")
        for i in range(N_ARM):
            self.model.arm[i] = arm[i]
        for i in range(N_HYD):
            self.model.hyd[i] = hyd[i]
        for i in range(3):
            for j in range(N_ACT):
                self.model.act[i][j] = act[i, j]
            self.model.d_acc[i] = 0.0
            self.model.d_torque_rate[i] = 0.0
            self.i_hold[i] = 0.0
        self.model.modal_c[0] = mc[0]
        self.model.modal_c[1] = mc[1]
        self.model.actuators_on = 1 if actuators_on else 0
        self.h = float(params["integrator.step_s"])
        self.t = 0.0
        for i in range(NY):
            self.y[i] = 0.0

    # --- state ------------------------------------------------------------------------
    def set_state(self, y):
        cdef int i
        y = np.asarray(y, dtype=float)
        if y.shape != (NY,):
            raise ValueError(f"state must have {NY} entries")
        if not np.all(np.isfinite(y)):
            raise ValueError("state must be finite")
        for i in range(NY):
            self.y[i] = y[i]

    def get_state(self):
        return np.array([self.y[i] for i in range(NY)])

    @property
    def q(self):
        return np.array([self.y[i] for i in range(5)])

    @property
    def qd(self):
        return np.array([self.y[IY_QD + i] for i in range(5)])

    @property
    def pressures(self):
        """(pa, pb), each of 3, in Pa."""
        return (np.array([self.y[IY_PA + i] for i in range(3)]), np.array([self.y[IY_PB + i] for i in range(3)]))

    @property
    def spool(self):
        return np.array([self.y[IY_XV + i] for i in range(3)])

    def set_disturbance(self, d_acc, d_torque_rate):
        cdef int i
        for i in range(3):
            self.model.d_acc[i] = float(d_acc[i])
            self.model.d_torque_rate[i] = float(d_torque_rate[i])

    # --- evaluation -------------------------------------------------------------------
    def derivative(self, y, currents):
        """dy/dt at state y with the given currents (for solve_ivp and linearisation)."""
        cdef double yy[19]
        cdef double yd[19]
        cdef double ic[3]
        cdef int i
        for i in range(NY):
            yy[i] = y[i]
        for i in range(3):
            ic[i] = currents[i]
        plant_derivative(&self.model, yy, ic, yd, NULL)
        return np.array([yd[i] for i in range(NY)])

    def actuator_outputs(self, y=None):
        """Hydraulic torques, moment arms and piston positions at state y (default: now)."""
        cdef double yy[19]
        cdef double yd[19]
        cdef ActuatorOut out
        cdef int i
        for i in range(NY):
            yy[i] = self.y[i] if y is None else y[i]
        plant_derivative(&self.model, yy, self.i_hold, yd, &out)
        return {
            "torque_nm": np.array([out.torque[i] for i in range(3)]),
            "moment_arm": np.array([out.moment_arm[i] for i in range(3)]),
            "piston_m": np.array([out.piston[i] for i in range(3)]),
        }

    def mass_matrix(self, q):
        return np.array(arm_mass_matrix_of(self.model.arm, q)).reshape(5, 5)

    def bias(self, q, qd):
        return np.array(arm_bias_of(self.model.arm, q, qd))

    def energy(self, y=None):
        """(kinetic, potential) of the arm in J (potential includes bending)."""
        cdef double yy[19]
        cdef int i
        for i in range(IY_QD + 5):          # q and qd
            yy[i] = self.y[i] if y is None else y[i]
        return arm_energy_of(self.model.arm, yy, yy + IY_QD)

    # --- integration ------------------------------------------------------------------
    def step(self, currents, double dt):
        """Advance by dt (a multiple of h) with the valve currents held (ZOH)."""
        cdef int n = <int>(dt / self.h + 0.5)
        cdef int i
        if n < 1 or fabs(n * self.h - dt) > 1e-9 * dt:
            raise ValueError(f"dt={dt} is not a positive multiple of the integrator step {self.h}")
        for i in range(3):
            self.i_hold[i] = currents[i]
        with nogil:
            plant_rk4(&self.model, self.y, self.i_hold, self.h, n)
        self.t += n * self.h
        self._check_finite()

    def _check_finite(self):
        """After integrating: a non-finite state is an error, with the time it happened."""
        cdef int i
        for i in range(NY):
            if not isfinite(self.y[i]):
                raise FloatingPointError(f"plant state became non-finite at t={self.t:.6f} s")

    def advance(self, currents, double dt):
        """Advance by any dt > 0 with the valve currents held (ZOH): whole steps of h, then
        one shorter step to land on t + dt exactly. The real-time simulator samples the
        plant when a SYNC arrives, at a time no grid of h knows in advance; rounding that
        time to the grid would put up to h of jitter on every sample (docs/model.md)."""
        cdef int n
        cdef int i
        cdef double rest
        if not dt > 0.0:
            raise ValueError(f"dt={dt} must be positive")
        n = <int>(dt / self.h * (1.0 + 1e-12))
        rest = dt - n * self.h
        if rest < 1e-9 * self.h:        # a whole number of steps (up to rounding)
            rest = 0.0
        for i in range(3):
            self.i_hold[i] = currents[i]
        with nogil:
            if n > 0:
                plant_rk4(&self.model, self.y, self.i_hold, self.h, n)
            if rest > 0.0:
                plant_rk4(&self.model, self.y, self.i_hold, rest, 1)
        self.t += dt
        self._check_finite()

    def run_profile(self, double[:, ::1] currents, double dt, double[:, ::1] out_q):
        """Advance len(currents) substeps of dt, recording q after each (benchmarks)."""
        cdef int n = <int>(dt / self.h + 0.5)
        cdef Py_ssize_t k, i
        cdef double ic[3]
        if currents.shape[1] != 3 or out_q.shape[0] < currents.shape[0] or out_q.shape[1] != 5:
            raise ValueError("shape mismatch")
        with nogil:
            for k in range(currents.shape[0]):
                for i in range(3):
                    ic[i] = currents[k, i]
                plant_rk4(&self.model, self.y, ic, self.h, n)
                for i in range(5):
                    out_q[k, i] = self.y[i]
        self.t += currents.shape[0] * n * self.h
