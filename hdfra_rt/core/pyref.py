"""Pure-Python twin of every block in ``blocks.pyx``: same algorithm, same numbers.

Two uses: the golden reference of the tests (compiled and Python agree to 1e-12), and
the plain-Python side of the lead's speed benchmark. Only floats and ``math``.

It is also the single home of parameter validation (``validate_*``): the compiled
wrappers call these, so both twins accept exactly the same parameters and a bound is
written once. Equations and interpretations: docs/control_blocks.md.

Rules that keep the twins bit-identical: the operation order below mirrors the C code
line by line, and every libm call that can overflow in Python (``math.pow``,
``math.exp``) goes through a wrapper that returns inf like C does instead of raising.
"""
import math

# status bits returned by every step (mirror of BlockStatus in blocks.pxd)
OK = 0
BAD_INPUT = 1  # a non-finite input: state untouched, output = last good value
BAD_OUTPUT = 2  # the update produced a non-finite value: state rolled back
SATURATED = 4  # the output was clamped at a limit

INF = math.inf


# ---------------------------------------------------------------- helpers


def _pow(x, r):
    # C's pow returns inf on overflow; math.pow raises instead.
    try:
        return math.pow(x, r)
    except OverflowError:
        return INF


def _exp(x):
    try:
        return math.exp(x)
    except OverflowError:
        return INF


def _finite(*xs):
    for x in xs:
        if not math.isfinite(x):
            return False
    return True


def sgn(x):
    # NaN and signed zeros pass through, so a NaN reaches the finite guards.
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x


def sat(x):
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


def clamp(x, lo, hi):
    if x > hi:
        return hi
    if x < lo:
        return lo
    return x


def sig_pow(x, r):
    """sig(x)^r = |x|^r sign(x); defined for negative bases, unlike pow."""
    return math.copysign(_pow(abs(x), r), x)


def fhan(x1, x2, r, h0):
    """Han's time-optimal synthesis function (the paper's fst), branch form."""
    d = r * h0
    d0 = h0 * d
    y = x1 + h0 * x2
    a0 = math.sqrt(d * d + 8.0 * r * abs(y))
    if abs(y) > d0:
        a = x2 + 0.5 * (a0 - d) * sgn(y)
    else:
        a = x2 + y / h0
    if abs(a) > d:
        return -r * sgn(a)
    return -r * a / d


def fal(e, a, delta):
    """Han's fal: linear inside |e| <= delta, power law |e|^a outside (continuous)."""
    if abs(e) <= delta:
        return e / _pow(delta, 1.0 - a)
    return sig_pow(e, a)


def switch_fn(s, phi):
    """Smoothed sign: tanh(s/phi) with boundary layer phi; the exact sign if phi == 0."""
    if phi > 0.0:
        return math.tanh(s / phi)
    return sgn(s)


def eso2_gains(w, theta, h):
    """Gains (l1, l2) of the 2-state current-form discrete ESO.

    The error matrix (I - L C) Ad gets the poles exp(s_i h), s_i the roots of
    s^2 + 2 theta w s + theta w^2 (theta = 1: the double pole -w of the bandwidth
    ESO). Written with expm1 so nothing cancels when w h is small:
    l1 = 1 - z1 z2, l2 h = (1 - z1)(1 - z2).
    """
    sig = theta * w * h
    m = theta * (theta - 1.0) * (w * h) * (w * h)
    l1 = -math.expm1(-2.0 * sig)
    if m >= 0.0:
        rm = math.sqrt(m)
        l2 = math.expm1(-sig + rm) * math.expm1(-sig - rm) / h
    else:
        om = math.sqrt(-m)
        ex = math.exp(-sig)
        sn = math.sin(0.5 * om)
        re = -math.expm1(-sig) + 2.0 * ex * sn * sn
        im = ex * math.sin(om)
        l2 = (re * re + im * im) / h
    return l1, l2


def eso3_gains(w, h):
    """Gains of the 3-state current-form discrete ESO, triple pole exp(-w h)
    (Miklosovic, Radke, Gao 2006; Herbst 2013)."""
    om = -math.expm1(-w * h)  # 1 - beta
    beta = 1.0 - om
    l1 = -math.expm1(-3.0 * w * h)
    l2 = 1.5 * om * om * (1.0 + beta) / h
    l3 = om * om * om / (h * h)
    return l1, l2, l3


# ---------------------------------------------------------------- validation


def _num(block, name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{block}: {name} must be a number (got {value!r})") from None
    if math.isnan(v):
        raise ValueError(f"{block}: {name} must not be NaN")
    return v


def _check(block, name, value, lo=None, hi=None, lo_open=True, hi_open=True, allow_inf=False):
    """Return float(value) if it lies in the interval, else raise ValueError naming it."""
    v = _num(block, name, value)
    if not allow_inf and not math.isfinite(v):
        raise ValueError(f"{block}: {name} must be finite (got {v!r})")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ValueError(f"{block}: {name} must be {'>' if lo_open else '>='} {lo} (got {v!r})")
    if hi is not None and (v >= hi if hi_open else v > hi):
        raise ValueError(f"{block}: {name} must be {'<' if hi_open else '<='} {hi} (got {v!r})")
    return v


def validate_td(r, h, h0=None):
    r = _check("TD", "r", r, lo=0.0)
    h = _check("TD", "h", h, lo=0.0)
    h0 = h if h0 is None else _check("TD", "h0", h0, lo=0.0)
    if h0 < h:
        raise ValueError(f"TD: h0 must be >= h = {h!r} (got {h0!r})")
    return dict(r=r, h=h, h0=h0)


def validate_leso(omega, b0, h, block="LESO"):
    return dict(
        omega=_check(block, "omega", omega, lo=0.0),
        b0=_check(block, "b0", b0),
        h=_check(block, "h", h, lo=0.0),
    )


def validate_beso(omega0, theta, eta, xi_ref, tau_gamma, gamma_max, b0, h):
    return dict(
        omega0=_check("BESO", "omega0", omega0, lo=0.0),
        theta=_check("BESO", "theta", theta, lo=0.0),
        eta=_check("BESO", "eta", eta, lo=0.0, lo_open=False),
        xi_ref=_check("BESO", "xi_ref", xi_ref, lo=0.0),
        tau_gamma=_check("BESO", "tau_gamma", tau_gamma, lo=0.0),
        gamma_max=_check("BESO", "gamma_max", gamma_max, lo=0.0, lo_open=False),
        b0=_check("BESO", "b0", b0),
        h=_check("BESO", "h", h, lo=0.0),
    )


def validate_reach(k1, k2, k3, alpha0, beta0, c, phi):
    return dict(
        k1=_check("reaching law", "k1", k1, lo=0.0),
        k2=_check("reaching law", "k2", k2, lo=0.0, lo_open=False),
        k3=_check("reaching law", "k3", k3, lo=0.0, lo_open=False),
        alpha0=_check("reaching law", "alpha0", alpha0, lo=0.0, hi=1.0),
        beta0=_check("reaching law", "beta0", beta0, lo=0.0),
        c=_check("reaching law", "c", c, lo=0.0),
        phi=_check("reaching law", "phi", phi, lo=0.0, lo_open=False),
    )


def validate_aftsm(alpha, beta, a, b, p, q, nu_max=INF):
    blk = "AFTSM"
    out = dict(
        alpha=_check(blk, "alpha", alpha, lo=0.0, lo_open=False),
        beta=_check(blk, "beta", beta, lo=0.0),
        a=_check(blk, "a", a, lo=0.0),
        b=_check(blk, "b", b, lo=0.0),
        p=_check(blk, "p", p, lo=0.0),
        q=_check(blk, "q", q, lo=0.0),
        nu_max=_check(blk, "nu_max", nu_max, lo=0.0, allow_inf=True),
    )
    pq = out["p"] / out["q"]
    ab = out["a"] / out["b"]
    if not 1.0 < pq < 2.0:
        raise ValueError(f"{blk}: p/q must satisfy 1 < p/q < 2 (got {pq!r})")
    if not ab > pq:
        raise ValueError(f"{blk}: a/b must be > p/q = {pq!r} (got {ab!r})")
    return out


def validate_smo(A, C, lam, lam3, eps1, h):
    return dict(
        A=_check("SMO", "A", A),
        C=_check("SMO", "C", C),
        lam=_check("SMO", "lam", lam, lo=0.0, lo_open=False),
        lam3=_check("SMO", "lam3", lam3, lo=0.0, lo_open=False),
        eps1=_check("SMO", "eps1", eps1, lo=0.0),
        h=_check("SMO", "h", h, lo=0.0),
    )


def _limits(block, u_min, u_max):
    lo = _check(block, "u_min", u_min, allow_inf=True)
    hi = _check(block, "u_max", u_max, allow_inf=True)
    if not lo < hi:
        raise ValueError(f"{block}: u_min must be < u_max (got {lo!r} >= {hi!r})")
    return lo, hi


def validate_ismc(A, C, lam1, lam2, eps2, h, u_min=-INF, u_max=INF):
    C = _check("ISMC", "C", C)
    if C == 0.0:
        raise ValueError("ISMC: C must be != 0 (the control law divides by it)")
    lo, hi = _limits("ISMC", u_min, u_max)
    return dict(
        A=_check("ISMC", "A", A),
        C=C,
        lam1=_check("ISMC", "lam1", lam1, lo=0.0, lo_open=False),
        lam2=_check("ISMC", "lam2", lam2, lo=0.0, lo_open=False),
        eps2=_check("ISMC", "eps2", eps2, lo=0.0),
        h=_check("ISMC", "h", h, lo=0.0),
        u_min=lo,
        u_max=hi,
    )


def validate_pid(kp, ki, kd, tau_d, kaw, h, u_min=-INF, u_max=INF):
    h = _check("PID", "h", h, lo=0.0)
    kaw = _check("PID", "kaw", kaw, lo=0.0, lo_open=False)
    if kaw * h > 1.0:
        raise ValueError(f"PID: kaw must be <= 1/h = {1.0 / h!r} (got {kaw!r})")
    lo, hi = _limits("PID", u_min, u_max)
    return dict(
        kp=_check("PID", "kp", kp, lo=0.0, lo_open=False),
        ki=_check("PID", "ki", ki, lo=0.0, lo_open=False),
        kd=_check("PID", "kd", kd, lo=0.0, lo_open=False),
        tau_d=_check("PID", "tau_d", tau_d, lo=0.0, lo_open=False),
        kaw=kaw,
        h=h,
        u_min=lo,
        u_max=hi,
    )


def validate_nlsef(k1, k2, a1, a2, delta, u_max=INF):
    return dict(
        k1=_check("NLSEF", "k1", k1, lo=0.0, lo_open=False),
        k2=_check("NLSEF", "k2", k2, lo=0.0, lo_open=False),
        a1=_check("NLSEF", "a1", a1, lo=0.0, hi=2.0, hi_open=False),
        a2=_check("NLSEF", "a2", a2, lo=0.0, hi=2.0, hi_open=False),
        delta=_check("NLSEF", "delta", delta, lo=0.0),
        u_max=_check("NLSEF", "u_max", u_max, lo=0.0, allow_inf=True),
    )


# ---------------------------------------------------------------- blocks


class _Block:
    """Common Python face: params frozen at construction, state() for comparisons."""

    _fields = ()

    def state(self):
        return {k: getattr(self, k) for k in self._fields}


class TD(_Block):
    """Tracking differentiator (eq. 35-37): x1 -> v, x2 -> v', fh -> v''."""

    _fields = ("x1", "x2", "fh")

    def __init__(self, r, h, h0=None):
        self.__dict__.update(validate_td(r, h, h0))
        self.reset()

    def reset(self):
        self.x1 = self.x2 = self.fh = 0.0
        self.status = OK

    def seed(self, x1, x2=0.0):
        self.x1, self.x2, self.fh = float(x1), float(x2), 0.0

    def step(self, v):
        if not _finite(v):
            self.status = BAD_INPUT
            return self.x1
        fh = fhan(self.x1 - v, self.x2, self.r, self.h0)
        x1 = self.x1 + self.h * self.x2
        x2 = self.x2 + self.h * fh
        if not _finite(fh, x1, x2):
            self.status = BAD_OUTPUT
            return self.x1
        self.x1, self.x2, self.fh = x1, x2, fh
        self.status = OK
        return x1


class LESO2(_Block):
    """Linear ESO on a measured velocity: v' = x3 + b0 u. z1 -> v, z2 -> x3."""

    _fields = ("z1", "z2", "xi")

    def __init__(self, omega, b0, h):
        self.__dict__.update(validate_leso(omega, b0, h, "LESO2"))
        self.reset()

    def reset(self):
        self.z1 = self.z2 = self.xi = 0.0
        self.status = OK

    def seed(self, v, x3=0.0):
        self.z1, self.z2, self.xi = float(v), float(x3), 0.0

    def step(self, v, u):
        if not _finite(v, u):
            self.status = BAD_INPUT
            return self.z2
        h = self.h
        z1p = self.z1 + h * (self.z2 + self.b0 * u)
        xi = z1p - v
        l1, l2 = eso2_gains(self.omega, 1.0, h)
        z1 = z1p - l1 * xi
        z2 = self.z2 - l2 * xi
        if not _finite(z1, z2):
            self.status = BAD_OUTPUT
            return self.z2
        self.z1, self.z2, self.xi = z1, z2, xi
        self.status = OK
        return z2


class LESO3(_Block):
    """Linear ESO on a measured position: y'' = x3 + b0 u. z1 -> y, z2 -> y', z3 -> x3."""

    _fields = ("z1", "z2", "z3", "xi")

    def __init__(self, omega, b0, h):
        self.__dict__.update(validate_leso(omega, b0, h, "LESO3"))
        self.reset()

    def reset(self):
        self.z1 = self.z2 = self.z3 = self.xi = 0.0
        self.status = OK

    def seed(self, y, ydot=0.0, x3=0.0):
        self.z1, self.z2, self.z3, self.xi = float(y), float(ydot), float(x3), 0.0

    def step(self, y, u):
        if not _finite(y, u):
            self.status = BAD_INPUT
            return self.z3
        h = self.h
        acc = self.z3 + self.b0 * u
        z1p = self.z1 + h * self.z2 + 0.5 * h * h * acc
        z2p = self.z2 + h * acc
        xi = z1p - y
        l1, l2, l3 = eso3_gains(self.omega, h)
        z1 = z1p - l1 * xi
        z2 = z2p - l2 * xi
        z3 = self.z3 - l3 * xi
        if not _finite(z1, z2, z3):
            self.status = BAD_OUTPUT
            return self.z3
        self.z1, self.z2, self.z3, self.xi = z1, z2, z3, xi
        self.status = OK
        return z3


class BESO(_Block):
    """Dual-bandwidth ESO (eq. 40, interpreted): the bandwidth omega0 (1 + gamma)
    rises with the observation error |xi| and relaxes back to omega0."""

    _fields = ("z1", "z2", "xi", "gamma", "omega")

    def __init__(self, omega0, theta, eta, xi_ref, tau_gamma, gamma_max, b0, h):
        self.__dict__.update(
            validate_beso(omega0, theta, eta, xi_ref, tau_gamma, gamma_max, b0, h)
        )
        self.reset()

    def reset(self):
        self.z1 = self.z2 = self.xi = self.gamma = 0.0
        self.omega = self.omega0
        self.status = OK

    def seed(self, v, x3=0.0):
        self.z1, self.z2, self.xi, self.gamma = float(v), float(x3), 0.0, 0.0
        self.omega = self.omega0

    def step(self, v, u):
        if not _finite(v, u):
            self.status = BAD_INPUT
            return self.z2
        h = self.h
        z1p = self.z1 + h * (self.z2 + self.b0 * u)
        xi = z1p - v
        # gamma' = eta |xi|/xi_ref - gamma/tau_gamma, exact for xi held over the step
        lag = -math.expm1(-h / self.tau_gamma)
        g = self.gamma + (self.eta * self.tau_gamma * abs(xi) / self.xi_ref - self.gamma) * lag
        g = clamp(g, 0.0, self.gamma_max)
        w = self.omega0 * (1.0 + g)
        l1, l2 = eso2_gains(w, self.theta, h)
        z1 = z1p - l1 * xi
        z2 = self.z2 - l2 * xi
        if not _finite(z1, z2, g):
            self.status = BAD_OUTPUT
            return self.z2
        self.z1, self.z2, self.xi, self.gamma, self.omega = z1, z2, xi, g, w
        self.status = OK
        return z2


def reach_law(k1, k2, k3, alpha0, beta0, c, phi, s, edot):
    """R(s, e') of eq. 41; the closed loop imposes s' = -R."""
    ade = abs(edot)
    eps = k2 * math.tanh(c * ade)
    return (
        k1 * sig_pow(s, alpha0)
        + eps * switch_fn(s, phi)
        + k3 * _pow(ade, beta0) * s
    )


class ReachingLaw(_Block):
    _fields = ("R", "eps")

    def __init__(self, k1, k2, k3, alpha0, beta0, c, phi):
        self.__dict__.update(validate_reach(k1, k2, k3, alpha0, beta0, c, phi))
        self.reset()

    def reset(self):
        self.R = self.eps = 0.0
        self.status = OK

    def _args(self):
        return (self.k1, self.k2, self.k3, self.alpha0, self.beta0, self.c, self.phi)

    def step(self, s, edot):
        if not _finite(s, edot):
            self.status = BAD_INPUT
            return self.R
        R = reach_law(*self._args(), s, edot)
        eps = self.k2 * math.tanh(self.c * abs(edot))
        if not _finite(R):
            self.status = BAD_OUTPUT
            return self.R
        self.R, self.eps = R, eps
        self.status = OK
        return R


class AFTSM(_Block):
    """Nonsingular fast terminal surface (eq. 43) + virtual control nu (eq. 45-47)."""

    _fields = ("s", "nu", "nu_eq", "R")

    def __init__(self, alpha, beta, a, b, p, q, k1, k2, k3, alpha0, beta0, c, phi, nu_max=INF):
        self.__dict__.update(validate_aftsm(alpha, beta, a, b, p, q, nu_max))
        self.reach = ReachingLaw(k1, k2, k3, alpha0, beta0, c, phi)
        self.reset()

    def reset(self):
        self.s = self.nu = self.nu_eq = self.R = 0.0
        self.status = OK

    def surface(self, e, edot):
        return e + self.alpha * sig_pow(e, self.a / self.b) + self.beta * sig_pow(edot, self.p / self.q)

    def step(self, e, edot, xdd_d, z2):
        if not _finite(e, edot, xdd_d, z2):
            self.status = BAD_INPUT
            return self.nu
        ab = self.a / self.b
        pq = self.p / self.q
        s = self.surface(e, edot)
        # e^(a/b - 1) has a positive exponent (a/b > 1): finite at e = 0
        gain = 1.0 + self.alpha * ab * _pow(abs(e), ab - 1.0)
        # sig(e')^(2 - p/q), never |e'|^(1 - p/q): finite at e' = 0
        nu_eq = xdd_d - z2 + (self.q / (self.beta * self.p)) * sig_pow(edot, 2.0 - pq) * gain
        R = reach_law(*self.reach._args(), s, edot)
        nu = nu_eq + R
        if not _finite(s, nu_eq, R, nu):
            self.status = BAD_OUTPUT
            return self.nu
        st = OK
        if abs(nu) > self.nu_max:
            nu = math.copysign(self.nu_max, nu)
            st = SATURATED
        self.s, self.nu, self.nu_eq, self.R = s, nu, nu_eq, R
        self.status = st
        return nu


class SMO(_Block):
    """Sliding-mode observer (eq. 59-60) for x' = -A x + C u + known + d.

    step(x, u, known): x measured now; u, known applied over the interval that ended.
    """

    _fields = ("xh", "dh", "eo")

    def __init__(self, A, C, lam, lam3, eps1, h):
        self.__dict__.update(validate_smo(A, C, lam, lam3, eps1, h))
        self.reset()

    def reset(self):
        self.xh = self.dh = self.eo = 0.0
        self.status = OK

    def seed(self, x, d=0.0):
        self.xh, self.dh, self.eo = float(x), float(d), 0.0

    def step(self, x, u, known=0.0):
        if not _finite(x, u, known):
            self.status = BAD_INPUT
            return self.dh
        A, h = self.A, self.h
        ea = math.exp(-A * h)
        g = h if A == 0.0 else -math.expm1(-A * h) / A
        xp = ea * self.xh + g * (self.C * u + known + self.dh)
        # the injection lam sat(eo/eps1) is taken at the end of the step (implicit):
        # solve eo = r - g lam sat(eo/eps1), r the error of the prediction
        r = x - xp
        lg = g * self.lam
        if abs(r) <= self.eps1 + lg:
            eo = r * self.eps1 / (self.eps1 + lg)
        else:
            eo = r - lg * sgn(r)
        xh = x - eo
        dh = self.dh + h * self.lam3 * eo
        if not _finite(xh, dh, eo):
            self.status = BAD_OUTPUT
            return self.dh
        self.xh, self.dh, self.eo = xh, dh, eo
        self.status = OK
        return dh


class ISMC(_Block):
    """Integral sliding-mode control (eq. 61-64) with conditional-integration anti-windup."""

    _fields = ("integ", "e1", "s1", "u")

    def __init__(self, A, C, lam1, lam2, eps2, h, u_min=-INF, u_max=INF, integral=True):
        self.__dict__.update(validate_ismc(A, C, lam1, lam2, eps2, h, u_min, u_max))
        self.integral = bool(integral)  # False: s1 = e1, a sliding mode without the integral
        self.reset()

    def reset(self):
        self.integ = self.e1 = self.s1 = self.u = 0.0
        self.status = OK

    def _law(self, e1, integ, xref_dot, x, known, dh):
        s1 = e1 + self.lam1 * integ
        v = xref_dot + self.A * x - known + self.lam1 * e1 + self.lam2 * sat(s1 / self.eps2) - dh
        return s1, v / self.C

    def step(self, xref, xref_dot, x, known=0.0, dh=0.0):
        if not _finite(xref, xref_dot, x, known, dh):
            self.status = BAD_INPUT
            return self.u
        e1 = xref - x
        integ = self.integ + self.h * e1 if self.integral else 0.0
        s1, u_raw = self._law(e1, integ, xref_dot, x, known, dh)
        st = OK
        if u_raw > self.u_max or u_raw < self.u_min:
            st = SATURATED
            push = sgn(self.C) * e1  # sign of d(u)/dt caused by integrating e1
            if (u_raw > self.u_max and push > 0.0) or (u_raw < self.u_min and push < 0.0):
                integ = self.integ  # freeze: integrating would only wind up
                s1, u_raw = self._law(e1, integ, xref_dot, x, known, dh)
        if not _finite(integ, s1, u_raw):
            self.status = BAD_OUTPUT
            return self.u
        u = clamp(u_raw, self.u_min, self.u_max)
        self.integ, self.e1, self.s1, self.u = integ, e1, s1, u
        self.status = st
        return u


class PID(_Block):
    """PID: derivative on measurement through a first-order filter (tau_d),
    back-calculation anti-windup (kaw = 1/T_t; 0 disables it) plus a clamp of the
    integral to the output range, output limits."""

    _fields = ("integ", "deriv", "y_prev", "u", "primed")

    def __init__(self, kp, ki, kd, tau_d, kaw, h, u_min=-INF, u_max=INF):
        self.__dict__.update(validate_pid(kp, ki, kd, tau_d, kaw, h, u_min, u_max))
        self.reset()

    def reset(self):
        self.integ = self.deriv = self.y_prev = self.u = 0.0
        self.primed = 0
        self.status = OK

    def seed(self, y, u0=0.0):
        self.integ, self.deriv, self.y_prev, self.u = float(u0), 0.0, float(y), float(u0)
        self.primed = 1

    def step(self, r, y):
        if not _finite(r, y):
            self.status = BAD_INPUT
            return self.u
        y_prev = self.y_prev if self.primed else y  # no derivative kick on the first call
        e = r - y
        deriv = (self.tau_d * self.deriv - self.kd * (y - y_prev)) / (self.tau_d + self.h)
        u_raw = self.kp * e + self.integ + deriv
        u = clamp(u_raw, self.u_min, self.u_max)
        integ = self.integ + self.h * (self.ki * e + self.kaw * (u - u_raw))
        integ = clamp(integ, self.u_min, self.u_max)  # at rest u = integ: range suffices
        if not _finite(deriv, u_raw, integ):
            self.status = BAD_OUTPUT
            return self.u
        self.integ, self.deriv, self.y_prev, self.u, self.primed = integ, deriv, y, u, 1
        self.status = SATURATED if u != u_raw else OK
        return u


class NLSEF(_Block):
    """Han's nonlinear state error feedback: u0 = k1 fal(e1) + k2 fal(e2)."""

    _fields = ("u0",)

    def __init__(self, k1, k2, a1, a2, delta, u_max=INF):
        self.__dict__.update(validate_nlsef(k1, k2, a1, a2, delta, u_max))
        self.reset()

    def reset(self):
        self.u0 = 0.0
        self.status = OK

    def step(self, e1, e2):
        if not _finite(e1, e2):
            self.status = BAD_INPUT
            return self.u0
        u_raw = self.k1 * fal(e1, self.a1, self.delta) + self.k2 * fal(e2, self.a2, self.delta)
        if not _finite(u_raw):
            self.status = BAD_OUTPUT
            return self.u0
        u = clamp(u_raw, -self.u_max, self.u_max)
        self.u0 = u
        self.status = SATURATED if u != u_raw else OK
        return u
