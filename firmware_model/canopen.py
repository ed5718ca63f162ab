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

Adapter (``CanopenNode``): one node of the DBC with its own compiled ``Codec`` (E2E state
per node and message, as a real receiver keeps it), NMT handling, heartbeat production
and consumption, EMCY encoding. Device adapters (valve, encoder, pressure, strain)
subclass it. Times are the node's clock in seconds, passed in by the caller (lockstep:
the SYNC time; realtime: the wall clock), so every model is deterministic.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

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

    def heartbeat_lost(self, t: float) -> None:
        """Error behaviour (0x1029 default): an OPERATIONAL node goes PRE_OPERATIONAL."""
        if self.state == "OPERATIONAL":
            self._go("PRE_OPERATIONAL", "heartbeat timeout", t)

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


class CanopenNode:
    """Adapter base: one DBC node on the bus. Subclasses implement the application
    (``reset_application``, ``on_pdo``, ``on_estop``, ``on_nmt_state``,
    ``on_heartbeat_lost``/``on_heartbeat_back``).

    Outgoing frames are queued as ``(frame_id, data)`` in ``tx_emcy`` (EMCY) and
    ``tx_hb`` (heartbeats, boot-up); the owner (``hil.devices.DeviceSet``) collects them
    with ``take_tx()``. Process data (TPDOs) are built by the subclasses on request.
    """

    def __init__(self, name: str, db, node_id: int, config: NodeConfig):
        from hdfra_rt.can.codec import Codec

        self.name = name
        self.node_id = int(node_id)
        self.cfg = config
        self.db = db
        self.codec = Codec(db, node=name)
        self.nmt = Nmt()
        self.hb = HeartbeatProducer(config.heartbeat_period_s)
        self.hb_consumer = HeartbeatConsumer(config.heartbeat_consumer_timeout_s)
        self.msg_hb = f"Heartbeat{name}"
        self.msg_emcy = f"Emcy{name}"
        self.id_hb = self.codec.frame_id(self.msg_hb)
        self.id_emcy = self.codec.frame_id(self.msg_emcy)
        self.id_nmt = self.codec.frame_id("Nmt")
        self.id_estop = self.codec.frame_id("EStop")
        self.id_hb_controller = self.codec.frame_id("HeartbeatController")
        self.nmt_states = value_table(db, self.msg_hb, "NmtState")
        self.nmt_commands = value_table(db, "Nmt", "Command")
        self.emcy_codes = value_table(db, self.msg_emcy, "ErrorCode")
        self.emcy_registers = value_table(db, self.msg_emcy, "ErrorRegister")
        for s in NMT_STATES:
            self.nmt_states.code(s)              # the DBC must know every state we use
        self.tx_emcy: list[tuple[int, bytes]] = []
        self.tx_hb: list[tuple[int, bytes]] = []
        self.emcy_log: deque[Emcy] = deque(maxlen=256)
        self.rejected_frames = 0

    # ------------------------------------------------------------------ lifecycle
    def boot(self, t: float) -> None:
        """Power-on or reset: initialise, send the boot-up heartbeat, PRE_OPERATIONAL."""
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

    def start_operational(self, t: float) -> None:
        """Direct mode: skip the NMT sequence (as if NMT START had been received)."""
        self.nmt.command("START", t)
        self.on_nmt_state(t)

    # ------------------------------------------------------------------ receive
    def on_frame(self, frame_id: int, data: bytes, t: float) -> None:
        """A frame from the bus (any id; those the node does not consume are ignored)."""
        if not self.codec.consumes(frame_id):
            return
        if frame_id == self.id_nmt:
            d = self.codec.decode(frame_id, data)
            if d.status:
                self.rejected_frames += 1
                return
            node = int(d.values["NodeId"])
            if node in (0, self.node_id):
                cmd = self.nmt_commands.name(int(d.values["Command"]))
                if cmd is not None:
                    self.nmt_command(cmd, t)
            return
        if frame_id == self.id_hb_controller:
            if self.hb_consumer.timeout_s <= 0:
                return
            d = self.codec.decode(frame_id, data)
            if d.status:
                self.rejected_frames += 1
                return
            if self.hb_consumer.feed(t):
                self.on_heartbeat_back(t)
            return
        if frame_id == self.id_estop:
            self.on_estop_frame(frame_id, data, t)   # safety frame: in every NMT state
            return
        if self.nmt.pdo_enabled:
            self.on_pdo(frame_id, data, t)

    def nmt_command(self, cmd: str, t: float) -> None:
        reset = self.nmt.command(cmd, t)
        if reset == "RESET_NODE":
            self.boot(t)
        elif reset == "RESET_COMMUNICATION":
            self._reset_communication()
            self._boot_up(t)
        self.on_nmt_state(t)

    # ------------------------------------------------------------------ timers
    def timers(self, t: float) -> None:
        """Heartbeat consumer and producer at node time ``t``."""
        if self.hb_consumer.check(t):
            self.emcy(Emcy(t, "HEARTBEAT_TIMEOUT", "COMMUNICATION", 0, self.id_hb_controller))
            self.nmt.heartbeat_lost(t)
            self.on_heartbeat_lost(t)
            self.on_nmt_state(t)
        if self.hb.due(t):
            self.tx_hb.append((self.id_hb, self.codec.encode(
                self.id_hb, (self.nmt_states.code(self.nmt.state),))))

    # ------------------------------------------------------------------ send
    def emcy(self, e: Emcy) -> None:
        """Queue an EMCY (only in PRE_OPERATIONAL / OPERATIONAL; always logged)."""
        self.emcy_log.append(e)
        if self.nmt.emcy_enabled:
            self.tx_emcy.append((self.id_emcy, self.codec.encode(self.msg_emcy, (
                self.emcy_codes.code(e.code), self.emcy_registers.code(e.register),
                int(e.mfr_code) & 0xFF, int(e.mfr_data) & 0xFFFFFFFF))))

    def emit(self, events) -> None:
        for e in events:
            self.emcy(e)
        events.clear()

    def take_tx(self, out_emcy: list, out_hb: list) -> None:
        if self.tx_emcy:
            out_emcy.extend(self.tx_emcy)
            self.tx_emcy.clear()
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
        return f"{type(self).__name__}({self.name}, node 0x{self.node_id:02X}, {self.nmt.state})"
