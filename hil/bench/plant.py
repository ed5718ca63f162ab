"""Plant benchmark (`hdfra-hil bench --section plant`).

The fixed-step compiled plant (RK4, the configured step, 1 ms ZOH substeps) runs
`duration_s` of arm under a prescribed current profile: the rest state's hold currents
plus sinusoids of 3/2/2 mA at 1/1.5/2 Hz on the three valves (spools up to ~240 um,
joints moving, a chamber of joint 2 reaching the cavitation floor). Timed twice:
`run_profile` (the whole run in one nogil call) and a Python loop of `step()` calls
(what the lockstep simulator does per SYNC). The solve_ivp reference (Radau,
rtol 1e-10, one call per ZOH interval: hil.plant.model.reference_trajectory) is timed
on the first `ivp_duration_s` of the same profile; its simulated-seconds-per-wall-second
is compared with the fixed-step plant's, and both trajectories are compared there.
"""
from __future__ import annotations

import os
import platform
import time
from typing import Any

import numpy as np

SUBSTEP_S = 1e-3
PROFILE_MA = np.array([3.0, 2.0, 2.0])
PROFILE_HZ = np.array([1.0, 1.5, 2.0])
PROFILE_PHASE = np.array([0.0, 0.5, 1.0])
TARGET_REALTIME_FACTOR = 50.0


def current_profile(hold: np.ndarray, n: int, dt: float = SUBSTEP_S) -> np.ndarray:
    """(n, 3) valve currents (A): hold + a few mA of sine on each valve."""
    t = np.arange(n) * dt
    sines = 1e-3 * PROFILE_MA * np.sin(2.0 * np.pi * np.outer(t, PROFILE_HZ) + PROFILE_PHASE)
    return np.ascontiguousarray(hold[None, :] + sines)


def run_plant_bench(duration_s: float = 10.0, ivp_duration_s: float = 0.5, repeats: int = 3,
                    params=None, quick: bool = False) -> dict[str, Any]:
    from hil.plant.integrator import CompiledPlant
    from hil.plant.model import reference_trajectory, rest_state
    from hil.plant.params import load_plant_params

    if quick:
        duration_s, ivp_duration_s, repeats = min(duration_s, 2.0), min(ivp_duration_s, 0.2), 2
    params = params or load_plant_params()
    plant = CompiledPlant(params)
    rest = rest_state(params, plant=plant)
    n = int(round(duration_s / SUBSTEP_S))
    currents = current_profile(rest.hold_current_a, n)
    out_q = np.zeros((n, 5))

    # warm-up (first-touch of the code and the arrays), then best of `repeats`
    plant.set_state(rest.y)
    n_warm = min(n, 200)
    plant.run_profile(currents[:n_warm], SUBSTEP_S, out_q[:n_warm])
    walls = []
    for _ in range(max(1, repeats)):
        plant.set_state(rest.y)
        t0 = time.perf_counter()
        plant.run_profile(currents, SUBSTEP_S, out_q)
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    final = plant.get_state()
    if not np.all(np.isfinite(final)):
        raise FloatingPointError("plant state became non-finite during the benchmark")

    # fixed-step, Python loop of step() (the simulator's per-SYNC path)
    plant.set_state(rest.y)
    t0 = time.perf_counter()
    for k in range(n):
        plant.step(currents[k], SUBSTEP_S)
    wall_step = time.perf_counter() - t0

    # solve_ivp reference on the first part of the same profile
    n_ivp = max(1, int(round(ivp_duration_s / SUBSTEP_S)))
    t0 = time.perf_counter()
    ref = reference_trajectory(params, rest.y, lambda k: currents[k], n_ivp, SUBSTEP_S)
    wall_ivp = time.perf_counter() - t0
    err = np.abs(ref[:, :5] - out_q[:n_ivp]).max(axis=0)

    rtf = duration_s / wall
    rtf_ivp = n_ivp * SUBSTEP_S / wall_ivp
    steps = n * int(round(SUBSTEP_S / plant.h))
    return {
        "duration_s": duration_s,
        "integrator_step_s": plant.h,
        "substep_s": SUBSTEP_S,
        "rk4_steps": steps,
        "profile": "rest hold currents + [3, 2, 2] mA sin(2 pi [1, 1.5, 2] Hz t + [0, 0.5, 1])",
        "wall_s": wall,
        "wall_s_all_repeats": walls,
        "realtime_factor": rtf,
        "target_realtime_factor": TARGET_REALTIME_FACTOR,
        "meets_target": bool(rtf >= TARGET_REALTIME_FACTOR),
        "us_per_rk4_step": 1e6 * wall / steps,
        "us_per_substep": 1e6 * wall / n,
        "step_loop_wall_s": wall_step,
        "step_loop_realtime_factor": duration_s / wall_step,
        "solve_ivp_duration_s": n_ivp * SUBSTEP_S,
        "solve_ivp_method": "Radau, rtol 1e-10, one call per 1 ms ZOH interval",
        "solve_ivp_wall_s": wall_ivp,
        "solve_ivp_realtime_factor": rtf_ivp,
        "solve_ivp_ratio": rtf / rtf_ivp,
        "solve_ivp_ratio_note": "simulated seconds per wall second, fixed-step / solve_ivp",
        "solve_ivp_max_joint_diff_rad": err[:3].tolist(),
        "final_q": final[:5].tolist(),
        "machine": {"cpu": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                    "python": platform.python_version()},
    }


def format_plant(r: dict[str, Any]) -> str:
    lines = [
        f"  fixed-step RK4, h = {r['integrator_step_s']:g} s, {r['duration_s']:g} s of arm ({r['rk4_steps']} steps), "
        f"profile: {r['profile']}",
        f"  {'path':<44}{'sim s':>8}{'wall s':>10}{'sim s / wall s':>16}",
        f"  {'run_profile (one nogil call), best of ' + str(len(r['wall_s_all_repeats'])):<44}"
        f"{r['duration_s']:8.2f}{r['wall_s']:10.4f}{r['realtime_factor']:16.1f}",
        f"  {'step() per 1 ms substep from Python':<44}{r['duration_s']:8.2f}{r['step_loop_wall_s']:10.4f}"
        f"{r['step_loop_realtime_factor']:16.1f}",
        f"  {'solve_ivp ' + r['solve_ivp_method'].split(',')[0] + ' (shorter run)':<44}{r['solve_ivp_duration_s']:8.2f}"
        f"{r['solve_ivp_wall_s']:10.4f}{r['solve_ivp_realtime_factor']:16.3f}",
        f"  realtime factor {r['realtime_factor']:.1f} (target >= {r['target_realtime_factor']:g}: "
        f"{'met' if r['meets_target'] else 'NOT met'}); {r['us_per_rk4_step']:.2f} us per RK4 step",
        f"  solve_ivp ratio (fixed-step / solve_ivp, sim s per wall s) = {r['solve_ivp_ratio']:.0f}",
        "  max |fixed-step - solve_ivp| over the reference run [rad] = "
        + ", ".join(f"{e:.2e}" for e in r["solve_ivp_max_joint_diff_rad"]),
    ]
    return "\n".join(lines)
