"""Can the simulated arm follow a reference at all? Checked before a HIL run starts.

Three checks on the reference table (position, velocity, acceleration per joint):

1. joint range and joint speed against the safety supervisor's limits (safety.toml;
   hdfra_rt.reference.check_joint_limits): beyond them the supervisor trips at once;
2. torque: the rigid-model demand D[:3,:3] qdd + h[:3] (what model-info computes for the
   paper's trajectory, hil/plant/info.py) against the actuator's stall capacity at the
   same pose and in the demanded direction;
3. speed under load: the valve's load-flow parabola, |v| <= v0(q) sqrt(1 - tau/tau_stall),
   v0 the no-load speed at full opening (model-info's speed capacity at that pose): a
   valve-controlled actuator loses speed as its load pressure rises.

A reference beyond capacity (a ratio above 1 in 2 or 3) or beyond the limits (1) is an
error: the arm cannot follow it, the run would only measure saturation. A ratio above
``WARN_FRACTION`` (the controller clips its torque references at 80 % of the nominal
stall capacity, ``limits.torque_capacity_fraction``) is a warning carried in the result
(``reference.warnings``) and printed: the run is meaningful, but the controller works at
its torque limit. Torques are evaluated on at most ``MAX_SAMPLES`` evenly spaced samples
plus, per joint, the samples of largest |acceleration| and |speed|.
"""
from __future__ import annotations

import numpy as np

from hdfra_rt.errors import UserError
from hdfra_rt.reference import check_joint_limits

from .plant.info import inverse_dynamics, speed_capacity, torque_capacity

MAX_SAMPLES = 2000
WARN_FRACTION = 0.8


def _sample_indices(table: np.ndarray) -> np.ndarray:
    n = table.shape[0]
    idx = set(np.linspace(0, n - 1, min(n, MAX_SAMPLES)).astype(int).tolist())
    for j in range(3):
        idx.add(int(np.argmax(np.abs(table[:, j, 2]))))
        idx.add(int(np.argmax(np.abs(table[:, j, 1]))))
    return np.array(sorted(idx))


def check_reference(table: np.ndarray, dt_s: float, plant_params, safety_cfg=None) -> dict:
    """Raise UserError if the reference is infeasible; else {'warnings': [...],
    'torque_ratio': [...], 'speed_ratio': [...]} (ratios: the worst demand over capacity
    per joint)."""
    from hdfra_rt.safety.config import load_safety_config

    from .plant.integrator import CompiledPlant

    cfg = safety_cfg or load_safety_config()
    check_joint_limits(table, dt_s, cfg["limits.position_min_rad"], cfg["limits.position_max_rad"],
                       cfg["limits.velocity_max_rad_s"], f"limits.* of {cfg.source}")
    idx = _sample_indices(table)
    g, gd, gdd = table[idx, :, 0], table[idx, :, 1], table[idx, :, 2]
    tau = inverse_dynamics(CompiledPlant(plant_params), g, gd, gdd)
    torque_ratio = np.zeros(3)
    speed_ratio = np.zeros(3)
    worst_t = np.zeros((2, 3))
    for k, i in enumerate(idx):
        pos, neg = torque_capacity(plant_params, g[k])
        cap = np.where(tau[k] >= 0, pos, neg)
        tr = np.abs(tau[k]) / cap
        v0 = speed_capacity(plant_params, g[k])
        # speed limit under this load (load-flow parabola); at stall it is zero
        envelope = v0 * np.sqrt(np.clip(1.0 - tr, 0.0, 1.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            sr = np.where(envelope > 0, np.abs(gd[k]) / envelope, np.where(np.abs(gd[k]) > 0, np.inf, 0.0))
        for ratio, store, row in ((tr, torque_ratio, 0), (sr, speed_ratio, 1)):
            worse = ratio > store
            store[worse] = ratio[worse]
            worst_t[row, worse] = i * dt_s
    for j in range(3):
        if torque_ratio[j] > 1.0:
            raise UserError(f"--trajectory: joint {j + 1} needs {torque_ratio[j]:.2f} x its actuator's stall torque "
                            f"at t = {worst_t[0, j]:.4g} s (rigid model, hdfra-hil model-info): the arm cannot follow it")
        if speed_ratio[j] > 1.0:
            raise UserError(f"--trajectory: joint {j + 1} moves {speed_ratio[j]:.2f} x faster than its valve allows "
                            f"under that load at t = {worst_t[1, j]:.4g} s (no-load speed "
                            f"{speed_capacity(plant_params, table[int(round(worst_t[1, j] / dt_s)), :, 0])[j]:.3g} "
                            "rad/s, hdfra-hil model-info): the arm cannot follow it")
    warnings = []
    for j in range(3):
        for ratio, what, t_w, why in (
                (torque_ratio[j], "stall torque", worst_t[0, j], "the controller clips its torque references there"),
                (speed_ratio[j], "speed the valve allows under that load", worst_t[1, j],
                 "the valve runs near full opening, with little left to correct errors")):
            if ratio > WARN_FRACTION:
                warnings.append(f"joint {j + 1} needs {100 * ratio:.0f} % of its {what} at t = {t_w:.4g} s "
                                f"(above {100 * WARN_FRACTION:.0f} %: {why})")
    return {"warnings": warnings, "torque_ratio": torque_ratio.tolist(), "speed_ratio": speed_ratio.tolist(),
            "samples_checked": int(idx.size)}

