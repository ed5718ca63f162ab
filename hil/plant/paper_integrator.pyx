# cython: language_level=3
"""The paper's own plant, compiled: the rigid-flexible arm of eq. 7 (the generated
hdfra_rt/core/arm_dynamics.h, shared with the physical plant) driven by eq. 15 per joint,

    u_j' = -A_j u_j - B_j gamma_j' + C_j I_j + d1_j,

with the joint torques u as states. Fixed-step RK4, GIL-free, the same Python face as
integrator.CompiledPlant (step, q, qd, pressures, spool, derivative, ...) so that the
direct loop runs either. There are no chambers: `pressures` reports P_1/2 +- P_L/2 with
eq. 13's load pressure P_L = u / V_h between them, and `spool` eq. 9's G_e I. Equations
and every reading of Table 3: docs/model.md ("The paper's plant").
"""
from libc.math cimport sqrt, fabs, isfinite
import numpy as np

from hil.plant.spd_solve cimport cholesky_solve5

from hdfra_rt.core.arm_dynamics cimport arm_dynamics
from hil.plant.arm_model cimport arm_mass_matrix_of, arm_bias_of, arm_energy_of

cdef enum:
    PNQ = 5
    PNY = 13           # q[0:5], qd[5:10], u[10:13]
    PIY_QD = 5
    PIY_U = 10
    P_N_ARM = 24

cdef struct PaperModel:
    double arm[24]
    double A[3]                # 1/s
    double B[3]                # N m/rad
    double C[3]                # N m/(A s)
    double vh[3]               # displacement V_h (m^3/rad): load pressure u / V_h
    double ge                  # spool travel per ampere (m/A)
    double p_mid               # reported mid pressure (Pa)
    double modal_c[2]
    int actuators_on           # 0: no hydraulic torque on the arm (energy tests)
    double d_acc[3]            # injected joint acceleration disturbance d (rad/s^2)
    double d_torque_rate[3]    # injected torque-rate disturbance d1 (N m/s)


cdef void paper_derivative(const PaperModel* m, const double* y, const double* i_cmd,
                           double* ydot) noexcept nogil:
    cdef double D[25]
    cdef double h[5]
    cdef double rhs[5]
    cdef const double* q = y
    cdef const double* qd = y + PIY_QD
    cdef const double* u = y + PIY_U
    cdef int j
    arm_dynamics(q, qd, m.arm, D, h)
    for j in range(5):
        rhs[j] = -h[j] + D[j * 5 + 0] * m.d_acc[0] + D[j * 5 + 1] * m.d_acc[1] + D[j * 5 + 2] * m.d_acc[2]
    if m.actuators_on:
        for j in range(3):
            rhs[j] += u[j]
        rhs[3] -= m.modal_c[0] * qd[3]
        rhs[4] -= m.modal_c[1] * qd[4]
    for j in range(3):
        # eq. 15 (with the FHS disturbance d1 of eq. 58)
        ydot[PIY_U + j] = -m.A[j] * u[j] - m.B[j] * qd[j] + m.C[j] * i_cmd[j] + m.d_torque_rate[j]
    cholesky_solve5(D, rhs)
    for j in range(5):
        ydot[j] = qd[j]
        ydot[PIY_QD + j] = rhs[j]


cdef void paper_rk4(const PaperModel* m, double* y, const double* i_cmd, double h, int n) noexcept nogil:
    cdef double k1[13]
    cdef double k2[13]
    cdef double k3[13]
    cdef double k4[13]
    cdef double tmp[13]
    cdef int s, i
    for s in range(n):
        paper_derivative(m, y, i_cmd, k1)
        for i in range(PNY):
            tmp[i] = y[i] + 0.5 * h * k1[i]
        paper_derivative(m, tmp, i_cmd, k2)
        for i in range(PNY):
            tmp[i] = y[i] + 0.5 * h * k2[i]
        paper_derivative(m, tmp, i_cmd, k3)
        for i in range(PNY):
            tmp[i] = y[i] + h * k3[i]
        paper_derivative(m, tmp, i_cmd, k4)
        for i in range(PNY):
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


cdef class PaperPlant:
    """The paper's plant. Construct from PaperPlantParams (hil.plant.paper_params).

    State y (13): q = g1 g2 g3 p1 p2, qd, and the joint torques u (N m).
    step(currents, dt): advance by dt (a multiple of the RK4 step) with the currents held.
    """
    cdef PaperModel model
    cdef double y[13]
    cdef double i_hold[3]
    cdef public double t
    cdef readonly double h
    cdef readonly int ny

    def __init__(self, params, bint actuators_on=True):
        cdef int i
        arm = np.asarray(params.arm_vector(), dtype=float)
        tab = np.asarray(params.eq15_table(), dtype=float)
        mc = np.asarray(params.modal_damping(), dtype=float)
        if arm.shape[0] != P_N_ARM or tab.shape != (3, 4):
            raise ValueError("parameter vectors do not match the compiled layout")
        for i in range(P_N_ARM):
            self.model.arm[i] = arm[i]
        for i in range(3):
            self.model.A[i] = tab[i, 0]
            self.model.B[i] = tab[i, 1]
            self.model.C[i] = tab[i, 2]
            self.model.vh[i] = tab[i, 3]
            self.model.d_acc[i] = 0.0
            self.model.d_torque_rate[i] = 0.0
            self.i_hold[i] = 0.0
        self.model.ge = float(params["hydraulics.valve_gain_m_per_a"])
        self.model.p_mid = float(params.mid_pressure_pa())
        self.model.modal_c[0] = mc[0]
        self.model.modal_c[1] = mc[1]
        self.model.actuators_on = 1 if actuators_on else 0
        self.h = float(params["integrator.step_s"])
        self.ny = PNY
        self.t = 0.0
        for i in range(PNY):
            self.y[i] = 0.0

    # --- state ------------------------------------------------------------------------
    def set_state(self, y):
        cdef int i
        y = np.asarray(y, dtype=float)
        if y.shape != (PNY,):
            raise ValueError(f"state must have {PNY} entries")
        if not np.all(np.isfinite(y)):
            raise ValueError("state must be finite")
        for i in range(PNY):
            self.y[i] = y[i]

    def get_state(self):
        return np.array([self.y[i] for i in range(PNY)])

    @property
    def q(self):
        return np.array([self.y[i] for i in range(5)])

    @property
    def qd(self):
        return np.array([self.y[PIY_QD + i] for i in range(5)])

    @property
    def torque(self):
        """The joint torques u (N m), eq. 15's state."""
        return np.array([self.y[PIY_U + i] for i in range(3)])

    @property
    def pressures(self):
        """(pa, pb) = P_1/2 +- u/(2 V_h): eq. 13's load pressure u / V_h between them."""
        pa = np.array([self.model.p_mid + 0.5 * self.y[PIY_U + i] / self.model.vh[i] for i in range(3)])
        pb = np.array([self.model.p_mid - 0.5 * self.y[PIY_U + i] / self.model.vh[i] for i in range(3)])
        return pa, pb

    @property
    def spool(self):
        """Eq. 9's spool travel G_e I of the held currents (m)."""
        return np.array([self.model.ge * self.i_hold[i] for i in range(3)])

    @property
    def coefficients(self):
        """(A, B, C, V_h) per joint, as compiled."""
        return {"A": np.array([self.model.A[i] for i in range(3)]),
                "B": np.array([self.model.B[i] for i in range(3)]),
                "C": np.array([self.model.C[i] for i in range(3)]),
                "V_h": np.array([self.model.vh[i] for i in range(3)])}

    def set_disturbance(self, d_acc, d_torque_rate):
        cdef int i
        for i in range(3):
            self.model.d_acc[i] = float(d_acc[i])
            self.model.d_torque_rate[i] = float(d_torque_rate[i])

    # --- evaluation -------------------------------------------------------------------
    def derivative(self, y, currents):
        """dy/dt at state y with the given currents."""
        cdef double yy[13]
        cdef double yd[13]
        cdef double ic[3]
        cdef int i
        if len(y) != PNY:
            raise ValueError(f"state must have {PNY} entries")
        for i in range(PNY):
            yy[i] = y[i]
        for i in range(3):
            ic[i] = currents[i]
        paper_derivative(&self.model, yy, ic, yd)
        return np.array([yd[i] for i in range(PNY)])

    def actuator_outputs(self, y=None):
        """Joint torques (N m); moment arm 1 (eq. 15 is written on the joint)."""
        src = self.get_state() if y is None else np.asarray(y, dtype=float)
        return {"torque_nm": src[PIY_U:PIY_U + 3].copy(), "moment_arm": np.ones(3), "piston_m": np.zeros(3)}

    def mass_matrix(self, q):
        return np.array(arm_mass_matrix_of(self.model.arm, q)).reshape(5, 5)

    def bias(self, q, qd):
        return np.array(arm_bias_of(self.model.arm, q, qd))

    def energy(self, y=None):
        """(kinetic, potential) of the arm in J (potential includes bending)."""
        cdef double yy[13]
        cdef int i
        for i in range(PIY_QD + 5):          # q and qd
            yy[i] = self.y[i] if y is None else y[i]
        return arm_energy_of(self.model.arm, yy, yy + PIY_QD)

    def hydraulic_energy(self, y=None):
        """Energy stored in the oil columns, sum u^2 / (2 B) (J): with A = 0 and no current
        the arm and the oil exchange it without loss."""
        src = self.get_state() if y is None else np.asarray(y, dtype=float)
        return float(sum(src[PIY_U + i] ** 2 / (2.0 * self.model.B[i]) for i in range(3)))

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
            paper_rk4(&self.model, self.y, self.i_hold, self.h, n)
        self.t += n * self.h
        for i in range(PNY):
            if not isfinite(self.y[i]):
                raise FloatingPointError(f"plant state became non-finite at t={self.t:.6f} s")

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
                paper_rk4(&self.model, self.y, ic, self.h, n)
                for i in range(5):
                    out_q[k, i] = self.y[i]
        self.t += currents.shape[0] * n * self.h
