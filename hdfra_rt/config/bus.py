"""The controller configuration's [bus] table: which bus profile, and what a real device
needs that the profile does not fix (node ids, SYNC counter, the valve characteristic,
the encoders' resolution and zero, heartbeats, the identities to expect, timeouts).

The fields join the controller schema (hdfra_rt.config.controller); ``BusSettings.of(cfg)``
reads them back, and ``BusSettings.profile()`` is the bus profile as configured (node ids
moved, SYNC counter set: hdfra_rt.can.profile). docs/can.md lists every key; docs/deploy.md
walks through setting them for real devices.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from .schema import Field

#: the simulated devices' identity (firmware_model/eds/*.eds): the shipped defaults, so a
#: HIL run checks identity as a deployment does; real devices: set your own (docs/deploy.md)
SIM_VENDOR_ID = 0x48444652
SIM_PRODUCT_CODES = {"valve": 0x04080001, "encoder": 0x04060001, "pressure": 0x04040001, "strain": 0x04040002}
NODES = ("Controller", "ValveJ1", "ValveJ2", "ValveJ3", "EncoderJ1", "EncoderJ2", "EncoderJ3",
         "PressureJ1", "PressureJ2", "PressureJ3", "StrainL3")
U32 = 0xFFFFFFFF


def _i(key, default, unit="", doc="", lo=None, hi=None):
    return Field(key, "int", default, unit, doc, lo=lo, hi=hi)


def bus_fields(profiles: tuple[str, ...]) -> list[Field]:
    out = [
        Field("bus.profile", "str", "cia", "", "bus profile: can_dbc/<name>.toml", choices=profiles),
        _i("bus.sync_counter_overflow", 240, "1",
           "SYNC counter 1..N (CiA 301 0x1019, written to every device); 0 = SYNC without counter "
           "(then TPDOs cannot be phased: see docs/can.md)", lo=0, hi=240),
        Field("bus.valve_full_scale_current_a", "float", 0.025, "A",
              "coil current of a 100 % setpoint (16384): the amplifier's valve characteristic (cia)",
              lo=0.0, lo_open=True, hi=10.0),
        _i("bus.valve_rpdo_timeout_ms", 20, "ms", "RPDO1 deadline monitoring 0x1400 sub 5 (the setpoint watchdog); 0 = off",
           lo=0, hi=60000),
        _i("bus.valve_device_mode", 1, "1", "CiA 408 0x6042 device mode (1 = set-point via bus)", lo=-128, hi=127),
        _i("bus.valve_control_mode", 1, "1", "CiA 408 0x6043 device control mode (1 = spool position, open loop)",
           lo=-128, hi=127),
        _i("bus.encoder_counts_per_rev", 1 << 20, "counts", "CiA 406 0x6001 measuring units per revolution (cia)",
           lo=4, hi=1 << 30),
        Field("bus.encoder_offset_counts", "ints", (0, 0, 0), "counts",
              "per joint: position value at joint angle 0 (cia; the 32-bit value wraps)", lo=0, hi=U32, length=3),
        Field("bus.encoder_direction", "ints", (1, 1, 1), "1", "per joint: +1 or -1 (cia)", lo=-1, hi=1, length=3),
        _i("bus.heartbeat_producer_ms", 100, "ms", "every device's heartbeat (0x1017)", lo=1, hi=65535),
        _i("bus.heartbeat_consumer_ms", 300, "ms",
           "the valves' consumer time of the controller's heartbeat (0x1016 sub 1); 0 = off", lo=0, hi=65535),
        Field("bus.boot_timeout_s", "float", 10.0, "s",
              "wait this long for every node (boot-up, heartbeat or SDO answer); 0 = wait forever", lo=0.0, hi=86400.0),
        Field("bus.sdo_timeout_s", "float", 0.5, "s", "SDO response timeout at commissioning", lo=0.001, hi=60.0),
    ]
    for node in NODES:
        out.append(_i(f"bus.node_id.{node}", 0, "1", f"CANopen node id of {node} (0 = the profile's default)",
                      lo=0, hi=127))
    for kind in ("valve", "encoder", "pressure", "strain"):
        out.append(_i(f"bus.identity.{kind}.vendor_id", SIM_VENDOR_ID, "1",
                      f"expected 0x1018 sub 1 of every {kind} (0 = not checked)", lo=0, hi=U32))
        out.append(_i(f"bus.identity.{kind}.product_code", SIM_PRODUCT_CODES[kind], "1",
                      f"expected 0x1018 sub 2 of every {kind} (0 = not checked)", lo=0, hi=U32))
        out.append(_i(f"bus.identity.{kind}.revision_min", 0, "1",
                      f"lowest accepted 0x1018 sub 3 of every {kind}", lo=0, hi=U32))
        out.append(_i(f"bus.identity.{kind}.device_type", 0, "1",
                      f"expected 0x1000 of every {kind} (0 = only the profile number, the low 16 bits)",
                      lo=0, hi=U32))
    return out


BUS_RULES = [
    ("bus.sync_counter_overflow", lambda v: None if v["bus.sync_counter_overflow"] != 1
     else "1 is not a counter: use 0 (no counter) or 2..240"),
    ("bus.encoder_direction", lambda v: None if all(d in (-1, 1) for d in v["bus.encoder_direction"])
     else "every direction must be +1 or -1"),
]


@dataclass(frozen=True)
class BusSettings:
    """The [bus] values of one controller configuration."""

    values: Mapping[str, Any]
    source: str

    @classmethod
    def of(cls, cfg) -> "BusSettings":
        return cls({k: v for k, v in cfg.values.items() if k.startswith("bus.")}, cfg.source)

    def __getitem__(self, key: str) -> Any:
        return self.values[key if key.startswith("bus.") else f"bus.{key}"]

    @property
    def profile_name(self) -> str:
        return self["profile"]

    def node_id_overrides(self) -> dict[str, int]:
        return {n: self[f"node_id.{n}"] for n in NODES if self[f"node_id.{n}"]}

    def profile(self, name: str | None = None):
        """The bus profile as this configuration sets it up (``name`` overrides
        bus.profile, e.g. from --bus-profile)."""
        from ..can.profile import load_profile

        prof = load_profile(name or self.profile_name)
        overflow = self["sync_counter_overflow"]
        if prof.fixed_sync_counter:
            overflow = None            # the profile's SYNC always carries its counter
        return prof.configured(self.node_id_overrides(), overflow)

    def identity(self, kind: str) -> dict[str, int]:
        return {k: self[f"identity.{kind}.{k}"] for k in ("vendor_id", "product_code", "revision_min", "device_type")}

    def to_toml(self) -> str:
        """These settings as a controller TOML holding only its [bus] tables (a plant
        process started for a HIL run gets the controller's node ids and SYNC this way)."""
        def lit(v):
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, str):
                return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
            if isinstance(v, (list, tuple)):
                return "[" + ", ".join(lit(x) for x in v) + "]"
            return repr(v)

        tables: dict[str, list[str]] = {}
        for key, value in sorted(self.values.items()):
            table, _, leaf = key.rpartition(".")
            tables.setdefault(table, []).append(f"{leaf} = {lit(value)}")
        return "\n".join(f"[{t}]\n" + "\n".join(rows) + "\n" for t, rows in tables.items())

    @property
    def boot_timeout_s(self) -> float:
        t = self["boot_timeout_s"]
        return math.inf if t == 0 else t
