"""Limits on the measurement and the controller output, sensor stuck, late frames,
E2E integrity errors, bus errors."""
import math

import pytest

from hdfra_rt.errors import ConfigError
from hdfra_rt.safety.config import load_safety_config
from hdfra_rt.safety.supervisor import SAFETY_TRIPPED

from .synth import Traffic, trip_delay


def _set(field, index, value):
    def fn(s):
        s[field][index] = value(s[field][index]) if callable(value) else value
    return fn


@pytest.mark.parametrize("j, value, limit", [(0, 1.35, 1.3), (1, -1.15, -1.1), (2, 0.85, 0.8)])
def test_position_limit_trips_at_next_encoder_sample(j, value, limit):
    tr = Traffic()
    tr.at(2.0, _set("q", j, value))
    tr.run(2.1, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert f["cause"] in ("position_limit", "velocity_limit")
    tr2 = Traffic()
    tr2.at(2.0, _set("q", j, lambda q: math.copysign(abs(limit) + 0.01, limit)))
    tr2.run(2.1, stop_on_trip=True)
    assert trip_delay(tr2, 2.0) <= 0.010 + 1e-9
    assert any(e["cause"] == "position_limit" and e["target"] == f"J{j + 1}" for e in tr2.sup.events())


def test_velocity_limit_from_successive_samples():
    tr = Traffic()
    tr.at(2.0, _set("q", 2, lambda q: q + 0.06))      # 6 rad/s over one 10 ms sample
    tr.run(2.1, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert (f["cause"], f["target"]) == ("velocity_limit", "J3")
    assert abs(f["value"]) > f["limit"] == 5.0
    assert trip_delay(tr, 2.0) <= 0.010 + 1e-9


def test_pressure_above_limit_trips_at_next_sample():
    tr = Traffic()
    tr.at(2.0, _set("pa", 1, 31.9e6))
    tr.run(2.1, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert (f["cause"], f["target"]) == ("pressure_limit", "PressureJ2")
    assert trip_delay(tr, 2.0) <= 0.002


def test_brief_cavitation_tolerated_sustained_trips():
    import random
    rng = random.Random(3)
    floor = lambda p: 1e4 + rng.gauss(0, 2000)     # the plant's floor, seen through the noise
    tr = Traffic()
    tr.at(2.0, _set("pb", 0, floor), end=2.5)
    tr.run(3.0)
    assert tr.t_trip is None
    tr.at(4.0, _set("pb", 0, floor))
    tr.run(5.2, stop_on_trip=True)
    assert tr.sup.first_cause()["cause"] == "pressure_limit"
    assert 1.0 <= trip_delay(tr, 4.0) <= 1.003


def test_nonfinite_output_trips_at_once():
    tr = Traffic()
    tr.run(2.0)
    tr.signal_hooks.append(lambda k, t, s: s["current"].__setitem__(1, math.nan))
    tr.run(2.002, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert (f["cause"], f["target"]) == ("nonfinite_output", "J2")
    assert trip_delay(tr, 2.0) == pytest.approx(0.0, abs=1e-9)


def test_controller_status_bits():
    for bit, cause in ((2, "nonfinite_output"), (1, "nonfinite_input")):
        tr = Traffic()
        tr.run(1.0)
        tr.ctrl_status = bit
        tr.run(1.002, stop_on_trip=True)
        assert tr.sup.first_cause()["cause"] == cause


def test_not_active_controller_output_is_ignored():
    tr = Traffic()
    tr.run(1.0)
    tr.ctrl_status = 16 | 2
    tr.run(1.5)
    assert tr.t_trip is None


@pytest.mark.parametrize("duration, trips", [(0.15, False), (0.25, True)])
def test_saturation_longer_than_limit_trips(duration, trips):
    tr = Traffic(current_limit_a=0.02)
    tr.at(2.0, _set("current", 0, 0.02), end=2.0 + duration)
    tr.run(2.5, stop_on_trip=True)
    assert (tr.t_trip is not None) == trips
    if trips:
        assert tr.sup.first_cause()["cause"] == "saturation"
        assert trip_delay(tr, 2.0) == pytest.approx(0.2, abs=0.0011)


def test_saturation_status_bit_counts():
    tr = Traffic()
    tr.run(1.0)
    tr.ctrl_status = 4
    tr.run(1.3, stop_on_trip=True)
    assert tr.sup.first_cause()["cause"] == "saturation"


def test_stuck_encoder_while_moving():
    tr = Traffic()
    held = {}

    def freeze(s):
        held.setdefault("q", s["q"][0])
        s["q"][0] = held["q"]
    tr.at(2.0, freeze)
    tr.run(2.1, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert (f["cause"], f["target"]) == ("sensor_stuck", "EncoderJ1")
    assert trip_delay(tr, 2.0) <= 0.021


def test_encoder_at_rest_is_not_stuck():
    tr = Traffic(amplitude=(1.0, 0.0, 0.3))     # J2 held still
    tr.run(3.0)
    assert tr.t_trip is None


def test_stuck_pressure_reading():
    tr = Traffic()
    held = {}

    def freeze(s):
        held.setdefault("pa", s["pa"][2])
        s["pa"][2] = held["pa"]
    tr.at(2.0, freeze)
    tr.run(2.1, stop_on_trip=True)
    assert (tr.sup.first_cause()["cause"], tr.sup.first_cause()["target"]) == ("sensor_stuck", "PressureJ3")
    assert trip_delay(tr, 2.0) <= 0.0125


def _delay_from(onset_s, substeps):
    """Every frame from onset_s on arrives ``substeps`` substeps after its SYNC."""
    queue = []

    def hook(k, t, frames):
        if t < onset_s - 1e-12:
            return frames
        queue.append((k + substeps, frames))
        out = []
        while queue and queue[0][0] <= k:
            out += queue.pop(0)[1]
        return out
    return hook


def _stall_at(k0, substeps):
    """The devices stall once: the frames of substeps k0 .. k0+substeps-1 all come at
    k0+substeps (a plant process held off its CPU), on time before and after."""
    queue = []

    def hook(k, t, frames):
        if k0 <= k < k0 + substeps:
            queue.append(frames)
            return []
        if k == k0 + substeps:
            return [f for q in queue for f in q] + frames
        return frames
    return hook


def strict_late():
    return load_safety_config(overrides={"sync_window.max_late": 1})


def test_a_delayed_stream_trips_on_its_second_late_frame():
    tr = Traffic()
    tr.frame_hooks.append(_delay_from(2.0, 5))
    tr.run(2.1, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert f["cause"] == "late_frame" and f["code"] == 5 and f["value"] == 2
    # the second late frame of one input: one period (10 ms, the encoders) after the
    # first, which comes at most a period + the delay after the onset
    assert trip_delay(tr, 2.0) <= 0.010 + 0.010 + 0.005 + 1e-9
    assert tr.sup.warnings()["late_frame"] >= 1        # the first late frames warned


def test_one_late_frame_per_input_is_a_warning_not_a_trip():
    """A single stall of the devices (5 substeps): each input's frame of that burst is
    late once, as a lost frame would be on a real CiA 301 bus (a device does not send a
    synchronous PDO after its window); warned and counted, no trip."""
    tr = Traffic()
    tr.frame_hooks.append(_stall_at(2000, 5))
    tr.run(2.3)
    assert tr.t_trip is None, tr.sup.first_cause()
    late = [e for e in tr.sup.events() if e["kind"] == "warning" and e["cause"] == "late_frame"]
    assert late and all(e["code"] > 2 for e in late)
    assert len({e["target"] for e in late}) == len(late)          # once per input
    assert tr.sup.warnings()["late_frame"] == len(late)


def test_max_late_1_trips_on_the_first_late_frame():
    tr = Traffic(strict_late())
    tr.frame_hooks.append(_stall_at(2000, 5))
    tr.run(2.1, stop_on_trip=True)
    assert tr.sup.first_cause()["cause"] == "late_frame"
    assert trip_delay(tr, 2.0) <= 0.005 + 1e-9


def test_two_stalls_further_apart_than_the_late_window_do_not_trip():
    tr = Traffic()
    tr.frame_hooks.append(_stall_at(2000, 5))
    tr.frame_hooks.append(_stall_at(2150, 5))      # 150 ms later: outside the 100 ms window
    tr.run(2.3)
    assert tr.t_trip is None, tr.sup.first_cause()
    tr = Traffic()
    tr.frame_hooks.append(_stall_at(2000, 5))
    tr.frame_hooks.append(_stall_at(2050, 5))      # 50 ms later: inside it
    tr.run(2.3, stop_on_trip=True)
    assert tr.sup.first_cause()["cause"] == "late_frame"


def test_a_late_window_no_delayed_stream_could_fill_is_refused():
    # 2 late frames of a 50 Hz valve status need 20 ms: a 10 ms window never sees them
    with pytest.raises(ConfigError, match="late_window_s.*ValveStatus.*never trip"):
        Traffic(load_safety_config(overrides={"sync_window.late_window_s": 0.01}))


def _corrupt(names, onset, every=1):
    count = [0]

    def hook(k, t, frames):
        if t < onset - 1e-12:
            return frames
        out = []
        for fid, data in frames:
            if fid in names:
                count[0] += 1
                if count[0] % every == 0:
                    b = bytearray(data)
                    b[-1] ^= 0x10
                    data = bytes(b)
            out.append((fid, data))
        return out
    return hook


def test_crc_corruption_trips_on_second_error():
    tr = Traffic()
    tr.frame_hooks.append(_corrupt({0x1B0}, 2.0))
    tr.run(2.1, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert f["cause"] == "e2e_errors" and f["target"] == "PressureJ1"
    assert trip_delay(tr, 2.0) <= 0.0025
    assert [e["kind"] for e in tr.sup.events()].count("warning") == 1


def test_single_integrity_error_is_a_warning():
    tr = Traffic()
    tr.frame_hooks.append(_corrupt({0x1A0}, 2.0, every=10**9))
    fired = {"n": 0}

    def once(k, t, frames):
        if abs(t - 2.001) < 1e-9:
            frames = [(fid, bytes([data[0] ^ 0xFF]) + data[1:]) if fid == 0x1A1 else (fid, data)
                      for fid, data in frames]
        return frames
    tr.frame_hooks.append(once)
    tr.run(3.0)
    assert tr.t_trip is None
    assert any(e["kind"] == "warning" and e["cause"] == "e2e_errors" for e in tr.sup.events())


def test_duplicates_are_integrity_errors():
    tr = Traffic()

    def dup(k, t, frames):
        if t >= 2.0:
            return [f for f in frames for _ in (0, 1)]
        return frames
    tr.frame_hooks.append(dup)
    tr.run(2.1, stop_on_trip=True)
    assert tr.sup.first_cause()["cause"] == "e2e_errors"
    assert trip_delay(tr, 2.0) <= 0.002


def test_bus_error_frames_and_bus_off():
    tr = Traffic()
    tr.run(1.0)
    for i in range(5):
        tr.sup.set_inputs(bus_error_frames=i + 1)
        tr.run(1.0 + (i + 1) * 0.001 + 0.0005)
    assert tr.sup.first_cause()["cause"] == "bus_errors"
    assert trip_delay(tr, 1.001) <= 0.005
    tr = Traffic()
    tr.run(1.0)
    tr.sup.set_inputs(bus_off=1)
    tr.run(1.002)
    assert tr.sup.first_cause()["cause"] == "bus_errors"


def test_answers_to_syncs_sent_late_by_the_loop_are_on_time():
    """After an overrun the loop sends the skipped substeps' SYNCs late (hdfra_rt.node):
    their answers arrive as many substeps after the schedule's SYNC, on time for the SYNC
    that asked. Said so (``sync_late_substeps``), the window allows for it; the same
    frames with nothing said are late (warned; with max_late = 1, a trip)."""
    def run(say, config=None):
        tr = Traffic(config)
        tr.frame_hooks.append(_stall_at(2000, 4))    # frames of 2.000-2.003 s come at 2.004
        if say:
            tr.sync_late = lambda k: 4 if 2004 <= k <= 2006 else 0
        tr.run(2.1, stop_on_trip=True)
        return tr

    for config in (None, strict_late()):
        on_time = run(say=True, config=config)
        assert on_time.t_trip is None and "late_frame" not in on_time.sup.warnings()
    assert run(say=False).sup.warnings()["late_frame"] >= 1
    assert run(say=False, config=strict_late()).sup.first_cause()["cause"] == "late_frame"