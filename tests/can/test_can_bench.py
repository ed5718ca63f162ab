"""Benchmark section "codec": its keys and their consistency, for every bus profile.

The targets (>= 10x cantools, substep <= 10 us) are figures the bench prints and the
JSON carries (``meets_targets``); they are not asserted here: timed assertions fail on a
loaded machine (docs/decisions.md, "No timed assertions")."""
from __future__ import annotations

import pytest

from hdfra_rt.bench.codec import run_codec_bench, run_codec_section


@pytest.mark.parametrize("profile", ["cia", "hdfra-e2e"])
def test_codec_bench_reports_every_figure(profile):
    r = run_codec_bench(profile, batches=300, cantools_batches=30)
    assert r["profile"] == profile
    for key in ("encode_us", "decode_us", "substep_us", "cantools_encode_us", "cantools_decode_us"):
        assert r[key]["median"] > 0 and r[key]["p99"] >= r[key]["median"]
    assert r["cantools_ratio"] == min(r["encode_ratio"], r["decode_ratio"])
    assert r["meets_targets"] == (r["cantools_ratio"] >= r["targets"]["cantools_ratio_min"]
                                  and r["substep_us"]["median"] <= r["targets"]["substep_us_max"])


def test_substep_encodes_the_profiles_setpoint_frames():
    e2e = run_codec_bench("hdfra-e2e", batches=50, cantools_batches=5)
    cia = run_codec_bench("cia", batches=50, cantools_batches=5)
    assert e2e["substep_frames"]["encoded"] == ["Sync", "ValveSetpoints"]
    assert cia["substep_frames"]["encoded"] == ["Sync", "ValveCommandJ1", "ValveCommandJ2", "ValveCommandJ3"]


def test_section_keeps_the_e2e_keys_on_top_and_every_profile_beside(monkeypatch):
    r = run_codec_section(quick=True)
    assert set(r["by_profile"]) == {"cia", "cia-shared", "hdfra-e2e"}
    assert r["profile"] == "hdfra-e2e" and r["cantools_ratio"] == r["by_profile"]["hdfra-e2e"]["cantools_ratio"]
