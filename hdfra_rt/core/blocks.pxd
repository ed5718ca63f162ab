# The control blocks of the paper (Xu, Sui, Wei 2025) and of the ADRC/PID baselines.
#
# Contract: every block is a params struct (frozen after validation at the Python
# boundary, see pyref.validate_*), a state struct (all that changes), and a
# `noexcept nogil` step that reads state k and writes state k+1. Scalar: one channel;
# run arrays of them per joint / mode / actuator. Outputs are state fields.
# Every step returns a BlockStatus bit set; on BLK_BAD_INPUT / BLK_BAD_OUTPUT the
# state is left exactly as it was (so the output is the last good value, 0 after
# reset). Equations, discretisation and units: docs/control_blocks.md.
#
# Timing convention of the observers (LESO2/LESO3/BESO/SMO): step(y_k, u_{k-1}) takes
# the measurement of now and the command that was applied over the interval that just
# ended; it predicts with the model, then corrects with y_k ("current" estimator, no
# one-sample delay). Call it once per sample, before computing the new command.

cdef enum BlockStatus:
    BLK_OK = 0
    BLK_BAD_INPUT = 1       # a non-finite input; nothing updated
    BLK_BAD_OUTPUT = 2      # the update gave a non-finite value; rolled back
    BLK_SATURATED = 4       # output clamped at its limit (state still updated)

# ---------------------------------------------------------------- helpers
cdef double sgn(double x) noexcept nogil                 # -1, +1; 0 and NaN pass through
cdef double sat(double x) noexcept nogil                 # clamp to [-1, 1]
cdef double clamp(double x, double lo, double hi) noexcept nogil
cdef double sig_pow(double x, double r) noexcept nogil   # |x|^r sign(x)
cdef double fhan(double x1, double x2, double r, double h0) noexcept nogil
cdef double fal(double e, double a, double delta) noexcept nogil
cdef double switch_fn(double s, double phi) noexcept nogil   # tanh(s/phi); sign if phi == 0
cdef void eso2_gains(double w, double theta, double h, double* l1, double* l2) noexcept nogil
cdef void eso3_gains(double w, double h, double* l1, double* l2, double* l3) noexcept nogil

# ---------------------------------------------------------------- TD (eq. 35-37)
ctypedef struct TDParams:
    double r            # acceleration limit [units/s^2] (Han's r, the paper's delta)
    double h            # integration step [s]
    double h0           # filter factor [s], h0 >= h (the paper's T)

ctypedef struct TDState:
    double x1           # tracked signal [units]
    double x2           # its derivative [units/s]
    double fh           # fhan of the last step = x2' estimate [units/s^2]

cdef void td_reset(TDState* st) noexcept nogil
cdef void td_seed(TDState* st, double x1, double x2) noexcept nogil
cdef int td_step(const TDParams* p, TDState* st, double v) noexcept nogil

# ---------------------------------------------------------------- linear ESOs (ADRC baseline)
ctypedef struct LESOParams:
    double omega        # observer bandwidth [rad/s]; all poles at exp(-omega h)
    double b0           # input gain [state units/s per command unit] (LESO2: v' = x3 + b0 u)
    double h            # step [s]

ctypedef struct LESO2State:   # velocity measurement v: z1 -> v, z2 -> x3
    double z1
    double z2
    double xi           # innovation z1_pred - v of the last step

ctypedef struct LESO3State:   # position measurement y: z1 -> y, z2 -> y', z3 -> x3
    double z1
    double z2
    double z3
    double xi

cdef void leso2_reset(LESO2State* st) noexcept nogil
cdef void leso2_seed(LESO2State* st, double v, double x3) noexcept nogil
cdef int leso2_step(const LESOParams* p, LESO2State* st, double v, double u) noexcept nogil
cdef void leso3_reset(LESO3State* st) noexcept nogil
cdef void leso3_seed(LESO3State* st, double y, double ydot, double x3) noexcept nogil
cdef int leso3_step(const LESOParams* p, LESO3State* st, double y, double u) noexcept nogil

# ---------------------------------------------------------------- BESO (eq. 40, interpreted)
ctypedef struct BESOParams:
    double omega0       # base bandwidth [rad/s] (Table 4: 4)
    double theta        # correction weight [-]: error poles of s^2 + 2 theta w s + theta w^2 (0.5)
    double eta          # adaptation rate [1/s] per unit of |xi|/xi_ref (0.7)
    double xi_ref       # error scale of the adaptation [units of v]
    double tau_gamma    # relaxation time of gamma [s]
    double gamma_max    # bound of gamma [-]: omega <= omega0 (1 + gamma_max)
    double b0           # input gain (v' = x3 + b0 u)
    double h            # step [s]

ctypedef struct BESOState:
    double z1           # velocity estimate [units/s]
    double z2           # lumped disturbance estimate x3 [units/s^2]
    double xi           # observation error z1_pred - v of the last step
    double gamma        # adaptive gain [-]
    double omega        # effective bandwidth omega0 (1 + gamma) [rad/s]

cdef void beso_reset(const BESOParams* p, BESOState* st) noexcept nogil
cdef void beso_seed(const BESOParams* p, BESOState* st, double v, double x3) noexcept nogil
cdef int beso_step(const BESOParams* p, BESOState* st, double v, double u) noexcept nogil

# ---------------------------------------------------------------- reaching law (eq. 41)
ctypedef struct ReachParams:
    double k1           # power term gain (0.01)
    double k2           # switching gain, scheduled by tanh(c |e'|) (0.02); 0 disables
    double k3           # error-scheduled linear gain (0.05); 0 disables
    double alpha0       # power of |s|, 0 < alpha0 < 1 (0.5)
    double beta0        # power of |e'| (0.5)
    double c            # tanh scale [s/units] (2)
    double phi          # boundary layer of the switching term [units of s]; 0 = sign(s)

ctypedef struct ReachState:
    double R            # law value; the closed loop imposes s' = -R
    double eps          # switching gain k2 tanh(c |e'|)

cdef double reach_law(const ReachParams* p, double s, double edot) noexcept nogil
cdef void reach_reset(ReachState* st) noexcept nogil
cdef int reach_step(const ReachParams* p, ReachState* st, double s, double edot) noexcept nogil

# ---------------------------------------------------------------- AFTSM-ADRC (eq. 42-47)
ctypedef struct AFTSMParams:
    double alpha        # surface gain on sig(e)^(a/b) (1)
    double beta         # surface gain on sig(e')^(p/q) (5)
    double a            # a/b > p/q (51/35)
    double b
    double p            # 1 < p/q < 2 (37/35)
    double q
    double nu_max       # |nu| limit [units/s^2]; inf = none
    ReachParams reach

ctypedef struct AFTSMState:
    double s            # sliding variable of the last step
    double nu           # virtual acceleration command (= g(x) I in the paper)
    double nu_eq        # equivalent-control part
    double R            # reaching-law part

cdef double aftsm_surface(const AFTSMParams* p, double e, double edot) noexcept nogil
cdef void aftsm_reset(AFTSMState* st) noexcept nogil
cdef int aftsm_step(const AFTSMParams* p, AFTSMState* st, double e, double edot,
                    double xdd_d, double z2) noexcept nogil

# ---------------------------------------------------------------- SMO (eq. 59-60)
ctypedef struct SMOParams:
    double A            # plant pole [1/s] of x' = -A x + C u + known + d
    double C            # input gain
    double lam          # switching injection gain [units/s] (20)
    double lam3         # disturbance adaptation gain [1/s^2] (8)
    double eps1         # boundary layer [units of x] (0.01)
    double h            # step [s]

ctypedef struct SMOState:
    double xh           # state estimate
    double dh           # disturbance estimate [units/s]
    double eo           # observation error x - xh after the step

cdef void smo_reset(SMOState* st) noexcept nogil
cdef void smo_seed(SMOState* st, double x, double d) noexcept nogil
cdef int smo_step(const SMOParams* p, SMOState* st, double x, double u, double known) noexcept nogil

# ---------------------------------------------------------------- ISMC (eq. 61-64)
ctypedef struct ISMCParams:
    double A            # plant pole [1/s]
    double C            # input gain, != 0
    double lam1         # integral gain of the surface [1/s] (15)
    double lam2         # reaching gain [units/s] (10)
    double eps2         # boundary layer [units of s1] (0.1)
    double h            # step [s]
    double u_min        # output limits (may be -inf / inf)
    double u_max
    int integral        # 1: s1 = e1 + lam1 integral(e1) (eq. 62); 0: s1 = e1 (no integral)

ctypedef struct ISMCState:
    double integ        # integral of e1 [units s]
    double e1           # xref - x
    double s1           # sliding variable
    double u            # command

cdef void ismc_reset(ISMCState* st) noexcept nogil
cdef int ismc_step(const ISMCParams* p, ISMCState* st, double xref, double xref_dot,
                   double x, double known, double dh) noexcept nogil

# ---------------------------------------------------------------- PID baseline
ctypedef struct PIDParams:
    double kp
    double ki           # [1/s] x kp units
    double kd           # [s] x kp units
    double tau_d        # derivative filter time constant [s]; 0 = raw backward difference
    double kaw          # back-calculation gain 1/T_t [1/s], kaw h <= 1; 0 = range clamp only
    double h            # step [s]
    double u_min
    double u_max

ctypedef struct PIDState:
    double integ        # integral part, in output units, kept in [u_min, u_max]
    double deriv        # filtered derivative part, in output units
    double y_prev       # last measurement
    double u            # command
    int primed          # 0 until the first step (no derivative kick)

cdef void pid_reset(PIDState* st) noexcept nogil
cdef void pid_seed(PIDState* st, double y, double u0) noexcept nogil
cdef int pid_step(const PIDParams* p, PIDState* st, double r, double y) noexcept nogil

# ---------------------------------------------------------------- NLSEF (conventional ADRC)
ctypedef struct NLSEFParams:
    double k1
    double k2
    double a1           # fal power on e1, 0 < a <= 2
    double a2           # fal power on e2
    double delta        # linear zone of fal [units of e]
    double u_max        # |u0| limit; inf = none

ctypedef struct NLSEFState:
    double u0

cdef void nlsef_reset(NLSEFState* st) noexcept nogil
cdef int nlsef_step(const NLSEFParams* p, NLSEFState* st, double e1, double e2) noexcept nogil
