"""CiA 301 process data objects of a simulated device, read from its object dictionary.

``Tpdo(dictionary, n)`` and ``Rpdo(dictionary, n)`` own the communication parameter
(0x1800 / 0x1400 + n - 1: COB-ID and valid bit, transmission type, inhibit time, event
timer = RPDO deadline, SYNC start value) and the mapping (0x1A00 / 0x1600 + n - 1) of PDO
n. They register the CiA 301 write rules as checks on the dictionary
(``firmware_model.od``), keep a compiled copy of the configuration, and pack / unpack
frames from the mapped objects (little-endian, in mapping order):

* mapping: written only while the PDO is invalid (COB-ID bit 31 set) and, for the entries,
  only while the count (sub 0) is 0 -- else "cannot be changed in the present device
  state"; an entry must name an existing, mappable object of its own length, readable for
  a TPDO and writable for an RPDO ("object cannot be mapped"); at most 64 bits in all
  ("PDO length exceeded");
* COB-ID: 11-bit only; its id may not change while the PDO is valid ("value range
  exceeded"); inhibit time and SYNC start value only while invalid;
* transmission types. TPDO: 1..240 = synchronous, every n-th SYNC; 254/255 = event-driven
  by the event timer (sub 5, ms; 0 = never: the devices define no application event).
  RPDO: 0..240 = synchronous (the data received are applied at the next SYNC), 254/255 =
  applied on reception. Everything else (TPDO 0, 241..253; RPDO 241..253) is refused
  ("value range exceeded"). The inhibit time is stored, not enforced.

SYNC rule of a synchronous TPDO (``on_sync``): with a SYNC counter (0x1019 > 0) and a
start value s > 0, the first transmission is at the SYNC whose counter equals s, then
every n-th SYNC; otherwise the device counts SYNCs from NMT START (or from the last
change of the PDO's configuration) and sends on every n-th.
"""
from __future__ import annotations

from canopen.sdo import SdoAbortedError

from .od import (ABORT_CANNOT_MAP, ABORT_DEVICE_STATE, ABORT_NO_OBJECT, ABORT_PDO_LENGTH, ABORT_RANGE,
                 DeviceDictionary)

COB_INVALID = 1 << 31
COB_NO_RTR = 1 << 30
COB_EXTENDED = 1 << 29
MAX_BITS = 64
EVENT_TYPES = (254, 255)


def mapping_entry(value: int) -> tuple[int, int, int]:
    """(index, sub-index, bit length) of a 32-bit mapping entry."""
    return (value >> 16) & 0xFFFF, (value >> 8) & 0xFF, value & 0xFF


class _Pdo:
    direction = ""           # "tpdo" | "rpdo"
    comm_base = 0
    map_base = 0

    def __init__(self, od: DeviceDictionary, number: int, on_change=None):
        self.od = od
        self.number = int(number)
        self.comm = self.comm_base + self.number - 1
        self.map = self.map_base + self.number - 1
        self.on_change = on_change          # called after a configuration change
        od.on_write(self.comm, apply=self._apply_comm, check=self._check_comm)
        od.on_write(self.map, apply=self._apply_map, check=self._check_map)
        self.reload()

    # ------------------------------------------------------------------ configuration
    def reload(self, pending: tuple[int, int, object] | None = None) -> None:
        """Read the configuration from the dictionary (``pending``: (index, sub, value) of a
        write about to be stored)."""
        def get(index, sub):
            if pending is not None and pending[0] == index and pending[1] == sub:
                return int(pending[2])
            return int(self.od.value(index, sub))

        cob = get(self.comm, 1)
        self.cob_raw = cob
        self.cob_id = cob & 0x7FF
        self.valid = not cob & COB_INVALID
        self.transmission_type = get(self.comm, 2)
        self.event_timer_ms = get(self.comm, 5) if self._has(self.comm, 5) else 0
        self.start_value = get(self.comm, 6) if self._has(self.comm, 6) else 0
        count = get(self.map, 0)
        self.entries = tuple(mapping_entry(get(self.map, i)) for i in range(1, count + 1))
        self.bits = sum(e[2] for e in self.entries)
        self.dlc = (self.bits + 7) // 8
        self._compile()
        self.restart()

    def _has(self, index: int, sub: int) -> bool:
        try:
            self.od.obj(index, sub)
            return True
        except SdoAbortedError:
            return False

    def _compile(self) -> None:
        pass

    def restart(self) -> None:
        """Start counting again (NMT START, a configuration change)."""

    def _check_comm(self, sub: int, value) -> None:
        if sub == 1:
            if value & COB_EXTENDED:
                raise SdoAbortedError(ABORT_RANGE)          # 29-bit ids: not supported
            if self.valid and not value & COB_INVALID and (value & 0x7FF) != self.cob_id:
                raise SdoAbortedError(ABORT_RANGE)          # CiA 301: no new id while valid
        elif sub == 2:
            if value not in self.transmission_types():
                raise SdoAbortedError(ABORT_RANGE)
        elif sub in (3, 6) and self.valid:
            raise SdoAbortedError(ABORT_DEVICE_STATE)

    def _apply_comm(self, sub: int, value) -> None:
        self.reload((self.comm, sub, value))
        if self.on_change is not None:
            self.on_change(self)

    def _check_map(self, sub: int, value) -> None:
        if self.valid:
            raise SdoAbortedError(ABORT_DEVICE_STATE)
        if sub == 0:
            if value:
                entries = [mapping_entry(int(self.od.value(self.map, i))) for i in range(1, value + 1)]
                for e in entries:
                    self._check_entry(*e)
                if sum(e[2] for e in entries) > MAX_BITS:
                    raise SdoAbortedError(ABORT_PDO_LENGTH)
            return
        if int(self.od.value(self.map, 0)) != 0:
            raise SdoAbortedError(ABORT_DEVICE_STATE)       # entries only while the count is 0
        if value:
            self._check_entry(*mapping_entry(value))

    def _check_entry(self, index: int, sub: int, bits: int) -> None:
        if self.direction == "rpdo" and index in DUMMY_BITS:
            # CiA 301 dummy mapping: skip a field of a frame several devices share (the
            # EDS's [DummyUsage] says which data types the device accepts as dummies)
            if index not in self.od.od or bits != DUMMY_BITS[index] or sub != 0:
                raise SdoAbortedError(ABORT_CANNOT_MAP)
            return
        if index not in self.od.od:
            raise SdoAbortedError(ABORT_NO_OBJECT)
        try:
            obj = self.od.obj(index, sub)
        except SdoAbortedError:
            raise SdoAbortedError(ABORT_CANNOT_MAP) from None
        access_ok = obj.readable if self.direction == "tpdo" else obj.writable
        if not obj.pdo_mappable or not access_ok or bits != len(obj):
            raise SdoAbortedError(ABORT_CANNOT_MAP)

    def _apply_map(self, sub: int, value) -> None:
        self.reload((self.map, sub, value))
        if self.on_change is not None:
            self.on_change(self)

    def transmission_types(self):
        raise NotImplementedError

    def describe(self) -> dict:
        return {"pdo": f"{self.direction}{self.number}", "cob_id": self.cob_id, "valid": self.valid,
                "transmission_type": self.transmission_type, "start_value": self.start_value,
                "event_timer_ms": self.event_timer_ms,
                "mapping": [f"0x{i:04X}.{s}:{b}" for i, s, b in self.entries]}


class Tpdo(_Pdo):
    """Transmit PDO ``number``: when it is due, and its frame from the mapped objects'
    values (``live`` getters of the dictionary, else the stored values)."""

    direction = "tpdo"
    comm_base = 0x1800
    map_base = 0x1A00

    def transmission_types(self):
        return set(range(1, 241)) | set(EVENT_TYPES)

    def _compile(self) -> None:
        getters = []
        for index, sub, bits in self.entries:
            getters.append((self.od.pdo_getter(index, sub), bits, (1 << bits) - 1))
        self._getters = tuple(getters)

    def restart(self, t: float | None = None) -> None:
        self.syncs = 0                 # SYNCs counted (since START or the start value)
        self.started = False           # the start value's SYNC has been seen
        if t is not None:
            self.next_event_t = t + self.event_timer_ms * 1e-3 if self.event_timer_ms > 0 else float("inf")
        elif not hasattr(self, "next_event_t") or self.event_timer_ms <= 0:
            self.next_event_t = float("inf")

    @property
    def synchronous(self) -> bool:
        return 1 <= self.transmission_type <= 240

    def on_sync(self, counter: int | None) -> bool:
        """A SYNC (``counter``: its counter, or None without one): True if this TPDO is
        sent on it. Call only in OPERATIONAL."""
        if not self.valid or not self.synchronous:
            return False
        n = self.transmission_type
        if counter is not None and self.start_value > 0:
            if not self.started:
                if counter != self.start_value:
                    return False
                self.started = True
                self.syncs = 0
                return True
            self.syncs += 1
            return self.syncs % n == 0
        self.syncs += 1
        return self.syncs % n == 0

    def on_timer(self, t: float) -> bool:
        """Event-driven TPDO (types 254/255): True when the event timer elapsed at ``t``."""
        if not self.valid or self.transmission_type not in EVENT_TYPES or self.event_timer_ms <= 0:
            return False
        if t + 1e-9 < self.next_event_t:
            return False
        period = self.event_timer_ms * 1e-3
        self.next_event_t += period
        if self.next_event_t <= t:
            self.next_event_t = t + period
        return True

    def pack(self) -> bytes:
        acc = 0
        shift = 0
        for fn, bits, mask in self._getters:
            acc |= (int(fn()) & mask) << shift
            shift += bits
        return acc.to_bytes(self.dlc, "little")


class Rpdo(_Pdo):
    """Receive PDO ``number``: its COB-ID, when received data take effect, the deadline
    (event timer, ms), and the mapped objects' raw values from a frame."""

    direction = "rpdo"
    comm_base = 0x1400
    map_base = 0x1600

    def transmission_types(self):
        return set(range(0, 241)) | set(EVENT_TYPES)

    @property
    def synchronous(self) -> bool:
        return 0 <= self.transmission_type <= 240

    @property
    def deadline_s(self) -> float:
        return self.event_timer_ms * 1e-3

    def _compile(self) -> None:
        fields = []
        shift = 0
        for index, sub, bits in self.entries:
            if index in DUMMY_BITS:
                fields.append((index, sub, shift, (1 << bits) - 1, 0))
                shift += bits
                continue
            obj = self.od.obj(index, sub)
            signed = obj.data_type in _SIGNED
            fields.append((index, sub, shift, (1 << bits) - 1, (1 << (bits - 1)) if signed else 0))
            shift += bits
        self._fields = tuple(fields)

    def unpack(self, data: bytes) -> tuple[tuple[int, int, int], ...] | None:
        """((index, sub, raw value), ...) in mapping order, or None when the frame is
        shorter than the mapping (CiA 301: not processed, EMCY PDO length error)."""
        if len(data) < self.dlc:
            return None
        acc = int.from_bytes(data, "little")
        out = []
        for index, sub, shift, mask, sign in self._fields:
            if index in DUMMY_BITS:
                continue                     # another device's field
            v = (acc >> shift) & mask
            if sign and v & sign:
                v -= mask + 1
            out.append((index, sub, v))
        return tuple(out)


_SIGNED = (0x2, 0x3, 0x4, 0x15)     # INTEGER8/16/32/64 (CiA 301 data types)
#: CiA 301 data types usable as RPDO dummy entries, with their bit length
DUMMY_BITS = {0x0002: 8, 0x0003: 16, 0x0004: 32, 0x0005: 8, 0x0006: 16, 0x0007: 32}
