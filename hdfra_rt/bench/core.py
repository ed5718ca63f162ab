"""Benchmark section "core" of ``hdfra-rt bench``: the three controllers, compiled and
pure Python.

``run_core_bench(quick=False) -> dict`` measures, for each of cc, adrc and pid:

* ``major_cycle_us``: one major cycle, i.e. the ``substeps`` consecutive substep()
  calls starting at the major substep (the one where the SRS law runs, plus all the
  fast substeps of that cycle), median and p99;
* ``substep_us``: one fast substep that is not the major one, median and p99;
* ``python_ratio``: median major cycle of the pure-Python twin (pyref_controllers) over
  the compiled one;
* ``python``: the twin's own figures (fewer calls).

The compiled controller is timed through ``_core_timing.time_substeps``: its cimported
cdef ``substep`` in a nogil loop, a CLOCK_MONOTONIC stamp before every call. The Python
twin is timed with ``time.perf_counter_ns`` around ``substep`` on prebuilt measurement
objects (the same work, no array conversion), the garbage collector off while timing.

The measurement sequence is recorded from a short closed loop of the same controller on
the real plant (paper trajectory, the default bus schedule's fresh masks: encoders at
substep 1, pressures on even substeps, strains on odd ones), so the laws are timed in
their working regime. Each timed pass replays that recording from a fresh activation,
which reproduces the recorded run exactly (the controller is deterministic).

Targets (reported, not asserted): one CC major cycle <= 20 us; python_ratio >= 30.
The closed-loop driver of the controller tests is hil.recording.record_closed_loop.
"""
from __future__ import annotations

import gc
import math
import time

import numpy as np

TARGET_CC_MAJOR_US = 20.0
TARGET_PYTHON_RATIO = 30.0
CONTROLLERS = ("cc", "adrc", "pid")


# ---------------------------------------------------------------------- inputs
def synthetic_recording(cfg, duration_s=1.0):
    """A measurement sequence for timing the controllers, made without the plant (hdfra_rt
    must not import hil): the arm on the paper's trajectory, the chamber pressures that the
    nominal rigid model says hold it there, quantised like the bus, with the bus
    schedule's fresh masks (encoders once per major cycle, pressures and strains on
    alternate substeps). The laws then run their working regime's code paths; the closed
    loop itself is recorded by hil.recording.record_closed_loop (tests)."""
    from hdfra_rt.core.nominal import NominalView
    from hdfra_rt.io_types_py import FRESH_ENCODERS, FRESH_PRESSURES, FRESH_STRAINS
    from hdfra_rt.reference import paper_reference_table

    h = cfg.substep_s
    n = int(round(duration_s / h))
    table = paper_reference_table(None, duration_s + 2 * h, h)
    nom = NominalView(cfg)
    v = cfg.values
    ps, pt = v["nominal.supply_pressure_pa"], v["nominal.return_pressure_pa"]
    areas = [(v["nominal.motor_displacement_m3_rad"], v["nominal.motor_displacement_m3_rad"])] + [
        (v["nominal.cylinder_cap_area_m2"][i], v["nominal.cylinder_annulus_area_m2"][i]) for i in range(2)]
    lsb = 2 * np.pi / 2**20
    rec = {"pos": np.empty((n, 3)), "pa": np.empty((n, 3)), "pb": np.empty((n, 3)), "strain": np.zeros((n, 2)),
           "fresh": np.empty(n, dtype=np.uint32), "table": table}
    for k in range(n):
        pos, vel, acc = table[k, :, 0], table[k, :, 1], table[k, :, 2]
        G1, Phi = nom.rigid(pos, vel)
        tau = G1 @ acc + Phi
        rec["pos"][k] = np.round(pos / lsb) * lsb
        for j in range(3):
            arm = nom.hydraulics(j, pos[j], 0.5 * (ps + pt), 0.5 * (ps + pt))["arm"]
            mean = 0.5 * (ps + pt)
            # a load pressure that makes arm (pa A - pb B) = tau around the mean pressure
            dp = tau[j] / (arm * (areas[j][0] + areas[j][1]))
            rec["pa"][k, j] = np.round((mean + dp) / 500.0) * 500.0
            rec["pb"][k, j] = np.round((mean - dp) / 500.0) * 500.0
        mask = 0
        if k % cfg.substeps == 1 % cfg.substeps:
            mask |= FRESH_ENCODERS
        mask |= FRESH_PRESSURES if k % 2 == 0 else FRESH_STRAINS
        rec["fresh"][k] = mask
    rec["meas0"] = {"joint_pos_rad": rec["pos"][0].copy(), "p_a_pa": rec["pa"][0].copy(),
                    "p_b_pa": rec["pb"][0].copy(), "strain": rec["strain"][0].copy(),
                    "fresh_mask": FRESH_ENCODERS | FRESH_PRESSURES | FRESH_STRAINS}
    return rec


def _stats_us(samples_ns) -> dict:
    xs = np.sort(np.asarray(samples_ns, dtype=float)) / 1000.0
    if xs.size == 0:
        return {"median": math.nan, "p99": math.nan, "samples": 0}
    return {"median": float(np.median(xs)), "p99": float(xs[min(xs.size - 1, int(0.99 * xs.size))]),
            "samples": int(xs.size)}


def _split(per_call_ns, k0, substeps, srs_substep):
    """Major-cycle sums (substeps calls from each major substep) and fast-substep times."""
    per_call_ns = np.asarray(per_call_ns)
    n = per_call_ns.size
    k = k0 + np.arange(n)
    starts = np.nonzero(k % substeps == srs_substep)[0]
    starts = starts[starts + substeps <= n]
    csum = np.concatenate([[0], np.cumsum(per_call_ns)])
    major = csum[starts + substeps] - csum[starts]
    fast = per_call_ns[k % substeps != srs_substep]
    return major, fast


def _time_compiled(ctrl, rec, passes):
    from hdfra_rt.bench._core_timing import time_substeps

    n = rec["fresh"].size
    majors, fasts = [], []
    stamps = np.empty(n + 1, dtype=np.int64)
    for _ in range(passes):
        ctrl.reset()
        ctrl.activate(rec["meas0"])
        time_substeps(ctrl, rec["pos"], rec["pa"], rec["pb"], rec["strain"], rec["fresh"], stamps)
        mj, fs = _split(np.diff(stamps), 0, ctrl.substeps, 1 if ctrl.substeps > 1 else 0)
        majors.append(mj)
        fasts.append(fs)
    return np.concatenate(majors), np.concatenate(fasts)


def _time_python(pctrl, rec, passes, n_calls):
    from hdfra_rt.core.pyref_controllers import Meas

    n = min(n_calls, rec["fresh"].size)
    meas = [Meas(rec["pos"][k].tolist(), rec["pa"][k].tolist(), rec["pb"][k].tolist(), rec["strain"][k].tolist(),
                 int(rec["fresh"][k])) for k in range(n)]
    out = [0.0, 0.0, 0.0]
    clock = time.perf_counter_ns
    majors, fasts = [], []
    stamps = [0] * (n + 1)
    gc_was_on = gc.isenabled()
    for _ in range(passes):
        pctrl.reset()
        pctrl.activate(rec["meas0"])
        sub = pctrl.substep
        gc.collect()
        gc.disable()                 # as timeit does: no collector pauses in the samples
        try:
            for k in range(n):
                stamps[k] = clock()
                sub(meas[k], out)
            stamps[n] = clock()
        finally:
            if gc_was_on:
                gc.enable()
        mj, fs = _split(np.diff(np.asarray(stamps, dtype=np.int64)), 0, pctrl.substeps,
                        1 if pctrl.substeps > 1 else 0)
        majors.append(mj)
        fasts.append(fs)
    return np.concatenate(majors), np.concatenate(fasts)


def bench_controller(name, cfg=None, record_s=1.0, passes=50, py_passes=3, py_calls=1000):
    """Figures of one controller (see the module docstring)."""
    from hdfra_rt.config.controller import load_controller_config
    from hdfra_rt.core.controllers import make_controller
    from hdfra_rt.core.pyref_controllers import make_py_controller

    cfg = cfg or load_controller_config()
    ctrl = make_controller(name, cfg)
    rec = synthetic_recording(cfg, duration_s=record_s)
    ctrl.set_reference(rec["table"], cfg.substep_s)
    major, fast = _time_compiled(ctrl, rec, passes)
    pctrl = make_py_controller(name, cfg)
    pctrl.set_reference(rec["table"], cfg.substep_s)
    pmajor, pfast = _time_python(pctrl, rec, py_passes, py_calls)
    c_major, c_fast = _stats_us(major), _stats_us(fast)
    p_major, p_fast = _stats_us(pmajor), _stats_us(pfast)
    return {
        "major_cycle_us": c_major,
        "substep_us": c_fast,
        "python_ratio": p_major["median"] / c_major["median"],
        "python": {"major_cycle_us": p_major, "substep_us": p_fast},
        "recorded_substeps": int(rec["fresh"].size),
    }


def run_core_bench(quick: bool = False) -> dict:
    """Section "core": {cc|adrc|pid: {major_cycle_us: {median, p99}, substep_us: {...},
    python_ratio, python: {...}}, safety_check_ns, targets: {...}}; times in microseconds
    (the supervisor's check in nanoseconds)."""
    kw = dict(record_s=0.3, passes=3, py_passes=1, py_calls=300) if quick else {}
    out = {name: bench_controller(name, **kw) for name in CONTROLLERS}
    # the fixed safety chain after every substep (quiet input, nogil loop)
    from hdfra_rt.safety.supervisor import Supervisor

    out["safety_check_ns"] = Supervisor().bench(20_000 if quick else 200_000)
    cc = out["cc"]
    out["targets"] = {
        "cc_major_cycle_us_max": TARGET_CC_MAJOR_US,
        "cc_major_cycle_met": bool(cc["major_cycle_us"]["median"] <= TARGET_CC_MAJOR_US),
        "python_ratio_min": TARGET_PYTHON_RATIO,
        "python_ratio_met": bool(min(out[n]["python_ratio"] for n in CONTROLLERS) >= TARGET_PYTHON_RATIO),
        "quick": bool(quick),
    }
    return out
