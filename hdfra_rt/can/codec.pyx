# cython: language_level=3
"""Compiled CAN codec, built from the DBC at start-up.

cantools parses the DBC (strict); at construction every message becomes a ``MsgLayout``
C struct (per-signal shift, length, byte order, sign, scale, offset, range; CRC byte;
alive-counter signal). The hot path (``msg_decode``/``msg_encode`` and the controller's
``decode_into``/``encode_command``) is ``noexcept nogil`` over those structs: no dicts,
no Python objects, no allocation, a status code instead of an exception.

Two layers:

* ``Codec``: generic, one per receiving/sending endpoint (the controller, each firmware
  model, a test). Encodes a message from physical values of its data signals (DBC
  order, E2E signals excluded) and decodes a frame back into them, applying and
  checking alive counter and CRC-8 (per endpoint, per message id). Used by both sides
  of the bus.
* ``ControllerCodec(Codec)``: the controller's fast path straight into ``Measurement``
  and out of ``Command`` (``io_types.pxd``), plus node health (heartbeats, EMCY). Which
  signal feeds which field is resolved once from the bus profile's roles
  (hdfra_rt.can.profile), never from message or signal names.

Both are built from a bus profile (a ``BusProfile`` or its name: its database and, when
it protects its frames, its E2E signals) or from a bare database (no E2E unless ``e2e``
names the signals).

Rejections are counted by reason: unknown_id, wrong_dlc, bad_crc, repeated_counter,
counter_jump, out_of_range (``REASONS``).
"""
import math
from collections import namedtuple

from cpython.bytes cimport PyBytes_FromStringAndSize
from libc.math cimport rint, NAN
from libc.stdint cimport uint8_t, uint16_t, uint32_t, uint64_t, int8_t, int16_t, int64_t
from libc.string cimport memset

from hdfra_rt.io_types cimport Measurement, Command, FRESH_ENCODERS, FRESH_PRESSURES, \
    FRESH_STRAINS, FRESH_VALVE_STATUS

from .dbc import load_dbc, node_ids

#: rejection reasons, indexed by RxStatus (0 is "accepted")
REASONS = ("ok", "unknown_id", "wrong_dlc", "bad_crc", "repeated_counter",
           "counter_jump", "out_of_range")

#: default largest accepted alive-counter step: 2 = one lost frame tolerated
DEFAULT_MAX_DELTA_COUNTER = 2

Decoded = namedtuple("Decoded", "status reason name values counter")
Decoded.__doc__ = """Result of ``Codec.decode``: ``status`` (RxStatus int, 0 = accepted),
``reason`` (str), ``name`` (message name or None), ``values`` (dict signal -> physical
value, data signals only; None when rejected), ``counter`` (alive counter or None)."""

MessageInfo = namedtuple("MessageInfo", "index name frame_id dlc senders receivers signals e2e")
MessageInfo.__doc__ = """Static facts of one message: ``signals`` are the data signals in
DBC order (the order of the values arrays), ``e2e`` is True when the frame carries an
alive counter and a CRC."""


class CodecError(ValueError):
    """Raised by the Python-level convenience API (``Codec.encode``) only; the compiled
    paths return an RxStatus instead."""

    def __init__(self, status, message):
        self.status = int(status)
        self.reason = REASONS[self.status]
        super().__init__(f"{message}: {self.reason}")


# ----------------------------------------------------------------------------- CRC

cdef uint8_t _CRC_TABLE[256]


cdef void _init_crc_table() noexcept:
    cdef int i, b
    cdef uint8_t c
    for i in range(256):
        c = <uint8_t>i
        for b in range(8):
            if c & 0x80:
                c = <uint8_t>(((c << 1) ^ 0x1D) & 0xFF)
            else:
                c = <uint8_t>((c << 1) & 0xFF)
        _CRC_TABLE[i] = c


_init_crc_table()


cdef uint8_t crc8_e2e(uint8_t id_lo, uint8_t id_hi, const uint8_t* data, int n, int skip) noexcept nogil:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) over id_lo, id_hi and
    data[0..n) except data[skip]."""
    cdef uint8_t crc = 0xFF
    cdef int i
    crc = _CRC_TABLE[crc ^ id_lo]
    crc = _CRC_TABLE[crc ^ id_hi]
    for i in range(n):
        if i != skip:
            crc = _CRC_TABLE[crc ^ data[i]]
    return crc ^ 0xFF


def crc8(data, int frame_id=-1, int skip=-1):
    """Compiled CRC-8 SAE J1850. With ``frame_id`` >= 0 the E2E data ID (frame id low
    byte, high byte) is prepended; ``skip`` excludes one byte (the CRC byte)."""
    cdef const uint8_t[::1] d = bytes(data)
    cdef uint8_t crc = 0xFF
    cdef int i
    if frame_id >= 0:
        return crc8_e2e(frame_id & 0xFF, (frame_id >> 8) & 0xFF, &d[0] if len(d) else NULL,
                        len(d), skip)
    for i in range(d.shape[0]):
        if i != skip:
            crc = _CRC_TABLE[crc ^ d[i]]
    return crc ^ 0xFF


# ----------------------------------------------------------------------------- core

cdef int msg_decode(const MsgLayout* m, const uint8_t* data, int dlc, double* values,
                    RxState* st, int* counter_out) noexcept nogil:
    cdef int i, c, d
    cdef uint64_t le = 0
    cdef uint64_t be = 0
    cdef uint64_t u
    cdef int64_t raw[CODEC_MAX_SIGNALS]
    cdef const SigLayout* s
    if dlc != m.dlc:
        return RX_WRONG_DLC
    if m.crc_byte >= 0:
        if crc8_e2e(m.data_id_lo, m.data_id_hi, data, dlc, m.crc_byte) != data[m.crc_byte]:
            return RX_BAD_CRC
    for i in range(dlc):
        le |= (<uint64_t>data[i]) << (8 * i)
    if m.any_big_endian:
        for i in range(dlc):
            be |= (<uint64_t>data[i]) << (56 - 8 * i)
    for i in range(m.n_signals):
        s = &m.sig[i]
        if s.big_endian:
            u = (be >> s.shift) & s.mask
        else:
            u = (le >> s.shift) & s.mask
        if s.is_signed and (u & s.sign_bit):
            u |= ~s.mask
        raw[i] = <int64_t>u
    if m.counter_sig >= 0:
        c = <int>raw[m.counter_sig]
        counter_out[0] = c
        if st.last_counter >= 0:
            d = (c - st.last_counter) & m.counter_mask
            if d == 0:
                return RX_REPEATED_COUNTER
            if d > st.max_delta:
                st.last_counter = <int16_t>c      # resynchronise on the next frame
                return RX_COUNTER_JUMP
        st.last_counter = <int16_t>c
    for i in range(m.n_signals):
        s = &m.sig[i]
        if s.role == ROLE_DATA and (raw[i] < s.raw_lo or raw[i] > s.raw_hi):
            return RX_OUT_OF_RANGE
    for i in range(m.n_signals):
        s = &m.sig[i]
        if s.role == ROLE_DATA:
            values[s.data_index] = <double>raw[i] * s.scale + s.offset
    return RX_OK


cdef int msg_encode(const MsgLayout* m, const double* values, uint8_t counter,
                    uint8_t* out) noexcept nogil:
    cdef int i
    cdef uint64_t le = 0
    cdef uint64_t be = 0
    cdef uint64_t u
    cdef double v, x
    cdef const SigLayout* s
    for i in range(m.n_signals):
        s = &m.sig[i]
        if s.role == ROLE_DATA:
            v = values[s.data_index]
            if not (v >= s.enc_min and v <= s.enc_max):    # also rejects NaN
                return RX_OUT_OF_RANGE
            x = rint((v - s.offset) / s.scale)             # round half to even, as Python
            if not (x >= s.bits_lo and x <= s.bits_hi):
                return RX_OUT_OF_RANGE
            u = <uint64_t>(<int64_t>x)
        elif s.role == ROLE_COUNTER:
            u = counter
        else:
            u = 0
        u &= s.mask
        if s.big_endian:
            be |= u << s.shift
        else:
            le |= u << s.shift
    for i in range(m.dlc):
        out[i] = <uint8_t>(((le >> (8 * i)) | (be >> (56 - 8 * i))) & 0xFF)
    if m.crc_byte >= 0:
        out[m.crc_byte] = crc8_e2e(m.data_id_lo, m.data_id_hi, out, m.dlc, m.crc_byte)
    return RX_OK


# ----------------------------------------------------------------------------- build

cdef int _fill_layout(MsgLayout* L, object msg, object e2e) except -1:
    """Precompute the C layout of one cantools message; raise ValueError on anything
    the compiled codec does not support (so a bad DBC fails at start-up)."""
    cdef int i, k, nd
    cdef SigLayout* s
    name = msg.name
    if msg.is_extended_frame or msg.frame_id > 0x7FF:
        raise ValueError(f"{name}: only 11-bit identifiers are supported")
    if msg.is_multiplexed() or getattr(msg, "is_container", False):
        raise ValueError(f"{name}: multiplexed/container messages are not supported")
    if msg.length > CODEC_MAX_DLC:
        raise ValueError(f"{name}: DLC {msg.length} > 8 (classic CAN only)")
    sigs = list(msg.signals)
    if len(sigs) > CODEC_MAX_SIGNALS:
        raise ValueError(f"{name}: more than {CODEC_MAX_SIGNALS} signals")
    memset(L, 0, sizeof(MsgLayout))
    L.frame_id = msg.frame_id
    L.dlc = msg.length
    L.n_signals = len(sigs)
    L.crc_byte = -1
    L.counter_sig = -1
    L.data_id_lo = msg.frame_id & 0xFF
    L.data_id_hi = (msg.frame_id >> 8) & 0xFF
    nd = 0
    for i, sig in enumerate(sigs):
        s = &L.sig[i]
        if sig.is_float:
            raise ValueError(f"{name}.{sig.name}: float signals are not supported")
        length = sig.length
        if not 1 <= length <= 64:
            raise ValueError(f"{name}.{sig.name}: bad length {length}")
        s.length = length
        s.is_signed = 1 if sig.is_signed else 0
        s.mask = 0xFFFFFFFFFFFFFFFF if length == 64 else ((1 << length) - 1)
        s.sign_bit = 1 << (length - 1)
        if sig.byte_order == "little_endian":
            shift = sig.start
            s.big_endian = 0
        else:
            msb = (7 - sig.start // 8) * 8 + sig.start % 8
            shift = msb - length + 1
            s.big_endian = 1
            L.any_big_endian = 1
        if shift < 0 or shift + length > 64:
            raise ValueError(f"{name}.{sig.name}: signal outside the frame")
        s.shift = shift
        scale = float(sig.conversion.scale)
        offset = float(sig.conversion.offset)
        if scale == 0.0 or not math.isfinite(scale) or not math.isfinite(offset):
            raise ValueError(f"{name}.{sig.name}: bad scale/offset")
        s.scale = scale
        s.offset = offset
        if sig.is_signed:
            blo, bhi = -(1 << (length - 1)), (1 << (length - 1)) - 1
        else:
            blo, bhi = 0, (1 << length) - 1
        s.bits_lo = float(blo)
        s.bits_hi = float(bhi)
        mn = sig.minimum
        mx = sig.maximum
        tol = abs(scale) * 1e-6
        s.enc_min = -math.inf if mn is None else float(mn) - tol
        s.enc_max = math.inf if mx is None else float(mx) + tol
        lo, hi = blo, bhi
        if mn is not None or mx is not None:
            a = -math.inf if mn is None else (float(mn) - offset) / scale
            b = math.inf if mx is None else (float(mx) - offset) / scale
            if scale < 0:
                a, b = b, a
            if math.isfinite(a):
                if not blo - 0.5 <= a <= bhi + 0.5:
                    raise ValueError(f"{name}.{sig.name}: DBC range not representable in {length} bits")
                lo = max(lo, math.ceil(a - 1e-6))
            if math.isfinite(b):
                if not blo - 0.5 <= b <= bhi + 0.5:
                    raise ValueError(f"{name}.{sig.name}: DBC range not representable in {length} bits")
                hi = min(hi, math.floor(b + 1e-6))
        s.raw_lo = lo
        s.raw_hi = hi
        if e2e is not None and sig.name == e2e.crc:
            if length != 8 or sig.start % 8 or sig.byte_order != "little_endian" or sig.is_signed:
                raise ValueError(f"{name}.{sig.name}: the CRC must be one unsigned whole byte")
            s.role = ROLE_CRC
            s.data_index = -1
            L.crc_byte = sig.start // 8
        elif e2e is not None and sig.name == e2e.counter:
            if length > 8 or sig.is_signed or scale != 1.0 or offset != 0.0:
                raise ValueError(f"{name}.{sig.name}: the alive counter must be unsigned raw, <= 8 bits")
            s.role = ROLE_COUNTER
            s.data_index = -1
            L.counter_sig = i
            L.counter_mask = (1 << length) - 1
        else:
            s.role = ROLE_DATA
            s.data_index = nd
            nd += 1
    if (L.crc_byte >= 0) != (L.counter_sig >= 0):
        raise ValueError(f"{name}: E2E needs both {e2e.crc} and {e2e.counter}")
    L.n_data = nd
    return 0


cdef inline const uint8_t* _as_bytes(object data, Py_ssize_t* n) except NULL:
    cdef const unsigned char[::1] view
    if isinstance(data, bytes):
        n[0] = len(<bytes>data)
        return <const uint8_t*><const char*>(<bytes>data)
    if isinstance(data, bytearray):
        n[0] = len(<bytearray>data)
        return <const uint8_t*><char*>(<bytearray>data)
    raise TypeError("frame data must be bytes or bytearray")


def resolve_source(source=None, e2e=None):
    """(database, E2E spec or None, profile or None) of a codec source: a ``BusProfile``,
    a profile name, None (the default profile), a DBC path or a cantools Database."""
    from .profile import BusProfile, list_profiles, load_profile

    if isinstance(source, BusProfile) or source is None or (isinstance(source, str) and source in list_profiles()):
        prof = load_profile(source)
        return prof.db, (e2e if e2e is not None else prof.e2e), prof
    if isinstance(source, (str, bytes)) or hasattr(source, "__fspath__"):
        return load_dbc(source), e2e, None
    return source, e2e, None


cdef class Codec:
    """Generic compiled codec for one endpoint (a node, or everything when ``node`` is
    None). ``source``: a bus profile (``BusProfile`` or name; None = the default
    profile), or a DBC path / cantools Database (then ``e2e``, an object with ``crc`` and
    ``counter`` signal names, turns on E2E for the messages carrying both).

    The endpoint decodes the messages it receives (``rx_names``: messages whose DBC
    receivers include ``node``) and encodes those it sends (``tx_names``). E2E state
    (last alive counter received, next counter to send) is kept per message.
    """

    def __init__(self, source=None, node=None, *, e2e=None, int max_delta_counter=DEFAULT_MAX_DELTA_COUNTER):
        cdef int k
        db, e2e, _ = resolve_source(source, e2e)
        self.e2e = e2e
        if not 1 <= max_delta_counter <= 14:
            raise ValueError("max_delta_counter must be within 1..14")
        self.db = db
        if node is not None and node not in [n.name for n in db.nodes]:
            raise ValueError(f"unknown node {node!r}; DBC nodes: {[n.name for n in db.nodes]}")
        self.node = node
        msgs = sorted(db.messages, key=lambda m: m.frame_id)
        if len(msgs) > CODEC_MAX_MESSAGES:
            raise ValueError(f"more than {CODEC_MAX_MESSAGES} messages")
        for k in range(CODEC_N_IDS):
            self.index_of[k] = -1
        memset(self.counts, 0, sizeof(self.counts))
        memset(self.counts_by_msg, 0, sizeof(self.counts_by_msg))
        names, dnames, infos = [], [], []
        for k, msg in enumerate(msgs):
            _fill_layout(&self.msgs[k], msg, e2e)
            if self.index_of[msg.frame_id] != -1:
                raise ValueError(f"duplicate frame id 0x{msg.frame_id:03X}")
            self.index_of[msg.frame_id] = k
            receivers = set()
            for sig in msg.signals:
                receivers.update(sig.receivers)
            receivers.update(msg.receivers)
            senders = tuple(msg.senders)
            self.rx_enabled[k] = 1 if node is None or node in receivers else 0
            self.tx_enabled[k] = 1 if node is None or node in senders else 0
            self.rx_state[k].last_counter = -1
            self.rx_state[k].max_delta = max_delta_counter
            self.tx_counter[k] = 0
            data = tuple(s.name for s in msg.signals
                         if e2e is None or s.name not in (e2e.crc, e2e.counter))
            names.append(msg.name)
            dnames.append(data)
            infos.append(MessageInfo(k, msg.name, msg.frame_id, msg.length, senders,
                                     tuple(sorted(receivers)), data,
                                     self.msgs[k].crc_byte >= 0))
        self.n_msgs = len(msgs)
        self.names = tuple(names)
        self.data_signal_names = tuple(dnames)
        self.infos = tuple(infos)

    # --------------------------------------------------------------- compiled paths

    cdef int decode_c(self, uint32_t frame_id, const uint8_t* data, int dlc,
                      double* values, int* msg_index) noexcept nogil:
        cdef int k = -1
        cdef int status, counter = -1
        if frame_id < CODEC_N_IDS:
            k = self.index_of[frame_id]
        msg_index[0] = k
        if k < 0 or not self.rx_enabled[k]:
            self.counts[<int>RX_UNKNOWN_ID] += 1
            self.unknown_last_id = frame_id
            return RX_UNKNOWN_ID
        status = msg_decode(&self.msgs[k], data, dlc, values, &self.rx_state[k], &counter)
        self.counts[status] += 1
        self.counts_by_msg[k][status] += 1
        return status

    cdef int encode_c(self, int msg_index, const double* values, uint8_t* out) noexcept nogil:
        cdef int status
        if msg_index < 0 or msg_index >= self.n_msgs or not self.tx_enabled[msg_index]:
            return RX_UNKNOWN_ID
        status = msg_encode(&self.msgs[msg_index], values, self.tx_counter[msg_index], out)
        if status == RX_OK:
            self.tx_counter[msg_index] = (self.tx_counter[msg_index] + 1) & self.msgs[msg_index].counter_mask
        return status

    cdef int _index(self, object key) except -2:
        cdef int k
        if isinstance(key, str):
            try:
                return self.names.index(key)
            except ValueError:
                raise KeyError(f"no message {key!r} in the DBC") from None
        k = int(key)
        if 0 <= k < CODEC_N_IDS and self.index_of[k] >= 0:
            return self.index_of[k]
        raise KeyError(f"no message with id 0x{k:X} in the DBC")

    # --------------------------------------------------------------- Python API

    def index(self, key):
        """Message index (position in ``names``) of a message name or frame id."""
        return self._index(key)

    def info(self, key):
        """``MessageInfo`` of a message name or frame id."""
        return self.infos[self._index(key)]

    def frame_id(self, name):
        return self.infos[self._index(name)].frame_id

    def signal_names(self, key):
        """Data signals of a message (DBC order, E2E signals excluded): the order of
        the values of ``encode``/``decode_values``."""
        return self.data_signal_names[self._index(key)]

    @property
    def rx_names(self):
        return tuple(n for k, n in enumerate(self.names) if self.rx_enabled[k])

    @property
    def tx_names(self):
        return tuple(n for k, n in enumerate(self.names) if self.tx_enabled[k])

    @property
    def rx_ids(self):
        """Frame ids this endpoint consumes (for kernel filters)."""
        return tuple(i.frame_id for k, i in enumerate(self.infos) if self.rx_enabled[k])

    def consumes(self, long long frame_id):
        return 0 <= frame_id < CODEC_N_IDS and self.index_of[frame_id] >= 0 \
            and self.rx_enabled[self.index_of[frame_id]] == 1

    def encode(self, key, values, counter=None):
        """Encode physical values (sequence in ``signal_names`` order, or a mapping
        signal -> value) into frame bytes, applying alive counter and CRC. Without
        ``counter`` the endpoint's next counter is used and advanced; with it, that raw
        counter is sent and the endpoint's counter is left alone (fault injection).
        Raises ``CodecError`` (out_of_range, unknown_id) -- the only raising path."""
        cdef int k = self._index(key)
        cdef double buf[CODEC_MAX_SIGNALS]
        cdef uint8_t out[CODEC_MAX_DLC]
        cdef int i, status
        cdef int n = self.msgs[k].n_data
        names = self.data_signal_names[k]
        if hasattr(values, "keys"):
            missing = [s for s in names if s not in values]
            extra = [s for s in values if s not in names]
            if missing or extra:
                raise KeyError(f"{self.names[k]}: missing {missing}, unknown {extra}")
            values = [values[s] for s in names]
        if len(values) != n:
            raise ValueError(f"{self.names[k]}: expected {n} values {names}, got {len(values)}")
        for i in range(n):
            buf[i] = float(values[i])
        if not self.tx_enabled[k]:
            raise CodecError(RX_UNKNOWN_ID, f"{self.node} does not send {self.names[k]}")
        if counter is None:
            status = self.encode_c(k, buf, out)
        else:
            status = msg_encode(&self.msgs[k], buf, <uint8_t>(int(counter) & 0xFF), out)
        if status != RX_OK:
            raise CodecError(status, f"cannot encode {self.names[k]}")
        return PyBytes_FromStringAndSize(<char*>out, self.msgs[k].dlc)

    def encode_into(self, int msg_index, const double[::1] values, unsigned char[::1] out):
        """Non-raising fast encode: values (data signals) -> out[0:dlc]; returns status."""
        if msg_index < 0 or msg_index >= self.n_msgs or values.shape[0] < self.msgs[msg_index].n_data \
                or out.shape[0] < self.msgs[msg_index].dlc:
            return RX_UNKNOWN_ID
        return self.encode_c(msg_index, &values[0] if values.shape[0] else NULL, &out[0])

    def decode(self, long long frame_id, data):
        """Decode and check one frame; never raises for bad frames. Returns ``Decoded``."""
        cdef double buf[CODEC_MAX_SIGNALS]
        cdef Py_ssize_t n
        cdef const uint8_t* p = _as_bytes(data, &n)
        cdef int k = -1
        cdef int status
        if n > CODEC_MAX_DLC:
            status = RX_WRONG_DLC
            if 0 <= frame_id < CODEC_N_IDS and self.index_of[frame_id] >= 0 \
                    and self.rx_enabled[self.index_of[frame_id]]:
                k = self.index_of[frame_id]
                self.counts[status] += 1
                self.counts_by_msg[k][status] += 1
            else:
                status = RX_UNKNOWN_ID
                self.counts[status] += 1
        else:
            status = self.decode_c(<uint32_t>frame_id if 0 <= frame_id < CODEC_N_IDS else 0xFFFFFFFF,
                                   p, <int>n, buf, &k)
        name = self.names[k] if k >= 0 else None
        if status != RX_OK:
            return Decoded(status, REASONS[status], name, None, None)
        names = self.data_signal_names[k]
        values = {names[i]: buf[i] for i in range(self.msgs[k].n_data)}
        counter = None
        if self.msgs[k].counter_sig >= 0:
            counter = self.rx_state[k].last_counter
        return Decoded(status, REASONS[status], name, values, counter)

    def decode_values(self, long long frame_id, data, double[::1] out):
        """Non-raising fast decode of the data signals into ``out``; returns status."""
        cdef Py_ssize_t n
        cdef const uint8_t* p = _as_bytes(data, &n)
        cdef int k
        cdef double buf[CODEC_MAX_SIGNALS]
        cdef int status, i
        if n > CODEC_MAX_DLC:
            n = CODEC_MAX_DLC + 1
        status = self.decode_c(<uint32_t>frame_id if 0 <= frame_id < CODEC_N_IDS else 0xFFFFFFFF,
                               p, <int>n, buf, &k)
        if status == RX_OK:
            for i in range(min(<Py_ssize_t>self.msgs[k].n_data, out.shape[0])):
                out[i] = buf[i]
        return status

    # ---- E2E state and counters

    def next_counter(self, key):
        return self.tx_counter[self._index(key)]

    def set_next_counter(self, key, int value):
        cdef int k = self._index(key)
        self.tx_counter[k] = value & self.msgs[k].counter_mask

    def set_max_delta_counter(self, key, int value):
        if not 1 <= value <= 14:
            raise ValueError("max_delta_counter must be within 1..14")
        self.rx_state[self._index(key)].max_delta = value

    def reset_e2e(self):
        """Forget every received counter (e.g. after an NMT reset); next frame accepted."""
        cdef int k
        for k in range(self.n_msgs):
            self.rx_state[k].last_counter = -1

    @property
    def counters(self):
        """Accepted frames and rejections by reason: {'ok': n, 'unknown_id': n, ...}."""
        return {REASONS[i]: int(self.counts[i]) for i in range(N_STATUS)}

    def counters_by_message(self):
        """{message name: {reason: n}} for every message with any traffic."""
        out = {}
        cdef int k, i
        for k in range(self.n_msgs):
            row = {REASONS[i]: int(self.counts_by_msg[k][i]) for i in range(N_STATUS)}
            if any(row.values()):
                out[self.names[k]] = row
        return out

    @property
    def rejected(self):
        return int(sum(self.counts[i] for i in range(1, N_STATUS)))

    def reset_counters(self):
        memset(self.counts, 0, sizeof(self.counts))
        memset(self.counts_by_msg, 0, sizeof(self.counts_by_msg))


# ----------------------------------------------------------------------------- controller

_TWO_PI = 6.283185307179586


cdef object _frame_out(int status, int dlc, uint8_t* out):
    """(status, frame bytes or None) for the Python wrappers."""
    if status != RX_OK:
        return status, None
    return status, PyBytes_FromStringAndSize(<char*>out, dlc)

#: rx roles -> (Dest, per joint?) ; the slot is the joint (0..2), gauge (0..1) or node index
_RX_ROLES = (
    ("encoder.position", D_POS), ("pressure.a", D_PA), ("pressure.b", D_PB),
    ("valve.status_word", D_VSTATUS), ("valve.actual_current", D_VCURRENT),
    ("valve.spool_position", D_SPOOL), ("encoder.status", D_ENC_STATUS),
    ("pressure.status", D_PRES_STATUS),
)
_FRESH_OF = {D_POS: (FRESH_ENC_J1, FRESH_ENC_J2, FRESH_ENC_J3),
             D_PA: (FRESH_PRES_J1, FRESH_PRES_J2, FRESH_PRES_J3),
             D_PB: (FRESH_PRES_J1, FRESH_PRES_J2, FRESH_PRES_J3),
             D_VSTATUS: (FRESH_VALVE_J1, FRESH_VALVE_J2, FRESH_VALVE_J3)}


cdef class ControllerCodec(Codec):
    """The controller's endpoint (DBC node ``Controller``) with the fast paths:

    * ``decode_into(Measurement*, id, data, dlc)``: check a received frame and write it
      straight into the measurement struct (or node health); returns RxStatus;
    * ``encode_frame(i, Command*, out)``: the i-th frame built from a Command (``n_tx``
      of them: the profile's setpoint frames -- one shared frame, or one per valve with
      its control word -- and control-word-only frames);
    * ``encode_sync``, ``encode_heartbeat``, ``encode_estop`` (profiles with an E-stop frame).

    ``source``: a bus profile (``BusProfile`` as configured, or a name; None = default).
    ``bus``: the [bus] settings (``hdfra_rt.config.bus.BusSettings``) for what the profile
    leaves to the configuration: encoder resolution, zero and direction (positions in
    counts) and the valve characteristic (setpoints as a fraction of full stroke).
    Message-to-field wiring is resolved from the profile's roles here, once.
    """

    def __init__(self, source=None, node="Controller", *, bus=None,
                 int max_delta_counter=DEFAULT_MAX_DELTA_COUNTER):
        cdef int k, j, i
        from .profile import load_profile

        prof = load_profile(source)
        Codec.__init__(self, prof, node, max_delta_counter=max_delta_counter)
        self.profile = prof
        memset(&self.health, 0, sizeof(NodeHealth))
        memset(self.rx_map, 0, sizeof(self.rx_map))
        memset(self.tx, 0, sizeof(self.tx))
        nodes = [n.name for n in self.db.nodes]
        if len(nodes) > CODEC_MAX_NODES:
            raise ValueError("too many nodes")
        self.node_names = tuple(nodes)
        for k in range(CODEC_MAX_NODES):
            self.health.nmt_state[k] = 0xFF

        def where(ref, role):
            if ref.message not in self.names:
                raise ValueError(f"role {role}: no message {ref.message}")
            kk = self.names.index(ref.message)
            sig = self.data_signal_names[kk]
            if ref.signal not in sig:
                raise ValueError(f"role {role}: {ref} is not a data signal")
            return kk, sig.index(ref.signal)

        def unit(ref):
            return self.db.get_message_by_name(ref.message).get_signal_by_name(ref.signal).unit or ""

        def rx(role, dst, slot, fresh=0):
            ref = prof.role(role, joint=slot + 1 if dst not in (D_HB, D_EMCY_CODE, D_EMCY_REG) else None,
                            node=nodes[slot] if dst in (D_HB, D_EMCY_CODE, D_EMCY_REG) else None) \
                if role not in ("strain.gauge1", "strain.gauge2", "strain.status") else prof.role(role)
            if ref is None:
                return None
            kk, d = where(ref, role)
            if not self.rx_enabled[kk]:
                return None
            wiring.append((kk, d, dst, slot, fresh))
            return ref

        # sensors and valve status, per joint
        wiring = []                     # (message index, data index, Dest, slot, fresh bits)
        self.enc_counts = 0
        bus_values = bus
        for role, dst in _RX_ROLES:
            for j in range(3):
                ref = rx(role, dst, j, _FRESH_OF[dst][j] if dst in _FRESH_OF else 0)
                if ref is not None and dst == D_POS:
                    u = unit(ref)
                    if u == "counts":
                        if bus_values is None:
                            raise ValueError(f"{ref}: encoder positions in counts need the [bus] encoder settings")
                        self.enc_counts = 1
                        cpr = float(bus_values["encoder_counts_per_rev"])
                        self.enc_offset[j] = float(bus_values["encoder_offset_counts"][j])
                        self.enc_rad_per_count[j] = float(bus_values["encoder_direction"][j]) * _TWO_PI / cpr
                    elif u != "rad":
                        raise ValueError(f"{ref}: encoder position unit {u!r} (expected rad or counts)")
                elif ref is None and role in ("encoder.position", "pressure.a", "pressure.b",
                                              "valve.status_word", "valve.spool_position"):
                    raise ValueError(f"profile {prof.name}: the controller needs role {role} for J{j + 1}")
        for g, role in enumerate(("strain.gauge1", "strain.gauge2")):
            if rx(role, D_STRAIN, g, FRESH_STRAIN_L3 | FRESH_STRAINS) is None:
                raise ValueError(f"profile {prof.name}: the controller needs role {role}")
        rx("strain.status", D_STRAIN_STATUS, 0)
        for k, name in enumerate(nodes):
            if name == node:
                continue
            rx("heartbeat.state", D_HB, k)
            rx("emcy.code", D_EMCY_CODE, k)
            rx("emcy.register", D_EMCY_REG, k)
        for kk, d, dst, slot, fresh in wiring:
            i = self.rx_map[kk].n
            if i >= CODEC_MAX_SIGNALS:
                raise ValueError(f"{self.names[kk]}: too many mapped signals")
            self.rx_map[kk].src[i] = d
            self.rx_map[kk].dst[i] = dst
            self.rx_map[kk].slot[i] = slot
            self.rx_map[kk].fresh |= fresh
            self.rx_map[kk].n = i + 1

        # frames built from a Command: every message carrying a setpoint or control word role
        out_msgs = []
        for role in ("valve.setpoint", "valve.control_word"):
            for j in range(3):
                ref = prof.require(role, joint=j + 1)
                if ref.message not in out_msgs:
                    out_msgs.append(ref.message)
        if len(out_msgs) > CODEC_MAX_TX:
            raise ValueError(f"more than {CODEC_MAX_TX} command frames")
        full_scale = float(bus_values["valve_full_scale_current_a"]) if bus_values is not None else 0.0
        for i, mname in enumerate(out_msgs):
            kk = self.names.index(mname)
            if not self.tx_enabled[kk]:
                raise ValueError(f"{mname}: not sent by {node}")
            t = &self.tx[i]
            t.msg = kk
            t.n = self.msgs[kk].n_data
            for d in range(t.n):
                t.src[d] = S_ZERO
            for j in range(3):
                ref = prof.require("valve.setpoint", joint=j + 1)
                if ref.message == mname:
                    _, d = where(ref, "valve.setpoint")
                    t.src[d] = S_SETPOINT
                    t.slot[d] = j
                    t.has_setpoint = 1
                    u = unit(ref)
                    if u == "A":
                        t.gain[d] = 1.0
                    elif u == "1":
                        if not full_scale > 0:
                            raise ValueError(f"{ref}: setpoints as a fraction need bus.valve_full_scale_current_a")
                        t.gain[d] = 1.0 / full_scale
                    else:
                        raise ValueError(f"{ref}: setpoint unit {u!r} (expected A or 1)")
                ref = prof.require("valve.control_word", joint=j + 1)
                if ref.message == mname:
                    _, d = where(ref, "valve.control_word")
                    t.src[d] = S_CONTROL_WORD
                    t.slot[d] = j
        self.n_tx = len(out_msgs)

        self.i_sync = self.names.index(prof.require("sync").message)
        self.sync_has_counter = prof.has("sync.counter")
        self.i_heartbeat = self.names.index(prof.require("heartbeat.state", node=node).message)
        self.i_nmt = self.names.index(prof.require("nmt.command").message)
        self.i_estop = self.names.index(prof.role("estop.active").message) if prof.has("estop.active") else -1
        if self.sync_has_counter and self.msgs[self.i_sync].n_data != 1:
            raise ValueError("the SYNC counter must be the SYNC's only data signal")
        if tuple(self.data_signal_names[self.i_nmt]) != (prof.require("nmt.command").signal,
                                                         prof.require("nmt.node_id").signal):
            raise ValueError("the NMT message must carry the command, then the node id")

    cdef int decode_into(self, Measurement* meas, uint32_t frame_id, const uint8_t* data,
                         int dlc) noexcept nogil:
        cdef double v[CODEC_MAX_SIGNALS]
        cdef double x
        cdef int k, i, j, status
        cdef uint32_t fm
        cdef const RxMap* m
        status = self.decode_c(frame_id, data, dlc, v, &k)
        if status != RX_OK:
            return status
        m = &self.rx_map[k]
        fm = meas.fresh_mask | m.fresh
        for i in range(m.n):
            j = m.slot[i]
            x = v[m.src[i]]
            if m.dst[i] == D_POS:
                if self.enc_counts:
                    x = x - self.enc_offset[j]            # 32-bit position value: signed wrap
                    if x >= 2147483648.0:
                        x -= 4294967296.0
                    elif x < -2147483648.0:
                        x += 4294967296.0
                    x *= self.enc_rad_per_count[j]
                meas.joint_pos_rad[j] = x
            elif m.dst[i] == D_PA:
                meas.p_a_pa[j] = x
            elif m.dst[i] == D_PB:
                meas.p_b_pa[j] = x
            elif m.dst[i] == D_STRAIN:
                meas.strain[j] = x
            elif m.dst[i] == D_VSTATUS:
                meas.valve_status[j] = <uint16_t>x
            elif m.dst[i] == D_VCURRENT:
                meas.valve_current_a[j] = x
            elif m.dst[i] == D_SPOOL:
                meas.spool_pos_frac[j] = x
            elif m.dst[i] == D_ENC_STATUS:
                self.health.encoder_status[j] = <uint8_t>x
            elif m.dst[i] == D_PRES_STATUS:
                self.health.pressure_status[j] = <uint8_t>x
            elif m.dst[i] == D_STRAIN_STATUS:
                self.health.strain_status = <uint8_t>x
            elif m.dst[i] == D_HB:
                self.health.nmt_state[j] = <uint8_t>x
                self.health.heartbeats[j] += 1
            elif m.dst[i] == D_EMCY_CODE:
                self.health.emcy_code[j] = <uint16_t>x
                self.health.emcy_count[j] += 1
            elif m.dst[i] == D_EMCY_REG:
                self.health.emcy_register[j] = <uint8_t>x
        if (fm & (FRESH_PRES_J1 | FRESH_PRES_J2 | FRESH_PRES_J3)) == (FRESH_PRES_J1 | FRESH_PRES_J2 | FRESH_PRES_J3):
            fm |= FRESH_PRESSURES
        if (fm & (FRESH_ENC_J1 | FRESH_ENC_J2 | FRESH_ENC_J3)) == (FRESH_ENC_J1 | FRESH_ENC_J2 | FRESH_ENC_J3):
            fm |= FRESH_ENCODERS
        if (fm & (FRESH_VALVE_J1 | FRESH_VALVE_J2 | FRESH_VALVE_J3)) == (FRESH_VALVE_J1 | FRESH_VALVE_J2 | FRESH_VALVE_J3):
            fm |= FRESH_VALVE_STATUS
        meas.fresh_mask = fm
        return RX_OK

    cdef int decode_message_into(self, Measurement* meas, object msg):
        """decode_into from a python-can Message (arbitration_id, data)."""
        cdef Py_ssize_t n
        cdef const uint8_t* p
        data = msg.data
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.counts[<int>RX_UNKNOWN_ID] += 1
            return RX_UNKNOWN_ID
        p = _as_bytes(data, &n)
        if n > CODEC_MAX_DLC:
            n = CODEC_MAX_DLC + 1
        return self.decode_into(meas, <uint32_t>msg.arbitration_id, p, <int>n)

    cdef int encode_frame(self, int i, const Command* cmd, uint8_t* out) noexcept nogil:
        cdef double v[CODEC_MAX_SIGNALS]
        cdef const TxMap* t
        cdef int d
        if i < 0 or i >= self.n_tx:
            return RX_UNKNOWN_ID
        t = &self.tx[i]
        for d in range(t.n):
            if t.src[d] == S_SETPOINT:
                v[d] = cmd.valve_current_a[t.slot[d]] * t.gain[d]
            elif t.src[d] == S_CONTROL_WORD:
                v[d] = cmd.control_word[t.slot[d]]
            else:
                v[d] = 0.0
        return self.encode_c(t.msg, v, out)

    cdef int encode_sync(self, uint8_t counter, uint8_t* out) noexcept nogil:
        cdef double v = counter
        return self.encode_c(self.i_sync, &v, out)

    cdef int encode_heartbeat(self, uint8_t nmt_state, uint8_t* out) noexcept nogil:
        cdef double v = nmt_state
        return self.encode_c(self.i_heartbeat, &v, out)

    cdef int encode_estop(self, uint8_t active, uint8_t reason, uint8_t* out) noexcept nogil:
        cdef double v[2]
        if self.i_estop < 0:
            return RX_UNKNOWN_ID
        v[0] = active
        v[1] = reason
        return self.encode_c(self.i_estop, v, out)

    # --------------------------------------------------------------- Python wrappers

    def tx_frame(self, int i):
        """(message name, frame id, DLC, carries setpoints) of the i-th Command frame."""
        if not 0 <= i < self.n_tx:
            raise IndexError(i)
        k = self.tx[i].msg
        return self.names[k], self.infos[k].frame_id, self.infos[k].dlc, bool(self.tx[i].has_setpoint)

    def tx_frame_index(self, name):
        """Index (for ``encode_frame``) of the Command frame carried by message ``name``."""
        for i in range(self.n_tx):
            if self.names[self.tx[i].msg] == name:
                return i
        raise KeyError(f"{name} is not built from the Command")

    @property
    def sync_id(self):
        return self.infos[self.i_sync].frame_id

    @property
    def heartbeat_id(self):
        return self.infos[self.i_heartbeat].frame_id

    @property
    def nmt_id(self):
        return self.infos[self.i_nmt].frame_id

    @property
    def estop_id(self):
        """Frame id of the E-stop frame, or None (profiles without one)."""
        return None if self.i_estop < 0 else self.infos[self.i_estop].frame_id

    def decode_to(self, MeasurementBuffer buf, long long frame_id, data):
        """Python-level decode_into (tests, tools): returns RxStatus."""
        cdef Py_ssize_t n
        cdef const uint8_t* p = _as_bytes(data, &n)
        if n > CODEC_MAX_DLC:
            n = CODEC_MAX_DLC + 1
        return self.decode_into(&buf.m, <uint32_t>frame_id if 0 <= frame_id < CODEC_N_IDS else 0xFFFFFFFF,
                                p, <int>n)

    def decode_message_to(self, MeasurementBuffer buf, msg):
        """decode_into from a python-can Message."""
        return self.decode_message_into(&buf.m, msg)

    def encode_frame_py(self, int i, CommandBuffer cmd):
        """(status, bytes or None) of the i-th Command frame for ``cmd``."""
        cdef uint8_t out[CODEC_MAX_DLC]
        if not 0 <= i < self.n_tx:
            return RX_UNKNOWN_ID, None
        return _frame_out(self.encode_frame(i, &cmd.c, out), self.msgs[self.tx[i].msg].dlc, out)

    def encode_sync_py(self, int counter):
        cdef uint8_t out[CODEC_MAX_DLC]
        return _frame_out(self.encode_sync(<uint8_t>counter, out), self.msgs[self.i_sync].dlc, out)

    def encode_heartbeat_py(self, int nmt_state):
        cdef uint8_t out[CODEC_MAX_DLC]
        return _frame_out(self.encode_heartbeat(<uint8_t>nmt_state, out), self.msgs[self.i_heartbeat].dlc, out)

    def encode_estop_py(self, int active, int reason):
        cdef uint8_t out[CODEC_MAX_DLC]
        if self.i_estop < 0:
            return RX_UNKNOWN_ID, None
        return _frame_out(self.encode_estop(<uint8_t>active, <uint8_t>reason, out), self.msgs[self.i_estop].dlc, out)

    def node_health(self):
        """Node health: {'nodes': {name: {nmt_state, heartbeats, emcy_code, emcy_register,
        emcy_count}}, 'encoder_status': [..], 'pressure_status': [..], 'strain_status': n}."""
        cdef int i
        nodes = {}
        for i, name in enumerate(self.node_names):
            nodes[name] = {
                "nmt_state": None if self.health.nmt_state[i] == 0xFF else int(self.health.nmt_state[i]),
                "heartbeats": int(self.health.heartbeats[i]),
                "emcy_code": int(self.health.emcy_code[i]),
                "emcy_register": int(self.health.emcy_register[i]),
                "emcy_count": int(self.health.emcy_count[i]),
            }
        return {
            "nodes": nodes,
            "encoder_status": [int(self.health.encoder_status[i]) for i in range(3)],
            "pressure_status": [int(self.health.pressure_status[i]) for i in range(3)],
            "strain_status": int(self.health.strain_status),
        }


# ----------------------------------------------------------------------------- buffers

cdef class MeasurementBuffer:
    """A ``Measurement`` struct owned by Python (tests, tools, the bench)."""

    def __init__(self):
        memset(&self.m, 0, sizeof(Measurement))
        for i in range(3):
            self.m.joint_vel_rad_s[i] = NAN
            self.m.valve_current_a[i] = NAN     # not every profile carries it

    def clear_fresh(self):
        self.m.fresh_mask = 0

    @property
    def fresh_mask(self):
        return self.m.fresh_mask

    def as_dict(self):
        return {
            "t_s": self.m.t_s,
            "joint_pos_rad": [self.m.joint_pos_rad[i] for i in range(3)],
            "joint_vel_rad_s": [self.m.joint_vel_rad_s[i] for i in range(3)],
            "p_a_pa": [self.m.p_a_pa[i] for i in range(3)],
            "p_b_pa": [self.m.p_b_pa[i] for i in range(3)],
            "strain": [self.m.strain[i] for i in range(2)],
            "valve_current_a": [self.m.valve_current_a[i] for i in range(3)],
            "spool_pos_frac": [self.m.spool_pos_frac[i] for i in range(3)],
            "valve_status": [int(self.m.valve_status[i]) for i in range(3)],
            "fresh_mask": int(self.m.fresh_mask),
        }


cdef class CommandBuffer:
    """A ``Command`` struct owned by Python."""

    def __init__(self, valve_current_a=(0.0, 0.0, 0.0), control_word=(0, 0, 0)):
        self.set(valve_current_a, control_word)

    def set(self, valve_current_a=None, control_word=None):
        cdef int i
        if valve_current_a is not None:
            for i in range(3):
                self.c.valve_current_a[i] = float(valve_current_a[i])
        if control_word is not None:
            for i in range(3):
                self.c.control_word[i] = int(control_word[i])

    @property
    def valve_current_a(self):
        return [self.c.valve_current_a[i] for i in range(3)]

    @property
    def control_word(self):
        return [int(self.c.control_word[i]) for i in range(3)]


# exported constants for Python callers
FRESH_BITS = {
    "encoders": FRESH_ENCODERS, "pressures": FRESH_PRESSURES, "strains": FRESH_STRAINS,
    "valve_status": FRESH_VALVE_STATUS,
    "enc_j1": FRESH_ENC_J1, "enc_j2": FRESH_ENC_J2, "enc_j3": FRESH_ENC_J3,
    "pres_j1": FRESH_PRES_J1, "pres_j2": FRESH_PRES_J2, "pres_j3": FRESH_PRES_J3,
    "strain_l3": FRESH_STRAIN_L3,
    "valve_j1": FRESH_VALVE_J1, "valve_j2": FRESH_VALVE_J2, "valve_j3": FRESH_VALVE_J3,
}

# RxStatus members as plain module constants (RX_OK, RX_BAD_CRC, ...) for Python callers
for _member in RxStatus:
    globals()[_member.name] = int(_member)
del _member
