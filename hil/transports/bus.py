"""The controller against the simulated arm over a CAN bus (`--transport virtual|socketcan|process`).

virtual   the plant simulator runs in a thread of this process (python-can's virtual
          bus is in-process only), the controller node in the main thread;
socketcan the plant simulator runs as its own process (`hdfra-hil plant`), the
          controller in this one; both on a kernel interface (vcan0, can0);
process   the same two processes over a unixcan pair (hosts without kernel CAN);
          hil/transports/process.py starts, watches and stops the plant process.
lockstep  the node sends SYNC k, waits for the frames the schedule says answer it, steps
          the controller, sends the setpoints; the plant advances one substep per SYNC.
realtime  the node runs inside hdfra_rt.rt's fixed-step loop (absolute deadlines, timing
          log); the plant integrates against the wall clock.
Metrics come from the plant's ground truth, never from what the controller believes.
"""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import uuid

import numpy as np

from hdfra_rt.can.bus import open_bus
from hdfra_rt.can.codec import ControllerCodec
from hdfra_rt.commissioning.sdo import commission
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.core.controllers import DIAG_SIZE, diag_slices, make_controller
from hdfra_rt.errors import DeviceError, UserError
from hdfra_rt.heartbeat_bridge import start_heartbeat_bridge
from hdfra_rt.node import ControllerNode
from hdfra_rt.reference import reference_table
from hdfra_rt.safety.supervisor import Supervisor

from ..metrics import grid_offsets, offset_stats_us, reference_at
from ..plant.params import load_plant_params
from ..rig.plant_sim import PlantSimulator
from .direct import RunResult, _result

BOOT_TIMEOUT_S = 10.0
#: real time over two processes: SCHED_FIFO of the controller's loop unless --rt-priority
#: says otherwise (0 = none); the plant process runs 10 below (refused: a warning)
TWO_PROCESS_RT_PRIORITY = 80


class _Recorder:
    """Per-substep log of the node's commands and diagnostics (preallocated). The node
    writes the rows itself, from C (``ControllerNode.record_into``): a Python callback
    would take the GIL every substep and the real-time substep could no longer run
    without it. A substep an overrun skipped sent no command (its catch-up step runs
    inside the next one): the valves held the last one, and so does its row."""

    def __init__(self, n: int, progress=None):
        self.n = n
        self.progress = progress
        self.current = np.zeros((n, 3))
        self.diag = np.zeros((n, DIAG_SIZE))
        self.status = np.zeros(n, dtype=np.int64)

    def attach(self, node) -> None:
        node.record_into(self.current, self.diag, self.status)

    @contextlib.contextmanager
    def progress_while(self, node, every_s: float = 0.25):
        """Report progress (node.k / n) from a thread of its own while the loop runs."""
        if self.progress is None:
            yield
            return
        stop = threading.Event()

        def poll() -> None:
            while not stop.wait(every_s):
                self.progress(min(max(node.k, 0), self.n) / self.n)

        th = threading.Thread(target=poll, name="hdfra-hil-progress", daemon=True)
        th.start()
        try:
            yield
        finally:
            stop.set()
            th.join(2.0)


def run_bus(controller: str, scenario, *, transport: str = "virtual", mode: str = "lockstep",
            plant_params=None, ctrl_cfg=None, trajectory=None, duration_s=None, channel=None,
            capture=None, rt_priority=None, faults=None, progress=None, timing_log=None,
            plant_overrides: list[str] | None = None, supervise: bool = True,
            bus_profile=None, safety_cfg=None) -> RunResult:
    """One closed-loop run of ``controller`` against the simulated devices over a bus
    (docs/hil.md). ``safety_cfg``: the supervisor's SafetyConfig (None: the packaged
    safety.toml)."""
    plant_params = plant_params or load_plant_params()
    ctrl_cfg = ctrl_cfg or load_controller_config()
    duration = float(duration_s if duration_s is not None else scenario.duration_s)
    if transport == "virtual":
        spec = f"virtual:{channel or 'hdfra-' + uuid.uuid4().hex[:8]}"
    elif transport == "socketcan":
        spec = f"socketcan:{channel or 'vcan0'}"
    elif transport == "process":
        if channel:
            raise UserError("--channel: the process transport makes its own private bus")
    else:
        raise UserError(f"--transport {transport}: expected virtual, socketcan or process here")
    if transport != "virtual" and faults:
        raise UserError("--fault: faults are injected by the in-process plant simulator; "
                        f"use --transport virtual (not {transport})")
    if transport != "virtual" and mode == "realtime" and rt_priority is None:
        rt_priority = TWO_PROCESS_RT_PRIORITY
    if transport == "virtual":
        return _run_bus(controller, scenario, spec, None, transport, mode, plant_params, ctrl_cfg, trajectory,
                        duration, capture, rt_priority, faults, progress, timing_log, plant_overrides, supervise,
                        bus_profile, safety_cfg)
    # two processes: the plant's own, watched; SIGTERM here stops both cleanly (exit 143)
    from .process import process_bus, sigterm_as_exit

    bus_dir = None
    if transport == "process":
        spec, plant_spec, bus_dir = process_bus()
    else:
        plant_spec = spec
    try:
        with sigterm_as_exit():
            return _run_bus(controller, scenario, spec, plant_spec, transport, mode, plant_params, ctrl_cfg,
                            trajectory, duration, capture, rt_priority, faults, progress, timing_log,
                            plant_overrides, supervise, bus_profile, safety_cfg)
    finally:
        if bus_dir:
            shutil.rmtree(bus_dir, ignore_errors=True)


def _run_bus(controller, scenario, spec, plant_spec, transport, mode, plant_params, ctrl_cfg, trajectory,
             duration, capture, rt_priority, faults, progress, timing_log, plant_overrides, supervise,
             bus_profile, safety_cfg=None) -> RunResult:
    h = ctrl_cfg.substep_s
    n = int(round(duration / h))

    table = reference_table(trajectory or scenario.trajectory, duration + 2 * h, h)
    ctrl = make_controller(controller, ctrl_cfg)
    ctrl.set_reference(table, h)
    # the bus profile: --bus-profile, else the controller configuration's [bus] profile
    profile = ctrl_cfg.bus.profile(bus_profile)
    schedule = profile.schedule(ctrl_cfg.major_period_s, ctrl_cfg.substeps)
    codec = ControllerCodec(profile, bus=ctrl_cfg.bus)
    # before the bus opens: a safety configuration this schedule refuses is an error, not a half-open bus
    supervisor = Supervisor(safety_cfg, codec=codec, major_period_s=ctrl_cfg.major_period_s, substeps=ctrl_cfg.substeps,
                            current_limit_a=ctrl_cfg["limits.valve_current_max_a"])
    rec = _Recorder(n + 1, progress)

    sim = proc = None
    truth_path = None
    # the controller listens before the plant boots (the boot-up heartbeats are sent once);
    # it also hears the E-stop id where the profile has one (an external E-stop button
    # shares the safety id)
    extra = () if codec.estop_id is None else (codec.estop_id,)
    node_box: list = []
    injector = None
    if faults:                  # (before the bus opens: a bad fault is an error, not a half-open bus)
        from ..rig.faults import FaultInjector

        injector = FaultInjector(faults, scenario.seed, profile=profile, substep_s=h, major_substeps=ctrl_cfg.substeps,
                                 on_kill_controller=lambda: node_box and node_box[0].kill())
    bus = open_bus(spec, rx_ids=tuple(codec.rx_ids) + extra, capture=capture)
    # the plant: a thread here (virtual) or a process of its own (socketcan, process)
    if transport == "virtual":
        # lockstep: the plant stops after the last SYNC; realtime: it runs until stopped
        sim = PlantSimulator(spec, plant_params, scenario, mode, scenario.seed,
                             duration_s=duration + h if mode == "lockstep" else None,
                             major_period_s=ctrl_cfg.major_period_s, substeps=ctrl_cfg.substeps,
                             record_frames=False, injector=injector, sync_timeout_s=10.0,
                             bus_profile=profile, bus_settings=ctrl_cfg.bus)
        sim.start()
        sim.ready.wait(5.0)
    else:
        from .process import PlantProcess, plant_command

        truth_path = os.path.join(tempfile.mkdtemp(prefix="hdfra-truth-"), "truth.npz")
        plant_file = getattr(plant_params, "source", None) if plant_params.source.endswith(".toml") \
            and "default_plant" not in plant_params.source else None
        argv = plant_command(plant_spec, scenario.name, mode, scenario.seed,
                             duration + (h if mode == "lockstep" else 30.0), truth_path,
                             ctrl_cfg.substeps, ctrl_cfg.major_period_s, plant_file, plant_overrides or [])
        # the devices speak the controller's bus profile, with its node ids and SYNC counter
        bus_toml = os.path.join(os.path.dirname(truth_path), "bus.toml")
        with open(bus_toml, "w") as fh:
            fh.write(ctrl_cfg.bus.to_toml())
        argv += ["--bus-profile", profile.name, "--config", bus_toml]
        proc = PlantProcess(argv,
                            rt_priority=_plant_priority(mode, rt_priority)).start()
    node = ControllerNode(bus, ctrl, schedule, codec)
    rec.attach(node)
    node_box.append(node)
    if supervise:               # off only for analysis runs (tests of the law under faults)
        node.attach_supervisor(supervisor)
    timing = None
    completed = False
    bridge = None
    wall0 = time.perf_counter()
    try:
        # as deployed: every device checked and configured over SDO, then NMT START
        # (hdfra_rt.commissioning; the devices start with their EDS defaults). A plant
        # process that dies meanwhile ends the wait at once (an emulated guest needs tens of
        # seconds just to start Python: hence the long boot wait there)
        def boot_status(line: str) -> None:
            if proc is not None and not proc.alive():
                raise DeviceError(proc.exit_description())

        try:
            commission(bus, ctrl_cfg, profile, schedule=schedule,
                       boot_timeout_s=BOOT_TIMEOUT_S if proc is None else 300.0, progress=boot_status)
        except DeviceError:
            if proc is not None and not proc.alive():
                raise DeviceError(proc.exit_description()) from None
            raise
        # commissioning has handed the bus back: every frame from here on goes through the
        # node's FrameIO (raw on unixcan/socketcan, python-can on virtual)
        node.open_io()
        # the valves' heartbeat consumer is armed: keep it fed until the loop's first substep
        bridge = start_heartbeat_bridge(node, rt=mode == "realtime" and bool(rt_priority))
        node.lockstep = mode == "lockstep"
        # without injected faults no frame is lost: lockstep waits for every answer
        node.expect_losses = injector is not None
        node.lockstep_timeout_s = 2.0 if transport == "virtual" else 30.0
        node.burst_gap_s = 0.005      # a floor: the node adapts it to the machine's speed
        try:
            t_loop0 = time.perf_counter()
            with rec.progress_while(node):
                timing = _run_loop(node, ctrl_cfg, n, mode, rt_priority, timing_log, progress,
                                   on_runtime=proc.stop_runtime_on_exit if proc is not None else None)
        except UserError:
            if proc is not None and proc.exited_early:
                raise DeviceError(proc.exit_description()) from None
            raise
        loop_wall = time.perf_counter() - t_loop0     # the substeps alone: no commissioning, no stop
        completed = True
    finally:
        if bridge is not None:
            bridge.stop()
        if proc is not None:
            proc.expect_exit()
        node.safe_stop()                # the plant still listens: the valves see the safe state
        node.close_io()                 # the capture flushed and closed
        wall = time.perf_counter() - wall0
        bus_stats = node.bus_stats()
        bus_stats["adapter"] = node.adapter_stats()
        bus.shutdown()
        if sim is not None:
            sim.stop()
            sim.join(10.0)
        if proc is not None:
            if completed:
                proc.finish(60.0)       # it ends by itself when the SYNCs stop (truth saved)
            else:
                proc.stop()             # interrupted or failed: SIGTERM now (it still saves its truth)
    if sim is not None and sim.error is not None:
        raise RuntimeError(f"the plant simulator failed: {type(sim.error).__name__}: {sim.error}") from sim.error
    try:
        truth = sim.ground_truth() if sim is not None else _load_truth(truth_path, proc)
    finally:
        if proc is not None:
            proc.cleanup()
    res = _metrics_from_truth(controller, scenario, ctrl_cfg, duration, transport, mode, table, truth, rec,
                              node, wall, bus_stats, schedule, timing)
    res.summary["loop_wall_s"] = loop_wall
    res.summary["bus_profile"] = profile.name
    res.summary["safety"] = supervisor.results()
    res.summary["faults"] = _fault_results(injector, supervisor, timing, h, truth, sim)
    return res


def _plant_priority(mode: str, rt_priority: int | None) -> int | None:
    """Real time with a SCHED_FIFO controller: the plant process runs SCHED_FIFO too, just
    below it (it must answer each SYNC within the controller's answer window)."""
    if mode != "realtime" or not rt_priority:
        return None
    return max(1, int(rt_priority) - 10)


def _fault_results(injector, supervisor, timing, h, truth, sim) -> list[dict]:
    """One object per injected fault: when it began, when the supervisor saw it, when the
    valves were commanded safe (the same substep: the safe command replaces the law's)."""
    if injector is None:
        return []
    events = [e for e in supervisor.events() if e["kind"] in ("trip", "cause")]
    complete = bool(timing and timing.get("complete"))
    out = []
    for r in injector.records():
        onset = r.get("onset_s")
        first = None
        if onset is not None:
            first = next((e for e in events if e["t_s"] >= onset - 1e-9), None)
        item = {
            "kind": r["kind"], "spec": r.get("spec"), "target": r.get("target"), "onset_s": onset,
            "detected_s": first["t_s"] if first else None,
            "safe_s": first["t_s"] if first and first["kind"] == "trip" else (
                supervisor.first_cause()["t_s"] if first and supervisor.first_cause() else None),
            "cause": (f"{first['cause']}" + (f" ({first['target']})" if first.get("target") else "")
                      + (f": {first['text']}" if first.get("text") else "")) if first else None,
            "logs_complete": complete,
        }
        out.append(item)
    if sim is not None:
        # the valves as the plant saw them: the amplifiers' own watchdog reaction
        for item in out:
            item["valve_states_at_end"] = list(sim.devices.valve_states)
    return out


def _load_truth(path, proc) -> dict:
    if not path or not os.path.exists(path):
        raise DeviceError(f"the plant process left no ground truth ({proc.exit_description() if proc else ''})")
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _run_loop(node, ctrl_cfg, n, mode, rt_priority, timing_log, progress, on_runtime=None) -> dict:
    """The node inside hdfra_rt.rt's loop: absolute deadlines on the monotonic clock
    (realtime) or a simulated clock that never sleeps (lockstep). Either way the run
    leaves a timing log; its figures are returned (wall-clock ones only mean something
    in realtime)."""
    from hdfra_rt.rt import loop as rtloop
    from hdfra_rt.rt.report import load_and_analyze
    from hdfra_rt.rt.rtsettings import RtSettings
    from hdfra_rt.rt.runtime import Runtime
    from hdfra_rt.rt.schedule import Schedule as RtSchedule

    path = timing_log or os.path.join(default_timing_dir(mode), "run.htl")
    if os.path.dirname(path):
        os.makedirs(os.path.dirname(path), exist_ok=True)
    sched = RtSchedule(major_period_ns=int(round(ctrl_cfg.major_period_s * 1e9)), substeps=ctrl_cfg.substeps)
    settings = RtSettings(priority=rt_priority) if rt_priority else RtSettings()
    clock = rtloop.SimClock() if mode == "lockstep" else None
    # Ctrl-C / SIGTERM during the loop: the loop's own C handler (a flag checked every cycle
    # and waking its sleep), which the Runtime installs from the main thread only (a campaign
    # worker thread must not take its process's signals). Left to Python, a signal waited for
    # Python bytecode in the main thread, which the compiled substeps may never run: a SIGINT
    # stop hung in CI that way.
    # the Runtime runs a node as its own compiled worker (real-time substeps without the GIL)
    rt = Runtime(sched, lambda _s: node, settings=settings, timing_log=path,
                 max_cycles=n, progress=False, clock=clock)
    if on_runtime is not None:
        on_runtime(rt)                  # e.g. the plant process's watcher may stop it
    try:
        result = rt.run()
    finally:
        if not timing_log:              # out of RAM however the loop ended
            path = settle_timing_log(path)
    if result.stop_reason == "signal":
        _raise_for_signal(result.signal)
    if result.stop_reason != "done":
        raise UserError(f"the controller loop stopped early: {result.stop_reason}")
    header, _records, figures = load_and_analyze(path)
    # the substeps the node ran in C without the GIL, and those it ran in Python (lockstep;
    # in real time the first ones, until the controller is active and the supervisor armed),
    # as the Runtime wrote them into the log's footer
    counts = (header.get("footer") or {}).get("worker_substeps")
    if counts is not None:
        figures["worker"] = {"nogil_substeps": int(counts["nogil"]), "python_substeps": int(counts["python"])}
    figures["log"] = path
    figures["clock"] = "simulated" if mode == "lockstep" else "monotonic"
    return figures


RAM_DIR = "/dev/shm"
TIMING_DIR_PREFIX = "hdfra-timing-"


def default_timing_dir(mode: str, ram_dir: str = RAM_DIR) -> str:
    """A new folder for a run's timing log when none was asked for. In real time it is in
    RAM (``ram_dir``, where there is one): on a virtual machine the log writer's flushes to
    its disk stalled the plant's CPU for milliseconds and tripped runs (docs/hil.md, "What
    stalls the plant"); lockstep does not care. After the run the log moves to disk
    (``settle_timing_log``)."""
    if mode == "realtime" and os.path.isdir(ram_dir) and os.access(ram_dir, os.W_OK):
        for pid, moved in settle_orphan_timing_logs(ram_dir):
            who = f"process {pid}" if pid is not None else "an older hdfra"
            print(f"hdfra-hil: the timing log of an earlier real-time run ({who}, which ended "
                  f"before it could move its log out of RAM) is now {moved}", file=sys.stderr)
        # the writer's pid in the name: a later run can tell a dead run's log from a live one's
        return tempfile.mkdtemp(prefix=f"{TIMING_DIR_PREFIX}{os.getpid()}-", dir=ram_dir)
    return tempfile.mkdtemp(prefix=TIMING_DIR_PREFIX)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:             # someone else's live process
        return True
    return True


def settle_orphan_timing_logs(ram_dir: str = RAM_DIR, quiet_s: float = 60.0) -> list[tuple[int | None, str]]:
    """Real-time logs a killed run left in RAM (SIGKILL, a crash: the dead process could not
    move them) move to the temporary folder, like any finished run's: never deleted, they are
    what explains how that run ended. A folder whose writer is alive (a run going on now), or
    that changed in the last ``quiet_s``, is left alone. Returns (pid, new path) of each log
    moved (pid None: a folder named before the pid was in its name)."""
    moved = []
    now = time.time()
    try:
        names = os.listdir(ram_dir)
    except OSError:
        return moved
    for name in sorted(names):
        # hdfra-timing-<pid>-<random>; before the pid was in the name, hdfra-timing-<random>
        m = re.fullmatch(re.escape(TIMING_DIR_PREFIX) + r"(?:(\d+)-)?\w+", name)
        folder = os.path.join(ram_dir, name)
        if m is None or not os.path.isdir(folder):
            continue
        pid = int(m.group(1)) if m.group(1) else None
        if pid is not None and _pid_alive(pid):
            continue
        try:
            logs = [os.path.join(folder, n) for n in sorted(os.listdir(folder))]
            # and quiet for a while: a live run's writer (one in another pid namespace
            # sharing this RAM) touches its log every flush, and must not lose it to a move
            if any(now - os.stat(f).st_mtime < quiet_s for f in [folder, *logs]):
                continue
        except OSError:
            continue
        if not logs:
            with contextlib.suppress(OSError):
                os.rmdir(folder)
        for log in logs:
            new = settle_timing_log(log, ram_dir)
            if new != log:
                moved.append((pid, new))
    return moved


def settle_timing_log(path: str, ram_dir: str = RAM_DIR) -> str:
    """A run's own timing log, written in RAM while the run needed it there, moves to the
    ordinary temporary folder once the run is over: RAM is the machine's, and a campaign
    of real-time runs would hold ~0.8 MB of it per 10 s run until a restart. Returns where
    the log now is (where it was, if it cannot move: it is never lost)."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.dirname(folder) != os.path.abspath(ram_dir):
        return path
    try:
        dest = tempfile.mkdtemp(prefix=TIMING_DIR_PREFIX)
        if os.path.dirname(os.path.abspath(dest)) == os.path.abspath(ram_dir):   # TMPDIR is the RAM
            os.rmdir(dest)
            return path
        moved = shutil.move(path, os.path.join(dest, os.path.basename(path)))
    except OSError:
        return path
    with contextlib.suppress(OSError):
        os.rmdir(folder)
    return moved


def _raise_for_signal(name: str | None) -> None:
    """The loop stopped on a signal (safe state already commanded, log closed): leave the
    run the way Python's own handlers would, so every ``finally`` above (plant process
    stopped, files) runs and the exit code is the shell's: 130 for SIGINT, 143 for SIGTERM."""
    if name == "SIGINT":
        raise KeyboardInterrupt
    signo = getattr(signal, name or "SIGTERM", signal.SIGTERM)
    raise SystemExit(128 + int(signo))


def substeps_of_syncs(t: np.ndarray, counter: np.ndarray, h: float, wrap: int = 240) -> np.ndarray:
    """Real time: the controller's substep index of each SYNC the plant saw, from the
    plant's receive times ``t`` and the SYNC counters (1..wrap, = substep % wrap + 1).

    Time alone is not enough: the first SYNC can leave late (the loop's first wake-up
    on a loaded machine: 10-30 ms measured) while the loop then returns to its grid, so
    "time since the first SYNC" undercounts every later substep by that lateness, and
    the metrics would compare the arm with the reference that many ms off. The counter
    fixes the substep modulo ``wrap``; the time, good to far better than wrap/2 substeps,
    picks the turn."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return np.zeros(0, dtype=int)
    k_time = np.round((t - t[0]) / h).astype(np.int64)
    c = np.asarray(counter, dtype=np.int64) - 1
    offset = int(np.median((c - k_time) % wrap))          # the first SYNC's lateness, in substeps
    k = k_time + offset
    return k + ((c - k + wrap // 2) % wrap) - wrap // 2


def _metrics_from_truth(controller, scenario, ctrl_cfg, duration, transport, mode, table, truth, rec, node,
                        wall, bus_stats, schedule, timing) -> RunResult:
    h = ctrl_cfg.substep_s
    t_all = np.asarray(truth["t"])
    q = np.asarray(truth["q"])
    qd = np.asarray(truth["qd"])
    # truth row n is the plant at the n-th SYNC. Lockstep: SYNC n is substep n. Real time:
    # after an overrun the loop skips periods, so the substep of a row comes from its
    # SYNC's time and counter (the plant integrates against the wall clock)
    if mode == "lockstep":
        idx = np.arange(1, min(len(t_all), rec.n))
        k_of = idx.copy()
    else:
        k_all = substeps_of_syncs(t_all, np.asarray(truth["sync_counter"]), h)
        idx = np.nonzero((k_all >= 1) & (k_all < rec.n))[0]
        k_of = k_all[idx]
    t = k_of * h
    jitter = offsets = None
    if mode != "lockstep" and k_of.size:
        offsets = (k_of.copy(), grid_offsets(t_all[idx], k_of, h))
        jitter = sample_jitter_us(offsets[1])
    gamma = q[idx, :3]
    modal = q[idx, 3:5]
    k_of = np.clip(k_of, 0, table.shape[0] - 1)
    # each sample against the reference at the instant it was taken (its SYNC's offset
    # from the grid): a late SYNC is a timing error, the jitter figures report it
    gamma_d = table[k_of, :, 0] if offsets is None else reference_at(table, t + offsets[1], h)
    # the controller's command and diagnostics at the substep just before each sample
    k_cmd = np.clip(k_of - 1, 0, rec.n - 1)
    current = rec.current[k_cmd]
    diag = rec.diag[k_cmd]
    sl = diag_slices()
    acc = np.gradient(qd[:, :3], t_all, axis=0)[idx] if len(t_all) > 2 and np.all(np.diff(t_all) > 0) \
        else np.zeros_like(gamma)
    x3_true = acc - diag[:, sl["nu"]]
    res = _result(controller, scenario, ctrl_cfg, duration, transport, mode, t, gamma, gamma_d, current, diag,
                  x3_true, modal, np.asarray(truth.get("d_acc", np.zeros((len(t_all), 3))))[idx], wall,
                  int(node.status_any))
    load = schedule.report()
    bus_stats["load_1mbit"] = load.get("load_1mbit")
    res.summary["bus"] = bus_stats
    if timing is not None:
        res.summary["timing"] = timing
    if jitter is not None:
        res.summary["sampling"] = {"jitter_us": jitter}
    res.sync_offsets = offsets
    return res


def sample_jitter_us(offsets: np.ndarray) -> dict | None:
    """Real time: the figures of each SYNC sample's offset from the substep grid (the
    plant's receive times through ``grid_offsets``): the timing quality the tracking sees
    (docs/hil.md, "Sampling jitter"). None for < 10 samples."""
    return offset_stats_us(offsets) if len(offsets) >= 10 else None
