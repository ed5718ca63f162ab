"""The supervisor on the real plant's nominal closed loop (CC, ADRC and PID on the paper
scenario, direct transport, sensors sampled and quantised like the devices): no trip,
the following-error rule included (the controller's TD demand is fed as hdfra_rt.node
does). Pins the defaults of safety.toml against the simulated arm (docs/safety.md)."""
import numpy as np
import pytest

from .synth import Traffic

direct = pytest.importorskip("hil.transports.direct")


def _trace(controller: str, duration: float = 10.0):
    from hdfra_rt.config.controller import load_controller_config
    from hdfra_rt.core.controllers import make_controller
    from hil.plant.model import Plant
    from hil.plant.params import load_plant_params
    from hil.scenarios import get_scenario
    from hdfra_rt.reference import reference_table

    cfg = load_controller_config()
    params = load_plant_params()
    sc = get_scenario("paper-nominal")
    h = cfg.substep_s
    n = int(round(duration / h))
    plant = Plant(params)
    rest = plant.reset(sc.gamma0)
    sensors = direct.SensorModel(substeps=cfg.substeps, seed=0)
    sensors.attach(plant)
    amps = direct.ValveAmplifiers(h)
    amps.actual[:] = rest.hold_current_a
    amps.pending[:] = rest.hold_current_a
    ctrl = make_controller(controller, cfg)
    ctrl.set_reference(reference_table(sc.trajectory, duration + 2 * h, h), h)
    fresh = sensors.sample(plant, 0)
    ctrl.activate({"joint_pos_rad": sensors.pos, "p_a_pa": sensors.pa, "p_b_pa": sensors.pb,
                   "strain": sensors.strain, "fresh_mask": fresh})
    from hdfra_rt.core.controllers import DIAG_SIZE, diag_slices

    sl = diag_slices()
    diag = np.zeros(DIAG_SIZE)
    cur = np.zeros(3)
    rec = {k: np.empty((n, m)) for k, m in (("q", 3), ("pa", 3), ("pb", 3), ("strain", 2), ("i", 3),
                                            ("xd", 3), ("xd_dot", 3))}
    status = np.empty(n, dtype=np.int64)
    for k in range(n):
        if k > 0:
            fresh = sensors.sample(plant, k)
        status[k] = ctrl.step_arrays(sensors.pos, sensors.pa, sensors.pb, sensors.strain, fresh, cur)
        i_eff = amps.on_sync()
        amps.pending[:] = cur
        plant.sim.step(i_eff, h)
        rec["q"][k], rec["pa"][k], rec["pb"][k] = sensors.pos, sensors.pa, sensors.pb
        rec["strain"][k], rec["i"][k] = sensors.strain, cur
        ctrl.diag_into(diag)
        rec["xd"][k], rec["xd_dot"][k] = diag[sl["xd"]], diag[sl["xd_dot"]]
    return rec, status, cfg["limits.valve_current_max_a"]


class TraceTraffic(Traffic):
    def __init__(self, rec, status, limit):
        super().__init__(current_limit_a=limit, arm_at=0.0)
        self.rec = rec
        self.status = status
        self.demand = self.td_demand

    def td_demand(self, t):
        """The TD output of the latest SRS substep (1 of each major cycle; 0 at activation)."""
        k = min(int(round(t / 1e-3)), len(self.status) - 1)
        k_d = max(k - (k - 1) % 10, 0)
        return list(self.rec["xd"][k_d]), list(self.rec["xd_dot"][k_d]), k_d * 1e-3

    def signals(self, t):
        s = super().signals(t)
        k = min(int(round(t / 1e-3)), len(self.status) - 1)
        r = self.rec
        s["q"], s["pa"], s["pb"] = list(r["q"][k]), list(r["pa"][k]), list(r["pb"][k])
        s["strain"], s["current"] = list(r["strain"][k]), list(r["i"][k])
        self.ctrl_status = int(self.status[k]) & ~8
        return s


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["cc", "adrc", "pid"])
def test_paper_nominal_run_never_trips(controller):
    rec, status, limit = _trace(controller)
    tr = TraceTraffic(rec, status, limit).run(len(status) * 1e-3)
    assert tr.armed
    assert tr.t_trip is None, tr.sup.first_cause()
    fe = tr.sup.following_error()
    # margins of docs/safety.md ("Following error"): the worst of the three controllers
    # (PID) stays below 3/4 of every window; no excursion beyond a window at all
    assert all(p < 0.75 * w for p, w in zip(fe["peak_rad"], fe["window_rad"])), fe
    assert fe["longest_excursion_s"] == [0.0, 0.0, 0.0], fe
