# cython: language_level=3
"""Compiled control blocks: TD, BESO, LESO2/3, reaching law, AFTSM, SMO, ISMC, PID, NLSEF.

The C API (structs + `noexcept nogil` steps) is declared in blocks.pxd; this file
implements it and adds thin Python classes for tests and tools. pyref.py is the
pure-Python twin: keep the arithmetic below in the same order as there, line by line.
"""
from libc.math cimport (copysign, cos, exp, expm1, fabs, isfinite, pow, sin, sqrt,
                        tanh, INFINITY)

from hdfra_rt.core import pyref as _ref

OK = BLK_OK
BAD_INPUT = BLK_BAD_INPUT
BAD_OUTPUT = BLK_BAD_OUTPUT
SATURATED = BLK_SATURATED


# ================================================================ helpers

cdef double sgn(double x) noexcept nogil:
    # NaN and signed zeros pass through, so a NaN reaches the finite guards.
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x


cdef double sat(double x) noexcept nogil:
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


cdef double clamp(double x, double lo, double hi) noexcept nogil:
    if x > hi:
        return hi
    if x < lo:
        return lo
    return x


cdef double sig_pow(double x, double r) noexcept nogil:
    # pow() of a negative base with a fractional power is NaN: work on |x|.
    return copysign(pow(fabs(x), r), x)


cdef double fhan(double x1, double x2, double r, double h0) noexcept nogil:
    # Han's time-optimal synthesis for the discrete double integrator (paper's fst).
    cdef double d = r * h0
    cdef double d0 = h0 * d
    cdef double y = x1 + h0 * x2
    cdef double a0 = sqrt(d * d + 8.0 * r * fabs(y))
    cdef double a
    if fabs(y) > d0:
        a = x2 + 0.5 * (a0 - d) * sgn(y)
    else:
        a = x2 + y / h0
    if fabs(a) > d:
        return -r * sgn(a)
    return -r * a / d


cdef double fal(double e, double a, double delta) noexcept nogil:
    # linear zone |e| <= delta bounds the gain near 0 (fal is continuous at delta)
    if fabs(e) <= delta:
        return e / pow(delta, 1.0 - a)
    return sig_pow(e, a)


cdef double switch_fn(double s, double phi) noexcept nogil:
    # a smooth sign: the boundary layer phi trades chattering for a residual |s| ~ phi
    if phi > 0.0:
        return tanh(s / phi)
    return sgn(s)


cdef void eso2_gains(double w, double theta, double h, double* l1, double* l2) noexcept nogil:
    # Place the poles of the current-form error matrix (I - L C) Ad at z = exp(s h), s
    # the roots of s^2 + 2 theta w s + theta w^2: stable for any w h > 0. expm1 keeps
    # l1 = 1 - z1 z2 and l2 h = (1 - z1)(1 - z2) exact when w h is small.
    cdef double sig = theta * w * h
    cdef double m = theta * (theta - 1.0) * (w * h) * (w * h)
    cdef double rm, om, ex, sn, re, im
    l1[0] = -expm1(-2.0 * sig)
    if m >= 0.0:
        rm = sqrt(m)
        l2[0] = expm1(-sig + rm) * expm1(-sig - rm) / h
    else:
        om = sqrt(-m)
        ex = exp(-sig)
        sn = sin(0.5 * om)
        re = -expm1(-sig) + 2.0 * ex * sn * sn
        im = ex * sin(om)
        l2[0] = (re * re + im * im) / h


cdef void eso3_gains(double w, double h, double* l1, double* l2, double* l3) noexcept nogil:
    # triple pole at beta = exp(-w h) (Miklosovic, Radke, Gao 2006; Herbst 2013)
    cdef double om = -expm1(-w * h)
    cdef double beta = 1.0 - om
    l1[0] = -expm1(-3.0 * w * h)
    l2[0] = 1.5 * om * om * (1.0 + beta) / h
    l3[0] = om * om * om / (h * h)


# ================================================================ TD

cdef void td_reset(TDState* st) noexcept nogil:
    st.x1 = 0.0
    st.x2 = 0.0
    st.fh = 0.0


cdef void td_seed(TDState* st, double x1, double x2) noexcept nogil:
    # bumpless start: begin at the first reference sample instead of slewing from 0
    st.x1 = x1
    st.x2 = x2
    st.fh = 0.0


cdef int td_step(const TDParams* p, TDState* st, double v) noexcept nogil:
    cdef double fh, x1, x2
    if not isfinite(v):
        return BLK_BAD_INPUT
    fh = fhan(st.x1 - v, st.x2, p.r, p.h0)
    x1 = st.x1 + p.h * st.x2       # the paper's eq. 35 uses x2(k) here, not x2(k+1)
    x2 = st.x2 + p.h * fh
    if not (isfinite(fh) and isfinite(x1) and isfinite(x2)):
        return BLK_BAD_OUTPUT
    st.x1 = x1
    st.x2 = x2
    st.fh = fh
    return BLK_OK


# ================================================================ linear ESOs

cdef void leso2_reset(LESO2State* st) noexcept nogil:
    st.z1 = 0.0
    st.z2 = 0.0
    st.xi = 0.0


cdef void leso2_seed(LESO2State* st, double v, double x3) noexcept nogil:
    st.z1 = v
    st.z2 = x3
    st.xi = 0.0


cdef int leso2_step(const LESOParams* p, LESO2State* st, double v, double u) noexcept nogil:
    cdef double h = p.h
    cdef double z1p, xi, l1, l2, z1, z2
    if not (isfinite(v) and isfinite(u)):
        return BLK_BAD_INPUT
    # predict with the exact ZOH model (x3 held), then correct with the new sample
    z1p = st.z1 + h * (st.z2 + p.b0 * u)
    xi = z1p - v
    eso2_gains(p.omega, 1.0, h, &l1, &l2)
    z1 = z1p - l1 * xi
    z2 = st.z2 - l2 * xi
    if not (isfinite(z1) and isfinite(z2)):
        return BLK_BAD_OUTPUT
    st.z1 = z1
    st.z2 = z2
    st.xi = xi
    return BLK_OK


cdef void leso3_reset(LESO3State* st) noexcept nogil:
    st.z1 = 0.0
    st.z2 = 0.0
    st.z3 = 0.0
    st.xi = 0.0


cdef void leso3_seed(LESO3State* st, double y, double ydot, double x3) noexcept nogil:
    st.z1 = y
    st.z2 = ydot
    st.z3 = x3
    st.xi = 0.0


cdef int leso3_step(const LESOParams* p, LESO3State* st, double y, double u) noexcept nogil:
    cdef double h = p.h
    cdef double acc, z1p, z2p, xi, l1, l2, l3, z1, z2, z3
    if not (isfinite(y) and isfinite(u)):
        return BLK_BAD_INPUT
    acc = st.z3 + p.b0 * u
    z1p = st.z1 + h * st.z2 + 0.5 * h * h * acc
    z2p = st.z2 + h * acc
    xi = z1p - y
    eso3_gains(p.omega, h, &l1, &l2, &l3)
    z1 = z1p - l1 * xi
    z2 = z2p - l2 * xi
    z3 = st.z3 - l3 * xi
    if not (isfinite(z1) and isfinite(z2) and isfinite(z3)):
        return BLK_BAD_OUTPUT
    st.z1 = z1
    st.z2 = z2
    st.z3 = z3
    st.xi = xi
    return BLK_OK


# ================================================================ BESO

cdef void beso_reset(const BESOParams* p, BESOState* st) noexcept nogil:
    st.z1 = 0.0
    st.z2 = 0.0
    st.xi = 0.0
    st.gamma = 0.0
    st.omega = p.omega0


cdef void beso_seed(const BESOParams* p, BESOState* st, double v, double x3) noexcept nogil:
    beso_reset(p, st)
    st.z1 = v
    st.z2 = x3


cdef int beso_step(const BESOParams* p, BESOState* st, double v, double u) noexcept nogil:
    cdef double h = p.h
    cdef double z1p, xi, lag, g, w, l1, l2, z1, z2
    if not (isfinite(v) and isfinite(u)):
        return BLK_BAD_INPUT
    z1p = st.z1 + h * (st.z2 + p.b0 * u)
    xi = z1p - v
    # gamma' = eta |xi|/xi_ref - gamma/tau_gamma, integrated exactly with xi held: the
    # bandwidth rises while the error is large and relaxes to omega0 when it is small
    lag = -expm1(-h / p.tau_gamma)
    g = st.gamma + (p.eta * p.tau_gamma * fabs(xi) / p.xi_ref - st.gamma) * lag
    g = clamp(g, 0.0, p.gamma_max)
    w = p.omega0 * (1.0 + g)
    eso2_gains(w, p.theta, h, &l1, &l2)
    z1 = z1p - l1 * xi
    z2 = st.z2 - l2 * xi
    if not (isfinite(z1) and isfinite(z2) and isfinite(g)):
        return BLK_BAD_OUTPUT
    st.z1 = z1
    st.z2 = z2
    st.xi = xi
    st.gamma = g
    st.omega = w
    return BLK_OK


# ================================================================ reaching law

cdef double reach_law(const ReachParams* p, double s, double edot) noexcept nogil:
    # every term has the sign of s, so s' = -R reaches faster than the power term alone
    cdef double ade = fabs(edot)
    cdef double eps = p.k2 * tanh(p.c * ade)
    return (p.k1 * sig_pow(s, p.alpha0)
            + eps * switch_fn(s, p.phi)
            + p.k3 * pow(ade, p.beta0) * s)


cdef void reach_reset(ReachState* st) noexcept nogil:
    st.R = 0.0
    st.eps = 0.0


cdef int reach_step(const ReachParams* p, ReachState* st, double s, double edot) noexcept nogil:
    cdef double R, eps
    if not (isfinite(s) and isfinite(edot)):
        return BLK_BAD_INPUT
    R = reach_law(p, s, edot)
    eps = p.k2 * tanh(p.c * fabs(edot))
    if not isfinite(R):
        return BLK_BAD_OUTPUT
    st.R = R
    st.eps = eps
    return BLK_OK


# ================================================================ AFTSM

cdef double aftsm_surface(const AFTSMParams* p, double e, double edot) noexcept nogil:
    return e + p.alpha * sig_pow(e, p.a / p.b) + p.beta * sig_pow(edot, p.p / p.q)


cdef void aftsm_reset(AFTSMState* st) noexcept nogil:
    st.s = 0.0
    st.nu = 0.0
    st.nu_eq = 0.0
    st.R = 0.0


cdef int aftsm_step(const AFTSMParams* p, AFTSMState* st, double e, double edot,
                    double xdd_d, double z2) noexcept nogil:
    cdef double ab = p.a / p.b
    cdef double pq = p.p / p.q
    cdef double s, gain, nu_eq, R, nu
    cdef int status = BLK_OK
    if not (isfinite(e) and isfinite(edot) and isfinite(xdd_d) and isfinite(z2)):
        return BLK_BAD_INPUT
    s = aftsm_surface(p, e, edot)
    # |e|^(a/b - 1) has a positive exponent (a/b > 1): finite at e = 0
    gain = 1.0 + p.alpha * ab * pow(fabs(e), ab - 1.0)
    # sig(e')^(2 - p/q), never |e'|^(1 - p/q): finite at e' = 0
    nu_eq = xdd_d - z2 + (p.q / (p.beta * p.p)) * sig_pow(edot, 2.0 - pq) * gain
    R = reach_law(&p.reach, s, edot)
    nu = nu_eq + R
    if not (isfinite(s) and isfinite(nu_eq) and isfinite(R) and isfinite(nu)):
        return BLK_BAD_OUTPUT
    if fabs(nu) > p.nu_max:
        nu = copysign(p.nu_max, nu)
        status = BLK_SATURATED
    st.s = s
    st.nu = nu
    st.nu_eq = nu_eq
    st.R = R
    return status


# ================================================================ SMO

cdef void smo_reset(SMOState* st) noexcept nogil:
    st.xh = 0.0
    st.dh = 0.0
    st.eo = 0.0


cdef void smo_seed(SMOState* st, double x, double d) noexcept nogil:
    st.xh = x
    st.dh = d
    st.eo = 0.0


cdef int smo_step(const SMOParams* p, SMOState* st, double x, double u, double known) noexcept nogil:
    cdef double A = p.A
    cdef double h = p.h
    cdef double ea, g, xp, r, lg, eo, xh, dh
    if not (isfinite(x) and isfinite(u) and isfinite(known)):
        return BLK_BAD_INPUT
    # -A x exactly (exponential), so a stiff A (1e3 1/s at h = 1 ms) is harmless
    ea = exp(-A * h)
    if A == 0.0:
        g = h
    else:
        g = -expm1(-A * h) / A
    xp = ea * st.xh + g * (p.C * u + known + st.dh)
    # the injection lam sat(eo/eps1) is taken at the end of the step (implicit, as in
    # Acary-Brogliato): solve eo = r - g lam sat(eo/eps1); f(eo) is monotone, so the
    # solution is unique, and it cannot overshoot (no numerical chattering)
    r = x - xp
    lg = g * p.lam
    if fabs(r) <= p.eps1 + lg:
        eo = r * p.eps1 / (p.eps1 + lg)
    else:
        eo = r - lg * sgn(r)
    xh = x - eo
    dh = st.dh + h * p.lam3 * eo
    if not (isfinite(xh) and isfinite(dh) and isfinite(eo)):
        return BLK_BAD_OUTPUT
    st.xh = xh
    st.dh = dh
    st.eo = eo
    return BLK_OK


# ================================================================ ISMC

cdef void ismc_reset(ISMCState* st) noexcept nogil:
    st.integ = 0.0
    st.e1 = 0.0
    st.s1 = 0.0
    st.u = 0.0


cdef inline double _ismc_law(const ISMCParams* p, double e1, double integ, double xref_dot,
                             double x, double known, double dh, double* s1) noexcept nogil:
    # from s1' = -lam2 sat(s1/eps2) with the observer's dh in place of d (eq. 64)
    s1[0] = e1 + p.lam1 * integ
    return (xref_dot + p.A * x - known + p.lam1 * e1 + p.lam2 * sat(s1[0] / p.eps2) - dh) / p.C


cdef int ismc_step(const ISMCParams* p, ISMCState* st, double xref, double xref_dot,
                   double x, double known, double dh) noexcept nogil:
    cdef double e1, integ, s1, u_raw, push
    cdef int status = BLK_OK
    if not (isfinite(xref) and isfinite(xref_dot) and isfinite(x) and isfinite(known)
            and isfinite(dh)):
        return BLK_BAD_INPUT
    e1 = xref - x
    if p.integral:
        integ = st.integ + p.h * e1
    else:
        integ = 0.0
    u_raw = _ismc_law(p, e1, integ, xref_dot, x, known, dh, &s1)
    if u_raw > p.u_max or u_raw < p.u_min:
        status = BLK_SATURATED
        # conditional integration: freeze when integrating e1 would push u further out
        push = sgn(p.C) * e1
        if (u_raw > p.u_max and push > 0.0) or (u_raw < p.u_min and push < 0.0):
            integ = st.integ
            u_raw = _ismc_law(p, e1, integ, xref_dot, x, known, dh, &s1)
    if not (isfinite(integ) and isfinite(s1) and isfinite(u_raw)):
        return BLK_BAD_OUTPUT
    st.integ = integ
    st.e1 = e1
    st.s1 = s1
    st.u = clamp(u_raw, p.u_min, p.u_max)
    return status


# ================================================================ PID

cdef void pid_reset(PIDState* st) noexcept nogil:
    st.integ = 0.0
    st.deriv = 0.0
    st.y_prev = 0.0
    st.u = 0.0
    st.primed = 0


cdef void pid_seed(PIDState* st, double y, double u0) noexcept nogil:
    # bumpless: the integral carries the command in use, the derivative starts at y
    st.integ = u0
    st.deriv = 0.0
    st.y_prev = y
    st.u = u0
    st.primed = 1


cdef int pid_step(const PIDParams* p, PIDState* st, double r, double y) noexcept nogil:
    cdef double y_prev, e, deriv, u_raw, u, integ
    if not (isfinite(r) and isfinite(y)):
        return BLK_BAD_INPUT
    y_prev = st.y_prev if st.primed else y
    e = r - y
    # -kd s/(tau_d s + 1) applied to y (not e: no kick on setpoint steps), backward Euler
    deriv = (p.tau_d * st.deriv - p.kd * (y - y_prev)) / (p.tau_d + p.h)
    u_raw = p.kp * e + st.integ + deriv
    u = clamp(u_raw, p.u_min, p.u_max)
    # back-calculation: bleed the integral by kaw (u - u_raw) while saturated; then keep
    # it in the output range: at rest u = integ, and with a large kp the back-calculation
    # alone would wind it the other way (towards u_lim - kp e)
    integ = st.integ + p.h * (p.ki * e + p.kaw * (u - u_raw))
    integ = clamp(integ, p.u_min, p.u_max)
    if not (isfinite(deriv) and isfinite(u_raw) and isfinite(integ)):
        return BLK_BAD_OUTPUT
    st.integ = integ
    st.deriv = deriv
    st.y_prev = y
    st.u = u
    st.primed = 1
    return BLK_SATURATED if u != u_raw else BLK_OK


# ================================================================ NLSEF

cdef void nlsef_reset(NLSEFState* st) noexcept nogil:
    st.u0 = 0.0


cdef int nlsef_step(const NLSEFParams* p, NLSEFState* st, double e1, double e2) noexcept nogil:
    cdef double u_raw, u
    if not (isfinite(e1) and isfinite(e2)):
        return BLK_BAD_INPUT
    u_raw = p.k1 * fal(e1, p.a1, p.delta) + p.k2 * fal(e2, p.a2, p.delta)
    if not isfinite(u_raw):
        return BLK_BAD_OUTPUT
    u = clamp(u_raw, -p.u_max, p.u_max)
    st.u0 = u
    return BLK_SATURATED if u != u_raw else BLK_OK


# ================================================================ Python face (tests, tools)
# Same constructor signatures, methods and attribute names as the classes of pyref.py.
# Parameters are validated by pyref.validate_* (ValueError naming the parameter).

def py_sig_pow(double x, double r):
    return sig_pow(x, r)


def py_sat(double x):
    return sat(x)


def py_sgn(double x):
    return sgn(x)


def py_fhan(double x1, double x2, double r, double h0):
    return fhan(x1, x2, r, h0)


def py_fal(double e, double a, double delta):
    return fal(e, a, delta)


def py_switch_fn(double s, double phi):
    return switch_fn(s, phi)


def py_eso2_gains(double w, double theta, double h):
    cdef double l1, l2
    eso2_gains(w, theta, h, &l1, &l2)
    return l1, l2


def py_eso3_gains(double w, double h):
    cdef double l1, l2, l3
    eso3_gains(w, h, &l1, &l2, &l3)
    return l1, l2, l3


def py_reach_law(double k1, double k2, double k3, double alpha0, double beta0, double c,
                 double phi, double s, double edot):
    cdef ReachParams p
    p.k1 = k1; p.k2 = k2; p.k3 = k3; p.alpha0 = alpha0; p.beta0 = beta0; p.c = c; p.phi = phi
    return reach_law(&p, s, edot)


cdef class TD:
    cdef TDParams p
    cdef TDState st
    cdef public int status

    def __init__(self, r, h, h0=None):
        v = _ref.validate_td(r, h, h0)
        self.p.r = v["r"]; self.p.h = v["h"]; self.p.h0 = v["h0"]
        self.reset()

    def reset(self):
        td_reset(&self.st)
        self.status = BLK_OK

    def seed(self, double x1, double x2=0.0):
        td_seed(&self.st, x1, x2)

    def step(self, double v):
        self.status = td_step(&self.p, &self.st, v)
        return self.st.x1

    def run(self, const double[::1] v, double[::1] x1, double[::1] x2, double[::1] fh):
        """Whole-array loop without the GIL (benchmarks); returns the OR of statuses."""
        cdef Py_ssize_t i, n = v.shape[0]
        cdef int acc = 0
        if x1.shape[0] < n or x2.shape[0] < n or fh.shape[0] < n:
            raise ValueError("TD.run: output arrays shorter than v")
        with nogil:
            for i in range(n):
                acc |= td_step(&self.p, &self.st, v[i])
                x1[i] = self.st.x1
                x2[i] = self.st.x2
                fh[i] = self.st.fh
        self.status = acc
        return acc

    @property
    def x1(self): return self.st.x1
    @property
    def x2(self): return self.st.x2
    @property
    def fh(self): return self.st.fh
    @property
    def r(self): return self.p.r
    @property
    def h(self): return self.p.h
    @property
    def h0(self): return self.p.h0

    def state(self):
        return dict(x1=self.st.x1, x2=self.st.x2, fh=self.st.fh)


cdef class LESO2:
    cdef LESOParams p
    cdef LESO2State st
    cdef public int status

    def __init__(self, omega, b0, h):
        v = _ref.validate_leso(omega, b0, h, "LESO2")
        self.p.omega = v["omega"]; self.p.b0 = v["b0"]; self.p.h = v["h"]
        self.reset()

    def reset(self):
        leso2_reset(&self.st)
        self.status = BLK_OK

    def seed(self, double v, double x3=0.0):
        leso2_seed(&self.st, v, x3)

    def step(self, double v, double u):
        self.status = leso2_step(&self.p, &self.st, v, u)
        return self.st.z2

    @property
    def z1(self): return self.st.z1
    @property
    def z2(self): return self.st.z2
    @property
    def xi(self): return self.st.xi

    def state(self):
        return dict(z1=self.st.z1, z2=self.st.z2, xi=self.st.xi)


cdef class LESO3:
    cdef LESOParams p
    cdef LESO3State st
    cdef public int status

    def __init__(self, omega, b0, h):
        v = _ref.validate_leso(omega, b0, h, "LESO3")
        self.p.omega = v["omega"]; self.p.b0 = v["b0"]; self.p.h = v["h"]
        self.reset()

    def reset(self):
        leso3_reset(&self.st)
        self.status = BLK_OK

    def seed(self, double y, double ydot=0.0, double x3=0.0):
        leso3_seed(&self.st, y, ydot, x3)

    def step(self, double y, double u):
        self.status = leso3_step(&self.p, &self.st, y, u)
        return self.st.z3

    @property
    def z1(self): return self.st.z1
    @property
    def z2(self): return self.st.z2
    @property
    def z3(self): return self.st.z3
    @property
    def xi(self): return self.st.xi

    def state(self):
        return dict(z1=self.st.z1, z2=self.st.z2, z3=self.st.z3, xi=self.st.xi)


cdef class BESO:
    cdef BESOParams p
    cdef BESOState st
    cdef public int status

    def __init__(self, omega0, theta, eta, xi_ref, tau_gamma, gamma_max, b0, h):
        v = _ref.validate_beso(omega0, theta, eta, xi_ref, tau_gamma, gamma_max, b0, h)
        self.p.omega0 = v["omega0"]; self.p.theta = v["theta"]; self.p.eta = v["eta"]
        self.p.xi_ref = v["xi_ref"]; self.p.tau_gamma = v["tau_gamma"]
        self.p.gamma_max = v["gamma_max"]; self.p.b0 = v["b0"]; self.p.h = v["h"]
        self.reset()

    def reset(self):
        beso_reset(&self.p, &self.st)
        self.status = BLK_OK

    def seed(self, double v, double x3=0.0):
        beso_seed(&self.p, &self.st, v, x3)

    def step(self, double v, double u):
        self.status = beso_step(&self.p, &self.st, v, u)
        return self.st.z2

    @property
    def z1(self): return self.st.z1
    @property
    def z2(self): return self.st.z2
    @property
    def xi(self): return self.st.xi
    @property
    def gamma(self): return self.st.gamma
    @property
    def omega(self): return self.st.omega
    @property
    def omega0(self): return self.p.omega0

    def state(self):
        return dict(z1=self.st.z1, z2=self.st.z2, xi=self.st.xi, gamma=self.st.gamma,
                    omega=self.st.omega)


cdef void _fill_reach(ReachParams* p, dict v):
    p.k1 = v["k1"]; p.k2 = v["k2"]; p.k3 = v["k3"]; p.alpha0 = v["alpha0"]
    p.beta0 = v["beta0"]; p.c = v["c"]; p.phi = v["phi"]


cdef class ReachingLaw:
    cdef ReachParams p
    cdef ReachState st
    cdef public int status

    def __init__(self, k1, k2, k3, alpha0, beta0, c, phi):
        _fill_reach(&self.p, _ref.validate_reach(k1, k2, k3, alpha0, beta0, c, phi))
        self.reset()

    def reset(self):
        reach_reset(&self.st)
        self.status = BLK_OK

    def step(self, double s, double edot):
        self.status = reach_step(&self.p, &self.st, s, edot)
        return self.st.R

    @property
    def R(self): return self.st.R
    @property
    def eps(self): return self.st.eps

    def state(self):
        return dict(R=self.st.R, eps=self.st.eps)


cdef class AFTSM:
    cdef AFTSMParams p
    cdef AFTSMState st
    cdef public int status

    def __init__(self, alpha, beta, a, b, p, q, k1, k2, k3, alpha0, beta0, c, phi,
                 nu_max=INFINITY):
        v = _ref.validate_aftsm(alpha, beta, a, b, p, q, nu_max)
        self.p.alpha = v["alpha"]; self.p.beta = v["beta"]; self.p.a = v["a"]
        self.p.b = v["b"]; self.p.p = v["p"]; self.p.q = v["q"]; self.p.nu_max = v["nu_max"]
        _fill_reach(&self.p.reach, _ref.validate_reach(k1, k2, k3, alpha0, beta0, c, phi))
        self.reset()

    def reset(self):
        aftsm_reset(&self.st)
        self.status = BLK_OK

    def surface(self, double e, double edot):
        return aftsm_surface(&self.p, e, edot)

    def step(self, double e, double edot, double xdd_d, double z2):
        self.status = aftsm_step(&self.p, &self.st, e, edot, xdd_d, z2)
        return self.st.nu

    @property
    def s(self): return self.st.s
    @property
    def nu(self): return self.st.nu
    @property
    def nu_eq(self): return self.st.nu_eq
    @property
    def R(self): return self.st.R

    def state(self):
        return dict(s=self.st.s, nu=self.st.nu, nu_eq=self.st.nu_eq, R=self.st.R)


cdef class SMO:
    cdef SMOParams p
    cdef SMOState st
    cdef public int status

    def __init__(self, A, C, lam, lam3, eps1, h):
        v = _ref.validate_smo(A, C, lam, lam3, eps1, h)
        self.p.A = v["A"]; self.p.C = v["C"]; self.p.lam = v["lam"]; self.p.lam3 = v["lam3"]
        self.p.eps1 = v["eps1"]; self.p.h = v["h"]
        self.reset()

    def reset(self):
        smo_reset(&self.st)
        self.status = BLK_OK

    def seed(self, double x, double d=0.0):
        smo_seed(&self.st, x, d)

    def step(self, double x, double u, double known=0.0):
        self.status = smo_step(&self.p, &self.st, x, u, known)
        return self.st.dh

    @property
    def xh(self): return self.st.xh
    @property
    def dh(self): return self.st.dh
    @property
    def eo(self): return self.st.eo

    def state(self):
        return dict(xh=self.st.xh, dh=self.st.dh, eo=self.st.eo)


cdef class ISMC:
    cdef ISMCParams p
    cdef ISMCState st
    cdef public int status

    def __init__(self, A, C, lam1, lam2, eps2, h, u_min=-INFINITY, u_max=INFINITY, bint integral=True):
        v = _ref.validate_ismc(A, C, lam1, lam2, eps2, h, u_min, u_max)
        self.p.A = v["A"]; self.p.C = v["C"]; self.p.lam1 = v["lam1"]; self.p.lam2 = v["lam2"]
        self.p.eps2 = v["eps2"]; self.p.h = v["h"]
        self.p.u_min = v["u_min"]; self.p.u_max = v["u_max"]
        self.p.integral = 1 if integral else 0
        self.reset()

    def reset(self):
        ismc_reset(&self.st)
        self.status = BLK_OK

    def step(self, double xref, double xref_dot, double x, double known=0.0, double dh=0.0):
        self.status = ismc_step(&self.p, &self.st, xref, xref_dot, x, known, dh)
        return self.st.u

    @property
    def integ(self): return self.st.integ
    @property
    def e1(self): return self.st.e1
    @property
    def s1(self): return self.st.s1
    @property
    def u(self): return self.st.u

    def state(self):
        return dict(integ=self.st.integ, e1=self.st.e1, s1=self.st.s1, u=self.st.u)


cdef class PID:
    cdef PIDParams p
    cdef PIDState st
    cdef public int status

    def __init__(self, kp, ki, kd, tau_d, kaw, h, u_min=-INFINITY, u_max=INFINITY):
        v = _ref.validate_pid(kp, ki, kd, tau_d, kaw, h, u_min, u_max)
        self.p.kp = v["kp"]; self.p.ki = v["ki"]; self.p.kd = v["kd"]
        self.p.tau_d = v["tau_d"]; self.p.kaw = v["kaw"]; self.p.h = v["h"]
        self.p.u_min = v["u_min"]; self.p.u_max = v["u_max"]
        self.reset()

    def reset(self):
        pid_reset(&self.st)
        self.status = BLK_OK

    def seed(self, double y, double u0=0.0):
        pid_seed(&self.st, y, u0)

    def step(self, double r, double y):
        self.status = pid_step(&self.p, &self.st, r, y)
        return self.st.u

    @property
    def integ(self): return self.st.integ
    @property
    def deriv(self): return self.st.deriv
    @property
    def y_prev(self): return self.st.y_prev
    @property
    def u(self): return self.st.u
    @property
    def primed(self): return self.st.primed

    def state(self):
        return dict(integ=self.st.integ, deriv=self.st.deriv, y_prev=self.st.y_prev,
                    u=self.st.u, primed=self.st.primed)


cdef class NLSEF:
    cdef NLSEFParams p
    cdef NLSEFState st
    cdef public int status

    def __init__(self, k1, k2, a1, a2, delta, u_max=INFINITY):
        v = _ref.validate_nlsef(k1, k2, a1, a2, delta, u_max)
        self.p.k1 = v["k1"]; self.p.k2 = v["k2"]; self.p.a1 = v["a1"]; self.p.a2 = v["a2"]
        self.p.delta = v["delta"]; self.p.u_max = v["u_max"]
        self.reset()

    def reset(self):
        nlsef_reset(&self.st)
        self.status = BLK_OK

    def step(self, double e1, double e2):
        self.status = nlsef_step(&self.p, &self.st, e1, e2)
        return self.st.u0

    @property
    def u0(self): return self.st.u0

    def state(self):
        return dict(u0=self.st.u0)
