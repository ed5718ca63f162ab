# The arm's rigid-flexible model as both compiled plants use it (integrator.pyx,
# paper_integrator.pyx): the generated C functions (hdfra_rt/core/arm_dynamics.h, generated
# once in the controller package) and the accessors behind their Python methods
# mass_matrix / bias / energy (one copy, inlined into each).

cdef extern from "hdfra_rt/core/arm_dynamics.h" nogil:
    void arm_mass_matrix(const double *q, const double *prm, double *D)
    void arm_bias(const double *q, const double *qd, const double *prm, double *h)
    void arm_dynamics(const double *q, const double *qd, const double *prm, double *D, double *h)
    void arm_energy(const double *q, const double *qd, const double *prm, double *kin_pot)


cdef inline list arm_mass_matrix_of(const double *prm, q):
    """D(q), 25 values row-major."""
    cdef double qq[5]
    cdef double D[25]
    cdef int i
    for i in range(5):
        qq[i] = q[i]
    arm_mass_matrix(qq, prm, D)
    return [D[i] for i in range(25)]


cdef inline list arm_bias_of(const double *prm, q, qd):
    """h(q, qd): Coriolis, centrifugal, gravity and bending stiffness terms."""
    cdef double qq[5]
    cdef double vv[5]
    cdef double hh[5]
    cdef int i
    for i in range(5):
        qq[i] = q[i]
        vv[i] = qd[i]
    arm_bias(qq, vv, prm, hh)
    return [hh[i] for i in range(5)]


cdef inline tuple arm_energy_of(const double *prm, const double *q, const double *qd):
    """(kinetic, potential) in J (potential includes bending)."""
    cdef double e[2]
    arm_energy(q, qd, prm, e)
    return (e[0], e[1])
