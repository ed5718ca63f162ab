"""`hdfra-hil bench`, section hil: the HIL rig's own speed, over the bus and direct.

Over the bus: a 10 s lockstep run of CC over python-can's virtual bus (plant simulator
thread + controller node, every frame through the codec), timed on the wall clock.
Target: at most 5 s (at least twice as fast as real time). JSON: hil.lockstep_10s_wall_s.

Direct: a 10 s CC case on ``--transport direct`` with the compiled loop
(hil.transports.direct_loop), best of ``repeats`` loop wall times (the machines are
shared: the best run is the least disturbed one), with the whole case (set-up, loop,
metrics), the process CPU time and the plant's own share (the same current sequence
through ``CompiledPlant.run_profile``) beside it. Target: at most 0.3 s.
JSON: hil.direct_10s_wall_s, hil.direct.*. Parity: the six table5 cases (CC, ADRC, PID x
nominal, disturbed) on the compiled loop and on the Python device models (the
reference), every metric per joint within 1 % (hil.direct_parity.*).
"""
from __future__ import annotations

import time

TARGET_WALL_S = 5.0
TARGET_DIRECT_WALL_S = 0.3
PARITY_TOLERANCE = 0.01
TABLE5_CASES = tuple((c, s) for s in ("paper-nominal", "paper-disturbed") for c in ("cc", "adrc", "pid"))


def run_hil_bench(quick: bool = False, duration_s: float | None = None) -> dict:
    from ..harness import run_case

    duration = duration_s or (1.5 if quick else 10.0)   # past the 1 s settling time the metrics start at
    t0 = time.perf_counter()
    result = run_case("cc", "paper-nominal", transport="virtual", mode="lockstep", duration_s=duration)
    total = time.perf_counter() - t0
    wall = result.summary["wall_s"]                 # commissioning + the loop + the safe stop
    loop = result.summary["loop_wall_s"]            # the loop alone
    # a 10 s run: its own commissioning and stop once, the loop scaled (a quick run's start-up
    # scaled by 10 / 1.5 would read 2x slow)
    scaled = (wall - loop) + loop * 10.0 / duration
    out = {
        "duration_s": duration,
        "lockstep_10s_wall_s": scaled,
        "wall_s": wall,
        "loop_wall_s": loop,
        "total_wall_s_incl_boot": total,
        "realtime_factor": duration / loop,
        "substep_us": loop / (duration / result.summary["major_period_s"] * result.summary["substeps"]) * 1e6,
        "target_wall_s": TARGET_WALL_S,
        "meets_target": scaled <= TARGET_WALL_S,
        "frames": result.summary["bus"]["frames_sent"] + result.summary["bus"]["frames_received"],
        "rmse_ss_rad": result.summary["metrics"]["rmse_ss_rad"],
        "note": "the loop scaled from the run's duration, commissioning and stop once" if duration != 10.0 else "",
    }
    direct = run_direct_bench(quick)
    out["direct_10s_wall_s"] = direct["wall_10s_s"]
    out["direct"] = direct
    out["direct_parity"] = run_direct_parity(1.2 if quick else 10.0)
    return out


def run_direct_bench(quick: bool = False, repeats: int = 3) -> dict:
    """The compiled direct loop on a CC nominal case (10 s, or 2 s scaled when quick)."""
    import numpy as np

    from ..plant.model import Plant
    from ..scenarios import get_scenario
    from ..transports.direct import compiled_config, run_direct

    duration = 2.0 if quick else 10.0
    repeats = 1 if quick else repeats
    loop_walls, loop_cpus, case_walls, cpus, plant_walls = [], [], [], [], []
    plant = Plant()
    rest = plant.reset()
    cfg = compiled_config()                 # the bus profile the compiled loop models
    run_direct("cc", get_scenario("paper-nominal", 0), ctrl_cfg=cfg, duration_s=1.05)     # warm-up: imports, first touch
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        res = run_direct("cc", get_scenario("paper-nominal", 0), ctrl_cfg=cfg, duration_s=duration, engine="compiled")
        case_walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        loop_walls.append(res.summary["wall_s"])
        loop_cpus.append(res.summary["cpu_s"])
        currents = np.ascontiguousarray(res.current)
        plant.sim.set_state(rest.y)
        t0 = time.perf_counter()
        plant.sim.run_profile(currents, res.summary["major_period_s"] / res.summary["substeps"],
                              np.zeros((len(currents), 5)))
        plant_walls.append(time.perf_counter() - t0)
    scale = 10.0 / duration
    wall = min(loop_walls) * scale
    return {
        "bus_profile": cfg.bus.profile_name,
        "duration_s": duration,
        "engine": res.summary["engine"]["name"],
        "wall_10s_s": wall,
        "loop_wall_s_all_repeats": loop_walls,
        "loop_cpu_10s_s": min(loop_cpus) * scale,
        "case_wall_10s_s": min(case_walls) * scale,
        "case_cpu_10s_s": min(cpus) * scale,
        "plant_only_10s_s": min(plant_walls) * scale,
        "loop_over_plant_only": wall / (min(plant_walls) * scale),
        "realtime_factor": 10.0 / wall,
        "target_wall_s": TARGET_DIRECT_WALL_S,
        "meets_target": wall <= TARGET_DIRECT_WALL_S,
        "rmse_ss_rad": res.summary["metrics"]["rmse_ss_rad"],
        "note": "best of the repeats; case = set-up + loop + metrics; scaled to 10 s when quick",
    }


def run_direct_parity(duration_s: float = 10.0, cases=TABLE5_CASES) -> dict:
    """The six table5 cases on both engines: the largest relative difference of any
    metric of any joint, per case and overall, and whether the runs are bit-identical."""
    import numpy as np

    from ..scenarios import get_scenario
    from ..transports.direct import compiled_config, run_direct

    cfg = compiled_config()
    rows = []
    for controller, scenario in cases:
        ref = run_direct(controller, get_scenario(scenario, 0), ctrl_cfg=cfg, duration_s=duration_s, engine="python")
        got = run_direct(controller, get_scenario(scenario, 0), ctrl_cfg=cfg, duration_s=duration_s, engine="compiled")
        worst = 0.0
        for key, ref_vals in ref.summary["metrics"].items():
            for a, b in zip(ref_vals, got.summary["metrics"][key]):
                worst = max(worst, abs(b - a) / abs(a) if a else abs(b))
        rows.append({
            "controller": controller, "scenario": scenario,
            "rmse_ss_rad_python": ref.summary["metrics"]["rmse_ss_rad"],
            "rmse_ss_rad_compiled": got.summary["metrics"]["rmse_ss_rad"],
            "max_rel_diff": worst,
            "bit_identical": bool(np.array_equal(ref.gamma, got.gamma) and np.array_equal(ref.current, got.current)),
            "wall_s_python": ref.summary["wall_s"], "wall_s_compiled": got.summary["wall_s"],
        })
    worst = max(c["max_rel_diff"] for c in rows)
    return {
        "duration_s": duration_s,
        "metrics_compared": "every key of summary.metrics, per joint (relative)",
        "cases": rows,
        "max_rel_diff": worst,
        "tolerance": PARITY_TOLERANCE,
        "within_tolerance": worst <= PARITY_TOLERANCE,
        "bit_identical": all(c["bit_identical"] for c in rows),
        "speedup_loop": sum(c["wall_s_python"] for c in rows) / sum(c["wall_s_compiled"] for c in rows),
    }


def format_hil(r: dict) -> str:
    lines = [
        f"  lockstep CC over virtual, {r['duration_s']:g} s simulated: loop {r['loop_wall_s']:.2f} s wall "
        f"({r['substep_us']:.0f} us per substep, {r['frames']} frames), commissioning and stop "
        f"{r['wall_s'] - r['loop_wall_s']:.2f} s, {r['total_wall_s_incl_boot']:.2f} s with boot",
        f"  10 s lockstep wall time {r['lockstep_10s_wall_s']:.2f} s (target <= {r['target_wall_s']:g} s: "
        f"{'met' if r['meets_target'] else 'NOT met'}); realtime factor {r['realtime_factor']:.2f}",
    ]
    d = r.get("direct")
    if d:
        lines.append(
            f"  direct (compiled loop), CC 10 s: loop {d['wall_10s_s']:.3f} s wall (target <= {d['target_wall_s']:g} s: "
            f"{'met' if d['meets_target'] else 'NOT met'}); whole case {d['case_wall_10s_s']:.3f} s, "
            f"CPU {d['case_cpu_10s_s']:.3f} s; the plant alone {d['plant_only_10s_s']:.3f} s "
            f"(loop / plant {d['loop_over_plant_only']:.2f}; loop CPU {d['loop_cpu_10s_s']:.3f} s)")
    p = r.get("direct_parity")
    if p:
        lines.append(
            f"  direct parity, compiled vs Python device models, six table5 cases ({p['duration_s']:g} s): "
            f"max relative metric difference {p['max_rel_diff']:.2e} (tolerance {p['tolerance']:g}: "
            f"{'met' if p['within_tolerance'] else 'NOT met'}); bit-identical: {p['bit_identical']}; "
            f"loop speed-up {p['speedup_loop']:.1f}x")
    return "\n".join(lines)
