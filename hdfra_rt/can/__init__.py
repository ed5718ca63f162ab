"""CAN contract of the controller: DBC loading, compiled codec, E2E, bus adapter, schedule.

Submodules (import the one you need; the compiled codec is loaded lazily so the pure
Python parts (schedule, bus adapter, capture) work before the extension is built):

- ``hdfra_rt.can.dbc``      -- load ``can_dbc/hdfra.dbc`` with cantools (strict)
- ``hdfra_rt.can.codec``    -- compiled per-message codec (``Codec``) and the controller's
  fast path (``ControllerCodec``: ``decode_into(Measurement*)``, ``encode_command(Command*)``)
- ``hdfra_rt.can.e2e``      -- reference CRC-8 SAE J1850 / alive counter (pure Python)
- ``hdfra_rt.can.bus``      -- ``open_bus(spec, **opts)``: python-can adapter with counters
- ``hdfra_rt.can.schedule`` -- which frame at which rate, bus-load arithmetic
- ``hdfra_rt.can.capture``  -- candump ``.log`` capture writer
"""
from __future__ import annotations

import importlib

_LAZY = {
    "Codec": "codec",
    "ControllerCodec": "codec",
    "MeasurementBuffer": "codec",
    "CommandBuffer": "codec",
    "Decoded": "codec",
    "REASONS": "codec",
    "load_dbc": "dbc",
    "open_bus": "bus",
    "CanBus": "bus",
    "BusStats": "bus",
    "Schedule": "schedule",
    "default_schedule": "schedule",
}


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'hdfra_rt.can' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{mod}"), name)
