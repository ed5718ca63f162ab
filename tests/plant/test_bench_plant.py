"""`hdfra-hil bench --section plant`: figures and their structure.

Speed targets (>= 50x real time) are reported by the bench, never asserted here: these
machines are shared and noisy (docs/decisions.md).
"""
from __future__ import annotations

import json

import pytest

from hil.bench.plant import run_plant_bench
from hil.cli import main


def test_plant_bench_reports_consistent_figures():
    r = run_plant_bench(duration_s=1.0, ivp_duration_s=0.05, repeats=1)
    assert r["wall_s"] > 0 and r["realtime_factor"] == pytest.approx(1.0 / r["wall_s"], rel=0.05)
    assert isinstance(r["meets_target"], bool) and r["meets_target"] == (r["realtime_factor"] >= 50.0)
    assert r["solve_ivp_ratio"] > 0
    # the two paths of the bench integrate the same profile: they must agree
    assert max(r["solve_ivp_max_joint_diff_rad"]) < 1e-6


def test_cli_sections_and_json(tmp_path, capsys):
    path = tmp_path / "b.json"
    assert main(["bench", "--quick", "--json", str(path)]) == 0
    d = json.loads(path.read_text())
    assert {"plant", "hil"} <= set(d)
    assert d["plant"]["realtime_factor"] > 0 and d["plant"]["solve_ivp_ratio"] > 0
    # the quick HIL section runs past the metrics' settling time (it once stopped at it and
    # reported only an error)
    assert "error" not in d["hil"], d["hil"]
    assert d["hil"]["lockstep_10s_wall_s"] > 0 and d["hil"]["direct_10s_wall_s"] > 0
    # a 10 s run's figure: the quick run's loop scaled, its commissioning and stop counted once
    h = d["hil"]
    assert 0 < h["loop_wall_s"] < h["wall_s"] < h["total_wall_s_incl_boot"]
    assert h["lockstep_10s_wall_s"] == pytest.approx(
        h["wall_s"] - h["loop_wall_s"] + h["loop_wall_s"] * 10.0 / h["duration_s"])
    assert d["hil"]["direct_parity"]["within_tolerance"]
    out = capsys.readouterr().out
    assert "[plant]" in out and "realtime factor" in out and "solve_ivp ratio" in out


def test_missing_section_is_an_error_entry(monkeypatch, tmp_path):
    from hil.commands import bench

    monkeypatch.setitem(bench.SECTIONS, "hil", ("hil.no_such_module", "run_hil_bench", "format_hil"))
    path = tmp_path / "b.json"
    assert main(["bench", "--section", "hil", "--json", str(path)]) == 0
    d = json.loads(path.read_text())
    assert set(d["hil"]) == {"error"} and "no_such_module" in d["hil"]["error"]


def test_bench_bad_plant_file_is_a_user_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[arm]\nlink1_length_m = 'x'\n")
    assert main(["bench", "--section", "plant", "--plant", str(bad)]) == 2
    assert capsys.readouterr().err.strip().startswith(f"error: {bad}: arm.link1_length_m")
