"""Desired trajectories (the controller's reference): three expressions of t, or a CSV of
t and three angles. Used by the deployed controller (hdfra-rt run) and the HIL rig.

The reference table given to the controller holds position, velocity and acceleration
per joint, sampled at the substep. Expressions are differentiated symbolically-free:
a safe evaluator over numpy with complex-step derivatives (exact to rounding for the
analytic functions allowed). A CSV is interpolated with a C2 cubic spline.
"""
from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np

from hdfra_rt.errors import UserError

_FUNCS = {name: getattr(np, name) for name in ("sin", "cos", "tan", "exp", "sqrt", "tanh", "arctan", "sinh", "cosh")}
_FUNCS.update(pi=math.pi, e=math.e)
_ALLOWED = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Call, ast.Name, ast.Load, ast.Constant,
            ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd)


def _compile(expr: str):
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError as exc:
        raise UserError(f"--trajectory: cannot parse {expr!r}: {exc.msg}") from None
    for node in ast.walk(tree):
        if not isinstance(node, _ALLOWED):
            raise UserError(f"--trajectory: {expr!r}: {type(node).__name__} is not allowed")
        if isinstance(node, ast.Name) and node.id != "t" and node.id not in _FUNCS:
            raise UserError(f"--trajectory: {expr!r}: unknown name {node.id!r} (use t, sin, cos, exp, ...)")
    code = compile(tree, "<trajectory>", "eval")
    return lambda t: eval(code, {"__builtins__": {}}, {**_FUNCS, "t": t})  # noqa: S307 - AST-checked


def _table_from_functions(funcs, t: np.ndarray) -> np.ndarray:
    table = np.empty((t.size, 3, 3))
    h = 1e-20
    for j, f in enumerate(funcs):
        pos = np.real(np.broadcast_to(f(t.astype(complex)), t.shape))
        vel = np.imag(np.broadcast_to(f(t + 1j * h), t.shape)) / h
        # second derivative: complex step on the first (central difference on the exact vel)
        dt = 1e-5
        acc = (np.imag(f(t + dt + 1j * h)) - np.imag(f(t - dt + 1j * h))) / (2 * dt * h)
        table[:, j, 0], table[:, j, 1], table[:, j, 2] = pos, vel, acc
    if not np.all(np.isfinite(table)):
        raise UserError("--trajectory: the expressions are not finite over the run")
    return table


def reference_table(spec, duration_s: float, dt_s: float) -> np.ndarray:
    """(n, 3, 3) table of [joint][pos, vel, acc] from t = 0 to duration + 1 sample."""
    n = int(round(duration_s / dt_s)) + 2
    t = np.arange(n) * dt_s
    if isinstance(spec, (tuple, list)):
        exprs = list(spec)
    elif isinstance(spec, str) and Path(spec).suffix.lower() == ".csv":
        return _table_from_csv(Path(spec), t)
    else:
        exprs = [s for s in str(spec).split(";")]
    if len(exprs) != 3:
        raise UserError(f"--trajectory: expected three expressions separated by ';', got {len(exprs)}")
    return _table_from_functions([_compile(e) for e in exprs], t)


def _table_from_csv(path: Path, t: np.ndarray) -> np.ndarray:
    from scipy.interpolate import CubicSpline

    try:
        data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise UserError(f"--trajectory {path}: cannot read CSV of t and three angles: {exc}") from None
    if data.shape[1] != 4 or data.shape[0] < 4:
        raise UserError(f"--trajectory {path}: expected rows 't, g1, g2, g3' (at least 4), got shape {data.shape}")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise UserError(f"--trajectory {path}: time column must increase strictly")
    spline = CubicSpline(data[:, 0], data[:, 1:], bc_type="natural")
    tc = np.clip(t, data[0, 0], data[-1, 0])
    table = np.empty((t.size, 3, 3))
    for k in range(3):
        table[:, :, k] = spline(tc, k)
    return table


PAPER_TRAJECTORY = ("cos(2*t)", "0.8*sin(1.5*t)", "0.3*sin(1.2*t)")


def paper_reference_table(spec: str | None, duration_s: float, dt_s: float) -> np.ndarray:
    """The reference table of the paper's trajectory (section 5), or of `spec`."""
    return reference_table(spec or PAPER_TRAJECTORY, duration_s, dt_s)
