"""Independent CANopen devices for the commissioning and end-to-end tests.

NOT this project's firmware models (nothing here imports ``firmware_model``): one
``canopen.LocalNode`` per device of a bus profile, its object dictionary imported from the
shipped EDS file (``canopen.import_od(firmware_model/eds/<kind>.eds, node_id)``), all on one
``canopen.Network`` with its own python-can bus on a shared channel, answering SDO through
canopen's own SDO server, sending boot-up and heartbeats (canopen's NMT slave, 0x1017), and
enforcing what a real CiA 301 device enforces on a write (``_write_rules``): the EDS limits,
reserved transmission types, no mapping change while the PDO is valid, mapped objects that
exist, are mappable and fit in 8 bytes. Only what the DBC and the EDS files say is shared
with the project; the behaviour is written here from CiA 301/406/408/404.

After NMT START the devices read their PDO configuration back from their own object
dictionary (canopen ``PdoMap.read``) and, on every SYNC:

1. latch the synchronous RPDOs received since the last SYNC (valves: control word 0x6040,
   set-point 0x6300) and run the CiA 408 device-control state machine, RPDO deadline
   monitoring (0x1400 sub 5) and the controller's heartbeat (0x1016), in simulated time;
2. sample the plant (``hil.plant.model.Plant``, when given) into their process objects:
   0x6004 (+ 0x6030) from the joint angles, 0x7130 from the chamber pressures and the
   link-3 strains, 0x6301 / 0x6041 from the spools and the state machine, scaled by the
   units and resolutions in their own dictionaries (0x6001, 0x6131, 0x6132);
3. send the TPDOs due at this SYNC (transmission type, SYNC start value 0x1800 sub 6 with
   a SYNC counter, else every n-th SYNC since START);
4. advance the plant by one substep with the coil currents the valves drive (0x2000: coil
   current at 100 %, through a first-order current loop).

So a lockstep run takes one plant substep per SYNC, as the project's own plant simulator.
Everything runs in the devices' own receive thread (canopen's Notifier), so the controller
may run in the same process (python-can ``virtual`` is in-process)::

    plant = Plant(); plant.reset(gamma0)                     # hil.plant.model
    with CanopenArm(channel, profile, plant=plant, substep_s=schedule.substep_s) as arm:
        main(["commission", "--bus", f"virtual:{channel}", "--config", cfg])   # or run
        assert not arm.errors                                # a SYNC callback failure is kept here
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import can
import canopen
import numpy as np
from canopen.sdo.exceptions import SdoAbortedError

ROOT = Path(__file__).resolve().parents[2]
EDS_DIR = ROOT / "firmware_model" / "eds"
EDS_FILES = {"valve": "valve.eds", "encoder": "encoder.eds", "pressure": "pressure.eds", "strain": "strain.eds"}
COB_INVALID = 0x80000000

# CiA 301 abort codes the rules use
ABORT_RANGE = 0x06090030
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_INCOMPATIBLE = 0x06040043
ABORT_NO_OBJECT = 0x06020000
ABORT_DEVICE_STATE = 0x08000022

# CiA 301 / 408 EMCY codes (can_dbc/cia.dbc EmcyErrorCode)
EMCY_HEARTBEAT_TIMEOUT = 0x8130
EMCY_PDO_LENGTH = 0x8210
EMCY_RPDO_TIMEOUT = 0x8250
REG_COMMUNICATION = 0x11

# CiA 303-2 units used by the analogue-input devices: unit code -> SI factor
AI_UNITS = {0x4E: 1e5, 0x00: 1.0}     # bar (Pa), dimensionless


def import_device_od(kind: str, node_id: int):
    return canopen.import_od(str(EDS_DIR / EDS_FILES[kind]), node_id)


def ai_lsb(unit: int, digits: int) -> float:
    """One count of a CiA 404 analogue input in SI units: 0x6131 (prefix byte, unit byte)
    and 0x6132 (decimal digits)."""
    prefix = (unit >> 24) & 0xFF
    prefix = prefix - 256 if prefix >= 128 else prefix
    base = AI_UNITS[(unit >> 16) & 0xFF]
    return base * 10.0 ** prefix * 10.0 ** (-digits)


def _int16(x: float) -> int:
    return int(max(-32768, min(32767, round(x))))


@dataclass
class _Tpdo:
    pdo: object                # canopen PdoMap
    period: int                # transmission type 1..240 (synchronous); others: not on SYNC
    start: int                 # SYNC start value (0: none)
    running: bool = False      # the start value has been met (or there is none)
    count: int = 0


class CanopenDevice:
    """One LocalNode and its device behaviour. ``values``: {(index, sub): value} stored in the
    dictionary at power-on (another device type, vendor, resolution ...); ``limits``:
    {(index, sub): (lo, hi)} a device of this build accepts beyond the EDS limits."""

    def __init__(self, arm: "CanopenArm", name: str, kind: str, joint: int, node_id: int,
                 values: dict | None = None, limits: dict | None = None):
        self.arm = arm
        self.name, self.kind, self.joint, self.node_id = name, kind, joint, node_id
        self.node = canopen.LocalNode(node_id, import_device_od(kind, node_id))
        self._od_cache: dict = {}
        self.limits = dict(limits or {})
        # the rules run before canopen's own write callbacks (the heartbeat producer)
        self.node._write_callbacks.insert(0, self._write_rules)
        self.power_on_values = dict(values or {})
        self.reset(communication_only=False)
        self.tpdos: list[_Tpdo] = []
        self.rpdos: list = []
        self.pending: dict = {}            # synchronous RPDO data received since the last SYNC
        self.operational = False
        self.powered = False
        self.writes: list[tuple[int, int, int]] = []     # every accepted SDO write

    # ------------------------------------------------------------------ dictionary
    def _od(self, index: int, sub: int):
        od = self._od_cache.get((index, sub))
        if od is None:
            obj = self.node.object_dictionary[index]
            od = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub]
            self._od_cache[(index, sub)] = od
        return od

    def value(self, index: int, sub: int = 0):
        return self._od(index, sub).decode_raw(self.node.get_data(index, sub))

    def store(self, index: int, sub: int, value) -> None:
        """Set an object as the device itself does (no SDO rules: read-only objects too)."""
        self.node.data_store.setdefault(index, {})[sub] = self._od(index, sub).encode_raw(value)

    def reset(self, communication_only: bool) -> None:
        """NMT reset (node, or communication only: 0x1000..0x1FFF): the EDS defaults again,
        plus what this device holds from power-on (``values``)."""
        store = self.node.data_store
        for index in [i for i in store if not communication_only or 0x1000 <= i <= 0x1FFF]:
            del store[index]
        for (index, sub), v in self.power_on_values.items():
            self.store(index, sub, v)

    def _write_rules(self, index, subindex, od, data, **_):
        value = od.decode_raw(data)
        lo, hi = self.limits.get((index, subindex), (od.min, od.max))
        if isinstance(value, int) and ((lo is not None and value < lo) or (hi is not None and value > hi)):
            raise SdoAbortedError(ABORT_RANGE)
        comm = 0x1400 <= index <= 0x15FF or 0x1800 <= index <= 0x19FF
        if comm and subindex == 2 and 241 <= value <= 251:        # reserved transmission types
            raise SdoAbortedError(ABORT_RANGE)
        if comm and subindex == 1:
            cur = self.value(index, 1)
            if not cur & COB_INVALID and not value & COB_INVALID and (cur & 0x7FF) != (value & 0x7FF):
                raise SdoAbortedError(ABORT_RANGE)     # CiA 301: a valid COB-ID is not changed
        if 0x1600 <= index <= 0x17FF or 0x1A00 <= index <= 0x1BFF:
            if not self.value(index - 0x200, 1) & COB_INVALID:
                raise SdoAbortedError(ABORT_DEVICE_STATE)        # the PDO exists: no mapping change
            if subindex == 0:
                bits = 0
                for i in range(1, value + 1):
                    bits += self._check_entry(self.value(index, i))
                if bits > 64:
                    raise SdoAbortedError(ABORT_PDO_LENGTH)
            elif self.value(index, 0) != 0:
                raise SdoAbortedError(ABORT_DEVICE_STATE)        # mapping enabled: set sub 0 = 0 first
            else:
                self._check_entry(value)
        self.writes.append((index, subindex, value))

    def _check_entry(self, entry: int) -> int:
        index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        try:
            od = self._od(index, sub)
        except KeyError:
            raise SdoAbortedError(ABORT_NO_OBJECT) from None
        if not od.pdo_mappable and not index < 0x20:      # CiA 301 dummy entries (data types) map
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        if bits != len(od):
            raise SdoAbortedError(ABORT_INCOMPATIBLE)
        return bits

    # ------------------------------------------------------------------ NMT
    def boot(self) -> None:
        """Power-on: boot-up message, PRE-OPERATIONAL, heartbeat producer from 0x1017."""
        self.powered = True
        self.node.nmt.send_command(0x81)          # INITIALISING: canopen sends the boot-up
        self.node.nmt.send_command(0x80)          # -> PRE-OPERATIONAL, heartbeat starts

    def on_nmt(self) -> None:
        """After canopen's NMT slave handled a command addressed to us."""
        op = self.node.nmt.state == "OPERATIONAL"
        if op and not self.operational:
            self.start()
        elif not op and self.operational:
            self.stop()

    def start(self) -> None:
        self.operational = True
        self.tpdos, self.rpdos = [], []
        for n, pdo in self.node.tpdo.map.items():
            pdo.read()
            if pdo.enabled:
                ttype = pdo.trans_type
                start = self.value(0x1800 + n - 1, 6) if 6 in self.node.object_dictionary[0x1800 + n - 1] else 0
                self.tpdos.append(_Tpdo(pdo, ttype if 1 <= ttype <= 240 else 0, start))
        for n, pdo in self.node.rpdo.map.items():
            pdo.read()
            if pdo.enabled:
                if self._on_rpdo not in pdo.callbacks:
                    pdo.add_callback(self._on_rpdo)
                self.rpdos.append(pdo)
        self.configure()

    def stop(self) -> None:
        self.operational = False
        for pdo in self.rpdos:
            self.arm.network.unsubscribe(pdo.cob_id, pdo.on_message)
        self.rpdos = []
        self.tpdos = []

    def _on_rpdo(self, pdo) -> None:
        if not self.operational:
            return
        if len(pdo.data) * 8 < pdo.length:
            self.node.emcy.send(EMCY_PDO_LENGTH, REG_COMMUNICATION)
            return
        data = {(v.index, v.subindex): bytes(v.get_data()) for v in pdo.map}
        if pdo.trans_type is not None and pdo.trans_type <= 240:
            self.pending.update(data)                 # synchronous: takes effect at the next SYNC
        else:
            self._apply(data)
        self.on_rpdo(pdo)

    def _apply(self, data: dict) -> None:
        for (index, sub), raw in data.items():
            self.node.data_store.setdefault(index, {})[sub] = raw

    # ------------------------------------------------------------------ SYNC
    def latch(self) -> None:
        if self.pending:
            self._apply(self.pending)
            self.pending = {}

    def due(self, counter: int | None) -> list:
        """The TPDOs to send at this SYNC (advances their SYNC counts). CiA 301: with a SYNC
        counter and a start value S, the first transmission is at the SYNC carrying S, then
        every n-th SYNC; otherwise every n-th SYNC after NMT START."""
        out = []
        for t in self.tpdos:
            if not t.period:
                continue
            if t.start and counter is not None:
                if not t.running:
                    if counter != t.start:
                        continue
                    t.running, t.count = True, 0
                else:
                    t.count += 1
            else:
                t.count += 1
            if t.count % t.period == 0:
                out.append(t.pdo)
        return out

    def transmit(self, pdos) -> None:
        for pdo in pdos:
            for var in pdo.map:
                var.set_data(self.node.get_data(var.index, var.subindex))
            pdo.transmit()

    # device hooks
    def configure(self) -> None:
        """At NMT START: read the parameters the device works with while operational."""

    def on_rpdo(self, pdo) -> None:
        pass

    def on_sync(self, t_s: float) -> None:
        pass

    def sample(self, truth: "PlantSnapshot") -> None:
        pass


class ValveDevice(CanopenDevice):
    """CiA 408 amplifier: device-control state machine on 0x6040/0x6041 (codes from the DBC's
    value tables), set-point 0x6300 sub 1 (16384 = 100 % = 0x2000 uA of coil current),
    actual value 0x6301 sub 1 (spool position, 16384 = full stroke)."""

    TAU_S = 0.001                   # current loop

    def __init__(self, arm, name, kind, joint, node_id, **kw):
        super().__init__(arm, name, kind, joint, node_id, **kw)
        self.cw = arm.control_words           # name -> code
        self.sw = arm.status_words
        self.current_a = 0.0
        self.faults: list[str] = []
        self.reset(communication_only=False)

    def reset(self, communication_only: bool) -> None:
        super().reset(communication_only)
        if not communication_only and hasattr(self, "sw"):
            self.state = "DISABLED"
            self.t_last_rpdo = self.t_last_heartbeat = None
            self.store(0x6041, 0, self.sw[self.state])

    def on_rpdo(self, pdo) -> None:
        self.t_last_rpdo = self.arm.t_s

    def controller_heartbeat(self) -> None:
        self.t_last_heartbeat = self.arm.t_s

    def stop(self) -> None:
        super().stop()
        if self.state in ("HOLD", "DEVICE_MODE_ACTIVE"):
            self.state = "DISABLED"                  # lost enable: NMT left OPERATIONAL
        self.store(0x6041, 0, self.sw[self.state])

    def configure(self) -> None:
        self.deadline_s = self.value(0x1400, 5) * 1e-3
        self.consumer_s = (self.value(0x1016, 1) & 0xFFFF) * 1e-3
        self.full_scale_a = self.value(0x2000, 0) * 1e-6

    def on_sync(self, t_s: float) -> None:
        cw = self.value(0x6040, 0)
        s = self.state
        if s.startswith("FAULT"):
            if cw == self.cw["RESET_FAULT"]:
                s = "DISABLED"
        elif cw in (self.cw["OFF"], self.cw["DISABLED"]):
            s = "DISABLED"
        elif cw == self.cw["HOLD"]:
            s = "HOLD"
        elif cw == self.cw["DEVICE_MODE_ACTIVE"]:
            s = "DEVICE_MODE_ACTIVE"
        if s == "DEVICE_MODE_ACTIVE" and self.deadline_s and self.t_last_rpdo is not None \
                and t_s - self.t_last_rpdo > self.deadline_s + 1e-9:
            s = self._fault("rpdo_timeout", EMCY_RPDO_TIMEOUT)
        if self.consumer_s and self.t_last_heartbeat is not None and s in ("HOLD", "DEVICE_MODE_ACTIVE") \
                and t_s - self.t_last_heartbeat > self.consumer_s + 1e-9:
            s = self._fault("heartbeat_timeout", EMCY_HEARTBEAT_TIMEOUT)
        self.state = s
        self.store(0x6041, 0, self.sw[s])

    def _fault(self, why: str, code: int) -> str:
        self.faults.append(why)
        self.node.emcy.send(code, REG_COMMUNICATION)
        return "FAULT_DISABLED"

    def command_current_a(self) -> float:
        if self.state != "DEVICE_MODE_ACTIVE":
            return 0.0
        return self.value(0x6300, 1) / 16384.0 * self.full_scale_a

    def mean_current_over(self, dt: float) -> float:
        """Coil current averaged over the coming substep (exact for the first-order loop)."""
        target = self.command_current_a()
        a = math.exp(-dt / self.TAU_S)
        start = self.current_a
        self.current_a = target + (start - target) * a
        return target + (start - target) * (1 - a) * self.TAU_S / dt

    def sample(self, truth) -> None:
        self.store(0x6301, 1, _int16(truth.spool[self.joint - 1] / self.arm.spool_max_m * 16384))


class EncoderDevice(CanopenDevice):
    """CiA 406: position value 0x6004 = offset + direction * angle * 0x6001 / 2 pi (32 bit,
    wrapping), speed 0x6030 sub 1 in 0.1 rpm."""

    def __init__(self, arm, name, kind, joint, node_id, offset_counts: int = 0, direction: int = 1, **kw):
        super().__init__(arm, name, kind, joint, node_id, **kw)
        self.offset, self.direction = int(offset_counts), int(direction)

    def configure(self) -> None:
        self.cpr = self.value(0x6001, 0)

    def sample(self, truth) -> None:
        q, qd = truth.q[self.joint - 1], truth.qd[self.joint - 1]
        self.store(0x6004, 0, (self.offset + self.direction * round(q * self.cpr / (2 * math.pi))) % (1 << 32))
        self.store(0x6030, 1, _int16(self.direction * qd * 60 / (2 * math.pi) * 10))


class AnalogueInputDevice(CanopenDevice):
    """CiA 404 style: two inputs 0x7130 sub 1/2 (INT16) in the unit and decimal digits of
    0x6131/0x6132: chamber pressures A/B of one actuator, or the two link-3 strains."""

    def configure(self) -> None:
        self.lsb = [ai_lsb(self.value(0x6131, sub), self.value(0x6132, sub)) for sub in (1, 2)]

    def sample(self, truth) -> None:
        if self.kind == "pressure":
            values = (truth.pa[self.joint - 1], truth.pb[self.joint - 1])
        else:
            values = truth.strain
        for sub, v, lsb in zip((1, 2), values, self.lsb):
            self.store(0x7130, sub, _int16(v / lsb))


class PlantSnapshot:
    """The plant's state at one SYNC, read once for every device."""

    __slots__ = ("q", "qd", "pa", "pb", "spool", "strain")

    def __init__(self, sim, gauge_matrix):
        self.q, self.qd, self.spool = sim.q, sim.qd, sim.spool
        self.pa, self.pb = sim.pressures
        self.strain = gauge_matrix @ self.q[3:5]


DEVICE_CLASSES = {"valve": ValveDevice, "encoder": EncoderDevice, "pressure": AnalogueInputDevice,
                  "strain": AnalogueInputDevice}


class CanopenArm:
    """Every device node of ``profile`` (a configured ``BusProfile``: node ids as configured)
    on ``channel`` of python-can ``interface``.

    ``plant``: a ``hil.plant.model.Plant`` (reset by the caller) stepped one ``substep_s`` per
    SYNC; None: the devices keep their dictionaries' values. ``absent``: nodes not on the bus;
    ``values`` / ``limits``: per node name, see ``CanopenDevice``; ``boot_delay_s``: per node,
    power-on that much after ``start()``; ``mute_sdo``: nodes whose SDO server stops answering
    once they booted (a node gone quiet); ``encoder_offset_counts`` / ``encoder_direction``:
    per joint, how the encoders are mounted; ``gauge_positions_m``: where the strain gauges
    are glued on link 3."""

    def __init__(self, channel: str, profile, *, interface: str = "virtual", plant=None, substep_s: float = 0.001,
                 absent=(), values=None, limits=None, boot_delay_s=None, mute_sdo=(),
                 encoder_offset_counts=(0, 0, 0), encoder_direction=(1, 1, 1), gauge_positions_m=(0.6, 3.0)):
        self.channel, self.interface, self.profile = channel, interface, profile
        self.plant, self.substep_s = plant, float(substep_s)
        self.t_s = 0.0
        self.syncs = 0
        self.boot_delay_s = dict(boot_delay_s or {})
        self.mute_sdo = set(mute_sdo)
        # every frame the devices' bus received (the last 200 000: a long run stays bounded)
        self.received: deque[tuple[float, int, bytes]] = deque(maxlen=200_000)
        self.nmt_log: list[tuple[int, int]] = []                # (command, node id)
        self._lock = threading.Lock()
        self._timers: list[threading.Timer] = []
        self.errors: list[str] = []
        db = profile.db
        ref = profile.require("valve.status_word", joint=1)
        self.status_words = {str(v): k for k, v in db.get_message_by_name(ref.message)
                             .get_signal_by_name(ref.signal).choices.items()}
        ref = profile.require("valve.control_word", joint=1)
        self.control_words = {str(v): k for k, v in db.get_message_by_name(ref.message)
                              .get_signal_by_name(ref.signal).choices.items()}
        self.sync_id = db.get_message_by_name(profile.require("sync").message).frame_id
        ids = profile.node_ids()
        self.controller_id = ids[profile.controller_node]
        if plant is not None:
            from hdfra_rt.core.beam import ModalShapes

            self.spool_max_m = float(plant.params["hydraulics.spool_max_m"])
            shapes = ModalShapes.pinned_free(float(plant.params["arm.link3_length_m"]))
            self.gauge_matrix = float(plant.params["arm.link3_half_depth_m"]) * \
                shapes.phi_dd(np.asarray(gauge_positions_m, dtype=float)).T
        self.devices: dict[str, CanopenDevice] = {}
        for name in profile.device_nodes():
            if name in absent:
                continue
            spec = profile.devices[name]
            kw = {"values": (values or {}).get(name), "limits": (limits or {}).get(name)}
            if spec.kind == "encoder":
                kw.update(offset_counts=encoder_offset_counts[spec.joint - 1],
                          direction=encoder_direction[spec.joint - 1])
            self.devices[name] = DEVICE_CLASSES[spec.kind](self, name, spec.kind, spec.joint, ids[name], **kw)
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.02
        self.network.listeners.append(self._record)

    # ------------------------------------------------------------------ lifecycle
    def start(self, boot: bool = True) -> "CanopenArm":
        """Connect, and power the devices on (``boot_delay_s`` ones later)."""
        for dev in self.devices.values():
            self.network.add_node(dev.node)
            # NMT reaches canopen's NMT slave through _on_nmt (powered devices only, and
            # before the device reacts to its new state)
            self.network.unsubscribe(0x000, dev.node.nmt.on_command)
            if not boot or self.boot_delay_s.get(dev.name, 0.0) > 0:
                self._power(dev, False)          # not powered yet: silent on SDO
        self.network.subscribe(0x000, self._on_nmt)
        self.network.subscribe(self.sync_id, self._on_sync)
        self.network.subscribe(0x700 + self.controller_id, self._on_controller_heartbeat)
        self.network.connect(interface=self.interface, channel=self.channel, receive_own_messages=False)
        if boot:
            for name, dev in self.devices.items():
                delay = self.boot_delay_s.get(name, 0.0)
                if delay > 0:
                    t = threading.Timer(delay, self._boot, (dev,))
                    t.daemon = True
                    self._timers.append(t)
                    t.start()
                else:
                    self._boot(dev)
        return self

    def _power(self, dev: CanopenDevice, on: bool) -> None:
        sdo = dev.node.sdo
        if on:
            self.network.subscribe(sdo.rx_cobid, sdo.on_request)
        else:
            self.network.unsubscribe(sdo.rx_cobid, sdo.on_request)

    def boot(self, name: str) -> None:
        """Power ``name`` on now (e.g. a node kept off with ``start(boot=False)``)."""
        self._boot(self.devices[name])

    def _boot(self, dev: CanopenDevice) -> None:
        with self._lock:
            if not dev.powered:
                self._power(dev, True)
            dev.boot()
            if dev.name in self.mute_sdo:
                self.network.unsubscribe(dev.node.sdo.rx_cobid, dev.node.sdo.on_request)

    def close(self) -> None:
        for t in self._timers:
            t.cancel()
        for dev in self.devices.values():
            dev.node.nmt.stop_heartbeat()
        if self.network.bus is not None:
            self.network.disconnect()

    def __enter__(self) -> "CanopenArm":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def __getitem__(self, name: str) -> CanopenDevice:
        return self.devices[name]

    # ------------------------------------------------------------------ frames
    def _record(self, msg: can.Message) -> None:
        if not msg.is_error_frame:
            self.received.append((time.monotonic(), msg.arbitration_id, bytes(msg.data)))

    def wait_until(self, condition, timeout_s: float = 2.0) -> bool:
        """Poll ``condition()`` until true (the devices react in their own receive thread)."""
        end = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > end:
                return False
            time.sleep(0.002)
        return True

    def operational(self) -> bool:
        return all(d.operational for d in self.devices.values())

    def nmt_starts(self) -> list[int]:
        """Node ids an NMT START was addressed to (0 = all)."""
        return [nid for cmd, nid in self.nmt_log if cmd == 0x01]

    def _on_nmt(self, can_id, data, timestamp) -> None:
        if len(data) != 2:
            return
        cmd, nid = data[0], data[1]
        self.nmt_log.append((cmd, nid))
        with self._lock:
            for dev in self.devices.values():
                if nid not in (0, dev.node_id) or not dev.powered:
                    continue
                dev.node.nmt.on_command(can_id, data, timestamp)
                if cmd in (0x81, 0x82):           # reset node / communication: boot again
                    dev.reset(communication_only=cmd == 0x82)
                    dev.boot()
                dev.on_nmt()

    def _on_controller_heartbeat(self, can_id, data, timestamp) -> None:
        for dev in self.devices.values():
            if isinstance(dev, ValveDevice):
                dev.controller_heartbeat()

    def _on_sync(self, can_id, data, timestamp) -> None:
        try:
            counter = data[0] if len(data) else None
            with self._lock:
                running = [d for d in self.devices.values() if d.operational]
                for dev in running:
                    dev.latch()
                    dev.on_sync(self.t_s)
                truth = None
                for dev in running:                    # sample at the SYNC, only what is sent now
                    due = dev.due(counter)
                    if due:
                        if self.plant is not None:
                            truth = truth or PlantSnapshot(self.plant.sim, self.gauge_matrix)
                            dev.sample(truth)
                        dev.transmit(due)
                if self.plant is not None:
                    currents = [0.0, 0.0, 0.0]
                    for dev in self.devices.values():
                        if isinstance(dev, ValveDevice):
                            currents[dev.joint - 1] = dev.mean_current_over(self.substep_s)
                    self.plant.sim.step(currents, self.substep_s)
                self.syncs += 1
                self.t_s += self.substep_s
        except Exception as exc:  # noqa: BLE001 - recorded: a callback error must not pass silently
            self.errors.append(f"SYNC {self.syncs}: {type(exc).__name__}: {exc}")
