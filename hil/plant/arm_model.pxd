# The arm's rigid-flexible model as both compiled plants use it (integrator.pyx,
# paper_integrator.pyx): the controller package's generated functions
# (hdfra_rt/core/arm_dynamics.pxd) and the accessors behind the plants' Python methods
# mass_matrix / bias / energy (one copy, inlined into each).
from hdfra_rt.core.arm_dynamics cimport arm_mass_matrix, arm_bias, arm_energy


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
