"""Bus profiles: which DBC, which signal plays which role, which device is which node.

A profile is data, not code (cantools builds every codec from the database; so do we):

    can_dbc/<name>.toml   description, the DBC file, [devices], [roles], [[schedule]],
                          and [e2e] (the CRC and alive-counter signals) when the profile
                          protects its frames; ``extends = "NAME"`` takes another
                          profile's file and changes only what it says
    can_dbc/<dbc>         every frame layout (the bus contract)

Profiles shipped: ``cia`` (off-the-shelf CiA 301/406/408 devices, the default: each
valve's RPDO1 on its pre-defined COB-ID, 500 Hz), ``cia-shared`` (the same devices, the
three RPDO1s in one frame at 1 kHz through CiA 301 dummy mapping) and ``hdfra-e2e``
(this project's CRC-8 + alive-counter contract). ``load_profile(name)``
returns a validated ``BusProfile``; ``BusProfile.configured(node_ids, sync_counter_overflow)``
the profile as a configuration sets it up: node ids moved (every COB-ID of the pre-defined
connection set follows: DBC message attributes ``CobIdBase`` + node id of ``CobIdNode``)
and the SYNC counter on or off. ``BusProfile.db`` is then the effective database: the codec,
the kernel filters, the schedule and captures all read it (``write_dbc`` saves it for
``cantools decode``).

Roles (docs/can.md "Profiles") are dotted names; a template ``"Message.Signal"`` may
contain ``{J}`` (joint J1..J3) or ``{N}`` (a DBC node name). ``role(name, joint=, node=)``
resolves one, or returns None for a role the profile does not have.
"""
from __future__ import annotations

import copy
import functools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from ..errors import ConfigError

PROFILE_DIR = Path(__file__).resolve().parents[2] / "can_dbc"
DEFAULT_PROFILE = "cia"
JOINTS = ("J1", "J2", "J3")
DEVICE_KINDS = ("valve", "encoder", "pressure", "strain")

#: every role a profile may name, with whether the controller needs it ("required") and
#: what it is. Templates use {J} for per-joint roles and {N} for per-node ones.
ROLES: dict[str, tuple[bool, str]] = {
    "nmt.command": (True, "NMT command specifier (CiA 301)"),
    "nmt.node_id": (True, "NMT addressed node (0 = all)"),
    "sync": (True, "the SYNC message (message only)"),
    "sync.counter": (False, "SYNC counter signal (absent: SYNC without counter)"),
    "heartbeat.state": (True, "{N}: NMT state in the heartbeat / boot-up"),
    "emcy.code": (True, "{N}: EMCY error code"),
    "emcy.register": (True, "{N}: EMCY error register"),
    "sdo.request": (True, "{N}: SDO client -> server message (message only)"),
    "sdo.response": (True, "{N}: SDO server -> client message (message only)"),
    "estop.active": (False, "E-stop frame: active flag (absent: E-stop through control words and NMT)"),
    "estop.reason": (False, "E-stop frame: reason code"),
    "valve.status_word": (True, "{J}: CiA 408 device status word"),
    "valve.actual_current": (False, "{J}: coil current reported by the amplifier (A)"),
    "valve.spool_position": (True, "{J}: spool position actual value (fraction of full stroke)"),
    "valve.control_word": (True, "{J}: CiA 408 device control word"),
    "valve.setpoint": (True, "{J}: setpoint: unit A = coil current, unit 1 = fraction of full stroke"),
    "encoder.position": (True, "{J}: joint position: unit rad, or unit counts (bus.encoder_* convert)"),
    "encoder.status": (False, "{J}: encoder status (DBC table: OK, WARNING, ALARM)"),
    "pressure.a": (True, "{J}: chamber A / port A pressure (Pa)"),
    "pressure.b": (True, "{J}: chamber B / port B pressure (Pa)"),
    "pressure.status": (False, "{J}: transducer status (DBC table)"),
    "strain.gauge1": (True, "bending strain at gauge 1 (m/m)"),
    "strain.gauge2": (True, "bending strain at gauge 2 (m/m)"),
    "strain.status": (False, "strain node status (DBC table)"),
}
#: roles whose template carries a message only, not a signal
MESSAGE_ROLES = ("sync", "sdo.request", "sdo.response")


@dataclass(frozen=True)
class RoleRef:
    """One resolved role: a DBC message and (for signal roles) one of its signals."""

    message: str
    signal: str | None = None

    def __str__(self) -> str:
        return self.message if self.signal is None else f"{self.message}.{self.signal}"


@dataclass(frozen=True)
class DeviceSpec:
    node: str
    kind: str          # valve | encoder | pressure | strain
    joint: int         # 1..3; 0 for the link-3 strain node

    @property
    def joint_name(self) -> str:
        return JOINTS[self.joint - 1] if self.joint else "L3"


@dataclass(frozen=True)
class E2eSpec:
    crc: str
    counter: str


@dataclass(frozen=True)
class PdoSpec:
    """One process-data message as the device maps it (the profile's [pdo] table)."""

    message: str
    node: str                     # the device that sends (TPDO) or receives (RPDO) it
    direction: str                # "tpdo" | "rpdo"
    number: int                   # 1..4 (comm. parameter 0x1800/0x1400 + number - 1)
    objects: tuple                # ((index, sub, bits), ...) in DBC data-signal order

    @property
    def comm_index(self) -> int:
        return (0x1800 if self.direction == "tpdo" else 0x1400) + self.number - 1

    @property
    def map_index(self) -> int:
        return (0x1A00 if self.direction == "tpdo" else 0x1600) + self.number - 1

    def mapping_entries(self) -> tuple[int, ...]:
        """The 32-bit mapping entries (index << 16 | sub << 8 | bit length)."""
        return tuple((i << 16) | (s << 8) | b for i, s, b in self.objects)


@dataclass
class BusProfile:
    """A validated profile (see the module docstring). Build with ``load_profile``."""

    name: str
    source: str
    description: str
    dbc_path: Path
    db: object
    devices: dict[str, DeviceSpec]
    roles: dict[str, str]
    schedule_table: tuple[dict, ...]
    e2e: E2eSpec | None
    pdos: tuple = ()                   # PdoSpec per DBC message ({J} expanded)
    device_types: dict = field(default_factory=dict)   # kind -> CiA profile number (0x1000 low word)
    checks: dict = field(default_factory=dict)         # kind -> {(index, sub): expected value}
    sync_counter_overflow: int = 0
    fixed_sync_counter: bool = False   # the shipped DBC's SYNC carries a counter: it stays
    _cache: dict = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ roles
    def role(self, name: str, *, joint: int | str | None = None, node: str | None = None) -> RoleRef | None:
        """Resolve a role (``joint`` 1..3 or "J1".."J3" for {J}, ``node`` for {N}), or None
        when the profile does not have it."""
        if name not in ROLES:
            raise KeyError(f"unknown role {name!r}")
        tpl = self.roles.get(name)
        if tpl is None:
            return None
        return _parse_ref(_fill(tpl, joint, node))

    def require(self, name: str, *, joint=None, node=None) -> RoleRef:
        ref = self.role(name, joint=joint, node=node)
        if ref is None:
            raise ConfigError(self.source, f"roles.{name}", "required by the controller but not given")
        return ref

    def has(self, name: str) -> bool:
        return name in self.roles

    def message_of(self, name: str, **kw) -> str | None:
        ref = self.role(name, **kw)
        return None if ref is None else ref.message

    # ------------------------------------------------------------------ devices
    def devices_of(self, kind: str) -> list[DeviceSpec]:
        return sorted((d for d in self.devices.values() if d.kind == kind), key=lambda d: d.joint)

    def device_nodes(self) -> list[str]:
        """Every device node (not the controller), in DBC order."""
        return [n.name for n in self.db.nodes if n.name in self.devices]

    def node_ids(self) -> dict[str, int]:
        from .dbc import node_ids

        return node_ids(self.db)

    @property
    def controller_node(self) -> str:
        return "Controller"

    # ------------------------------------------------------------------ schedule
    def schedule_entries(self):
        """The profile's [[schedule]] as ``hdfra_rt.can.schedule.Entry`` tuples ({J}/{N}
        expanded, in file order)."""
        from .schedule import Entry

        out = []
        for row in self.schedule_table:
            for name in _expand(row["message"], self.device_nodes()):
                out.append(Entry(name, row["trigger"], row["every"], row.get("unit", "s" if row["trigger"] == "timer" else "substep"),
                                 int(row.get("phase", 0)), row.get("note", "")))
        return tuple(out)

    def pdo(self, message: str, node: str | None = None) -> PdoSpec | None:
        """The mapping of ``message`` (on ``node``, for an RPDO several devices share)."""
        for p in self.pdos:
            if p.message == message and (node is None or p.node == node):
                return p
        return None

    def schedule(self, major_period_s: float | None = None, substeps: int | None = None):
        from .schedule import DEFAULT_MAJOR_PERIOD_S, DEFAULT_SUBSTEPS, Schedule

        return Schedule(self.schedule_entries(),
                        DEFAULT_MAJOR_PERIOD_S if major_period_s is None else major_period_s,
                        DEFAULT_SUBSTEPS if substeps is None else substeps, self.db,
                        sync_counter=self.has("sync.counter"))

    # ------------------------------------------------------------------ configuration
    def configured(self, node_ids: Mapping[str, int] | None = None,
                   sync_counter_overflow: int | None = None) -> "BusProfile":
        """This profile with node ids moved and the SYNC counter set (None: unchanged).

        Every COB-ID of a node (DBC attributes CobIdBase/CobIdNode) follows its node id.
        ``sync_counter_overflow``: 0 = SYNC without counter (0 bytes), 2..240 = a counter
        byte 1..overflow (CiA 301 0x1019). A profile whose SYNC always carries a counter
        (hdfra-e2e) accepts only its own value."""
        ids = {k: int(v) for k, v in (node_ids or {}).items()}
        key = (tuple(sorted(ids.items())), sync_counter_overflow)
        if key in self._cache:
            return self._cache[key]
        db = copy.deepcopy(self.db)
        current = self.node_ids()
        for node, nid in ids.items():
            if node not in current:
                raise ConfigError("[bus]", f"node_id.{node}", f"no node {node!r} in profile {self.name}")
            if not 1 <= nid <= 127:
                raise ConfigError("[bus]", f"node_id.{node}", f"node id {nid} outside 1..127")
        merged = {**current, **ids}
        dup = _duplicates(merged)
        if dup:
            raise ConfigError("[bus]", "node_id", f"node id {dup[1]} given to both {dup[0][0]} and {dup[0][1]}")
        roles = dict(self.roles)
        if ids:
            for node in db.nodes:
                if node.name in merged and node.dbc is not None and "NodeId" in node.dbc.attributes:
                    node.dbc.attributes["NodeId"].value = merged[node.name]
            for msg in db.messages:
                attrs = msg.dbc.attributes if msg.dbc is not None else {}
                if "CobIdNode" in attrs and attrs["CobIdNode"].value:
                    owner = attrs["CobIdNode"].value
                    msg.frame_id = int(attrs["CobIdBase"].value) + merged[owner]
        overflow = self.sync_counter_overflow
        if sync_counter_overflow is not None and int(sync_counter_overflow) != overflow:
            overflow = int(sync_counter_overflow)
            if self.fixed_sync_counter:
                raise ConfigError("[bus]", "sync_counter_overflow",
                                  f"profile {self.name}: the SYNC always carries its counter (1..{self.sync_counter_overflow})")
            if overflow and not 2 <= overflow <= 240:
                raise ConfigError("[bus]", "sync_counter_overflow", f"{overflow}: expected 0 (no counter) or 2..240")
            sync = self.require("sync").message
            _set_sync_counter(db, sync, overflow, self.device_nodes())
            if overflow:
                roles["sync.counter"] = f"{sync}.SyncCounter"
            else:
                roles.pop("sync.counter", None)
        ids_seen: dict[int, str] = {}
        for msg in db.messages:
            if msg.frame_id in ids_seen:
                raise ConfigError("[bus]", "node_id",
                                  f"COB-ID 0x{msg.frame_id:03X} of {msg.name} collides with {ids_seen[msg.frame_id]}")
            ids_seen[msg.frame_id] = msg.name
        db.refresh()
        out = BusProfile(self.name, self.source, self.description, self.dbc_path, db, self.devices, roles,
                         self.schedule_table, self.e2e, self.pdos, self.device_types, self.checks,
                         overflow, self.fixed_sync_counter)
        self._cache[key] = out
        return out

    def write_dbc(self, path: str | Path) -> Path:
        """Save the effective database (node ids and SYNC as configured) as a DBC file, for
        ``cantools decode`` of captures made with this configuration."""
        path = Path(path)
        path.write_text(self.db.as_dbc_string())
        return path

    def describe(self) -> dict:
        return {"name": self.name, "description": self.description, "dbc": self.dbc_path.name,
                "e2e": self.e2e is not None, "sync_counter_overflow": self.sync_counter_overflow,
                "node_ids": self.node_ids()}

    def __repr__(self) -> str:
        return f"BusProfile({self.name!r}, {self.dbc_path.name}, sync_counter={self.sync_counter_overflow})"


# ---------------------------------------------------------------------------- loading
def list_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


def load_profile(name: str | BusProfile | None = None) -> BusProfile:
    """The profile named ``name`` (a name in can_dbc/, or a path to a profile TOML), as
    shipped (default node ids and SYNC). ``None``: the default profile."""
    if isinstance(name, BusProfile):
        return name
    if name is not None and not isinstance(name, (str, Path)):
        raise TypeError(f"a bus profile is a BusProfile or a profile name, not {type(name).__name__}")
    name = name or DEFAULT_PROFILE
    p = Path(name)
    if p.suffix == ".toml" or p.is_file():
        path = p
    else:
        path = PROFILE_DIR / f"{name}.toml"
        if not path.is_file():
            raise ConfigError("--bus-profile", "profile",
                              f"unknown bus profile {name!r}; profiles: {', '.join(list_profiles())}")
    return _load(str(path.resolve()))


@functools.lru_cache(maxsize=16)
def _load(path: str) -> BusProfile:
    from .dbc import load_dbc

    src = path
    tree = _read_tree(path)
    known = {"description", "dbc", "devices", "roles", "schedule", "e2e", "pdo", "device_type", "checks"}
    for k in tree:
        if k not in known:
            raise ConfigError(src, k, f"unknown key (expected one of {', '.join(sorted(known))})")
    if "dbc" not in tree:
        raise ConfigError(src, "dbc", "missing: the profile's DBC file")
    dbc_path = (Path(path).parent / tree["dbc"]).resolve()
    db = load_dbc(dbc_path)
    node_names = [n.name for n in db.nodes]
    if "Controller" not in node_names:
        raise ConfigError(str(dbc_path), "BU_", "the DBC has no node named Controller")

    devices = {}
    for node, spec in tree.get("devices", {}).items():
        key = f"devices.{node}"
        if node not in node_names:
            raise ConfigError(src, key, f"no node {node!r} in {dbc_path.name}")
        if not isinstance(spec, dict) or spec.get("kind") not in DEVICE_KINDS:
            raise ConfigError(src, key, f"expected {{kind = one of {', '.join(DEVICE_KINDS)}, joint = 0..3}}")
        joint = spec.get("joint")
        if not isinstance(joint, int) or not 0 <= joint <= 3:
            raise ConfigError(src, key, "joint must be an integer 0..3")
        devices[node] = DeviceSpec(node, spec["kind"], joint)
    for kind, n in (("valve", 3), ("encoder", 3), ("pressure", 3), ("strain", 1)):
        have = [d for d in devices.values() if d.kind == kind]
        if len(have) != n:
            raise ConfigError(src, "devices", f"expected {n} {kind} device(s), found {len(have)}")
        if kind != "strain" and sorted(d.joint for d in have) != [1, 2, 3]:
            raise ConfigError(src, "devices", f"the {kind} devices must cover joints 1, 2, 3")

    roles = {}
    for role, tpl in tree.get("roles", {}).items():
        if role not in ROLES:
            raise ConfigError(src, f"roles.{role}", f"unknown role (roles: {', '.join(ROLES)})")
        if not isinstance(tpl, str) or not tpl:
            raise ConfigError(src, f"roles.{role}", "expected \"Message\" or \"Message.Signal\"")
        roles[role] = tpl
    e2e = None
    if "e2e" in tree:
        t = tree["e2e"]
        if not isinstance(t, dict) or set(t) != {"crc", "counter"}:
            raise ConfigError(src, "e2e", "expected crc = \"SIGNAL\" and counter = \"SIGNAL\"")
        e2e = E2eSpec(str(t["crc"]), str(t["counter"]))
    schedule = tuple(tree.get("schedule", ()))
    for i, row in enumerate(schedule):
        for k in ("message", "trigger", "every"):
            if k not in row:
                raise ConfigError(src, f"schedule[{i}].{k}", "missing")
    device_types = {}
    for kind, num in tree.get("device_type", {}).items():
        if kind not in DEVICE_KINDS or not isinstance(num, int) or not 0 < num < 0x10000:
            raise ConfigError(src, f"device_type.{kind}", "expected a device kind = CiA profile number")
        device_types[kind] = num
    checks = {}
    for kind, table in tree.get("checks", {}).items():
        if kind not in DEVICE_KINDS or not isinstance(table, dict):
            raise ConfigError(src, f"checks.{kind}", f"expected [checks.<kind>], kind one of {', '.join(DEVICE_KINDS)}")
        checks[kind] = {_parse_object(k, src, f"checks.{kind}.{k}"): int(v) for k, v in table.items()}
    pdos = _load_pdos(tree.get("pdo", {}), db, devices, src)
    prof = BusProfile(Path(path).stem, src, str(tree.get("description", "")), dbc_path, db, devices, roles,
                      schedule, e2e, pdos, device_types, checks)
    _validate_roles(prof)
    if prof.has("sync.counter"):
        sig = db.get_message_by_name(prof.require("sync.counter").message).get_signal_by_name(
            prof.require("sync.counter").signal)
        prof.sync_counter_overflow = int(sig.maximum) if sig.maximum is not None else 240
        prof.fixed_sync_counter = True
    prof.schedule(None, None)          # validates the schedule against the DBC
    return prof


def _read_tree(path: str, _seen: tuple = ()) -> dict:
    """A profile file's tree, with ``extends = "NAME"`` resolved: the named profile's tree
    (same folder) with this file's tables merged over it key by key (a [pdo] entry set to
    false removes the parent's), its [[schedule]] entries replacing the parent's of the same
    message (``remove = true`` drops one), and any other key replacing the parent's."""
    try:
        with open(path, "rb") as fh:
            tree = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(path, "(file)", "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "(syntax)", f"malformed TOML: {exc}") from None
    parent_name = tree.pop("extends", None)
    if parent_name is None:
        return tree
    parent_path = str(Path(path).with_name(f"{parent_name}.toml"))
    if not Path(parent_path).is_file() or parent_path in _seen:
        raise ConfigError(path, "extends", f"no profile {parent_name!r} to extend (or a cycle)")
    base = _read_tree(parent_path, _seen + (path,))
    for key, value in tree.items():
        if key == "schedule":
            rows = {r["message"]: dict(r) for r in base.get("schedule", ())}
            order = [r["message"] for r in base.get("schedule", ())]
            for r in value:
                if r.get("remove"):
                    rows.pop(r["message"], None)
                    continue
                if r["message"] not in rows:
                    order.append(r["message"])
                rows[r["message"]] = dict(r)
            base["schedule"] = [rows[m] for m in order if m in rows]
        elif isinstance(value, dict) and isinstance(base.get(key), dict):
            merged = dict(base[key])
            for k, v in value.items():
                if v is False:
                    merged.pop(k, None)
                else:
                    merged[k] = v
            base[key] = merged
        else:
            base[key] = value
    return base


def _validate_roles(prof: BusProfile) -> None:
    db = prof.db
    msgs = {m.name: m for m in db.messages}
    nodes = prof.device_nodes()
    for role, (required, _doc) in ROLES.items():
        tpl = prof.roles.get(role)
        if tpl is None:
            if required:
                raise ConfigError(prof.source, f"roles.{role}", "required role missing")
            continue
        for text in _expand(tpl, nodes + (["Controller"] if "{N}" in tpl and role == "heartbeat.state" else [])):
            ref = _parse_ref(text)
            key = f"roles.{role}"
            if ref.message not in msgs:
                raise ConfigError(prof.source, key, f"{text}: no message {ref.message!r} in {prof.dbc_path.name}")
            if role in MESSAGE_ROLES:
                if ref.signal is not None:
                    raise ConfigError(prof.source, key, "names a message, not a signal")
                continue
            if ref.signal is None:
                raise ConfigError(prof.source, key, "expected \"Message.Signal\"")
            if ref.signal not in [s.name for s in msgs[ref.message].signals]:
                raise ConfigError(prof.source, key, f"{text}: no signal {ref.signal!r} in {ref.message}")
    if prof.has("estop.active") != prof.has("estop.reason"):
        raise ConfigError(prof.source, "roles.estop.active", "estop.active and estop.reason go together")


def _parse_object(text: str, src: str, key: str) -> tuple[int, int]:
    try:
        i, _, sub = str(text).partition(".")
        index, subindex = int(i, 16), int(sub or "0", 0)
    except ValueError:
        raise ConfigError(src, key, f"{text!r}: expected \"0xINDEX.SUB\"") from None
    if not (0 <= index <= 0xFFFF and 0 <= subindex <= 0xFF):
        raise ConfigError(src, key, f"{text!r}: index or sub-index out of range")
    return index, subindex


def _load_pdos(table, db, devices, src) -> tuple:
    out = []
    msgs = {m.name: m for m in db.messages}
    for tpl, spec in table.items():
        key = f"pdo.{tpl}"
        if not isinstance(spec, dict) or set(spec) != {"pdo", "objects"}:
            raise ConfigError(src, key, "expected { pdo = \"tpdo1\" | \"rpdo1\" ..., objects = [\"0xINDEX.SUB\", ...] }")
        kind, num = str(spec["pdo"])[:4], str(spec["pdo"])[4:]
        if kind not in ("tpdo", "rpdo") or num not in ("1", "2", "3", "4"):
            raise ConfigError(src, key, f"pdo {spec['pdo']!r}: expected tpdo1..tpdo4 or rpdo1..rpdo4")
        for name in _expand(tpl, list(devices)):
            if name not in msgs:
                raise ConfigError(src, key, f"no message {name!r} in the DBC")
            m = msgs[name]
            sigs = list(m.signals)
            if len(sigs) != len(spec["objects"]):
                raise ConfigError(src, key, f"{name} has {len(sigs)} signals, {len(spec['objects'])} objects given")
            if kind == "tpdo":
                owners = [s for s in m.senders if s in devices]
            else:
                owners = sorted({r for s in sigs for r in s.receivers if r in devices})
            if kind == "tpdo" and len(owners) != 1:
                raise ConfigError(src, key, f"{name}: expected exactly one device sender")
            if not owners:
                raise ConfigError(src, key, f"{name}: no device receives it")
            for sig in sigs:
                if sig.byte_order != "little_endian":
                    raise ConfigError(src, key, f"{name}.{sig.name}: PDO signals must be little-endian")
            if [sg.start for sg in sigs] != [sum(x.length for x in sigs[:i]) for i in range(len(sigs))]:
                raise ConfigError(src, key, f"{name}: PDO signals must be packed from bit 0 in order")
            # "0xINDEX.SUB@Node": only that receiver maps the signal; the others map a CiA 301
            # dummy of its length (an RPDO several devices share)
            for owner in owners:
                objs = []
                for sig, obj in zip(sigs, spec["objects"]):
                    text, _, only = str(obj).partition("@")
                    if only and only not in owners:
                        raise ConfigError(src, key, f"{obj!r}: {only} does not receive {name}")
                    if only and only != owner:
                        if sig.length not in _DUMMY_OF_BITS:
                            raise ConfigError(src, key, f"{name}.{sig.name}: no CiA 301 dummy of {sig.length} bits")
                        objs.append((_DUMMY_OF_BITS[sig.length], 0, sig.length))
                    else:
                        objs.append((*_parse_object(text, src, key), sig.length))
                out.append(PdoSpec(name, owner, kind, int(num), tuple(objs)))
    return tuple(out)


#: CiA 301 dummy entry (the unsigned data type) of each field length
_DUMMY_OF_BITS = {8: 0x0005, 16: 0x0006, 32: 0x0007}


# ---------------------------------------------------------------------------- helpers
def _fill(tpl: str, joint, node) -> str:
    if "{J}" in tpl:
        if joint is None:
            raise KeyError(f"role template {tpl!r} needs a joint")
        tpl = tpl.replace("{J}", joint if isinstance(joint, str) else JOINTS[int(joint) - 1])
    if "{N}" in tpl:
        if node is None:
            raise KeyError(f"role template {tpl!r} needs a node")
        tpl = tpl.replace("{N}", node)
    return tpl


def _expand(tpl: str, nodes) -> list[str]:
    if "{J}" in tpl:
        return [tpl.replace("{J}", j) for j in JOINTS]
    if "{N}" in tpl:
        return [tpl.replace("{N}", n) for n in nodes]
    return [tpl]


def _parse_ref(text: str) -> RoleRef:
    msg, _, sig = text.partition(".")
    return RoleRef(msg, sig or None)


def _duplicates(ids: Mapping[str, int]):
    seen: dict[int, str] = {}
    for node, nid in ids.items():
        if nid in seen:
            return ((seen[nid], node), nid)
        seen[nid] = node
    return None


def _set_sync_counter(db, sync_name: str, overflow: int, receivers) -> None:
    """Give the SYNC message of ``db`` one counter byte 1..overflow, or none (0)."""
    from cantools.database.can import Message, Signal

    old = db.get_message_by_name(sync_name)
    signals = []
    if overflow:
        signals.append(Signal("SyncCounter", 0, 8, byte_order="little_endian", is_signed=False,
                              minimum=1, maximum=overflow, receivers=list(receivers),
                              comment="CiA 301 SYNC counter 1..0x1019"))
    new = Message(frame_id=old.frame_id, name=old.name, length=1 if overflow else 0, signals=signals,
                  senders=list(old.senders), comment=old.comment, dbc_specifics=old.dbc, strict=True)
    db.messages[db.messages.index(old)] = new
