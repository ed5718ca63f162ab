"""Following-error supervision (CiA 402's 0x6065 window and 0x6066 time): a joint that
stays beyond its window around the controller's position demand for longer than its time
trips `following_error`; shorter excursions, lost samples of a joint that follows, and a
controller that is not active do not."""
import math

import pytest

from hdfra_rt.safety.config import load_safety_config

from .synth import Traffic, trajectory_demand

WINDOW = (0.5, 0.5, 0.15)          # safety.toml
TIME = 0.1


def _follow(tr):
    tr.demand = trajectory_demand(tr)
    return tr


RAMP = 2.0                         # rad/s: the arm falls behind slower than any speed limit


def _lag(tr, j, offset, onset, end=math.inf):
    """From `onset`, joint j's encoder shows the arm falling behind its demand at RAMP, up
    to `offset` rad; from `end` it catches up at RAMP (no step: no speed limit trips)."""
    def hook(k, t, sig):
        if t >= onset - 1e-12:
            lag = min(RAMP * (t - onset), offset)
            if t > end:
                lag = max(min(RAMP * (end - onset), offset) - RAMP * (t - end), 0.0)
            sig["q"][j] += lag
    tr.signal_hooks.append(hook)


def _first_sample_after(t):
    """Encoder samples come at substep 1 of each 10 ms major cycle."""
    k = math.floor(t / 1e-3 + 1e-9) + 1
    while k % 10 != 1:
        k += 1
    return k * 1e-3


def test_the_defaults_are_the_documented_window_and_time():
    cfg = load_safety_config()
    assert cfg["following_error.enabled"] is True
    assert tuple(cfg["following_error.window_rad"]) == WINDOW
    assert tuple(cfg["following_error.time_s"]) == (TIME,) * 3


def test_a_joint_that_follows_its_demand_never_trips_even_with_lost_frames():
    tr = _follow(Traffic(drop=0.05, seed=4)).run(3.0)
    fe = tr.sup.following_error()
    assert tr.t_trip is None, tr.sup.first_cause()
    # what is left is the encoder's quantisation: 2 pi / 2**20 rad
    assert max(fe["peak_rad"]) < 1e-5
    assert fe["longest_excursion_s"] == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("j", [0, 1, 2])
def test_beyond_the_window_for_its_time_trips_within_that_time(j):
    tr = _follow(Traffic())
    _lag(tr, j, 1.2 * WINDOW[j], 2.0)
    tr.run(3.0, stop_on_trip=True)
    f = tr.sup.first_cause()
    assert (f["cause"], f["target"]) == ("following_error", f"J{j + 1}")
    assert abs(f["value"]) > WINDOW[j] == f["limit"]
    # the clock starts at the first encoder sample beyond the window
    first_beyond = _first_sample_after(2.0 + WINDOW[j] / RAMP)
    assert TIME - 1e-9 <= tr.t_trip - first_beyond <= TIME + 1e-3 + 1e-9


def test_an_excursion_shorter_than_the_time_is_tolerated():
    tr = _follow(Traffic())
    # up to 1.3 windows and straight back: beyond the window for 0.6 W / RAMP = 45 ms
    _lag(tr, 2, 1.3 * WINDOW[2], 2.0, 2.0 + 1.3 * WINDOW[2] / RAMP)
    tr.run(3.0)
    assert tr.t_trip is None, tr.sup.first_cause()
    fe = tr.sup.following_error()
    assert fe["peak_rad"][2] > WINDOW[2] and 0.0 < fe["longest_excursion_s"][2] < TIME


def test_an_error_within_the_window_is_tolerated_however_long():
    tr = _follow(Traffic())
    _lag(tr, 2, 0.9 * WINDOW[2], 1.0)
    tr.run(3.0)
    assert tr.t_trip is None, tr.sup.first_cause()
    assert tr.sup.following_error()["peak_rad"][2] == pytest.approx(0.9 * WINDOW[2], abs=1e-5)


def test_lost_samples_do_not_stretch_the_bound():
    """The time runs on every substep: with the joint's frames lost after the excursion
    began, the trip still comes at the configured time (a 15 ms time, below the encoder
    timeout of 25 ms, so the lost frames themselves do not trip first)."""
    cfg = load_safety_config(None, {"following_error.time_s": [0.015, 0.015, 0.015]})
    tr = _follow(Traffic(cfg))
    _lag(tr, 0, 0.8, 2.0)
    first_beyond = _first_sample_after(2.0 + WINDOW[0] / RAMP)
    tr.silence(["EncoderJ1"], first_beyond + 0.001)
    tr.run(3.0, stop_on_trip=True)
    assert tr.sup.first_cause()["cause"] == "following_error"
    assert tr.t_trip == pytest.approx(first_beyond + 0.015, abs=1e-6)


def test_the_demand_is_referred_to_the_sample_time():
    """The demand is computed once per major cycle; a sample taken later is compared
    with the demand moved on by its rate, not with the stale value."""
    tr = Traffic()
    good = trajectory_demand(tr)

    def late_demand(t):
        pos, rate, t_d = good(t)          # the previous major cycle's demand, 10 ms older
        return ([p - r * 0.01 for p, r in zip(pos, rate)], rate, t_d - 0.01)

    tr.demand = late_demand
    tr.run(3.0)
    assert tr.t_trip is None
    # the linearisation error over 10 ms is a w^2 dt^2 / 2 at most (J1: 2e-4 rad)
    assert tr.sup.following_error()["peak_rad"][0] < 2.1e-4


def test_no_demand_no_following_error():
    """Before the controller is active there is nothing to follow."""
    tr = Traffic()
    _lag(tr, 2, 1.0, 1.0)
    tr.run(2.0)
    assert not any(e["cause"] == "following_error" for e in tr.sup.events())
    assert tr.sup.following_error()["peak_rad"] == [0.0, 0.0, 0.0]


def test_disabled_rule_never_trips():
    cfg = load_safety_config(None, {"following_error.enabled": False})
    tr = _follow(Traffic(cfg))
    _lag(tr, 2, 0.4, 1.0)
    tr.run(2.0)
    assert tr.t_trip is None, tr.sup.first_cause()


def test_rearm_after_a_following_error_trip_starts_a_new_excursion():
    tr = _follow(Traffic())
    _lag(tr, 2, 0.3, 1.0, 1.4)
    tr.run(1.7)
    assert tr.sup.first_cause()["cause"] == "following_error"
    assert "following_error" not in tr.sup.persisting()       # it never blocks a re-arm
    tr.sup.rearm_frames()
    ok, why = tr.sup.rearm(tr.t)
    assert ok, why
    tr.run(2.0)
    assert tr.sup.trips == 1 and tr.sup.state_name == "armed"


@pytest.mark.parametrize("key, value", [("following_error.window_rad", [0.0, 0.5, 0.15]),
                                        ("following_error.window_rad", [0.5, 0.5, 10.0]),
                                        ("following_error.time_s", [0.1, 0.1, 0.0]),
                                        ("following_error.time_s", [0.1, 0.1, 1e9])])
def test_window_and_time_are_bounded(key, value):
    from hdfra_rt.errors import ConfigError

    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_safety_config(None, {key: value})
