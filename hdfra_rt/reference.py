"""Desired trajectories (the controller's reference): three expressions of t, or a CSV of
t and three angles. Used by the deployed controller (hdfra-rt run) and the HIL rig.

The reference table given to the controller holds position, velocity and acceleration
per joint, sampled at the substep.

Expressions are user input, so they are never run as Python: the text is parsed
(``ast``) and then evaluated by a small interpreter over numpy arrays that knows only
numbers, ``t``, ``pi``, ``e``, + - * / ** and the functions in ``FUNCS`` with one
argument each. Bounds, each a one-line ``UserError`` naming the option and the
expression: at most ``MAX_CHARS`` characters, ``MAX_NODES`` syntax nodes and ``MAX_DEPTH``
levels of nesting; arithmetic is IEEE floating point (``9**9**9**9`` is ``inf`` at once,
never a big-integer power), and an expression whose evaluation over the run would take
more than ``EVAL_BUDGET_S`` (estimated on a short probe) is refused before it is
evaluated. The position must be a finite real number at every sample
(``sqrt(-1-t)``, ``1/0``, ``exp(1000*t)`` are refused with the first bad time);
velocity and acceleration come from complex-step derivatives (exact to rounding for
these analytic functions) and must be finite too. A CSV must hold finite numbers; it is
interpolated with a C2 cubic spline and held at its end points (zero speed) outside its
time span.

``check_joint_limits`` compares a table with the joint position and speed limits the
safety supervisor enforces (a reference beyond them would trip it at once); the HIL rig
adds the plant's speed and torque capacity (hil/feasibility.py).
"""
from __future__ import annotations

import ast
import math
import time
from pathlib import Path

import numpy as np

from hdfra_rt.errors import UserError

FUNCS = {name: getattr(np, name) for name in ("sin", "cos", "tan", "exp", "sqrt", "tanh", "arctan", "sinh", "cosh")}
CONSTANTS = {"pi": math.pi, "e": math.e}
MAX_CHARS = 500            # per expression
MAX_NODES = 200            # syntax nodes per expression
MAX_DEPTH = 32             # nesting levels of the syntax tree
EVAL_BUDGET_S = 20.0       # estimated evaluation time of the three expressions over the run
MAX_SAMPLES = 10_000_000   # rows of the table (72 bytes each): 2.8 h at 1 ms
_PROBE_SAMPLES = 2000
_BINOPS = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide,
           ast.Pow: np.power}
_UNARY = {ast.USub: np.negative, ast.UAdd: np.positive}


def _bad(expr: str, problem: str, source: str = "--trajectory") -> UserError:
    shown = expr if len(expr) <= 60 else expr[:57] + "..."
    return UserError(f"{source} {shown!r}: {problem}")


def _depth_and_size(tree: ast.AST) -> tuple[int, int]:
    """(nesting depth, node count), iteratively (a deep tree must not recurse here)."""
    depth = count = 0
    stack = [(tree, 1)]
    while stack:
        node, d = stack.pop()
        count += 1
        depth = max(depth, d)
        stack.extend((child, d + 1) for child in ast.iter_child_nodes(node))
    return depth, count


class Expression:
    """One checked expression of t; ``evaluate(t)`` works on float or complex arrays."""

    def __init__(self, text: str):
        self.text = text = str(text).strip()
        if not text:
            raise _bad(text, "empty expression (use 0 for a joint held at zero)")
        if len(text) > MAX_CHARS:
            raise _bad(text, f"{len(text)} characters, at most {MAX_CHARS} are accepted")
        try:
            tree = ast.parse(text, mode="eval")
        except SyntaxError as exc:
            raise _bad(text, f"cannot parse: {exc.msg}") from None
        except (RecursionError, MemoryError, ValueError):
            raise _bad(text, f"nested too deeply (at most {MAX_DEPTH} levels)") from None
        depth, size = _depth_and_size(tree)
        if depth > MAX_DEPTH:
            raise _bad(text, f"nested {depth} levels deep, at most {MAX_DEPTH} are accepted")
        if size > MAX_NODES:
            raise _bad(text, f"{size} terms and operators, at most {MAX_NODES} are accepted")
        self._check(tree.body)
        self.tree = tree.body

    def _check(self, node: ast.AST) -> None:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise _bad(self.text, f"{node.value!r} is not a real number")
            try:
                value = float(node.value)
            except OverflowError:
                value = math.inf
            if not math.isfinite(value):
                raise _bad(self.text, f"the constant {ast.get_source_segment(self.text, node) or node.value} "
                                      "is not a finite number")
        elif isinstance(node, ast.Name):
            if node.id in FUNCS:
                raise _bad(self.text, f"{node.id} is a function: write {node.id}(...)")
            if node.id != "t" and node.id not in CONSTANTS:
                raise _bad(self.text, f"unknown name {node.id!r} (use t, pi, e, {', '.join(FUNCS)})")
        elif isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            self._check(node.left)
            self._check(node.right)
        elif isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            self._check(node.operand)
        elif isinstance(node, ast.Call):
            name = node.func.id if isinstance(node.func, ast.Name) else None
            if name not in FUNCS:
                what = name or type(node.func).__name__
                raise _bad(self.text, f"{what}(...) is not a function here (use {', '.join(FUNCS)})")
            if node.keywords or len(node.args) != 1 or isinstance(node.args[0], ast.Starred):
                raise _bad(self.text, f"{name} takes exactly one argument")
            self._check(node.args[0])
        else:
            what = type(getattr(node, "op", node)).__name__
            raise _bad(self.text, f"{what} is not allowed (numbers, t, pi, e, + - * / ** and "
                                  f"{', '.join(FUNCS)})")

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            return np.broadcast_to(self._eval(self.tree, t), t.shape)

    def _eval(self, node: ast.AST, t: np.ndarray):
        if isinstance(node, ast.Constant):
            return np.float64(node.value)
        if isinstance(node, ast.Name):
            return t if node.id == "t" else np.float64(CONSTANTS[node.id])
        if isinstance(node, ast.BinOp):
            return _BINOPS[type(node.op)](self._eval(node.left, t), self._eval(node.right, t))
        if isinstance(node, ast.UnaryOp):
            return _UNARY[type(node.op)](self._eval(node.operand, t))
        return FUNCS[node.func.id](self._eval(node.args[0], t))


def _first_bad(expr: Expression, t: np.ndarray, values: np.ndarray, what: str) -> UserError:
    i = int(np.argmax(~np.isfinite(values)))
    return _bad(expr.text, f"{what} is not a finite real number at t = {t[i]:.6g} s")


def _check_budget(exprs: list[Expression], n: int) -> None:
    probe = np.linspace(0.0, 1.0, _PROBE_SAMPLES) + 0j
    t0 = time.perf_counter()
    for ex in exprs:
        ex.evaluate(probe)
    per_sample = (time.perf_counter() - t0) / _PROBE_SAMPLES
    # position + complex step + two shifted complex steps: four evaluations per sample
    estimate = 4.0 * per_sample * n
    if estimate > EVAL_BUDGET_S:
        raise UserError(f"--trajectory: evaluating the expressions over {n} samples would take about "
                        f"{estimate:.0f} s (budget {EVAL_BUDGET_S:g} s): simplify them or shorten the run")


def _table_from_expressions(exprs: list[Expression], t: np.ndarray) -> np.ndarray:
    _check_budget(exprs, t.size)
    table = np.empty((t.size, 3, 3))
    h = 1e-20
    dt = 1e-5
    for j, ex in enumerate(exprs):
        pos = ex.evaluate(t.astype(np.float64))
        if not np.all(np.isfinite(pos)):
            raise _first_bad(ex, t, pos, "the position")
        vel = np.imag(ex.evaluate(t + 1j * h)) / h
        if not np.all(np.isfinite(vel)):
            raise _first_bad(ex, t, vel, "the velocity")
        # second derivative: complex step on the first (central difference on the exact vel)
        acc = (np.imag(ex.evaluate(t + dt + 1j * h)) - np.imag(ex.evaluate(t - dt + 1j * h))) / (2 * dt * h)
        if not np.all(np.isfinite(acc)):
            raise _first_bad(ex, t, acc, "the acceleration")
        table[:, j, 0], table[:, j, 1], table[:, j, 2] = pos, vel, acc
    return table


def _check_span(duration_s: float, dt_s: float) -> int:
    if not (math.isfinite(duration_s) and duration_s > 0 and math.isfinite(dt_s) and dt_s > 0):
        raise UserError(f"reference: duration {duration_s!r} s and step {dt_s!r} s must be finite and > 0")
    n = int(round(duration_s / dt_s)) + 2
    if n > MAX_SAMPLES:
        raise UserError(f"reference: {duration_s:g} s at {dt_s:g} s is {n} samples ({n * 72 / 1e6:.0f} MB), "
                        f"more than {MAX_SAMPLES:.0e}")
    return n


def reference_table(spec, duration_s: float, dt_s: float) -> np.ndarray:
    """(n, 3, 3) table of [joint][pos, vel, acc] from t = 0 to duration + 1 sample."""
    n = _check_span(duration_s, dt_s)
    t = np.arange(n) * dt_s
    if isinstance(spec, (tuple, list)):
        texts = list(spec)
    elif isinstance(spec, str) and Path(spec).suffix.lower() == ".csv":
        return _table_from_csv(Path(spec), t)
    else:
        texts = str(spec).split(";")
    if len(texts) != 3:
        raise UserError(f"--trajectory: expected three expressions separated by ';', got {len(texts)}")
    return _table_from_expressions([Expression(x) for x in texts], t)


def _table_from_csv(path: Path, t: np.ndarray) -> np.ndarray:
    from scipy.interpolate import CubicSpline

    if path.is_dir():
        raise UserError(f"--trajectory {path}: is a folder, expected a CSV file")
    try:
        try:
            data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
        except ValueError:
            # a first line of column names ("t,g1,g2,g3") is allowed
            data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2, skiprows=1)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"--trajectory {path}: cannot read CSV of t and three angles: {exc}") from None
    if data.ndim != 2 or data.shape[1] != 4 or data.shape[0] < 4:
        raise UserError(f"--trajectory {path}: expected rows 't, g1, g2, g3' (at least 4), got shape {data.shape}")
    bad = ~np.all(np.isfinite(data), axis=1)
    if bad.any():
        raise UserError(f"--trajectory {path}: row {int(np.argmax(bad)) + 1} of the data holds a value that "
                        "is not a finite number")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise UserError(f"--trajectory {path}: time column must increase strictly")
    spline = CubicSpline(data[:, 0], data[:, 1:], bc_type="natural")
    inside = (t >= data[0, 0]) & (t <= data[-1, 0])
    tc = np.clip(t, data[0, 0], data[-1, 0])
    table = np.empty((t.size, 3, 3))
    table[:, :, 0] = spline(tc)
    for k in (1, 2):
        # outside its time span the reference holds its end point: at rest
        table[:, :, k] = np.where(inside[:, None], spline(tc, k), 0.0)
    return table


def check_joint_limits(table: np.ndarray, dt_s: float, pos_min, pos_max, vel_max,
                       source: str = "the safety limits") -> None:
    """Refuse a reference that leaves the joint range or exceeds the joint speed limits
    (the safety supervisor would trip on them at once)."""
    for j in range(3):
        pos, vel = table[:, j, 0], table[:, j, 1]
        out = (pos < pos_min[j]) | (pos > pos_max[j])
        if out.any():
            i = int(np.argmax(out))
            raise UserError(f"--trajectory: joint {j + 1} reaches {pos[i]:.4g} rad at t = {i * dt_s:.4g} s, "
                            f"outside its range [{pos_min[j]:g}, {pos_max[j]:g}] rad ({source})")
        fast = np.abs(vel) > vel_max[j]
        if fast.any():
            i = int(np.argmax(fast))
            raise UserError(f"--trajectory: joint {j + 1} moves at {vel[i]:.4g} rad/s at t = {i * dt_s:.4g} s, "
                            f"above its speed limit {vel_max[j]:g} rad/s ({source})")


PAPER_TRAJECTORY = ("cos(2*t)", "0.8*sin(1.5*t)", "0.3*sin(1.2*t)")


def paper_reference_table(spec: str | None, duration_s: float, dt_s: float) -> np.ndarray:
    """The reference table of the paper's trajectory (section 5), or of `spec`."""
    return reference_table(spec or PAPER_TRAJECTORY, duration_s, dt_s)
