"""Signals and exceptions leave a complete, readable log and send the safe state;
after a SIGKILL at most the last second is missing and the file still reads."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from hdfra_rt.errors import UserError
from hdfra_rt.rt import loop
from hdfra_rt.rt.rtsettings import RtSettings
from hdfra_rt.rt.runtime import Runtime
from hdfra_rt.rt.schedule import Schedule
from hdfra_rt.rt.timing_log import read_timing_log

from .conftest import FakeBus, SimWorker

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SAFE_FRAMES = [(0x201, b"\x00\x00"), (0x000, b"\x02\x00")]


def run_sim(tmp_path, worker, cycles=1000):
    rt = Runtime(Schedule(), lambda s: worker, clock=loop.SimClock(),
                 timing_log=str(tmp_path / "t.htl"), max_cycles=cycles, flush_interval_s=0.01)
    return rt


@pytest.mark.parametrize("signo", [signal.SIGTERM, signal.SIGINT])
def test_signal_mid_run_leaves_complete_log_and_safe_state(tmp_path, signo):
    before = signal.getsignal(signo)
    bus = FakeBus()

    def hook(w, n):
        if n == 50:
            os.kill(os.getpid(), signo)

    worker = SimWorker(bus, hook=hook)
    res = run_sim(tmp_path, worker).run()
    assert res.stop_reason == "signal" and res.signal == signal.Signals(signo).name
    assert res.exit_code == 128 + signo
    assert worker.calls == 51 and worker.safe_stops == 1
    assert bus.sent[-2:] == SAFE_FRAMES
    header, rec = read_timing_log(str(tmp_path / "t.htl"))
    assert len(rec) == 51 and np.array_equal(rec["seq"], np.arange(51))
    f = header["footer"]
    assert f["complete"] and f["stop_reason"] == "signal" and f["signal"] == signal.Signals(signo).name
    assert f["safe_stop"] == "ok" and f["records"] == 51
    # Python's handler is back
    assert signal.getsignal(signo) == before



class SignalledDuringSafeStop(SimWorker):
    """A second signal arrives between the safe state's two frames (an operator pressing
    Ctrl-C again, a service manager repeating its SIGTERM)."""

    def __init__(self, bus, signo, **kw):
        super().__init__(bus, **kw)
        self.signo = signo
        self.held = None

    def safe_stop(self):
        self.safe_stops += 1
        self.bus.send(0x201, b"\x00\x00")
        os.kill(os.getpid(), self.signo)
        t_end = time.monotonic() + 2.0          # Python would run its handler meanwhile
        while loop.pending_stop_signal() != self.signo and time.monotonic() < t_end:
            time.sleep(0.001)
        self.held = loop.pending_stop_signal()
        self.bus.send(0x000, b"\x02\x00")


@pytest.fixture
def python_sigint():
    """Python's own Ctrl-C handler for the test. A process started in the background by a
    non-interactive shell (as CI runs the suite) inherits SIGINT ignored, and Python then
    keeps it ignored: a signal delivered to Python would do nothing there."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


@pytest.mark.parametrize("signo", [signal.SIGTERM, signal.SIGINT])
def test_a_second_signal_cannot_cut_the_safe_state_short(tmp_path, signo):
    """Stopping on a signal, the repeat that arrives during the safe stop is held by the
    loop's handler: both safe frames go out, the log is complete, the first signal is
    the one reported."""
    bus = FakeBus()

    def hook(w, n):
        if n == 50:
            os.kill(os.getpid(), signo)

    worker = SignalledDuringSafeStop(bus, signo, hook=hook)
    res = run_sim(tmp_path, worker).run()
    assert res.stop_reason == "signal" and res.exit_code == 128 + signo
    assert res.safe_stop_error is None and bus.sent[-2:] == SAFE_FRAMES
    header, _rec = read_timing_log(str(tmp_path / "t.htl"))
    assert header["footer"]["safe_stop"] == "ok" and header["footer"]["complete"]


def test_a_signal_during_the_safe_stop_of_a_finished_run_is_delivered_after_it(tmp_path, python_sigint):
    """A run that ended by itself (its duration) and is Ctrl-C'd during its safe stop:
    the safe state and the log complete first, then Python's handler gets the signal."""
    bus = FakeBus()
    worker = SignalledDuringSafeStop(bus, signal.SIGINT)
    try:
        res = run_sim(tmp_path, worker, cycles=40).run()
    except KeyboardInterrupt:
        pass
    else:
        pytest.fail(f"no KeyboardInterrupt: stop reason {res.stop_reason}, signal {res.signal}, held flag "
                    f"{worker.held}, SIGINT handler {signal.getsignal(signal.SIGINT)}")
    assert worker.held == signal.SIGINT and bus.sent[-2:] == SAFE_FRAMES
    header, rec = read_timing_log(str(tmp_path / "t.htl"))
    f = header["footer"]
    assert len(rec) == 40 and f["complete"] and f["stop_reason"] == "done" and f["safe_stop"] == "ok"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_runtime_in_a_worker_thread_leaves_the_process_signals_alone(tmp_path, python_sigint):
    """Signals are the main thread's: a Runtime run from another thread (a campaign's
    worker) installs no handler, so a Ctrl-C meanwhile reaches Python's (KeyboardInterrupt
    in the main thread) and the thread's run goes on to its end."""
    import threading

    def hook(w, n):
        if n == 20:
            os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.002)

    worker = SimWorker(FakeBus(), hook=hook)
    results = []
    th = threading.Thread(target=lambda: results.append(run_sim(tmp_path, worker, cycles=200).run()))
    interrupted = False
    th.start()
    try:
        while th.is_alive():
            time.sleep(0.01)
    except KeyboardInterrupt:
        interrupted = True
    th.join(30.0)
    assert interrupted, "the worker thread's Runtime took the main thread's Ctrl-C"
    assert results and results[0].stop_reason == "done" and results[0].records == 200

def test_exception_in_worker_is_reraised_after_safe_stop_and_log_close(tmp_path):
    bus = FakeBus()

    def hook(w, n):
        if n == 30:
            raise ZeroDivisionError("boom in the controller")

    worker = SimWorker(bus, hook=hook)
    with pytest.raises(ZeroDivisionError, match="boom") as ei:
        run_sim(tmp_path, worker).run()
    assert ei.value.run_result.stop_reason == "worker-error"
    assert worker.safe_stops == 1 and bus.sent[-2:] == SAFE_FRAMES
    header, rec = read_timing_log(str(tmp_path / "t.htl"))
    assert len(rec) == 31
    assert rec["flags"][-1] & loop.FLAGS["worker_error"] and rec["worker_rc"][-1] == -1
    f = header["footer"]
    assert f["complete"] and f["stop_reason"] == "worker-error" and "ZeroDivisionError" in f["error"]


def test_exception_in_safe_stop_still_closes_log(tmp_path):
    class W(SimWorker):
        def safe_stop(self):
            raise RuntimeError("amplifier did not answer")

    res = run_sim(tmp_path, W(), cycles=20).run()
    assert "amplifier" in res.safe_stop_error
    header, rec = read_timing_log(str(tmp_path / "t.htl"))
    assert len(rec) == 20 and "amplifier" in header["footer"]["safe_stop"]


def test_exception_in_attach_still_commands_safe_state(tmp_path):
    class W(SimWorker):
        def attach(self, clock, schedule):
            raise OSError("bus down")

    w = W()
    with pytest.raises(OSError):
        run_sim(tmp_path, w).run()
    assert w.safe_stops == 1


def test_require_rt_fails_before_the_worker_is_built(tmp_path, monkeypatch):
    def refuse(*a, **k):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    built = []
    rt = Runtime(Schedule(), lambda s: built.append(1) or SimWorker(), clock=loop.SimClock(),
                 settings=RtSettings(priority=80, require_rt=True), max_cycles=10)
    with pytest.raises(UserError, match="SCHED_FIFO"):
        rt.run()
    assert built == []


def test_compiled_worker_sigterm_sends_nmt_stop_on_virtual_bus(tmp_path):
    can = pytest.importorskip("can")
    from hdfra_rt.bench.workers import SyntheticWorker

    bus = can.Bus(interface="virtual", channel="hdfra-test-shutdown", receive_own_messages=False)
    peer = can.Bus(interface="virtual", channel="hdfra-test-shutdown", receive_own_messages=False)
    try:
        worker = SyntheticWorker(bus, busy_us=0.0)

        rt = Runtime(Schedule(), lambda s: worker, clock=loop.SimClock(),
                     timing_log=str(tmp_path / "t.htl"), max_cycles=100_000, flush_interval_s=0.01)
        # stop from another thread after a few hundred cycles: SIGTERM to ourselves
        import threading

        def kill_later():
            while rt.loop is None or rt.loop.records < 300:
                time.sleep(0.001)
            os.kill(os.getpid(), signal.SIGTERM)

        t = threading.Thread(target=kill_later, daemon=True)
        t.start()
        res = rt.run()
        t.join(5)
        assert res.signal == "SIGTERM"
        frames = []
        while (m := peer.recv(0)) is not None:
            frames.append((m.arbitration_id, bytes(m.data)))
        syncs = [f for f in frames if f[0] == 0x080]
        assert len(syncs) == res.records
        assert frames[-2:] == [(0x201, bytes(8)), (0x000, b"\x02\x00")]
        header, rec = read_timing_log(str(tmp_path / "t.htl"))
        assert len(rec) == res.records and header["footer"]["signal"] == "SIGTERM"
        assert (rec["frames_sent"] == 2).all()
    finally:
        bus.shutdown()
        peer.shutdown()


CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {root!r})
    from hdfra_rt.rt import loop
    from hdfra_rt.rt.runtime import Runtime
    from hdfra_rt.rt.schedule import Schedule
    Runtime(Schedule(spin_ns=50_000), lambda s: loop.CycleWorker(), timing_log={path!r},
            duration_s=60).run()
""")


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    path = str(tmp_path / "killed.htl")
    proc = subprocess.Popen([sys.executable, "-c", CHILD.format(root=ROOT, path=path)])
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if os.path.exists(path) and os.path.getsize(path) > 4096 + 200 * 80:
                break
            time.sleep(0.05)
        else:
            pytest.fail("child never wrote records")
        time.sleep(1.0)
        t_kill = time.monotonic_ns()  # CLOCK_MONOTONIC, the same clock as the records
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    header, rec = read_timing_log(path)
    assert header["footer"] is None and header["format"] == "hdfra-timing-log"
    assert len(rec) > 200
    assert np.array_equal(rec["seq"], np.arange(len(rec)))
    assert t_kill - int(rec["t_wake_ns"][-1]) < 1_000_000_000


def test_reader_tolerates_truncated_last_record(tmp_path):
    rt = Runtime(Schedule(), lambda s: loop.CycleWorker(), clock=loop.SimClock(),
                 timing_log=str(tmp_path / "t.htl"), max_cycles=100)
    rt.run()
    data = open(tmp_path / "t.htl", "rb").read()
    _, full = read_timing_log(str(tmp_path / "t.htl"))
    # chop the footer and half a record, as a kill in the middle of a write would
    # (format 2: 24-byte preamble, 84-byte records with their checksum)
    hlen = 24 + int.from_bytes(data[12:16], "little")
    cut = data[: hlen + 57 * 84 + 33]
    (tmp_path / "cut.htl").write_bytes(cut)
    header, rec = read_timing_log(str(tmp_path / "cut.htl"))
    assert header["footer"] is None and header["truncated_bytes"] == 33
    assert len(rec) == 57 and np.array_equal(rec, full[:57])
