"""Small shared pieces of the device models: DBC value tables, DBC quantisation, seeded noise.

Nothing here hand-codes a frame layout or a code value: value tables (NMT states, status
and control words, EMCY codes) and signal resolutions are read from the DBC (cantools
database) once, at construction. The pure state machines work with the table *names*
(``"DEVICE_MODE_ACTIVE"``, ``"RPDO_TIMEOUT"``); the adapters translate names to codes.
"""
from __future__ import annotations

import math

import numpy as np


class ValueTable:
    """Name <-> code of one DBC value table (the choices of a signal)."""

    def __init__(self, signal):
        if not signal.choices:
            raise ValueError(f"signal {signal.name} has no value table in the DBC")
        self.signal = signal.name
        self.code_of = {str(v): int(k) for k, v in signal.choices.items()}
        self.name_of = {int(k): str(v) for k, v in signal.choices.items()}

    def code(self, name: str) -> int:
        try:
            return self.code_of[name]
        except KeyError:
            raise KeyError(f"{name!r} is not in the DBC value table of {self.signal} "
                           f"({sorted(self.code_of)})") from None

    def name(self, code: int, default: str | None = None) -> str | None:
        return self.name_of.get(int(code), default)


def value_table(db, message: str, signal: str) -> ValueTable:
    return ValueTable(db.get_message_by_name(message).get_signal_by_name(signal))


class SignalQuant:
    """The value a DBC signal can carry: ``raw = round((v - offset)/scale)`` (half to
    even, the codec's and cantools' rule), clamped to the accepted raw range (the bit
    range intersected with the DBC minimum/maximum, 1e-6 LSB tolerance, as the codec),
    back to physical as ``raw*scale + offset``. A device that reports the quantised value
    and a receiver that decodes the frame therefore see the same double."""

    __slots__ = ("name", "scale", "offset", "raw_lo", "raw_hi", "phys_lo", "phys_hi")

    def __init__(self, signal):
        self.name = signal.name
        self.scale = float(signal.scale)
        self.offset = float(signal.offset)
        if signal.is_signed:
            lo, hi = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
        else:
            lo, hi = 0, (1 << signal.length) - 1
        if signal.minimum is not None:
            lo = max(lo, math.ceil((signal.minimum - self.offset) / self.scale - 1e-6))
        if signal.maximum is not None:
            hi = min(hi, math.floor((signal.maximum - self.offset) / self.scale + 1e-6))
        self.raw_lo, self.raw_hi = int(lo), int(hi)
        self.phys_lo = self.raw_lo * self.scale + self.offset
        self.phys_hi = self.raw_hi * self.scale + self.offset

    def raw(self, value: float) -> int:
        """Raw integer for a physical value, clamped to the accepted range."""
        if value != value:               # NaN: report the lower end (a device never sends NaN)
            return self.raw_lo
        r = round((value - self.offset) / self.scale)
        if r < self.raw_lo:
            return self.raw_lo
        if r > self.raw_hi:
            return self.raw_hi
        return int(r)

    def phys(self, raw: int) -> float:
        return raw * self.scale + self.offset

    def __call__(self, value: float) -> float:
        """Quantised physical value (what the receiver decodes)."""
        return self.raw(value) * self.scale + self.offset


def signal_quant(db, message: str, signal: str) -> SignalQuant:
    return SignalQuant(db.get_message_by_name(message).get_signal_by_name(signal))


def node_rng(seed: int, node_id: int) -> np.random.Generator:
    """The noise generator of one node: independent streams per node, reproducible per
    seed (``SeedSequence([seed, node_id])``)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), int(node_id)])))


class GaussianNoise:
    """Standard-normal draws from a seeded generator, in blocks (no per-sample array
    allocation). ``next()`` returns one float; the stream depends only on the seed."""

    __slots__ = ("rng", "block", "_buf", "_i")

    def __init__(self, rng: np.random.Generator, block: int = 1024):
        self.rng = rng
        self.block = int(block)
        self._buf = rng.standard_normal(self.block)
        self._i = 0

    def next(self) -> float:
        if self._i >= self.block:
            self.rng.standard_normal(out=self._buf)
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return float(v)
