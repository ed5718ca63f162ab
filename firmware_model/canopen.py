"""Common CANopen (CiA 301) behaviour of every device node, and the thin adapter base.

Pure parts (no bus, no DBC):

* ``Nmt`` -- the NMT slave state machine: power-on -> BOOT_UP (initialisation, the
  boot-up heartbeat is sent) -> PRE_OPERATIONAL; START, STOP, ENTER_PRE_OPERATIONAL,
  RESET_NODE, RESET_COMMUNICATION. PDOs only in OPERATIONAL; EMCY in PRE_OPERATIONAL and
  OPERATIONAL; heartbeat in every state; NMT always.
* ``HeartbeatProducer`` -- a drift-free timer (``next += period``).
* ``HeartbeatConsumer`` -- monitors another node's heartbeat; armed by the first one
  received (CiA 301), expires once per loss.
* ``Emcy`` -- one emergency record (DBC table names, not codes).

Adapter (``CanopenNode``): one device node of a bus profile (``hdfra_rt.can.profile``),
with its own compiled ``Codec`` of that profile (E2E state per node and message where the
profile protects its frames, as a real receiver keeps it), its object dictionary and SDO
server (``firmware_model.od``: loaded from its EDS), NMT handling, heartbeat production and
consumption, EMCY encoding, and the SYNC rules of CiA 301. Every message and signal is
found by its role in the profile, never by name. Device adapters (valve, encoder,
pressure, strain) subclass it. Times are the node's clock in seconds, passed in by the
caller (lockstep: the SYNC time; realtime: the wall clock), so every model is
deterministic.

What the object dictionary sets (written by SDO, or by commissioning without a bus, or
from the device's configuration at power-on): heartbeat producer time 0x1017, consumer
0x1016 sub 1 (producer node id, ms), error behaviour 0x1029 sub 1 (0: PRE_OPERATIONAL on
a heartbeat loss, 1: no change, 2: STOPPED), SYNC counter overflow 0x1019 (profiles whose
process data the CiA 301 mapping defines; the E2E firmware's SYNC always carries its
counter). 0x1001 (error register) is the OR of the registers of the errors signalled by
EMCY and not yet reset. NMT RESET_COMMUNICATION restores the communication objects
(0x1000..0x1FFF) to their power-on values, RESET_NODE every object but those the device
keeps in non-volatile memory (``retained``).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

from canopen.sdo import SdoAbortedError

from .od import ABORT_DEVICE_STATE, ABORT_RANGE, DeviceDictionary
from .signals import value_table

#: tolerance of timer comparisons (times are sums of float substeps)
EPS_S = 1e-9

NMT_STATES = ("BOOT_UP", "PRE_OPERATIONAL", "OPERATIONAL", "STOPPED")
NMT_COMMANDS = ("START", "STOP", "ENTER_PRE_OPERATIONAL", "RESET_NODE", "RESET_COMMUNICATION")


@dataclass(frozen=True)
class NodeConfig:
    """CANopen parameters every node has."""

    heartbeat_period_s: float = 0.1          # producer heartbeat time (0x1017), 0 = off
    heartbeat_consumer_timeout_s: float = 0.0  # of the controller's heartbeat (0x1016), 0 = off


class Transition(NamedTuple):
    t: float
    old: str
    new: str
    cause: str


class Emcy(NamedTuple):
    """An emergency: ``code`` and ``register`` are names of the DBC tables EmcyErrorCode
    and EmcyErrorRegister; ``mfr_code``/``mfr_data`` the manufacturer-specific bytes."""

    t: float
    code: str
    register: str
    mfr_code: int = 0
    mfr_data: int = 0


class Nmt:
    """CiA 301 NMT slave state machine (pure)."""

    def __init__(self):
        self.state = "BOOT_UP"
        self.transitions: deque[Transition] = deque(maxlen=64)

    def _go(self, new: str, cause: str, t: float) -> None:
        if new != self.state:
            self.transitions.append(Transition(t, self.state, new, cause))
            self.state = new

    def boot(self, t: float = 0.0) -> None:
        """End of initialisation: the boot-up message is sent, then PRE_OPERATIONAL."""
        self.state = "BOOT_UP"
        self._go("PRE_OPERATIONAL", "boot-up", t)

    def command(self, cmd: str, t: float = 0.0) -> str | None:
        """Apply an NMT command. Returns ``cmd`` for the two resets (the caller resets
        the application / communication and calls ``boot``), else None."""
        s = self.state
        if cmd == "START":
            if s in ("PRE_OPERATIONAL", "STOPPED"):
                self._go("OPERATIONAL", cmd, t)
        elif cmd == "STOP":
            if s in ("PRE_OPERATIONAL", "OPERATIONAL"):
                self._go("STOPPED", cmd, t)
        elif cmd == "ENTER_PRE_OPERATIONAL":
            if s in ("OPERATIONAL", "STOPPED"):
                self._go("PRE_OPERATIONAL", cmd, t)
        elif cmd in ("RESET_NODE", "RESET_COMMUNICATION"):
            self._go("BOOT_UP", cmd, t)
            return cmd
        return None

    def heartbeat_lost(self, t: float, behaviour: int = 0) -> None:
        """Error behaviour 0x1029 sub 1: 0 (default) an OPERATIONAL node goes
        PRE_OPERATIONAL, 1 no change, 2 STOPPED."""
        if behaviour == 0 and self.state == "OPERATIONAL":
            self._go("PRE_OPERATIONAL", "heartbeat timeout", t)
        elif behaviour == 2 and self.state in ("PRE_OPERATIONAL", "OPERATIONAL"):
            self._go("STOPPED", "heartbeat timeout", t)

    @property
    def pdo_enabled(self) -> bool:
        return self.state == "OPERATIONAL"

    @property
    def emcy_enabled(self) -> bool:
        return self.state in ("PRE_OPERATIONAL", "OPERATIONAL")


class HeartbeatProducer:
    """Heartbeat every ``period_s`` of node time after ``start`` (no drift; after a
    stall it resumes one period after the late beat instead of bursting)."""

    __slots__ = ("period_s", "next_t")

    def __init__(self, period_s: float):
        self.period_s = float(period_s)
        self.next_t = math.inf

    def start(self, t: float) -> None:
        self.next_t = t + self.period_s if self.period_s > 0 else math.inf

    def due(self, t: float) -> bool:
        if t + EPS_S < self.next_t:
            return False
        self.next_t += self.period_s
        if self.next_t <= t + EPS_S:
            self.next_t = t + self.period_s
        return True


class HeartbeatConsumer:
    """Monitors one producer; inactive until its first heartbeat (CiA 301)."""

    __slots__ = ("timeout_s", "last_t", "expired")

    def __init__(self, timeout_s: float):
        self.timeout_s = float(timeout_s)
        self.last_t: float | None = None
        self.expired = False

    @property
    def armed(self) -> bool:
        return self.timeout_s > 0 and self.last_t is not None

    def feed(self, t: float) -> bool:
        """A heartbeat arrived; True if this ends an expiry."""
        was = self.expired
        self.last_t = t
        self.expired = False
        return was

    def check(self, t: float) -> bool:
        """True once, at the first check at or after ``last + timeout``."""
        if self.expired or not self.armed:
            return False
        if t - self.last_t + EPS_S >= self.timeout_s:
            self.expired = True
            return True
        return False

    def reset(self) -> None:
        self.last_t = None
        self.expired = False


#: PDO communication and mapping objects (absent in firmware with fixed process data)
PDO_OBJECTS = range(0x1400, 0x1C00)
COMMUNICATION_OBJECTS = range(0x1000, 0x2000)


class CanopenNode:
    """Adapter base: one device node of a bus profile. Subclasses set ``kind`` (their EDS)
    and implement the application (``setup_dictionary``, ``configure_from_dictionary``,
    ``reset_application``, ``on_pdo``, ``on_estop_frame``, ``on_nmt_state``,
    ``on_heartbeat_lost``/``on_heartbeat_back``).

    ``mapped``: the profile maps this node's process data with CiA 301 PDOs (its [pdo]
    table names the node): TPDOs and RPDOs are built from the object dictionary and sent by
    the SYNC rules of 0x1800; otherwise the firmware's frames are fixed and follow the
    profile's schedule (the E2E firmware).

    Outgoing frames are queued as ``(frame_id, data)`` in ``tx_emcy`` (EMCY), ``tx_sdo``
    (SDO responses) and ``tx_hb`` (heartbeats, boot-up); the owner
    (``hil.rig.devices.DeviceSet``) collects them with ``take_tx()``. Process data (TPDOs) are
    built by the subclasses on request.
    """

    kind = ""
    retained: tuple[int, ...] = ()

    def __init__(self, name: str, profile, node_id: int, config: NodeConfig, *, eds=None):
        from hdfra_rt.can.codec import Codec
        from hdfra_rt.can.profile import load_profile

        prof = load_profile(profile)
        if name not in prof.devices:
            raise ValueError(f"{name} is not a device of bus profile {prof.name}")
        self.profile = prof
        self.name = name
        self.node_id = int(node_id)
        self.cfg = config
        self.db = prof.db
        self.codec = Codec(prof, node=name)
        self.nmt = Nmt()
        self.hb = HeartbeatProducer(config.heartbeat_period_s)
        self.hb_consumer = HeartbeatConsumer(config.heartbeat_consumer_timeout_s)
        c = self.codec
        hb = prof.require("heartbeat.state", node=name)
        code = prof.require("emcy.code", node=name)
        reg = prof.require("emcy.register", node=name)
        cmd, nid = prof.require("nmt.command"), prof.require("nmt.node_id")
        self.msg_hb = hb.message
        self.msg_emcy = code.message
        self.id_hb = c.frame_id(self.msg_hb)
        self.id_emcy = c.frame_id(self.msg_emcy)
        self.id_nmt = c.frame_id(cmd.message)
        self.nmt_signals = (cmd.signal, nid.signal)
        self.id_sync = c.frame_id(prof.require("sync").message)
        estop = prof.role("estop.active")
        self.id_estop = c.frame_id(estop.message) if estop is not None else -1
        ids = prof.node_ids()
        self.controller_id = ids.get(prof.controller_node, 1)
        self.id_hb_controller = c.frame_id(prof.require("heartbeat.state", node=prof.controller_node).message)
        self.id_sdo_rx = c.frame_id(prof.require("sdo.request", node=name).message)
        self.id_sdo_tx = c.frame_id(prof.require("sdo.response", node=name).message)
        self._heartbeat_ids = {nid_: c.frame_id(prof.require("heartbeat.state", node=n).message)
                               for n, nid_ in ids.items()}
        self.nmt_states = value_table(self.db, hb.message, hb.signal)
        self.nmt_commands = value_table(self.db, cmd.message, cmd.signal)
        self.emcy_codes = value_table(self.db, code.message, code.signal)
        self.emcy_registers = value_table(self.db, reg.message, reg.signal)
        names = c.signal_names(self.msg_emcy)
        self._emcy_slots = (names.index(code.signal), names.index(reg.signal),
                            *[i for i, n in enumerate(names) if n not in (code.signal, reg.signal)])
        for s in NMT_STATES:
            self.nmt_states.code(s)              # the DBC must know every state we use
        self.mapped = any(p.node == name for p in prof.pdos)
        self.tx_emcy: list[tuple[int, bytes]] = []
        self.tx_hb: list[tuple[int, bytes]] = []
        self.tx_sdo: list[tuple[int, bytes]] = []
        self.emcy_log: deque[Emcy] = deque(maxlen=256)
        self.rejected_frames = 0
        self.errors: dict[str, str] = {}         # active EMCY code -> register (table names)
        self.now = 0.0                           # node time of the last event seen
        self.sync_overflow = prof.sync_counter_overflow if not self.mapped else 0
        self.comm_error_behaviour = 0
        self.sync_length_errors = 0
        self.last_sync_counter: int | None = None
        self._sync_length_bad = False
        self.id_hb_consumed = self.id_hb_controller
        self.on_rx_change = None                 # owner's hook: the ids this node consumes changed
        self._rx_extra: set[int] = set()
        self.od = DeviceDictionary(self.kind, self.node_id, eds=eds, hidden=self._hidden,
                                   cob_rx=self.id_sdo_rx, cob_tx=self.id_sdo_tx)
        self._setup_communication()
        self.setup_dictionary()
        self.store_configuration()
        self._power_on = {i: dict(subs) for i, subs in self.od.node.data_store.items()}
        self.configure_from_dictionary()
        self.rx_changed()

    # ------------------------------------------------------------------ dictionary
    def _hidden(self, index: int) -> bool:
        return not self.mapped and index in PDO_OBJECTS

    def _setup_communication(self) -> None:
        od = self.od
        od.live(0x1001, 0, self.error_register)
        od.on_write(0x1017, apply=lambda sub, v: self._set_heartbeat_period(v))
        od.on_write(0x1016, apply=lambda sub, v: sub == 1 and self._set_consumer(v))
        od.on_write(0x1029, apply=lambda sub, v: sub == 1 and setattr(self, "comm_error_behaviour", int(v)))
        od.on_write(0x1005, check=self._check_sync_cob)
        if self.mapped:
            od.on_write(0x1019, check=_refuse_one, apply=lambda sub, v: setattr(self, "sync_overflow", int(v)))
        else:
            od.live(0x1019, 0, lambda: self.sync_overflow)
            od.on_write(0x1019, check=_fixed)

    def _check_sync_cob(self, sub: int, value) -> None:
        if (value & 0x7FF) != self.id_sync or value & (1 << 30) or value & (1 << 29):
            raise SdoAbortedError(ABORT_RANGE)       # a SYNC consumer on the profile's SYNC id

    def setup_dictionary(self) -> None:
        """Subclasses: live values, write actions and checks, PDOs."""

    def store_configuration(self) -> None:
        """The device's configuration as stored parameters (power-on values): the EDS
        defaults equal the default configuration's."""
        od = self.od
        od.store(0x1017, 0, int(round(self.cfg.heartbeat_period_s * 1000)))
        ms = int(round(self.cfg.heartbeat_consumer_timeout_s * 1000))
        od.store(0x1016, 1, (self.controller_id << 16) | ms if ms > 0 else 0)

    def configure_from_dictionary(self) -> None:
        """Push the dictionary's values into the model (power-on, after a reset)."""
        od = self.od
        self._set_heartbeat_period(od.value(0x1017, 0))
        self._set_consumer(od.value(0x1016, 1))
        self.comm_error_behaviour = int(od.value(0x1029, 1))
        if self.mapped:
            self.sync_overflow = int(od.value(0x1019, 0))

    def store_parameters(self) -> None:
        """The present values become the power-on values (CiA 301 0x1010 "save")."""
        self._power_on = {i: dict(subs) for i, subs in self.od.node.data_store.items()}

    def _restore(self, indices) -> None:
        store = self.od.node.data_store
        for index in [i for i in store if i in indices and i not in self.retained]:
            del store[index]
        for index, subs in self._power_on.items():
            if index in indices and index not in self.retained:
                store[index] = dict(subs)
        self.configure_from_dictionary()

    def _set_heartbeat_period(self, ms) -> None:
        period = int(ms) * 1e-3
        if period != self.hb.period_s:
            self.hb.period_s = period
            self.hb.start(self.now)

    def _set_consumer(self, value) -> None:
        value = int(value)
        producer, ms = (value >> 16) & 0xFF, value & 0xFFFF
        fid = self._heartbeat_ids.get(producer, 0x700 + producer) if ms else self.id_hb_consumed
        if ms * 1e-3 != self.hb_consumer.timeout_s or fid != self.id_hb_consumed:
            self.hb_consumer.timeout_s = ms * 1e-3
            self.hb_consumer.reset()
            old, self.id_hb_consumed = self.id_hb_consumed, fid
            if fid != old:
                self.rx_changed()

    def error_register(self) -> int:
        reg = 0
        for name in self.errors.values():
            reg |= self.emcy_registers.code(name)
        return reg

    # ------------------------------------------------------------------ lifecycle
    def boot(self, t: float) -> None:
        """Power-on or reset: initialise, send the boot-up heartbeat, PRE_OPERATIONAL."""
        self.now = t
        self.reset_application(t)
        self._reset_communication()
        self._boot_up(t)

    def _boot_up(self, t: float) -> None:
        self.nmt.boot(t)
        self.tx_hb.append((self.id_hb, self.codec.encode(self.msg_hb, (self.nmt_states.code("BOOT_UP"),))))
        self.hb.start(t)

    def _reset_communication(self) -> None:
        self.codec.reset_e2e()
        self.hb_consumer.reset()
        self._sync_length_bad = False

    def start_operational(self, t: float) -> None:
        """Direct mode: skip the NMT sequence (as if NMT START had been received)."""
        self.nmt_command("START", t)

    def on_start(self, t: float) -> None:
        """Entered OPERATIONAL: synchronous TPDOs count SYNCs from here."""
        tpdo = getattr(self, "tpdo", None)
        if tpdo is not None:
            tpdo.restart(t)

    # ------------------------------------------------------------------ TPDO (mapped profiles)
    def tpdo_due(self, counter: int | None, t: float) -> bool:
        """This SYNC (counter or None) makes TPDO1 due, or its event timer elapsed."""
        if not self.nmt.pdo_enabled:
            return False
        tpdo = self.tpdo
        return tpdo.on_sync(counter) or tpdo.on_timer(t)

    def tpdo_frame(self) -> tuple[int, bytes]:
        """TPDO1 from its mapping: (COB-ID, data)."""
        return (self.tpdo.cob_id, self.tpdo.pack())

    # ------------------------------------------------------------------ receive
    def rx_ids(self) -> set[int]:
        """Every frame id this node consumes (SYNC included)."""
        return set(self.codec.rx_ids) | self._rx_extra

    def pdo_rx_ids(self) -> set[int]:
        return set()

    def rx_changed(self) -> None:
        """The ids this node consumes changed (a COB-ID or the consumed heartbeat)."""
        self._rx_extra = {self.id_sync, self.id_sdo_rx, self.id_hb_consumed} | self.pdo_rx_ids()
        if self.on_rx_change is not None:
            self.on_rx_change(self)

    def on_frame(self, frame_id: int, data: bytes, t: float) -> None:
        """A frame from the bus (not SYNC: see ``sync_counter``; ids the node does not
        consume are ignored)."""
        self.now = t
        if frame_id not in self._rx_extra and not self.codec.consumes(frame_id):
            return
        if frame_id == self.id_nmt:
            d = self.codec.decode(frame_id, data)
            if d.status:
                self.rejected_frames += 1
                return
            node = int(d.values[self.nmt_signals[1]])
            if node in (0, self.node_id):
                cmd = self.nmt_commands.name(int(d.values[self.nmt_signals[0]]))
                if cmd is not None:
                    self.nmt_command(cmd, t)
            return
        if frame_id == self.id_hb_consumed:
            if self.hb_consumer.timeout_s <= 0:
                return
            if self.codec.consumes(frame_id):
                if self.codec.decode(frame_id, data).status:
                    self.rejected_frames += 1
                    return
            elif len(data) != 1:
                self.rejected_frames += 1
                return
            if self.hb_consumer.feed(t):
                self.on_heartbeat_back(t)
            return
        if frame_id == self.id_sdo_rx:
            if self.nmt.state != "STOPPED":          # CiA 301: no SDO in STOPPED
                for resp in self.od.request(bytes(data), t):
                    self.tx_sdo.append((self.id_sdo_tx, resp))
            return
        if frame_id == self.id_estop:
            self.on_estop_frame(frame_id, data, t)   # safety frame: in every NMT state
            return
        if self.nmt.pdo_enabled:
            self.on_pdo(frame_id, data, t)

    def nmt_command(self, cmd: str, t: float) -> None:
        self.now = t
        was = self.nmt.state
        reset = self.nmt.command(cmd, t)
        if reset == "RESET_NODE":
            self._restore(range(0x0000, 0x10000))
            self.boot(t)
        elif reset == "RESET_COMMUNICATION":
            self._restore(COMMUNICATION_OBJECTS)
            self._reset_communication()
            self._boot_up(t)
        if self.nmt.state == "OPERATIONAL" and was != "OPERATIONAL":
            self.on_start(t)
        self.on_nmt_state(t)

    def sync_counter(self, data: bytes, t: float) -> int | None:
        """CiA 301 SYNC consumer (mapped profiles): the counter of this SYNC, or None
        without one. A SYNC whose length does not match 0x1019 (0: no data; > 0: one
        counter byte) sends EMCY SYNC_LENGTH_ERROR once per episode and is still a SYNC."""
        self.now = t
        want = 1 if self.sync_overflow else 0
        n = len(data)
        if n == want and not self._sync_length_bad:
            self.last_sync_counter = data[0] if n else None
            return self.last_sync_counter
        if len(data) != want:
            if not self._sync_length_bad:
                self._sync_length_bad = True
                self.sync_length_errors += 1
                self.emcy(Emcy(t, "SYNC_LENGTH_ERROR", "COMMUNICATION", 0, len(data)))
        elif self._sync_length_bad:
            self._sync_length_bad = False
            self.errors.pop("SYNC_LENGTH_ERROR", None)
        self.last_sync_counter = data[0] if self.sync_overflow and len(data) >= 1 else None
        return self.last_sync_counter

    # ------------------------------------------------------------------ timers
    def timers(self, t: float) -> None:
        """Heartbeat consumer and producer at node time ``t``."""
        self.now = t
        if self.hb_consumer.check(t):
            self.emcy(Emcy(t, "HEARTBEAT_TIMEOUT", "COMMUNICATION", 0, self.id_hb_consumed))
            self.nmt.heartbeat_lost(t, self.comm_error_behaviour)
            self.on_heartbeat_lost(t)
            self.on_nmt_state(t)
        if self.hb.due(t):
            self.tx_hb.append((self.id_hb, self.codec.encode(
                self.id_hb, (self.nmt_states.code(self.nmt.state),))))

    # ------------------------------------------------------------------ send
    def emcy(self, e: Emcy) -> None:
        """Queue an EMCY (only in PRE_OPERATIONAL / OPERATIONAL; always logged)."""
        self.emcy_log.append(e)
        if e.code == "ERROR_RESET":
            self.errors.clear()
        else:
            self.errors[e.code] = e.register
        if self.nmt.emcy_enabled:
            # a condition the profile's DBC has no code for (cia: the amplifier's E-stop
            # input) goes out as GENERIC; the log keeps its name
            code = self.emcy_codes.code_of.get(e.code)
            code = self.emcy_codes.code("GENERIC") if code is None else code
            vals = [0] * len(self._emcy_slots)
            for slot, v in zip(self._emcy_slots, (code, self.emcy_registers.code(e.register),
                                                  int(e.mfr_code) & 0xFF, int(e.mfr_data) & 0xFFFFFFFF)):
                vals[slot] = v
            self.tx_emcy.append((self.id_emcy, self.codec.encode(self.msg_emcy, vals)))

    def emit(self, events) -> None:
        for e in events:
            self.emcy(e)
        events.clear()

    def take_tx(self, out_emcy: list, out_hb: list, out_sdo: list | None = None) -> None:
        if self.tx_emcy:
            out_emcy.extend(self.tx_emcy)
            self.tx_emcy.clear()
        if self.tx_sdo:
            (out_emcy if out_sdo is None else out_sdo).extend(self.tx_sdo)
            self.tx_sdo.clear()
        if self.tx_hb:
            out_hb.extend(self.tx_hb)
            self.tx_hb.clear()

    # ------------------------------------------------------------------ hooks
    def reset_application(self, t: float) -> None:
        pass

    def on_pdo(self, frame_id: int, data: bytes, t: float) -> None:
        pass

    def on_estop_frame(self, frame_id: int, data: bytes, t: float) -> None:
        pass

    def on_nmt_state(self, t: float) -> None:
        pass

    def on_heartbeat_lost(self, t: float) -> None:
        pass

    def on_heartbeat_back(self, t: float) -> None:
        pass

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name}, node 0x{self.node_id:02X}, {self.profile.name}, {self.nmt.state})"


def _refuse_one(sub: int, value) -> None:
    if value == 1:
        raise SdoAbortedError(ABORT_RANGE)           # CiA 301: 0 = no counter, 2..240


def _fixed(sub: int, value) -> None:
    raise SdoAbortedError(ABORT_DEVICE_STATE)        # the firmware's SYNC always carries its counter
