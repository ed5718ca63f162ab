# The 5x5 symmetric positive-definite solve both compiled plants need for the arm's
# mass matrix (integrator.pyx, paper_integrator.pyx): one copy, inlined into each.
from libc.math cimport sqrt


cdef inline int cholesky_solve5(double* A, double* b) noexcept nogil:
    # A (5x5, SPD, row-major) is overwritten by its Cholesky factor; b by the solution.
    # One division per column (the diagonal's reciprocal, kept in r): the factor and the
    # two triangular solves are a serial chain, and a divide costs ~4 multiplies there
    cdef int i, j, k
    cdef double s
    cdef double r[5]
    for j in range(5):
        s = A[j * 5 + j]
        for k in range(j):
            s -= A[j * 5 + k] * A[j * 5 + k]
        if s <= 0.0:
            return -1
        A[j * 5 + j] = sqrt(s)
        r[j] = 1.0 / A[j * 5 + j]
        for i in range(j + 1, 5):
            s = A[i * 5 + j]
            for k in range(j):
                s -= A[i * 5 + k] * A[j * 5 + k]
            A[i * 5 + j] = s * r[j]
    for i in range(5):
        s = b[i]
        for k in range(i):
            s -= A[i * 5 + k] * b[k]
        b[i] = s * r[i]
    for i in range(4, -1, -1):
        s = b[i]
        for k in range(i + 1, 5):
            s -= A[k * 5 + i] * b[k]
        b[i] = s * r[i]
    return 0
