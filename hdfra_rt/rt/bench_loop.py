"""Loop bench: a 1 ms loop for a fixed number of cycles on a python-can virtual bus,
wake latency / compute percentiles, and cyclictest (rt-tests) in the same command with
the same interval and priority when it is installed.

The default worker runs the full controller step (ControllerReplayWorker: SYNC, drain,
the compiled CC on a recorded measurement sequence, the setpoint frame through the
compiled codec); worker_factory(schedule, bus, plant_bus) -> worker replaces it, e.g.
default_worker_factory(busy_us) for the SyntheticWorker (SYNC + drain + ~busy_us of
compiled work + one setpoint frame + a 3-frame plant echo).
"""
from __future__ import annotations

import re
import shutil
import subprocess
from typing import Any, Callable

import numpy as np

from .report import analyze
from .rtsettings import RtSettings
from .runtime import Runtime
from .schedule import Schedule

BENCH_CHANNEL = "hdfra-bench-loop"


def _pick(s: dict) -> dict:
    return {k: s[k] for k in ("p50", "p99", "p999", "max")}


def parse_cyclictest_histogram(text: str) -> dict:
    """Parse `cyclictest -q -h N` output: per-us histogram -> p50/p99/p99.9/max (us).

    Bucket i holds latencies in [i, i+1) us; a percentile is reported as the lower edge
    of the bucket where the cumulative count crosses it (cyclictest's own resolution)."""
    buckets: dict[int, int] = {}
    overflow = 0
    max_lat = None
    min_lat = None
    avg_lat = None
    for line in text.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)\s*$", line)
        if m:
            buckets[int(m.group(1))] = buckets.get(int(m.group(1)), 0) + int(m.group(2))
            continue
        m = re.match(r"^# Histogram Overflows:\s+(\d+)", line)
        if m:
            overflow += int(m.group(1))
        m = re.match(r"^# Max Latencies:\s+(\d+)", line)
        if m:
            max_lat = int(m.group(1))
        m = re.match(r"^# Min Latencies:\s+(\d+)", line)
        if m:
            min_lat = int(m.group(1))
        m = re.match(r"^# Avg Latencies:\s+(\d+)", line)
        if m:
            avg_lat = int(m.group(1))
    if not buckets:
        raise ValueError("no histogram in cyclictest output")
    keys = sorted(buckets)
    counts = np.array([buckets[k] for k in keys], dtype=np.int64)
    total = int(counts.sum()) + overflow
    cum = np.cumsum(counts)

    def pct(q: float) -> float | None:
        need = q * total
        idx = np.nonzero(cum >= need)[0]
        if idx.size == 0:
            return None  # in the overflow: beyond the histogram range
        return float(keys[idx[0]])

    return {"samples": total, "overflows": overflow, "min": min_lat, "avg": avg_lat,
            "p50": pct(0.50), "p99": pct(0.99), "p999": pct(0.999),
            "max": float(max_lat) if max_lat is not None else None}


def run_cyclictest(cycles: int, interval_us: int, priority: int | None, cpu: int | None = None,
                   mlock: bool = True, hist_us: int = 2000) -> dict:
    exe = shutil.which("cyclictest")
    if exe is None:
        return {"available": False}
    cmd = [exe, "-q", "-t", "1", "-i", str(interval_us), "-l", str(cycles), "-h", str(hist_us)]
    if mlock:
        cmd.append("-m")
    if priority:
        cmd += ["-p", str(priority)]
    if cpu is not None:
        cmd += ["-a", str(cpu)]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True,
                             timeout=cycles * interval_us * 1e-6 * 3 + 30)
    except (OSError, subprocess.SubprocessError) as exc:
        return {"available": True, "error": f"{type(exc).__name__}: {exc}", "cmd": cmd}
    if res.returncode != 0:
        return {"available": True, "error": (res.stderr or res.stdout).strip()[-400:], "cmd": cmd}
    try:
        parsed = parse_cyclictest_histogram(res.stdout)
    except ValueError as exc:
        return {"available": True, "error": str(exc), "cmd": cmd}
    return {"available": True, "cmd": " ".join(cmd), **parsed}


def default_worker_factory(busy_us: float) -> Callable[[Schedule, Any, Any], Any]:
    def make(schedule: Schedule, bus: Any, plant_bus: Any) -> Any:
        from .bench_worker import SyntheticWorker

        return SyntheticWorker(bus, busy_us=busy_us, plant_bus=plant_bus, respond=3)

    return make


class ControllerReplayWorker:
    """The loop bench's worker with the full controller step: per substep SYNC out, the
    bus drained, the composite controller (compiled, the deployed CC) stepped on the next
    measurement of a recorded sequence (hdfra_rt.bench_core.synthetic_recording: the bus
    schedule's fresh masks), and its ValveSetpoints frame encoded by the compiled codec
    and sent; a plant-side echo of 3 frames per substep keeps the drain honest."""

    def __init__(self, bus, plant_bus, cycles: int):
        from ..bench_core import synthetic_recording
        from ..can.codec import CommandBuffer, ControllerCodec
        from ..config.controller import load_controller_config
        from ..core.controllers import make_controller

        import can

        self.can = can
        cfg = load_controller_config()
        self.rec = synthetic_recording(cfg, duration_s=min(cycles, 20_000) * cfg.substep_s + 0.02)
        self.n = self.rec["fresh"].size
        self.ctrl = make_controller("cc", cfg)
        self.ctrl.set_reference(self.rec["table"], cfg.substep_s)
        self.ctrl.activate(self.rec["meas0"])
        prof = cfg.bus.profile()
        self.codec = ControllerCodec(prof, bus=cfg.bus)
        self.cmd = CommandBuffer()
        self.bus, self.plant = bus, plant_bus
        self.out = np.zeros(3)
        self.sync_id = self.codec.sync_id
        # the frames the deployed node sends per substep: the profile's loop schedule
        sched = prof.schedule(cfg.major_period_s, cfg.substeps)
        tx = {self.codec.tx_frame(i)[0]: i for i in range(self.codec.n_tx)}
        self.hyper = sched.hyperperiod_substeps()
        self.tx_due = [[tx[n] for n in sched.due(k, trigger="loop") if n in tx] for k in range(self.hyper)]
        self.tx_ids = [self.codec.tx_frame(i)[1] for i in range(self.codec.n_tx)]
        # three pressure frames answer every SYNC (their length from the profile's DBC)
        self.echo = [can.Message(arbitration_id=r.frame_id, data=bytes(r.dlc), is_extended_id=False)
                     for r in (self.codec.info(prof.require("pressure.a", joint=j).message) for j in (1, 2, 3))]

    def io_and_step(self, substep_index, major_index, t_sched_s):
        import time

        from .loop import StepResult

        k = int(round(t_sched_s * 1000.0)) % self.n
        _status, sync = self.codec.encode_sync_py(k % 240 + 1)
        self.bus.send(self.can.Message(arbitration_id=self.sync_id, data=sync, is_extended_id=False))
        for m in self.echo:
            self.plant.send(m)
        got = 0
        while self.bus.recv(timeout=0) is not None:
            got += 1
        t_drained = time.monotonic_ns()
        r = self.rec
        self.ctrl.step_arrays(r["pos"][k], r["pa"][k], r["pb"][k], r["strain"][k], int(r["fresh"][k]), self.out)
        self.cmd.set(self.out)
        due = self.tx_due[k % self.hyper]
        for i in due:
            _status, data = self.codec.encode_frame_py(i, self.cmd)
            self.bus.send(self.can.Message(arbitration_id=self.tx_ids[i], data=data, is_extended_id=False))
        return StepResult(1 + len(due), got, 0, t_drained, time.monotonic_ns(), 0)


def controller_worker_factory(cycles: int) -> Callable[[Schedule, Any, Any], Any]:
    def make(schedule: Schedule, bus: Any, plant_bus: Any) -> Any:
        return ControllerReplayWorker(bus, plant_bus, cycles)

    return make


def run_loop_bench(cycles: int = 10_000, priority: int | None = 80, spin_us: float = 150.0,
                   cpu: int | None = None, period_us: int = 1000, substeps: int = 10,
                   busy_us: float = 8.0, worker_factory: Callable[..., Any] | None = None,
                   cyclictest: bool = True, timing_log: str | None = None, mlock: bool = True,
                   require_rt: bool = False, progress: bool = False,
                   warn: Callable[[str], None] | None = None) -> dict:
    """Run the loop bench; returns the `loop` section of `hdfra-rt bench`."""
    import can

    schedule = Schedule(major_period_ns=period_us * 1000 * substeps, substeps=substeps,
                        spin_ns=int(round(spin_us * 1000)))
    settings = RtSettings(priority=priority, cpu=cpu, mlock=mlock, require_rt=require_rt)
    factory = worker_factory or controller_worker_factory(cycles)
    bus = can.Bus(interface="virtual", channel=BENCH_CHANNEL, receive_own_messages=False)
    plant = can.Bus(interface="virtual", channel=BENCH_CHANNEL, receive_own_messages=False)
    try:
        rt = Runtime(schedule, lambda s: factory(s, bus, plant), settings=settings,
                     timing_log=timing_log, max_cycles=cycles, keep_records=True,
                     progress=progress, warn=warn,
                     extra_header={"bench": {"cycles": cycles, "busy_us": busy_us}})
        result = rt.run()
    finally:
        bus.shutdown()
        plant.shutdown()
    rec = result.records_array
    header = {"schedule": schedule.as_dict(), "start_ns": None, "footer": None}
    a = analyze(header, rec)
    out: dict[str, Any] = {
        "cycles": int(len(rec)),
        "period_us": period_us,
        "spin_us": spin_us,
        "busy_us": busy_us,
        "worker": "controller (CC replay)" if worker_factory is None else "custom",
        "priority": priority,
        "cpu": cpu,
        "rt_applied": {"sched_fifo": result.rt["sched_fifo_priority"], "affinity": result.rt["affinity"],
                       "mlockall": result.rt["mlockall"], "warnings": result.rt["warnings"]},
        "wake_latency_us": _pick(a["wake_latency_us"]),
        "timer_latency_us": _pick(a["timer_latency_us"]),
        "drain_us": _pick(a["drain_us"]),
        "compute_us": _pick(a["compute_us"]),
        "busy_cycle_us": _pick(a["busy_us"]),
        "period_jitter_us": _pick(a["period_jitter_us"]),
        "overruns": a["overruns"]["count"],
        "skipped_periods": a["overruns"]["skipped_periods"],
        "records_lost": result.records_lost,
        "frames": a["frames"],
        "compute_p999_fraction_of_period": round(a["compute_us"]["p999"] / period_us, 4),
        "timing_log": timing_log,
        "cyclictest_p99_us": None,
        "p99_ratio": None,
    }
    if cyclictest:
        ct = run_cyclictest(cycles, period_us, priority if result.rt["sched_fifo_priority"] else None,
                            cpu, mlock)
        out["cyclictest"] = ct
        if ct.get("p99") is not None:
            out["cyclictest_p99_us"] = ct["p99"]
            # cyclictest reports whole microseconds; a 0 bucket means "< 1 us"
            out["p99_ratio"] = round(out["wake_latency_us"]["p99"] / max(ct["p99"], 1.0), 5)
            out["timer_p99_ratio"] = round(out["timer_latency_us"]["p99"] / max(ct["p99"], 1.0), 5)
    else:
        out["cyclictest"] = {"available": None, "skipped": True}
    out["targets"] = {
        "p99_ratio_le_1": None if out["p99_ratio"] is None else out["p99_ratio"] <= 1.0,
        "compute_p999_le_10pct": out["compute_p999_fraction_of_period"] <= 0.10,
        "no_overruns": out["overruns"] == 0,
    }
    return out
