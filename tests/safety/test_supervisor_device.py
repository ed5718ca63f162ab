"""Device-reported faults: valve status word, EMCY, E-stop frame, sensor status nibbles,
NMT state in heartbeats. Each trips within one frame of its report."""
import pytest

from hdfra_rt.can.codec import Codec
from hdfra_rt.safety.supervisor import SAFETY_TRIPPED

from .synth import Traffic, db, trip_delay, profile

SW = {str(v): int(k) for k, v in db().get_message_by_name("ValveStatusJ1").get_signal_by_name("StatusWord").choices.items()}


@pytest.mark.parametrize("state", ["FAULT_DISABLED", "FAULT_HOLD"])
def test_valve_fault_state_trips_at_next_status_frame(state):
    tr = Traffic()
    tr.at(2.0, lambda s: s["valve_status"].__setitem__(1, SW[state]))
    tr.run(2.1, stop_on_trip=True)
    assert trip_delay(tr, 2.0) <= 0.020 + 0.001       # status every 20 ms
    f = tr.sup.first_cause()
    assert (f["cause"], f["target"], f["code"]) == ("valve_fault", "ValveStatusJ2", SW[state])


def test_valve_not_active_trips_after_grace_only():
    tr = Traffic()
    tr.at(0.0, lambda s: s["valve_status"].__setitem__(0, SW["DISABLED"]), end=0.12)
    tr.run(0.5)
    assert tr.t_trip is None                      # within enable_grace_s of arm
    tr.at(1.0, lambda s: s["valve_status"].__setitem__(0, SW["HOLD"]))
    tr.run(1.1, stop_on_trip=True)
    assert tr.sup.first_cause()["cause"] == "valve_state"
    assert trip_delay(tr, 1.0) <= 0.021


def test_emcy_trips_in_the_substep_it_arrives():
    tr = Traffic()
    tr.at(2.0, lambda s: s["emcy"].append(("ValveJ3", 0x5000)), end=2.0005)
    tr.run(2.1, stop_on_trip=True)
    assert trip_delay(tr, 2.0) == pytest.approx(0.0, abs=1e-9)
    f = tr.sup.first_cause()
    assert (f["cause"], f["target"], f["code"]) == ("emcy", "ValveJ3", 0x5000)
    assert "0x5000" in f["text"]


def test_emcy_error_reset_does_not_trip():
    tr = Traffic()
    tr.at(2.0, lambda s: s["emcy"].append(("PressureJ1", 0)), end=2.0005)
    tr.run(2.2)
    assert tr.t_trip is None


def test_estop_frame_trips_and_blocks_rearm_until_released():
    tr = Traffic()
    c = Codec(profile())
    estop = c.frame_id("EStop")
    pending = []

    def hook(k, t, frames):
        if pending:
            frames = frames + [pending.pop(0)]
        return frames
    tr.frame_hooks.append(hook)
    tr.run(2.0)
    pending.append((estop, c.encode("EStop", (1, 1))))
    tr.run(2.01)
    f = tr.sup.first_cause()
    assert f["cause"] == "estop" and f["code"] == 1
    assert trip_delay(tr, 2.0) == pytest.approx(0.0, abs=1e-9)
    assert tr.sup.estop_reason() is None          # external E-stop: not echoed
    assert not tr.sup.rearm(tr.t)[0]
    pending.append((estop, c.encode("EStop", (0, 0))))
    tr.run(2.2)
    assert tr.sup.rearm(tr.t)[0]


def test_corrupted_estop_frame_counts_as_integrity_error():
    tr = Traffic()
    tr.run(1.0)
    bad = bytearray(Codec(profile()).encode("EStop", (1, 1)))
    bad[2] ^= 0x01
    assert tr.sup.on_frame_py(0x101, bytes(bad), tr.t)
    assert not tr.sup.estop_active


@pytest.mark.parametrize("field, index, value, target", [
    ("enc_status", 1, 2, "EncoderJ2"),          # ALARM
    ("pres_status", 0, 3, "PressureJ1"),        # OVER_RANGE
    ("pres_status", 2, 2, "PressureJ3"),        # FAULT
])
def test_sensor_status_trips(field, index, value, target):
    tr = Traffic()
    tr.at(2.0, lambda s: s[field].__setitem__(index, value))
    tr.run(2.1, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert (f["cause"], f["target"], f["code"]) == ("sensor_status", target, value)
    assert trip_delay(tr, 2.0) <= 0.010


def test_strain_fault_status_trips():
    tr = Traffic()
    tr.at(2.0, lambda s: s.__setitem__("strain_status", 2))
    tr.run(2.1, stop_on_trip=True)
    assert tr.sup.first_cause()["target"] == "StrainL3"
    assert trip_delay(tr, 2.0) <= 0.002


def test_sensor_warning_does_not_trip():
    tr = Traffic()
    tr.at(1.0, lambda s: (s["enc_status"].__setitem__(0, 1), s["pres_status"].__setitem__(1, 1)))
    tr.run(1.5)
    assert tr.t_trip is None


def test_node_leaving_operational_trips_at_its_heartbeat():
    tr = Traffic()
    tr.at(2.0, lambda s: s["nmt"].__setitem__("EncoderJ1", 127))
    tr.run(2.3, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert (f["cause"], f["target"], f["code"]) == ("node_state", "EncoderJ1", 127)
    assert trip_delay(tr, 2.0) <= 0.1 + 0.001
