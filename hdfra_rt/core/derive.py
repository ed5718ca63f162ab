"""Symbolic derivation of the rigid-flexible arm dynamics (assumed modes + Lagrange).

Run ``python -m hdfra_rt.core.derive`` to regenerate the C headers; a test checks that the
committed headers are current. sympy is needed only here (a test/dev dependency).
The controller owns the model; the plant (hil) compiles the same header with its own
parameters: generated once, in one place, so the two can never drift apart.

Generalised coordinates q = [g1, g2, g3, p1, p2]:
  g1  yaw of the column (link 1) about the vertical axis,
  g2  pitch of link 2, measured from the vertical (the paper's U has cos g2),
  g3  pitch of link 3 relative to link 2,
  p1, p2  modal coordinates of link 3, deflection s(l,t) = sum_i phi_i(l) p_i(t),
          s measured along the in-plane normal n3 (tip height gets -s sin(g2+g3),
          as in the paper's eq. 5).

Every point of the arm lies in the vertical plane through the yaw axis, so with
rho = horizontal distance to the axis and z = height, v^2 = rho'^2 + z'^2 + rho^2 g1'^2.
The beam integrals are replaced by constants computed numerically at load time
(hdfra_rt.config.controller.arm_parameter_vector, for the plant's parameters and for the
controller's nominal ones): M3 = w3*L3, S1 = w3*int l, S2 = w3*int l^2, A_i = w3*int phi_i,
B_i = w3*int l*phi_i, M_ij = w3*int phi_i phi_j, E_i = phi_i(L3).

Outputs (C, static inline, no allocation):
  hdfra_rt/core/arm_dynamics.h  D(q) (5x5), h(q, qd) (Coriolis + centrifugal + gravity),
                                kinetic and potential energy (for the tests): the plant's
                                integrators (hil/plant) and the controller's SFS mass matrix
  hdfra_rt/core/nominal_rigid.h the controller's rigid model G1(g) = D11(g, p=0) and
                                Phi1(g, gd) = h_1..3(g, gd, p=0, pd=0), nothing else
"""
from __future__ import annotations

import pathlib
import sys

import sympy as sp

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[1]
ARM_HEADER = HERE / "arm_dynamics.h"
NOMINAL_HEADER = HERE / "nominal_rigid.h"

# parameter vector layout: hdfra_rt.config.controller.arm_parameter_vector fills it in this
# order (the plant's through hil.plant.params, the controller's through nominal_arm_vector)
PARAM_NAMES = [
    "L1", "L2", "L3",          # link lengths (m)
    "m2", "m3", "G",           # actuator masses at joints 2, 3 and the tip payload (kg)
    "J1",                      # yaw inertia of column + turntable + motor rotor (kg m^2)
    "w2", "w3",                # linear densities of links 2 and 3 (kg/m)
    "g",                       # gravity (m/s^2)
    "M3", "S1", "S2",          # w3*L3, w3*int l dl, w3*int l^2 dl
    "A1", "A2",                # w3*int phi_i dl
    "B1", "B2",                # w3*int l phi_i dl
    "M11", "M12", "M22",       # w3*int phi_i phi_j dl
    "E1", "E2",                # phi_i(L3)
    "K1", "K2",                # EI*int phi_i''^2 dl (modal stiffness)
]


def derive():
    q = sp.symbols("g1 g2 g3 p1 p2", real=True)
    qd = sp.symbols("gd1 gd2 gd3 pd1 pd2", real=True)
    P = dict(zip(PARAM_NAMES, sp.symbols(PARAM_NAMES, real=True)))
    g1, g2, g3, p1, p2 = q
    gd1, gd2, gd3, pd1, pd2 = qd
    psi = g2 + g3
    t = sp.Symbol("t")
    # time-dependent versions to differentiate positions
    Q = [sp.Function(f"q{i}")(t) for i in range(5)]
    sub_back = {}
    for i in range(5):
        sub_back[sp.Derivative(Q[i], t)] = qd[i]
    for i in range(5):
        sub_back[Q[i]] = q[i]

    def vsq(rho, z):
        """v^2 of a point at horizontal radius rho and height z (both in terms of Q)."""
        rd = sp.diff(rho, t)
        zd = sp.diff(z, t)
        expr = rd**2 + zd**2 + rho**2 * sp.Derivative(Q[0], t) ** 2
        return expr.subs(sub_back)

    Qg2, Qg3 = Q[1], Q[2]
    Qpsi = Qg2 + Qg3
    L1, L2 = P["L1"], P["L2"]

    T = 0
    # column + turntable + motor: pure yaw inertia
    T += sp.Rational(1, 2) * P["J1"] * gd1**2
    # link 2: uniform rod, int over r in [0, L2] of w2/2 * v^2 with rho = r sin g2
    r = sp.Symbol("r", positive=True)
    v2 = vsq(r * sp.sin(Qg2), L1 + r * sp.cos(Qg2))
    T += sp.integrate(sp.Rational(1, 2) * P["w2"] * sp.expand(v2), (r, 0, L2))
    # actuator 3 mass at the elbow
    ve = vsq(L2 * sp.sin(Qg2), L1 + L2 * sp.cos(Qg2))
    T += sp.Rational(1, 2) * P["m3"] * ve
    # (actuator 2 sits on the yaw axis at the shoulder: it adds to J1 only)
    # link 3: rho = L2 sin g2 + l sin psi + s cos psi,  z = L1 + L2 cos g2 + l cos psi - s sin psi
    l, s_, sd_ = sp.symbols("l s sd", real=True)
    S = sp.Function("S")(t)
    rho3 = L2 * sp.sin(Qg2) + l * sp.sin(Qpsi) + S * sp.cos(Qpsi)
    z3 = L1 + L2 * sp.cos(Qg2) + l * sp.cos(Qpsi) - S * sp.sin(Qpsi)
    sub_s = dict(sub_back)
    sub_s = {sp.Derivative(S, t): sd_, **sub_s}
    rd = sp.diff(rho3, t)
    zd = sp.diff(z3, t)
    v3 = (rd**2 + zd**2 + rho3**2 * sp.Derivative(Q[0], t) ** 2)
    v3 = v3.subs({sp.Derivative(S, t): sd_}).subs(sub_back).subs(S, s_)
    v3 = sp.expand(v3)
    # integrate w3 * v3 / 2 over the beam: replace monomials in l, s, sd by the integrals
    s_expr = sp.Symbol("phi1") * p1 + sp.Symbol("phi2") * p2
    sd_expr = sp.Symbol("phi1") * pd1 + sp.Symbol("phi2") * pd2
    v3 = sp.expand(v3.subs({s_: s_expr, sd_: sd_expr}))
    f1, f2 = sp.Symbol("phi1"), sp.Symbol("phi2")
    integral = {
        (0, 0, 0): P["M3"], (1, 0, 0): P["S1"], (2, 0, 0): P["S2"],
        (0, 1, 0): P["A1"], (0, 0, 1): P["A2"], (1, 1, 0): P["B1"], (1, 0, 1): P["B2"],
        (0, 2, 0): P["M11"], (0, 1, 1): P["M12"], (0, 0, 2): P["M22"],
    }
    poly = sp.Poly(v3, l, f1, f2)
    T3 = 0
    for (kl, k1, k2), coeff in poly.terms():
        T3 += coeff * integral[(kl, k1, k2)]
    T += sp.Rational(1, 2) * T3
    # payload at the tip (l = L3, s = E1 p1 + E2 p2)
    rho_t = rho3.subs(l, P["L3"])
    z_t = z3.subs(l, P["L3"])
    rdt = sp.diff(rho_t, t)
    zdt = sp.diff(z_t, t)
    vt = (rdt**2 + zdt**2 + rho_t**2 * sp.Derivative(Q[0], t) ** 2)
    s_tip = P["E1"] * p1 + P["E2"] * p2
    sd_tip = P["E1"] * pd1 + P["E2"] * pd2
    vt = vt.subs({sp.Derivative(S, t): sd_tip}).subs(sub_back).subs(S, s_tip)
    T += sp.Rational(1, 2) * P["G"] * sp.expand(vt)

    # potential energy: gravity (heights) + bending; datum at the base
    z2c = L1 + (L2 / 2) * sp.cos(g2)
    ze = L1 + L2 * sp.cos(g2)
    V = P["g"] * (P["w2"] * L2 * z2c + P["m3"] * ze)
    # beam: int w3 z3 dl = M3*ze + S1 cos psi - (A1 p1 + A2 p2) sin psi
    V += P["g"] * (P["M3"] * ze + P["S1"] * sp.cos(g2 + g3) - (P["A1"] * p1 + P["A2"] * p2) * sp.sin(g2 + g3))
    V += P["g"] * P["G"] * (ze + P["L3"] * sp.cos(g2 + g3) - s_tip * sp.sin(g2 + g3))
    V += sp.Rational(1, 2) * (P["K1"] * p1**2 + P["K2"] * p2**2)
    # gravity of link 1 and actuator 2 is constant (they do not move vertically)

    T = sp.expand(T)
    D = sp.zeros(5, 5)
    for i in range(5):
        for j in range(i, 5):
            D[i, j] = sp.expand(sp.diff(T, qd[i], qd[j]))
            D[j, i] = D[i, j]
    # h_i = sum_j dD_ij/dt qd_j - 1/2 d(qd^T D qd)/dq_i + dV/dq_i
    h = []
    for i in range(5):
        term = 0
        for j in range(5):
            dDij = sum(sp.diff(D[i, j], q[k]) * qd[k] for k in range(5))
            term += dDij * qd[j]
        term -= sp.diff(T, q[i])
        term += sp.diff(V, q[i])
        h.append(sp.expand(term))
    # elastic forces are listed separately in the paper (Lambda p); keep them in h here
    # so that D qdd + h = Q_applied is the complete model.
    return q, qd, P, D, h, T, V


def _c_block(name, args, outputs, exprs):
    """One static inline C function writing `exprs` into output arrays after CSE."""
    repl, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), optimizations="basic")
    lines = [f"static inline void {name}({args})", "{"]
    for sym, val in repl:
        lines.append(f"    const double {sym} = {sp.ccode(val)};")
    for (target, _), expr in zip(outputs, reduced):
        lines.append(f"    {target} = {sp.ccode(expr)};")
    lines.append("}")
    return "\n".join(lines)


def _unpack(q, qd, P, with_vel=True, modes=True):
    lines = []
    for i, sym in enumerate(q):
        if modes or i < 3:
            lines.append(f"    const double {sym} = q[{i}];")
    if with_vel:
        for i, sym in enumerate(qd):
            if modes or i < 3:
                lines.append(f"    const double {sym} = qd[{i}];")
    for i, name in enumerate(PARAM_NAMES):
        lines.append(f"    const double {name} = prm[{i}];")
    return lines


def _function(name, sig, unpack_lines, outputs, exprs, mirror=None):
    body = _c_block(name, sig, outputs, exprs).split("\n")
    if mirror:  # fill the lower triangle of a symmetric n x n matrix from the upper one
        arr, n = mirror
        body = body[:-1] + [f"    {arr}[{j * n + i}] = {arr}[{i * n + j}];"
                            for i in range(n) for j in range(i + 1, n)] + body[-1:]
    # insert the unpacking right after the opening brace; silence unused warnings
    used = set()
    for e in exprs:
        used |= {str(s) for s in e.free_symbols}
    keep = []
    for ln in unpack_lines:
        var = ln.split("=")[0].split()[-1]
        if var in used:
            keep.append(ln)
    return "\n".join(body[:2] + keep + body[2:])


HEADER_TOP = """/* GENERATED by hdfra_rt/core/derive.py -- do not edit by hand.
 * Regenerate: python -m hdfra_rt.core.derive   (a test checks this file is current)
 * q = [g1 g2 g3 p1 p2], qd = their rates, prm = parameter vector (order: {names})
 */
#ifndef {guard}
#define {guard}
#include <math.h>
"""


def generate() -> dict[pathlib.Path, str]:
    q, qd, P, D, h, T, V = derive()
    names = " ".join(PARAM_NAMES)
    sig5 = "const double *q, const double *qd, const double *prm"
    unpack = _unpack(q, qd, P)
    parts = [HEADER_TOP.replace("{names}", names).replace("{guard}", "HDFRA_ARM_DYNAMICS_H")]
    parts.append(f"#define ARM_N_PARAMS {len(PARAM_NAMES)}\n")
    upper = [(i, j) for i in range(5) for j in range(i, 5)]
    parts.append(_function(
        "arm_mass_matrix", "const double *q, const double *prm, double *D",
        _unpack(q, qd, P, with_vel=False),
        [(f"D[{i * 5 + j}]", None) for (i, j) in upper], [D[i, j] for (i, j) in upper], mirror=("D", 5)))
    parts.append("")
    parts.append(_function(
        "arm_bias", sig5 + ", double *h", unpack,
        [(f"h[{i}]", None) for i in range(5)], h))
    parts.append("")
    # D and h together: one CSE pass shares the trigonometry (the integrator's hot path)
    parts.append(_function(
        "arm_dynamics", "const double *q, const double *qd, const double *prm, double *D, double *h",
        unpack, [(f"D[{i * 5 + j}]", None) for (i, j) in upper] + [(f"h[{i}]", None) for i in range(5)],
        [D[i, j] for (i, j) in upper] + h, mirror=("D", 5)))
    parts.append("")
    parts.append(_function(
        "arm_energy", sig5 + ", double *kin_pot", unpack,
        [("kin_pot[0]", None), ("kin_pot[1]", None)], [T, V]))
    parts.append("\n#endif\n")
    plant = "\n".join(parts)

    # the controller's nominal rigid model: p = pd = 0, joints only
    zero = {q[3]: 0, q[4]: 0, qd[3]: 0, qd[4]: 0}
    G1 = [sp.expand(D[i, j].subs(zero)) for (i, j) in upper if j < 3]
    up3 = [(i, j) for (i, j) in upper if j < 3]
    Phi1 = [sp.expand(h[i].subs(zero)) for i in range(3)]
    unpack3 = _unpack(q, qd, P, modes=False)
    nparts = [HEADER_TOP.replace("{names}", names).replace("{guard}", "HDFRA_NOMINAL_RIGID_H")]
    nparts.append("/* The controller's own rigid model (paper eq. 31): G1(g, 0) and Phi1(g, gd, 0, 0),\n"
                  " * evaluated with the controller's nominal parameters, never the plant's. */")
    nparts.append(f"#define NOMINAL_N_PARAMS {len(PARAM_NAMES)}\n")
    nparts.append(_function(
        "nominal_G1", "const double *q, const double *prm, double *G1out",
        _unpack(q, qd, P, with_vel=False, modes=False),
        [(f"G1out[{i * 3 + j}]", None) for (i, j) in up3], G1, mirror=("G1out", 3)))
    nparts.append("")
    nparts.append(_function(
        "nominal_Phi1", "const double *q, const double *qd, const double *prm, double *phi",
        unpack3, [(f"phi[{i}]", None) for i in range(3)], Phi1))
    nparts.append("\n#endif\n")
    return {ARM_HEADER: plant, NOMINAL_HEADER: "\n".join(nparts)}


def main(argv=None) -> int:
    check = "--check" in (argv or sys.argv[1:])
    out = generate()
    stale = []
    for path, text in out.items():
        if check:
            if not path.exists() or path.read_text() != text:
                stale.append(str(path))
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            print(f"wrote {path.relative_to(ROOT)}")
    if stale:
        print("stale generated files: " + ", ".join(stale))
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
