# The controller's own nominal model: rigid arm (G1, Phi1), the rigid-flexible coupling
# for the SFS, and the hydraulic coefficients A, B, C of u' = -A u - B gamma' + C I.
# Built once from the controller's [nominal] configuration (never from the plant).

cdef enum:
    NOM_N_ARM = 24

ctypedef struct ActuatorNominal:
    int kind                 # 0 motor (joint 1), 1 cylinder (joints 2, 3)
    double base_m            # mounting triangle sides (cylinders)
    double rod_m
    double chi0_rad          # included angle at gamma = 0
    double area_a            # cap area (m^2) or motor displacement (m^3/rad)
    double area_b            # annulus area (m^2) or motor displacement
    double stroke_m          # 2 * rod_m
    double vol0_m3           # dead volume per chamber (motor: port volume)
    double torque_scale_nm   # per-unit base of the FHS: stall torque at gamma = 0

ctypedef struct NominalModel:
    double arm[24]           # derive.py parameter order
    ActuatorNominal act[3]
    double ps_pa
    double pt_pa
    double beta_pa
    double kq                # Cd * w * sqrt(2 / rho)  (m^2/s per m of spool per sqrt(Pa))
    double ge_m_a
    double kc_m3_pa_s        # flow-pressure + leakage coefficient (omega + tau)
    double strain_to_modal[4]  # p = M strain, row-major 2x2

ctypedef struct HydCoeffs:
    double arm               # d length / d gamma (m/rad; motor 1)
    double A                 # 1/s
    double B                 # N m per rad (torque rate per joint speed)
    double C_pos             # N m/s per A when the spool opens P->A
    double C_neg             # N m/s per A when it opens P->B
    double torque_nm         # torque from the measured chamber pressures

cdef void nominal_rigid(const NominalModel* m, const double* gamma, const double* gamma_dot,
                        double* G1, double* Phi1) noexcept nogil
cdef void nominal_full_mass(const NominalModel* m, const double* q, double* D) noexcept nogil
cdef void hyd_coeffs(const NominalModel* m, int j, double gamma, double pa, double pb,
                     HydCoeffs* out) noexcept nogil
cdef int solve3(const double* A, const double* b, double* x) noexcept nogil
cdef void matvec3(const double* A, const double* x, double* y) noexcept nogil
cdef void fill_nominal(NominalModel* m, dict d) except *
