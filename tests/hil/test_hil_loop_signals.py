"""A signal during a HIL run's real-time loop stops it within a cycle, even when the substeps
never run Python bytecode (the compiled node over a compiled transport: Python's own signal
handlers would wait for bytecode in the main thread, and a SIGINT stop hung in CI that way).
The loop leaves the way Python's handlers would: KeyboardInterrupt for SIGINT (exit 130),
SystemExit(143) for SIGTERM, after the safe stop, so every `finally` of the run still runs."""
from __future__ import annotations

import os
import signal
import threading
import time
from types import SimpleNamespace

import pytest

from hil.transports.bus import _run_loop
from hil.transports.process import sigterm_as_exit

GUARD_S = 5.0          # a loop that missed the signal is stopped by the test after this


class _CompiledLikeWorker:
    """io_and_step is a C method that ignores its arguments and returns "" (an empty
    StepResult): a substep runs no Python bytecode and checks no signals, as the compiled
    ControllerNode's does."""

    def __init__(self):
        self.io_and_step = "".format
        self.safe_stops = 0

    def safe_stop(self):
        self.safe_stops += 1


def _stop_by_signal(signo, tmp_path):
    cfg = SimpleNamespace(major_period_s=0.01, substeps=10)
    runtimes = []
    worker = _CompiledLikeWorker()

    def send():
        time.sleep(0.3)
        os.kill(os.getpid(), signo)
        time.sleep(GUARD_S)
        for rt in runtimes:      # the loop did not see it: end the run, the test fails on time
            rt.request_stop()

    t0 = time.monotonic()
    threading.Thread(target=send, daemon=True).start()
    try:
        _run_loop(worker, cfg, 60_000, "realtime", None, str(tmp_path / "run.htl"), False,
                  on_runtime=runtimes.append)
    except BaseException as exc:  # noqa: BLE001 - the test inspects it
        return exc, time.monotonic() - t0, worker
    pytest.fail("the loop ran to its end: the signal was lost")


def test_sigint_in_the_loop_raises_keyboard_interrupt_within_a_cycle(tmp_path):
    exc, elapsed, worker = _stop_by_signal(signal.SIGINT, tmp_path)
    assert isinstance(exc, KeyboardInterrupt), repr(exc)
    assert elapsed < 0.3 + GUARD_S / 2, f"stopped {elapsed:.2f} s after the start: the signal waited"
    assert worker.safe_stops == 1


def test_sigterm_in_the_loop_exits_143_within_a_cycle(tmp_path):
    with sigterm_as_exit():          # as the two-process run has it: a lost signal still cannot kill pytest
        python_handler = signal.getsignal(signal.SIGTERM)
        exc, elapsed, worker = _stop_by_signal(signal.SIGTERM, tmp_path)
        # the loop's C handler was temporary: Python's is back once the loop is over
        assert signal.getsignal(signal.SIGTERM) is python_handler
    assert isinstance(exc, SystemExit) and exc.code == 143, repr(exc)
    assert elapsed < 0.3 + GUARD_S / 2, f"stopped {elapsed:.2f} s after the start: the signal waited"
    assert worker.safe_stops == 1


def test_a_repeated_sigterm_does_not_cut_the_clean_stop_short():
    """The first SIGTERM starts the clean stop (SystemExit 143 through every `finally`);
    one that follows while it runs (a service manager repeating itself, the burst a dying
    parent's threads leave) is ignored rather than raised inside that `finally`."""
    steps = []
    with pytest.raises(SystemExit) as ei:
        with sigterm_as_exit():
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(1.0)                  # the handler raises here
                steps.append("not reached")
            finally:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)                 # a second raise would land here
                steps.append("clean stop done")
    assert ei.value.code == 143 and steps == ["clean stop done"]
