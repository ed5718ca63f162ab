"""`--fault sync-jitter`: the direct transport takes every SYNC (the devices' sample, the
valves' latch) late by a seeded random amount, or by the offsets a real-time run measured,
while the controller counts substeps. A real-time run reports its own sampling jitter and
writes those offsets with `--out`. Over a bus the fault is refused: there the jitter is real."""
from __future__ import annotations

import re

import numpy as np
import pytest

from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.errors import UserError
from hil.harness import run_case
from hil.metrics import grid_offsets
from hil.rig.faults import parse_fault, sync_lateness
from hil.scenarios import get_scenario
from hil.transports.bus import sample_jitter_us
from hil.transports.direct import run_direct

H = 1e-3
CIA = load_controller_config(None, {"bus.profile": "cia"})


def _offsets_file(path, k, off):
    np.savez(path, sync_k=np.asarray(k), sync_offset_s=np.asarray(off, dtype=float))
    return str(path)


def test_the_spec_takes_an_rms_time_or_a_file():
    f = parse_fault("sync-jitter:20us@2s+1s")
    assert f.kind == "sync-jitter" and f.delay_s == pytest.approx(20e-6) and (f.onset_s, f.duration_s) == (2.0, 1.0)
    assert parse_fault("sync-jitter:run.npz").params == {"file": "run.npz"}


@pytest.mark.parametrize("spec, problem", [
    ("sync-jitter", "needs an RMS time, a file or 'measured'"),
    ("sync-jitter:3ms", "jitter must be in (0, 1 ms]"),
    ("sync-jitter:fast", "is not a time"),
])
def test_a_bad_spec_is_one_line_naming_it(spec, problem):
    with pytest.raises(UserError, match="^" + re.escape(f"--fault {spec!r}: ") + ".*" + re.escape(problem)):
        parse_fault(spec)


def test_random_lateness_is_seeded_non_negative_and_confined_to_its_window():
    f = parse_fault("sync-jitter:50us@1s+0.5s")
    d1, info = sync_lateness([f], seed=3, n=2000, h=H)
    d2, _ = sync_lateness([f], seed=3, n=2000, h=H)
    d3, _ = sync_lateness([f], seed=4, n=2000, h=H)
    assert np.array_equal(d1, d2) and not np.array_equal(d1, d3)
    k = np.arange(2001)
    inside = (k >= 1000) & (k < 1500)
    assert np.all(d1[~inside] == 0.0) and np.all(d1[inside] >= 0.0)
    assert 25.0 < np.std(d1[inside]) * 1e6 < 40.0          # |N(0, 50 us)|: std 0.60 sigma
    assert info["kind"] == "sync-jitter" and info["clamped"] == 0
    assert sync_lateness([parse_fault("drop:0.1")], 0, 10, H) is None


def test_offsets_from_a_file_land_on_their_substeps_and_stalls_are_clamped(tmp_path):
    path = _offsets_file(tmp_path / "rt.npz", [5, 6, 7, 99999], [10e-6, -4e-6, 3e-3, 1e-6])
    d, info = sync_lateness([parse_fault(f"sync-jitter:{path}")], 0, 100, H)
    assert d[5] == pytest.approx(10e-6) and d[6] == pytest.approx(-4e-6)
    assert d[7] == pytest.approx(0.5 * H) and info["clamped"] == 1       # a 3 ms stall: half a substep
    assert np.count_nonzero(d) == 3                                     # beyond the run: ignored


def test_measured_replays_the_packaged_offsets_of_a_real_time_run():
    """`sync-jitter:measured`: the offsets of a 10 s real-time two-process run, shipped
    with the package (a few microseconds typically, stalls clamped to half a substep)."""
    d, info = sync_lateness([parse_fault("sync-jitter:measured")], 0, 10_000, H)
    assert info["sources"][0].endswith("sync_offsets_measured.npz (10000 SYNCs)")
    dev = np.abs(d - np.median(d)) * 1e6
    assert np.percentile(dev, 50) < 5.0 and 0 < info["clamped"] < 100


@pytest.mark.parametrize("content, problem", [
    (None, "cannot read"),
    ({"k": [1]}, "has no sync_k / sync_offset_s"),
    ({"sync_k": [1, 2], "sync_offset_s": [0.0]}, "must be 1-D, of one length"),
])
def test_a_bad_offsets_file_is_one_line(tmp_path, content, problem):
    path = tmp_path / "bad.npz"
    if content is not None:
        np.savez(path, **{k: np.asarray(v) for k, v in content.items()})
    f = parse_fault(f"sync-jitter:{path}")
    with pytest.raises(UserError, match=problem):
        sync_lateness([f], 0, 10, H)


def test_zero_offsets_reproduce_the_plain_run_bit_for_bit(tmp_path):
    """The jittered path (the plant advanced to each SYNC's time) is the plain one when
    every SYNC is on time."""
    path = _offsets_file(tmp_path / "zero.npz", np.arange(3001), np.zeros(3001))
    sc = get_scenario("paper-nominal")
    plain = run_direct("cc", sc, ctrl_cfg=CIA, duration_s=3.0)
    zero = run_direct("cc", sc, ctrl_cfg=CIA, duration_s=3.0, faults=[f"sync-jitter:{path}"])
    assert np.array_equal(plain.gamma, zero.gamma) and np.array_equal(plain.current, zero.current)


def test_jitter_changes_the_run_and_is_reported():
    sc = get_scenario("paper-nominal")
    plain = run_direct("cc", sc, ctrl_cfg=CIA, duration_s=3.0)
    jit = run_direct("cc", sc, ctrl_cfg=CIA, duration_s=3.0, faults=["sync-jitter:30us"])
    assert not np.array_equal(plain.gamma, jit.gamma)
    (rec,) = jit.summary["faults"]
    assert rec["kind"] == "sync-jitter" and 10.0 < rec["jitter_us"]["std"] < 25.0 and rec["clamped"] == 0
    assert jit.summary["engine"]["name"] == "python"


def test_over_a_bus_the_fault_is_refused_before_the_bus_opens():
    with pytest.raises(UserError, match="a direct-transport fault"):
        run_case("cc", "paper-nominal", transport="virtual", mode="lockstep", duration_s=1.5,
                 faults=["sync-jitter:10us"])


def test_the_sampling_jitter_is_measured_against_the_grid_without_its_offset():
    k = np.arange(1000)
    t = 7.0 + k * H + 250e-6                      # the grid's own offset (the first SYNC's lateness)
    t[100] += 40e-6                               # one SYNC 40 us late
    j = sample_jitter_us(grid_offsets(t, k, H))
    assert j["p50"] == pytest.approx(0.0, abs=1e-3) and j["max"] == pytest.approx(40.0, rel=1e-6)
    assert sample_jitter_us(grid_offsets(t[:5], k[:5], H)) is None


@pytest.mark.parametrize("jitter", ["sync-jitter:100us", "sync-jitter:measured"])
def test_late_sync_samples_moved_back_to_the_grid_keep_the_on_time_trajectory(jitter):
    """The devices sample when a SYNC arrives; told each SYNC's lateness, the observer moves
    the encoder samples back to the grid time along its velocity estimate
    (beso.sample_time_compensation). The arm then follows the on-time run's trajectory
    more closely than when a late sample is taken for the grid time's, on every joint."""
    sc = get_scenario("paper-nominal")
    on_time = run_direct("cc", sc, ctrl_cfg=CIA, duration_s=4.0)
    settled = on_time.t >= 1.0
    dev = {}
    for comp in (True, False):
        cfg = load_controller_config(None, {"bus.profile": "cia", "beso.sample_time_compensation": comp})
        res = run_direct("cc", sc, ctrl_cfg=cfg, duration_s=4.0, faults=[jitter])
        dev[comp] = np.sqrt(np.mean((res.gamma[settled] - on_time.gamma[settled]) ** 2, axis=0))
    assert np.all(dev[True] < dev[False]), dev
    assert np.all(dev[True][1:] < 0.7 * dev[False][1:]), dev          # joints 2-3: most of it gone


# ----------------------------------------------------------------------------- metrics
# The tracking error of a sample is the arm at the instant it was sampled minus the
# reference at that same instant: a late SYNC is a timing error (the jitter figures say
# so), not a tracking error.

def _paper_reference(t):
    """The scenario's trajectory expressions evaluated at exactly ``t`` (not from a table)."""
    from hdfra_rt.reference import Expression

    t = np.asarray(t, dtype=float)
    return np.stack([Expression(x).evaluate(t) for x in get_scenario("paper-nominal", 0).trajectory], axis=1)


def test_the_reference_between_grid_points_is_the_trajectory_itself():
    from hdfra_rt.reference import reference_table
    from hil.metrics import reference_at

    table = reference_table(get_scenario("paper-nominal", 0).trajectory, 2.0, H)
    t = np.array([0.0, 0.1234567, 0.5 + 0.49 * H, 1.0 + 0.51 * H, 1.7 + 3e-3])
    assert np.abs(reference_at(table, t, H) - _paper_reference(t)).max() < 1e-9
    # on the grid it is the table's own row
    assert np.array_equal(reference_at(table, np.arange(5) * H, H), table[:5, :, 0])


def test_a_real_time_sample_of_an_arm_on_its_reference_has_no_error_however_late_its_sync():
    from types import SimpleNamespace

    from hdfra_rt.core.diag import DIAG_SIZE
    from hdfra_rt.reference import reference_table
    from hil.transports.bus import _metrics_from_truth

    n = 3000
    scenario = get_scenario("paper-nominal", 0)
    table = reference_table(scenario.trajectory, n * H + 2 * H, H)
    k = np.arange(n)
    late = np.zeros(n)
    late[1500:1504] = [1.3e-3, 3.05e-3, 2.1e-3, 1.0e-3]   # a stalled loop's SYNCs
    late[2200] = 300e-6
    t_plant = 0.8 + k * H + 20e-6 + late      # the plant's clock: its own origin and transit
    tau = k * H + late
    q = np.zeros((n, 5))
    q[:, :3] = _paper_reference(tau)          # the arm exactly on its path, sampled at tau
    truth = {"t": t_plant, "sync_counter": k % 240 + 1, "q": q, "qd": np.zeros((n, 5))}
    rec = SimpleNamespace(n=n, current=np.zeros((n, 3)), diag=np.zeros((n, DIAG_SIZE)))
    res = _metrics_from_truth("cc", scenario, CIA, n * H, "process", "realtime", table, truth, rec,
                              SimpleNamespace(status_any=0), 1.0, {}, SimpleNamespace(report=dict), None)
    assert max(res.summary["metrics"]["max_abs_error_ss_rad"]) < 1e-9
    # against the grid time's reference those samples would read as the path's travel
    assert np.abs(q[1501, :3] - table[1501, :, 0]).max() > 2e-3


def test_a_replayed_late_sync_is_compared_with_the_reference_at_its_own_instant(tmp_path):
    k = np.arange(1, 2001)
    late = np.where(k % 7 == 0, 400e-6, 30e-6)
    path = _offsets_file(tmp_path / "rt.npz", k, late)
    res = run_direct("cc", get_scenario("paper-nominal", 0), duration_s=2.0, ctrl_cfg=CIA,
                     faults=[f"sync-jitter:{path}"])
    lateness, _ = sync_lateness([parse_fault(f"sync-jitter:{path}")], 0, 2000, H)
    # row i is the plant at SYNC i + 1
    tau = res.t + lateness[1:]
    assert np.abs(res.gamma_d - _paper_reference(tau)).max() < 1e-9
    assert np.abs(res.gamma_d - _paper_reference(res.t)).max() > 1e-4
