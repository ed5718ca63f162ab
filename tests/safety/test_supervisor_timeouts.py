"""Frame timeouts, heartbeat consumer, node silence: trip within the bound, never on
nominal traffic, never with 5 % random frame drops (lossy timeouts, docs/safety.md)."""
import pytest

from hdfra_rt.safety.supervisor import SAFETY_ARMED, SAFETY_TRIPPED

from .synth import Traffic, trip_delay

BAR_S = 0.030          # the detection bar: 3 major cycles


def test_nominal_10s_never_trips():
    tr = Traffic().run(10.0)
    assert tr.arm_result[0]
    assert tr.t_trip is None
    assert tr.sup.state == SAFETY_ARMED
    assert not any(e["kind"] in ("trip", "cause", "warning") for e in tr.sup.events())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_five_percent_random_drops_10s_never_trip(seed):
    tr = Traffic(drop=0.05, seed=seed).run(10.0)
    assert tr.t_trip is None, tr.sup.first_cause()
    kinds = [e["kind"] for e in tr.sup.events()]
    assert "lossy_on" in kinds                  # the lossy timeouts were in force


@pytest.mark.parametrize("message, timeout_s", [
    ("EncoderJ1", 0.025), ("EncoderJ2", 0.025), ("EncoderJ3", 0.025),
    ("PressureJ1", 0.015), ("PressureJ3", 0.015), ("StrainL3", 0.015),
    ("ValveStatusJ1", 0.025), ("ValveStatusJ3", 0.025),
])
@pytest.mark.parametrize("onset", [2.0, 2.0095])
def test_input_timeout_trips_within_bound(message, timeout_s, onset):
    tr = Traffic()
    tr.silence([message], onset)
    tr.run(onset + 0.2, stop_on_trip=True)
    d = trip_delay(tr, onset)
    assert d is not None and 0 < d <= timeout_s + 0.0011
    assert d <= BAR_S
    first = tr.sup.first_cause()
    assert first["cause"] == "timeout" and first["target"] == message
    assert first["value"] > first["limit"] == pytest.approx(timeout_s)


def test_node_silence_detected_by_process_data_first():
    tr = Traffic()
    tr.silence(["EncoderJ3"], 3.0)           # TPDO, heartbeat and EMCY of the node
    tr.run(3.3, stop_on_trip=True)
    assert trip_delay(tr, 3.0) <= BAR_S
    assert tr.sup.first_cause()["cause"] == "timeout"


def test_heartbeat_timeout_without_process_data_loss():
    tr = Traffic()
    tr.silence(["HeartbeatPressureJ2"], 1.0)
    tr.run(1.6, stop_on_trip=True)
    first = tr.sup.first_cause()
    assert first["cause"] == "heartbeat" and first["target"] == "PressureJ2"
    # last heartbeat at most 100 ms before the onset; timeout 250 ms
    assert trip_delay(tr, 1.0) <= 0.25 + 0.0011


def test_lossy_timeout_applies_only_with_corroboration():
    # a clean bus: two missing encoder samples trip (strict)
    tr = Traffic()
    tr.silence(["EncoderJ1"], 1.0, 1.025)
    tr.run(1.2)
    assert tr.sup.first_cause()["cause"] == "timeout"
    # the same gap while the other inputs lose frames: tolerated (lossy)
    tr = Traffic(drop=0.05, seed=7)
    tr.silence(["EncoderJ1"], 1.0, 1.025)
    tr.run(1.2)
    assert tr.t_trip is None, tr.sup.first_cause()
    # but a real silence under loss still trips, within the lossy bound
    tr = Traffic(drop=0.05, seed=7)
    tr.silence(["EncoderJ1"], 1.0)
    tr.run(1.2, stop_on_trip=True)
    assert tr.sup.first_cause()["target"] == "EncoderJ1"
    assert trip_delay(tr, 1.0) <= 0.055 + 0.0011


def test_not_armed_before_every_input_was_seen():
    tr = Traffic(arm_at=0.0)
    tr.step()
    ok, why = tr.sup.arm(0.0)
    assert not ok and "not_seen" in why
    tr.run(0.2)
    assert tr.armed


def test_inactive_supervisor_never_trips():
    tr = Traffic(arm_at=1e9)
    tr.silence(["EncoderJ1", "PressureJ1"], 0.5)
    tr.run(1.0)
    assert tr.t_trip is None
    assert "timeout" in tr.sup.persisting()
