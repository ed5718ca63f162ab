"""The commissioning plan: what the controller reads from and writes to every device over
SDO before the loop starts, as data (docs/deploy.md "Commissioning").

``build_plan(profile, bus, schedule)`` returns the ordered ``Step``s, one per SDO transfer,
from the bus profile (its devices, [pdo] mappings, [device_type], [checks]) and the
controller configuration's [bus] settings:

1. per node: read 0x1000 (device type: the profile number in the low 16 bits, or the full
   value if configured) and 0x1018 sub 1..4 (vendor, product, revision >= min; serial
   read and reported);
2. read and compare the profile's [checks] for that kind (units the DBC's scales assume)
   and, for encoders, 0x6001 against bus.encoder_counts_per_rev;
3. heartbeats: producer 0x1017 on every device; consumer 0x1016 sub 1 (controller node,
   bus.heartbeat_consumer_ms) on the valves;
4. the SYNC counter overflow 0x1019 on every device when the SYNC carries one;
5. every PDO the profile maps (CiA 301 procedure: COB-ID invalid, mapping count 0,
   entries, count, transmission type (+ SYNC start value, RPDO deadline), COB-ID valid);
6. valves: device mode 0x6042 and device control mode 0x6043.

NMT START follows the plan (``hdfra_rt.commissioning.sdo``). The same plan is applied by
the simulated devices' own object dictionaries on the direct transport (no bus), so both
paths configure the devices identically. Never in the hot path.
"""
from __future__ import annotations

from dataclasses import dataclass

#: CiA 301 sizes (bytes) and signedness of the objects the plan writes
_SIZES = {0x1016: (4, False), 0x1017: (2, False), 0x1019: (1, False), 0x6042: (1, True), 0x6043: (1, True)}
COB_ID_INVALID = 0x80000000


@dataclass(frozen=True)
class Step:
    """One SDO transfer. ``action``: "read" (report the value), "check" (read, compare
    with ``value`` under ``compare``: "eq", "min" (>=), "profile" (low 16 bits)), or
    "write" ``value`` (``size`` bytes, ``signed``)."""

    node: str
    node_id: int
    action: str
    index: int
    sub: int
    value: int | None
    why: str
    size: int = 4
    signed: bool = False
    compare: str = "eq"

    def where(self) -> str:
        return f"0x{self.index:04X} sub {self.sub}"

    def encode(self) -> bytes:
        return int(self.value).to_bytes(self.size, "little", signed=self.signed)

    def describe(self) -> str:
        if self.action == "write":
            return f"{self.node} (0x{self.node_id:02X}) write {self.where()} = 0x{self.value & ((1 << (8 * self.size)) - 1):0{2 * self.size}X}  {self.why}"
        if self.action == "check":
            op = {"eq": "==", "min": ">=", "profile": "profile"}[self.compare]
            return f"{self.node} (0x{self.node_id:02X}) check {self.where()} {op} 0x{self.value:X}  {self.why}"
        return f"{self.node} (0x{self.node_id:02X}) read  {self.where()}  {self.why}"


def _write(node, nid, index, sub, value, why, size=None, signed=None):
    if size is None:
        size, signed = _SIZES.get(index, (4, False))
    return Step(node, nid, "write", index, sub, int(value), why, size, bool(signed))


def build_plan(profile, bus, schedule) -> list[Step]:
    """The plan for every device node of ``profile`` (a configured ``BusProfile``) with the
    [bus] settings ``bus`` (``BusSettings``) and the loop ``schedule`` (``Schedule`` of
    that profile: transmission types and start values)."""
    ids = profile.node_ids()
    ctrl_id = ids.get(profile.controller_node, 1)
    steps: list[Step] = []
    for node in profile.device_nodes():
        dev = profile.devices[node]
        nid = ids[node]
        ident = bus.identity(dev.kind)
        if ident["device_type"]:
            steps.append(Step(node, nid, "check", 0x1000, 0, ident["device_type"], "device type (bus.identity)"))
        else:
            want = profile.device_types.get(dev.kind)
            if want:
                steps.append(Step(node, nid, "check", 0x1000, 0, want, f"device profile CiA {want}", compare="profile"))
            else:
                steps.append(Step(node, nid, "read", 0x1000, 0, None, "device type"))
        for sub, key, what in ((1, "vendor_id", "vendor id"), (2, "product_code", "product code")):
            if ident[key]:
                steps.append(Step(node, nid, "check", 0x1018, sub, ident[key], what))
            else:
                steps.append(Step(node, nid, "read", 0x1018, sub, None, what))
        steps.append(Step(node, nid, "check", 0x1018, 3, ident["revision_min"], "revision", compare="min"))
        steps.append(Step(node, nid, "read", 0x1018, 4, None, "serial number"))
        for (index, sub), want in sorted(profile.checks.get(dev.kind, {}).items()):
            steps.append(Step(node, nid, "check", index, sub, want, "the DBC's scale assumes this"))
        if dev.kind == "encoder" and profile.pdos:
            steps.append(Step(node, nid, "check", 0x6001, 0, bus["encoder_counts_per_rev"],
                              "counts per revolution (bus.encoder_counts_per_rev)"))
        steps.append(_write(node, nid, 0x1017, 0, bus["heartbeat_producer_ms"], "producer heartbeat time (ms)"))
        if dev.kind == "valve":
            steps.append(_write(node, nid, 0x1016, 1, (ctrl_id << 16) | bus["heartbeat_consumer_ms"],
                                f"consumer heartbeat: controller 0x{ctrl_id:02X}, {bus['heartbeat_consumer_ms']} ms"))
        if profile.pdos and profile.has("sync.counter"):
            steps.append(_write(node, nid, 0x1019, 0, profile.sync_counter_overflow, "SYNC counter overflow"))
        for pdo in profile.pdos:
            if pdo.node == node:
                steps.extend(_pdo_steps(pdo, nid, profile, bus, schedule))
        if dev.kind == "valve" and profile.pdos:
            steps.append(_write(node, nid, 0x6042, 0, bus["valve_device_mode"], "device mode"))
            steps.append(_write(node, nid, 0x6043, 0, bus["valve_control_mode"], "device control mode"))
    return steps


def _pdo_steps(pdo, nid, profile, bus, schedule) -> list[Step]:
    node = pdo.node
    cob = profile.db.get_message_by_name(pdo.message).frame_id
    c, m = pdo.comm_index, pdo.map_index
    label = f"{pdo.direction.upper()}{pdo.number} {pdo.message}"
    out = [_write(node, nid, c, 1, COB_ID_INVALID | cob, f"{label}: disable while mapping"),
           _write(node, nid, m, 0, 0, f"{label}: clear mapping", 1, False)]
    for i, entry in enumerate(pdo.mapping_entries(), 1):
        out.append(_write(node, nid, m, i, entry, f"{label}: map 0x{entry >> 16:04X} sub {(entry >> 8) & 0xFF}"))
    out.append(_write(node, nid, m, 0, len(pdo.objects), f"{label}: {len(pdo.objects)} objects", 1, False))
    if pdo.direction == "tpdo":
        ttype, start = schedule.transmission(pdo.message)
        out.append(_write(node, nid, c, 2, ttype, f"{label}: synchronous, every {ttype} SYNC", 1, False))
        if start is not None:
            out.append(_write(node, nid, c, 6, start, f"{label}: SYNC start value", 1, False))
    else:
        out.append(_write(node, nid, c, 2, 1, f"{label}: synchronous (applied at the next SYNC)", 1, False))
        out.append(_write(node, nid, c, 5, bus["valve_rpdo_timeout_ms"], f"{label}: deadline monitoring (ms)", 2, False))
    out.append(_write(node, nid, c, 1, cob, f"{label}: COB-ID 0x{cob:03X}, valid"))
    return out
