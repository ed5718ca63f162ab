"""The bus schedules and their load: each profile's stays at or below 50 % at 1 Mbit/s."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hdfra_rt.can.profile import load_profile
from hdfra_rt.can.schedule import SYNC_COUNTER_OVERFLOW, Entry, Schedule, default_schedule, stuffed_bits
from hdfra_rt.errors import ConfigError

E2E = load_profile("hdfra-e2e")
CIA = load_profile("cia").configured(sync_counter_overflow=240)    # as the shipped [bus] sets it up
CIA_PLAIN = load_profile("cia")                                     # SYNC without counter


def test_worst_case_stuffed_frame_lengths():
    # 47 + 8n + floor((34 + 8n - 1)/4): the classic figures (Davis et al. 2007)
    assert [stuffed_bits(n) for n in range(9)] == [55, 65, 75, 85, 95, 105, 115, 125, 135]


@pytest.mark.parametrize("prof,frames", [(E2E, 4570.0), (CIA, 5060.0)], ids=["hdfra-e2e", "cia"])
def test_each_profile_schedule_within_budget_at_1mbit(prof, frames):
    rep = prof.schedule().report()
    assert rep["load_1mbit"] <= 0.50
    assert rep["load_500kbit"] == pytest.approx(2 * rep["load_1mbit"])
    assert rep["frames_per_s"] == pytest.approx(frames)
    # the busiest substep fits its 1 ms window at 1 Mbit/s
    assert rep["peak_substep"]["fraction_of_substep_1mbit"] < 1.0


def test_without_a_sync_counter_the_tpdos_of_a_period_share_a_sync():
    """CiA 301: without a counter a device sends on every n-th SYNC since NMT START, so the
    phases the profile asks for cannot be kept; the peak substep then overflows its 1 ms
    at 1 Mbit/s (why the shipped [bus] turns the counter on)."""
    s = CIA_PLAIN.schedule()
    assert not s.sync_counter
    assert s.entry("EncoderJ1").phase == 9 and s.configured_phase["EncoderJ1"] == 1
    assert s.transmission("EncoderJ1") == (10, None)
    assert CIA.schedule().transmission("EncoderJ1") == (10, 2)           # SYNC start value = phase + 1
    assert s.report()["peak_substep"]["fraction_of_substep_1mbit"] > 1.0
    assert s.report()["load_1mbit"] == pytest.approx(CIA.schedule().report()["load_1mbit"] - 10 / 1e3, abs=1e-3)


def test_every_fast_quantity_rate():
    s = E2E.schedule()
    rate = {e.message: s.rate_hz(e) for e in s.entries}
    assert rate["Sync"] == rate["ValveSetpoints"] == 1000.0            # every substep
    assert rate["PressureJ1"] == rate["StrainL3"] == 500.0
    assert rate["EncoderJ3"] == 100.0 and rate["ValveStatusJ2"] == 50.0
    assert rate["HeartbeatValveJ1"] == 10.0
    c = CIA.schedule()
    rate = {e.message: c.rate_hz(e) for e in c.entries}
    assert rate["Sync"] == 1000.0 and rate["ValveCommandJ3"] == 500.0    # one RPDO1 per valve
    assert rate["PressureJ1"] == rate["StrainL3"] == 500.0 and rate["EncoderJ3"] == 100.0


def test_ids_and_lengths_come_from_the_dbc(db):
    rows = {r["message"]: r for r in E2E.schedule().rows()}
    for name, r in rows.items():
        m = db.get_message_by_name(name)
        assert (r["id"], r["dlc"]) == (m.frame_id, m.length)


def test_devices_derive_their_phase_from_the_sync_counter():
    s = E2E.schedule()
    for k in range(2 * SYNC_COUNTER_OVERFLOW):
        counter = k % SYNC_COUNTER_OVERFLOW + 1
        for e in s.entries:
            if e.trigger == "sync":
                assert s.is_due(e.message, k) == s.is_due(e.message, counter - 1)
    assert s.due(0, trigger="sync") == ["PressureJ1", "PressureJ2", "PressureJ3"]
    assert s.due(1, trigger="sync") == ["StrainL3", "EncoderJ1", "EncoderJ2", "EncoderJ3"]
    assert set(s.due(0, sender="Controller")) == {"Sync", "ValveSetpoints"}


def test_bad_schedules_are_config_errors(db):
    with pytest.raises(ConfigError, match="substeps"):
        default_schedule(substeps=0)
    with pytest.raises(ConfigError, match="database"):
        Schedule((Entry("Sync", "loop", 1),))
    with pytest.raises(ConfigError, match="no such message"):
        Schedule((Entry("Nope", "loop", 1),), db=db)
    with pytest.raises(ConfigError, match="does not divide"):
        Schedule((Entry("PressureJ1", "sync", 7),), db=db)
    with pytest.raises(ConfigError, match="phase"):
        Schedule((Entry("PressureJ1", "sync", 2, phase=2),), db=db)


def test_bus_load_cli_prints_and_writes_json(tmp_path):
    path = tmp_path / "load.json"
    r = subprocess.run([sys.executable, "-m", "hdfra_rt", "bus-load", "--bus-profile", "hdfra-e2e",
                        "--bitrate", "250000", "--json", str(path)], capture_output=True, text=True, check=True)
    assert "bus load at 1 Mbit/s:    49.55 %" in r.stdout and "OK" in r.stdout
    assert "bus load at 500 kbit/s:  99.09 %" in r.stdout
    rep = json.loads(path.read_text())
    assert set(rep) >= {"frames_per_s", "load_1mbit", "load_500kbit", "profile", "profiles"}
    assert rep["profile"] == "hdfra-e2e"
    assert rep["load_1mbit"] <= 0.5 and rep["load_at_bitrate"] == pytest.approx(4 * rep["load_1mbit"])
    # every profile side by side, the default (cia) included
    assert set(rep["profiles"]) == {"cia", "cia-shared", "hdfra-e2e"}
    assert rep["profiles"]["hdfra-e2e"]["load_1mbit"] == rep["load_1mbit"]
    assert rep["profiles"]["cia"]["load_1mbit"] == pytest.approx(0.4474) and rep["profiles"]["cia"]["within_budget_1mbit"]


def test_bus_load_defaults_to_the_configured_profile():
    r = subprocess.run([sys.executable, "-m", "hdfra_rt", "bus-load", "--json", "-", "--quiet"],
                       capture_output=True, text=True, check=True)
    rep = json.loads(r.stdout)
    assert rep["profile"] == "cia" and rep["sync_counter_overflow"] == 240 and rep["frames_per_s"] == 5060.0


def test_bus_load_cli_error_is_one_line():
    r = subprocess.run([sys.executable, "-m", "hdfra_rt", "bus-load", "--substeps", "7"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("error: schedule:")
