"""The set of field devices around the plant: 3 valve amplifiers, 3 encoders, 3 pressure
nodes and the link-3 strain node, in one bus profile (``hdfra_rt.can.profile``: ``cia``,
the default, or ``hdfra-e2e``), on the bus schedule. Used by both transports:

* the CAN plant simulator (``hil.rig.plant_sim``): frames in (``on_frame``), frames out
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

``k`` is the schedule's substep index (on the bus: SYNC counter - 1 in hdfra-e2e). In a
profile whose process data are CiA 301 PDOs (``cia``), each device decides from its own
object dictionary (transmission type, SYNC start value, 0x1019) which SYNC its TPDO
answers, as a real device does; ``sync(k, ...)`` then stands for the SYNC the controller
sends in substep k (with its counter when the profile's SYNC carries one).

Commissioning without a bus: ``apply_plan(build_plan(...))`` performs the SDO transfers of
``hdfra_rt.commissioning.plan`` directly on the devices' object dictionaries (the same
checks and writes as over SDO); ``boot(start_operational=True)`` does it before NMT START,
so the direct transport runs devices configured as a commissioned bus would have them.

Knows nothing of the controller's internals (imports only the CAN contract and its
profile, the commissioning plan, the [bus] settings, the beam shapes and the plant's
parameters).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np

from firmware_model.canopen import CanopenNode
from firmware_model.encoder import EncoderConfig, EncoderNode
from firmware_model.od import abort_text
from firmware_model.pressure import PressureConfig, PressureNode
from firmware_model.signals import GaussianNoise, node_rng, signal_quant, value_table
from firmware_model.strain import StrainConfig, StrainNode, gauge_matrix
from firmware_model.valve import ValveConfig, ValveNode

JOINTS = ("J1", "J2", "J3")
TWO_PI = 2.0 * math.pi


@functools.lru_cache(maxsize=1)
def default_bus_settings():
    """The [bus] settings of the default controller configuration (what the controller
    would run with when nothing else is said)."""
    from hdfra_rt.config.controller import load_controller_config

    return load_controller_config().bus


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
    held between frames (NaN before the first frame), as the controller decodes it in the
    profile. Field names follow the controller's ``Measurement`` struct
    (hdfra_rt/io_types.pxd). ``t_*`` are the node times of the SYNCs the held values were
    sampled at. In ``cia``: joint angles from the position values with the [bus]
    resolution, offset and direction, the spool from the actual value, no actual current
    (NaN), and no status fields (0: status travels as EMCY)."""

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

    ``params``: the plant's ``PlantParams`` (spool travel, link-3 geometry; default file if
    None). ``profile``: a ``BusProfile`` as configured, or a profile name (None: the default
    profile), then set up by ``bus`` (node ids, SYNC counter). ``bus``: the controller's
    [bus] settings (``hdfra_rt.config.bus.BusSettings``; None: the default configuration's):
    what commissioning writes and how the controller converts what it decodes. ``seed``:
    noise seed (each node draws from ``SeedSequence([seed, node_id])``). ``schedule``: the
    profile's ``Schedule`` (default: of ``major_period_s``/``substeps``). ``eds``: EDS path
    per device kind, to run a device from another dictionary (tests). ``controller_view``:
    decode each TPDO as the controller would into ``measured`` (the direct transport);
    False where a controller on the bus decodes them (the CAN plant simulator).
    """

    def __init__(self, params=None, *, profile=None, bus=None, schedule=None, configs: DeviceConfigs | None = None,
                 seed: int = 0, major_period_s: float = 0.010, substeps: int = 10, eds: dict | None = None,
                 controller_view: bool = True):
        from hdfra_rt.can.codec import Codec
        from hdfra_rt.can.profile import BusProfile
        from hdfra_rt.core.beam import ModalShapes

        if params is None:
            from ..plant.params import load_plant_params

            params = load_plant_params()
        self.params = params
        self.bus = bus if bus is not None else default_bus_settings()
        # a name (None: the [bus] settings' profile) is set up as the settings say
        self.profile = profile if isinstance(profile, BusProfile) else self.bus.profile(profile)
        prof = self.profile
        self.db = prof.db
        self.schedule = schedule or prof.schedule(major_period_s, substeps)
        self.substep_s = float(self.schedule.substep_s)
        self.configs = configs or DeviceConfigs()
        self.seed = int(seed)
        ids = prof.node_ids()
        self.spool_max_m = float(params["hydraulics.spool_max_m"])
        shapes = ModalShapes.pinned_free(float(params["arm.link3_length_m"]))
        pos = np.asarray(self.configs.strain.gauge_positions_m, dtype=float)
        self.gauge_matrix = gauge_matrix(shapes.phi_dd(pos), float(params["arm.link3_half_depth_m"]))

        c = self.configs
        eds = eds or {}
        name = {(d.kind, d.joint): d.node for d in prof.devices.values()}
        self.valves = [ValveNode(name["valve", j + 1], prof, ids[name["valve", j + 1]], j, c.valve, self.spool_max_m,
                                 eds=eds.get("valve")) for j in range(3)]
        self.encoders = [EncoderNode(name["encoder", j + 1], prof, ids[name["encoder", j + 1]], j, c.encoder,
                                     eds=eds.get("encoder")) for j in range(3)]
        self.pressures = [PressureNode(name["pressure", j + 1], prof, ids[name["pressure", j + 1]], j, c.pressure,
                                       GaussianNoise(node_rng(self.seed, ids[name["pressure", j + 1]])),
                                       eds=eds.get("pressure")) for j in range(3)]
        strain = name["strain", 0]
        self.strain = StrainNode(strain, prof, ids[strain], self.gauge_matrix, c.strain,
                                 GaussianNoise(node_rng(self.seed, ids[strain])), eds=eds.get("strain"))
        self.nodes: list[CanopenNode] = sorted(
            [*self.valves, *self.encoders, *self.pressures, self.strain], key=lambda n: n.node_id)
        self.by_name = {n.name: n for n in self.nodes}
        self.mapped = all(n.mapped for n in self.nodes)
        if not self.mapped and any(n.mapped for n in self.nodes):
            raise ValueError(f"profile {prof.name}: either every device's process data are mapped PDOs or none")
        self.id_sync = self.nodes[0].id_sync
        self.sync_overflow = prof.sync_counter_overflow
        self._sync_codec = Codec(prof, node=self.valves[0].name)
        self.bad_syncs = 0
        for n in self.nodes:
            n.on_rx_change = self._rx_changed
        self._rx_changed()

        # the schedule: precomputed per substep of one hyperperiod (fixed frames), or the
        # order the TPDOs due in a substep are sent in (mapped PDOs: schedule order)
        self.hyperperiod = self.schedule.hyperperiod_substeps()
        if self.mapped:
            order = [e.message for e in self.schedule.entries]
            rank = {m: i for i, m in enumerate(order)}
            self._tpdo_order = tuple(sorted(self.nodes, key=lambda n: (rank.get(_tpdo_message(prof, n), len(order)),
                                                                        n.node_id)))
            self._init_mapped_measurement(Codec(prof, node=prof.controller_node))
        else:
            table = []
            for k in range(self.hyperperiod):
                row = []
                for msg in self.schedule.due(k, trigger="sync"):
                    node = self._tpdo_owner(msg)
                    if node is not None:
                        row.append(node)
                table.append(tuple(row))
            self._due = tuple(table)
            self.q_setpoint = [signal_quant(self.db, r.message, r.signal)
                               for r in (prof.require("valve.setpoint", joint=j + 1) for j in range(3))]
        self.control_words = self.valves[0].control_words
        self.measured = Measured()
        # mapped profiles: the controller's decode of each TPDO sent (``measured``,
        # ``SyncResult.fresh``), the direct transport's measurement. The bus simulator
        # goes without (its controller decodes the frames itself): 66 -> 56 us of the
        # devices' SYNC work, measured
        self.controller_view = bool(controller_view)
        self._currents = np.zeros(3)
        self._observed = None
        self._command_words = [self.control_words.code("DISABLED")] * 3
        self.booted = False

    def _tpdo_owner(self, message: str):
        for n in self.nodes:
            if isinstance(n, ValveNode) and n.msg_status == message:
                return n
            if not isinstance(n, ValveNode) and getattr(n, "msg", None) == message:
                return n
        return None

    def _rx_changed(self, node=None) -> None:
        self.consumers: dict[int, list[CanopenNode]] = {}
        for n in self.nodes:
            for fid in sorted(n.rx_ids()):
                self.consumers.setdefault(fid, []).append(n)
        self.rx_ids = tuple(sorted(self.consumers))

    def accepts(self, frame_id: int) -> bool:
        """A frame some device consumes (SYNC included)."""
        return frame_id in self.consumers

    # ------------------------------------------------------------------ lifecycle
    def boot(self, t: float = 0.0, *, start_operational: bool = False,
             initial_current_a: Sequence[float] | None = None, commission: bool | None = None) -> list:
        """Power on every node: boot-up heartbeats (returned), PRE_OPERATIONAL, valves
        DISABLED. ``start_operational`` (direct mode): commissioned (``commission``, default
        True: the profile's plan applied to the dictionaries, ``apply_plan``), then every
        node OPERATIONAL and every valve DEVICE_MODE_ACTIVE at once (watchdog armed from
        ``t``), with ``initial_current_a`` as actual current and latched setpoint (bumpless
        start at the rest state's hold currents)."""
        for n in self.nodes:
            n.boot(t)
        if commission or (commission is None and start_operational):
            self.apply_plan(self.plan())
        if start_operational:
            for n in self.nodes:
                n.start_operational(t)
            active = self.control_words.code("DEVICE_MODE_ACTIVE")
            for v in self.valves:
                cur = None if initial_current_a is None else float(initial_current_a[v.joint])
                v.amp.start_active(t, cur)
                v.last_control_word = active
                if cur is not None and v.full_scale_a > 0:
                    v.last_setpoint_raw = int(round(cur / v.full_scale_a * 16384.0))
            self._command_words = [active] * 3
        self.booted = True
        return self._collect([])

    def node(self, name: str) -> CanopenNode:
        return self.by_name[name]

    # ------------------------------------------------------------------ commissioning
    def plan(self) -> list:
        """The commissioning plan of this profile and [bus] settings
        (``hdfra_rt.commissioning.plan.build_plan``)."""
        from hdfra_rt.commissioning.plan import build_plan

        return build_plan(self.profile, self.bus, self.schedule)

    def apply_plan(self, steps, *, store: bool = False) -> list[tuple[object, object]]:
        """Perform the plan's SDO transfers directly on the object dictionaries (the same
        checks and writes as over SDO, no bus). Returns ``(step, value read or written)``
        per step; an abort or a failed check raises ``DeviceError`` naming the node, the
        object and the reason, as commissioning over the bus reports it. ``store``: the
        devices keep the result as their power-on values (as after a CiA 301 "store
        parameters"), so an NMT reset comes back commissioned."""
        from canopen.sdo import SdoAbortedError
        from hdfra_rt.errors import DeviceError

        done = []
        for st in steps:
            node = self.by_name[st.node]
            where = f"{st.node} (node 0x{st.node_id:02X}) 0x{st.index:04X} sub {st.sub}"
            try:
                if st.action == "write":
                    node.od.download(st.index, st.sub, st.encode())
                    done.append((st, st.value))
                    continue
                value = node.od.read(st.index, st.sub)
            except SdoAbortedError as exc:
                raise DeviceError(f"{where}: SDO abort 0x{exc.code:08X} ({abort_text(exc.code)})") from None
            if st.action == "check" and not _check_ok(st, value):
                raise DeviceError(f"{where}: {st.why}: read 0x{int(value):X}, expected "
                                  f"{'>= ' if st.compare == 'min' else ''}0x{st.value:X}"
                                  f"{' (low 16 bits)' if st.compare == 'profile' else ''}")
            done.append((st, value))
        if store:
            for n in self.nodes:
                n.store_parameters()
        return done

    def dictionaries(self) -> dict[str, dict]:
        """Every node's ``od.snapshot()`` (what a read of each object returns)."""
        return {n.name: n.od.snapshot() for n in self.nodes}

    # ------------------------------------------------------------------ inputs
    def on_frame(self, frame_id: int, data: bytes, t: float) -> list:
        """A frame from the controller (not SYNC: call ``on_sync``/``sync``). Returns the
        frames the event causes (EMCY, SDO responses, boot-up after an NMT reset)."""
        for n in self.consumers.get(frame_id, ()):
            n.on_frame(frame_id, data, t)
        return self._collect([])

    def set_setpoints(self, currents_a, t: float, k: int | None = None) -> None:
        """Direct mode: the setpoints (A) as the controller's frames deliver them (ignored
        by a valve that is not OPERATIONAL). Latched at the next ``sync``.

        hdfra-e2e: as a valid ValveSetpoints frame (quantised to the DBC's 10 uA, clamped
        to its range), every substep. cia: as the ValveCommandJx RPDO the controller sends
        in substep ``k`` (default: ``round(t / substep)``) when its schedule has it due:
        the fraction current / bus.valve_full_scale_current_a, quantised and clamped as the
        DBC's setpoint signal, with the control word last set."""
        if not self.mapped:
            for v in self.valves:
                if v.nmt.pdo_enabled:
                    q = self.q_setpoint[v.joint]
                    v.amp.receive_setpoint(q(float(currents_a[v.joint])), t)
            return
        if k is None:
            k = int(round(t / self.substep_s))
        due = [j for j, cmd in enumerate(self._commands) if self.schedule.is_due(cmd.message, k)]
        if due:
            self._send_commands(due, [float(c) for c in currents_a], t)

    def set_control_words(self, words, t: float) -> list:
        """Direct mode: control words (names of the DBC ControlWord table, or codes)."""
        if self.mapped:
            for j, w in enumerate(words):
                self._command_words[j] = self.control_words.code(w) if isinstance(w, str) else int(w)
            self._send_commands(range(3), None, t)
            return self._collect([])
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
        """The amplifiers' E-stop input (the E-stop frame of hdfra-e2e, a hardwired input
        otherwise): FAULT_DISABLED while active."""
        for v in self.valves:
            v.amp.estop(active, t, reason)
            v.emit(v.amp.emcy_out)
        return self._collect([])

    # ------------------------------------------------------------------ SYNC
    def sync_data(self, k: int) -> bytes:
        """The SYNC the controller sends in substep ``k`` (its counter when the profile's
        SYNC carries one: k % overflow + 1)."""
        return bytes((k % self.sync_overflow + 1,)) if self.sync_overflow else b""

    def on_sync(self, data: bytes, n: int, truth: PlantTruth, t: float) -> tuple["SyncResult", int]:
        """A SYNC frame from the bus (the ``n``-th the simulator received) at node time
        ``t``: (the devices' answer, the SYNC counter or 0 without one)."""
        if self.mapped:
            if len(data) != (1 if self.sync_overflow else 0):
                self.bad_syncs += 1              # not the profile's SYNC (each device decides)
            return self._sync_mapped(data, truth, t, True), (data[0] if len(data) >= 1 else 0)
        buf = self._sync_buf if hasattr(self, "_sync_buf") else np.zeros(1)
        self._sync_buf = buf
        if self._sync_codec.decode_values(self.id_sync, data, buf) == 0:
            counter = int(buf[0])
        else:
            self.bad_syncs += 1
            counter = n % 240 + 1
        return self.sync(counter - 1, truth, t), counter

    def sync(self, k: int, truth: PlantTruth, t: float, *, emit_frames: bool = True) -> SyncResult:
        """SYNC of substep ``k`` at node time ``t`` with the plant in state ``truth``."""
        if self.mapped:
            return self._sync_mapped(self.sync_data(k), truth, t, emit_frames)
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

    def _sync_mapped(self, data: bytes, truth: PlantTruth, t: float, emit_frames: bool) -> SyncResult:
        """CiA 301 SYNC: every device applies its own SYNC rules (see the module docstring)."""
        self.observe(truth)
        for n in self.nodes:
            n.timers(t)
            n.sync_counter(data, t)
        for v in self.valves:
            v.sync(t)
        pdos = []
        fresh = []
        for node in self._tpdo_order:
            if node.nmt.state == "OPERATIONAL" and (node.tpdo.on_sync(node.last_sync_counter)
                                                    or node.tpdo.on_timer(t)):
                self._send_tpdo(node, truth, t, pdos, fresh)
        return SyncResult(self._collect(pdos if emit_frames else []), tuple(fresh), self.measured)

    def _send_tpdo(self, node, truth: PlantTruth, t: float, pdos: list, fresh: list) -> None:
        if isinstance(node, PressureNode):
            node.publish(node.sample(truth.pa[node.joint], truth.pb[node.joint], t))
        elif isinstance(node, StrainNode):
            node.publish(node.sample(truth.q[3], truth.q[4], t))
        elif isinstance(node, EncoderNode):
            node.publish(node.sample(truth.q[node.joint], t))
        fid, data = node.tpdo_frame()
        pdos.append((fid, data))
        if self.controller_view:
            name = self._measure(fid, data, t)
            if name is not None:
                fresh.append(name)

    def observe(self, truth: PlantTruth) -> None:
        """The plant state the devices see between samples (SDO reads of the encoder
        position and the spool actual value): ``truth`` is read when asked, so it must be
        the object the caller updates in place."""
        if truth is not self._observed:
            self._observed = truth
            for n in (*self.encoders, *self.valves):
                n.watch(truth)

    @property
    def event_driven(self) -> bool:
        """Some device has an event-driven TPDO with its event timer running (then ``poll``
        needs the plant state)."""
        return self.mapped and any(n.tpdo.valid and n.tpdo.transmission_type >= 254 and n.tpdo.event_timer_ms > 0
                                   for n in self.nodes)

    def poll(self, t: float, truth: PlantTruth | None = None) -> list:
        """Timers between SYNCs (realtime mode): heartbeats, heartbeat consumer, watchdog,
        and (with ``truth``) event-driven TPDOs whose event timer elapsed."""
        for n in self.nodes:
            n.timers(t)
        for v in self.valves:
            v.tick(t)
        pdos: list = []
        if self.mapped and truth is not None:
            fresh: list = []
            for node in self._tpdo_order:
                if node.nmt.pdo_enabled and node.tpdo.on_timer(t):
                    self._send_tpdo(node, truth, t, pdos, fresh)
        return self._collect(pdos)

    def advance(self, dt: float) -> np.ndarray:
        """Current loops over the next ``dt``: the mean coil currents (A) the plant must
        hold over that interval (zero-order hold)."""
        out = self._currents
        for v in self.valves:
            out[v.joint] = v.amp.advance(dt)
        return out.copy()

    # ------------------------------------------------------------------ cia: the controller's view
    def _init_mapped_measurement(self, ctl) -> None:
        """What the controller decodes from each device TPDO, resolved from the roles."""
        prof = self.profile
        bus = self.bus
        self._ctl = ctl
        self._decode_buf = np.zeros(8)
        self._commands = [prof.require("valve.setpoint", joint=j + 1) for j in range(3)]
        self._command_words_ref = [prof.require("valve.control_word", joint=j + 1) for j in range(3)]
        self._q_setpoint = [signal_quant(self.db, r.message, r.signal) for r in self._commands]
        self._command_layout = []
        frames: dict[int, list] = {}        # one values list per frame: a shared RPDO has every valve's slot
        for sp, cw in zip(self._commands, self._command_words_ref):
            if sp.message != cw.message:
                raise ValueError(f"profile {prof.name}: setpoint and control word of a valve in one RPDO expected")
            names = ctl.signal_names(sp.message)
            fid = ctl.frame_id(sp.message)
            vals = frames.setdefault(fid, [0.0] * len(names))
            self._command_layout.append((fid, names.index(sp.signal), names.index(cw.signal), vals))
        full = float(bus["valve_full_scale_current_a"])
        self._full_scale_a = full
        cpr = float(bus["encoder_counts_per_rev"])
        self._enc = [(float(bus["encoder_offset_counts"][j]), float(bus["encoder_direction"][j]) * TWO_PI / cpr)
                     for j in range(3)]
        wiring: dict[int, list] = {}

        def add(role, field, slot, **kw):
            ref = prof.role(role, **kw)
            if ref is None:
                return
            fid = ctl.frame_id(ref.message)
            wiring.setdefault(fid, [ref.message, []])[1].append(
                (ctl.signal_names(ref.message).index(ref.signal), field, slot))

        for j in range(3):
            add("encoder.position", "pos", j, joint=j + 1)
            add("pressure.a", "pa", j, joint=j + 1)
            add("pressure.b", "pb", j, joint=j + 1)
            add("valve.status_word", "vstatus", j, joint=j + 1)
            add("valve.spool_position", "spool", j, joint=j + 1)
            add("valve.actual_current", "vcurrent", j, joint=j + 1)
        add("strain.gauge1", "strain", 0)
        add("strain.gauge2", "strain", 1)
        self._wiring = {fid: (name, tuple(w)) for fid, (name, w) in wiring.items()}

    def _measure(self, fid: int, data: bytes, t: float) -> str | None:
        """Decode a TPDO as the controller does; hold the values. Returns the message name
        when the controller would accept the frame (None: rejected, e.g. another mapping)."""
        w = self._wiring.get(fid)
        if w is None:
            return None
        buf = self._decode_buf
        if self._ctl.decode_values(fid, data, buf) != 0:
            return None
        m = self.measured
        for i, field, j in w[1]:
            x = float(buf[i])
            if field == "pos":
                off, rad_per_count = self._enc[j]
                x = x - off                          # the controller's rule (hdfra_rt.can.codec)
                if x >= 2147483648.0:
                    x -= 4294967296.0
                elif x < -2147483648.0:
                    x += 4294967296.0
                m.joint_pos_rad[j] = x * rad_per_count
                m.t_encoders[j] = t
            elif field == "pa":
                m.p_a_pa[j] = x
                m.t_pressures[j] = t
            elif field == "pb":
                m.p_b_pa[j] = x
            elif field == "strain":
                m.strain[j] = x
                m.t_strain = t
            elif field == "vstatus":
                m.valve_status[j] = int(x)
                m.t_valve_status[j] = t
            elif field == "spool":
                m.spool_pos_frac[j] = x
            elif field == "vcurrent":
                m.valve_current_a[j] = x
        return w[0]

    def _send_commands(self, joints, currents_a, t: float) -> None:
        """cia: the valve command RPDO(s) the controller would send for ``joints`` (each
        frame once, after every valve it carries has its slot: a shared RPDO holds all
        three). ``currents_a`` None: the setpoints last sent."""
        sent = []
        for j in joints:
            v = self.valves[j]
            if currents_a is None:
                frac = v.last_setpoint_raw / 16384.0
            else:
                frac = self._q_setpoint[j](currents_a[j] / self._full_scale_a)
            fid, i_sp, i_cw, vals = self._command_layout[j]
            vals[i_sp] = frac
            vals[i_cw] = self._command_words[j]
            if fid not in sent:
                sent.append(fid)
        for fid in sent:
            vals = next(lay[3] for lay in self._command_layout if lay[0] == fid)
            data = self._ctl.encode(fid, vals)
            for n in self.consumers.get(fid, ()):
                n.on_frame(fid, data, t)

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
            if n.tx_emcy or n.tx_hb or n.tx_sdo:
                n.take_tx(emcy, hb)
        if not emcy and not hb:
            return pdos
        return emcy + pdos + hb


def _tpdo_message(profile, node) -> str | None:
    for p in profile.pdos:
        if p.node == node.name and p.direction == "tpdo" and p.number == 1:
            return p.message
    return None


def _check_ok(step, value) -> bool:
    v = int(value)
    if step.compare == "min":
        return v >= step.value
    if step.compare == "profile":
        return (v & 0xFFFF) == step.value
    return v == step.value
