"""Benchmark section "codec": keys, and the targets (>= 10x cantools, substep <= 10 us)."""
from __future__ import annotations

from hdfra_rt.bench_codec import run_codec_bench


def test_codec_bench_meets_targets():
    r = run_codec_bench(batches=600, cantools_batches=60)
    for key in ("encode_us", "decode_us", "substep_us", "cantools_encode_us", "cantools_decode_us"):
        assert r[key]["median"] > 0 and r[key]["p99"] >= r[key]["median"]
    assert r["cantools_ratio"] == min(r["encode_ratio"], r["decode_ratio"])
    assert r["cantools_ratio"] >= 10.0
    assert r["substep_us"]["median"] <= 10.0
    assert r["substep_frames"]["encoded"] == ["Sync", "ValveSetpoints"]
    assert r["meets_targets"] is True
