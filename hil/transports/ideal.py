"""The ideal in-process loop for the paper's own plant (`--plant paper --transport direct`).

The paper's simulation knows the plant's states exactly at every sample and applies the
controller's currents at once. This loop does the same: every substep the controller gets
the true joint angles and velocities, the torque (as eq. 13's load pressure between the two
reported pressures) and the true modal strains, all marked fresh, unquantised; its currents
are held over the next substep. No device models: their DBC resolutions (10 uA setpoints,
500 Pa pressures) cannot carry eq. 15's signals (docs/model.md, "The paper's plant"), and the
bus transports refuse this plant (hil/harness.py).
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from hdfra_rt.config.controller import ControllerConfig, load_controller_config
from hdfra_rt.core.controllers import DIAG_SIZE, diag_slices, make_controller
from hdfra_rt.io_types_py import FRESH_ENCODERS, FRESH_PRESSURES, FRESH_STRAINS
from hdfra_rt.reference import reference_table

from .direct import RunResult, _result
from ..plant.model import Plant
from ..scenarios import Scenario

IO_NOTE = "ideal: exact states every substep, currents applied at once (the paper's simulation)"
ALL_FRESH = FRESH_ENCODERS | FRESH_PRESSURES | FRESH_STRAINS


def run_direct_ideal(controller_name: str, scenario: Scenario, plant_params, ctrl_cfg: ControllerConfig | None = None,
                     trajectory=None, duration_s: float | None = None,
                     progress: Callable[[float], None] | None = None, controller_factory=make_controller) -> RunResult:
    """The controller around the plant with ideal sensors and actuators (see the module)."""
    from hdfra_rt.core.beam import ModalShapes

    ctrl_cfg = ctrl_cfg or load_controller_config()
    duration = float(duration_s if duration_s is not None else scenario.duration_s)
    h = ctrl_cfg.substep_s
    n = int(round(duration / h))
    plant = Plant(plant_params)
    plant.reset(scenario.gamma0)
    shapes = ModalShapes.pinned_free(plant_params["arm.link3_length_m"])
    gauges = np.asarray(ctrl_cfg["nominal.gauge_positions_m"], dtype=float)
    curvature = plant_params["arm.link3_half_depth_m"] * shapes.phi_dd(gauges).T    # (2 gauges, 2 modes)

    table = reference_table(trajectory or scenario.trajectory, duration + 2 * h, h)
    ctrl = controller_factory(controller_name, ctrl_cfg)
    ctrl.set_reference(table, h)

    t = np.arange(1, n + 1) * h
    gamma = np.empty((n, 3))
    current = np.zeros((n, 3))
    diag = np.zeros((n, DIAG_SIZE))
    x3_true = np.zeros((n, 3))
    modal = np.empty((n, 2))
    d_acc_log = np.empty((n, 3))
    cur = np.zeros(3)
    nu = diag_slices()["nu"]
    sim = plant.sim
    wall0 = time.perf_counter()
    status_any = 0
    for k in range(n):
        q, qd = sim.q, sim.qd
        pa, pb = sim.pressures
        strain = curvature @ q[3:5]
        if k == 0:
            ctrl.activate({"joint_pos_rad": q[:3], "p_a_pa": pa, "p_b_pa": pb, "strain": strain,
                           "joint_vel_rad_s": qd[:3], "fresh_mask": ALL_FRESH}, 0)
        status_any |= ctrl.step_arrays(q[:3].copy(), pa, pb, strain, ALL_FRESH, cur, qd[:3].copy())
        ctrl.diag_into(diag[k])
        d_acc, d_rate = scenario.disturbance(k * h, k)
        sim.set_disturbance(d_acc, d_rate)
        # true SRS lumped disturbance: actual joint acceleration minus the commanded one
        x3_true[k] = sim.derivative(sim.get_state(), cur)[5:8] - diag[k, nu]
        sim.step(cur, h)
        gamma[k] = sim.q[:3]
        modal[k] = sim.q[3:5]
        current[k] = cur
        d_acc_log[k] = d_acc
        if progress and k % 500 == 0:
            progress(k / n)
    wall = time.perf_counter() - wall0
    gamma_d = table[1:n + 1, :, 0]
    result = _result(controller_name, scenario, ctrl_cfg, duration, "direct", "lockstep", t, gamma, gamma_d,
                     current, diag, x3_true, modal, d_acc_log, wall, status_any)
    result.summary["io"] = IO_NOTE
    result.summary["plant"] = "paper"
    return result
