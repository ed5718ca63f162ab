"""The cases of a sweep: parameter points drawn from the spec's distributions, crossed
with the controllers.

Every sampled parameter and every categorical factor with more than one option
(scenario, trajectory, seed) is one dimension of the unit hypercube. ``lhs`` draws a
Latin hypercube (``scipy.stats.qmc.LatinHypercube``: each dimension stratified into
``points`` equal bins, one point per bin), ``random`` independent uniforms; both from
``numpy.random.default_rng(seed)``. A coordinate u in [0, 1) becomes a value through
the distribution's inverse CDF (uniform, loguniform, normal optionally truncated to
[low, high], a list: ``values[floor(u n)]``). Each point is run with every controller
(paired comparisons: the controllers meet the same arms), so
``case = point * len(controllers) + controller index``. The plan depends only on the
spec: the same spec and seed give the same rows for any number of workers.
"""
from __future__ import annotations

import hashlib
import math

import numpy as np

from . import overrides as ov
from .spec import Parameter, SweepSpec, base_value


def unit_points(method: str, n: int, d: int, seed) -> np.ndarray:
    """(n, d) coordinates in [0, 1)."""
    rng = np.random.default_rng(seed)
    if d == 0:
        return np.zeros((n, 0))
    if method == "lhs":
        from scipy.stats import qmc

        return qmc.LatinHypercube(d=d, rng=rng).random(n)
    return rng.random((n, d))


def value_of(p: Parameter, u: float) -> float:
    """The parameter's value at coordinate u (inverse CDF)."""
    if p.distribution == "uniform":
        v = p.low + u * (p.high - p.low)
    elif p.distribution == "loguniform":
        v = math.exp(math.log(p.low) + u * (math.log(p.high) - math.log(p.low)))
    elif p.distribution == "normal":
        from scipy.special import ndtr, ndtri

        lo = 0.0 if p.low is None else float(ndtr((p.low - p.mean) / p.std))
        hi = 1.0 if p.high is None else float(ndtr((p.high - p.mean) / p.std))
        q = min(max(lo + u * (hi - lo), 1e-12), 1.0 - 1e-12)
        v = p.mean + p.std * float(ndtri(q))
        if p.low is not None:
            v = max(v, p.low)
        if p.high is not None:
            v = min(v, p.high)
    else:
        v = p.values[min(int(u * len(p.values)), len(p.values) - 1)]
    v = float(v)
    return float(round(v)) if p.integer else v


def _pick(options: tuple, u: float):
    return options[min(int(u * len(options)), len(options) - 1)]


def point_overrides(params, values, plant_file: str = "", config_file: str = "") -> dict:
    """The override mapping of one point (relative parameters scale their base values)."""
    over = ov.empty()
    for p, v in zip(params, values):
        for key in p.keys:
            x = v
            if p.relative:
                base = base_value(key, plant_file, config_file)
                if p.index is not None:
                    base = base[p.index]
                if isinstance(base, (list, tuple)):
                    for i, b in enumerate(base):
                        over = ov.apply_value(over, key, float(b) * v, i, plant_file, config_file)
                    continue
                x = float(base) * v
                if p.integer:
                    x = float(round(x))
            over = ov.apply_value(over, key, x, p.index, plant_file, config_file)
    return over


def plan(spec: SweepSpec, *, points: int | None = None, seed=None, controllers=None,
         duration_s: float | None = None, case_offset: int = 0) -> list[dict]:
    """The input rows of every case (see the module docstring); ``points``, ``seed``,
    ``controllers``, ``duration_s`` override the spec's (tune draws its own sets)."""
    points = spec.points if points is None else points
    seed = spec.seed if seed is None else seed
    controllers = tuple(controllers or spec.controllers)
    duration = spec.duration_s if duration_s is None else duration_s
    factors = [("scenario", spec.scenarios), ("trajectory", tuple(spec.trajectories)), ("seed", spec.seeds)]
    varying = [f for f in factors if len(f[1]) > 1]
    u = unit_points(spec.method, points, len(spec.parameters) + len(varying), seed)
    rows = []
    for i in range(points):
        values = [value_of(p, u[i, d]) for d, p in enumerate(spec.parameters)]
        picked = {name: opts[0] for name, opts in factors}
        for d, (name, opts) in enumerate(varying):
            picked[name] = _pick(opts, u[i, len(spec.parameters) + d])
        over = point_overrides(spec.parameters, values, spec.plant_file, spec.config_file)
        traj = spec.trajectories[picked["trajectory"]]
        for c, controller in enumerate(controllers):
            row = {
                "case": case_offset + i * len(controllers) + c,
                "point": i,
                "controller": controller,
                "scenario": picked["scenario"],
                "trajectory": picked["trajectory"],
                "trajectory_spec": "" if traj == "paper" else traj,
                "seed": int(picked["seed"]),
                "duration_s": float(duration),
                "transport": spec.transport,
                "plant_file": spec.plant_file,
                "config_file": spec.config_file,
                **{p.name: v for p, v in zip(spec.parameters, values)},
                "overrides": ov.dumps(over),
            }
            row["inputs_hash"] = inputs_hash(row)
            rows.append(row)
    return rows


INPUT_KEYS = ("controller", "scenario", "trajectory_spec", "seed", "duration_s", "transport", "plant_file",
              "config_file", "overrides")


def inputs_hash(row) -> str:
    """What makes a case: a finished row is reused on resume only if this matches."""
    parts = [str(row["controller"]), str(row["scenario"]), str(row["trajectory_spec"]), str(int(row["seed"])),
             repr(float(row["duration_s"])), str(row["transport"]), str(row["plant_file"]),
             str(row["config_file"]), str(row["overrides"])]
    text = "\x1f".join(parts)
    return hashlib.sha1(text.encode()).hexdigest()[:16]
