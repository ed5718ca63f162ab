"""`--transport process`: the plant simulator in its own process over a unixcan pair.

Lockstep tracks as the in-process transports do; the two processes start and
stop together: SIGINT and SIGTERM to the controller stop both cleanly, and when either
one is killed the other ends too (no orphan). No timing assertions beyond generous
hang guards."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("hdfra_rt.can.frameio", reason="compiled frame I/O not built")
from hil.harness import run_case  # noqa: E402
from hil.transports.process import PlantProcess, plant_command, process_bus  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
# faulthandler: a run that hangs dumps its stacks on SIGABRT (see _Run.finish)
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), "PYTHONFAULTHANDLER": "1"}


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for a reaper counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _children(pid: int) -> list[tuple[int, str]]:
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                with open(f"/proc/{d}/cmdline", "rb") as fh:
                    out.append((int(d), fh.read().replace(b"\0", b" ").decode(errors="replace")))
        except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
            continue
    return out


def _wait(cond, timeout: float) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def test_lockstep_over_process_tracks_like_the_direct_transport():
    """The same device models and schedule as the in-process direct transport (which
    boots the devices without the bus, docs/hil.md "Parity"): within 10 %, as over vcan0
    (tests/vcan/test_vcan_hil.py). The in-process virtual bus is no steadier reference on
    a loaded machine: its plant thread shares the controller's GIL. Compared from t = 2 s:
    the start transient's tail rings on joints 2-3 in 1-2 s with a phase that differs
    between the paths (see tests/hil/test_hil_virtual.py)."""
    from hil.metrics import tracking_metrics

    a = run_case("cc", "paper-nominal", transport="process", duration_s=3.0)
    b = run_case("cc", "paper-nominal", transport="direct", duration_s=3.0)
    ra, rb = (tracking_metrics(r.t, r.gamma, r.gamma_d, r.current, settle_s=2.0)["rmse_ss_rad"] for r in (a, b))
    print(f"\nprocess rmse_ss {ra}\ndirect  rmse_ss {rb}")
    for j, (x, y) in enumerate(zip(ra, rb)):
        assert abs(x - y) <= 0.10 * y, f"joint {j + 1}: process {x:.4e} vs direct {y:.4e}"
    assert a.summary["transport"] == "process" and not a.summary["safety"]["tripped"]


# ------------------------------------------------------------------ the child process
def test_plant_process_dies_with_its_parent(tmp_path):
    """PR_SET_PDEATHSIG: the child gets SIGTERM when the process that started it dies,
    even by SIGKILL."""
    script = ("import sys, time; from hil.transports.process import PlantProcess; "
              "p = PlantProcess([sys.executable, '-c', 'import time; time.sleep(60)']).start(); "
              "print(p.pid, flush=True); time.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        child = int(parent.stdout.readline())
        assert _alive(child)
        parent.kill()
        parent.wait(10)
        assert _wait(lambda: not _alive(child), 10.0), "the child outlived its parent"
    finally:
        parent.kill()


def test_plant_process_stop_and_early_exit():
    calls = []

    class Runtime:
        def request_stop(self):
            calls.append("stop")

    p = PlantProcess([sys.executable, "-c", "import sys; sys.stderr.write('boom'); sys.exit(3)"],
                     on_exit=calls.append).start()
    p.stop_runtime_on_exit(Runtime())
    assert _wait(lambda: len(calls) == 2, 10.0)
    assert calls == ["stop", 3] and p.exited_early
    assert p.exit_description() == "the plant process exited with status 3: boom"
    p.cleanup()
    q = PlantProcess([sys.executable, "-c", "import time; time.sleep(60)"]).start()
    assert q.alive()
    assert q.stop(grace_s=5.0) == -signal.SIGTERM and not q.exited_early
    assert "SIGTERM" in q.exit_description()
    q.cleanup()


def test_plant_command_names_the_bus_and_the_run():
    ctrl, plant, d = process_bus()
    try:
        assert ctrl == f"unixcan:{d},local=controller,peer=plant" and plant == f"unixcan:{d},local=plant,peer=controller"
        argv = plant_command(plant, "paper-nominal", "realtime", 3, 12.0, "/tmp/t.npz", 10, 0.01, None, ["a=1"])
        assert argv[1:4] == ["-m", "hil", "plant"] and argv[argv.index("--bus") + 1] == plant
        assert argv[argv.index("--seed") + 1] == "3" and argv[-2:] == ["--set", "a=1"]
    finally:
        os.rmdir(d)


# ------------------------------------------------------------------ the two processes
class _Run:
    """`hdfra-hil run --transport TRANSPORT --mode MODE` in a subprocess, until its loop
    runs (the first progress line); then .ctrl and .plant are the two pids. The vcan suite
    runs the same tests with ``socketcan`` (tests/vcan/test_vcan_process.py)."""

    transport: list[str] = ["--transport", "process"]
    mode = "realtime"
    start_timeout_s = 120.0
    stop_timeout_s = 120.0        # the clean stop: safe state, logs, the plant's ground truth
    duration = "600"              # long enough never to end before the test acts
    plant_exit_s = 10.0

    def __init__(self):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hil", "run", *self.transport, "--mode", self.mode, "--controller",
             "pid", "--scenario", "paper-nominal", "--duration", self.duration],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=str(ROOT))
        self.err: list[str] = []
        self.started = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        ok = self.started.wait(self.start_timeout_s)
        kids = [pid for pid, cmd in _children(self.proc.pid) if " hil plant " in cmd]
        assert ok and kids, "".join(self.err)[-2000:]
        self.ctrl, self.plant = self.proc.pid, kids[0]

    def _read(self):
        for line in self.proc.stderr:
            self.err.append(line)
            if "pid/paper-nominal:" in line:
                self.started.set()

    def finish(self, timeout=None) -> int:
        try:
            return self.proc.wait(self.stop_timeout_s if timeout is None else timeout)
        except subprocess.TimeoutExpired:
            # a stop that hangs: the controller's Python stacks (faulthandler, on SIGABRT)
            # and its last output say where
            self.proc.send_signal(signal.SIGABRT)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                pass
            time.sleep(0.5)
            raise AssertionError(f"the controller did not stop within {self.stop_timeout_s} s:\n"
                                 + self.stderr[-6000:]) from None
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            if _alive(self.plant):
                os.kill(self.plant, signal.SIGKILL)

    @property
    def stderr(self) -> str:
        return "".join(self.err)


# SIGINT hung in three CI runs (2026-12-23) while the HIL loop left signals to Python: the
# compiled substeps run no bytecode, so the handler waited for the run's end. The loop now
# takes them itself (tests/hil/test_hil_loop_signals.py pins that down without processes).
@pytest.mark.parametrize("signo, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_the_controller_stops_both_processes_cleanly(signo, code, run_cls=_Run):
    run = run_cls()
    run.proc.send_signal(signo)
    rc = run.finish()
    assert rc == code, run.stderr[-2000:]
    assert "Traceback" not in run.stderr
    assert _wait(lambda: not _alive(run.plant), run.plant_exit_s), "the plant process was left running"


def test_killing_the_plant_stops_the_controller_with_one_line(run_cls=_Run):
    run = run_cls()
    os.kill(run.plant, signal.SIGKILL)
    rc = run.finish()
    lines = [ln for ln in run.stderr.splitlines() if ln.startswith("error:")]
    assert rc == 2 and lines == ["error: the plant process was killed by SIGKILL"], run.stderr[-2000:]
    assert "Traceback" not in run.stderr


def _stacks_of(pid: int) -> str:
    """A live process's Python stacks (faulthandler, on SIGABRT, into its stderr file),
    for a failure message."""
    try:
        err = os.readlink(f"/proc/{pid}/fd/2")
        with open(f"/proc/{pid}/status") as fh:
            state = next((ln for ln in fh if ln.startswith("State:")), "").strip()
        os.kill(pid, signal.SIGABRT)
        time.sleep(1.0)
        with open(err, errors="replace") as fh:
            return f"{state}; its stderr ({err}):\n" + fh.read()[-4000:]
    except OSError as exc:
        return f"(no stacks: {exc})"


def test_killing_the_controller_ends_the_plant(run_cls=_Run):
    """The kernel's parent-death SIGTERM reaches the plant once per thread of the dying
    controller; a handler that took a lock deadlocked on the repeat (CI, 2026-12-24)."""
    run = run_cls()
    os.kill(run.ctrl, signal.SIGKILL)
    run.proc.wait(10)
    assert _wait(lambda: not _alive(run.plant), 60.0), \
        "the plant process outlived the controller: " + _stacks_of(run.plant)
    _the_killed_runs_log_leaves_the_ram(run.ctrl)


def _the_killed_runs_log_leaves_the_ram(pid):
    """The dead controller could not move its real-time log out of RAM; the next real-time
    run does (here the same sweep, without its minute of quiet, the log being seconds old)."""
    from hil.transports.bus import RAM_DIR, TIMING_DIR_PREFIX, settle_orphan_timing_logs

    if not (os.path.isdir(RAM_DIR) and os.access(RAM_DIR, os.W_OK)):
        return                                  # no RAM folder: the log was on disk all along
    mine = [n for n in os.listdir(RAM_DIR) if n.startswith(f"{TIMING_DIR_PREFIX}{pid}-")]
    assert len(mine) == 1, os.listdir(RAM_DIR)
    log = os.path.join(RAM_DIR, mine[0], "run.htl")
    assert os.path.getsize(log) > 0
    moved = [new for p, new in settle_orphan_timing_logs(quiet_s=0.0) if p == pid]
    assert len(moved) == 1 and not os.path.exists(os.path.join(RAM_DIR, mine[0]))
    os.remove(moved[0])
    os.rmdir(os.path.dirname(moved[0]))


def test_real_time_rows_map_to_their_substeps_by_time_and_counter():
    """The first SYNC left 27 ms late, the loop went back to its grid (substep 29), then
    an overrun skipped substeps 300..302, and the counter wrapped (1..240) many times:
    every row gets its substep back, with the receive jitter of a real bus."""
    import numpy as np

    from hil.transports.bus import substeps_of_syncs

    h = 1e-3
    k = np.r_[0, 29:300, 303:1000]
    t = k * h
    t[0] = 0.027                     # substep 0's SYNC, sent 27 ms late
    t = 5.0 + t + np.random.default_rng(1).uniform(0, 4e-4, k.size)    # the plant's clock, jitter
    assert np.array_equal(substeps_of_syncs(t, k % 240 + 1, h), k)
    # time alone would shift every later row by the 27 ms
    assert np.round((t[1] - t[0]) / h) == 2
