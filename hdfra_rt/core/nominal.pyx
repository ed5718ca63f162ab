# cython: language_level=3
"""The controller's nominal model, evaluated in C from its own parameters."""
from libc.math cimport sqrt, sin, cos, fabs
import numpy as np

cdef extern from "nominal_rigid.h" nogil:
    void nominal_G1(const double *q, const double *prm, double *G)
    void nominal_Phi1(const double *q, const double *qd, const double *prm, double *phi)

from hdfra_rt.core.arm_dynamics cimport arm_mass_matrix


cdef void nominal_rigid(const NominalModel* m, const double* gamma, const double* gamma_dot,
                        double* G1, double* Phi1) noexcept nogil:
    nominal_G1(gamma, m.arm, G1)
    nominal_Phi1(gamma, gamma_dot, m.arm, Phi1)


cdef void nominal_full_mass(const NominalModel* m, const double* q, double* D) noexcept nogil:
    arm_mass_matrix(q, m.arm, D)


cdef inline double _sqrt_pos(double dp) noexcept nogil:
    # the flow gain at a (near) zero pressure drop: keep it finite and small, never 0
    return sqrt(dp) if dp > 1e5 else 316.227766


cdef void hyd_coeffs(const NominalModel* m, int j, double gamma, double pa, double pb,
                     HydCoeffs* out) noexcept nogil:
    # linearised valve-controlled actuator (Merritt): with the chamber volumes at the
    # current position and the flow gain at the measured pressures,
    #   u' = arm beta (Aa/Va Qa - Ab/Vb Qb) - arm^2 beta (Aa^2/Va + Ab^2/Vb) gamma' - A u
    cdef const ActuatorNominal* a = &m.act[j]
    cdef double arm, va, vb, length, chi, x, kqi
    if a.kind == 0:
        arm = 1.0
        va = a.vol0_m3
        vb = a.vol0_m3
    else:
        chi = a.chi0_rad + gamma
        length = sqrt(a.base_m * a.base_m + a.rod_m * a.rod_m - 2.0 * a.base_m * a.rod_m * cos(chi))
        arm = a.base_m * a.rod_m * sin(chi) / length
        x = length - (a.base_m - a.rod_m)
        if x < 0.0:
            x = 0.0
        elif x > a.stroke_m:
            x = a.stroke_m
        va = a.vol0_m3 + a.area_a * x
        vb = a.vol0_m3 + a.area_b * (a.stroke_m - x)
    kqi = m.kq * m.ge_m_a            # flow per ampere per sqrt(Pa)
    out.arm = arm
    out.A = m.beta_pa * m.kc_m3_pa_s * (1.0 / va + 1.0 / vb)
    out.B = arm * arm * m.beta_pa * (a.area_a * a.area_a / va + a.area_b * a.area_b / vb)
    out.C_pos = arm * m.beta_pa * kqi * (a.area_a / va * _sqrt_pos(m.ps_pa - pa) + a.area_b / vb * _sqrt_pos(pb - m.pt_pa))
    out.C_neg = arm * m.beta_pa * kqi * (a.area_a / va * _sqrt_pos(pa - m.pt_pa) + a.area_b / vb * _sqrt_pos(m.ps_pa - pb))
    out.torque_nm = arm * (pa * a.area_a - pb * a.area_b)


cdef int solve3(const double* A, const double* b, double* x) noexcept nogil:
    # Cramer's rule for the 3x3 nominal inertia (SPD, well conditioned)
    cdef double det = (A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6])
                       + A[2] * (A[3] * A[7] - A[4] * A[6]))
    if fabs(det) < 1e-300:
        return -1
    x[0] = (b[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (b[1] * A[8] - A[5] * b[2])
            + A[2] * (b[1] * A[7] - A[4] * b[2])) / det
    x[1] = (A[0] * (b[1] * A[8] - A[5] * b[2]) - b[0] * (A[3] * A[8] - A[5] * A[6])
            + A[2] * (A[3] * b[2] - b[1] * A[6])) / det
    x[2] = (A[0] * (A[4] * b[2] - b[1] * A[7]) - A[1] * (A[3] * b[2] - b[1] * A[6])
            + b[0] * (A[3] * A[7] - A[4] * A[6])) / det
    return 0


cdef void matvec3(const double* A, const double* x, double* y) noexcept nogil:
    cdef int i
    for i in range(3):
        y[i] = A[i * 3] * x[0] + A[i * 3 + 1] * x[1] + A[i * 3 + 2] * x[2]


def build_nominal(cfg):
    """A NominalModel (as a dict the controllers copy into their C struct)."""
    from ..config.controller import nominal_arm_vector, strain_to_modal_matrix
    v = cfg.values
    arm = nominal_arm_vector(cfg)
    acts = []
    dm = v["nominal.motor_displacement_m3_rad"]
    ps, pt = v["nominal.supply_pressure_pa"], v["nominal.return_pressure_pa"]
    kq = v["nominal.orifice_coefficient"] * v["nominal.valve_area_gradient_m"] * np.sqrt(2.0 / v["nominal.oil_density_kg_m3"])
    eq15_c = [0.0, 0.0, 0.0]
    if v["nominal.hydraulic_model"] == "eq15":
        acts, eq15_c = _eq15_actuators(v, dm, ps, kq)
    else:
        acts.append(dict(kind=0, base_m=0.0, rod_m=0.0, chi0_rad=0.0, area_a=dm, area_b=dm, stroke_m=0.0,
                         vol0_m3=v["nominal.motor_chamber_volume_m3"], torque_scale_nm=dm * ps))
        for i in range(2):
            a, b = v["nominal.cylinder_base_mount_m"][i], v["nominal.cylinder_rod_mount_m"][i]
            chi0 = v["nominal.cylinder_mount_angle_at_zero_rad"][i]
            length = np.sqrt(a * a + b * b - 2 * a * b * np.cos(chi0))
            arm0 = a * b * np.sin(chi0) / length
            acts.append(dict(kind=1, base_m=a, rod_m=b, chi0_rad=chi0,
                             area_a=v["nominal.cylinder_cap_area_m2"][i], area_b=v["nominal.cylinder_annulus_area_m2"][i],
                             stroke_m=2.0 * b, vol0_m3=v["nominal.cylinder_dead_volume_m3"][i],
                             torque_scale_nm=arm0 * ps * v["nominal.cylinder_cap_area_m2"][i]))
    return dict(
        arm=arm, act=acts, ps_pa=ps, pt_pa=pt, beta_pa=v["nominal.bulk_modulus_pa"], kq=kq, eq15_c=eq15_c,
        ge_m_a=v["nominal.valve_gain_m_per_a"],
        kc_m3_pa_s=v["nominal.flow_pressure_coefficient_m3_pa_s"] + v["nominal.leakage_coefficient_m3_pa_s"],
        strain_to_modal=strain_to_modal_matrix(cfg).ravel(),
    )


def _eq15_actuators(v, dm, ps, kq):
    """The paper's eq. 15 on every joint. A motor of displacement V_h with two ports of
    upsilon/2 gives exactly eq. 14's A = 4 beta (omega + tau)/upsilon and
    B = 4 beta V_h^2/upsilon (hyd_coeffs), and the torque V_h (pa - pb) = P_3 V_h of
    eq. 13. C = 4 beta V_h sigma_1 G_e/upsilon is a constant, sigma_1 at the nominal load
    pressure P_3: the controllers use it instead of the C linearised at the pressures."""
    ups = v["nominal.equivalent_volume_m3"]
    sigma1 = kq * np.sqrt(ps - v["nominal.load_pressure_pa"])
    c = 4.0 * v["nominal.bulk_modulus_pa"] * dm * sigma1 * v["nominal.valve_gain_m_per_a"] / ups
    acts = [dict(kind=0, base_m=0.0, rod_m=0.0, chi0_rad=0.0, area_a=dm, area_b=dm, stroke_m=0.0,
                 vol0_m3=0.5 * ups, torque_scale_nm=dm * ps) for _ in range(3)]
    return acts, [float(c)] * 3


cdef void fill_nominal(NominalModel* m, dict d) except *:
    cdef int i
    for i in range(NOM_N_ARM):
        m.arm[i] = d["arm"][i]
    for i in range(3):
        a = d["act"][i]
        m.act[i].kind = a["kind"]
        m.act[i].base_m = a["base_m"]
        m.act[i].rod_m = a["rod_m"]
        m.act[i].chi0_rad = a["chi0_rad"]
        m.act[i].area_a = a["area_a"]
        m.act[i].area_b = a["area_b"]
        m.act[i].stroke_m = a["stroke_m"]
        m.act[i].vol0_m3 = a["vol0_m3"]
        m.act[i].torque_scale_nm = a["torque_scale_nm"]
    m.ps_pa = d["ps_pa"]
    m.pt_pa = d["pt_pa"]
    m.beta_pa = d["beta_pa"]
    m.kq = d["kq"]
    m.ge_m_a = d["ge_m_a"]
    m.kc_m3_pa_s = d["kc_m3_pa_s"]
    for i in range(4):
        m.strain_to_modal[i] = d["strain_to_modal"][i]


cdef class NominalView:
    """Python access to the nominal model (tests, docs figures)."""
    cdef NominalModel m

    def __init__(self, cfg):
        fill_nominal(&self.m, build_nominal(cfg))

    def rigid(self, gamma, gamma_dot):
        cdef double g[3]
        cdef double gd[3]
        cdef double G[9]
        cdef double P[3]
        cdef int i
        for i in range(3):
            g[i] = gamma[i]
            gd[i] = gamma_dot[i]
        nominal_rigid(&self.m, g, gd, G, P)
        return np.array([G[i] for i in range(9)]).reshape(3, 3), np.array([P[i] for i in range(3)])

    def hydraulics(self, int j, double gamma, double pa, double pb):
        cdef HydCoeffs c
        hyd_coeffs(&self.m, j, gamma, pa, pb, &c)
        return dict(arm=c.arm, A=c.A, B=c.B, C_pos=c.C_pos, C_neg=c.C_neg, torque_nm=c.torque_nm)
