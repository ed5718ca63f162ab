"""The fixed-step loop on a simulated clock: absolute deadlines, overrun skipping,
every cycle logged. No wall-clock assertions."""
from __future__ import annotations

import numpy as np
import pytest

from hdfra_rt.rt import loop
from hdfra_rt.rt.runtime import Runtime
from hdfra_rt.rt.schedule import Schedule
from hdfra_rt.rt.timing_log import RECORD_DTYPE, read_timing_log

from .conftest import SimWorker

P = 1_000_000  # 1 ms substep


def sim_runtime(tmp_path, factory, cycles=None, duration_s=None, schedule=None, **kw):
    clock = loop.SimClock(start_ns=5_000_000_000)
    rt = Runtime(schedule or Schedule(), factory, clock=clock, timing_log=str(tmp_path / "t.htl"),
                 max_cycles=cycles, duration_s=duration_s, flush_interval_s=0.01,
                 install_signals=kw.pop("install_signals", True), **kw)
    return rt, clock


def test_record_struct_matches_dtype():
    assert loop.RECORD_SIZE == RECORD_DTYPE.itemsize == 80
    assert loop.record_layout() == {n: RECORD_DTYPE.fields[n][1] for n in RECORD_DTYPE.names}


def test_no_drift_over_1e5_cycles(tmp_path):
    rt, clock = sim_runtime(tmp_path, lambda s: loop.CycleWorker(), cycles=100_000)
    res = rt.run()
    assert res.stop_reason == "done" and res.records == 100_000 and res.overruns == 0
    header, rec = read_timing_log(str(tmp_path / "t.htl"))
    start = header["start_ns"]
    n = np.arange(100_000, dtype=np.int64)
    assert len(rec) == 100_000
    assert np.array_equal(rec["seq"].astype(np.int64), n)
    assert np.array_equal(rec["cycle"].astype(np.int64), n)
    # absolute deadlines: exactly start + n * period, no accumulated drift
    assert np.array_equal(rec["t_sched_ns"], start + n * P)
    assert np.array_equal(rec["t_wake_ns"], rec["t_sched_ns"])
    assert np.array_equal(rec["major"].astype(np.int64), n // 10)
    assert np.array_equal(rec["substep"].astype(np.int64), n % 10)
    assert not rec["overrun"].any()
    assert header["footer"]["complete"] and header["footer"]["records"] == 100_000


def test_deadlines_absolute_despite_variable_compute(tmp_path):
    """Compute time varies (within the period): deadlines do not move with it."""
    rng = np.random.default_rng(1)
    durations = rng.integers(0, P * 9 // 10, size=20_000)
    rt, _ = sim_runtime(tmp_path, lambda s: SimWorker(compute_ns=lambda n: durations[n]), cycles=20_000)
    rt.run()
    header, rec = read_timing_log(str(tmp_path / "t.htl"))
    n = np.arange(20_000, dtype=np.int64)
    assert np.array_equal(rec["t_sched_ns"], header["start_ns"] + n * P)
    assert not rec["overrun"].any()


def test_overrun_detected_and_periods_skipped_not_burst(tmp_path):
    spans = {10: int(2.5 * P), 40: int(1.0 * P) + 1}
    rt, _ = sim_runtime(tmp_path, lambda s: SimWorker(compute_ns=lambda n: spans.get(n, 50_000)), cycles=100)
    res = rt.run()
    _, rec = read_timing_log(str(tmp_path / "t.htl"))
    assert len(rec) == 100 and res.overruns == 2
    i = int(np.nonzero(rec["cycle"] == 10)[0][0])
    assert rec["overrun"][i] == 1 and rec["skipped"][i] == 2
    # the next cycle executed is 13: cycles 11, 12 were skipped, not run late in a burst
    assert rec["cycle"][i + 1] == 13
    assert rec["t_sched_ns"][i + 1] >= rec["t_end_ns"][i]
    assert rec["t_wake_ns"][i + 1] == rec["t_sched_ns"][i + 1]
    # 1 ns late is an overrun too: one period skipped
    j = int(np.nonzero(rec["cycle"] == 40)[0][0])
    assert rec["overrun"][j] == 1 and rec["skipped"][j] == 1 and rec["cycle"][j + 1] == 42
    assert rec["overrun"].sum() == 2 and rec["skipped"].sum() == 2 + 1


def test_exact_period_compute_is_not_an_overrun(tmp_path):
    rt, _ = sim_runtime(tmp_path, lambda s: SimWorker(compute_ns=lambda n: P), cycles=50)
    res = rt.run()
    _, rec = read_timing_log(str(tmp_path / "t.htl"))
    assert res.overruns == 0 and np.array_equal(rec["cycle"], np.arange(50))


def test_random_overruns_invariants(tmp_path):
    """Property: whatever the compute times, the loop stays on its grid, skips exactly
    the deadlines already missed, never starts a cycle before the previous ended, and
    logs every executed cycle."""
    rng = np.random.default_rng(7)
    durations = np.where(rng.random(5000) < 0.05, rng.integers(P, 4 * P, 5000), rng.integers(0, P, 5000))
    rt, _ = sim_runtime(tmp_path, lambda s: SimWorker(compute_ns=lambda n: durations[n % 5000]), cycles=5000)
    res = rt.run()
    header, rec = read_timing_log(str(tmp_path / "t.htl"))
    start = header["start_ns"]
    cyc = rec["cycle"].astype(np.int64)
    assert len(rec) == 5000 and np.array_equal(rec["seq"], np.arange(5000))
    assert np.array_equal(rec["t_sched_ns"], start + cyc * P)
    nxt = rec["t_sched_ns"][:-1] + P
    over = rec["t_end_ns"][:-1] > nxt
    assert np.array_equal(over, rec["overrun"][:-1].astype(bool))
    assert np.array_equal(np.diff(cyc) - 1, rec["skipped"][:-1].astype(np.int64))
    assert (rec["t_sched_ns"][1:] >= rec["t_end_ns"][:-1]).all()
    # skipping no more than needed: the next deadline is the first one not yet passed
    assert (rec["t_sched_ns"][1:][over] - rec["t_end_ns"][:-1][over] < P).all()
    assert res.overruns == int(rec["overrun"].sum()) > 0
    assert res.skipped_periods == int(rec["skipped"].astype(np.int64).sum())


def test_every_cycle_logged_with_counts_and_times(tmp_path):
    rt, _ = sim_runtime(tmp_path, lambda s: SimWorker(compute_ns=lambda n: 20_000), cycles=300)
    rt.run()
    _, rec = read_timing_log(str(tmp_path / "t.htl"))
    assert len(rec) == 300
    assert (rec["frames_sent"] == 2).all() and (rec["frames_received"] == 3).all()
    assert (rec["frames_rejected"] == 1).all()
    assert (rec["t_drained_ns"] == rec["t_wake_ns"]).all()
    assert (rec["t_done_ns"] - rec["t_drained_ns"] == 20_000).all()
    assert (rec["t_end_ns"] >= rec["t_done_ns"]).all()
    assert rec["flags"][0] & loop.FLAGS["first"]


def test_python_worker_gets_exact_schedule_time(tmp_path):
    seen = []

    class W:
        def io_and_step(self, sub, major, t):
            seen.append((sub, major, t))

    rt, _ = sim_runtime(tmp_path, lambda s: W(), cycles=25, schedule=Schedule(10_000_000, 5, 0))
    rt.run()
    assert seen[0] == (0, 0, 0.0) and seen[7] == (2, 1, pytest.approx(7 * 0.002))
    assert len(seen) == 25


def test_duration_stop_and_wake_latency(tmp_path):
    clock = loop.SimClock(start_ns=0, wake_latency_ns=3_000)
    rt = Runtime(Schedule(spin_ns=100_000), lambda s: loop.CycleWorker(), clock=clock,
                 timing_log=str(tmp_path / "t.htl"), duration_s=0.05)
    res = rt.run()
    _, rec = read_timing_log(str(tmp_path / "t.htl"))
    assert res.records == 50 and len(rec) == 50
    assert ((rec["t_wake_ns"] - rec["t_sched_ns"]) == 3_000).all()
    assert (rec["timer_wake_rel_ns"] == -100_000 + 3_000).all()


def test_worker_requested_stop(tmp_path):
    class W:
        safe = 0

        def io_and_step(self, sub, major, t):
            return StepResult(rc=1) if major == 2 else None

        def safe_stop(self):
            W.safe += 1

    from hdfra_rt.rt.loop import StepResult
    rt, _ = sim_runtime(tmp_path, lambda s: W(), cycles=1000)
    res = rt.run()
    assert res.stop_reason == "worker-stop" and res.records == 21 and W.safe == 1


def test_block_policy_small_ring_loses_nothing(tmp_path):
    rt, _ = sim_runtime(tmp_path, lambda s: loop.CycleWorker(), cycles=20_000, ring_capacity=64)
    res = rt.run()
    _, rec = read_timing_log(str(tmp_path / "t.htl"))
    assert res.records_lost == 0 and len(rec) == 20_000
    assert np.array_equal(rec["seq"], np.arange(20_000))


def test_drop_policy_never_waits_and_counts_lost():
    from hdfra_rt.rt.timing_log import TimingLogWriter

    clock = loop.SimClock()
    ring = loop.RecordRing(16)
    w = loop.CycleWorker()
    w.attach(clock, Schedule())
    L = loop.FixedStepLoop(clock, w, ring, P, 10, 0, max_records=100, block_when_full=False)
    assert L.run(clock.now_ns()) == "done"
    assert L.records == 100 and L.ring_full == 100 - 16
    writer = TimingLogWriter(ring, None, {}, keep=True)
    writer.drain()
    assert writer.lost == 100 - 16
    assert np.array_equal(writer.records()["seq"], np.arange(84, 100))


def test_loop_argument_checks():
    clock = loop.SimClock()
    with pytest.raises(ValueError):
        loop.FixedStepLoop(clock, loop.CycleWorker(), loop.RecordRing(4), 0)
    with pytest.raises(ValueError):
        loop.FixedStepLoop(clock, loop.CycleWorker(), loop.RecordRing(4), P, 1, P)


def test_schedule_validation():
    from hdfra_rt.errors import UserError

    assert Schedule().substep_ns == P
    with pytest.raises(UserError):
        Schedule(10_000_000, 3)  # not an integer number of ns
    with pytest.raises(UserError):
        Schedule(10_000_000, 10, 1_000_000)  # spin >= period


def test_real_clock_short_run_stays_on_grid(tmp_path):
    """Real CLOCK_MONOTONIC (no timing assertion beyond causality)."""
    rt = Runtime(Schedule(spin_ns=100_000), lambda s: loop.CycleWorker(),
                 timing_log=str(tmp_path / "t.htl"), max_cycles=200)
    res = rt.run()
    header, rec = read_timing_log(str(tmp_path / "t.htl"))
    assert len(rec) == 200 == res.records
    assert np.array_equal(rec["t_sched_ns"], header["start_ns"] + rec["cycle"].astype(np.int64) * P)
    assert (rec["t_wake_ns"] >= rec["t_sched_ns"]).all()
    assert (np.diff(rec["cycle"].astype(np.int64)) == 1 + rec["skipped"][:-1]).all()


def test_clock_wrappers():
    c = loop.MonotonicClock()
    t0 = c.now_ns()
    wake, timer = c.sleep_until(t0 + 2_000_000, 500_000)
    assert wake >= t0 + 2_000_000 and timer >= t0 + 1_500_000
    s = loop.SimClock(start_ns=10)
    s.advance(5)
    assert s.now_ns() == 15
    with pytest.raises(ValueError):
        s.advance(-1)
