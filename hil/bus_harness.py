"""The controller against the simulated arm over a CAN bus (`--transport virtual|socketcan`).

virtual   the plant simulator runs in a thread of this process (python-can's virtual
          bus is in-process only), the controller node in the main thread;
socketcan the plant simulator runs as its own process (`hdfra-hil plant`), the
          controller in this one; both on a kernel interface (vcan0, can0).
lockstep  the node sends SYNC k, waits for the frames the schedule says answer it, steps
          the controller, sends the setpoints; the plant advances one substep per SYNC.
realtime  the node runs inside hdfra_rt.rt's fixed-step loop (absolute deadlines, timing
          log); the plant integrates against the wall clock.
Metrics come from the plant's ground truth, never from what the controller believes.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import uuid

import numpy as np

from hdfra_rt.can.bus import open_bus
from hdfra_rt.can.codec import ControllerCodec
from hdfra_rt.commissioning.sdo import commission
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.core.controllers import DIAG_SIZE, diag_slices, make_controller
from hdfra_rt.errors import DeviceError, UserError
from hdfra_rt.node import ControllerNode

from .closed_loop import RunResult, _result
from .plant.params import load_plant_params
from .plant_sim import PlantSimulator
from hdfra_rt.reference import reference_table

BOOT_TIMEOUT_S = 10.0


class _Recorder:
    """Per-substep log of the node's commands and diagnostics (preallocated)."""

    def __init__(self, n: int, progress=None):
        self.n = n
        self.progress = progress
        self.current = np.zeros((n, 3))
        self.diag = np.zeros((n, DIAG_SIZE))
        self.status = np.zeros(n, dtype=np.int64)

    def __call__(self, node) -> None:
        k = node.k
        if 0 <= k < self.n:
            self.current[k] = node.command_currents
            node.diag_into(self.diag[k])
            self.status[k] = node.last_status
            if self.progress is not None and k % 500 == 0:
                self.progress(k / self.n)


def _plant_process(spec: str, scenario, mode: str, seed: int, duration: float, truth_path: str,
                   plant_file: str | None, plant_set: list[str], ctrl_cfg) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "hil", "plant", "--bus", spec, "--mode", mode, "--scenario", scenario.name,
           "--seed", str(seed), "--duration", repr(duration), "--truth", truth_path,
           "--substeps", str(ctrl_cfg.substeps), "--major-period-ms", repr(ctrl_cfg.major_period_s * 1e3)]
    if plant_file:
        cmd += ["--plant", plant_file]
    for s in plant_set:
        cmd += ["--set", s]
    # the devices speak the controller's bus profile, with its node ids and SYNC counter
    bus_toml = os.path.join(os.path.dirname(truth_path), "bus.toml")
    with open(bus_toml, "w") as fh:
        fh.write(ctrl_cfg.bus.to_toml())
    cmd += ["--bus-profile", ctrl_cfg.bus.profile_name, "--config", bus_toml]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def run_bus(controller: str, scenario, *, transport: str = "virtual", mode: str = "lockstep",
            plant_params=None, ctrl_cfg=None, trajectory=None, duration_s=None, channel=None,
            capture=None, rt_priority=None, faults=None, progress=None, timing_log=None,
            plant_overrides: list[str] | None = None, supervise: bool = True,
            bus_profile=None) -> RunResult:
    plant_params = plant_params or load_plant_params()
    ctrl_cfg = ctrl_cfg or load_controller_config()
    duration = float(duration_s if duration_s is not None else scenario.duration_s)
    h = ctrl_cfg.substep_s
    n = int(round(duration / h))
    if transport == "virtual":
        spec = f"virtual:{channel or 'hdfra-' + uuid.uuid4().hex[:8]}"
    elif transport == "socketcan":
        spec = f"socketcan:{channel or 'vcan0'}"
    else:
        raise UserError(f"--transport {transport}: expected virtual or socketcan here")

    table = reference_table(trajectory or scenario.trajectory, duration + 2 * h, h)
    ctrl = make_controller(controller, ctrl_cfg)
    ctrl.set_reference(table, h)
    # the bus profile: --bus-profile, else the controller configuration's [bus] profile
    profile = ctrl_cfg.bus.profile(bus_profile)
    schedule = profile.schedule(ctrl_cfg.major_period_s, ctrl_cfg.substeps)
    codec = ControllerCodec(profile, bus=ctrl_cfg.bus)
    rec = _Recorder(n + 1, progress)

    sim = proc = None
    truth_path = None
    # the controller listens before the plant boots (the boot-up heartbeats are sent once);
    # it also hears the E-stop id where the profile has one (an external E-stop button
    # shares the safety id)
    extra = () if codec.estop_id is None else (codec.estop_id,)
    bus = open_bus(spec, rx_ids=tuple(codec.rx_ids) + extra, capture=capture)
    node_box: list = []
    injector = None
    if faults:
        from .faults import FaultInjector

        injector = FaultInjector(faults, scenario.seed, profile=profile, substep_s=h, major_substeps=ctrl_cfg.substeps,
                                 on_kill_controller=lambda: node_box and node_box[0].kill())
    # the plant: a thread here (virtual) or a process of its own (socketcan)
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
        truth_path = os.path.join(tempfile.mkdtemp(prefix="hdfra-truth-"), "truth.npz")
        proc = _plant_process(spec, scenario, mode, scenario.seed, duration + (h if mode == "lockstep" else 30.0),
                              truth_path,
                              getattr(plant_params, "source", None) if plant_params.source.endswith(".toml")
                              and "default_plant" not in plant_params.source else None,
                              plant_overrides or [], ctrl_cfg)
    node = ControllerNode(bus, ctrl, schedule, codec, on_substep=rec)
    node_box.append(node)
    from hdfra_rt.safety.supervisor import Supervisor

    supervisor = Supervisor(codec=codec, major_period_s=ctrl_cfg.major_period_s, substeps=ctrl_cfg.substeps,
                            current_limit_a=ctrl_cfg["limits.valve_current_max_a"])
    if supervise:               # off only for analysis runs (tests of the law under faults)
        node.attach_supervisor(supervisor)
    timing = None
    wall0 = time.perf_counter()
    try:
        try:
            # as deployed: every device checked and configured over SDO, then NMT START
            # (hdfra_rt.commissioning; the devices start with their EDS defaults)
            commission(bus, ctrl_cfg, profile, schedule=schedule,
                       boot_timeout_s=BOOT_TIMEOUT_S if transport == "virtual" else 300.0,
                       progress=lambda line: None)
            node.send_heartbeat()
        except DeviceError:
            if proc is not None and proc.poll() is not None:
                raise DeviceError(f"the plant process exited: {proc.stderr.read().strip()[-500:]}") from None
            raise
        node.lockstep = mode == "lockstep"
        # without injected faults no frame is lost: lockstep waits for every answer
        node.expect_losses = injector is not None
        node.lockstep_timeout_s = 2.0 if transport == "virtual" else 30.0
        node.burst_gap_s = 0.005      # a floor: the node adapts it to the machine's speed
        timing = _run_loop(node, ctrl_cfg, n, mode, rt_priority, timing_log, progress)
    finally:
        node.safe_stop()
        wall = time.perf_counter() - wall0
        bus_stats = node.bus_stats()
        bus_stats["adapter"] = bus.stats.as_dict()
        bus.shutdown()
        if sim is not None:
            sim.stop()
            sim.join(10.0)
        if proc is not None:
            try:
                proc.wait(60.0)
            except subprocess.TimeoutExpired:
                proc.terminate()
                proc.wait(10.0)
    if sim is not None and sim.error is not None:
        raise RuntimeError(f"the plant simulator failed: {type(sim.error).__name__}: {sim.error}") from sim.error
    truth = sim.ground_truth() if sim is not None else _load_truth(truth_path, proc)
    res = _metrics_from_truth(controller, scenario, ctrl_cfg, duration, transport, mode, table, truth, rec,
                              node, wall, bus_stats, schedule, timing)
    res.summary["bus_profile"] = profile.name
    res.summary["safety"] = supervisor.results()
    res.summary["faults"] = _fault_results(injector, supervisor, timing, h, truth, sim)
    return res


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
        err = proc.stderr.read() if proc is not None and proc.stderr else ""
        raise DeviceError(f"the plant process left no ground truth ({err.strip()[-300:]})")
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _run_loop(node, ctrl_cfg, n, mode, rt_priority, timing_log, progress) -> dict:
    """The node inside hdfra_rt.rt's loop: absolute deadlines on the monotonic clock
    (realtime) or a simulated clock that never sleeps (lockstep). Either way the run
    leaves a timing log; its figures are returned (wall-clock ones only mean something
    in realtime)."""
    from hdfra_rt.rt import loop as rtloop
    from hdfra_rt.rt.report import load_and_analyze
    from hdfra_rt.rt.rtsettings import RtSettings
    from hdfra_rt.rt.runtime import Runtime
    from hdfra_rt.rt.schedule import Schedule as RtSchedule

    path = timing_log or os.path.join(tempfile.mkdtemp(prefix="hdfra-timing-"), "run.htl")
    if os.path.dirname(path):
        os.makedirs(os.path.dirname(path), exist_ok=True)
    sched = RtSchedule(major_period_ns=int(round(ctrl_cfg.major_period_s * 1e9)), substeps=ctrl_cfg.substeps)
    settings = RtSettings(priority=rt_priority) if rt_priority else RtSettings()
    clock = rtloop.SimClock() if mode == "lockstep" else None
    rt = Runtime(sched, lambda _s: rtloop.PyWorkerAdapter(node), settings=settings, timing_log=path,
                 max_cycles=n, progress=False, clock=clock, install_signals=False)
    result = rt.run()
    if result.stop_reason != "done":
        raise UserError(f"the controller loop stopped early: {result.stop_reason}")
    _header, _records, figures = load_and_analyze(path)
    figures["log"] = path
    figures["clock"] = "simulated" if mode == "lockstep" else "monotonic"
    return figures


def _metrics_from_truth(controller, scenario, ctrl_cfg, duration, transport, mode, table, truth, rec, node,
                        wall, bus_stats, schedule, timing) -> RunResult:
    h = ctrl_cfg.substep_s
    t_all = np.asarray(truth["t"])
    q = np.asarray(truth["q"])
    qd = np.asarray(truth["qd"])
    # truth row n is the plant at the n-th SYNC. Lockstep: SYNC n is substep n. Real time:
    # after an overrun the loop skips periods, so the substep of a row comes from its
    # time since the first SYNC (the plant integrates against the wall clock)
    if mode == "lockstep":
        idx = np.arange(1, min(len(t_all), rec.n))
        k_of = idx.copy()
    else:
        k_all = np.round((t_all - t_all[0]) / h).astype(int)
        idx = np.nonzero((k_all >= 1) & (k_all < rec.n))[0]
        k_of = k_all[idx]
    t = k_of * h
    gamma = q[idx, :3]
    modal = q[idx, 3:5]
    k_of = np.clip(k_of, 0, table.shape[0] - 1)
    gamma_d = table[k_of, :, 0]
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
    return res
