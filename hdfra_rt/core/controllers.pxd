# The three controllers behind one interface: the composite controller (CC) of the
# paper and its two baselines (conventional ADRC, PID). See docs/control.md.
from hdfra_rt.io_types cimport Measurement, Command
from hdfra_rt.core.nominal cimport NominalModel, HydCoeffs
from hdfra_rt.core.blocks cimport (TDParams, AFTSMParams, AFTSMState, SMOParams, SMOState,
                                   ISMCParams, ISMCState, PIDParams, PIDState, NLSEFParams,
                                   NLSEFState, LESOParams, LESO2State)

# status bits returned by substep() (0 = ok); the safety chain turns them into events
cdef enum CtrlStatus:
    CTRL_OK = 0
    CTRL_NONFINITE_INPUT = 1     # a measurement was NaN/Inf: last good command held
    CTRL_NONFINITE_OUTPUT = 2    # a law produced NaN/Inf: command zeroed
    CTRL_SATURATED = 4           # a valve current hit its limit this substep
    CTRL_NO_REFERENCE = 8        # past the end of the reference table: holding the last point
    CTRL_NOT_ACTIVE = 16         # step before activate(): zero command

# what the loop and the HIL rig can look at after each substep (no Python objects)
ctypedef struct Diagnostics:
    double t_s
    double xd[3]                 # TD reference: position, velocity, acceleration
    double xd_dot[3]
    double xd_ddot[3]
    double gamma_hat[3]          # observer position / velocity
    double gamma_dot_hat[3]
    double x3_hat[3]             # SRS lumped disturbance estimate (rad/s^2)
    double x3_law[3]             # the part of it the SRS law compensates (rad/s^2)
    double nu[3]                 # virtual acceleration applied (rad/s^2)
    double s[3]                  # sliding variable
    double torque_ref_nm[3]
    double torque_meas_nm[3]
    double d1_hat[3]             # FHS disturbance estimate (per-unit torque / s)
    double current_a[3]
    double modal_hat[2]          # SFS modal coordinates from the strains
    double modal_dot_hat[2]
    double torque_sfs_nm[3]

ctypedef struct Schedule:
    double major_period_s
    double substep_s
    int substeps
    int srs_substep              # the substep of each major cycle where the SRS law runs

ctypedef struct Reference:       # preallocated table, sampled at the major period
    const double* data           # n x 3 joints x 3 (pos, vel, acc), row-major
    int n
    double t0_s
    double dt_s

cdef class Controller:
    cdef NominalModel nom
    cdef Schedule sch
    cdef Reference ref
    cdef Diagnostics diag
    cdef double i_max
    cdef double torque_frac
    cdef bint active
    cdef long k_sub                  # substeps since activation
    cdef double last_current[3]
    cdef object _ref_keepalive
    cdef public object config
    cdef int substep(self, const Measurement* m, Command* out) noexcept nogil
    cdef int _law(self, const Measurement* m, Command* out) noexcept nogil
    cdef void _seed(self, const Measurement* m) noexcept nogil
    cdef void ref_at(self, double t, double* pos, double* vel, double* acc) noexcept nogil
