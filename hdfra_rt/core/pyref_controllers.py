"""Pure-Python twin of the compiled controllers (``controllers.pyx``): same algorithm,
same numbers, plain Python floats and ``math``.

Two uses: the golden reference of the controller tests (compiled and Python agree to
round-off on a closed loop on the real plant, tests/core/test_controllers_twin.py) and
the plain-Python side of the core benchmark (hdfra_rt/bench/core.py).

What is shared and what is not:
  * the blocks (TD's fhan, AFTSM, SMO, ISMC, PID, NLSEF, LESO3, eso3_gains) come from
    ``pyref``, the blocks' own pure-Python twin;
  * the nominal rigid model (G1, Phi1) and the full 5x5 mass matrix are *generated* at
    import time from the very C headers the compiled model includes (``nominal_rigid.h``,
    ``arm_dynamics.h``, written by hdfra_rt/core/derive.py): ``load_c_header`` turns their
    ``const double xN = ...;`` / ``OUT[i] = ...;`` lines into Python functions, so the
    twin cannot drift from the compiled model;
  * the configuration -> nominal-parameter dict is ``nominal.build_nominal`` (the same
    Python function the compiled constructor calls);
  * everything else (the controllers' own glue: TD with feed-forward, the MIMO
    torque-frame ESO, torque clip and anti-windup, the N3 coupling, the SFS damping law,
    the FHS per-actuator loop with flow-gain branch selection, the hydraulic
    coefficients, solve3) is written out below in the compiled code's operation order.

Public face: the compiled classes' (set_reference, activate, step, step_arrays, reset,
diag_into, diagnostics, is_active, substep_s, substeps, config).
"""
from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import numpy as np

from . import pyref as R

# status bits (mirror of CtrlStatus in controllers.pxd)
CTRL_OK = 0
CTRL_NONFINITE_INPUT = 1
CTRL_NONFINITE_OUTPUT = 2
CTRL_SATURATED = 4
CTRL_NO_REFERENCE = 8
CTRL_NOT_ACTIVE = 16

from hdfra_rt.io_types_py import (FRESH_ENC_J1, FRESH_ENCODERS, FRESH_PRES_J1,  # noqa: E402
                                  FRESH_PRESSURES, FRESH_STRAIN_L3, FRESH_STRAINS)

from .diag import DIAG_FIELDS, DIAG_SIZE, diag_slices  # noqa: F401 - re-exported


def _joint_fresh(mask, group, j1_bit, j):
    """Joint j's sample is new: its own frame's bit, or the group bit."""
    return (mask & group) != 0 or (mask & (j1_bit << j)) != 0


# ====================================================================== C header -> Python
_HERE = Path(__file__).resolve().parent
_FUNC_RE = re.compile(r"static\s+inline\s+void\s+(\w+)\s*\(([^)]*)\)\s*\{(.*?)\n\}", re.S)
_CONST_RE = re.compile(r"^const\s+double\s+(\w+)\s*=\s*(.+);$")
_ASSIGN_RE = re.compile(r"^(\w+)\s*\[\s*(\d+)\s*\]\s*=\s*(.+);$")
_ARG_RE = re.compile(r"^(const\s+)?double\s*\*\s*(\w+)$")

# C <math.h> -> Python. pyref._pow returns inf on overflow like C's pow (math.pow raises).
C_MATH = {"pow": R._pow, "sin": math.sin, "cos": math.cos, "tan": math.tan, "sqrt": math.sqrt,
          "exp": math.exp, "log": math.log, "fabs": abs, "atan2": math.atan2, "tanh": math.tanh}


def _c_int_div(a, b):
    """C's int / int: truncates toward zero (Python's // floors)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def _int_only(node):
    if isinstance(node, ast.Constant):
        return type(node.value) is int
    if isinstance(node, ast.UnaryOp):
        return _int_only(node.operand)
    if isinstance(node, ast.BinOp):
        return _int_only(node.left) and _int_only(node.right)
    return False


class _CExpr(ast.NodeTransformer):
    """Check a C expression parsed as Python and fix the one construct whose meaning
    differs (int / int, truncating in C). Anything outside the generated code's subset
    (+ - * /, unary -, calls of <math.h> functions, arr[int], names, numbers) is an error,
    so a change of the generator cannot silently change the numbers."""

    def __init__(self, names, arrays, where):
        self.names, self.arrays, self.where = names, arrays, where

    def fail(self, what):
        raise ValueError(f"{self.where}: cannot translate C expression: {what}")

    def visit_BinOp(self, node):
        self.generic_visit(node)
        if not isinstance(node.op, (ast.Add, ast.Sub, ast.Mult, ast.Div)):
            self.fail(f"operator {type(node.op).__name__}")
        if isinstance(node.op, ast.Div) and _int_only(node.left) and _int_only(node.right):
            return ast.Call(ast.Name("_c_int_div", ast.Load()), [node.left, node.right], [])
        return node

    def visit_UnaryOp(self, node):
        self.generic_visit(node)
        if not isinstance(node.op, (ast.USub, ast.UAdd)):
            self.fail(f"unary {type(node.op).__name__}")
        return node

    def visit_Call(self, node):
        if not (isinstance(node.func, ast.Name) and node.func.id in C_MATH) or node.keywords:
            self.fail(ast.dump(node.func))
        node.args = [self.visit(a) for a in node.args]
        if (node.func.id == "pow" and len(node.args) == 2 and isinstance(node.args[1], ast.Constant)
                and node.args[1].value == 2):
            # GCC folds pow(x, 2) into x * x at any optimisation level (exact: one
            # rounding), while glibc's pow(x, 2) is off by an ulp about once in a
            # thousand: do what the compiled model does. pow(x, 3) stays a libm call.
            return ast.BinOp(node.args[0], ast.Mult(), node.args[0])
        return node

    def visit_Subscript(self, node):
        if not (isinstance(node.value, ast.Name) and node.value.id in self.arrays
                and isinstance(node.slice, ast.Constant) and type(node.slice.value) is int):
            self.fail(ast.unparse(node))
        return node

    def visit_Name(self, node):
        if node.id not in self.names:
            self.fail(f"unknown name {node.id!r}")
        return node

    def visit_Constant(self, node):
        if type(node.value) not in (int, float):
            self.fail(repr(node.value))
        return node

    def generic_visit(self, node):
        if not isinstance(node, (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Call, ast.Subscript,
                                 ast.Name, ast.Constant, ast.Load, ast.operator, ast.unaryop)):
            self.fail(type(node).__name__)
        return super().generic_visit(node)


def _c_literals(expr):
    # C floating literals Python does not read: 1.f, 1.0f, 1.0L, 1e-3f
    return re.sub(r"(\d\.?\d*(?:[eE][-+]?\d+)?)[fFlL]\b", r"\1", expr)


def load_c_header(path):
    """Translate the generated C functions of a header into Python functions.

    Each ``static inline void name(const double *in..., double *out...)`` becomes
    ``name(in...) -> out`` (a list of floats; a tuple of lists for several outputs).
    Only straight-line bodies of ``const double x = expr;`` and ``out[i] = expr;`` are
    accepted; the expressions are checked against the subset the generator emits.
    """
    text = Path(path).read_text()
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    funcs = {}
    for name, args, body in _FUNC_RE.findall(text):
        ins, outs = [], []
        for arg in (a.strip() for a in args.split(",")):
            m = _ARG_RE.match(arg)
            if not m:
                raise ValueError(f"{path}: {name}: unsupported argument {arg!r}")
            (ins if m.group(1) else outs).append(m.group(2))
        arrays = set(ins) | set(outs)
        names = set(C_MATH)
        lines, sizes, assigned = [], {o: 0 for o in outs}, {o: set() for o in outs}
        for raw in body.split(";"):
            stmt = " ".join(raw.split())
            if not stmt:
                continue
            stmt += ";"
            where = f"{Path(path).name}:{name}: {stmt[:60]}"
            m = _CONST_RE.match(stmt)
            if m:
                target, expr = m.group(1), m.group(2)
                if target in names or target in arrays:
                    raise ValueError(f"{where}: {target} assigned twice")
            else:
                m = _ASSIGN_RE.match(stmt)
                if not m or m.group(1) not in outs:
                    raise ValueError(f"{where}: unsupported statement")
                target, expr = f"{m.group(1)}[{m.group(2)}]", m.group(3)
                idx = int(m.group(2))
                sizes[m.group(1)] = max(sizes[m.group(1)], idx + 1)
                assigned[m.group(1)].add(idx)
            tree = ast.parse(_c_literals(expr), mode="eval")
            tree = _CExpr(names, arrays, where).visit(tree)
            py = ast.unparse(tree)
            # a C assignment to double converts: keep every value a Python float
            if _int_only(tree.body):
                py = f"float({py})"
            lines.append(f"    {target} = {py}")
            if m.re is _CONST_RE:
                names.add(target)
        for o in outs:
            missing = set(range(sizes[o])) - assigned[o]
            if missing:
                raise ValueError(f"{path}: {name}: {o}[{sorted(missing)}] never assigned")
        head = [f"def {name}({', '.join(ins)}):"] + [f"    {o} = [0.0] * {sizes[o]}" for o in outs]
        ret = f"    return {outs[0]}" if len(outs) == 1 else f"    return ({', '.join(outs)},)"
        src = "\n".join(head + lines + [ret]) + "\n"
        ns = dict(C_MATH, _c_int_div=_c_int_div)
        exec(compile(src, f"<{Path(path).name}:{name}>", "exec"), ns)  # noqa: S102 - AST-checked above
        fn = ns[name]
        fn.__doc__ = f"Generated from {Path(path).name} at import time."
        fn.source = src
        funcs[name] = fn
    if not funcs:
        raise ValueError(f"{path}: no generated functions found")
    return funcs


_RIGID = load_c_header(_HERE / "nominal_rigid.h")
_ARM = load_c_header(_HERE / "arm_dynamics.h")
nominal_G1 = _RIGID["nominal_G1"]                       # (q, prm) -> G1 (9, row-major)
nominal_Phi1 = _RIGID["nominal_Phi1"]                   # (q, qd, prm) -> Phi1 (3)
nominal_arm_mass_matrix = _ARM["arm_mass_matrix"]          # (q, prm) -> D (25, row-major)


# ====================================================================== nominal model
class _Act:
    __slots__ = ("kind", "base_m", "rod_m", "chi0_rad", "area_a", "area_b", "stroke_m", "vol0_m3",
                 "torque_scale_nm")

    def __init__(self, d):
        self.kind = int(d["kind"])
        for k in self.__slots__[1:]:
            setattr(self, k, float(d[k]))


class PyNominal:
    """The compiled NominalModel struct as plain floats (from nominal.build_nominal)."""

    def __init__(self, cfg):
        from .nominal import build_nominal

        d = build_nominal(cfg)
        self.arm = [float(x) for x in d["arm"]]
        self.act = [_Act(a) for a in d["act"]]
        for k in ("ps_pa", "pt_pa", "beta_pa", "kq", "ge_m_a", "kc_m3_pa_s"):
            setattr(self, k, float(d[k]))
        self.eq15_c = [float(x) for x in d["eq15_c"]]
        self.strain_to_modal = [float(x) for x in d["strain_to_modal"]]

    def rigid(self, gamma, gamma_dot):
        return nominal_G1(gamma, self.arm), nominal_Phi1(gamma, gamma_dot, self.arm)

    def full_mass(self, q):
        return nominal_arm_mass_matrix(q, self.arm)


def _sqrt_pos(dp):
    return math.sqrt(dp) if dp > 1e5 else 316.227766


def hyd_coeffs(m, j, gamma, pa, pb):
    """(arm, A, B, C_pos, C_neg, torque_nm) of actuator j (mirror of nominal.hyd_coeffs)."""
    a = m.act[j]
    if a.kind == 0:
        arm = 1.0
        va = a.vol0_m3
        vb = a.vol0_m3
    else:
        chi = a.chi0_rad + gamma
        length = math.sqrt(a.base_m * a.base_m + a.rod_m * a.rod_m - 2.0 * a.base_m * a.rod_m * math.cos(chi))
        arm = a.base_m * a.rod_m * math.sin(chi) / length
        x = length - (a.base_m - a.rod_m)
        if x < 0.0:
            x = 0.0
        elif x > a.stroke_m:
            x = a.stroke_m
        va = a.vol0_m3 + a.area_a * x
        vb = a.vol0_m3 + a.area_b * (a.stroke_m - x)
    kqi = m.kq * m.ge_m_a
    A = m.beta_pa * m.kc_m3_pa_s * (1.0 / va + 1.0 / vb)
    B = arm * arm * m.beta_pa * (a.area_a * a.area_a / va + a.area_b * a.area_b / vb)
    C_pos = arm * m.beta_pa * kqi * (a.area_a / va * _sqrt_pos(m.ps_pa - pa) + a.area_b / vb * _sqrt_pos(pb - m.pt_pa))
    C_neg = arm * m.beta_pa * kqi * (a.area_a / va * _sqrt_pos(pa - m.pt_pa) + a.area_b / vb * _sqrt_pos(m.ps_pa - pb))
    torque = arm * (pa * a.area_a - pb * a.area_b)
    return arm, A, B, C_pos, C_neg, torque


def solve3(A, b, x):
    """Cramer's rule into x (in place); returns -1 (x untouched) if singular."""
    det = (A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6])
           + A[2] * (A[3] * A[7] - A[4] * A[6]))
    if abs(det) < 1e-300:
        return -1
    x0 = (b[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (b[1] * A[8] - A[5] * b[2])
          + A[2] * (b[1] * A[7] - A[4] * b[2])) / det
    x1 = (A[0] * (b[1] * A[8] - A[5] * b[2]) - b[0] * (A[3] * A[8] - A[5] * A[6])
          + A[2] * (A[3] * b[2] - b[1] * A[6])) / det
    x2 = (A[0] * (A[4] * b[2] - b[1] * A[7]) - A[1] * (A[3] * b[2] - b[1] * A[6])
          + b[0] * (A[3] * A[7] - A[4] * A[6])) / det
    x[0], x[1], x[2] = x0, x1, x2
    return 0


def matvec3(A, x):
    return [A[i * 3] * x[0] + A[i * 3 + 1] * x[1] + A[i * 3 + 2] * x[2] for i in range(3)]


# ====================================================================== measurement, diag
class Meas:
    """The fields of the C Measurement the controllers read."""

    __slots__ = ("pos", "pa", "pb", "strain", "fresh", "vel", "late")

    def __init__(self, pos, pa, pb, strain, fresh, vel=None, late=0.0):
        self.pos, self.pa, self.pb, self.strain, self.fresh = pos, pa, pb, strain, fresh
        self.vel = vel if vel is not None else [0.0, 0.0, 0.0]
        self.late = float(late)                  # Measurement.sample_late_s

    @classmethod
    def from_dict(cls, d):
        strain = d.get("strain", (0.0, 0.0))
        vel = d.get("joint_vel_rad_s", (0.0, 0.0, 0.0))
        return cls([float(d["joint_pos_rad"][j]) for j in range(3)], [float(d["p_a_pa"][j]) for j in range(3)],
                   [float(d["p_b_pa"][j]) for j in range(3)], [float(strain[0]), float(strain[1])],
                   int(d.get("fresh_mask", FRESH_ENCODERS | FRESH_PRESSURES | FRESH_STRAINS)),
                   [float(vel[j]) for j in range(3)], float(d.get("sample_late_s", 0.0)))

    def finite(self):
        for j in range(3):
            if not (math.isfinite(self.pos[j]) and math.isfinite(self.pa[j]) and math.isfinite(self.pb[j])):
                return False
        return math.isfinite(self.strain[0]) and math.isfinite(self.strain[1])


class _Diag:
    __slots__ = tuple(n for n, _ in DIAG_FIELDS)

    def __init__(self):
        self.clear()

    def clear(self):
        for name, n in DIAG_FIELDS:
            setattr(self, name, 0.0 if name == "t_s" else [0.0] * n)

    def flat(self):
        out = []
        for name, _ in DIAG_FIELDS:
            v = getattr(self, name)
            if name == "t_s":
                out.append(v)
            else:
                out.extend(v)
        return out


def _as_floats(a, n):
    if isinstance(a, np.ndarray):
        return a[:n].tolist()
    return [float(a[i]) for i in range(n)]


# ====================================================================== base
class PyController:
    """Mirror of controllers.Controller: lifecycle, reference table, the output chain."""

    def __init__(self, cfg):
        self.nom = PyNominal(cfg)
        self.major_period_s = cfg.major_period_s
        self._substeps = cfg.substeps
        self._substep_s = cfg.substep_s
        self.srs_substep = 1 if cfg.substeps > 1 else 0
        self.i_max = float(cfg["limits.valve_current_max_a"])
        self.torque_frac = float(cfg["limits.torque_capacity_fraction"])
        self.active = False
        self.k_sub = 0
        self.ref = None
        self.ref_n = 0
        self.ref_dt = 0.0
        self.ref_t0 = 0.0
        self.last_current = [0.0, 0.0, 0.0]
        self.diag = _Diag()
        self.config = cfg

    # ------------------------------------------------------------------ reference
    def set_reference(self, table, dt_s, t0_s=0.0):
        """table: array (n, 3, 3) of [joint][pos, vel, acc], sampled every dt_s from t0_s."""
        arr = np.ascontiguousarray(table, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[1:] != (3, 3) or arr.shape[0] < 2:
            raise ValueError("reference table must have shape (n >= 2, 3, 3)")
        if not np.all(np.isfinite(arr)):
            raise ValueError("reference table contains NaN or Inf")
        dt_s = float(dt_s)
        if dt_s <= 0:
            raise ValueError("reference dt must be positive")
        self.ref = arr.ravel().tolist()
        self.ref_n = arr.shape[0]
        self.ref_dt = dt_s
        self.ref_t0 = float(t0_s)

    def ref_at(self, t):
        x = (t - self.ref_t0) / self.ref_dt
        if x <= 0.0:
            i, w = 0, 0.0
        elif x >= self.ref_n - 1:
            i, w = self.ref_n - 2, 1.0
        else:
            i = int(math.floor(x))
            w = x - i
        d = self.ref
        a = i * 9
        b = a + 9
        pos, vel, acc = [0.0] * 3, [0.0] * 3, [0.0] * 3
        for j in range(3):
            pos[j] = (1.0 - w) * d[a + j * 3] + w * d[b + j * 3]
            vel[j] = (1.0 - w) * d[a + j * 3 + 1] + w * d[b + j * 3 + 1]
            acc[j] = (1.0 - w) * d[a + j * 3 + 2] + w * d[b + j * 3 + 2]
        return pos, vel, acc

    # ------------------------------------------------------------------ lifecycle
    def _seed(self, m):
        pass

    def _law(self, m, out):
        return CTRL_OK

    def substep(self, m, out):
        """One fast substep on a Meas; writes the 3 currents into the list out."""
        status = CTRL_OK
        if not self.active:
            out[0] = out[1] = out[2] = 0.0
            return CTRL_NOT_ACTIVE
        if not m.finite():
            for j in range(3):
                out[j] = self.last_current[j]
            self.k_sub += 1
            return CTRL_NONFINITE_INPUT
        d = self.diag
        d.t_s = self.k_sub * self._substep_s
        if d.t_s > self.ref_t0 + (self.ref_n - 1) * self.ref_dt:
            status |= CTRL_NO_REFERENCE
        status |= self._law(m, out)
        i_max = self.i_max
        for j in range(3):
            if not math.isfinite(out[j]):
                out[j] = 0.0
                status |= CTRL_NONFINITE_OUTPUT
            if out[j] >= i_max:
                out[j] = i_max
                status |= CTRL_SATURATED
            elif out[j] <= -i_max:
                out[j] = -i_max
                status |= CTRL_SATURATED
            self.last_current[j] = out[j]
            d.current_a[j] = out[j]
        self.k_sub += 1
        return status

    def activate(self, measurement, k0=0):
        """Seed the TD and the observers from the first measurement (bumpless start);
        k0: the substep index of the measurement on the bus's time base."""
        if self.ref is None:
            raise RuntimeError("set_reference() before activate()")
        if k0 < 0:
            raise ValueError("k0 must be >= 0")
        m = Meas.from_dict(measurement)
        if not m.finite():
            raise ValueError("cannot activate on a non-finite measurement")
        self.k_sub = int(k0)
        self._seed(m)
        self.active = True

    def reset(self):
        self.active = False
        self.k_sub = 0
        self.diag.clear()
        self.last_current = [0.0, 0.0, 0.0]

    @property
    def is_active(self):
        return bool(self.active)

    @property
    def substep_s(self):
        return self._substep_s

    @property
    def substeps(self):
        return self._substeps

    def step(self, measurement):
        """One substep from a dict. Returns (currents, status)."""
        out = [0.0, 0.0, 0.0]
        status = self.substep(Meas.from_dict(measurement), out)
        return np.array(out), status

    def step_arrays(self, pos, pa, pb, strain, fresh_mask, out_current, vel=None, sample_late_s=0.0):
        """Substep on arrays (the compiled signature); writes out_current, returns the status.
        vel: measured joint velocities (only the paper's BESO with velocity_input =
        measured reads them; the arm's encoders give positions)."""
        out = [0.0, 0.0, 0.0]
        m = Meas(_as_floats(pos, 3), _as_floats(pa, 3), _as_floats(pb, 3), _as_floats(strain, 2), int(fresh_mask),
                 None if vel is None else _as_floats(vel, 3), sample_late_s)
        status = self.substep(m, out)
        out_current[0], out_current[1], out_current[2] = out
        return status

    def diag_into(self, out):
        if out.shape[0] < DIAG_SIZE:
            raise ValueError("diagnostics buffer too small")
        out[:DIAG_SIZE] = self.diag.flat()

    def diagnostics(self):
        buf = np.asarray(self.diag.flat(), dtype=float)
        return {k: buf[s].copy() for k, s in diag_slices().items()}


class _TDff:
    """Han's fhan TD on the reference's own error with v'' as feed-forward (controllers.pyx)."""

    def __init__(self, r, h, h0):
        self.r = [float(x) for x in r]
        self.h = h
        self.h0 = h0
        self.x1 = [0.0] * 3
        self.x2 = [0.0] * 3

    def step(self, pos, vel, acc, out_pos, out_vel, out_acc):
        h = self.h
        for j in range(3):
            f = R.fhan(self.x1[j] - pos[j], self.x2[j] - vel[j], self.r[j], self.h0) + acc[j]
            out_pos[j] = self.x1[j]
            out_vel[j] = self.x2[j]
            out_acc[j] = f
            self.x1[j] += h * self.x2[j] + 0.5 * h * h * f
            self.x2[j] += h * f


class _TDpaper(_TDff):
    """The TD of eqs. 35-37 as printed: fhan on the reference position alone, Euler update
    (td.form = paper; controllers.pyx tdpaper_step)."""

    def step(self, pos, vel, acc, out_pos, out_vel, out_acc):
        h = self.h
        for j in range(3):
            f = R.fhan(self.x1[j] - pos[j], self.x2[j], self.r[j], self.h0)
            out_pos[j] = self.x1[j]
            out_vel[j] = self.x2[j]
            out_acc[j] = f
            self.x1[j] += h * self.x2[j]
            self.x2[j] += h * f


def _make_td(v, T):
    return (_TDpaper if v["td.form"] == "paper" else _TDff)(v["td.r_rad_s2"], T, v["td.h0_s"])


# ====================================================================== CC
class PyCompositeController(PyController):
    """Twin of controllers.CompositeController."""

    law_kind = 0
    eso_torque_frame = True

    def __init__(self, cfg):
        super().__init__(cfg)
        v = cfg.values
        T = self.major_period_s
        self.td = _make_td(v, T)
        self.ast = [_aftsm_from(v) for _ in range(3)]
        self.k_lin = float(v["srs.k_linear_1_s2"])
        self.nu_max = float(v["srs.nu_max_rad_s2"])
        self.phi_ff = bool(v["srs.rigid_feedforward"])
        self.omega0 = float(v["beso.omega0_rad_s"])
        self.eta = float(v["beso.eta"])
        self.xi_ref = float(v["beso.xi_ref_rad"])
        self.tau_gamma = float(v["beso.tau_gamma_s"])
        self.gamma_max = [float(g) for g in v["beso.gamma_max"]]
        self.beso_paper = v["beso.form"] == "paper"
        self.theta = float(v["beso.theta"])
        self.vel_measured = v["beso.velocity_input"] == "measured"
        self.beso = None
        self.sfs_on = bool(v["sfs.enabled"])
        self.sfs_paper = v["sfs.form"] == "paper"
        self.sfs_gain = [float(x) for x in v["sfs.mode_gain"]]
        self.sfs_zeta = float(v["sfs.damping_ratio_target"])
        self.sfs_limit = float(v["sfs.torque_limit_nm"])
        # the paper's SFS law reuses the SRS design (its eq. 57 follows eq. 47), the modal
        # observer then takes the modal acceleration the law asks for as its input
        self.sfs_ast = [_aftsm_from(v) for _ in range(2)]
        self.mst = [R.LESO3(v["sfs.observer_omega_rad_s"], 1.0 if self.sfs_paper else 0.0, 2.0 * self._substep_s)
                    for _ in range(2)]
        arm = self.nom.arm
        self.modal_w = [math.sqrt(arm[22] / arm[17]), math.sqrt(arm[23] / arm[19])]
        h = self._substep_s
        # SMO / ISMC per actuator: A, C (and the SMO's h) are set before every step,
        # as in the compiled code (one shared params struct there); 1.0 is a placeholder
        self.smo = [R.SMO(1.0, 1.0, v["fhs.lambda"], v["fhs.lambda3"], v["fhs.epsilon1"], h) for _ in range(3)]
        self.ism = [R.ISMC(1.0, 1.0, v["fhs.lambda1"][j], v["fhs.lambda2"][j], v["fhs.epsilon2"], h,
                           -self.i_max, self.i_max, integral=v["fhs.integral"]) for j in range(3)]
        self.vel_ref_weight = float(v["fhs.velocity_feedforward_weight"])
        self.use_smo_state = bool(v["fhs.use_observer_state"])
        self.predict_age = bool(v["fhs.predict_sample_age"])
        self.late_comp = bool(v["beso.sample_time_compensation"])
        self.pos_c = [0.0, 0.0, 0.0]
        self.dh_ff = bool(v["fhs.disturbance_feedforward"])
        per_unit = v["fhs.torque_unit"] == "per_unit"
        self.scale = [self.nom.act[j].torque_scale_nm if per_unit else 1.0 for j in range(3)]
        self.eq15_c = [float(c) for c in self.nom.eq15_c]
        self.torque_weight = [float(x) for x in v["beso.measured_torque_weight"]]
        self.torque_aided = any(x > 0.0 for x in self.torque_weight)
        self.deficit_a = math.exp(-v["beso.deficit_omega_rad_s"] * self._substep_s)
        self.nls = None
        # state (zero like a fresh cdef object)
        self.z1 = [0.0] * 3
        self.z2 = [0.0] * 3
        self.ztau = [0.0] * 3
        self.gamma = [0.0] * 3
        self.omega = [0.0] * 3
        self.xi = [0.0] * 3
        self.G1 = [0.0] * 9
        self.nu_applied = [0.0] * 3
        self.x3_hat = [0.0] * 3
        self.x3_law = [0.0] * 3
        self.dtau = [0.0] * 3
        self.dtau_v = [0.0] * 3
        self.dtau_p = [0.0] * 3
        self.dflt = [0.0] * 9
        self.tau_ref = [0.0] * 3
        self.tau_ref_dot = [0.0] * 3
        self.N3 = [0.0] * 6
        self.nu_modal = [0.0] * 2
        self.y_last = [0.0] * 3
        self.t_last = [0.0] * 3
        self.i_sum = [0.0] * 3
        self.i_count = [0, 0, 0]
        self.t_srs = 0.0
        self.t_enc = 0.0
        self.have_srs = False

    def _hyd(self, j, gamma, pa, pb):
        """hyd_coeffs, with eq. 15's constant C when the nominal model is the paper's."""
        arm, A, B, C_pos, C_neg, torque = hyd_coeffs(self.nom, j, gamma, pa, pb)
        if self.eq15_c[j] != 0.0:
            C_pos = C_neg = self.eq15_c[j]
        return arm, A, B, C_pos, C_neg, torque

    def _seed(self, m):
        for j in range(3):
            self.td.x1[j] = m.pos[j]
            self.td.x2[j] = 0.0
            self.z1[j] = m.pos[j]
            self.z2[j] = 0.0
            self.ztau[j] = 0.0
            self.gamma[j] = 0.0
            self.omega[j] = self.omega0
            self.xi[j] = 0.0
            self.nu_applied[j] = 0.0
            self.x3_hat[j] = 0.0
            self.tau_ref_dot[j] = 0.0
            self.dtau[j] = self.dtau_v[j] = self.dtau_p[j] = 0.0
            self.dflt[3 * j] = self.dflt[3 * j + 1] = self.dflt[3 * j + 2] = 0.0
            self.ast[j].reset()
            self.ism[j].reset()
            self.i_sum[j] = 0.0
        self.G1 = nominal_G1(m.pos, self.nom.arm)
        Phi = nominal_Phi1(m.pos, [0.0, 0.0, 0.0], self.nom.arm)
        mismatch = [0.0] * 3
        for j in range(3):
            hc = hyd_coeffs(self.nom, j, m.pos[j], m.pa[j], m.pb[j])
            self.tau_ref[j] = hc[5]
            self.smo[j].seed(hc[5] / self.scale[j], 0.0)
            mismatch[j] = (Phi[j] if self.phi_ff else 0.0) - hc[5]
        if self.beso_paper:
            solve3(self.G1, mismatch, self.x3_hat)
            t0 = self.k_sub * self._substep_s
            self.beso = [R.BESO(self.omega0, self.theta, self.eta, self.xi_ref, self.tau_gamma, self.gamma_max[j],
                                1.0, self.major_period_s) for j in range(3)]
            for j in range(3):
                self.beso[j].seed(0.0, self.x3_hat[j])
                self.y_last[j] = m.pos[j]
                self.t_last[j] = t0
        elif self.eso_torque_frame:
            for j in range(3):
                self.ztau[j] = mismatch[j]
            solve3(self.G1, self.ztau, self.x3_hat)
        else:
            solve3(self.G1, mismatch, self.ztau)
            for j in range(3):
                self.x3_hat[j] = self.ztau[j]
        self.x3_law = list(self.x3_hat)
        for j in range(2):
            self.mst[j].seed(0.0, 0.0, 0.0)
            self.sfs_ast[j].reset()
            self.nu_modal[j] = 0.0
        self._modal_from_strain(m)
        for j in range(2):
            self.mst[j].seed(self.diag.modal_hat[j], 0.0, 0.0)
        self.have_srs = False
        self.i_count = [0, 0, 0]
        self.t_srs = self.k_sub * self._substep_s
        self.t_enc = self.t_srs
        if self.nls is not None:
            for b in self.nls:
                b.reset()

    def _modal_from_strain(self, m):
        M = self.nom.strain_to_modal
        self.diag.modal_hat[0] = M[0] * m.strain[0] + M[1] * m.strain[1]
        self.diag.modal_hat[1] = M[2] * m.strain[0] + M[3] * m.strain[1]

    # ---------------------------------------------------------------- SRS (major cycle)
    def _beso_update(self, y, fresh, T):
        w = [0.0] * 3
        dp = [0.0] * 3
        dv = [0.0] * 3
        if self.torque_aided:
            solve3(self.G1, self.dtau_p, dp)
            solve3(self.G1, self.dtau_v, dv)
            self.dtau_p = [0.0] * 3
            self.dtau_v = [0.0] * 3
        for j in range(3):
            acc = self.nu_applied[j] + self.x3_hat[j]
            z1p = self.z1[j] + T * self.z2[j] + 0.5 * T * T * acc + dp[j]
            z2p = self.z2[j] + T * acc + dv[j]
            self.xi[j] = z1p - y[j] if fresh[j] else 0.0
            l1, l2, l3 = R.eso3_gains(self.omega[j], T)
            self.z1[j] = z1p - l1 * self.xi[j]
            self.z2[j] = z2p - l2 * self.xi[j]
            w[j] = -l3 * self.xi[j]
            self.gamma[j] += T * (self.eta * abs(self.xi[j]) / self.xi_ref - self.gamma[j] / self.tau_gamma)
            self.gamma[j] = R.clamp(self.gamma[j], 0.0, self.gamma_max[j])
            self.omega[j] = self.omega0 * (1.0 + self.gamma[j])
        if self.eso_torque_frame:
            dtau = matvec3(self.G1, w)
            for j in range(3):
                self.ztau[j] += dtau[j]
        else:
            for j in range(3):
                self.ztau[j] += w[j]

    def _beso_update_paper(self, m, fresh, T, t):
        """Eq. 40 per joint on the velocity (measured, or the encoder's backward
        difference), disturbance in joint accelerations; the commanded acceleration is
        its g(x) I. A joint without a sample is predicted."""
        for j in range(3):
            b = self.beso[j]
            b.h = T
            if fresh[j]:
                if self.vel_measured:
                    v = m.vel[j]
                else:
                    v = (m.pos[j] - self.y_last[j]) / (t - self.t_last[j])
                b.step(v, self.nu_applied[j])
                self.y_last[j] = m.pos[j]
                self.t_last[j] = t
                self.z1[j] = m.pos[j]
            else:
                self.z1[j] += T * self.z2[j]
                b.z1 += T * (b.z2 + self.nu_applied[j])
            self.z2[j] = b.z1
            self.x3_hat[j] = b.z2
            self.gamma[j] = b.gamma
            self.omega[j] = b.omega

    def _srs_step(self, m):
        T = self.major_period_s
        d = self.diag
        t = d.t_s
        status = CTRL_OK
        pos, vel, acc = self.ref_at(t)
        self.td.step(pos, vel, acc, d.xd, d.xd_dot, d.xd_ddot)
        self.G1 = nominal_G1(self.z1, self.nom.arm)
        Phi = nominal_Phi1(self.z1, self.z2, self.nom.arm)
        if not self.phi_ff:
            Phi = [0.0, 0.0, 0.0]        # eq. 34: Phi1 is part of f(x), left to the observer
        if self.beso_paper:
            pass                         # x3_hat is the BESO's own (accelerations)
        elif self.eso_torque_frame:
            solve3(self.G1, self.ztau, self.x3_hat)
        else:
            for j in range(3):
                self.x3_hat[j] = self.ztau[j]
        if self.torque_aided:
            dacc = [0.0] * 3
            solve3(self.G1, [self.dflt[3 * j + 2] for j in range(3)], dacc)
            self.x3_law = [self.x3_hat[j] + dacc[j] for j in range(3)]
        else:
            self.x3_law = list(self.x3_hat)
        nu = [0.0] * 3
        for j in range(3):
            fresh = _joint_fresh(m.fresh, FRESH_ENCODERS, FRESH_ENC_J1, j)
            e = d.xd[j] - (self.pos_c[j] if fresh else self.z1[j])
            edot = d.xd_dot[j] - self.z2[j]
            if self.law_kind == 0:
                a = self.ast[j]
                a.step(e, edot, d.xd_ddot[j], self.x3_law[j])
                nuj = a.nu + self.k_lin * a.s
                d.s[j] = a.s
            else:
                n = self.nls[j]
                n.step(e, edot)
                nuj = d.xd_ddot[j] + n.u0 - self.x3_law[j]
                d.s[j] = 0.0
            nu[j] = R.clamp(nuj, -self.nu_max, self.nu_max)
        tau = matvec3(self.G1, nu)
        nom = self.nom
        for j in range(3):
            tau[j] += Phi[j]
            hc = hyd_coeffs(nom, j, self.z1[j], nom.ps_pa, nom.ps_pa)
            if tau[j] >= 0.0:
                cap = self.torque_frac * hc[0] * nom.ps_pa * nom.act[j].area_a
            else:
                cap = self.torque_frac * hc[0] * nom.ps_pa * nom.act[j].area_b
            if abs(tau[j]) > cap:
                tau[j] = math.copysign(cap, tau[j])
                status |= CTRL_SATURATED
        tmp = [tau[j] - Phi[j] for j in range(3)]
        solve3(self.G1, tmp, self.nu_applied)
        for j in range(3):
            if self.have_srs:
                self.tau_ref_dot[j] = (tau[j] - self.tau_ref[j]) / T
            else:
                self.tau_ref_dot[j] = 0.0
            self.tau_ref[j] = tau[j]
            d.nu[j] = self.nu_applied[j]
            d.x3_hat[j] = self.x3_hat[j]
            d.x3_law[j] = self.x3_law[j]
            d.gamma_hat[j] = self.z1[j]
            d.gamma_dot_hat[j] = self.z2[j]
        self._coupling_update()
        self.have_srs = True
        self.t_srs = t
        return status

    def _coupling_update(self):
        q = [self.z1[0], self.z1[1], self.z1[2], 0.0, 0.0]
        D = self.nom.full_mass(q)
        inv = [1.0 if i == j else 0.0 for i in range(5) for j in range(5)]
        for k in range(5):
            piv = k
            best = abs(D[k * 5 + k])
            for i in range(k + 1, 5):
                if abs(D[i * 5 + k]) > best:
                    best = abs(D[i * 5 + k])
                    piv = i
            if best < 1e-300:
                return
            if piv != k:
                for j in range(5):
                    D[k * 5 + j], D[piv * 5 + j] = D[piv * 5 + j], D[k * 5 + j]
                    inv[k * 5 + j], inv[piv * 5 + j] = inv[piv * 5 + j], inv[k * 5 + j]
            f = 1.0 / D[k * 5 + k]
            for j in range(5):
                D[k * 5 + j] *= f
                inv[k * 5 + j] *= f
            for i in range(5):
                if i != k:
                    f = D[i * 5 + k]
                    for j in range(5):
                        D[i * 5 + j] -= f * D[k * 5 + j]
                        inv[i * 5 + j] -= f * inv[k * 5 + j]
        for i in range(2):
            for j in range(3):
                self.N3[i * 3 + j] = inv[(3 + i) * 5 + j]

    # ---------------------------------------------------------------- SFS (fast)
    def _sfs_step(self, m):
        d = self.diag
        sfs = d.torque_sfs_nm
        sfs[0] = sfs[1] = sfs[2] = 0.0
        if (m.fresh & (FRESH_STRAINS | FRESH_STRAIN_L3)) != 0:
            self._modal_from_strain(m)
            for i in range(2):
                self.mst[i].step(d.modal_hat[i], self.nu_modal[i] if self.sfs_paper else 0.0)
                d.modal_dot_hat[i] = self.mst[i].z2
        if not self.sfs_on or not self.have_srs:
            return
        if self.sfs_paper:
            self._sfs_paper()
            return
        N3 = self.N3
        for i in range(2):
            if self.sfs_gain[i] == 0.0:
                continue
            nu_p = -self.sfs_gain[i] * 2.0 * self.sfs_zeta * self.modal_w[i] * d.modal_dot_hat[i]
            n2 = N3[i * 3 + 1] * N3[i * 3 + 1] + N3[i * 3 + 2] * N3[i * 3 + 2]
            if n2 <= 0.0:
                continue
            for j in range(1, 3):
                sfs[j] += N3[i * 3 + j] * nu_p / n2
        for j in range(1, 3):
            sfs[j] = R.clamp(sfs[j], -self.sfs_limit, self.sfs_limit)

    def _sfs_paper(self):
        """Eqs. 56-57: the SRS's AFTSM-ADRC law on each active mode, regulated to zero,
        then the joint-2/3 torques that give those modal accelerations through N3 (the
        minimum-norm solution over the active modes)."""
        d = self.diag
        N3 = self.N3
        sfs = d.torque_sfs_nm
        nu = [0.0, 0.0]
        for i in range(2):
            if self.sfs_gain[i] == 0.0:
                continue
            a = self.sfs_ast[i]
            a.step(-d.modal_hat[i], -d.modal_dot_hat[i], 0.0, self.mst[i].z3)
            nu[i] = self.sfs_gain[i] * a.nu
        t2 = t3 = 0.0
        if self.sfs_gain[0] != 0.0 and self.sfs_gain[1] != 0.0:
            det = N3[1] * N3[5] - N3[2] * N3[4]
            if det != 0.0:
                t2 = (N3[5] * nu[0] - N3[2] * nu[1]) / det
                t3 = (N3[1] * nu[1] - N3[4] * nu[0]) / det
        else:
            for i in range(2):
                n2 = N3[i * 3 + 1] * N3[i * 3 + 1] + N3[i * 3 + 2] * N3[i * 3 + 2]
                if self.sfs_gain[i] != 0.0 and n2 > 0.0:
                    t2 = N3[i * 3 + 1] * nu[i] / n2
                    t3 = N3[i * 3 + 2] * nu[i] / n2
        sfs[1] = R.clamp(t2, -self.sfs_limit, self.sfs_limit)
        sfs[2] = R.clamp(t3, -self.sfs_limit, self.sfs_limit)
        # what the clamped torques ask of each mode: the modal observer's input
        for i in range(2):
            self.nu_modal[i] = N3[i * 3 + 1] * sfs[1] + N3[i * 3 + 2] * sfs[2]

    # ---------------------------------------------------------------- FHS (fast)
    def _fhs_step(self, m, out):
        status = CTRL_OK
        d = self.diag
        h = self._substep_s
        dt = d.t_s - self.t_srs
        dte = d.t_s - self.t_enc
        for j in range(3):
            self.i_sum[j] += self.last_current[j]
            self.i_count[j] += 1
        w = self.vel_ref_weight
        dv = [0.0] * 3
        if self.torque_aided:
            solve3(self.G1, self.dtau_v, dv)
        for j in range(3):
            fresh_p = _joint_fresh(m.fresh, FRESH_PRESSURES, FRESH_PRES_J1, j)
            scale = self.scale[j]
            vel = ((1.0 - w) * (self.z2[j] + dte * (self.nu_applied[j] + self.x3_hat[j]) + dv[j])
                   + w * (d.xd_dot[j] + dt * d.xd_ddot[j]))
            _, A, B, C_pos, C_neg, torque = self._hyd(j, self.z1[j] + dte * self.z2[j], m.pa[j], m.pb[j])
            d.torque_meas_nm[j] = torque
            if self.torque_aided:
                if fresh_p:
                    self.dtau[j] = self.torque_weight[j] * (torque - self.tau_ref[j])
                self.dtau_p[j] += h * self.dtau_v[j] + 0.5 * h * h * self.dtau[j]
                self.dtau_v[j] += h * self.dtau[j]
                a = self.deficit_a
                f = self.dflt
                f[3 * j] = a * f[3 * j] + (1.0 - a) * self.dtau[j]
                f[3 * j + 1] = a * f[3 * j + 1] + (1.0 - a) * f[3 * j]
                f[3 * j + 2] = a * f[3 * j + 2] + (1.0 - a) * f[3 * j + 1]
            known = -B * vel / scale
            smo = self.smo[j]
            smo.A = A
            if fresh_p:
                i_avg = self.i_sum[j] / self.i_count[j]
                smo.C = C_pos / scale if i_avg >= 0.0 else C_neg / scale
                smo.h = h * self.i_count[j]
                smo.step(torque / scale, i_avg, known)
                self.i_sum[j] = 0.0
                self.i_count[j] = 0
            x_now = smo.xh if self.use_smo_state else torque / scale
            if self.predict_age and self.i_count[j] > 0:       # the sample's age (see controllers.pyx)
                age = h * self.i_count[j]
                i_avg = self.i_sum[j] / self.i_count[j]
                c_in = C_pos / scale if i_avg >= 0.0 else C_neg / scale
                g = age if A == 0.0 else -math.expm1(-A * age) / A
                x_now = math.exp(-A * age) * x_now + g * (c_in * i_avg + known + smo.dh)
            xref = (self.tau_ref[j] + self.tau_ref_dot[j] * dt + d.torque_sfs_nm[j]) / scale
            xref_dot = self.tau_ref_dot[j] / scale
            dh = smo.dh if self.dh_ff else 0.0
            ism = self.ism[j]
            ism.A = A
            saved = (ism.integ, ism.e1, ism.s1, ism.u)
            ism.C = C_pos / scale
            ism.step(xref, xref_dot, x_now, known, dh)
            if ism.status & R.SATURATED:
                status |= CTRL_SATURATED
            if ism.u < 0.0:
                ism.integ, ism.e1, ism.s1, ism.u = saved
                ism.C = C_neg / scale
                ism.step(xref, xref_dot, x_now, known, dh)
            out[j] = ism.u
            d.torque_ref_nm[j] = xref * scale
            d.d1_hat[j] = smo.dh
        if self.torque_aided:
            dacc = [0.0] * 3
            solve3(self.G1, self.dtau, dacc)
            for j in range(3):
                d.x3_hat[j] = self.x3_hat[j] + dacc[j]
        return status

    def _law(self, m, out):
        status = CTRL_OK
        d = self.diag
        j_in_cycle = self.k_sub % self._substeps
        fresh = [_joint_fresh(m.fresh, FRESH_ENCODERS, FRESH_ENC_J1, j) for j in range(3)]
        # a late SYNC's sample moved back to the grid time along the observer's velocity
        self.pos_c = [m.pos[j] - m.late * self.z2[j] if self.late_comp and m.late != 0.0 else m.pos[j]
                      for j in range(3)]
        update = None
        if any(fresh) and d.t_s > self.t_enc:
            update = fresh
        elif j_in_cycle == self.srs_substep and d.t_s > self.t_enc:
            update = [False, False, False]     # the law's substep without a sample: predict to now
        if update is not None:
            if self.beso_paper:
                self._beso_update_paper(m, update, d.t_s - self.t_enc, d.t_s)
            else:
                self._beso_update(self.pos_c, update, d.t_s - self.t_enc)
            self.t_enc = d.t_s
        if j_in_cycle == self.srs_substep or not self.have_srs:
            status |= self._srs_step(m)
        self._sfs_step(m)
        status |= self._fhs_step(m, out)
        return status


def _aftsm_from(v):
    """An AFTSM block from the srs.* keys. The schema allows k1 = 0 (the compiled law takes
    it), pyref.validate_reach wants k1 > 0: validate with a placeholder, then set it."""
    k1 = float(v["srs.k1"])
    a = R.AFTSM(v["srs.alpha"], v["srs.beta_s"], v["srs.a"], v["srs.b"], v["srs.p"], v["srs.q"],
                k1 if k1 > 0.0 else 1.0, v["srs.k2"], v["srs.k3"], v["srs.alpha0"], v["srs.beta0"],
                v["srs.c"], v["srs.boundary_layer"], R.INF)
    a.reach.k1 = k1
    return a


# ====================================================================== ADRC
class PyADRCController(PyCompositeController):
    """Twin of controllers.ADRCController: linear ESO in accelerations + NLSEF."""

    law_kind = 1
    eso_torque_frame = False

    def __init__(self, cfg):
        super().__init__(cfg)
        v = cfg.values
        self.omega0 = float(v["adrc.omega0_rad_s"])
        self.gamma_max = [0.0, 0.0, 0.0]
        self.eta = 0.0
        self.sfs_on = False
        self.torque_aided = False
        self.nls = [R.NLSEF(v["adrc.k1"], v["adrc.k2"], v["adrc.a1"], v["adrc.a2"], v["adrc.delta"], R.INF)
                    for _ in range(3)]


# ====================================================================== PID
class PyPIDController(PyController):
    """Twin of controllers.PIDController."""

    def __init__(self, cfg):
        super().__init__(cfg)
        v = cfg.values
        T = self.major_period_s
        self.td = _make_td(v, T)
        self.on_trajectory = v["pid.reference"] == "trajectory"
        self.pst = [R.PID(v["pid.kp_ma_rad"] * 1e-3, v["pid.ki_ma_rad_s"] * 1e-3, v["pid.kd_ma_s_rad"] * 1e-3,
                          v["pid.tau_d_s"], v["pid.kaw_1_s"], T, -self.i_max, self.i_max) for _ in range(3)]
        self.held = [0.0] * 3
        self.have = False

    def _seed(self, m):
        for j in range(3):
            self.td.x1[j] = m.pos[j]
            self.td.x2[j] = 0.0
            self.pst[j].reset()
            self.pst[j].seed(m.pos[j], 0.0)
            self.held[j] = 0.0
        self.have = False

    def _law(self, m, out):
        d = self.diag
        if self.k_sub % self._substeps == self.srs_substep or not self.have:
            pos, vel, acc = self.ref_at(d.t_s)
            if self.on_trajectory:
                for j in range(3):
                    d.xd[j], d.xd_dot[j], d.xd_ddot[j] = pos[j], vel[j], acc[j]
            else:
                self.td.step(pos, vel, acc, d.xd, d.xd_dot, d.xd_ddot)
            for j in range(3):
                self.pst[j].step(d.xd[j], m.pos[j])
                self.held[j] = self.pst[j].u
            self.have = True
        for j in range(3):
            out[j] = self.held[j]
        return CTRL_OK


PY_CONTROLLERS = {"cc": PyCompositeController, "adrc": PyADRCController, "pid": PyPIDController}


def make_py_controller(name, cfg):
    """The pure-Python controller by name ('cc', 'adrc', 'pid'), configured from cfg."""
    try:
        cls = PY_CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(PY_CONTROLLERS)}") from None
    return cls(cfg)
