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

The compiled controller is timed through ``_bench_core.time_substeps``: its cimported
cdef ``substep`` in a nogil loop, a CLOCK_MONOTONIC stamp before every call. The Python
twin is timed with ``time.perf_counter_ns`` around ``substep`` on prebuilt measurement
objects (the same work, no array conversion), the garbage collector off while timing.

The measurement sequence is recorded from a short closed loop of the same controller on
the real plant (paper trajectory, the default bus schedule's fresh masks: encoders at
substep 1, pressures on even substeps, strains on odd ones), so the laws are timed in
their working regime. Each timed pass replays that recording from a fresh activation,
which reproduces the recorded run exactly (the controller is deterministic).

Targets (reported, not asserted): one CC major cycle <= 20 us; python_ratio >= 30.
``record_closed_loop`` is also the closed-loop driver of the controller tests.
"""
from __future__ import annotations

import gc
import math
import time

import numpy as np

TARGET_CC_MAJOR_US = 20.0
TARGET_PYTHON_RATIO = 30.0
CONTROLLERS = ("cc", "adrc", "pid")


# ---------------------------------------------------------------------- closed loop
def record_closed_loop(ctrl, cfg, duration_s=0.3, scenario=None, plant_params=None, shadows=(),
                       keep_diag=True, sensors=None):
    """Run ``ctrl`` around the plant the way hil.closed_loop.run_direct does and record
    every substep: the measurement the controller saw (pos, pa, pb, strain, fresh), its
    currents, status and diagnostics, the true SRS lumped disturbance x3_true, the true
    plant coordinates at the sample (q_true, qd_true: 3 joints + 2 modes, before the
    substep's integration) and the joint angles after it (gamma). ``shadows``: more
    controllers fed the very same measurements (open loop, e.g. the Python twin); their
    currents/statuses/diagnostics are recorded too.

    The first measurement (substep 0) is the one given to activate(); ``meas0`` holds it.
    """
    from hil.closed_loop import SensorModel, ValveAmplifiers
    from hil.plant.model import Plant
    from hil.plant.params import load_plant_params
    from hil.scenarios import get_scenario
    from hdfra_rt.reference import reference_table

    from hdfra_rt.core.controllers import DIAG_SIZE, diag_slices

    scenario = scenario or get_scenario("paper-nominal")
    plant_params = plant_params or load_plant_params()
    h = cfg.substep_s
    n = int(round(duration_s / h))
    plant = Plant(plant_params)
    rest = plant.reset(scenario.gamma0)
    sensors = sensors or SensorModel(substeps=cfg.substeps, seed=scenario.seed,
                                     gauge_positions_m=tuple(cfg["nominal.gauge_positions_m"]),
                                     half_depth_m=plant_params["arm.link3_half_depth_m"])
    sensors.attach(plant)
    amps = ValveAmplifiers(h)
    amps.actual[:] = rest.hold_current_a
    amps.pending[:] = rest.hold_current_a
    table = reference_table(scenario.trajectory, duration_s + 2 * h, h)
    everyone = (ctrl,) + tuple(shadows)
    for c in everyone:
        c.set_reference(table, h)
    rec = {
        "pos": np.empty((n, 3)), "pa": np.empty((n, 3)), "pb": np.empty((n, 3)), "strain": np.empty((n, 2)),
        "fresh": np.empty(n, dtype=np.uint32), "current": np.empty((n, 3)), "status": np.empty(n, dtype=np.int64),
        "x3_true": np.empty((n, 3)), "gamma": np.empty((n, 3)),
        "q_true": np.empty((n, 5)), "qd_true": np.empty((n, 5)), "t": np.arange(n) * h, "table": table,
        "shadow_current": [np.empty((n, 3)) for _ in shadows],
        "shadow_status": [np.empty(n, dtype=np.int64) for _ in shadows],
    }
    if keep_diag:
        rec["diag"] = np.empty((n, DIAG_SIZE))
        rec["shadow_diag"] = [np.empty((n, DIAG_SIZE)) for _ in shadows]
    sl_nu = diag_slices()["nu"]
    dbuf = np.empty(DIAG_SIZE)
    sim = plant.sim
    fresh = sensors.sample(plant, 0)
    rec["meas0"] = {"joint_pos_rad": sensors.pos.copy(), "p_a_pa": sensors.pa.copy(), "p_b_pa": sensors.pb.copy(),
                    "strain": sensors.strain.copy(), "fresh_mask": fresh}
    for c in everyone:
        c.activate(rec["meas0"])
    cur = np.zeros(3)
    scur = np.zeros(3)
    for k in range(n):
        if k > 0:
            fresh = sensors.sample(plant, k)
        rec["pos"][k], rec["pa"][k], rec["pb"][k] = sensors.pos, sensors.pa, sensors.pb
        rec["strain"][k] = sensors.strain
        rec["fresh"][k] = fresh
        rec["status"][k] = ctrl.step_arrays(sensors.pos, sensors.pa, sensors.pb, sensors.strain, fresh, cur)
        ctrl.diag_into(dbuf)
        if keep_diag:
            rec["diag"][k] = dbuf
        for i, s in enumerate(shadows):
            rec["shadow_status"][i][k] = s.step_arrays(sensors.pos, sensors.pa, sensors.pb, sensors.strain, fresh, scur)
            rec["shadow_current"][i][k] = scur
            if keep_diag:
                s.diag_into(rec["shadow_diag"][i][k])
        rec["current"][k] = cur
        i_eff = amps.on_sync()
        amps.pending[:] = cur
        d_acc, d_rate = scenario.disturbance(k * h, k)
        sim.set_disturbance(d_acc, d_rate)
        rec["q_true"][k], rec["qd_true"][k] = sim.q, sim.qd
        acc_true = sim.derivative(sim.get_state(), i_eff)[5:8]
        rec["x3_true"][k] = acc_true - dbuf[sl_nu]
        sim.step(i_eff, h)
        rec["gamma"][k] = sim.q[:3]
    return rec


# ---------------------------------------------------------------------- statistics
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
    from hdfra_rt.core._bench_core import time_substeps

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
    rec = record_closed_loop(ctrl, cfg, duration_s=record_s, keep_diag=False)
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
    python_ratio, python: {...}}, targets: {...}}; times in microseconds."""
    kw = dict(record_s=0.3, passes=3, py_passes=1, py_calls=300) if quick else {}
    out = {name: bench_controller(name, **kw) for name in CONTROLLERS}
    cc = out["cc"]
    out["targets"] = {
        "cc_major_cycle_us_max": TARGET_CC_MAJOR_US,
        "cc_major_cycle_met": bool(cc["major_cycle_us"]["median"] <= TARGET_CC_MAJOR_US),
        "python_ratio_min": TARGET_PYTHON_RATIO,
        "python_ratio_met": bool(min(out[n]["python_ratio"] for n in CONTROLLERS) >= TARGET_PYTHON_RATIO),
        "quick": bool(quick),
    }
    return out
