"""`hdfra-hil bench`, section hil: the HIL rig's own speed.

A 10 s lockstep run of CC over python-can's virtual bus (plant simulator thread +
controller node, every frame through the codec), timed on the wall clock. Target: at
most 5 s (at least twice as fast as real time). JSON: hil.lockstep_10s_wall_s.
"""
from __future__ import annotations

import time

TARGET_WALL_S = 5.0


def run_hil_bench(quick: bool = False, duration_s: float | None = None) -> dict:
    from .harness import run_case

    duration = duration_s or (1.0 if quick else 10.0)
    t0 = time.perf_counter()
    result = run_case("cc", "paper-nominal", transport="virtual", mode="lockstep", duration_s=duration)
    total = time.perf_counter() - t0
    loop = result.summary["wall_s"]
    scaled = loop * 10.0 / duration
    return {
        "duration_s": duration,
        "lockstep_10s_wall_s": scaled,
        "loop_wall_s": loop,
        "total_wall_s_incl_boot": total,
        "realtime_factor": duration / loop,
        "substep_us": loop / (duration / result.summary["major_period_s"] * result.summary["substeps"]) * 1e6,
        "target_wall_s": TARGET_WALL_S,
        "meets_target": scaled <= TARGET_WALL_S,
        "frames": result.summary["bus"]["frames_sent"] + result.summary["bus"]["frames_received"],
        "rmse_ss_rad": result.summary["metrics"]["rmse_ss_rad"],
        "note": "scaled from the run's duration when not 10 s" if duration != 10.0 else "",
    }


def format_hil(r: dict) -> str:
    return "\n".join([
        f"  lockstep CC over virtual, {r['duration_s']:g} s simulated: loop {r['loop_wall_s']:.2f} s wall "
        f"({r['substep_us']:.0f} us per substep, {r['frames']} frames), "
        f"{r['total_wall_s_incl_boot']:.2f} s with boot",
        f"  10 s lockstep wall time {r['lockstep_10s_wall_s']:.2f} s (target <= {r['target_wall_s']:g} s: "
        f"{'met' if r['meets_target'] else 'NOT met'}); realtime factor {r['realtime_factor']:.2f}",
    ])
