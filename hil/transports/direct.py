"""In-process closed loop: the controller around the plant, no bus (`--transport direct`).

Per substep k (the same order as on the bus in lockstep):
  1. the sensors sample the plant at t_k (sample-and-hold on the bus schedule's substeps,
     quantised like the devices);
  2. the controller computes its setpoints from that measurement;
  3. the valve amplifiers apply the setpoint received during substep k-1 (synchronous
     RPDO semantics), through their current loop, and the plant advances to t_{k+1}.
Ground truth is recorded every substep for the metrics.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hdfra_rt.config.controller import ControllerConfig, load_controller_config
from hdfra_rt.errors import UserError
from hdfra_rt.core.controllers import DIAG_SIZE, diag_slices, make_controller
from hdfra_rt.io_types_py import (FRESH_ENC_J1, FRESH_ENCODERS, FRESH_PRES_J1, FRESH_PRESSURES,
                                  FRESH_STRAIN_L3, FRESH_STRAINS, FRESH_VALVE_J1)

from ..metrics import disturbance_error_ratio, reference_at, tracking_metrics
from ..plant.model import Plant
from ..plant.params import PlantParams, load_plant_params
from ..scenarios import Scenario
from hdfra_rt.reference import reference_table

SETTLE_S = 1.0


@dataclass
class SensorModel:
    """Sample-and-hold sensors on the default bus schedule (see hdfra_rt/can/schedule.py):
    pressures on even substeps, strains on odd ones, encoders once per major cycle at
    substep 1; quantised at the DBC resolutions; pressure/strain noise seeded."""

    substeps: int = 10
    counts_per_rev: int = 2**20
    pressure_lsb_pa: float = 500.0
    pressure_noise_pa: float = 2000.0
    strain_lsb: float = 1e-7
    strain_noise: float = 2e-8
    gauge_positions_m: tuple[float, float] = (0.6, 3.0)
    half_depth_m: float = 0.1
    seed: int = 0
    ideal: bool = False          # every quantity every substep, unquantised (analysis only)
    encoder_every: int = 0       # substeps between encoder samples (0: once per major cycle)
    encoder_phase: int = 1
    pressure_every: int = 2
    pressure_phase: int = 0
    strain_every: int = 2
    strain_phase: int = 1

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed + 7919)
        self.pos = np.zeros(3)
        self.pa = np.zeros(3)
        self.pb = np.zeros(3)
        self.strain = np.zeros(2)

    def attach(self, plant: Plant) -> None:
        from hdfra_rt.core.beam import ModalShapes

        shapes = ModalShapes.pinned_free(plant.params["arm.link3_length_m"])
        self.curv = self.half_depth_m * shapes.phi_dd(np.asarray(self.gauge_positions_m)).T   # (2 gauges, 2 modes)

    def sample(self, plant: Plant, k: int) -> int:
        sim = plant.sim
        fresh = 0
        q = sim.q
        pa, pb = sim.pressures
        if self.ideal:
            self.pos[:] = q[:3]
            self.pa[:], self.pb[:] = pa, pb
            self.strain[:] = self.curv @ q[3:5]
            return FRESH_ENCODERS | FRESH_PRESSURES | FRESH_STRAINS
        enc_every = self.encoder_every or self.substeps
        if k % enc_every == self.encoder_phase % enc_every:
            lsb = 2 * math.pi / self.counts_per_rev
            self.pos[:] = np.round(q[:3] / lsb) * lsb
            fresh |= FRESH_ENCODERS
        if k % self.pressure_every == self.pressure_phase % self.pressure_every:
            n = self.rng.normal(0.0, self.pressure_noise_pa, size=6)
            self.pa[:] = np.round((pa + n[:3]) / self.pressure_lsb_pa) * self.pressure_lsb_pa
            self.pb[:] = np.round((pb + n[3:]) / self.pressure_lsb_pa) * self.pressure_lsb_pa
            fresh |= FRESH_PRESSURES
        if k % self.strain_every == self.strain_phase % self.strain_every:
            n = self.rng.normal(0.0, self.strain_noise, size=2)
            self.strain[:] = np.round((self.curv @ q[3:5] + n) / self.strain_lsb) * self.strain_lsb
            fresh |= FRESH_STRAINS
        return fresh


@dataclass
class ValveAmplifiers:
    """Synchronous setpoints and a first-order current loop (tau 1 ms), clamped."""

    substep_s: float
    tau_s: float = 0.001
    limit_a: float = 0.1
    pending: np.ndarray = field(default_factory=lambda: np.zeros(3))
    actual: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def on_sync(self) -> np.ndarray:
        """At SYNC: the setpoint received in the last substep takes effect; returns the
        mean actual current over the coming substep (exact for the first-order loop)."""
        target = np.clip(self.pending, -self.limit_a, self.limit_a)
        a = math.exp(-self.substep_s / self.tau_s)
        start = self.actual.copy()
        self.actual = target + (start - target) * a
        # average of the exponential approach over the interval
        return target + (start - target) * (1 - a) * self.tau_s / self.substep_s


@dataclass
class RunResult:
    summary: dict
    t: np.ndarray
    gamma: np.ndarray
    gamma_d: np.ndarray
    current: np.ndarray
    diag: np.ndarray
    x3_true: np.ndarray
    modal: np.ndarray
    d_acc: np.ndarray
    status: np.ndarray | None = None      # controller status bits per substep (direct transport)
    # real time: (substep k, offset of its SYNC's sample from the grid, s) per plant sample
    sync_offsets: tuple | None = None


FRAME_BITS = {
    **{f"EncoderJ{j + 1}": FRESH_ENC_J1 << j for j in range(3)},
    **{f"PressureJ{j + 1}": FRESH_PRES_J1 << j for j in range(3)},
    "StrainL3": FRESH_STRAIN_L3,
    **{f"ValveStatusJ{j + 1}": FRESH_VALVE_J1 << j for j in range(3)},
}
FRESH_GROUPS = (
    (FRESH_ENCODERS, ("EncoderJ1", "EncoderJ2", "EncoderJ3")),
    (FRESH_PRESSURES, ("PressureJ1", "PressureJ2", "PressureJ3")),
    (FRESH_STRAINS, ("StrainL3",)),
)


def fresh_mask_of(fresh_frames) -> int:
    """Freshness bits from the names of the TPDOs sent in a substep, as the codec sets
    them: one bit per frame, and a group bit when all frames of its group arrived."""
    mask = 0
    for name in fresh_frames:
        mask |= FRAME_BITS.get(name, 0)
    for bit, names in FRESH_GROUPS:
        if all(n in fresh_frames for n in names):
            mask |= bit
    return mask


#: the bus profile whose devices the compiled direct loop models; on the others (cia, cia-shared:
#: CiA 301 mapped PDOs) run_direct takes the Python device models and says so
#: (``engine.fallback_reason``). Campaigns and the direct bench run on this profile.
COMPILED_BUS_PROFILE = "hdfra-e2e"


def compiled_config(config_file=None, overrides: dict | None = None):
    """The controller configuration with the compiled direct loop's bus profile (unless the
    overrides name another: ``bus.profile``)."""
    over = dict(overrides or {})
    if not any(k in over for k in ("bus.profile", "controller.bus.profile")):
        over["bus.profile"] = COMPILED_BUS_PROFILE
    return load_controller_config(config_file, over)


def run_direct(controller_name: str, scenario: Scenario, plant_params: PlantParams | None = None,
               ctrl_cfg: ControllerConfig | None = None, trajectory=None, duration_s: float | None = None,
               progress: Callable[[float], None] | None = None, device_configs=None, faults=None,
               engine: str = "auto") -> RunResult:
    """The controller around the plant in-process, through the same device models and bus
    schedule as the HIL rig (hil.rig.devices.DeviceSet), without frames.

    ``engine``: "compiled" runs the substeps in hil.transports.direct_loop (the device
    models' per-substep work in C), "python" steps the DeviceSet objects, "auto" takes the
    compiled loop unless it cannot run the case (another plant class, a device-level
    fault): then the Python path, and the summary's ``engine.fallback_reason`` says why.
    ``faults``: ``drop`` (loss of device TPDOs, hil.transports.loss), the device-level
    kinds of hil.rig.faults and ``sync-jitter`` (Python path only); the others need a bus
    transport."""
    from ..rig.devices import DeviceSet
    from ..rig.faults import sync_lateness

    if engine not in ENGINES:
        raise UserError(f"engine {engine!r}: expected one of {', '.join(ENGINES)}")
    plant_params = plant_params or load_plant_params()
    ctrl_cfg = ctrl_cfg or load_controller_config()
    duration = float(duration_s if duration_s is not None else scenario.duration_s)
    h = ctrl_cfg.substep_s
    n = int(round(duration / h))
    fault_list = direct_faults(faults, ctrl_cfg.bus.profile())
    plant = Plant(plant_params)
    rest = plant.reset(scenario.gamma0)
    # the devices in the controller's bus profile, configured as its commissioning plan
    # says (boot(start_operational=True) applies the plan to their dictionaries)
    devices = DeviceSet(plant_params, bus=ctrl_cfg.bus, configs=device_configs, seed=scenario.seed,
                        major_period_s=ctrl_cfg.major_period_s, substeps=ctrl_cfg.substeps)
    devices.boot(0.0, start_operational=True, initial_current_a=rest.hold_current_a)

    table = reference_table(trajectory or scenario.trajectory, duration + 2 * h, h)
    ctrl = make_controller(controller_name, ctrl_cfg)
    ctrl.set_reference(table, h)

    drops = [f for f in fault_list if f.kind == "drop"]
    loss = None
    if drops:
        from .loss import TpdoLoss, tpdo_count

        loss = TpdoLoss(drops, scenario.seed, tpdo_count(devices, n), devices.db)
    lateness = sync_lateness(fault_list, scenario.seed, n, h)
    if lateness is not None and not hasattr(plant.sim, "advance"):
        raise UserError(f"--fault sync-jitter: the plant {type(plant.sim).__name__} cannot step to an arbitrary time")
    if engine == "python":
        reason = "the Python path was requested"
    else:
        from .direct_loop import unsupported_reason

        reason = unsupported_reason(devices, plant.sim, ctrl, fault_list)
        if reason is not None and engine == "compiled":
            raise UserError(f"the compiled direct loop cannot run this case: {reason}")
    out = _Outputs(n)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    if reason is None:
        injector = None
        status_any = _steps_compiled(devices, plant, ctrl, scenario, h, n, loss, out, progress)
    else:
        injector = _device_injector(fault_list, scenario.seed, h, ctrl_cfg.substeps, devices.profile)
        status_any = _steps_python(devices, plant, ctrl, scenario, h, n, loss, injector, out, progress,
                                   None if lateness is None else lateness[0])
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    t = np.arange(1, n + 1) * h
    # row k is the plant at SYNC k + 1, which sync-jitter takes late: the reference at that
    # instant (hil.metrics.reference_at)
    gamma_d = table[1:n + 1, :, 0] if lateness is None else reference_at(table, t + lateness[0][1:n + 1], h)
    res = _result(controller_name, scenario, ctrl_cfg, duration, "direct", "lockstep", t, out.gamma, gamma_d,
                  out.current, out.diag, out.x3_true, out.modal, out.d_acc, wall, status_any)
    res.status = out.status
    res.summary["cpu_s"] = cpu               # the loop's process CPU time (wall_s on a shared machine varies more)
    res.summary["engine"] = {"name": "compiled" if reason is None else "python",
                             "fallback_reason": None if engine == "python" else reason}
    if fault_list:
        res.summary["faults"] = (loss.records() if loss is not None else []) + \
            (injector.records() if injector is not None else []) + \
            ([lateness[1]] if lateness is not None else [])
    return res


ENGINES = ("auto", "compiled", "python")


def direct_faults(faults, profile=None) -> list:
    """The faults the direct transport can inject (``drop`` and the device-level kinds),
    parsed; any other kind is a user error naming it."""
    from ..rig.faults import DEVICE_KINDS, TIMING_KINDS, parse_fault

    out = [parse_fault(f, profile) if isinstance(f, str) else f for f in faults or ()]
    for f in out:
        if f.kind != "drop" and f.kind not in DEVICE_KINDS + TIMING_KINDS:
            raise UserError(f"--fault {f.spec!r}: {f.kind} needs a bus transport (--transport virtual); "
                            f"direct supports drop, {', '.join(DEVICE_KINDS + TIMING_KINDS)}")
    return out


def _device_injector(faults, seed, h, substeps, profile=None):
    from ..rig.faults import DEVICE_KINDS, FaultInjector

    device = [f for f in faults if f.kind in DEVICE_KINDS]
    return FaultInjector(device, seed, profile=profile, substep_s=h, major_substeps=substeps) if device else None


class _Outputs:
    """The per-substep records of a direct run (preallocated)."""

    def __init__(self, n: int):
        self.gamma = np.zeros((n, 3))
        self.current = np.zeros((n, 3))
        self.diag = np.zeros((n, DIAG_SIZE))
        self.x3_true = np.zeros((n, 3))
        self.modal = np.zeros((n, 2))
        self.d_acc = np.zeros((n, 3))
        self.status = np.zeros(n, dtype=np.intc)


#: the Measured fields each device TPDO refreshes (what the controller holds of it)
_TPDO_FIELDS = {
    **{f"EncoderJ{j + 1}": (j, ("joint_pos_rad", "encoder_status")) for j in range(3)},
    **{f"PressureJ{j + 1}": (j, ("p_a_pa", "p_b_pa", "pressure_status")) for j in range(3)},
    **{f"ValveStatusJ{j + 1}": (j, ("valve_status", "valve_current_a", "spool_pos_frac")) for j in range(3)},
}


def _hold(view, measured, frames) -> None:
    """Copy into the controller's view the values the received ``frames`` carry."""
    for name in frames:
        if name == "StrainL3":
            view.strain[:] = measured.strain
            view.strain_status = measured.strain_status
            continue
        j, fields = _TPDO_FIELDS[name]
        for f in fields:
            getattr(view, f)[j] = getattr(measured, f)[j]


def _steps_python(devices, plant, ctrl, scenario, h, n, loss, injector, out, progress, lateness=None) -> int:
    """The reference path: the DeviceSet's Python device models, one call per substep.

    ``lateness[k]``: SYNC k is taken that late (s; ``sync-jitter``): the plant and the
    valves' current loops run h + lateness[k+1] - lateness[k] from one SYNC to the next, so
    the devices sample and the valves latch late, while the controller counts substeps."""
    from ..rig.devices import Measured, PlantTruth
    from .loss import SLOT_OF

    truth = PlantTruth()
    view = Measured() if loss is not None else None
    cur = np.zeros(3)
    sl = diag_slices()
    sim = plant.sim
    status_any = 0
    k_active = -1
    for k in range(n):
        if injector is not None:
            injector.before_sync(k, k * h, devices)
        res = devices.sync(k, truth.read(sim), k * h, emit_frames=False)
        if injector is not None:
            injector.on_sync(k, k * h, [], devices)
        frames = res.fresh
        m = res.measured
        if view is not None:
            frames = tuple(name for name in frames if loss.keep(SLOT_OF[name], k * h))
            _hold(view, m, frames)
            m = view
        fresh = fresh_mask_of(frames)
        if k_active < 0 and np.all(np.isfinite(m.joint_pos_rad)) and np.all(np.isfinite(m.p_a_pa)) \
                and np.all(np.isfinite(m.strain)):
            # every quantity has been sampled once: activate (bumpless) on this substep
            ctrl.activate({"joint_pos_rad": m.joint_pos_rad, "p_a_pa": m.p_a_pa, "p_b_pa": m.p_b_pa,
                           "strain": m.strain, "fresh_mask": fresh}, k)
            k_active = k
        if k_active >= 0:
            st = ctrl.step_arrays(m.joint_pos_rad, m.p_a_pa, m.p_b_pa, m.strain, fresh, cur, None,
                                  0.0 if lateness is None else float(lateness[k]))
            status_any |= st
            out.status[k] = st
            ctrl.diag_into(out.diag[k])
        else:
            cur[:] = devices.setpoints          # not active yet: hold what the valves hold
        dt = h if lateness is None else h + lateness[k + 1] - lateness[k]
        i_eff = devices.advance(dt)
        d_acc, d_rate = scenario.disturbance(k * h, k)
        sim.set_disturbance(d_acc, d_rate)
        # true SRS lumped disturbance: actual joint acceleration minus the commanded one
        acc_true = sim.derivative(sim.get_state(), i_eff)[5:8]
        out.x3_true[k] = acc_true - out.diag[k, sl["nu"]]
        if lateness is None:
            sim.step(i_eff, h)
        else:
            sim.advance(i_eff, dt)
        devices.set_setpoints(cur, k * h)
        out.gamma[k] = sim.q[:3]
        out.modal[k] = sim.q[3:5]
        out.current[k] = cur
        out.d_acc[k] = d_acc
        if progress and k % 500 == 0:
            progress(k / n)
    return status_any


def _steps_compiled(devices, plant, ctrl, scenario, h, n, loss, out, progress) -> int:
    """The same substeps in hil.transports.direct_loop, in chunks (progress between them);
    the controller is activated from Python when the loop asks for it."""
    from .direct_loop import DirectLoop

    if hasattr(scenario, "disturbance_table"):
        dist = scenario.disturbance_table(n, h)
    else:
        dist = np.array([np.concatenate(scenario.disturbance(k * h, k)) for k in range(n)]).reshape(n, 6)
    loop = DirectLoop(devices, plant.sim, ctrl, h, n, dist, loss, out.gamma, out.modal, out.current, out.diag,
                      out.x3_true, out.d_acc, out.status)
    k_end = 0
    while k_end < n:
        k_end = min(n, k_end + 2000)
        while loop.run(k_end) == "activate":
            ctrl.activate(loop.measurement(), loop.k)
            loop.activated()
        if progress:
            progress(k_end / n)
    if loss is not None:
        used, dropped = loop.loss_counts()
        loss.used[:] = used
        loss.dropped[:] = dropped
    return loop.status_any


def _result(controller_name, scenario, ctrl_cfg, duration, transport, mode, t, gamma, gamma_d, current,
            diag, x3_true, modal, d_acc_log, wall, status_any) -> RunResult:
    metrics = tracking_metrics(t, gamma, gamma_d, current, SETTLE_S)
    summary = {
        "controller": controller_name,
        "scenario": scenario.name,
        "transport": transport,
        "mode": mode,
        "duration_s": duration,
        "major_period_s": ctrl_cfg.major_period_s,
        "substeps": ctrl_cfg.substeps,
        "seed": scenario.seed,
        "metrics": metrics,
        "observer": {},
        "wall_s": wall,
        "controller_status_bits": int(status_any),
    }
    if controller_name == "cc":
        # compare t >= 1 s, both low-passed at 5 Hz: the slow (SRS) time scale of the
        # singular perturbation (docs/control.md); the estimate is held between SRS steps
        h = t[1] - t[0]
        est = diag[:, diag_slices()["x3_hat"]]
        summary["observer"] = {
            "disturbance_error_ratio": disturbance_error_ratio(t, est, x3_true, SETTLE_S, band_hz=5.0, dt=h),
            "disturbance_error_ratio_unfiltered": disturbance_error_ratio(t, est, x3_true, SETTLE_S),
            "band_hz": 5.0,
        }
    return RunResult(summary, t, gamma, gamma_d, current, diag, x3_true, modal, d_acc_log)
