"""The commissioning half of the end-to-end test: `hdfra-rt commission` boots independent
CANopen devices that step the project's plant physics (canopen_arm.CanopenArm with a
``hil.plant.model.Plant``), and afterwards they behave as commissioned: standard TPDOs on the
SYNCs the schedule says, every frame decodable with the profile's DBC, the valves' set-points
reaching the plant, the measurements the plant's state. Here the test itself is the SYNC
master (lockstep: one SYNC, wait for the devices, the next); the controller's own run is the
other half."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hdfra_rt.cli import main

N_SYNCS = 60


@pytest.fixture
def plant():
    from hil.plant.model import Plant

    p = Plant()
    p.reset((0.0, 0.0, 0.0))
    return p


@pytest.mark.parametrize("overflow", [240, 0], ids=["sync-counter", "sync-without-counter"])
def test_commissioned_devices_stream_standard_tpdos_on_schedule(arm, controller_bus, bus_spec, config_file,
                                                                settings_of, plant, capsys, overflow):
    cfg = config_file(bus={"sync_counter_overflow": overflow})
    settings = settings_of(cfg)
    profile = settings.profile()
    schedule = profile.schedule()
    db = profile.db
    devices = arm(profile, plant=plant, substep_s=schedule.substep_s)
    assert main(["commission", "--bus", bus_spec, "--config", str(cfg)]) == 0, capsys.readouterr().err
    assert devices.wait_until(devices.operational)
    controller_bus.drain(1000)
    sync = db.get_message_by_name("Sync")
    assert sync.length == (1 if overflow else 0)           # a counter byte 1..240, or an empty SYNC
    commands = {j: db.get_message_by_name(profile.message_of("valve.setpoint", joint=j)) for j in (1, 2, 3)}
    setpoint = 0.2                                         # 20 % of the full stroke
    full_scale_a = devices["ValveJ1"].value(0x2000) * 1e-6
    received = []                                          # (substep k, message name, decoded)
    truth = []
    for k in range(N_SYNCS):
        truth.append((plant.sim.q.copy(), *plant.sim.pressures))      # the state the devices sample at SYNC k
        controller_bus.send_frame(sync.frame_id, sync.encode({"SyncCounter": k % 240 + 1} if overflow else {}))
        assert devices.wait_until(lambda: devices.syncs == k + 1)
        for msg in controller_bus.drain(100):
            m = db.get_message_by_frame_id(msg.arbitration_id)
            received.append((k, m.name, m.decode(msg.data, decode_choices=False)))   # raises if it does not decode
        if schedule.is_due(commands[1].name, k):
            for j, m in commands.items():                  # DEVICE_MODE_ACTIVE, 20 %: applied at SYNC k+1
                controller_bus.send_frame(m.frame_id, m.encode({"ControlWord": 7, "Setpoint": setpoint}))
    assert not devices.errors
    tpdos = [(k, name, v) for k, name, v in received if not name.startswith("Heartbeat")]
    names = {p.message for p in profile.pdos if p.direction == "tpdo"}
    # every TPDO came on exactly the SYNCs the schedule (transmission type + start value) says
    for name in names:
        got = [k for k, n, _ in tpdos if n == name]
        assert got == [k for k in range(N_SYNCS) if schedule.is_due(name, k)], name
    assert {n for _, n, _ in received} <= names | {f"Heartbeat{d}" for d in profile.device_nodes()}
    # the values are the plant's state at that SYNC, in the DBC's units
    for k, name, v in tpdos:
        q, pa, pb = truth[k]
        if name.startswith("Encoder"):
            j = int(name[-1])
            assert v["PositionValue"] == round(q[j - 1] * 2 ** 20 / (2 * math.pi)) % 2 ** 32
        elif name.startswith("Pressure"):
            j = int(name[-1])
            assert abs(v["PressureA"] - pa[j - 1]) <= 500 and abs(v["PressureB"] - pb[j - 1]) <= 500
    statuses = [v for k, n, v in tpdos if n == "ValveStatusJ2"]
    assert devices["ValveJ2"].state == "DEVICE_MODE_ACTIVE"
    active = db.get_message_by_name("ValveStatusJ2").get_signal_by_name("StatusWord").choices[15]
    assert str(active) == "DEVICE_MODE_ACTIVE" and statuses[-1]["StatusWord"] == 15
    # the set-points reached the plant: 20 % of the valves' full-scale coil current
    assert devices.syncs == N_SYNCS and plant.sim.t == pytest.approx(N_SYNCS * schedule.substep_s)
    assert np.allclose([devices[f"ValveJ{j}"].current_a for j in (1, 2, 3)], setpoint * full_scale_a, rtol=1e-3)
