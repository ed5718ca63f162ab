"""`hdfra-rt bench` section "core": structure of run_core_bench's result (no speed
assertions: the targets are reported by the benchmark itself)."""
import json
import math

import numpy as np
import pytest

from hdfra_rt.bench.core import _split, run_core_bench


@pytest.fixture(scope="module")
def result():
    return run_core_bench(quick=True)


def _positive_finite(x):
    return isinstance(x, float) and math.isfinite(x) and x > 0.0


@pytest.mark.parametrize("name", ["cc", "adrc", "pid"])
def test_keys_and_numbers(result, name):
    r = result[name]
    for key in ("core.{n}.major_cycle_us.median", "core.{n}.major_cycle_us.p99", "core.{n}.substep_us.median",
                "core.{n}.substep_us.p99", "core.{n}.python_ratio"):
        node = {"core": result}
        for part in key.format(n=name).split("."):
            node = node[part]
        assert _positive_finite(node), (key, node)
    assert r["major_cycle_us"]["p99"] >= r["major_cycle_us"]["median"]
    assert r["substep_us"]["p99"] >= r["substep_us"]["median"]
    # a major cycle is substeps calls, so it takes longer than one fast substep
    assert r["major_cycle_us"]["median"] > r["substep_us"]["median"]
    for k in ("major_cycle_us", "substep_us"):
        assert _positive_finite(r["python"][k]["median"])
        assert r[k]["samples"] > 0 and r["python"][k]["samples"] > 0


def test_targets_and_json(result):
    t = result["targets"]
    assert t["cc_major_cycle_us_max"] == 20.0 and t["python_ratio_min"] == 30.0
    assert isinstance(t["cc_major_cycle_met"], bool) and isinstance(t["python_ratio_met"], bool)
    assert t["quick"] is True
    json.dumps(result)                           # plain JSON types only


def test_aggregator_calls_the_section():
    import argparse

    from hdfra_rt.commands.bench import run_section

    r = run_section("core", argparse.Namespace(quick=True))
    assert "error" not in r, r
    assert set(r) >= {"cc", "adrc", "pid"}


def test_split_groups_a_major_cycle_from_the_major_substep():
    per_call = np.arange(25, dtype=np.int64)       # calls k = 0..24, substeps 10, major at 1
    major, fast = _split(per_call, 0, 10, 1)
    assert major.tolist() == [sum(range(1, 11)), sum(range(11, 21))]
    assert 1 not in fast.tolist() and 11 not in fast.tolist() and 21 not in fast.tolist()
    assert len(fast) == 25 - 3
