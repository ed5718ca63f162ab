# cython: language_level=3
"""Timing kernel for ``hdfra_rt.bench.core``: a compiled controller's cdef substep()
called the way the loop calls it (cimported, nogil, no Python object in the loop) on a
recorded measurement sequence, time-stamped with CLOCK_MONOTONIC before every call."""
from libc.stdint cimport int64_t
from libc.stdlib cimport calloc, free
from libc.string cimport memset
from posix.time cimport clock_gettime, timespec, CLOCK_MONOTONIC

from hdfra_rt.io_types cimport Measurement, Command
from hdfra_rt.core.controllers cimport Controller


cdef inline int64_t _now_ns() noexcept nogil:
    cdef timespec ts
    clock_gettime(CLOCK_MONOTONIC, &ts)
    return <int64_t>ts.tv_sec * 1000000000 + ts.tv_nsec


def time_substeps(Controller ctrl, const double[:, ::1] pos, const double[:, ::1] pa,
                  const double[:, ::1] pb, const double[:, ::1] strain,
                  const unsigned int[::1] fresh, int64_t[::1] stamps_ns,
                  double[:, ::1] out_current=None):
    """Run len(fresh) consecutive substeps on the recorded measurements.

    stamps_ns[i] is taken just before call i and stamps_ns[n] after the last one, so
    call i took stamps_ns[i + 1] - stamps_ns[i] and k consecutive calls from i took
    stamps_ns[i + k] - stamps_ns[i] (one clock read per call, nothing else in between).
    The controller must be active (set_reference + activate done by the caller).
    Returns the OR of the statuses; the currents go to out_current if given.
    """
    cdef Py_ssize_t i, j, n = fresh.shape[0]
    if pos.shape[0] < n or pa.shape[0] < n or pb.shape[0] < n or strain.shape[0] < n:
        raise ValueError("time_substeps: measurement arrays shorter than fresh")
    if pos.shape[1] < 3 or pa.shape[1] < 3 or pb.shape[1] < 3 or strain.shape[1] < 2:
        raise ValueError("time_substeps: expected (n, 3) positions/pressures and (n, 2) strains")
    if stamps_ns.shape[0] < n + 1:
        raise ValueError("time_substeps: stamps_ns needs len(fresh) + 1 entries")
    cdef bint keep = out_current is not None
    if keep and (out_current.shape[0] < n or out_current.shape[1] < 3):
        raise ValueError("time_substeps: out_current must be (n, 3)")
    cdef Measurement* ms = <Measurement*>calloc(n, sizeof(Measurement))   # zeroed: every field defined
    if ms == NULL:
        raise MemoryError()
    cdef Command c
    cdef int status = 0
    memset(ms, 0, n * sizeof(Measurement))
    for i in range(n):
        for j in range(3):
            ms[i].joint_pos_rad[j] = pos[i, j]
            ms[i].p_a_pa[j] = pa[i, j]
            ms[i].p_b_pa[j] = pb[i, j]
        ms[i].strain[0] = strain[i, 0]
        ms[i].strain[1] = strain[i, 1]
        ms[i].fresh_mask = fresh[i]
    try:
        with nogil:
            for i in range(n):
                stamps_ns[i] = _now_ns()
                status |= ctrl.substep(&ms[i], &c)
                if keep:
                    for j in range(3):
                        out_current[i, j] = c.valve_current_a[j]
            stamps_ns[n] = _now_ns()
    finally:
        free(ms)
    return status
