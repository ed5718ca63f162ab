"""Loop bench: a 1 ms loop for a fixed number of cycles, wake latency / drain / compute
percentiles, and cyclictest (rt-tests) in the same command with the same interval and
priority when it is installed; ``repeat`` runs and their median.

The worker runs the full controller step through the frame I/O interface
(hdfra_rt/can/frameio.pyx): ``FrameReplayWorker`` (workers.pyx): SYNC out, drain,
the compiled CC on a recorded measurement sequence, the setpoint frame through the
compiled codec, and a stand-in plant endpoint on the same bus answering each SYNC with 3
frames. The bus (``bus``):

* ``unixcan`` (default): a private unixcan pair (hdfra_rt/can/interfaces/unixcan.py), the
  local transport between processes of a host without kernel CAN;
* ``socketcan:IFACE``: two sockets on a kernel interface (vcan0 in ``python -m hil.vm``);
* ``virtual[:CHANNEL]``: python-can's in-process bus (python-can path only: no socket).

``path``: ``raw`` (struct can_frame on the socket's fd, no GIL) or ``python-can`` (the same
worker, the controller's endpoint through python-can, the GIL taken inside each I/O
call). ``compare_python_path`` runs both in each repeat: ``python_path_p999_ratio`` =
python-can compute p99.9 / raw compute p99.9 (medians over the repeats), with the drain
and cycle-busy ratios beside it; and, for the figure of the path as it is today,
``python_worker``: ControllerReplayWorker (python-can messages and Python glue under the
GIL, ``worker="python-replay"`` on its own) on the same bus, with its ratios.
``worker="node"``: the deployed ControllerNode itself on its FrameIO (hdfra_rt/bench/node.py:
the packaged CC, the profile's whole SYNC schedule answered by stand-in devices, in Python
inside the worker's call: the node's Python path, an upper bound on `hdfra-rt run`'s
compiled one); ``loop.node`` says what it saw.
``worker_factory(schedule, bus, plant_bus)`` plugs any worker on a virtual bus.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from typing import Any, Callable

import numpy as np

from ..rt.report import analyze
from ..rt.rtsettings import RtSettings
from ..rt.runtime import Runtime
from ..rt.schedule import Schedule

BENCH_CHANNEL = "hdfra-bench-loop"
#: frame-replay: the compiled replay worker; python-replay: the Python one; node: the deployed ControllerNode
LOOP_WORKERS = ("frame-replay", "python-replay", "node")
#: issue 15's targets, judged on the median of the repeats
TARGET_COMPUTE_P999_US = 100.0
TARGET_OVERRUNS_PER_10K = 1.0
TARGET_P99_RATIO = 1.0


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
        from .workers import SyntheticWorker

        return SyntheticWorker(bus, busy_us=busy_us, plant_bus=plant_bus, respond=3)

    return make


class ControllerReplayWorker:
    """The loop bench's worker with the full controller step: per substep SYNC out, the
    bus drained, the composite controller (compiled, the deployed CC) stepped on the next
    measurement of a recorded sequence (hdfra_rt.bench.core.synthetic_recording: the bus
    schedule's fresh masks), and its ValveSetpoints frame encoded by the compiled codec
    and sent; a plant-side echo of 3 frames per substep keeps the drain honest."""

    def __init__(self, bus, plant_bus, cycles: int):
        from .core import synthetic_recording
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

        from ..rt.loop import StepResult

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
        frames = [self.codec.encode_frame_py(i, self.cmd)[1] for i in due]
        t_done = time.monotonic_ns()
        for i, data in zip(due, frames):
            self.bus.send(self.can.Message(arbitration_id=self.tx_ids[i], data=data, is_extended_id=False))
        # the stand-in plant reads what it was sent (a socket's queue is bounded)
        while self.plant.recv(timeout=0) is not None:
            pass
        return StepResult(1 + len(due), got, 0, t_drained, t_done, 0)


def controller_worker_factory(cycles: int) -> Callable[[Schedule, Any, Any], Any]:
    def make(schedule: Schedule, bus: Any, plant_bus: Any) -> Any:
        return ControllerReplayWorker(bus, plant_bus, cycles)

    return make


def _bench_frames():
    """(codec, echo frames, due Command frames) of the configured bus profile: the
    ControllerCodec, and workers.bench_frames' (id, dlc) echo list and per-substep
    Command-frame indices."""
    from ..can.codec import ControllerCodec
    from ..config.controller import load_controller_config
    from .workers import bench_frames

    cfg = load_controller_config()
    prof = cfg.bus.profile()
    codec = ControllerCodec(prof, bus=cfg.bus)
    echo, due = bench_frames(prof, codec, cfg.major_period_s, cfg.substeps)
    return codec, echo, due


def replay_tx_frames(cycles: int) -> tuple[int, int]:
    """The fewest and the most frames the replay worker sends in ``cycles`` substeps and
    its safe stop: a SYNC and the Command frames of the configured profile's loop schedule
    per substep, then one per Command frame. A range, not a number: after an overrun the
    loop skips periods, and the skipped substeps' frames (more or fewer than the average)
    are not sent."""
    codec, _echo, due = _bench_frames()
    per = [1 + len(d) for d in due]
    return cycles * min(per) + codec.n_tx, cycles * max(per) + codec.n_tx


def _node_rx_ids() -> tuple[int, ...]:
    """What the deployed node receives (its codec's ids): kernel filters on socketcan."""
    return tuple(_bench_frames()[0].rx_ids)


def _bench_ids() -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(ids the controller's endpoint receives, ids the stand-in plant receives): the
    configured bus profile's pressure frames, and its SYNC and Command frames."""
    codec, echo, _due = _bench_frames()
    tx_ids = tuple(codec.tx_frame(i)[1] for i in range(codec.n_tx))
    return tuple(fid for fid, _dlc in echo), (codec.sync_id, *tx_ids)


class _BenchBus:
    """The two endpoints of one bench run (controller, stand-in plant) and their FrameIOs."""

    def __init__(self, bus: str, path: str, ctrl_ids: tuple[int, ...] | None = None):
        import can

        kind = bus.split(":", 1)[0]
        if kind not in ("unixcan", "socketcan", "virtual"):
            raise ValueError(f"bench bus {bus!r}: expected unixcan, socketcan:IFACE or virtual[:CHANNEL]")
        if path == "raw" and kind == "virtual":
            raise ValueError("the raw path needs a socket: --bus unixcan or socketcan:IFACE")
        self.spec = bus
        self.kind = kind
        self.path = path
        self.dir = None
        bench_ctrl_ids, plant_ids = _bench_ids()
        ctrl_ids = bench_ctrl_ids if ctrl_ids is None else ctrl_ids
        if kind == "unixcan":
            from ..can.interfaces.unixcan import make_bus_dir, open_pair

            self.dir = make_bus_dir("hdfra-bench-")
            self.ctrl, self.plant = open_pair(self.dir, ("controller", "plant"))
        elif kind == "socketcan":
            from ..can.bus import open_bus

            self.ctrl = open_bus(bus, rx_ids=ctrl_ids).bus     # kernel filters on each socket
            self.plant = open_bus(bus, rx_ids=plant_ids).bus
        else:
            channel = bus.split(":", 1)[1] if ":" in bus else BENCH_CHANNEL
            self.ctrl = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
            self.plant = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.ctrl_ids, self.plant_ids = ctrl_ids, plant_ids
        self.ctrl_io = self.plant_io = None

    def frame_ios(self):
        from ..can.frameio import PythonCanFrameIO, RawFrameIO, open_frame_io

        ctrl_cls = RawFrameIO if self.path == "raw" else PythonCanFrameIO
        self.ctrl_io = ctrl_cls(self.ctrl, rx_ids=self.ctrl_ids)
        # the stand-in plant is scaffolding: the fastest path the bus offers, in both variants
        self.plant_io = open_frame_io(self.plant, rx_ids=self.plant_ids)
        return self.ctrl_io, self.plant_io

    def close(self) -> None:
        for b in (self.ctrl, self.plant):
            try:
                b.shutdown()
            except Exception:  # noqa: BLE001 - cleanup
                pass
        if self.dir:
            shutil.rmtree(self.dir, ignore_errors=True)


def _one_run(schedule, settings, cycles, make_worker, timing_log, progress, warn, extra):
    rt = Runtime(schedule, make_worker, settings=settings, timing_log=timing_log, max_cycles=cycles,
                 keep_records=True, progress=progress, warn=warn, extra_header={"bench": extra})
    result = rt.run()
    rec = result.records_array
    header = {"schedule": schedule.as_dict(), "start_ns": None, "footer": None}
    return result, analyze(header, rec), rt.worker


def _figures(result, a, period_us, spin_us, busy_us, priority, cpu, worker_name, bus, path, timing_log,
             frame_io=None) -> dict:
    out: dict[str, Any] = {
        "cycles": int(a["records"]),
        "period_us": period_us,
        "spin_us": spin_us,
        "busy_us": busy_us,
        "worker": worker_name,
        "bus": bus,
        "path": path,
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
        "overruns_per_10k": round(1e4 * a["overruns"]["count"] / max(1, a["records"]), 3),
        "skipped_periods": a["overruns"]["skipped_periods"],
        "records_lost": result.records_lost,
        "frames": a["frames"],
        "compute_p999_fraction_of_period": round(a["compute_us"]["p999"] / period_us, 4),
        "timing_log": timing_log,
        "cyclictest_p99_us": None,
        "p99_ratio": None,
    }
    if frame_io is not None:
        out["frame_io"] = frame_io.counters()
    return out


def _with_cyclictest(out: dict, ct: dict | None) -> None:
    if ct is None:
        out["cyclictest"] = {"available": None, "skipped": True}
    else:
        out["cyclictest"] = ct
        if ct.get("p99") is not None:
            out["cyclictest_p99_us"] = ct["p99"]
            # cyclictest reports whole microseconds; a 0 bucket means "< 1 us"
            out["p99_ratio"] = round(out["wake_latency_us"]["p99"] / max(ct["p99"], 1.0), 5)
            out["timer_p99_ratio"] = round(out["timer_latency_us"]["p99"] / max(ct["p99"], 1.0), 5)
    out["targets"] = {
        "p99_ratio_le_1": None if out["p99_ratio"] is None else out["p99_ratio"] <= 1.0,
        "compute_p999_le_10pct": out["compute_p999_fraction_of_period"] <= 0.10,
        "no_overruns": out["overruns"] == 0,
    }


def _median(values):
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def summarize_runs(runs: list[dict]) -> dict:
    """Per-figure medians over the repeats (each figure on its own)."""
    return {
        "runs": len(runs),
        "compute_p999_us": _median([r["compute_us"]["p999"] for r in runs]),
        "compute_p99_us": _median([r["compute_us"]["p99"] for r in runs]),
        "drain_p999_us": _median([r["drain_us"]["p999"] for r in runs]),
        "busy_p999_us": _median([r["busy_cycle_us"]["p999"] for r in runs]),
        "wake_p99_us": _median([r["wake_latency_us"]["p99"] for r in runs]),
        "cyclictest_p99_us": _median([r["cyclictest_p99_us"] for r in runs]),
        "p99_ratio": _median([r["p99_ratio"] for r in runs]),
        "overruns": _median([r["overruns"] for r in runs]),
        "overruns_per_10k": _median([r["overruns_per_10k"] for r in runs]),
    }


def _median_targets(m: dict) -> dict:
    return {
        "compute_p999_le_100us": None if m["compute_p999_us"] is None
        else m["compute_p999_us"] <= TARGET_COMPUTE_P999_US,
        "overruns_le_1_per_10k": m["overruns_per_10k"] <= TARGET_OVERRUNS_PER_10K,
        "p99_ratio_le_1": None if m["p99_ratio"] is None else m["p99_ratio"] <= TARGET_P99_RATIO,
    }


def _ratio(a, b):
    return round(a / b, 3) if a is not None and b else None


def _log_path(timing_log: str | None, repeat: int, i: int, tag: str) -> str | None:
    if not timing_log:
        return None
    if repeat == 1 and not tag:
        return timing_log
    root, ext = os.path.splitext(timing_log)
    return f"{root}-run{i + 1}{tag}{ext or '.htl'}"


def run_loop_bench(cycles: int = 10_000, priority: int | None = 80, spin_us: float = 150.0,
                   cpu: int | None = None, period_us: int = 1000, substeps: int = 10,
                   busy_us: float = 8.0, worker_factory: Callable[..., Any] | None = None,
                   cyclictest: bool = True, timing_log: str | None = None, mlock: bool = True,
                   require_rt: bool = False, progress: bool = False,
                   warn: Callable[[str], None] | None = None, bus: str = "unixcan",
                   path: str | None = None, repeat: int = 1, compare_python_path: bool = False,
                   worker: str = "frame-replay", log: Callable[[str], None] | None = None) -> dict:
    """Run the loop bench; returns the `loop` section of `hdfra-rt bench`.

    The top-level keys are those of one run (the run with the median compute p99.9);
    ``runs`` holds every run, ``median`` the per-figure medians, ``targets_median``
    issue 15's targets on them; with ``compare_python_path`` also ``python_path``
    (its runs and medians) and the ratios."""
    import can

    if repeat < 1:
        raise ValueError("repeat must be >= 1")
    if worker not in LOOP_WORKERS:
        raise ValueError(f"worker {worker!r}: expected one of {', '.join(LOOP_WORKERS)}")
    say = log or (lambda text: None)
    schedule = Schedule(major_period_ns=period_us * 1000 * substeps, substeps=substeps,
                        spin_ns=int(round(spin_us * 1000)))
    settings = RtSettings(priority=priority, cpu=cpu, mlock=mlock, require_rt=require_rt)
    if path is None:
        path = "python-can" if bus.split(":", 1)[0] == "virtual" or worker == "python-replay" else "raw"
    if compare_python_path and (path == "python-can" or worker == "python-replay"):
        raise ValueError("--compare-python-path compares against the raw path of the frame-replay or node "
                         "worker: it needs a socket bus (unixcan or socketcan:IFACE)")
    # (key, path, worker): the run itself; with the comparison the same worker over
    # python-can, and today's Python worker on the same bus for the figure of the path as it is
    variants = [("main", path, worker)]
    if compare_python_path:
        variants += [("python_path", "python-can", worker), ("python_worker", "python-can", "python-replay")]
    runs: dict[str, list[dict]] = {key: [] for key, _p, _w in variants}
    node_seen: list[dict] = []
    for i in range(repeat):
        ct = None
        for key, p, w in variants:
            log_path = _log_path(timing_log, repeat, i, "" if key == "main" else "-" + key.replace("_", "-"))
            say(f"loop run {i + 1}/{repeat}: {cycles} cycles, {w} over {bus} ({p} path)")
            if worker_factory is not None:
                b = can.Bus(interface="virtual", channel=BENCH_CHANNEL, receive_own_messages=False)
                pb = can.Bus(interface="virtual", channel=BENCH_CHANNEL, receive_own_messages=False)
                try:
                    result, a, _w = _one_run(schedule, settings, cycles, lambda s: worker_factory(s, b, pb),
                                             log_path, progress, warn, {"cycles": cycles, "busy_us": busy_us})
                finally:
                    b.shutdown()
                    pb.shutdown()
                runs[key].append(_figures(result, a, period_us, spin_us, busy_us, priority, cpu, "custom",
                                          "virtual", "python-can", log_path))
            else:
                bb = _BenchBus(bus, p, _node_rx_ids() if w == "node" else None)
                try:
                    if w == "node":
                        from ..can.frameio import open_frame_io
                        from .node import DeployedNodeWorker

                        plant_io = open_frame_io(bb.plant, rx_ids=bb.plant_ids)
                        nw = DeployedNodeWorker(bb.ctrl, plant_io, cycles, path=p, spec=bus)
                        ctrl_io = nw.frame_io
                        make = lambda s: nw  # noqa: E731
                        name = "controller (the deployed ControllerNode, frame I/O)"
                    elif w == "frame-replay":
                        from .workers import FrameReplayWorker

                        ctrl_io, plant_io = bb.frame_ios()
                        make = lambda s: FrameReplayWorker(ctrl_io, plant_io, cycles)  # noqa: E731
                        name = "controller (CC replay, frame I/O)"
                    else:
                        ctrl_io = None
                        make = lambda s: ControllerReplayWorker(bb.ctrl, bb.plant, cycles)  # noqa: E731
                        name = "controller (CC replay, Python worker)"
                    result, a, _w = _one_run(schedule, settings, cycles, make, log_path, progress, warn,
                                             {"cycles": cycles, "bus": bus, "path": p, "worker": w})
                    runs[key].append(_figures(result, a, period_us, spin_us, busy_us, priority, cpu, name, bus, p,
                                              log_path, ctrl_io))
                    if w == "node":
                        runs[key][-1]["node"] = nw.figures()
                finally:
                    bb.close()
            if cyclictest and ct is None:
                say(f"cyclictest {i + 1}/{repeat}: {cycles} cycles of {period_us} us")
                ct = run_cyclictest(cycles, period_us,
                                    priority if result.rt["sched_fifo_priority"] else None, cpu, mlock)
            _with_cyclictest(runs[key][-1], ct)
    main = runs["main"]
    order = sorted(range(len(main)), key=lambda k: main[k]["compute_us"]["p999"])
    out = dict(main[order[len(order) // 2]])
    out["repeat"] = repeat
    out["median_run"] = order[len(order) // 2]
    out["runs"] = main
    out["median"] = summarize_runs(main)
    out["targets_median"] = _median_targets(out["median"])
    if compare_python_path:
        m = out["median"]
        for key in ("python_path", "python_worker"):
            vr = runs[key]
            vm = summarize_runs(vr)
            out[key] = {"runs": vr, "median": vm, "targets_median": _median_targets(vm)}
            out[f"{key}_p999_ratio"] = _ratio(vm["compute_p999_us"], m["compute_p999_us"])
            out[f"{key}_drain_p999_ratio"] = _ratio(vm["drain_p999_us"], m["drain_p999_us"])
            out[f"{key}_busy_p999_ratio"] = _ratio(vm["busy_p999_us"], m["busy_p999_us"])
        out["python_path_p999_ratio_by_run"] = [
            _ratio(q["compute_us"]["p999"], r["compute_us"]["p999"]) for q, r in zip(runs["python_path"], main)]
    return out
