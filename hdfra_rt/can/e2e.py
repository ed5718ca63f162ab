"""Reference (pure Python) E2E protection, AUTOSAR profile 1 style.

The compiled codec (``codec.pyx``) is the implementation used at run time; this module
is the readable specification it is tested against, and a helper for tools that build
frames by hand (fault injection, captures).

* CRC-8 SAE J1850: polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no reflection
  (check value of ``b"123456789"`` is 0x4B).
* Data ID: the 11-bit frame id, fed to the CRC as its low byte then its high byte,
  before the payload bytes (every payload byte except the CRC byte itself).
* Alive counter: 4 bits, +1 modulo 16 per transmission. The receiver rejects a
  repeated counter (step 0) and a jump (step > max_delta); after a jump it
  resynchronises on the received value.
"""
from __future__ import annotations

POLY = 0x1D
INIT = 0xFF
XOR_OUT = 0xFF


def crc8_j1850(data: bytes, init: int = INIT, xor_out: int = XOR_OUT) -> int:
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xor_out


def e2e_crc(frame_id: int, payload: bytes, crc_byte: int) -> int:
    """CRC of a frame: data ID (id low, id high) + payload without ``payload[crc_byte]``."""
    body = bytes(b for i, b in enumerate(payload) if i != crc_byte)
    return crc8_j1850(bytes((frame_id & 0xFF, (frame_id >> 8) & 0xFF)) + body)


def protect(frame_id: int, payload: bytes, crc_byte: int = 0) -> bytes:
    """Return ``payload`` with a correct CRC written into ``crc_byte``."""
    out = bytearray(payload)
    out[crc_byte] = e2e_crc(frame_id, bytes(out), crc_byte)
    return bytes(out)


class CounterCheck:
    """Receiver-side alive-counter state for one message (the compiled codec's rule)."""

    OK, REPEATED, JUMP = "ok", "repeated_counter", "counter_jump"

    def __init__(self, bits: int = 4, max_delta: int = 2):
        self.modulus = 1 << bits
        self.max_delta = max_delta
        self.last: int | None = None

    def check(self, counter: int) -> str:
        if self.last is None:
            self.last = counter
            return self.OK
        delta = (counter - self.last) % self.modulus
        if delta == 0:
            return self.REPEATED
        self.last = counter
        return self.OK if delta <= self.max_delta else self.JUMP
