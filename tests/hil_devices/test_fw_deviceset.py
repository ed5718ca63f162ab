"""DeviceSet: the direct transport and the bus see the same numbers, on the schedule."""
from __future__ import annotations

import math

import numpy as np
import pytest

DT = 1e-3
N = 240


def drive(ds, plant, n=N, emit=True, hook=None):
    """Direct-mode loop; yields (k, SyncResult) every substep."""
    from hil.rig.devices import PlantTruth

    truth = PlantTruth()
    rest = plant.rest
    for k in range(n):
        t = k * DT
        res = ds.sync(k, truth.read(plant.sim), t, emit_frames=emit)
        yield k, res
        plant.sim.step(ds.advance(DT), DT)
        u = rest.hold_current_a + np.array([0.01 * math.sin(0.05 * k), 0.015, -0.01])
        ds.set_setpoints(u, t)
        if hook:
            hook(k, t)


@pytest.fixture
def setup(plant_params):
    from hil.plant.model import Plant
    from hil.rig.devices import DeviceSet

    def make(seed=0):
        plant = Plant(plant_params)
        plant.reset((0.0, 0.3, 0.2))
        ds = DeviceSet(plant_params, profile="hdfra-e2e", seed=seed)
        ds.boot(0.0, start_operational=True, initial_current_a=plant.rest.hold_current_a)
        return ds, plant

    return make


def _held_from_frames(ctl, frames, held):
    for fid, data in frames:
        d = ctl.decode(fid, data)
        assert d.status == 0, (hex(fid), d.reason)
        v, name = d.values, d.name
        if name.startswith("Encoder"):
            j = int(name[-1]) - 1
            held["joint_pos_rad"][j] = v["Position"]
            held["encoder_status"][j] = v["Status"]
        elif name.startswith("Pressure"):
            j = int(name[-1]) - 1
            held["p_a_pa"][j], held["p_b_pa"][j] = v["PressureA"], v["PressureB"]
            held["pressure_status"][j] = v["Status"]
        elif name == "StrainL3":
            held["strain"][:] = (v["Strain1"], v["Strain2"])
            held["strain_status"] = v["Status"]
        elif name.startswith("ValveStatus"):
            j = int(name[-1]) - 1
            held["valve_status"][j] = v["StatusWord"]
            held["valve_current_a"][j] = v["ActualCurrent"]
            held["spool_pos_frac"][j] = v["SpoolPosition"]


def test_measured_values_equal_the_decoded_frames_bit_for_bit(setup):
    from hdfra_rt.can.codec import Codec

    ds, plant = setup(seed=3)
    ctl = Codec("hdfra-e2e", node="Controller")
    nan3 = np.full(3, np.nan)
    held = {"joint_pos_rad": nan3.copy(), "encoder_status": np.zeros(3), "p_a_pa": nan3.copy(),
            "p_b_pa": nan3.copy(), "pressure_status": np.zeros(3), "strain": np.full(2, np.nan),
            "strain_status": 0, "valve_status": np.zeros(3), "valve_current_a": nan3.copy(),
            "spool_pos_frac": nan3.copy()}
    for k, res in drive(ds, plant):
        _held_from_frames(ctl, res.frames, held)
        m = res.measured
        for key, val in held.items():
            np.testing.assert_array_equal(np.asarray(getattr(m, key), dtype=float), np.asarray(val, dtype=float),
                                          err_msg=f"{key} at substep {k}")
    assert ctl.rejected == 0


def test_direct_path_gives_the_same_numbers_without_frames(setup):
    a, pa = setup(seed=11)
    b, pb = setup(seed=11)
    for (k, ra), (_, rb) in zip(drive(a, pa, emit=True), drive(b, pb, emit=False)):
        assert rb.frames == [] or all(f[0] >= 0x700 or f[0] < 0x100 for f in rb.frames)
        assert ra.fresh == rb.fresh
        for key, val in ra.measured.as_dict().items():
            np.testing.assert_array_equal(np.asarray(val, dtype=float), np.asarray(getattr(rb.measured, key), dtype=float))
        np.testing.assert_array_equal(pa.sim.get_state(), pb.sim.get_state())


def test_sample_and_hold_on_the_schedule(setup):
    ds, plant = setup()
    sched = ds.schedule
    prev = None
    for k, res in drive(ds, plant):
        assert res.fresh == tuple(sched.due(k, trigger="sync")), k
        m = res.measured.as_dict()
        if prev is not None:
            if not any(n.startswith("Pressure") for n in res.fresh):
                np.testing.assert_array_equal(m["p_a_pa"], prev["p_a_pa"])
            if "StrainL3" not in res.fresh:
                np.testing.assert_array_equal(m["strain"], prev["strain"])
            if not any(n.startswith("Encoder") for n in res.fresh):
                np.testing.assert_array_equal(m["joint_pos_rad"], prev["joint_pos_rad"])
            if not any(n.startswith("ValveStatus") for n in res.fresh):
                np.testing.assert_array_equal(m["valve_current_a"], prev["valve_current_a"])
        prev = m
    assert res.measured.t_encoders[0] == pytest.approx(231 * DT)         # k = 1 + 10 m
    assert res.measured.t_valve_status[0] == pytest.approx(223 * DT)     # k = 3 + 20 m


def test_setpoint_takes_effect_at_the_next_sync(setup):
    from hil.rig.devices import PlantTruth

    ds, plant = setup()
    truth = PlantTruth().read(plant.sim)
    ds.sync(0, truth, 0.0)
    ds.set_setpoints([0.012, -0.004, 0.0], 0.0005)
    assert ds.setpoints[0] == pytest.approx(plant.rest.hold_current_a[0])   # not yet
    ds.sync(1, truth, 0.001)
    np.testing.assert_allclose(ds.setpoints, [0.012, -0.004, 0.0], atol=1e-12)
    assert ds.command_currents[0] == pytest.approx(0.012)


def test_setpoints_are_quantised_like_the_frame(setup):
    from hil.rig.devices import PlantTruth

    ds, plant = setup()
    ds.set_setpoints([0.0123456, 0.5, -0.5], 0.0)
    ds.sync(0, PlantTruth().read(plant.sim), 0.0)
    np.testing.assert_allclose(ds.setpoints, [0.01235, 0.1, -0.1], atol=1e-15)


def test_bumpless_direct_start_at_the_hold_currents(setup):
    ds, plant = setup()
    np.testing.assert_array_equal(ds.actual_currents, plant.rest.hold_current_a)
    assert ds.valve_states == ("DEVICE_MODE_ACTIVE",) * 3
    assert set(ds.nmt_states.values()) == {"OPERATIONAL"}


def test_frame_order_emcy_pdos_heartbeats(setup):
    from hil.rig.devices import PlantTruth

    ds, plant = setup()
    truth = PlantTruth().read(plant.sim)
    for k in range(100):
        ds.set_setpoints(plant.rest.hold_current_a, k * DT)
        ds.sync(k, truth, k * DT)
    ds.node("EncoderJ1").enc.set_alarm(True)
    ds.set_setpoints(plant.rest.hold_current_a, 0.0999)
    res = ds.sync(101, truth, 0.101)           # encoders due (k % 10 == 1); heartbeats due (t >= 0.1)
    ids = [f[0] for f in res.frames]
    assert ids[0] == 0xA0                      # EMCY of the encoder alarm raised in this SYNC
    assert ids[1:-10] == [0x1C0, 0x1A0, 0x1A1, 0x1A2]
    assert ids[-10:] == [0x710, 0x711, 0x712, 0x720, 0x721, 0x722, 0x730, 0x731, 0x732, 0x740]
