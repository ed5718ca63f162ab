"""The set of field devices around the plant: 3 valve amplifiers, 3 encoders, 3 pressure
nodes and the link-3 strain node, on the bus schedule. Used by both transports:

* the CAN plant simulator (``hil.plant_sim``): frames in (``on_frame``), frames out
  (``sync`` / ``poll``);
* the in-process direct transport (no CAN): ``set_setpoints`` in, ``sync(...,
  emit_frames=False).measured`` out -- the same device models, the same schedule, the
  same numbers (every measured value is the value the frame would carry, bit for bit).

Per substep k (SYNC at node time t_k), in this order::

    res = devices.sync(k, truth, t_k)   # latch setpoints received before this SYNC, run
                                        # timers/watchdogs, sample the sensors that the
                                        # schedule sends in substep k (sample-and-hold)
    i = devices.advance(dt)             # current loops over [t_k, t_k + dt] -> plant input
    plant.step(i, dt)
    ... controller reads res.measured, computes u ...
    devices.set_setpoints(u, t_k)       # takes effect at SYNC k+1 (synchronous RPDO)

``k`` is the schedule's substep index (on the bus: SYNC counter - 1). Knows nothing of
the controller's internals (imports only the CAN contract, the beam shapes and the
plant's parameters).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np

from firmware_model.canopen import CanopenNode
from firmware_model.encoder import EncoderConfig, EncoderNode
from firmware_model.pressure import PressureConfig, PressureNode
from firmware_model.signals import GaussianNoise, node_rng, signal_quant, value_table
from firmware_model.strain import StrainConfig, StrainNode, gauge_matrix
from firmware_model.valve import ValveConfig, ValveNode

JOINTS = ("J1", "J2", "J3")
_ENC, _PRES, _STRAIN, _VALVE = 0, 1, 2, 3


@dataclass(frozen=True)
class DeviceConfigs:
    """One config per device type (the three joints share it)."""

    valve: ValveConfig = field(default_factory=ValveConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    pressure: PressureConfig = field(default_factory=PressureConfig)
    strain: StrainConfig = field(default_factory=StrainConfig)


class PlantTruth:
    """The plant's true state at a SYNC: what the devices measure."""

    __slots__ = ("q", "qd", "pa", "pb", "spool_m")

    def __init__(self):
        self.q = np.zeros(5)          # gamma1..3 (rad), p1, p2 (modal coordinates)
        self.qd = np.zeros(5)
        self.pa = np.zeros(3)         # Pa
        self.pb = np.zeros(3)
        self.spool_m = np.zeros(3)    # m

    def read(self, sim) -> "PlantTruth":
        """Fill from a ``CompiledPlant``."""
        self.q[:] = sim.q
        self.qd[:] = sim.qd
        pa, pb = sim.pressures
        self.pa[:] = pa
        self.pb[:] = pb
        self.spool_m[:] = sim.spool
        return self

    @classmethod
    def from_sim(cls, sim) -> "PlantTruth":
        return cls().read(sim)


class Measured:
    """What the controller can know: the last value of every quantity sent on the bus,
    held between frames (NaN before the first frame). Field names follow the
    controller's ``Measurement`` struct (hdfra_rt/io_types.pxd). ``t_*`` are the node
    times of the SYNCs the held values were sampled at."""

    def __init__(self):
        nan = math.nan
        self.joint_pos_rad = np.full(3, nan)
        self.encoder_status = np.zeros(3, dtype=np.int64)
        self.p_a_pa = np.full(3, nan)
        self.p_b_pa = np.full(3, nan)
        self.pressure_status = np.zeros(3, dtype=np.int64)
        self.strain = np.full(2, nan)
        self.strain_status = 0
        self.valve_status = np.zeros(3, dtype=np.int64)   # CiA 408 status word (DBC codes)
        self.valve_current_a = np.full(3, nan)
        self.spool_pos_frac = np.full(3, nan)
        self.t_encoders = np.full(3, nan)
        self.t_pressures = np.full(3, nan)
        self.t_strain = nan
        self.t_valve_status = np.full(3, nan)

    def as_dict(self) -> dict:
        return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(self).items()}


class SyncResult(NamedTuple):
    frames: list            # [(frame_id, bytes)]: EMCY first, then TPDOs (schedule order), heartbeats
    fresh: tuple            # names of the TPDOs sent (values refreshed) in this substep
    measured: Measured      # the DeviceSet's (updated in place) measurement


class DeviceSet:
    """All devices of the arm, stepped together on SYNC (see the module docstring).

    ``params``: the plant's ``PlantParams`` (spool travel, link-3 geometry; default
    file if None). ``seed``: noise seed (each node draws from ``SeedSequence([seed,
    node_id])``). ``schedule``: ``hdfra_rt.can.schedule.Schedule`` (default schedule of
    ``major_period_s``/``substeps``).
    """

    def __init__(self, params=None, *, db=None, schedule=None, configs: DeviceConfigs | None = None,
                 seed: int = 0, major_period_s: float = 0.010, substeps: int = 10):
        from hdfra_rt.can.dbc import load_dbc, node_ids
        from hdfra_rt.can.schedule import default_schedule
        from hdfra_rt.core.beam import ModalShapes

        if params is None:
            from .plant.params import load_plant_params

            params = load_plant_params()
        self.params = params
        self.db = db or load_dbc()
        self.schedule = schedule or default_schedule(major_period_s, substeps, self.db)
        self.configs = configs or DeviceConfigs()
        self.seed = int(seed)
        ids = node_ids(self.db)
        self.spool_max_m = float(params["hydraulics.spool_max_m"])
        shapes = ModalShapes.pinned_free(float(params["arm.link3_length_m"]))
        pos = np.asarray(self.configs.strain.gauge_positions_m, dtype=float)
        self.gauge_matrix = gauge_matrix(shapes.phi_dd(pos), float(params["arm.link3_half_depth_m"]))

        c = self.configs
        self.valves = [ValveNode(f"Valve{j}", self.db, ids[f"Valve{j}"], i, c.valve, self.spool_max_m)
                       for i, j in enumerate(JOINTS)]
        self.encoders = [EncoderNode(f"Encoder{j}", self.db, ids[f"Encoder{j}"], i, c.encoder)
                         for i, j in enumerate(JOINTS)]
        self.pressures = [PressureNode(f"Pressure{j}", self.db, ids[f"Pressure{j}"], i, c.pressure,
                                       GaussianNoise(node_rng(self.seed, ids[f"Pressure{j}"])))
                          for i, j in enumerate(JOINTS)]
        self.strain = StrainNode("StrainL3", self.db, ids["StrainL3"], self.gauge_matrix, c.strain,
                                 GaussianNoise(node_rng(self.seed, ids["StrainL3"])))
        self.nodes: list[CanopenNode] = sorted(
            [*self.valves, *self.encoders, *self.pressures, self.strain], key=lambda n: n.node_id)
        self.by_name = {n.name: n for n in self.nodes}

        # frames the set consumes -> nodes that consume them
        self.consumers: dict[int, list[CanopenNode]] = {}
        for n in self.nodes:
            for fid in n.codec.rx_ids:
                self.consumers.setdefault(fid, []).append(n)
        self.id_sync = self.db.get_message_by_name("Sync").frame_id
        self.rx_ids = tuple(sorted(self.consumers))

        # the schedule, precomputed per substep of one hyperperiod
        self.hyperperiod = self.schedule.hyperperiod_substeps()
        table = []
        for k in range(self.hyperperiod):
            row = []
            for name in self.schedule.due(k, trigger="sync"):
                node = self._tpdo_owner(name)
                if node is not None:
                    row.append(node)
            table.append(tuple(row))
        self._due = tuple(table)

        self.q_setpoint = [signal_quant(self.db, "ValveSetpoints", f"Current{j}") for j in JOINTS]
        self.control_words = value_table(self.db, "ValveControlWords", "ControlWordJ1")
        self.nmt_commands = value_table(self.db, "Nmt", "Command")
        self.measured = Measured()
        self._currents = np.zeros(3)
        self.booted = False

    def _tpdo_owner(self, message: str):
        for n in self.nodes:
            if isinstance(n, ValveNode) and n.msg_status == message:
                return n
            if not isinstance(n, ValveNode) and getattr(n, "msg", None) == message:
                return n
        return None

    # ------------------------------------------------------------------ lifecycle
    def boot(self, t: float = 0.0, *, start_operational: bool = False,
             initial_current_a: Sequence[float] | None = None) -> list:
        """Power on every node: boot-up heartbeats (returned), PRE_OPERATIONAL, valves
        DISABLED. ``start_operational`` (direct mode): every node OPERATIONAL and every
        valve DEVICE_MODE_ACTIVE at once (watchdog armed from ``t``), with
        ``initial_current_a`` as actual current and latched setpoint (bumpless start at
        the rest state's hold currents)."""
        for n in self.nodes:
            n.boot(t)
        if start_operational:
            for n in self.nodes:
                n.start_operational(t)
            for v in self.valves:
                cur = None if initial_current_a is None else float(initial_current_a[v.joint])
                v.amp.start_active(t, cur)
        self.booted = True
        return self._collect([])

    def node(self, name: str) -> CanopenNode:
        return self.by_name[name]

    # ------------------------------------------------------------------ inputs
    def on_frame(self, frame_id: int, data: bytes, t: float) -> list:
        """A frame from the controller (not SYNC: call ``sync``). Returns the frames the
        event causes (EMCY, boot-up after an NMT reset)."""
        for n in self.consumers.get(frame_id, ()):
            n.on_frame(frame_id, data, t)
        return self._collect([])

    def set_setpoints(self, currents_a, t: float) -> None:
        """Direct mode: the setpoints as a valid ValveSetpoints frame would deliver them
        (quantised to the DBC's 10 uA, clamped to its range; ignored by a valve that is
        not OPERATIONAL). Latched at the next ``sync``."""
        for v in self.valves:
            if v.nmt.pdo_enabled:
                q = self.q_setpoint[v.joint]
                v.amp.receive_setpoint(q(float(currents_a[v.joint])), t)

    def set_control_words(self, words, t: float) -> list:
        """Direct mode: control words (names of the DBC ControlWord table, or codes)."""
        for v in self.valves:
            w = words[v.joint]
            name = w if isinstance(w, str) else self.control_words.name(int(w))
            if v.nmt.pdo_enabled and name is not None:
                v.amp.control_word(name, t)
                v.emit(v.amp.emcy_out)
        return self._collect([])

    def nmt(self, command: str, node_id: int = 0, t: float = 0.0) -> list:
        """Direct mode: an NMT command (DBC Nmt.Command name) to one node or all (0)."""
        for n in self.nodes:
            if node_id in (0, n.node_id):
                n.nmt_command(command, t)
        return self._collect([])

    def estop(self, active: bool, t: float, reason: int = 0) -> list:
        for v in self.valves:
            v.amp.estop(active, t, reason)
            v.emit(v.amp.emcy_out)
        return self._collect([])

    # ------------------------------------------------------------------ SYNC
    def sync(self, k: int, truth: PlantTruth, t: float, *, emit_frames: bool = True) -> SyncResult:
        """SYNC of substep ``k`` at node time ``t`` with the plant in state ``truth``."""
        m = self.measured
        for n in self.nodes:
            n.timers(t)
        for v in self.valves:
            v.sync(t)
        pdos = []
        fresh = []
        for node in self._due[k % self.hyperperiod]:
            if not node.nmt.pdo_enabled:
                continue
            if isinstance(node, PressureNode):
                j = node.joint
                vals = node.sample(truth.pa[j], truth.pb[j], t)
                m.pressure_status[j], m.p_a_pa[j], m.p_b_pa[j] = vals
                m.t_pressures[j] = t
                msg = node.msg
            elif isinstance(node, StrainNode):
                vals = node.sample(truth.q[3], truth.q[4], t)
                m.strain_status, m.strain[0], m.strain[1] = vals
                m.t_strain = t
                msg = node.msg
            elif isinstance(node, EncoderNode):
                j = node.joint
                vals = node.sample(truth.q[j], t)
                m.encoder_status[j], m.joint_pos_rad[j] = vals
                m.t_encoders[j] = t
                msg = node.msg
            else:
                j = node.joint
                vals = node.status_values(truth.spool_m[j])
                m.valve_status[j], m.valve_current_a[j], m.spool_pos_frac[j] = vals
                m.t_valve_status[j] = t
                msg = node.msg_status
            fresh.append(msg)
            if emit_frames:
                pdos.append(node.frame(vals))
        return SyncResult(self._collect(pdos), tuple(fresh), m)

    def poll(self, t: float) -> list:
        """Timers between SYNCs (realtime mode): heartbeats, heartbeat consumer, watchdog."""
        for n in self.nodes:
            n.timers(t)
        for v in self.valves:
            v.tick(t)
        return self._collect([])

    def advance(self, dt: float) -> np.ndarray:
        """Current loops over the next ``dt``: the mean coil currents (A) the plant must
        hold over that interval (zero-order hold)."""
        out = self._currents
        for v in self.valves:
            out[v.joint] = v.amp.advance(dt)
        return out.copy()

    # ------------------------------------------------------------------ state
    @property
    def valve_states(self) -> tuple[str, ...]:
        return tuple(v.amp.state for v in self.valves)

    @property
    def nmt_states(self) -> dict[str, str]:
        return {n.name: n.nmt.state for n in self.nodes}

    @property
    def actual_currents(self) -> np.ndarray:
        return np.array([v.amp.current_a for v in self.valves])

    @property
    def command_currents(self) -> np.ndarray:
        return np.array([v.amp.command_a for v in self.valves])

    @property
    def setpoints(self) -> np.ndarray:
        """Latched (effective) setpoints of the three amplifiers."""
        return np.array([v.amp.setpoint_a for v in self.valves])

    def emcy_log(self) -> list:
        """Every EMCY of every node, in time order: (t, node, code, register)."""
        rows = [(e.t, n.name, e.code, e.register) for n in self.nodes for e in n.emcy_log]
        return sorted(rows, key=lambda r: r[0])

    def _collect(self, pdos: list) -> list:
        emcy: list = []
        hb: list = []
        for n in self.nodes:
            if n.tx_emcy or n.tx_hb:
                n.take_tx(emcy, hb)
        if not emcy and not hb:
            return pdos
        return emcy + pdos + hb
