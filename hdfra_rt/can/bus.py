"""Bus adapter: any python-can interface behind one small, non-raising surface.

``open_bus("virtual:hdfra")``, ``open_bus("socketcan:vcan0")``,
``open_bus("socketcan:can0,bitrate=1000000,receive_own_messages=false")``.

* The loop drains received frames itself each cycle (``drain``: ``recv(timeout=0)``
  until empty or ``max_frames``); no ``Notifier`` thread, no hand-off latency.
* On SocketCAN the ids the caller consumes (``rx_ids``) become kernel filters
  (python-can ``can_filters``); error frames still arrive (their filter is separate).
  On other interfaces the adapter filters itself, so error frames are never dropped.
* Error frames, a full transmit buffer and python-can exceptions become counters
  (``BusStats``) and events (a bounded list), never an exception in the loop.
"""
from __future__ import annotations

import errno
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Iterable

import can

from ..errors import DeviceError

# Linux CAN error-frame classes (linux/can/error.h), carried in the arbitration id
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
# data[1] of a CAN_ERR_CRTL frame
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20

_ERROR_CLASSES = (
    (CAN_ERR_TX_TIMEOUT, "tx_timeout"), (CAN_ERR_LOSTARB, "lost_arbitration"),
    (CAN_ERR_CRTL, "controller"), (CAN_ERR_PROT, "protocol"), (CAN_ERR_TRX, "transceiver"),
    (CAN_ERR_ACK, "no_ack"), (CAN_ERR_BUSOFF, "bus_off"), (CAN_ERR_BUSERROR, "bus_error"),
    (CAN_ERR_RESTARTED, "restarted"),
)


@dataclass(frozen=True)
class BusEvent:
    t: float          # time.monotonic() when recorded
    kind: str         # error_frame | tx_buffer_full | tx_error | rx_error | drain_limit | ...
    detail: str


@dataclass
class BusStats:
    """Counters of one adapter. ``events`` keeps the most recent ``max_events``."""

    rx_frames: int = 0            # data frames handed to the caller
    rx_filtered: int = 0          # dropped by the adapter's own id filter
    rx_remote: int = 0            # remote frames (not used by this protocol) dropped
    rx_error_frames: int = 0
    rx_errors: int = 0            # exceptions raised by recv
    drain_limit_hits: int = 0     # drain stopped at max_frames with frames left
    tx_frames: int = 0
    tx_buffer_full: int = 0
    tx_errors: int = 0            # other send failures
    error_classes: dict = field(default_factory=dict)   # error-frame class -> count
    bus_off: int = 0
    error_passive: int = 0
    max_events: int = 256
    events: deque = field(default_factory=deque)
    events_dropped: int = 0

    def event(self, kind: str, detail: str = "") -> None:
        if len(self.events) >= self.max_events:
            self.events.popleft()
            self.events_dropped += 1
        self.events.append(BusEvent(time.monotonic(), kind, detail))

    def as_dict(self) -> dict:
        return {
            "rx_frames": self.rx_frames, "rx_filtered": self.rx_filtered,
            "rx_remote": self.rx_remote, "rx_error_frames": self.rx_error_frames,
            "rx_errors": self.rx_errors, "drain_limit_hits": self.drain_limit_hits,
            "tx_frames": self.tx_frames, "tx_buffer_full": self.tx_buffer_full,
            "tx_errors": self.tx_errors, "bus_off": self.bus_off,
            "error_passive": self.error_passive, "error_classes": dict(self.error_classes),
            "events": len(self.events), "events_dropped": self.events_dropped,
        }


def _parse_value(text: str):
    low = text.strip().lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    try:
        return int(text, 0)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text.strip()


def parse_spec(spec: str) -> tuple[str, str, dict]:
    """``"interface:channel[,key=value...]"`` -> (interface, channel, options)."""
    if not isinstance(spec, str) or ":" not in spec:
        raise DeviceError(f"bus spec {spec!r}: expected interface:channel[,key=value...] "
                          "(e.g. virtual:hdfra, socketcan:vcan0)")
    interface, rest = spec.split(":", 1)
    interface = interface.strip()
    parts = rest.split(",")
    channel = parts[0].strip()
    if not interface or not channel:
        raise DeviceError(f"bus spec {spec!r}: empty interface or channel")
    opts = {}
    for p in parts[1:]:
        if not p.strip():
            continue
        if "=" not in p:
            raise DeviceError(f"bus spec {spec!r}: option {p!r} is not key=value")
        k, v = p.split("=", 1)
        opts[k.strip()] = _parse_value(v)
    return interface, channel, opts


class CanBus:
    """A python-can bus plus counters. Never raises from ``send``/``drain``."""

    def __init__(self, bus: can.BusABC, spec: str, interface: str, channel: str,
                 rx_ids: Iterable[int] | None = None, kernel_filters: bool = False,
                 capture=None):
        self.bus = bus
        self.spec = spec
        self.interface = interface
        self.channel = channel
        self.stats = BusStats()
        self.rx_ids = frozenset(rx_ids) if rx_ids is not None else None
        self.filtering = "kernel" if kernel_filters else ("adapter" if rx_ids is not None else "none")
        self._adapter_filter = self.rx_ids if not kernel_filters else None
        self.capture = capture
        self._closed = False

    # ------------------------------------------------------------------ send
    def send(self, msg: can.Message) -> bool:
        """Send one frame; False (and a counter and an event) if it could not be queued."""
        try:
            self.bus.send(msg, timeout=None)
        except can.CanOperationError as exc:
            if getattr(exc, "error_code", None) == errno.ENOBUFS or "buffer full" in str(exc).lower():
                self.stats.tx_buffer_full += 1
                self.stats.event("tx_buffer_full", f"0x{msg.arbitration_id:03X}")
            else:
                self.stats.tx_errors += 1
                self.stats.event("tx_error", f"0x{msg.arbitration_id:03X}: {exc}")
            return False
        except Exception as exc:  # noqa: BLE001 - any backend failure is a counter, not a crash
            self.stats.tx_errors += 1
            self.stats.event("tx_error", f"0x{getattr(msg, 'arbitration_id', -1):03X}: "
                                         f"{type(exc).__name__}: {exc}")
            return False
        self.stats.tx_frames += 1
        if self.capture is not None:
            if not msg.timestamp:
                msg.timestamp = time.time()
            msg.is_rx = False
            self._capture(msg)
        return True

    def send_frame(self, frame_id: int, data: bytes) -> bool:
        """Send a standard-id data frame built from (id, bytes)."""
        return self.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    # ------------------------------------------------------------------ receive
    def drain(self, max_frames: int = 64) -> list[can.Message]:
        """All data frames received since the last call (at most ``max_frames``),
        without waiting. Error frames are counted and recorded, not returned."""
        out: list[can.Message] = []
        st = self.stats
        flt = self._adapter_filter
        budget = 4 * max_frames          # bounds the work even under a flood of dropped frames
        while len(out) < max_frames and budget > 0:
            budget -= 1
            try:
                msg = self.bus.recv(timeout=0)
            except Exception as exc:  # noqa: BLE001
                st.rx_errors += 1
                st.event("rx_error", f"{type(exc).__name__}: {exc}")
                break
            if msg is None:
                break
            # recv only returns other sockets' frames; python-can's socketcan marks frames
            # from the same host (vcan) as not received: the capture must say R
            msg.is_rx = True
            if self.capture is not None:
                self._capture(msg)
            if msg.is_error_frame:
                self._on_error_frame(msg)
                continue
            if msg.is_remote_frame:
                st.rx_remote += 1
                continue
            if flt is not None and (msg.is_extended_id or msg.arbitration_id not in flt):
                st.rx_filtered += 1
                continue
            out.append(msg)
        else:
            st.drain_limit_hits += 1
            st.event("drain_limit", f"{max_frames} frames")
        st.rx_frames += len(out)
        return out

    def recv(self, timeout: float) -> can.Message | None:
        """Wait up to ``timeout`` s for one data frame (lockstep HIL: the plant answers a
        SYNC from another thread or process). Same accounting as ``drain``; never raises.
        A blocking wait releases the GIL, so a simulator thread can run meanwhile."""
        st = self.stats
        flt = self._adapter_filter
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                msg = self.bus.recv(timeout=max(left, 0.0))
            except Exception as exc:  # noqa: BLE001
                st.rx_errors += 1
                st.event("rx_error", f"{type(exc).__name__}: {exc}")
                return None
            if msg is None:
                return None
            msg.is_rx = True
            if self.capture is not None:
                self._capture(msg)
            if msg.is_error_frame:
                self._on_error_frame(msg)
            elif msg.is_remote_frame:
                st.rx_remote += 1
            elif flt is not None and (msg.is_extended_id or msg.arbitration_id not in flt):
                st.rx_filtered += 1
            else:
                st.rx_frames += 1
                return msg
            if left <= 0:
                return None

    def _on_error_frame(self, msg: can.Message) -> None:
        st = self.stats
        st.rx_error_frames += 1
        cls = msg.arbitration_id & 0x1FFFFFFF
        names = [name for bit, name in _ERROR_CLASSES if cls & bit] or ["unspecified"]
        for name in names:
            st.error_classes[name] = st.error_classes.get(name, 0) + 1
        if cls & CAN_ERR_BUSOFF:
            st.bus_off += 1
        if cls & CAN_ERR_CRTL and len(msg.data) > 1 and \
                msg.data[1] & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            st.error_passive += 1
        st.event("error_frame", "+".join(names))

    def _capture(self, msg: can.Message) -> None:
        try:
            self.capture.write(msg)
        except Exception as exc:  # noqa: BLE001 - a full disk must not stop the loop
            self.stats.event("capture_error", f"{type(exc).__name__}: {exc}")
            self.capture = None

    # ------------------------------------------------------------------ lifecycle
    def shutdown(self) -> None:
        """Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self.bus.shutdown()
        except Exception as exc:  # noqa: BLE001
            self.stats.event("shutdown_error", f"{type(exc).__name__}: {exc}")
        if self.capture is not None:
            try:
                self.capture.close()
            except Exception:  # noqa: BLE001
                pass

    def __enter__(self) -> "CanBus":
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    def __repr__(self) -> str:
        return f"CanBus({self.spec!r}, filtering={self.filtering})"


def open_bus(spec: str, *, rx_ids: Iterable[int] | None = None, capture=None, **opts) -> CanBus:
    """Open ``interface:channel[,key=value...]``; keyword ``opts`` override the spec's
    options and are passed to ``can.Bus``. ``rx_ids``: the standard ids to receive
    (kernel filters on SocketCAN). ``capture``: a ``CaptureWriter`` or a path (every
    frame sent or received is logged; ``.log`` = candump format).

    Raises ``DeviceError`` (one line) if the interface or channel cannot be opened."""
    interface, channel, spec_opts = parse_spec(spec)
    spec_opts.update(opts)
    ids = sorted(set(int(i) for i in rx_ids)) if rx_ids is not None else None
    kernel = interface == "socketcan" and ids is not None
    if kernel:
        spec_opts.setdefault("can_filters", [
            {"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids])
    try:
        bus = can.Bus(interface=interface, channel=channel, **spec_opts)
    except can.CanInterfaceNotImplementedError as exc:
        raise DeviceError(f"bus {spec}: interface {interface!r} not available ({exc})") from exc
    except (can.CanError, OSError, ValueError, TypeError) as exc:
        raise DeviceError(f"bus {spec}: cannot open ({type(exc).__name__}: {exc})") from exc
    if capture is not None and not hasattr(capture, "write"):
        from .capture import CaptureWriter

        capture = CaptureWriter(capture)
    return CanBus(bus, spec, interface, channel, ids, kernel, capture)
