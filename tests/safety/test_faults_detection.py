"""Each fault class through the real device models (hil.rig.devices.DeviceSet, the
firmware models), the injector, the controller's codec and the supervisor, in lockstep
without a bus: detected within 3 major cycles (30 ms) of the injector's recorded onset,
and the safe command in force in the same substep, in both bus profiles (the E2E faults:
hdfra-e2e only). The HIL harness repeats this with the plant and the controller process
(docs/safety.md)."""
import math

import numpy as np
import pytest

pytest.importorskip("hil.rig.devices")

from hdfra_rt.can.codec import CommandBuffer, ControllerCodec, MeasurementBuffer
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.safety.supervisor import SAFETY_TRIPPED, Supervisor
from hil.rig.devices import DeviceSet, PlantTruth
from hil.rig.faults import ErrorFrame, FaultInjector

DT = 0.001
BAR_S = 0.030


BUS = load_controller_config().bus


class Rig:
    def __init__(self, specs, seed=0, profile="hdfra-e2e"):
        prof = BUS.profile(profile)
        self.devices = DeviceSet(profile=prof, bus=BUS, seed=seed)
        self.devices.boot(0.0, start_operational=True, initial_current_a=(0.0, 0.0, 0.0))
        self.inj = FaultInjector(specs, seed, profile=prof)
        self.rx = ControllerCodec(prof, bus=BUS)
        self.sup = Supervisor(codec=self.rx)
        self.meas = MeasurementBuffer()
        self.cmd = CommandBuffer()
        self.truth = PlantTruth()
        self.errors = 0
        self.n = 0
        self.t_trip = None
        self.exceptions = []

    def step(self):
        n, t = self.n, self.n * DT
        tr = self.truth
        tr.q[:3] = [math.sin(2 * t), 0.8 * math.sin(1.5 * t), 0.3 * math.sin(1.2 * t)]
        tr.pa[:] = 11e6 + 2e6 * np.sin(t)
        tr.pb[:] = 9e6
        self.inj.before_sync(n, t, self.devices)
        res = self.devices.sync(n, tr, t)
        frames = self.inj.on_sync(n, t, res.frames, self.devices)
        if self.inj.plant_killed:
            frames = []
        self.meas.clear_fresh()
        for fr in frames:
            if isinstance(fr, ErrorFrame):
                self.errors += 1
            elif not self.sup.on_frame_py(fr[0], fr[1], t):
                self.rx.decode_to(self.meas, fr[0], fr[1])
        self.sup.set_inputs(bus_error_frames=self.errors)
        self.cmd.set((0.001, 0.002, 0.003), (7, 7, 7))
        st = self.sup.check_py(t, n, self.meas, self.cmd, 0)
        if n * DT >= 0.2 and self.sup.state == 0:
            assert self.sup.arm(t)[0], self.sup.persisting()
        if st == SAFETY_TRIPPED and self.t_trip is None:
            self.t_trip = t
            assert self.cmd.valve_current_a == [0.0, 0.0, 0.0]
        self.devices.set_setpoints(self.cmd.valve_current_a, t)
        self.n += 1
        return st

    def run(self, t_end, stop=True):
        while self.n * DT < t_end - 1e-12:
            if self.step() == SAFETY_TRIPPED and stop:
                break
        return self


FAULTS = [
    # spec, expected first cause(s)
    ("drop:EncoderJ2@1.0s+0.5s", {"timeout"}),
    ("encoder-timeout:J3@1.0s", {"timeout"}),
    ("pressure-timeout:J1@1.0s", {"timeout"}),
    ("strain-timeout@1.0s", {"timeout"}),
    ("delay:5ms@1.0s", {"late_frame"}),
    ("duplicate:PressureJ2@1.0s", {"e2e_errors"}),
    ("duplicate:0.1@1.0s", {"e2e_errors"}),
    ("reorder:PressureJ3@1.0s", {"e2e_errors"}),
    ("crc:PressureJ1@1.0s", {"e2e_errors"}),
    ("crc:EncoderJ1@1.0s", {"e2e_errors", "timeout"}),
    ("stuck-counter:EncoderJ3@1.0s", {"e2e_errors", "timeout"}),
    ("stuck-counter:StrainL3@1.0s", {"e2e_errors"}),
    ("sensor-stuck:pressure-J1@1.0s", {"sensor_stuck"}),
    ("sensor-stuck:encoder-J1@1.0s", {"sensor_stuck"}),
    ("sensor-nan:encoder-J2@1.0s", {"emcy", "sensor_status"}),
    ("sensor-nan:pressure-J3@1.0s", {"emcy", "sensor_status"}),
    ("sensor-nan:strain@1.0s", {"emcy", "sensor_status"}),
    ("sensor-range:pressure-J2@1.0s", {"emcy", "sensor_status", "pressure_limit"}),
    ("sensor-range:encoder-J1@1.0s", {"emcy", "sensor_status", "position_limit", "velocity_limit"}),
    ("sensor-range:strain@1.0s", {"emcy", "sensor_status"}),
    ("node-silence:ValveJ1@1.0s", {"timeout"}),
    ("node-silence:PressureJ2@1.0s", {"timeout"}),
    ("amp-fault:J3@1.0s", {"emcy"}),
    ("estop@1.0s", {"estop", "emcy"}),
    ("bus-error@1.0s+0.1s", {"bus_errors"}),
    ("kill-plant@1.0s", {"timeout"}),
]


#: cia: no CRC, no alive counter, no E-stop frame (duplicates and a reordered frame carry
#: the same values: nothing to detect); status conditions arrive as EMCY; the external
#: E-stop is an NMT STOP from another master
CIA_FAULTS = [
    ("drop:EncoderJ2@1.0s+0.5s", {"timeout"}),
    ("encoder-timeout:J3@1.0s", {"timeout"}),
    ("pressure-timeout:J1@1.0s", {"timeout"}),
    ("strain-timeout@1.0s", {"timeout"}),
    ("timeout:ValveStatusJ2@1.0s", {"timeout"}),
    ("delay:5ms@1.0s", {"late_frame"}),
    ("sensor-stuck:pressure-J1@1.0s", {"sensor_stuck"}),
    ("sensor-stuck:encoder-J1@1.0s", {"sensor_stuck"}),
    ("sensor-nan:encoder-J2@1.0s", {"emcy"}),
    ("sensor-nan:pressure-J3@1.0s", {"emcy"}),
    ("sensor-nan:strain@1.0s", {"emcy"}),
    ("sensor-range:pressure-J2@1.0s", {"emcy", "pressure_limit"}),
    ("sensor-range:encoder-J1@1.0s", {"emcy", "position_limit", "velocity_limit"}),
    ("sensor-range:strain@1.0s", {"emcy"}),
    ("node-silence:ValveJ1@1.0s", {"timeout"}),
    ("node-silence:PressureJ2@1.0s", {"timeout"}),
    ("amp-fault:J3@1.0s", {"emcy"}),
    ("estop@1.0s", {"node_state", "timeout", "valve_state"}),
    ("bus-error@1.0s+0.1s", {"bus_errors"}),
    ("kill-plant@1.0s", {"timeout"}),
]
CASES = [("hdfra-e2e", *f) for f in FAULTS] + [("cia", *f) for f in CIA_FAULTS]


@pytest.mark.parametrize("profile, spec, causes", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_fault_detected_within_three_major_cycles(profile, spec, causes):
    rig = Rig([spec], profile=profile).run(1.5)
    rec = rig.inj.records()[0]
    assert rec["onset_s"] is not None
    assert rig.t_trip is not None, f"{spec}: not detected"
    assert 0.0 <= rig.t_trip - rec["onset_s"] <= BAR_S, (spec, rig.t_trip - rec["onset_s"])
    first = rig.sup.first_cause()
    assert first["cause"] in causes, first
    assert rig.sup.safe_frames()[-1][0] == "Nmt"


@pytest.mark.parametrize("profile, seed", [("hdfra-e2e", 0), ("hdfra-e2e", 1), ("cia", 0)])
def test_five_percent_drops_through_the_device_models_never_trip(profile, seed):
    rig = Rig(["drop:0.05"], seed=seed, profile=profile).run(6.0)
    assert rig.t_trip is None, rig.sup.first_cause()
    assert rig.inj.records()[0]["affected"] > 500


@pytest.mark.parametrize("profile", ["hdfra-e2e", "cia"])
def test_amp_fault_valve_in_fail_safe_and_reported(profile):
    rig = Rig(["amp-fault:J1@1.0s"], profile=profile).run(1.2, stop=False)
    assert rig.devices.valve_states[0] == "FAULT_DISABLED"
    ev = [e for e in rig.sup.events() if e["kind"] in ("trip", "cause")]
    assert {"emcy", "valve_fault"} <= {e["cause"] for e in ev}
