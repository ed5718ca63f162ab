"""Carrying out a commissioning plan on an open bus with the ``canopen`` package (SDO client,
NMT), before the loop starts: never in the hot path (docs/deploy.md "Commissioning real
devices").

``commission(bus, cfg)`` is what ``hdfra-rt commission`` and the controller's run path call:

1. **attach** (``SdoLink``): a ``canopen.Network`` on the python-can bus the loop will use
   afterwards (``hdfra_rt.can.bus.CanBus.bus``, or a plain python-can bus), read by a
   ``can.Notifier`` thread while commissioning runs;
2. **boot**: wait for every configured node: a boot-up or heartbeat (0x700 + id), or an
   answer to an SDO read of 0x1000 (a CiA 301 device that booted before we listened never
   repeats its boot-up), up to ``bus.boot_timeout_s`` (0 = forever), with a status line every
   second naming the nodes still missing;
3. **plan** (``hdfra_rt.commissioning.plan.build_plan``): every read and check of every node
   first; then NMT ENTER_PRE_OPERATIONAL to every configured node (one still running from an
   earlier start is not reconfigured while operational); then every write, in plan order;
   one SDO transfer per step (expedited or segmented as canopen chooses for the size), each
   waiting at most ``bus.sdo_timeout_s``: no device is written unless every device passed
   its checks;
4. **hand back**: the Notifier thread stopped and joined, no listener left on the bus, the
   bus not shut down (the loop drains it itself from here on);
5. **start**: NMT START to every configured node (not to the whole bus).

Every failure is a ``CommissioningError`` (a ``UserError``: one line, exit code 2) raised
before any NMT START, naming the node, its id, the object and what went wrong: an SDO abort
with its CiA 301 meaning, no SDO answer, a wrong device type, another vendor or product, a
revision below the minimum, a failed check, a node that never appeared.
"""
from __future__ import annotations

import math
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping

from ..errors import DeviceError, UserError
from .plan import Step, build_plan

#: NMT command specifiers (CiA 301)
NMT_START = 0x01
NMT_ENTER_PRE_OPERATIONAL = 0x80
#: NMT states in heartbeats (CiA 301); 0 is the boot-up message
NMT_STATE_NAMES = {0: "BOOT-UP", 4: "STOPPED", 5: "OPERATIONAL", 127: "PRE-OPERATIONAL"}
#: how long a Notifier thread blocks in recv: bounds the time to hand the bus back
NOTIFIER_POLL_S = 0.02
STATUS_EVERY_S = 1.0
#: SDO requests per transfer before "no SDO answer" (the first and two repeats)
SDO_ATTEMPTS = 3

Progress = Callable[[str], None]


def stderr_lines(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class CommissioningError(UserError):
    """A device failed commissioning. ``node``/``node_id``/``index``/``sub`` say where (None
    when the error concerns several nodes); ``kind`` what: abort, timeout, device_type,
    vendor_id, product_code, revision, check, boot_timeout, bus."""

    def __init__(self, message: str, *, kind: str, node: str | None = None, node_id: int | None = None,
                 index: int | None = None, sub: int | None = None, abort_code: int | None = None):
        super().__init__(message)
        # exit 2 for every kind, a node that never appeared included: within the wait the
        # user chose it is a fact to fix (power, node id, bit rate), not a state to retry;
        # the systemd unit waits for late nodes instead (--boot-timeout 0, docs/deploy.md)
        self.kind = kind
        self.node = node
        self.node_id = node_id
        self.index = index
        self.sub = sub
        self.abort_code = abort_code
        self.report: CommissioningReport | None = None     # what was done before the failure

    def __reduce__(self):
        # picklable (a HIL worker process hands it back to its parent); the report stays behind
        return _rebuild_error, (str(self), self.kind, self.node, self.node_id, self.index, self.sub,
                                self.abort_code)


def _rebuild_error(message, kind, node, node_id, index, sub, abort_code) -> CommissioningError:
    return CommissioningError(message, kind=kind, node=node, node_id=node_id, index=index, sub=sub,
                              abort_code=abort_code)


def abort_meaning(code: int) -> str:
    """The CiA 301 meaning of an SDO abort code (canopen's table), lower-case."""
    from canopen.sdo.exceptions import SdoAbortedError

    text = SdoAbortedError.CODES.get(int(code))
    if text is None:
        return "abort code not defined by CiA 301 (manufacturer-specific?)"
    return text[0].lower() + text[1:]


# ---------------------------------------------------------------------------- the link
class SdoLink:
    """A ``canopen.Network`` attached to an open python-can bus for the time of a ``with``
    block. ``bus``: a python-can bus or anything holding one in ``.bus`` (CanBus). On exit the
    Notifier thread is stopped and joined and every subscription dropped; the bus stays open.
    """

    def __init__(self, bus, sdo_timeout_s: float = 0.5):
        raw = getattr(bus, "bus", bus)
        if not hasattr(raw, "recv") or not hasattr(raw, "send"):
            raise DeviceError(f"commissioning needs a python-can bus, got {type(bus).__name__}")
        self.raw = raw
        self.sdo_timeout_s = float(sdo_timeout_s)
        # the wrapper's capture (hdfra_rt.can.capture) records the commissioning traffic too
        self.capture = getattr(bus, "capture", None) if raw is not bus else None
        self._capture_lock = threading.Lock()
        self.network = _network_class()(raw)
        self.network.link = self
        if self.capture is not None:
            self.network.listeners.append(self._capture_rx)
        self.notifier = None
        self.last_probe_t = -math.inf                           # the last boot probe sent
        self._heartbeats: dict[int, tuple[int, float]] = {}     # node id -> (state, time)
        self.booted: set[int] = set()                           # node ids whose boot-up was seen
        self._hb_event = threading.Event()
        self._hb_lock = threading.Lock()

    def _capture_rx(self, msg) -> None:
        msg.is_rx = True
        self._record(msg)

    def _record(self, msg) -> None:
        if self.capture is None:
            return
        try:
            with self._capture_lock:
                self.capture.write(msg)
        except Exception:  # noqa: BLE001 - a full disk must not stop commissioning
            self.capture = None

    # -- lifecycle
    def __enter__(self) -> "SdoLink":
        import can

        try:
            self.notifier = can.Notifier(self.raw, self.network.listeners, timeout=NOTIFIER_POLL_S)
        except ValueError as exc:            # python-can: the bus already has an active Notifier
            raise DeviceError(f"cannot commission on this bus: {exc}") from None
        self.network.notifier = self.notifier
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop and join the Notifier thread, drop every node and subscription (idempotent).
        The python-can bus is not shut down."""
        if self.notifier is not None:
            self.notifier.stop(timeout=max(1.0, 50 * NOTIFIER_POLL_S))
            readers = getattr(self.notifier, "_readers", ())      # python-can keeps no public list
            alive = [t for t in readers if isinstance(t, threading.Thread) and t.is_alive()]
            self.notifier = None
            self.network.notifier = None
            if alive:                        # would keep stealing frames from the loop
                raise DeviceError("the commissioning receive thread did not stop within 1 s")
        for nid in list(self.network.nodes):
            del self.network[nid]
        self.network.subscribers.clear()

    # -- nodes and transfers
    def node(self, node_id: int):
        """The ``canopen.RemoteNode`` of ``node_id`` (no object dictionary: raw transfers)."""
        import canopen

        if node_id not in self.network.nodes:
            node = canopen.RemoteNode(node_id, None)
            node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout_s
            # a lost frame is sent again (CiA 301 masters retry; a busy or lossy bus must
            # not fail commissioning): a node that never answers costs SDO_ATTEMPTS timeouts
            node.sdo.MAX_RETRIES = SDO_ATTEMPTS
            self.network.add_node(node)
        return self.network[node_id]

    def _fresh(self, node_id: int):
        """The node's SDO client with no stale answer waiting: transfers are one at a time,
        so anything queued before a request is the late answer of an earlier one (a boot
        probe's), which canopen would take for this transfer's."""
        sdo = self.node(node_id).sdo
        wait = self.last_probe_t + self.sdo_timeout_s - time.monotonic()
        if wait > 0:                          # a probe's answer may still be on its way
            time.sleep(wait)
        while not sdo.responses.empty():
            sdo.responses.get_nowait()
        return sdo

    def settle(self, node_id: int, quiet_s: float | None = None, limit_s: float = 5.0) -> int:
        """Drop the node's SDO answers until none has come for ``quiet_s`` (default: the SDO
        timeout, at most 0.2 s), for at most ``limit_s``: a device that answers a backlog of
        requests late (a burst of boot probes) is done before the next transfer. Returns
        how many were dropped."""
        sdo = self.node(node_id).sdo
        quiet = min(self.sdo_timeout_s, 0.2) if quiet_s is None else quiet_s
        t_end = time.monotonic() + limit_s
        dropped = 0
        last = time.monotonic()
        while time.monotonic() < t_end and time.monotonic() - last < quiet:
            if sdo.responses.empty():
                time.sleep(min(0.01, quiet))
                continue
            sdo.responses.get_nowait()
            dropped += 1
            last = time.monotonic()
        return dropped

    def upload(self, node_id: int, index: int, sub: int) -> bytes:
        return bytes(self._fresh(node_id).upload(index, sub))

    def download(self, node_id: int, index: int, sub: int, data: bytes) -> None:
        self._fresh(node_id).download(index, sub, data)

    def send(self, can_id: int, data: bytes) -> None:
        self.network.send_message(can_id, data)

    def nmt(self, command: int, node_id: int) -> None:
        """One NMT command to one node (0 = every node on the bus)."""
        self.send(0x000, bytes((command, node_id)))

    def probe(self, node_id: int) -> None:
        """The presence probe canopen's NodeScanner sends: an SDO upload request of 0x1000
        (any answer, even an abort, proves the node is there)."""
        from canopen.sdo.constants import REQUEST_UPLOAD

        self.last_probe_t = time.monotonic()
        self.send(0x600 + node_id, struct.pack("<BHB4x", REQUEST_UPLOAD, 0x1000, 0))

    # -- heartbeats
    def watch_heartbeats(self, node_ids: Iterable[int]) -> None:
        for nid in node_ids:
            self.network.subscribe(0x700 + nid, self._on_heartbeat)

    def _on_heartbeat(self, can_id: int, data, timestamp: float) -> None:
        if len(data) < 1:
            return
        with self._hb_lock:
            self._heartbeats[can_id - 0x700] = (data[0] & 0x7F, time.monotonic())
            if data[0] & 0x7F == 0:
                self.booted.add(can_id - 0x700)
        self._hb_event.set()

    def heartbeat_states(self) -> dict[int, int]:
        with self._hb_lock:
            return {nid: s for nid, (s, _t) in self._heartbeats.items()}

    def wake(self) -> None:
        """End a ``wait_heartbeat`` early (another sign of life arrived)."""
        self._hb_event.set()

    def wait_heartbeat(self, timeout_s: float) -> None:
        self._hb_event.wait(timeout_s)
        self._hb_event.clear()


def _network_class():
    """``canopen.Network`` whose sends also reach the link's capture (built lazily: canopen
    is imported only when commissioning runs)."""
    global _NETWORK_CLASS
    if _NETWORK_CLASS is None:
        import can
        import canopen

        class CapturedNetwork(canopen.Network):
            link: "SdoLink | None" = None

            def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
                super().send_message(can_id, data, remote)
                if self.link is not None and self.link.capture is not None:
                    self.link._record(can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False,
                                                  is_remote_frame=remote, is_rx=False, timestamp=time.time()))

        _NETWORK_CLASS = CapturedNetwork
    return _NETWORK_CLASS


_NETWORK_CLASS = None


def send_frame(bus, can_id: int, data: bytes) -> None:
    """One frame on ``bus`` outside the link (a CanBus counts and captures it); raises
    ``can.CanError`` when it cannot be queued."""
    import can

    if hasattr(bus, "send_frame"):
        if not bus.send_frame(can_id, data):
            last = bus.stats.events[-1].detail if getattr(bus, "stats", None) and bus.stats.events else "send failed"
            raise can.CanOperationError(last)
        return
    bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


# ---------------------------------------------------------------------------- report
@dataclass
class StepResult:
    """One step as carried out: ``value`` read (read/check) or written (write; None when a
    dry run skipped it), ``ok``, and the transfer's duration."""

    step: Step
    value: int | None
    ok: bool = True
    done: bool = True              # False: a write a dry run did not make
    ms: float = 0.0
    problem: str = ""

    def line(self) -> str:
        s = self.step
        text = s.describe()
        if s.action in ("read", "check") and self.value is not None:
            text += f"  -> 0x{self.value:X}"
        if not self.done:
            text += "  (dry run: not written)"
        if not self.ok:
            text += f"  FAILED: {self.problem}"
        return text

    def as_dict(self) -> dict:
        s = self.step
        out = {"action": s.action, "index": f"0x{s.index:04X}", "sub": s.sub, "why": s.why}
        if s.action == "check":
            out.update(expected=s.value, compare=s.compare, got=self.value, ok=self.ok)
        elif s.action == "read":
            out.update(value=self.value)
        else:
            out.update(value=s.value, size=s.size, signed=s.signed, written=self.done)
        if self.problem:
            out["problem"] = self.problem
        out["ms"] = round(self.ms, 3)
        return out


@dataclass
class NodeBoot:
    node: str
    node_id: int
    seen_by: str = ""              # boot-up | heartbeat | sdo ("" = never)
    state: str = "unknown"         # NMT state from the last heartbeat
    t_s: float | None = None       # since the wait began

    def as_dict(self) -> dict:
        return {"node": self.node, "node_id": self.node_id, "seen_by": self.seen_by or None,
                "state": self.state, "t_s": None if self.t_s is None else round(self.t_s, 4)}


@dataclass
class CommissioningReport:
    profile: str
    dry_run: bool
    node_ids: dict[str, int]
    boot: list[NodeBoot] = field(default_factory=list)
    results: list[StepResult] = field(default_factory=list)
    pre_operational: list[int] = field(default_factory=list)   # NMT ENTER_PRE_OPERATIONAL sent to these
    started: list[int] = field(default_factory=list)           # NMT START sent to these ids
    t_boot_s: float = 0.0
    t_plan_s: float = 0.0
    t_total_s: float = 0.0
    error: str | None = None

    @property
    def reads(self) -> list[StepResult]:
        return [r for r in self.results if r.step.action in ("read", "check")]

    @property
    def writes(self) -> list[StepResult]:
        return [r for r in self.results if r.step.action == "write"]

    def value(self, node: str, index: int, sub: int = 0) -> int | None:
        """The value read from ``node`` at ``index``/``sub`` (None if not read)."""
        for r in self.reads:
            if r.step.node == node and r.step.index == index and r.step.sub == sub:
                return r.value
        return None

    def identity(self, node: str) -> dict:
        return {"device_type": self.value(node, 0x1000), "vendor_id": self.value(node, 0x1018, 1),
                "product_code": self.value(node, 0x1018, 2), "revision": self.value(node, 0x1018, 3),
                "serial": self.value(node, 0x1018, 4)}

    def lines(self) -> list[str]:
        return [r.line() for r in self.results]

    def summary(self) -> str:
        n_w = sum(1 for r in self.writes if r.done)
        what = (f"dry run: {len(self.reads)} reads/checks, {len(self.writes)} writes not made, nothing started"
                if self.dry_run else
                f"{len(self.reads)} reads/checks, {n_w} writes, NMT START to {len(self.started)} nodes")
        return (f"commissioned {len(self.node_ids)} nodes ({self.profile}): {what} "
                f"(boot {self.t_boot_s:.2f} s, SDO {self.t_plan_s:.2f} s)")

    def as_dict(self) -> dict:
        nodes = {}
        for name, nid in self.node_ids.items():
            nodes[name] = {"node_id": nid, "identity": self.identity(name),
                           "steps": [r.as_dict() for r in self.results if r.step.node == name]}
        return {
            "profile": self.profile, "dry_run": self.dry_run,
            "boot": [b.as_dict() for b in self.boot],
            "nodes": nodes,
            "pre_operational": self.pre_operational,
            "nmt_start": self.started,
            "counts": {"reads": len(self.reads), "writes": sum(1 for r in self.writes if r.done),
                       "writes_skipped": sum(1 for r in self.writes if not r.done)},
            "t_s": {"boot": round(self.t_boot_s, 4), "plan": round(self.t_plan_s, 4),
                    "total": round(self.t_total_s, 4)},
            "error": self.error,
        }


# ---------------------------------------------------------------------------- boot
def wait_for_nodes(link: SdoLink, nodes: Mapping[str, int], timeout_s: float,
                   progress: Progress | None = None, status_every_s: float = STATUS_EVERY_S) -> list[NodeBoot]:
    """Wait until every node of ``nodes`` (name -> id) has shown itself (see the module
    docstring); ``timeout_s`` may be ``math.inf``; a status line every ``status_every_s``
    (the missing nodes are probed once a second). Raises ``CommissioningError`` (boot_timeout) naming the nodes still missing."""
    progress = progress or stderr_lines
    boots = {nid: NodeBoot(name, nid) for name, nid in nodes.items()}
    t0 = time.monotonic()
    sdo_seen: set[int] = set()

    def on_sdo(can_id, data, timestamp):
        sdo_seen.add(can_id - 0x580)
        link.wake()

    probe_error: list[str] = []             # why the last probe could not be sent, if it could not
    for nid in boots:
        link.network.subscribe(0x580 + nid, on_sdo)
    link.watch_heartbeats(boots)
    try:
        next_probe = t0
        next_status = t0 + status_every_s
        while True:
            now = time.monotonic()
            states = link.heartbeat_states()
            for nid, b in boots.items():
                if nid in states:
                    b.state = NMT_STATE_NAMES.get(states[nid], f"0x{states[nid]:02X}")
                if b.seen_by:
                    continue
                if nid in states:
                    b.seen_by = "boot-up" if nid in link.booted else "heartbeat"
                elif nid in sdo_seen:
                    b.seen_by = "sdo"
                if b.seen_by:
                    b.t_s = now - t0
            missing = [b for b in boots.values() if not b.seen_by]
            if not missing:
                return list(boots.values())
            if now - t0 >= timeout_s:
                raise CommissioningError(
                    f"{_names(missing)} never appeared within {timeout_s:g} s (bus.boot_timeout_s): no boot-up, "
                    "heartbeat or SDO answer (powered? node id, bit rate, termination?)"
                    + (f"; the last probe could not be sent: {probe_error[0]}" if probe_error else ""),
                    kind="boot_timeout", node=missing[0].node if len(missing) == 1 else None,
                    node_id=missing[0].node_id if len(missing) == 1 else None)
            if now >= next_probe:
                # a probe nobody can take yet (the other end of a local bus not up, a bus
                # with no node to acknowledge) is not an error while we wait for the nodes
                import can

                for b in missing:
                    try:
                        link.probe(b.node_id)
                        probe_error.clear()
                    except can.CanError as exc:
                        probe_error[:] = [str(exc)]
                next_probe = now + STATUS_EVERY_S
            if now >= next_status:
                waited = f"{now - t0:.0f} s" + ("" if timeout_s == float("inf") else f" of {timeout_s:g} s")
                progress(f"waiting for {len(missing)} of {len(boots)} nodes ({waited}): {_names(missing)}")
                next_status += status_every_s
            link.wait_heartbeat(min(0.05, max(0.0, min(next_probe, next_status) - now)))
    finally:
        for nid in boots:
            link.network.unsubscribe(0x580 + nid, on_sdo)


def _names(boots) -> str:
    return ", ".join(f"{b.node} (0x{b.node_id:02X})" for b in boots)


def _send_or_fail(fn, *args, what: str):
    import can

    try:
        return fn(*args)
    except can.CanError as exc:
        raise CommissioningError(f"{what}: cannot send on the bus: {exc}", kind="bus") from None


# ---------------------------------------------------------------------------- the plan
def carry_out(link: SdoLink, steps: list[Step], *, dry_run: bool = False, profile=None,
              on_result: Callable[[StepResult], None] | None = None,
              results: list[StepResult] | None = None) -> list[StepResult]:
    """The ``steps`` in order, one SDO transfer each (a dry run skips the writes). Appends to
    ``results`` (returned) as it goes, so a failure leaves what was done; the first failure
    raises ``CommissioningError``."""
    results = [] if results is None else results
    for step in steps:
        t = time.perf_counter()
        if step.action == "write":
            if dry_run:
                res = StepResult(step, step.value, done=False)
            else:
                _transfer(link, step)
                res = StepResult(step, step.value)
        else:
            data = _transfer(link, step)
            value = int.from_bytes(data, "little", signed=step.signed and step.action == "read")
            res = StepResult(step, value)
            if step.action == "check":
                problem = _check(step, value, profile)
                if problem:
                    res.ok, res.problem = False, problem
        res.ms = (time.perf_counter() - t) * 1e3
        results.append(res)
        if on_result is not None:
            on_result(res)
        if not res.ok:
            raise CommissioningError(f"{_where(step)}: {res.problem}", kind=_check_kind(step), node=step.node,
                                     node_id=step.node_id, index=step.index, sub=step.sub)
    return results


def _where(step: Step) -> str:
    return f"{step.node} (0x{step.node_id:02X})"


def _transfer(link: SdoLink, step: Step) -> bytes:
    import can
    from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

    verb = "writing" if step.action == "write" else "reading"
    obj = step.where()
    try:
        for attempt in range(SDO_ATTEMPTS):
            try:
                if step.action == "write":
                    link.download(step.node_id, step.index, step.sub, step.encode())
                    return b""
                return link.upload(step.node_id, step.index, step.sub)
            except SdoCommunicationError as exc:
                # the answer to another object: a late answer to an earlier request (a boot
                # probe's, on a loaded machine) was taken for this one. Transfers are
                # idempotent: drop the late answers until the device is quiet, and ask again
                if "instead" not in str(exc) or attempt == SDO_ATTEMPTS - 1:
                    raise
                link.settle(step.node_id)
        raise AssertionError("unreachable")
    except SdoAbortedError as exc:
        code = int(exc.code)
        extra = f" (value 0x{step.value & ((1 << (8 * step.size)) - 1):X}: {step.why})" if step.action == "write" \
            else f" ({step.why})"
        raise CommissioningError(f"{_where(step)}: SDO abort {verb} {obj}: 0x{code:08X} {abort_meaning(code)}{extra}",
                                 kind="abort", node=step.node, node_id=step.node_id, index=step.index,
                                 sub=step.sub, abort_code=code) from None
    except SdoCommunicationError as exc:
        if "No SDO response" in str(exc):
            problem = (f"no SDO answer {verb} {obj} within {SDO_ATTEMPTS} x {link.sdo_timeout_s:g} s "
                       "(bus.sdo_timeout_s; node gone? node id or bit rate wrong?)")
            kind = "timeout"
        else:
            problem, kind = f"SDO failed {verb} {obj}: {exc}", "sdo"
        raise CommissioningError(f"{_where(step)}: {problem}", kind=kind, node=step.node, node_id=step.node_id,
                                 index=step.index, sub=step.sub) from None
    except can.CanError as exc:
        raise CommissioningError(f"{_where(step)}: cannot send the SDO request {verb} {obj}: {exc}", kind="bus",
                                 node=step.node, node_id=step.node_id, index=step.index, sub=step.sub) from None


def _check_kind(step: Step) -> str:
    if step.index == 0x1000:
        return "device_type"
    if step.index == 0x1018:
        return {1: "vendor_id", 2: "product_code", 3: "revision"}.get(step.sub, "check")
    return "check"


def _check(step: Step, got: int, profile) -> str:
    """'' when ``got`` passes the check ``step``, else what is wrong, naming the setting."""
    want = step.value
    kind = profile.devices[step.node].kind if profile is not None and step.node in profile.devices else None
    key = f"bus.identity.{kind}" if kind else "bus.identity"
    if step.compare == "profile":
        if got & 0xFFFF == want:
            return ""
        return (f"wrong device type: 0x1000 = 0x{got:08X} ({profile_name(got)}), expected a CiA {want} device "
                f"(bus profile {getattr(profile, 'name', '?')})")
    if step.compare == "min":
        if got >= want:
            return ""
        return f"revision 0x{got:08X} below the minimum 0x{want:08X} ({key}.revision_min)"
    if got == want:
        return ""
    if step.index == 0x1000:
        return f"wrong device type: 0x1000 = 0x{got:08X} ({profile_name(got)}), expected 0x{want:08X} ({key}.device_type)"
    if step.index == 0x1018 and step.sub == 1:
        return f"another vendor: vendor id 0x{got:08X}, expected 0x{want:08X} ({key}.vendor_id)"
    if step.index == 0x1018 and step.sub == 2:
        return f"another product: product code 0x{got:08X}, expected 0x{want:08X} ({key}.product_code)"
    if step.index == 0x6001:
        return f"encoder resolution {got} counts per revolution (0x6001), expected {want} (bus.encoder_counts_per_rev)"
    where = f"[checks.{kind}] of profile {profile.name}" if profile is not None and kind else "the profile's checks"
    return f"{step.where()} = 0x{got:X}, expected 0x{want:X} ({step.why}: {where})"


#: CiA device profiles a scan or an error message recognises (0x1000, low 16 bits)
DEVICE_PROFILES = {
    0: "no standard profile",
    401: "CiA 401 generic I/O",
    402: "CiA 402 drive / motion control",
    404: "CiA 404 measuring device",
    405: "CiA 405 IEC 61131-3 programmable device",
    406: "CiA 406 encoder",
    408: "CiA 408 fluid power (valve)",
    410: "CiA 410 inclinometer",
    413: "CiA 413 truck gateway",
    418: "CiA 418 battery module",
    419: "CiA 419 battery charger",
    443: "CiA 443 SIIS level-2 device",
    444: "CiA 444 crane / spreader",
    447: "CiA 447 car add-on device",
}


def profile_name(device_type: int) -> str:
    num = int(device_type) & 0xFFFF
    return DEVICE_PROFILES.get(num, f"CiA {num}" if num else "no standard profile")


# ---------------------------------------------------------------------------- commission
def _settings_and_timing(cfg):
    """(BusSettings, (major_period_s, substeps) or (None, None)) from a ControllerConfig,
    a BusSettings or a controller config path."""
    from ..config.bus import BusSettings

    if isinstance(cfg, BusSettings):
        return cfg, (None, None)
    if isinstance(cfg, (str, Path)):
        from ..config.controller import load_controller_config

        cfg = load_controller_config(cfg)
    values = cfg.values
    return BusSettings.of(cfg), (values.get("schedule.major_period_s"), values.get("schedule.substeps"))


def commission(bus, cfg, profile=None, *, schedule=None, dry_run: bool = False, start: bool = True,
               progress: Progress | None = None, boot_timeout_s: float | None = None,
               on_result: Callable[[StepResult], None] | None = None,
               status_every_s: float = STATUS_EVERY_S) -> CommissioningReport:
    """Commission every device node of the bus profile on the open ``bus`` (a CanBus or a
    python-can bus) with the [bus] settings of ``cfg`` (ControllerConfig, BusSettings or a
    config path): boot wait, plan, hand-back, NMT START (see the module docstring).

    ``profile``: a profile name (e.g. from --bus-profile) or a configured ``BusProfile``
    (default: the configuration's bus.profile, node ids as configured). ``schedule``: the
    loop's ``hdfra_rt.can.schedule.Schedule`` (transmission types; default: the profile's
    schedule with the configuration's [schedule] major cycle and substeps). ``dry_run``: read and check only;
    write nothing, start nothing. ``start=False``: everything but the NMT START (the caller
    starts the nodes). ``progress``: status lines while waiting (default: stderr);
    ``boot_timeout_s``: overrides bus.boot_timeout_s (inf = forever);
    ``on_result``: called with every ``StepResult`` as it completes.

    Returns the ``CommissioningReport``; raises ``CommissioningError`` (with ``.report``: what
    was done) on the first failure, before any NMT START."""
    from ..can.profile import BusProfile

    settings, (major_s, substeps) = _settings_and_timing(cfg)
    prof = profile if isinstance(profile, BusProfile) else settings.profile(profile)
    sched = schedule if schedule is not None else prof.schedule(major_s, substeps)
    steps = build_plan(prof, settings, sched)
    ids = prof.node_ids()
    device_ids = {n: ids[n] for n in prof.device_nodes()}
    report = CommissioningReport(prof.name, dry_run, device_ids)
    t0 = time.monotonic()
    try:
        with SdoLink(bus, settings["sdo_timeout_s"]) as link:
            wait = settings.boot_timeout_s if boot_timeout_s is None else boot_timeout_s
            report.boot = wait_for_nodes(link, device_ids, wait, progress, status_every_s)
            report.t_boot_s = time.monotonic() - t0
            t1 = time.monotonic()
            try:
                carry_out(link, [s for s in steps if s.action != "write"], profile=prof, on_result=on_result,
                          results=report.results)
                if not dry_run:
                    # every node passed: back to PRE-OPERATIONAL (a node still running from an
                    # earlier start is not reconfigured while operational), then the writes
                    for nid in device_ids.values():
                        _send_or_fail(link.nmt, NMT_ENTER_PRE_OPERATIONAL, nid, what=f"node 0x{nid:02X}: NMT")
                        report.pre_operational.append(nid)
                carry_out(link, [s for s in steps if s.action == "write"], dry_run=dry_run, profile=prof,
                          on_result=on_result, results=report.results)
            finally:
                report.t_plan_s = time.monotonic() - t1
        # the Notifier is stopped: frames from here on are the loop's
        if start and not dry_run:
            import can

            for nid in device_ids.values():
                try:
                    send_frame(bus, 0x000, bytes((NMT_START, nid)))
                except can.CanError as exc:
                    raise CommissioningError(f"NMT START to node 0x{nid:02X}: cannot send on the bus: {exc}",
                                             kind="bus", node_id=nid) from None
                report.started.append(nid)
    except CommissioningError as exc:
        report.error = str(exc)
        report.t_total_s = time.monotonic() - t0
        exc.report = report
        raise
    report.t_total_s = time.monotonic() - t0
    return report
