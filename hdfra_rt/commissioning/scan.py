"""Finding the CANopen nodes on a bus and reading who they are (``hdfra-rt scan``).

``scan(bus, window_s)``: canopen's ``NodeScanner`` on an ``SdoLink`` collects every node id
that shows itself (heartbeat, SDO answer, TPDO, EMCY) while it probes ids 1..127 with an SDO
read of 0x1000, for ``window_s`` seconds; then each node found is read by SDO: device type
0x1000, identity 0x1018 sub 1..4, device name 0x1008 (segmented when longer than 4 bytes).
The NMT state comes from heartbeats seen in the window ("unknown" without one); the profile
from the device type's low 16 bits. With a bus profile and [bus] settings (``--config``) each
node is matched against the configured device at its id, and configured nodes not found are
listed. Nothing is written and no NMT command is sent.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from .sdo import NMT_STATE_NAMES, SdoLink, profile_name

IDENTITY = (("vendor_id", 1), ("product_code", 2), ("revision", 3), ("serial", 4))


@dataclass
class ScannedNode:
    node_id: int
    state: str = "unknown"
    device_type: int | None = None
    vendor_id: int | None = None
    product_code: int | None = None
    revision: int | None = None
    serial: int | None = None
    name: str | None = None
    errors: dict = field(default_factory=dict)      # object -> what went wrong reading it
    configured: str | None = None                   # the configured device at this id
    match: str | None = None                        # "ok" or what differs

    @property
    def profile(self) -> str:
        return "unknown" if self.device_type is None else profile_name(self.device_type)

    def as_dict(self) -> dict:
        out = {"node_id": self.node_id, "state": self.state, "device_type": self.device_type,
               "profile": self.profile}
        for key, _sub in IDENTITY:
            out[key] = getattr(self, key)
        out["name"] = self.name
        if self.configured is not None or self.match is not None:
            out.update(configured=self.configured, match=self.match)
        if self.errors:
            out["errors"] = self.errors
        return out


@dataclass
class ScanReport:
    nodes: list[ScannedNode]
    window_s: float
    missing: list[tuple[str, int]] = field(default_factory=list)   # configured, not found
    profile: str | None = None

    def as_dict(self) -> dict:
        return {"window_s": self.window_s, "profile": self.profile, "nodes": [n.as_dict() for n in self.nodes],
                "missing": [{"node": name, "node_id": nid} for name, nid in self.missing]}

    def table(self) -> str:
        if not self.nodes:
            lines = [f"no CANopen node answered within {self.window_s:g} s"]
        else:
            lines = [f"{'id':>4}  {'state':<15} {'device type':<11} {'profile':<27} {'vendor':<10} "
                     f"{'product':<10} {'revision':<10} {'serial':<10} configured"]
            for n in self.nodes:
                def h(v):
                    return "-" if v is None else f"0x{v:08X}"
                conf = "" if n.configured is None and n.match is None else \
                    f"{n.configured or '(none)'}: {n.match}"
                lines.append(f"0x{n.node_id:02X}  {n.state:<15} {h(n.device_type):<11} {n.profile:<27} "
                             f"{h(n.vendor_id):<10} {h(n.product_code):<10} {h(n.revision):<10} "
                             f"{h(n.serial):<10} {conf}")
                for what, err in n.errors.items():
                    lines.append(f"      {what}: {err}")
        for name, nid in self.missing:
            lines.append(f"missing: {name} (0x{nid:02X}) is configured but did not answer")
        return "\n".join(lines)


def scan(bus, window_s: float = 1.0, *, sdo_timeout_s: float = 0.5, settings=None, profile=None,
         exclude=()) -> ScanReport:
    """Scan the open ``bus`` (see the module docstring). ``settings``/``profile``: a
    ``BusSettings`` and a configured ``BusProfile`` to match the nodes against (both or
    neither); ``exclude``: node ids not to report (e.g. the controller's own)."""
    import can
    from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

    from ..errors import DeviceError
    from .sdo import abort_meaning

    with SdoLink(bus, sdo_timeout_s) as link:
        scanner = link.network.scanner
        scanner.reset()
        link.watch_heartbeats(range(1, 128))
        t0 = time.monotonic()
        try:
            for nid in range(1, 128):
                if nid not in exclude:
                    link.probe(nid)
                    if nid % 16 == 0:
                        time.sleep(0.002)          # let a real controller's transmit queue drain
        except can.CanError as exc:
            raise DeviceError(f"scan: cannot send on the bus: {exc}") from None
        time.sleep(max(0.0, window_s - (time.monotonic() - t0)))
        states = link.heartbeat_states()
        found = sorted(set(scanner.nodes) - set(exclude))
        nodes = []
        for nid in found:
            n = ScannedNode(nid)
            if nid in states:
                n.state = NMT_STATE_NAMES.get(states[nid], f"0x{states[nid]:02X}")
            for attr, index, sub in [("device_type", 0x1000, 0)] + [(k, 0x1018, s) for k, s in IDENTITY] \
                    + [("name", 0x1008, 0)]:
                try:
                    data = link.upload(nid, index, sub)
                except SdoAbortedError as exc:
                    n.errors[f"0x{index:04X} sub {sub}"] = f"SDO abort 0x{exc.code:08X} {abort_meaning(exc.code)}"
                    continue
                except SdoCommunicationError as exc:
                    n.errors[f"0x{index:04X} sub {sub}"] = str(exc)
                    if "No SDO response" in str(exc):
                        break                      # the node does not answer SDO: do not wait for each object
                    continue
                except can.CanError as exc:
                    raise DeviceError(f"scan: cannot send on the bus: {exc}") from None
                if attr == "name":
                    n.name = data.rstrip(b"\0").decode("latin-1")
                else:
                    setattr(n, attr, int.from_bytes(data, "little"))
            nodes.append(n)
    report = ScanReport(nodes, window_s, profile=None if profile is None else profile.name)
    if profile is not None:
        _match(report, settings, profile)
    return report


def _match(report: ScanReport, settings, profile) -> None:
    ids = profile.node_ids()
    by_id = {nid: name for name, nid in ids.items() if name in profile.devices}
    seen = set()
    for n in report.nodes:
        name = by_id.get(n.node_id)
        if name is None:
            n.match = "not in the configuration"
            continue
        seen.add(name)
        n.configured = name
        kind = profile.devices[name].kind
        ident = settings.identity(kind) if settings is not None else {}
        problems = []
        want_type = ident.get("device_type") or 0
        want_profile = profile.device_types.get(kind)
        if n.device_type is None:
            problems.append("device type not read")
        elif want_type and n.device_type != want_type:
            problems.append(f"device type 0x{n.device_type:08X}, expected 0x{want_type:08X}")
        elif not want_type and want_profile and n.device_type & 0xFFFF != want_profile:
            problems.append(f"{profile_name(n.device_type)}, expected CiA {want_profile}")
        for key, label in (("vendor_id", "vendor id"), ("product_code", "product code")):
            want, got = ident.get(key) or 0, getattr(n, key)
            if want and got != want:
                problems.append(f"{label} {'-' if got is None else f'0x{got:08X}'}, expected 0x{want:08X}")
        rmin = ident.get("revision_min") or 0
        if rmin and (n.revision is None or n.revision < rmin):
            problems.append(f"revision below 0x{rmin:08X}")
        n.match = "ok" if not problems else "; ".join(problems)
    report.missing = [(name, ids[name]) for name in profile.device_nodes() if name not in seen]
