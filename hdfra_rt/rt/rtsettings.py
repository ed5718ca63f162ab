"""Real-time settings of the loop thread: SCHED_FIFO, CPU affinity, mlockall, timer
slack, GC freezing.

Like libfranka's RealtimeConfig: by default a setting that is not permitted is a
clear warning and the run goes on (development machines); with require_rt
(--require-rt, the deployed unit) it is a UserError and the process exits before the
bus is touched.

Everything here acts on the *calling thread* (Linux: pid 0 = this thread) except
mlockall (process-wide). Helper threads demote themselves to SCHED_OTHER and move off
the loop's CPU (hdfra_rt.rt.timing_log._demote_current_thread).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys
from dataclasses import asdict, dataclass, field
from typing import Callable

from ..errors import UserError

MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29

_libc = None


def _get_libc():
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    return _libc


def _mlockall(flags: int) -> int:
    """mlockall(2); returns 0 or the errno (monkeypatched by tests)."""
    libc = _get_libc()
    if libc.mlockall(ctypes.c_int(flags)) != 0:
        return ctypes.get_errno() or 1
    return 0


def _munlockall() -> int:
    libc = _get_libc()
    return 0 if libc.munlockall() == 0 else (ctypes.get_errno() or 1)


def _set_timer_slack(ns: int) -> int:
    libc = _get_libc()
    if libc.prctl(ctypes.c_int(PR_SET_TIMERSLACK), ctypes.c_ulong(ns), 0, 0, 0) != 0:
        return ctypes.get_errno() or 1
    return 0


def _stderr_warn(msg: str) -> None:
    print(f"warning: {msg}", file=sys.stderr, flush=True)


@dataclass
class RtSettings:
    """What the user asked for. None / False = leave as is."""

    priority: int | None = None        # SCHED_FIFO priority 1..99
    cpu: int | None = None             # pin the loop thread to this CPU
    mlock: bool = False                # mlockall(MCL_CURRENT | MCL_FUTURE)
    require_rt: bool = False           # not permitted -> error instead of warning
    gc_freeze: bool = True             # gc.freeze() + gc.disable() inside the loop
    timer_slack_ns: int | None = 1     # prctl(PR_SET_TIMERSLACK) of the loop thread
    switch_interval_s: float | None = 2e-4  # sys.setswitchinterval inside the loop

    def validate(self) -> None:
        if self.priority is not None and not 1 <= self.priority <= 99:
            raise UserError(f"--rt-priority must be in 1..99 (got {self.priority})")
        if self.cpu is not None:
            n = os.cpu_count() or 1
            if not 0 <= self.cpu < n:
                raise UserError(f"--cpu must be in 0..{n - 1} on this host (got {self.cpu})")

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class RtApplied:
    """What was actually applied; restore() puts the thread back."""

    requested: RtSettings
    sched_fifo: int | None = None
    affinity: list[int] | None = None
    mlocked: bool = False
    timer_slack_ns: int | None = None
    warnings: list[str] = field(default_factory=list)
    _old_policy: int | None = None
    _old_param: object = None
    _old_affinity: set | None = None
    _old_slack: int | None = None

    def as_dict(self) -> dict:
        return {
            "requested": self.requested.as_dict(),
            "sched_fifo_priority": self.sched_fifo,
            "affinity": self.affinity,
            "mlockall": self.mlocked,
            "timer_slack_ns": self.timer_slack_ns,
            "warnings": list(self.warnings),
        }

    def restore(self) -> None:
        if self.mlocked:
            _munlockall()
            self.mlocked = False
        if self._old_affinity is not None:
            try:
                os.sched_setaffinity(0, self._old_affinity)
            except OSError:
                pass
            self._old_affinity = None
        if self._old_policy is not None:
            try:
                os.sched_setscheduler(0, self._old_policy, self._old_param)
            except OSError:
                pass
            self._old_policy = None


def _problem(applied: RtApplied, msg: str, warn: Callable[[str], None]) -> None:
    if applied.requested.require_rt:
        applied.restore()
        raise UserError(f"{msg} (--require-rt is set)")
    applied.warnings.append(msg)
    warn(msg)


def apply_rt_settings(settings: RtSettings, warn: Callable[[str], None] = _stderr_warn) -> RtApplied:
    """Apply settings to the calling thread. Raises UserError (require_rt) or warns."""
    settings.validate()
    applied = RtApplied(requested=settings)
    hint = "run as root or grant CAP_SYS_NICE / LimitRTPRIO (see docs/deploy.md)"
    if settings.cpu is not None:
        try:
            applied._old_affinity = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {settings.cpu})
            applied.affinity = [settings.cpu]
        except OSError as exc:
            applied._old_affinity = None
            _problem(applied, f"cannot pin the loop to CPU {settings.cpu}: {exc.strerror or exc}", warn)
    if settings.mlock:
        err = _mlockall(MCL_CURRENT | MCL_FUTURE)
        if err:
            _problem(applied, f"mlockall(MCL_CURRENT|MCL_FUTURE) not permitted: {os.strerror(err)}; "
                              "raise LimitMEMLOCK (ulimit -l) or grant CAP_IPC_LOCK", warn)
        else:
            applied.mlocked = True
    if settings.priority is not None:
        try:
            applied._old_policy = os.sched_getscheduler(0)
            applied._old_param = os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(settings.priority))
            applied.sched_fifo = settings.priority
        except OSError as exc:
            applied._old_policy = None
            _problem(applied, f"SCHED_FIFO priority {settings.priority} not permitted: "
                              f"{exc.strerror or exc}; {hint}", warn)
    if settings.timer_slack_ns is not None:
        if _set_timer_slack(settings.timer_slack_ns) == 0:
            applied.timer_slack_ns = settings.timer_slack_ns
    return applied


class GcFrozen:
    """Context: gc.freeze() + gc.disable() inside the loop, restored afterwards."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self._was_enabled = gc.isenabled()

    def __enter__(self) -> "GcFrozen":
        if self.enabled:
            self._was_enabled = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()
        return self

    def __exit__(self, *exc) -> None:
        if self.enabled:
            gc.unfreeze()
            if self._was_enabled:
                gc.enable()


class SwitchInterval:
    """Context: a short GIL switch interval while the loop runs, so that a helper
    thread holding the GIL delays a worker's `with gil:` by at most this long."""

    def __init__(self, seconds: float | None):
        self.seconds = seconds
        self._old = sys.getswitchinterval()

    def __enter__(self) -> "SwitchInterval":
        if self.seconds:
            self._old = sys.getswitchinterval()
            sys.setswitchinterval(self.seconds)
        return self

    def __exit__(self, *exc) -> None:
        if self.seconds:
            sys.setswitchinterval(self._old)


def host_info() -> dict:
    """Facts about the host that matter for latency (into the log header)."""
    u = os.uname()
    info = {
        "hostname": u.nodename,
        "kernel": f"{u.sysname} {u.release}",
        "kernel_version": u.version,
        "preempt_rt": "PREEMPT_RT" in u.version or os.path.exists("/sys/kernel/realtime"),
        "machine": u.machine,
        "cpu_count": os.cpu_count(),
    }
    try:
        with open("/proc/cmdline", encoding="utf-8") as fh:
            cmd = fh.read().split()
        info["isolation"] = [a for a in cmd if a.split("=")[0] in
                             ("isolcpus", "nohz_full", "rcu_nocbs", "irqaffinity", "threadirqs")]
    except OSError:
        pass
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        with open("/proc/sys/kernel/sched_rt_runtime_us", encoding="utf-8") as fh:
            info["sched_rt_runtime_us"] = int(fh.read())
    except (OSError, ValueError):
        pass
    return info
