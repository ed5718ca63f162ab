"""The plant simulator in a process of its own: ``--transport process`` (a unixcan pair,
hosts without kernel CAN) and the two-process arrangement of ``--transport socketcan``.

The controller's interpreter then holds nothing but the controller (docs/hil.md "Real
time"). This module owns the bus of ``process`` and the child's whole lifetime:

* bus: ``process_bus()`` makes a private directory (0700) with the two unixcan endpoints
  ``controller`` and ``plant`` (hdfra_rt/can/interfaces/unixcan.py);
* start: ``python -m hil plant --bus SPEC ...`` in its own process group, so a Ctrl-C at
  the terminal reaches the controller only, and the controller orders the shutdown: the
  safe state first (zero currents, valves disabled, NMT stop) while the plant still
  listens, then the plant;
* the controller dies (even SIGKILL): the child was started with
  ``prctl(PR_SET_PDEATHSIG, SIGTERM)``, so the kernel sends it SIGTERM, which ends its loop
  and still saves the ground truth (a child whose parent died before that was armed exits
  at once). The kernel sends that signal once per reparenting (each thread of the dying
  controller in turn), so the plant's handler must bear running inside itself;
* the plant dies: a watcher thread waits for the child; if it exits before the controller
  expected it, ``on_exit`` runs (hil.transports.bus stops the loop: ``Runtime.request_stop``) and
  the run fails with the child's exit status and the tail of its stderr;
* stop: SIGTERM to the child's process group, SIGKILL after a grace period;
* SIGTERM to the controller: ``sigterm_as_exit()`` turns it into ``SystemExit(143)`` in
  the main thread, the same clean path Ctrl-C takes (KeyboardInterrupt, exit 130); a
  repeat while that path runs is ignored.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from typing import Callable, Sequence

PR_SET_PDEATHSIG = 1
CONTROLLER_END = "controller"
PLANT_END = "plant"

_libc = ctypes.CDLL(None, use_errno=True)


def process_bus(directory: str | None = None) -> tuple[str, str, str]:
    """(controller's bus spec, plant's bus spec, bus directory) of a new unixcan pair."""
    from hdfra_rt.can.interfaces.unixcan import make_bus_dir

    d = directory or make_bus_dir("hdfra-bus-")
    return (f"unixcan:{d},local={CONTROLLER_END},peer={PLANT_END}",
            f"unixcan:{d},local={PLANT_END},peer={CONTROLLER_END}", d)


def plant_command(spec: str, scenario_name: str, mode: str, seed: int, duration_s: float, truth_path: str,
                  substeps: int, major_period_s: float, plant_file: str | None = None,
                  plant_set: Sequence[str] = ()) -> list[str]:
    """The argv of the plant simulator process (``hdfra-hil plant``)."""
    cmd = [sys.executable, "-m", "hil", "plant", "--bus", spec, "--mode", mode, "--scenario", scenario_name,
           "--seed", str(seed), "--duration", repr(float(duration_s)), "--truth", truth_path,
           "--substeps", str(substeps), "--major-period-ms", repr(major_period_s * 1e3), "--quiet"]
    if plant_file:
        cmd += ["--plant", plant_file]
    for s in plant_set:
        cmd += ["--set", s]
    return cmd


def _arm_parent_death(parent_pid: int) -> Callable[[], None]:
    def setup() -> None:            # runs in the child between fork and exec
        _libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent_pid:      # the parent died before the signal was armed
            os._exit(1)

    return setup


class PlantProcess:
    """One child process (the plant simulator) that cannot outlive this one. See the
    module docstring. ``on_exit(returncode)`` is called from the watcher thread when the
    child ends before ``expect_exit()``/``stop()``."""

    def __init__(self, argv: Sequence[str], *, env: dict | None = None, name: str = "plant",
                 on_exit: Callable[[int], None] | None = None, rt_priority: int | None = None):
        self.argv = list(argv)
        self.rt_priority = rt_priority
        self.rt_applied: int | None = None
        self.warnings: list[str] = []
        self.env = env
        self.name = name
        self.on_exit = on_exit
        self.proc: subprocess.Popen | None = None
        self.exited_early = False
        self._expected = False
        self._log_dir = tempfile.mkdtemp(prefix=f"hdfra-{name}-")
        self.log_path = os.path.join(self._log_dir, "stderr.log")
        self._watcher: threading.Thread | None = None
        self._runtime = None

    def start(self) -> "PlantProcess":
        log = open(self.log_path, "wb")
        try:
            self.proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                         stderr=log, env=self.env, process_group=0,
                                         preexec_fn=_arm_parent_death(os.getpid()))
        finally:
            log.close()
        if self.rt_priority:
            # a HIL plant answers every SYNC within the controller's answer window: it needs
            # the CPU when a frame arrives, like the controller's loop
            try:
                os.sched_setscheduler(self.proc.pid, os.SCHED_FIFO, os.sched_param(int(self.rt_priority)))
                self.rt_applied = int(self.rt_priority)
            except (PermissionError, OSError) as exc:
                self.warnings.append(f"{self.name} process: SCHED_FIFO {self.rt_priority} not permitted: {exc}")
        self._watcher = threading.Thread(target=self._watch, name=f"hdfra-{self.name}-watch", daemon=True)
        self._watcher.start()
        return self

    def _watch(self) -> None:
        rc = self.proc.wait()
        if not self._expected:
            self.exited_early = True
            rt = self._runtime
            if rt is not None:
                rt.request_stop()
            if self.on_exit is not None:
                try:
                    self.on_exit(rc)
                except Exception:  # noqa: BLE001 - a watcher must not die noisily
                    pass

    def stop_runtime_on_exit(self, runtime) -> None:
        """Stop ``runtime`` (an hdfra_rt.rt.runtime.Runtime) as soon as the child ends
        early (at once if it already has)."""
        self._runtime = runtime
        if self.exited_early:
            runtime.request_stop()

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    @property
    def returncode(self) -> int | None:
        return self.proc.poll() if self.proc is not None else None

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def expect_exit(self) -> None:
        """From now on the child's exit is the normal end of the run."""
        self._expected = True

    def finish(self, timeout_s: float, grace_s: float = 10.0) -> int | None:
        """Wait up to ``timeout_s`` for the child to end by itself (the plant stops when the
        SYNCs stop), then stop it. Returns its exit status."""
        self.expect_exit()
        if self.proc is None:
            return None
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return self.stop(grace_s)

    def stop(self, grace_s: float = 10.0) -> int | None:
        """SIGTERM to the child's process group (the plant saves its truth and exits),
        SIGKILL after ``grace_s``. Idempotent."""
        self.expect_exit()
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self._signal(signal.SIGTERM)
            try:
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                self._signal(signal.SIGKILL)
                self.proc.wait(5.0)
        if self._watcher is not None:
            self._watcher.join(1.0)
        return self.proc.returncode

    def _signal(self, signo: int) -> None:
        try:
            os.killpg(self.proc.pid, signo)
        except ProcessLookupError:
            pass

    def stderr_tail(self, n: int = 600) -> str:
        try:
            with open(self.log_path, "rb") as fh:
                data = fh.read()
        except OSError:
            return ""
        return data.decode(errors="replace").strip()[-n:]

    def exit_description(self) -> str:
        rc = self.returncode
        if rc is None:
            return f"the {self.name} process is still running"
        how = f"was killed by {signal.Signals(-rc).name}" if rc < 0 else f"exited with status {rc}"
        tail = self.stderr_tail()
        return f"the {self.name} process {how}" + (f": {tail}" if tail else "")

    def cleanup(self) -> None:
        shutil.rmtree(self._log_dir, ignore_errors=True)


@contextlib.contextmanager
def sigterm_as_exit():
    """While active (main thread only), SIGTERM raises ``SystemExit(143)``: the run stops
    through the same ``finally`` blocks as Ctrl-C (safe state, plant stopped, files)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    stopping = False

    def handler(signum, frame):  # noqa: ARG001
        nonlocal stopping
        if stopping:            # the clean stop is under way: a repeated SIGTERM must not cut it short
            return
        stopping = True
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
