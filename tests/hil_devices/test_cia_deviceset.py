"""DeviceSet in the cia profile: commissioning without a bus (the plan applied to the
dictionaries), the direct transport's Measured = what the controller's own codec decodes
from the frames, setpoints as the controller's RPDOs deliver them, the TPDO schedule."""
from __future__ import annotations

import math

import numpy as np
import pytest

DT = 1e-3


def bus_settings(**changes):
    from hdfra_rt.config.bus import BusSettings
    from hil.rig.devices import default_bus_settings

    base = default_bus_settings()
    return BusSettings({**base.values, **{f"bus.{k}": v for k, v in changes.items()}}, "test")


@pytest.fixture
def setup(plant_params):
    from hil.plant.model import Plant
    from hil.rig.devices import DeviceSet

    def make(seed=0, bus=None, start=True, **kw):
        plant = Plant(plant_params)
        plant.reset((0.0, 0.3, 0.2))
        ds = DeviceSet(plant_params, profile="cia", bus=bus, seed=seed, **kw)
        if start:
            ds.boot(0.0, start_operational=True, initial_current_a=plant.rest.hold_current_a)
        return ds, plant

    return make


def drive(ds, plant, n=120, emit=True):
    from hil.rig.devices import PlantTruth

    truth = PlantTruth()
    rest = plant.rest
    for k in range(n):
        res = ds.sync(k, truth.read(plant.sim), k * DT, emit_frames=emit)
        yield k, res
        plant.sim.step(ds.advance(DT), DT)
        ds.set_setpoints(rest.hold_current_a + np.array([0.004 * math.sin(0.05 * k), 0.003, -0.002]), k * DT)


def controller(ds):
    from hdfra_rt.can.codec import ControllerCodec, MeasurementBuffer

    return ControllerCodec(ds.profile, bus=ds.bus), MeasurementBuffer()


@pytest.mark.parametrize("overflow", [240, 0])
def test_measured_is_what_the_controllers_codec_decodes_bit_for_bit(setup, overflow):
    offsets, directions = [100, 2**32 - 7, 0], [1, -1, 1]
    ds, plant = setup(seed=4, bus=bus_settings(sync_counter_overflow=overflow, encoder_offset_counts=offsets,
                                               encoder_direction=directions))
    # the devices set up to what the controller's [bus] expects: direction 0x6000, preset 0x6003
    for e, off, d in zip(ds.encoders, offsets, directions):
        e.od.write(0x6000, 0, 1 if d < 0 else 0)
        e.observe(float(plant.sim.q[e.joint]))
        e.od.write(0x6003, 0, (off + d * e.enc.clamped(e.angle_now)[0]) % 2**32)
    ctl, meas = controller(ds)
    fields = ("joint_pos_rad", "p_a_pa", "p_b_pa", "strain", "spool_pos_frac", "valve_status")
    seen = set()
    q_at = {}
    for k, res in drive(ds, plant):
        q_at[k] = plant.sim.q[:3].copy()
        for fid, data in res.frames:
            assert ctl.decode_to(meas, fid, data) == 0, (hex(fid), data.hex())
        got = meas.as_dict()
        held = res.measured.as_dict()
        for f in fields:
            a = np.asarray(held[f], dtype=float)
            b = np.asarray(got[f], dtype=float)
            ok = ~np.isnan(a)
            np.testing.assert_array_equal(a[ok], b[ok], err_msg=f"{f} at substep {k}")
        seen.update(res.fresh)
    assert np.all(np.isnan(res.measured.valve_current_a))           # cia carries no actual current
    assert seen == {*(f"{n}J{j}" for n in ("Encoder", "Pressure", "ValveStatus") for j in (1, 2, 3)), "StrainL3"}
    # offsets, direction and the 32-bit wrap undone: the joint angle at the sample, +-1/2 count
    k_enc = int(round(res.measured.t_encoders[0] / DT))
    np.testing.assert_allclose(res.measured.joint_pos_rad, q_at[k_enc], rtol=0, atol=0.5 * 2 * np.pi / 2**20 + 1e-12)


def test_the_tpdos_follow_the_profiles_schedule(setup):
    for overflow in (240, 0):
        ds, plant = setup(bus=bus_settings(sync_counter_overflow=overflow))
        sched = ds.schedule
        for k, res in drive(ds, plant, n=60, emit=False):
            assert set(res.fresh) == set(sched.due(k, trigger="sync")), (overflow, k)


def test_without_the_controller_view_the_devices_send_the_same_frames_and_hold_nothing(setup):
    # the bus simulator leaves decoding to the controller on the bus: the devices then
    # skip it, and not one frame may change
    with_view, plant_a = setup(seed=3)
    without, plant_b = setup(seed=3, controller_view=False)
    for (k, a), (_, b) in zip(drive(with_view, plant_a), drive(without, plant_b)):
        assert b.frames == a.frames, k
        assert b.fresh == ()
    assert np.isfinite(with_view.measured.joint_pos_rad).all()
    assert np.isnan(without.measured.joint_pos_rad).all() and np.isnan(without.measured.p_a_pa).all()


def test_setpoints_arrive_as_the_controllers_rpdo_would_deliver_them(setup):
    from hdfra_rt.can.codec import CommandBuffer
    from hil.rig.devices import PlantTruth

    a, plant_a = setup()
    b, plant_b = setup()
    ctl, _ = controller(b)
    words = [b.control_words.code("DEVICE_MODE_ACTIVE")] * 3
    truth = PlantTruth().read(plant_a.sim)
    for k in range(12):
        u = np.array([0.0123456, -0.02, 0.0249999]) * (1 if k % 4 < 2 else -1)
        a.set_setpoints(u, k * DT)
        cmd = CommandBuffer(u, words)
        for i in range(ctl.n_tx):
            name, fid, _, _ = ctl.tx_frame(i)
            if b.schedule.is_due(name, k):              # the controller sends on its schedule
                status, data = ctl.encode_frame_py(i, cmd)
                assert status == 0
                b.on_frame(fid, data, k * DT)
        a.sync(k + 1, truth, (k + 1) * DT)
        b.sync(k + 1, truth, (k + 1) * DT)
        np.testing.assert_array_equal(a.setpoints, b.setpoints)
    # 16384 = 25 mA: the setpoint resolution is 25 mA / 16384
    assert a.setpoints[0] == pytest.approx(-round(0.0123456 / 0.025 * 16384) / 16384 * 0.025, abs=0, rel=1e-15)


def test_valve_commands_go_out_at_500_hz_as_scheduled(setup):
    ds, plant = setup()
    from hil.rig.devices import PlantTruth

    truth = PlantTruth().read(plant.sim)
    latched = []
    for k in range(8):
        ds.set_setpoints([0.001 * (k + 1)] * 3, k * DT)
        ds.sync(k + 1, truth, (k + 1) * DT)
        latched.append(round(ds.setpoints[0] * 1e3, 3))
    hold = round(plant.rest.hold_current_a[0] * 1e3, 3)
    assert latched[0] == pytest.approx(hold, abs=2e-3)     # k = 0 is not a ValveCommand substep
    assert latched[1] == latched[2] == pytest.approx(2.0, abs=2e-3)
    assert latched[3] == latched[4] == pytest.approx(4.0, abs=2e-3)


def test_direct_boot_applies_the_commissioning_plan(setup):
    ds, _ = setup(bus=bus_settings(heartbeat_producer_ms=250, valve_rpdo_timeout_ms=35))
    v = ds.valves[0]
    assert v.od.read(0x1017) == 250 and v.od.read(0x1400, 5) == 35 and v.amp.watchdog_s == pytest.approx(0.035)
    assert v.od.read(0x1800, 2) == 20 and v.od.read(0x1800, 6) == 4        # ValveStatus: every 2 majors, phase 3
    assert ds.pressures[0].od.read(0x1800, 2) == 2 and ds.pressures[0].od.read(0x1800, 6) == 1
    assert all(n.od.read(0x1019) == 240 for n in ds.nodes)


@pytest.mark.parametrize("change, text", [
    ({"identity.valve.vendor_id": 0x1234}, "ValveJ1 (node 0x10) 0x1018 sub 1: vendor id: read 0x48444652, expected 0x1234"),
    ({"encoder_counts_per_rev": 4096}, "EncoderJ1 (node 0x20) 0x6001 sub 0"),
    ({"identity.pressure.revision_min": 0x00020000}, "expected >= 0x20000"),
    ({"valve_device_mode": 3}, "ValveJ1 (node 0x10) 0x6042 sub 0: SDO abort 0x06090031 (Value of parameter written too high)"),
])
def test_a_plan_the_devices_refuse_is_a_one_line_device_error(setup, change, text):
    from hdfra_rt.errors import DeviceError

    with pytest.raises(DeviceError) as exc:
        setup(bus=bus_settings(**change))
    assert text in str(exc.value) and "\n" not in str(exc.value)


def test_without_commissioning_the_cia_devices_send_no_process_data(setup):
    ds, plant = setup(start=False)
    ds.boot(0.0)
    ds.nmt("START")
    for k, res in drive(ds, plant, n=30):
        assert res.fresh == () and all(fid >= 0x700 or fid < 0x180 for fid, _ in res.frames)
    assert not any(n.tx_emcy for n in ds.nodes)


def test_the_devices_receive_ids_cover_sdo_rpdos_sync_nmt_and_heartbeat(setup):
    """What the plant simulator gives SocketCAN as kernel filters (``DeviceSet.rx_ids``)."""
    ds, _ = setup(start=False)
    ids = set(ds.rx_ids)
    assert {0x000, 0x080, 0x701} <= ids
    assert {0x600 + n.node_id for n in ds.nodes} <= ids              # SDO requests
    assert {0x200 + v.node_id for v in ds.valves} <= ids             # RPDO1 (ValveCommandJx)
    v = ds.valves[0]
    v.od.write(0x1400, 1, 0x80000000 | 0x2F0)                         # an RPDO moved to another id
    assert 0x2F0 in ds.rx_ids and ds.accepts(0x2F0)



def test_event_driven_tpdos_between_syncs_in_realtime(setup):
    from hil.rig.devices import PlantTruth

    ds, plant = setup()
    p = ds.pressures[2]
    assert not ds.event_driven
    p.od.write(0x1800, 1, 0x80000000 | p.tpdo.cob_id)
    p.od.write(0x1800, 2, 255)
    p.od.write(0x1800, 5, 5)                                    # every 5 ms, no SYNC needed
    p.od.write(0x1800, 1, p.tpdo.cob_id)
    assert ds.event_driven
    truth = PlantTruth().read(plant.sim)
    sent = [k for k in range(1, 16) if any(fid == 0x1B2 for fid, _ in ds.poll(k * DT, truth))]
    assert sent == [5, 10, 15]
    assert ds.measured.p_a_pa[2] == pytest.approx(truth.pa[2], abs=8e3)


def test_shared_valve_command_frame_reaches_each_valve_through_dummy_mapping(plant_params):
    """cia-shared: one 8-byte RPDO (control word + three setpoints) every substep; each
    valve maps its own setpoint and CiA 301 dummy entries for the other two."""
    from hil.plant.model import Plant
    from hil.rig.devices import DeviceSet

    plant = Plant(plant_params)
    plant.reset((0.0, 0.3, 0.2))
    ds = DeviceSet(plant_params, profile="cia-shared", seed=0)
    ds.boot(0.0, start_operational=True, initial_current_a=plant.rest.hold_current_a)
    for v in ds.valves:
        assert v.rpdo.cob_id == 0x201
        assert [e[0] for e in v.rpdo.entries].count(0x0006) == 2        # two UNSIGNED16 dummies
    want = (0.01, -0.0125, 0.02)
    ds.set_setpoints(want, 0.001, k=1)
    ds.sync(2, __import__("hil.rig.devices", fromlist=["PlantTruth"]).PlantTruth().read(plant.sim), 0.002)
    assert np.allclose(ds.setpoints, want, atol=0.025 / 16384)
    assert ds.valve_states == ("DEVICE_MODE_ACTIVE",) * 3
