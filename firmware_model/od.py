"""Object dictionary and SDO server of one simulated device (CiA 301), on the canopen package.

``DeviceDictionary(kind, node_id)`` loads ``firmware_model/eds/<kind>.eds`` with
``canopen.import_od`` (``$NODEID`` defaults resolved for ``node_id``) into a
``canopen.LocalNode`` and answers SDO requests with its ``SdoServer``: expedited and
segmented upload and download, CiA 301 abort codes. It is driven synchronously, frame by
frame (``request(data)`` returns the response frames' data), with no thread and no
canopen ``Network``: the responses go to the owning node's transmit queue, so a lockstep
run stays deterministic.

What the canopen server does not do, this module adds as read and write callbacks:

* live values (``live(index, sub, fn)``): the status word, actual values, position, process
  values, error register ... are read from the device model when asked;
* range checks from the EDS (``LowLimit``/``HighLimit``: aborts "value too high" /
  "value too low"), and per-object checks and actions registered by the device
  (``on_write(index, apply, check=)``): state checks ("cannot be changed in the present
  device state", e.g. a PDO mapping while the PDO is valid), value checks ("value range
  exceeded"), and the action on the model (a heartbeat period, a resolution, a mapping);
* hidden objects (``hidden``): indices the firmware of a profile does not have (the E2E
  firmware's fixed process data have no CiA 301 PDO objects): "object does not exist".

The EDS defaults are what the device answers before any write. Local access for the
device's own configuration and for commissioning without a bus (``write``, ``read``,
``download``) goes through the same checks as an SDO download.
"""
from __future__ import annotations

import functools
import logging
import struct
from pathlib import Path
from typing import Callable

import canopen
from canopen import objectdictionary
from canopen.sdo import SdoAbortedError
from canopen.sdo import constants as sdo_c

EDS_DIR = Path(__file__).resolve().parent / "eds"
KINDS = ("valve", "encoder", "pressure", "strain")

# CiA 301 SDO abort codes the simulated devices answer (canopen's names in ABORT_TEXT)
ABORT_TOGGLE = sdo_c.ABORT_TOGGLE_NOT_ALTERNATED             # 0x05030000
ABORT_COMMAND = sdo_c.ABORT_INVALID_COMMAND_SPECIFIER        # 0x05040001
ABORT_WRITE_ONLY = sdo_c.ABORT_READ_WRITEONLY                # 0x06010001 read of a write-only object
ABORT_READ_ONLY = sdo_c.ABORT_WRITE_READONLY                 # 0x06010002 write of a read-only object
ABORT_NO_OBJECT = sdo_c.ABORT_NOT_IN_OD                      # 0x06020000
ABORT_CANNOT_MAP = sdo_c.ABORT_PDO_CANNOT_MAP                # 0x06040041
ABORT_PDO_LENGTH = sdo_c.ABORT_PDO_LENGTH_EXCEEDED           # 0x06040042
ABORT_LENGTH = sdo_c.ABORT_LENGTH_NOT_MATCHED                # 0x06070010
ABORT_NO_SUBINDEX = sdo_c.ABORT_NO_SUBINDEX                  # 0x06090011
ABORT_RANGE = sdo_c.ABORT_INVALID_VALUE                      # 0x06090030
ABORT_TOO_HIGH = sdo_c.ABORT_VALUE_TOO_HIGH                  # 0x06090031
ABORT_TOO_LOW = sdo_c.ABORT_VALUE_TOO_LOW                    # 0x06090032
ABORT_GENERAL = sdo_c.ABORT_GENERAL_ERROR                    # 0x08000000
ABORT_DEVICE_STATE = sdo_c.ABORT_APPLICATION_DEVICE_STATE    # 0x08000022
ABORT_TEXT = SdoAbortedError.CODES

_INITIATE = (sdo_c.REQUEST_UPLOAD, sdo_c.REQUEST_DOWNLOAD, sdo_c.REQUEST_BLOCK_UPLOAD, sdo_c.REQUEST_BLOCK_DOWNLOAD)
_SEGMENT = (sdo_c.REQUEST_SEGMENT_UPLOAD, sdo_c.REQUEST_SEGMENT_DOWNLOAD)

log = logging.getLogger(__name__)


def eds_path(kind: str) -> Path:
    """The EDS file of a device kind (valve, encoder, pressure, strain)."""
    if kind not in KINDS:
        raise ValueError(f"unknown device kind {kind!r} (expected one of {', '.join(KINDS)})")
    return EDS_DIR / f"{kind}.eds"


@functools.lru_cache(maxsize=64)
def _shared_od(path: str, node_id: int):
    """Parsed once per (file, node id): the dictionary itself is never modified (written
    values live in the LocalNode's data store), so devices may share it."""
    return canopen.import_od(path, node_id)


def abort_text(code: int) -> str:
    return ABORT_TEXT.get(int(code), "unknown abort code")


class _Node(canopen.LocalNode):
    """A LocalNode without its own NMT heartbeat thread and with hidden indices."""

    def __init__(self, node_id, od, hidden):
        super().__init__(node_id, od)
        # canopen's NmtSlave would start a heartbeat thread on a 0x1017 write: the device's
        # own producer (firmware_model.canopen) owns the heartbeat instead
        self._write_callbacks.remove(self.nmt.on_write)
        self._hidden = hidden

    def _find_object(self, index, subindex):
        if self._hidden(index):
            raise SdoAbortedError(ABORT_NO_OBJECT)
        return super()._find_object(index, subindex)


class DeviceDictionary:
    """The object dictionary of one device and its SDO server (see the module docstring).

    ``eds``: an EDS path or a ``canopen`` ``ObjectDictionary`` (default: the kind's
    shipped file). ``hidden(index) -> bool``: indices that do not exist in this firmware.
    ``cob_rx``/``cob_tx``: the SDO COB-IDs (default 0x600/0x580 + node id).
    """

    def __init__(self, kind: str, node_id: int, *, eds=None, hidden: Callable[[int], bool] | None = None,
                 cob_rx: int | None = None, cob_tx: int | None = None):
        self.kind = kind
        self.node_id = int(node_id)
        if eds is None or isinstance(eds, (str, Path)):
            od = _shared_od(str(Path(eds) if eds is not None else eds_path(kind)), self.node_id)
        else:
            od = eds
        self.od = od
        self.node = _Node(self.node_id, od, hidden or (lambda index: False))
        self.server = self.node.sdo
        self.server.network = self                   # send_message() below: the responses
        if cob_rx is not None:
            self.server.rx_cobid = int(cob_rx)
        if cob_tx is not None:
            self.server.tx_cobid = int(cob_tx)
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        self._live: dict[tuple[int, int], Callable[[], object]] = {}
        self._pdo_src: dict[tuple[int, int], Callable[[], object]] = {}
        self._apply: dict[int, Callable[[int, object], None]] = {}
        self._check: dict[int, Callable[[int, object], None]] = {}
        self._out: list[bytes] = []
        self._segmented: int | None = None           # the segment request a transfer in progress expects
        self.requests = 0
        self.aborts: list[tuple[int, int, int]] = []  # (index, sub, code) answered
        self.bad_frames = 0

    # ------------------------------------------------------------------ registration
    def live(self, index: int, sub: int, fn: Callable[[], object]) -> None:
        """Reads of (index, sub) return ``fn()`` (the model's value, raw units)."""
        self._live[(index, sub)] = fn

    def live_objects(self) -> set[tuple[int, int]]:
        """(index, sub) of every object read from the model."""
        return set(self._live)

    def pdo_source(self, index: int, sub: int, fn: Callable[[], object]) -> None:
        """A TPDO mapping (index, sub) takes ``fn()`` (the value sampled for the PDO)
        instead of the live value an SDO read returns."""
        self._pdo_src[(index, sub)] = fn

    def pdo_getter(self, index: int, sub: int) -> Callable[[], object]:
        """What a TPDO mapping of (index, sub) reads."""
        fn = self._pdo_src.get((index, sub)) or self._live.get((index, sub))
        return fn if fn is not None else (lambda: self.value(index, sub))

    def on_write(self, index: int, apply: Callable[[int, object], None] | None = None,
                 check: Callable[[int, object], None] | None = None) -> None:
        """A write of any sub-index of ``index``: ``check(sub, value)`` may raise
        ``SdoAbortedError``; then ``apply(sub, value)`` acts on the model (before the value
        is stored). Several registrations of one index chain."""
        for table, fn in ((self._check, check), (self._apply, apply)):
            if fn is None:
                continue
            prev = table.get(index)
            table[index] = fn if prev is None else _chain(prev, fn)

    # ------------------------------------------------------------------ SDO server
    def send_message(self, cob_id: int, data) -> None:      # the server's "network"
        self._out.append(bytes(data))

    def request(self, data: bytes, t: float = 0.0) -> list[bytes]:
        """One SDO request (8 bytes, client -> server); returns the responses' data."""
        if len(data) != 8:
            self.bad_frames += 1           # CiA 301: SDO frames are always 8 bytes
            return []
        self.requests += 1
        srv = self.server
        ccs = data[0] & 0xE0
        if ccs in _INITIATE or ccs not in _SEGMENT + (sdo_c.REQUEST_ABORTED,):
            srv._index, srv._subindex = struct.unpack_from("<HB", data, 1)
        if ccs in _SEGMENT and ccs != self._segmented:
            srv._index = srv._index or 0
            srv._subindex = srv._subindex or 0
            self._segmented = None
            srv.abort(ABORT_COMMAND)       # a segment of no initiated transfer (or of the other one)
        elif ccs == sdo_c.REQUEST_ABORTED:
            self._segmented = None
            srv.request_aborted(data)
        else:
            if ccs in _INITIATE:
                self._segmented = None
            try:
                srv.on_request(srv.rx_cobid, bytearray(data), t)
            except Exception:  # noqa: BLE001 - a device answers, it never crashes on a frame
                log.exception("SDO server of node %d", self.node_id)
                srv.abort(ABORT_GENERAL)
        out, self._out = self._out, []
        for resp in out:
            self._track(data, resp)
        return out

    def _track(self, req: bytes, resp: bytes) -> None:
        """Whether a segmented transfer goes on after this request/response pair."""
        ccs, scs = req[0] & 0xE0, resp[0] & 0xE0
        up, down = sdo_c.REQUEST_SEGMENT_UPLOAD, sdo_c.REQUEST_SEGMENT_DOWNLOAD
        if scs == sdo_c.RESPONSE_ABORTED:
            self._segmented = None
            index, sub, code = struct.unpack_from("<HBL", resp, 1)
            self.aborts.append((index, sub, code))
        elif ccs in (sdo_c.REQUEST_UPLOAD, sdo_c.REQUEST_BLOCK_UPLOAD):
            self._segmented = None if resp[0] & sdo_c.EXPEDITED else up
        elif ccs == sdo_c.REQUEST_DOWNLOAD:
            self._segmented = None if req[0] & sdo_c.EXPEDITED else down
        elif ccs == up:
            self._segmented = None if resp[0] & sdo_c.NO_MORE_DATA else up
        elif ccs == down:
            self._segmented = None if req[0] & sdo_c.NO_MORE_DATA else down

    # ------------------------------------------------------------------ local access
    def obj(self, index: int, sub: int = 0):
        """The ``ODVariable`` at (index, sub); raises ``SdoAbortedError`` as a read would."""
        return self.node._find_object(index, sub)

    def read(self, index: int, sub: int = 0):
        """The value a read of (index, sub) returns (int, or str for strings)."""
        obj = self.obj(index, sub)
        return obj.decode_raw(self.node.get_data(index, sub, check_readable=True))

    def upload(self, index: int, sub: int = 0) -> bytes:
        return bytes(self.node.get_data(index, sub, check_readable=True))

    def write(self, index: int, sub: int, value) -> None:
        """Write a value as an SDO download would (checks, action, stored)."""
        obj = self.obj(index, sub)
        self.download(index, sub, obj.encode_raw(value))

    def download(self, index: int, sub: int, data: bytes) -> None:
        """Write raw bytes as an SDO download would; raises ``SdoAbortedError``."""
        self.node.set_data(index, sub, bytes(data), check_writable=True)

    def store(self, index: int, sub: int, value) -> None:
        """Set a stored value without checks or actions (the device's own configuration
        at power-on, e.g. from its firmware parameters)."""
        obj = self.obj(index, sub)
        self.node.data_store.setdefault(index, {})[sub] = bytes(obj.encode_raw(value))

    def value(self, index: int, sub: int = 0):
        """Stored value, else the EDS default (no live value, no access check)."""
        obj = self.obj(index, sub)
        try:
            return obj.decode_raw(self.node.data_store[index][sub])
        except KeyError:
            return obj.value if obj.value is not None else obj.default

    def variables(self):
        """Every (index, sub, ODVariable) of the dictionary, in index order (from 0x1000:
        below are the data type definitions and PDO dummy entries)."""
        for index in sorted(self.od.indices):
            if index < 0x1000 or self.node._hidden(index):
                continue
            top = self.od[index]
            if isinstance(top, objectdictionary.ODVariable):
                yield index, 0, top
            else:
                for sub in sorted(top.subindices):
                    yield index, sub, top[sub]

    def snapshot(self, *, include_live: bool = False) -> dict[tuple[int, int], bytes]:
        """What a read of every readable object returns (live values excluded unless
        asked): two dictionaries configured alike compare equal."""
        out = {}
        for index, sub, obj in self.variables():
            if not obj.readable or (not include_live and (index, sub) in self._live):
                continue
            out[(index, sub)] = bytes(self.node.get_data(index, sub))
        return out

    # ------------------------------------------------------------------ callbacks
    def _on_read(self, index, subindex, od):
        fn = self._live.get((index, subindex))
        return None if fn is None else fn()

    def _on_write(self, index, subindex, od, data):
        if od.data_type in objectdictionary.NUMBER_TYPES:
            value = od.decode_raw(bytes(data))
            if od.min is not None and value < od.min:
                raise SdoAbortedError(ABORT_TOO_LOW)
            if od.max is not None and value > od.max:
                raise SdoAbortedError(ABORT_TOO_HIGH)
        else:
            value = od.decode_raw(bytes(data))
        check = self._check.get(index)
        if check is not None:
            check(subindex, value)
        apply = self._apply.get(index)
        if apply is not None:
            apply(subindex, value)


def _chain(a, b):
    def both(sub, value):
        a(sub, value)
        b(sub, value)
    return both
