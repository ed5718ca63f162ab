"""Limits on the measurement and the controller output, sensor stuck, late frames,
E2E integrity errors, bus errors."""
import math

import pytest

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


def test_late_frames_outside_sync_window():
    tr = Traffic()
    queue = []

    def delay(k, t, frames):                 # every frame 5 substeps late from 2 s
        if t < 2.0 - 1e-12:
            return frames
        queue.append((k + 5, frames))
        out = []
        while queue and queue[0][0] <= k:
            out += queue.pop(0)[1]
        return out
    tr.frame_hooks.append(delay)
    tr.run(2.1, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert f["cause"] == "late_frame" and f["code"] == 5
    assert trip_delay(tr, 2.0) <= 0.015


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
    frames with nothing said are late."""
    def run(say):
        tr = Traffic()
        queue = []

        def stall(k, t, frames):             # a 4-substep stall at 2 s: frames of 2.000-2.003 s come at 2.004
            if 2000 <= k < 2004:
                queue.append(frames)
                return []
            if k == 2004:
                return [f for q in queue for f in q] + frames
            return frames
        tr.frame_hooks.append(stall)
        if say:
            tr.sync_late = lambda k: 4 if 2004 <= k <= 2006 else 0
        tr.run(2.1, stop_on_trip=True)
        return tr

    assert run(say=True).t_trip is None
    late = run(say=False)
    assert late.sup.first_cause()["cause"] == "late_frame"
