"""Fault injection over the virtual bus: every fault class is detected within 3 major
cycles (30 ms) of its onset, the valves are commanded safe in the same substep, the run
ends without an uncaught exception, and the logs are complete (docs/safety.md). Every
class on hdfra-e2e (the E2E faults exist only there); on cia, the classes whose detection
takes another way there (no counters: SYNC timing and heartbeats; status as EMCY; the
external E-stop is an NMT STOP; the safe state through control words and NMT)."""
from __future__ import annotations

import numpy as np
import pytest

from hdfra_rt.config.controller import load_controller_config
from hil.harness import run_case

ONSET = 1.5
DURATION = 2.2
DETECT_BOUND_S = 0.030
SUBSTEP_S = 0.001

FAULTS = [
    "drop:EncoderJ2@1.5s+0.5s",
    "delay:5ms@1.5s",
    "duplicate:PressureJ1@1.5s",
    "reorder:EncoderJ1@1.5s",
    "crc:PressureJ1@1.5s",
    "stuck-counter:EncoderJ3@1.5s",
    "encoder-timeout:J2@1.5s",
    "pressure-timeout:J1@1.5s",
    "strain-timeout@1.5s",
    "sensor-stuck:pressure-J1@1.5s",
    "sensor-nan:encoder-J1@1.5s",
    "sensor-range:pressure-J2@1.5s",
    "node-silence:ValveJ1@1.5s",
    "amp-fault:J3@1.5s",
    "estop@1.5s",
    "bus-error@1.5s+0.1s",
    "kill-plant@1.5s",
]


CIA_FAULTS = [
    "drop:EncoderJ2@1.5s+0.5s",
    "delay:5ms@1.5s",
    "pressure-timeout:J1@1.5s",
    "sensor-nan:encoder-J1@1.5s",
    "node-silence:ValveJ1@1.5s",
    "amp-fault:J3@1.5s",
    "estop@1.5s",
    "kill-plant@1.5s",
]
CASES = [("hdfra-e2e", f) for f in FAULTS] + [("cia", f) for f in CIA_FAULTS]


def cfg(profile, **overrides):
    return load_controller_config(overrides={"bus.profile": profile, **overrides})


@pytest.mark.parametrize("profile, spec", CASES, ids=[f"{p}-{f}" for p, f in CASES])
def test_fault_is_detected_and_made_safe(profile, spec):
    res = run_case("cc", "paper-nominal", transport="virtual", duration_s=DURATION, faults=[spec],
                   ctrl_cfg=cfg(profile))
    s = res.summary
    assert s["safety"]["tripped"], f"{spec}: no trip; events {s['safety']['events'][:5]}"
    (f,) = s["faults"]
    assert f["onset_s"] is not None and f["detected_s"] is not None, f
    assert f["detected_s"] - f["onset_s"] <= DETECT_BOUND_S + 1e-9, f
    assert f["safe_s"] is not None and f["safe_s"] - f["detected_s"] <= SUBSTEP_S + 1e-9, f
    assert f["cause"] and f["logs_complete"], f
    # after the safe command every setpoint the controller sent is zero
    k_safe = int(round(f["safe_s"] / SUBSTEP_S))
    assert np.all(res.current[res.t > f["safe_s"] + 2 * SUBSTEP_S] == 0.0), spec
    assert k_safe > 0


@pytest.mark.parametrize("profile", ["cia", "hdfra-e2e"])
def test_no_fault_no_trip(profile):
    res = run_case("cc", "paper-nominal", transport="virtual", duration_s=DURATION, ctrl_cfg=cfg(profile))
    assert not res.summary["safety"]["tripped"], res.summary["safety"]["events"][:5]
    assert res.summary["faults"] == []


#: known gap, measured: on cia, 5 % loss costs J2/J3 5-12x their lossless RMSE_ss (seeds
#: 0-2). Not the encoders' rate (100 Hz on every profile) but cia's valve commands at
#: 500 Hz: cia-shared, the same devices with the setpoints in one 1 kHz frame, stays
#: within 1.01x under the same loss (docs/safety.md, "Known gap"). Not a trip. On cia the
#: FHS's prediction of each pressure sample over its age closes it too (within 1.25x), at a
#: lossless cost on J2/J3 (+30-40 %): the option, not the default.
PREDICTED = {"fhs.predict_sample_age": True}
CIA_LOSS_GAP = pytest.mark.xfail(reason="cia: 5 % loss degrades J2/J3 beyond 2x (known gap, docs/safety.md)",
                                 strict=False)


@pytest.mark.parametrize("profile, seed, overrides", [
    pytest.param("cia", 0, {}, marks=CIA_LOSS_GAP), pytest.param("cia", 1, {}, marks=CIA_LOSS_GAP),
    ("hdfra-e2e", 2, {}), ("cia-shared", 0, {}), ("cia-shared", 1, {}), ("cia", 0, PREDICTED), ("cia", 1, PREDICTED)],
    ids=["cia-0", "cia-1", "hdfra-e2e-2", "cia-shared-0", "cia-shared-1", "cia-predicted-0", "cia-predicted-1"])
def test_five_percent_random_drops_keep_tracking_without_a_trip(profile, seed, overrides):
    """5 % of every device frame lost (encoders, pressures, strains, status, heartbeats),
    different loss patterns: no trip, and RMSE_ss within twice the lossless run's."""
    nominal = run_case("cc", "paper-nominal", transport="virtual", duration_s=4.0, seed=seed,
                       ctrl_cfg=cfg(profile, **overrides))
    lossy = run_case("cc", "paper-nominal", transport="virtual", duration_s=4.0, faults=["drop:0.05"],
                     seed=seed, ctrl_cfg=cfg(profile, **overrides))
    assert not lossy.summary["safety"]["tripped"], lossy.summary["safety"]["first"]
    a, b = lossy.summary["metrics"]["rmse_ss_rad"], nominal.summary["metrics"]["rmse_ss_rad"]
    assert all(x <= 2.0 * y for x, y in zip(a, b)), (a, b)


def test_killed_controller_leaves_the_valves_to_their_watchdogs():
    """The controller dies (sends nothing more, no safe state): in real time the
    amplifiers' setpoint watchdogs (20 ms) must put the valves to their fail-safe state."""
    res = run_case("pid", "paper-nominal", transport="virtual", mode="realtime", duration_s=1.6,
                   faults=["kill-controller@1.2s"], ctrl_cfg=cfg("cia"))
    f = res.summary["faults"][0]
    assert f["kind"] == "kill-controller" and f["onset_s"] is not None
    assert all(st.startswith("FAULT") for st in f["valve_states_at_end"]), f
