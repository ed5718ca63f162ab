"""The virtual-CAN plant simulator: the arm's physics and its field devices on a bus.

``PlantSimulator(bus, plant_params, scenario, mode, seed, bus_profile="cia")`` owns a
``Plant`` (hil/plant) and a ``DeviceSet`` (hil/rig/devices: firmware models of the 10 nodes in
the bus profile ``bus_profile``, a name or a configured ``BusProfile``) and talks to the
controller only through CAN frames (the profile's DBC under can_dbc/). The devices answer
SDO from power-on; in ``cia`` their process data flow once a master has commissioned them
(or at once with ``commissioned=True``: the plan applied at power-on, as if the devices
had stored it). The same class runs

* in a thread of the controller's process on python-can's in-process ``virtual`` bus
  (``start()`` / ``stop()`` / ``join()``), or
* in its own process on SocketCAN (``hdfra-hil plant --bus socketcan:vcan0``).

Run loop: wait for frames; NMT, SDO, control words, E-stop and the controller heartbeat
act on reception; setpoints are latched by the amplifiers at the next SYNC. On SYNC n
(hdfra-e2e: counter c, schedule substep k = c - 1; cia: each device applies its own
CiA 301 SYNC rules) at node time t_n:

1. (realtime) the plant is integrated up to t_n (wall clock) with the currents in force;
2. the devices run their timers, the amplifiers latch the setpoints received before this
   SYNC, the sensors due in substep k sample the plant at t_n, and the due frames are
   sent (EMCY first, then TPDOs in schedule order, then heartbeats);
3. the ground-truth row n is recorded (state at t_n, inputs applied from t_n);
4. (lockstep) the plant advances exactly one substep, [t_n, t_n + dt], with the
   amplifiers' mean currents over it and the scenario's disturbance held.

Lockstep: t_n = n * dt, whatever the wall clock: deterministic for a seed and as fast as
the computation (the simulator waits for SYNC). Realtime: t is the wall clock since
start; the plant also advances between SYNCs (to the exact time of each event), device timers
(heartbeats, heartbeat consumer, setpoint watchdog) run on the wall clock even without
SYNC. Lockstep ends when no SYNC arrives for ``sync_timeout_s`` (or at ``duration_s``);
realtime at ``duration_s`` or the same SYNC timeout.
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from typing import Sequence

import numpy as np

from .devices import DeviceConfigs, DeviceSet, PlantTruth

MODES = ("lockstep", "realtime")
#: a frame timestamp further back than this is taken for another clock (some adapters stamp
#: frames with their own timebase), not for a frame that waited this long
ARRIVAL_WINDOW_S = 0.05


class NominalScenario:
    """No disturbance, start at rest at ``gamma0`` (the fallback scenario)."""

    def __init__(self, name: str = "nominal", gamma0: Sequence[float] = (0.0, 0.0, 0.0),
                 duration_s: float | None = None):
        self.name = name
        self.gamma0 = tuple(float(g) for g in gamma0)
        self.duration_s = duration_s
        self._zero = np.zeros(3)

    def disturbance(self, t_s: float, k: int = 0):
        return self._zero, self._zero


def get_scenario(name: str, seed: int = 0):
    """``hil.scenarios.get_scenario(name, seed)`` when that module exists; otherwise the
    nominal scenario for "paper-nominal" / "paper-disturbed" (no disturbance)."""
    try:
        from ..scenarios import get_scenario as lookup
    except ImportError:
        lookup = None
    if lookup is not None:
        return lookup(name, seed)
    if name in ("paper-nominal", "paper-disturbed", "nominal"):
        return NominalScenario(name)
    from hdfra_rt.errors import UserError

    raise UserError(f"unknown scenario {name!r} (hil.scenarios not available: paper-nominal, paper-disturbed)")


class GroundTruth:
    """Preallocated per-SYNC ground truth (grows by doubling if a run outlasts it).

    Row n is SYNC n: the state at its time ``t`` and the inputs applied from it."""

    FIELDS = {
        "t": (),                 # s, node time of the SYNC
        "sync_counter": (),      # SYNC counter received (1..240)
        "q": (5,),               # gamma1..3 (rad), modal coordinates p1, p2 (m)
        "qd": (5,),
        "torque_nm": (3,),       # actuator torques (hydraulic) at t
        "current_a": (3,),       # actual coil currents at t
        "current_cmd_a": (3,),   # current-loop targets from t (state machine applied)
        "setpoint_a": (3,),      # setpoints latched at this SYNC (the controller's command)
        "d_acc": (3,),           # injected disturbance d (rad/s^2), held from t
        "d_torque_rate": (3,),   # injected disturbance d1 (N m/s), held from t
        "p_a_pa": (3,),
        "p_b_pa": (3,),
        "spool_m": (3,),
    }

    def __init__(self, capacity: int = 4096):
        self.n = 0
        self._alloc(max(16, int(capacity)))

    def _alloc(self, cap: int) -> None:
        old = getattr(self, "data", None)
        self.data = {k: np.zeros((cap, *shape), dtype=np.int64 if k == "sync_counter" else float)
                     for k, shape in self.FIELDS.items()}
        if old is not None:
            for k, v in old.items():
                self.data[k][: self.n] = v[: self.n]
        self.capacity = cap

    def row(self) -> int:
        if self.n >= self.capacity:
            self._alloc(2 * self.capacity)
        i = self.n
        self.n += 1
        return i

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: v[: self.n].copy() for k, v in self.data.items()}

    def save(self, path: str | os.PathLike, meta: dict | None = None) -> str:
        path = os.fspath(path)
        folder = os.path.dirname(path)
        if folder:
            os.makedirs(folder, exist_ok=True)
        arrays = self.arrays()
        arrays["meta_json"] = np.array(json.dumps(meta or {}, default=str))
        final = path if path.endswith(".npz") else path + ".npz"
        tmp = final[:-4] + ".tmp.npz"
        np.savez(tmp, **arrays)
        os.replace(tmp, final)
        return final


class PlantSimulator:
    """Physics + device models on a CAN bus. See the module docstring.

    ``bus``: a bus spec (``"virtual:hdfra"``, ``"socketcan:vcan0"``; opened here and
    closed at the end) or an open ``hdfra_rt.can.bus.CanBus`` (left open).
    ``scenario``: an object with ``disturbance(t_s, k) -> (d_acc[3], d_torque_rate[3])``
    and optionally ``gamma0`` (default zeros) and ``name``. ``bus_profile``: a profile name
    (None: the [bus] settings' profile, "cia" by default) or a configured ``BusProfile``;
    ``bus_settings``: the controller's [bus] settings (``BusSettings``; None: the default
    configuration's): node ids and SYNC counter of a named profile, and the commissioning
    plan applied at power-on when ``commissioned``.
    """

    def __init__(self, bus, plant_params=None, scenario=None, mode: str = "lockstep", seed: int = 0, *,
                 major_period_s: float = 0.010, substeps: int = 10, duration_s: float | None = None,
                 device_configs: DeviceConfigs | None = None, sync_timeout_s: float = 2.0,
                 start_timeout_s: float | None = None, record_frames: bool = True, capture=None,
                 truth_path: str | None = None, bus_profile=None, bus_settings=None, commissioned: bool = False,
                 injector=None):
        from hdfra_rt.can.bus import open_bus
        from hdfra_rt.errors import UserError

        from ..plant.model import Plant
        from ..plant.params import load_plant_params

        if mode not in MODES:
            raise UserError(f"mode {mode!r}: expected one of {MODES}")
        self.mode = mode
        self.seed = int(seed)
        self.params = plant_params or load_plant_params()
        self.scenario = scenario if scenario is not None else NominalScenario()
        self.plant = Plant(self.params)
        self.rest = self.plant.reset(tuple(getattr(self.scenario, "gamma0", (0.0, 0.0, 0.0))))
        self.sim = self.plant.sim
        self.h = float(self.sim.h)
        self.substep_s = float(major_period_s) / int(substeps)
        self.steps_per_substep = int(round(self.substep_s / self.h))
        if self.steps_per_substep < 1 or abs(self.steps_per_substep * self.h - self.substep_s) > 1e-9 * self.substep_s:
            raise UserError(f"substep {self.substep_s * 1e3:g} ms is not a multiple of the plant's "
                            f"integrator step {self.h * 1e3:g} ms")
        self.duration_s = duration_s
        self.sync_timeout_s = float(sync_timeout_s)
        self.start_timeout_s = start_timeout_s
        self.truth_path = truth_path
        self.devices = DeviceSet(self.params, profile=bus_profile, bus=bus_settings, configs=device_configs,
                                 seed=self.seed, major_period_s=major_period_s, substeps=int(substeps),
                                 controller_view=False)      # the controller on the bus decodes the frames
        self.profile = self.devices.profile
        self.commissioned = bool(commissioned)
        self.id_sync = self.devices.id_sync
        if isinstance(bus, str):
            self.bus = open_bus(bus, rx_ids=self.devices.rx_ids, capture=capture)
            self._own_bus = True
        else:
            self.bus = bus
            self._own_bus = False
        cap = int(math.ceil(duration_s / self.substep_s)) + 16 if duration_s else 16384
        self.truth = GroundTruth(cap)
        self.frame_log: list[tuple[int, int, bytes]] | None = [] if record_frames else None
        self._truth = PlantTruth()
        self.n_sync = 0                 # SYNCs processed
        self.frames_sent = 0
        self.frames_received = 0
        self._plant_steps = 0           # integrator steps done (lockstep bookkeeping)
        self._t_plant = 0.0             # node time the plant has been integrated to (realtime)
        self._t_dev = 0.0               # node time for asynchronous frames
        self._t0 = 0.0
        self._epoch_minus_mono = 0.0    # time.time() - time.monotonic(): frame timestamps -> node time
        self._t_loop0: float | None = None   # node time of the first SYNC (real time)
        # a plain flag, not a threading.Event: stop() runs in a signal handler (the plant
        # command's SIGTERM), which must take no lock -- a second SIGTERM arriving inside
        # Event.set() re-entered it and deadlocked on its condition's lock (docs/hil.md)
        self._stop_requested = False
        self.ready = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.end_reason = ""
        self.summary: dict = {}
        self._closed = False
        self.injector = injector        # hil.rig.faults.FaultInjector (None: no faults)

    # ------------------------------------------------------------------ threads
    def start(self) -> "PlantSimulator":
        """Run in a thread of this process (in-process buses such as ``virtual``).
        Returns once the devices have booted (boot-up heartbeats sent)."""
        self._thread = threading.Thread(target=self._run_guarded, name="hdfra-plant-sim", daemon=True)
        self._thread.start()
        self.ready.wait(10.0)
        return self

    def stop(self) -> None:
        """End the loop at its next check (from any thread, or a signal handler)."""
        self._stop_requested = True

    def join(self, timeout: float | None = None) -> dict:
        if self._thread is not None:
            self._thread.join(timeout)
        if self.error is not None:
            raise self.error
        return self.summary

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> "PlantSimulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        self.join(10.0)

    def _run_guarded(self) -> None:
        try:
            self.run()
        except BaseException as exc:  # noqa: BLE001 - reported by join()
            self.error = exc

    # ------------------------------------------------------------------ main loop
    def run(self) -> dict:
        """Run until stopped, the SYNC timeout, or the duration. Returns the summary."""
        wall0 = time.monotonic()
        self._t0 = wall0
        self._epoch_minus_mono = time.time() - time.monotonic()
        last_sync_wall: float | None = None
        lockstep = self.mode == "lockstep"
        frozen = None
        try:
            # power-up: a node that was off heard nothing; frames queued on the simulator's
            # bus before it started (boot probes of a controller waiting for it) are not
            # answered now, all at once
            while self._recv(0.0) is not None:
                pass
            boot = self.devices.boot(0.0)
            if self.commissioned:
                self.devices.apply_plan(self.devices.plan(), store=True)
            self.devices.observe(self._truth.read(self.sim))    # the plant at rest, for SDO reads
            self._send(boot)
            # in its own process: no collector pauses while it keeps pace with the wall
            # clock (as the controller's loop); as a thread beside the controller the
            # collector is the loop's to manage
            from hdfra_rt.rt.rtsettings import GcFrozen

            frozen = GcFrozen(not lockstep and threading.current_thread() is threading.main_thread())
            frozen.__enter__()
            self.ready.set()
            while not self._stop_requested:
                msg = self._recv(0.05 if lockstep else 0.0005)
                had_sync = False
                while msg is not None:
                    if self._handle(msg):
                        had_sync = True
                        if self._done():
                            break
                    msg = self._recv(0.0)
                now = time.monotonic()
                if had_sync:
                    last_sync_wall = now
                if not lockstep:
                    t = now - self._t0
                    # the plant is integrated to each frame's arrival (a SYNC samples it
                    # there); between frames only the device timers run, unless a device
                    # samples on its own timer or the SYNCs have stopped. Integrating ahead
                    # here would leave a SYNC that arrives meanwhile sampled late
                    event_driven = self.devices.event_driven
                    if event_driven or t - self._t_plant > 2.0 * self.substep_s:
                        self._advance_to(t)
                    self._t_dev = max(self._t_dev, t)
                    truth = self._truth.read(self.sim) if event_driven else None
                    self._send(self.devices.poll(t, truth))
                if self._done():
                    self.end_reason = "duration"
                    break
                if last_sync_wall is not None:
                    if now - last_sync_wall > self.sync_timeout_s:
                        self.end_reason = "sync timeout"
                        break
                elif self.start_timeout_s is not None and now - wall0 > self.start_timeout_s:
                    self.end_reason = "no SYNC"
                    break
            else:
                self.end_reason = self.end_reason or "stopped"
        finally:
            if frozen is not None:
                frozen.__exit__(None, None, None)
            self.summary = self._summary(time.monotonic() - wall0)
            self.close()
        return self.summary

    def _done(self) -> bool:
        if self.duration_s is None:
            return False
        if self.mode == "lockstep":
            return self.n_sync * self.substep_s >= self.duration_s - 1e-9
        return time.monotonic() - self._t0 >= self.duration_s

    def close(self) -> None:
        """Save the ground truth (if ``truth_path``) and release the bus. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.truth_path:
                self.save_truth(self.truth_path)
        finally:
            if self._own_bus:
                self.bus.shutdown()

    # ------------------------------------------------------------------ frames
    def _recv(self, timeout: float):
        """One accepted data frame (waiting up to ``timeout``), or None."""
        bus = self.bus
        try:
            msg = bus.bus.recv(timeout)
        except Exception as exc:  # noqa: BLE001 - a bus error is a counter, not a crash
            bus.stats.rx_errors += 1
            bus.stats.event("rx_error", f"{type(exc).__name__}: {exc}")
            return None
        if msg is None:
            return None
        if bus.capture is not None:
            try:
                bus.capture.write(msg)
            except Exception:  # noqa: BLE001
                bus.capture = None
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id \
                or not self.devices.accepts(msg.arbitration_id):
            bus.stats.rx_filtered += 1
            return None
        bus.stats.rx_frames += 1
        return msg

    def _handle(self, msg) -> bool:
        """Handle one frame; True if it was a SYNC."""
        self.frames_received += 1
        fid = msg.arbitration_id
        data = bytes(msg.data)
        if fid == self.id_sync:
            self._on_sync(data, self._arrival(msg) if self.mode == "realtime" else 0.0)
            return True
        if self.mode == "realtime":
            t = self._arrival(msg)
            self._advance_to(t)
            self._t_dev = max(self._t_dev, t)       # device timers never run backwards
        frames = self.devices.on_frame(fid, data, self._t_dev)
        if self.injector is not None and frames:
            frames = self.injector.filter_async(self._loop_time(self._t_dev), frames)
        self._send(frames)
        return False

    def _send(self, frames) -> None:
        if not frames:
            return
        n = self.n_sync - 1
        log = self.frame_log
        for fr in frames:
            if type(fr).__name__ == "ErrorFrame":
                import can

                ok = self.bus.send(can.Message(arbitration_id=fr.frame_id, data=fr.data, is_error_frame=True,
                                               is_extended_id=False))
                self.frames_sent += 1 if ok else 0
                continue
            fid, data = fr
            if self.bus.send_frame(fid, data):
                self.frames_sent += 1
            if log is not None:
                log.append((n, fid, data))

    # ------------------------------------------------------------------ SYNC
    def _arrival(self, msg) -> float:
        """Realtime: the node time a frame arrived (its receive timestamp: the kernel's on
        SocketCAN and unixcan, the sender's on ``virtual``), not when this loop read it;
        never before the time the plant has been integrated to, never after now."""
        now = time.monotonic() - self._t0
        ts = getattr(msg, "timestamp", 0.0)
        if not ts:
            return now
        t = ts - self._epoch_minus_mono - self._t0
        if not now - ARRIVAL_WINDOW_S <= t <= now + 1e-3:
            return now          # not the host's clock (an adapter's own timebase): the read time
        return min(max(t, self._t_plant), now)

    def _on_sync(self, data: bytes, t_arrival: float) -> None:
        n = self.n_sync
        sim = self.sim
        if self.mode == "lockstep":
            t = n * self.substep_s
        else:
            t = t_arrival
            self._advance_to(t)
            if self._t_loop0 is None:
                self._t_loop0 = t
        # the plant is sampled at the SYNC's arrival; the device timers, which a poll may
        # have run a little later already, never run backwards
        t_dev = max(self._t_dev, t) if self.mode == "realtime" else t
        self._t_dev = t_dev
        # faults and the disturbance run on the loop's time: from its first SYNC (in real
        # time the plant starts before commissioning, which takes about a second)
        tl = self._loop_time(t)
        truth = self._truth.read(sim)
        devices = self.devices
        inj = self.injector
        if inj is not None:
            inj.before_sync(n, tl, devices)
        res, counter = devices.on_sync(data, n, truth, t_dev)
        self.n_sync = n + 1
        self._send(inj.on_sync(n, tl, res.frames, devices) if inj is not None else res.frames)
        d_acc, d_rate = self.scenario.disturbance(tl, n)
        sim.set_disturbance(d_acc, d_rate)
        self._record(t, counter, truth, d_acc, d_rate)
        if self.mode == "lockstep":
            sim.step(devices.advance(self.substep_s), self.substep_s)
            self._plant_steps += self.steps_per_substep

    def _loop_time(self, t: float) -> float:
        """Node time ``t`` on the loop's clock (lockstep: the same)."""
        return t - self._t_loop0 if self._t_loop0 is not None else t

    def _advance_to(self, t: float) -> None:
        """Realtime: integrate up to node time ``t`` exactly (whole integrator steps and
        a shorter last one): a sensor samples when the SYNC arrives, not on the
        integrator's grid (docs/model.md, "Real-time sampling")."""
        dt = t - self._t_plant
        if dt > 0.0:
            self.sim.advance(self.devices.advance(dt), dt)
            self._t_plant = t

    def _record(self, t: float, counter: int, truth: PlantTruth, d_acc, d_rate) -> None:
        i = self.truth.row()
        d = self.truth.data
        dev = self.devices
        d["t"][i] = t
        d["sync_counter"][i] = counter
        d["q"][i] = truth.q
        d["qd"][i] = truth.qd
        d["torque_nm"][i] = self.sim.actuator_outputs()["torque_nm"]
        for v in dev.valves:
            j = v.joint
            d["current_a"][i, j] = v.amp.current_a
            d["current_cmd_a"][i, j] = v.amp.command_a
            d["setpoint_a"][i, j] = v.amp.setpoint_a
        d["d_acc"][i] = d_acc
        d["d_torque_rate"][i] = d_rate
        d["p_a_pa"][i] = truth.pa
        d["p_b_pa"][i] = truth.pb
        d["spool_m"][i] = truth.spool_m

    # ------------------------------------------------------------------ results
    def ground_truth(self) -> dict[str, np.ndarray]:
        """Per-SYNC ground truth arrays (see ``GroundTruth.FIELDS``)."""
        return self.truth.arrays()

    def meta(self) -> dict:
        return {
            "mode": self.mode, "seed": self.seed, "substep_s": self.substep_s,
            "bus_profile": self.profile.describe(), "commissioned": self.commissioned,
            "scenario": getattr(self.scenario, "name", type(self.scenario).__name__),
            "gamma0": list(getattr(self.scenario, "gamma0", (0.0, 0.0, 0.0))),
            "plant_file": getattr(self.params, "source", ""),
            "hold_current_a": self.rest.hold_current_a.tolist(),
            "syncs": self.n_sync, "end_reason": self.end_reason,
        }

    def save_truth(self, path: str | os.PathLike) -> str:
        return self.truth.save(path, self.meta())

    def _summary(self, wall_s: float) -> dict:
        return {
            "mode": self.mode, "bus_profile": self.profile.name, "end_reason": self.end_reason,
            "syncs": self.n_sync,
            "sim_time_s": self.n_sync * self.substep_s if self.mode == "lockstep" else self._t_plant,
            "wall_s": wall_s, "frames_sent": self.frames_sent, "frames_received": self.frames_received,
            "bad_syncs": self.devices.bad_syncs, "valve_states": list(self.devices.valve_states),
            "emcy": len(self.devices.emcy_log()), "bus": self.bus.stats.as_dict(),
        }
