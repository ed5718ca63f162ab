"""The runtime: owns the loop, the clock, the RT settings, the timing log, the signal
handling and the safe shutdown (libfranka's "the library owns the loop").

    rt = Runtime(Schedule(), worker_factory, settings=RtSettings(priority=80),
                 timing_log="/var/log/hdfra/run.htl", duration_s=10)
    result = rt.run()

Order of a run: validate + apply RT settings (require_rt: fail here, before the bus is
touched) -> build the worker (factory(schedule)) -> worker.attach(clock, schedule)
(preallocation) -> start the log writer and progress threads (SCHED_OTHER, off the
loop CPU) -> C handlers for SIGINT/SIGTERM, gc frozen + disabled, short GIL switch
interval -> the loop (GIL released) -> whatever ended it (duration, signal, worker
stop, exception): worker.safe_stop(), then the log is drained, footer written, fsynced
and closed; an exception from the worker is re-raised after all of that.
"""
from __future__ import annotations

import os
import platform
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, TextIO

import numpy as np

from . import loop as _loop
from .rtsettings import GcFrozen, RtApplied, RtSettings, SwitchInterval, apply_rt_settings, host_info
from .schedule import Schedule
from .timing_log import TimingLogWriter, _demote_current_thread

WorkerFactory = Callable[[Schedule], Any]


class WorkerError(RuntimeError):
    """A compiled worker returned an error code (< 0) without a Python exception."""


def versions() -> dict:
    out = {"python": platform.python_version()}
    try:
        import Cython

        out["cython"] = Cython.__version__
    except ImportError:
        out["cython"] = None
    out["numpy"] = np.__version__
    try:
        import can

        out["python_can"] = can.__version__
    except ImportError:
        out["python_can"] = None
    try:
        from .. import __version__ as v

        out["hdfra"] = v
    except ImportError:
        out["hdfra"] = None
    return out


def git_describe() -> str | None:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        res = subprocess.run(["git", "-C", here, "describe", "--always", "--dirty", "--tags"],
                             capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() or None if res.returncode == 0 else None


@dataclass
class RunResult:
    stop_reason: str
    signal: str | None
    records: int
    overruns: int
    skipped_periods: int
    records_lost: int
    duration_s: float
    timing_log: str | None
    rt: dict
    safe_stop_error: str | None = None
    error: BaseException | None = None
    records_array: np.ndarray | None = field(default=None, repr=False)

    @property
    def exit_code(self) -> int:
        if self.error is not None:
            return 1
        if self.signal:
            return 128 + int(getattr(signal, self.signal, 0))
        return 0


class ProgressThread(threading.Thread):
    """Low-priority progress line on stderr at ~2 Hz; reads loop counters only."""

    def __init__(self, loop: Any, worker: Any, schedule: Schedule, stream: TextIO,
                 interval_s: float = 0.5, tty: bool | None = None, avoid_cpu: int | None = None,
                 line_interval_s: float = 10.0):
        super().__init__(name="hdfra-progress", daemon=True)
        self.loop = loop
        self.worker = worker
        self.schedule = schedule
        self.stream = stream
        self.interval_s = interval_s
        self.tty = stream.isatty() if tty is None else tty
        self.avoid_cpu = avoid_cpu
        self.line_interval_s = line_interval_s
        self._halt = threading.Event()
        self._t0 = time.monotonic()
        self.lines = 0

    def line(self) -> str:
        L = self.loop
        wake, busy = L.take_window()
        t = L.cycle * self.schedule.substep_ns * 1e-9
        parts = [f"t {t:8.1f} s", f"cycles {L.records}", f"overruns {L.overruns}"]
        if L.skipped_periods:
            parts[-1] += f" (skipped {L.skipped_periods})"
        parts.append(f"wake max {wake / 1e3:.1f} us")
        parts.append(f"busy max {busy / 1e3:.1f} us")
        try:
            fields = self.worker.progress_fields() or {}
        except Exception as exc:  # noqa: BLE001 - display only
            fields = {"worker": f"? ({type(exc).__name__})"}
        if fields:
            parts.append(" ".join(f"{k} {v}" for k, v in fields.items()))
        return " | ".join(parts)

    def run(self) -> None:
        _demote_current_thread(self.avoid_cpu)
        last_line = 0.0
        while not self._halt.wait(self.interval_s):
            if not self.loop.running:
                continue
            now = time.monotonic()
            if self.tty:
                self.stream.write("\r\x1b[K" + self.line())
                self.stream.flush()
            elif now - last_line >= self.line_interval_s:
                last_line = now
                self.stream.write(self.line() + "\n")
                self.stream.flush()
            self.lines += 1

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=2)
        if self.tty and self.lines:
            self.stream.write("\n")
            self.stream.flush()


def _as_cycle_worker(obj):
    """The loop's worker for ``obj``: a compiled CycleWorker as it is; an object that can
    make one (``cycle_worker()``: the ControllerNode, whose real-time substep then runs
    without the GIL); any other object with io_and_step() through PyWorkerAdapter."""
    if isinstance(obj, _loop.CycleWorker):
        return obj
    make = getattr(obj, "cycle_worker", None)
    if callable(make):
        worker = make()
        if not isinstance(worker, _loop.CycleWorker):
            raise TypeError(f"{type(obj).__name__}.cycle_worker() returned {type(worker).__name__}, "
                            "not a CycleWorker")
        return worker
    return _loop.PyWorkerAdapter(obj)


class Runtime:
    """See the module docstring. clock=None: CLOCK_MONOTONIC. ring_policy: 'drop'
    (real time: never wait for the writer; lost records are counted) or 'block'
    (simulated/lockstep: wait for ring space); default by clock type."""

    def __init__(self, schedule: Schedule, worker_factory: WorkerFactory, *,
                 settings: RtSettings | None = None, clock: Any = None,
                 timing_log: str | None = None, duration_s: float | None = None,
                 max_cycles: int | None = None, progress: TextIO | bool | None = None,
                 ring_capacity: int = 1 << 16, ring_policy: str | None = None,
                 flush_interval_s: float = 0.1, keep_records: bool = False,
                 start_delay_s: float = 0.01, extra_header: dict | None = None,
                 warn: Callable[[str], None] | None = None, install_signals: bool = True):
        self.schedule = schedule
        self.worker_factory = worker_factory
        self.settings = settings or RtSettings()
        self.clock = clock if clock is not None else _loop.MonotonicClock()
        self.timing_log = timing_log
        self.duration_s = duration_s
        self.max_cycles = max_cycles
        self.progress = progress
        self.ring_capacity = ring_capacity
        if ring_policy is None:
            ring_policy = "block" if isinstance(self.clock, _loop.SimClock) else "drop"
        if ring_policy not in ("drop", "block"):
            raise ValueError("ring_policy must be 'drop' or 'block'")
        self.ring_policy = ring_policy
        self.flush_interval_s = flush_interval_s
        self.keep_records = keep_records
        self.start_delay_s = start_delay_s
        self.extra_header = extra_header or {}
        self.warn = warn
        self.install_signals = install_signals
        self.loop: Any = None
        self.worker: Any = None
        self._stop_requested = False

    def request_stop(self) -> None:
        """Stop the loop before its next cycle (any thread; before run() too: then the
        loop stops at once). The run ends with stop_reason "request"."""
        self._stop_requested = True
        if self.loop is not None:
            self.loop.request_stop()

    def header(self, applied: RtApplied, start_ns: int) -> dict:
        return {
            "format": "hdfra-timing-log",
            "created_unix_s": time.time(),
            "clock": getattr(self.clock, "name", type(self.clock).__name__),
            "start_ns": start_ns,
            "schedule": self.schedule.as_dict(),
            "settings": applied.as_dict(),
            "ring": {"capacity": self.ring_capacity, "policy": self.ring_policy,
                     "flush_interval_s": self.flush_interval_s},
            "limits": {"duration_s": self.duration_s, "max_cycles": self.max_cycles},
            "worker": type(self.worker).__module__ + "." + type(self.worker).__qualname__
            if self.worker is not None else None,
            "host": host_info(),
            "versions": versions(),
            "git": git_describe(),
            "argv": sys.argv,
            **self.extra_header,
        }

    def _progress_stream(self) -> TextIO | None:
        if self.progress is None or self.progress is False:
            return None
        if self.progress is True:
            return sys.stderr
        return self.progress

    def run(self) -> RunResult:
        kwargs = {"warn": self.warn} if self.warn else {}
        applied = apply_rt_settings(self.settings, **kwargs)
        rt_dict = applied.as_dict()
        writer: TimingLogWriter | None = None
        progress: ProgressThread | None = None
        worker = None
        reason = "none"
        sig_name = None
        error: BaseException | None = None
        safe_stop_error = None
        signals_held = False
        late_signal = 0
        t_wall0 = time.monotonic()
        try:
            ring = _loop.RecordRing(self.ring_capacity)
            obj = self.worker_factory(self.schedule)
            worker = _as_cycle_worker(obj)
            self.worker = worker
            worker.attach(self.clock, self.schedule)
            duration_ns = int(round(self.duration_s * 1e9)) if self.duration_s else 0
            self.loop = _loop.FixedStepLoop(
                self.clock, worker, ring, self.schedule.substep_ns, self.schedule.substeps,
                self.schedule.spin_ns, int(self.max_cycles or 0), duration_ns,
                self.ring_policy == "block")
            if self._stop_requested:
                self.loop.request_stop()
            header = self.header(applied, 0)     # the slow parts (git, host) before the clock starts
            stream = self._progress_stream()
            # signals are the main thread's (Python's rule): a Runtime in another thread
            # leaves its process's handlers, and their flag, alone
            if self.install_signals and threading.current_thread() is threading.main_thread():
                _loop.install_signal_handlers()
                signals_held = True
            try:
                with GcFrozen(self.settings.gc_freeze), SwitchInterval(self.settings.switch_interval_s):
                    # the first deadline is taken after everything slow (the header,
                    # gc.freeze): taken before, the first cycle began 10-50 ms late on a
                    # loaded machine and counted as an overrun in every run (measured)
                    start_ns = self.clock.now_ns() + int(self.start_delay_s * 1e9)
                    header["start_ns"] = start_ns
                    writer = TimingLogWriter(ring, self.timing_log, header,
                                             keep=self.keep_records, flush_interval_s=self.flush_interval_s,
                                             avoid_cpu=self.settings.cpu)
                    writer.start()
                    if stream is not None:
                        progress = ProgressThread(self.loop, worker, self.schedule, stream,
                                                  avoid_cpu=self.settings.cpu)
                        progress.start()
                    reason = self.loop.run(start_ns)
            finally:
                # the signal that stopped the loop; the C handlers stay until the safe stop
                # and the log are done, so a second Ctrl-C cannot cut the safe state short
                if signals_held:
                    signo = _loop.pending_stop_signal()
                    _loop.clear_stop_signal()
                    if signo:
                        sig_name = signal.Signals(signo).name
            if reason == "worker-error":
                error = getattr(worker, "error", None) or WorkerError(
                    f"worker {type(worker).__name__} returned an error code"
                    + (f": {worker.last_error!r}" if getattr(worker, "last_error", None) else ""))
        except BaseException as exc:  # noqa: BLE001 - cleanup first, re-raise below
            error = exc
            reason = "exception"
        finally:
            if worker is not None:  # even if attach() failed half-way: the safe state is never wrong
                try:
                    worker.safe_stop()
                except BaseException as exc:  # noqa: BLE001
                    safe_stop_error = f"{type(exc).__name__}: {exc}"
            if progress is not None:
                try:
                    progress.stop()
                except Exception:  # noqa: BLE001 - never let the display lose the log
                    pass
            L = self.loop
            footer = {
                "complete": True,
                "stop_reason": reason,
                "signal": sig_name,
                "records": int(L.records) if L is not None else 0,
                "overruns": int(L.overruns) if L is not None else 0,
                "skipped_periods": int(L.skipped_periods) if L is not None else 0,
                "ring_full_events": int(L.ring_full) if L is not None else 0,
                "end_ns": self.clock.now_ns(),
                "safe_stop": safe_stop_error or ("ok" if worker is not None else "not reached"),
                "error": f"{type(error).__name__}: {error}" if error is not None else None,
            }
            if hasattr(worker, "nogil_substeps"):
                # a node's worker: the substeps that ran in C without the GIL, and the others
                footer["worker_substeps"] = {"nogil": int(worker.nogil_substeps),
                                             "python": int(worker.python_substeps)}
            try:
                if writer is not None:
                    writer.close(footer)
            finally:
                try:
                    applied.restore()
                finally:
                    if signals_held:
                        late_signal = _loop.pending_stop_signal()
                        _loop.clear_stop_signal()
                        _loop.restore_signal_handlers()
        L = self.loop
        result = RunResult(
            stop_reason=reason, signal=sig_name,
            records=int(L.records) if L is not None else 0,
            overruns=int(L.overruns) if L is not None else 0,
            skipped_periods=int(L.skipped_periods) if L is not None else 0,
            records_lost=writer.lost if writer is not None else 0,
            duration_s=time.monotonic() - t_wall0,
            timing_log=self.timing_log, rt=rt_dict,
            safe_stop_error=safe_stop_error, error=error,
            records_array=writer.records() if (writer is not None and self.keep_records) else None,
        )
        if late_signal and reason != "signal":
            # a signal held during the safe stop of a run that ended otherwise: delivered
            # now to Python's own handler (Ctrl-C -> KeyboardInterrupt), the log closed
            signal.raise_signal(late_signal)
        if error is not None:
            try:
                error.run_result = result  # type: ignore[attr-defined]
            except (AttributeError, TypeError):
                pass
            raise error
        if writer is not None and writer.error is not None:
            raise writer.error
        return result
