"""Closed-loop recording for the controller tests (twin agreement, Lyapunov, lifecycle):
run a controller around the plant the way hil.transports.direct.run_direct does and keep every
substep. Moved here from hdfra_rt (which must not import hil)."""
from __future__ import annotations

import numpy as np

def record_closed_loop(ctrl, cfg, duration_s=0.3, scenario=None, plant_params=None, shadows=(),
                       keep_diag=True, sensors=None, sample_late_s=None):
    """Run ``ctrl`` around the plant the way hil.transports.direct.run_direct does and record
    every substep: the measurement the controller saw (pos, pa, pb, strain, fresh), its
    currents, status and diagnostics, the true SRS lumped disturbance x3_true, the true
    plant coordinates at the sample (q_true, qd_true: 3 joints + 2 modes, before the
    substep's integration) and the joint angles after it (gamma). ``shadows``: more
    controllers fed the very same measurements (open loop, e.g. the Python twin); their
    currents/statuses/diagnostics are recorded too.

    The first measurement (substep 0) is the one given to activate(); ``meas0`` holds it.
    ``sample_late_s[k]``: the SYNC lateness the controllers are told at substep k (the
    sensors still sample on the grid: an input test of the compensation, e.g. the twin's).
    """
    from .plant.model import Plant
    from .plant.params import load_plant_params
    from .scenarios import get_scenario
    from .transports.direct import SensorModel, ValveAmplifiers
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
        late = 0.0 if sample_late_s is None else float(sample_late_s[k])
        rec["status"][k] = ctrl.step_arrays(sensors.pos, sensors.pa, sensors.pb, sensors.strain, fresh, cur, None, late)
        ctrl.diag_into(dbuf)
        if keep_diag:
            rec["diag"][k] = dbuf
        for i, s in enumerate(shadows):
            rec["shadow_status"][i][k] = s.step_arrays(sensors.pos, sensors.pa, sensors.pb, sensors.strain, fresh, scur,
                                                        None, late)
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