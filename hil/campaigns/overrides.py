"""A case's inputs as data: the override mapping a row carries, and the objects a run
takes, built from it.

A row's ``overrides`` column is this mapping as JSON (exact floats)::

    {"plant": {"hydraulics.bulk_modulus_pa": 5.1e8}, "controller": {"srs.k1": 1.1},
     "devices": {"pressure.noise_sigma_pa": 3.2e3}, "faults": {"drop": 0.02}}

``build_inputs`` turns it into (plant parameters, controller config, device configs,
fault specs) through the loaders that own each part, so a case is validated exactly as
``hdfra-hil run`` validates its options.
"""
from __future__ import annotations

import copy
import dataclasses
import json
from typing import Any

SECTIONS = ("plant", "controller", "devices", "faults")


def empty() -> dict:
    return {s: {} for s in SECTIONS}


def apply_value(over: dict, key: str, value: float, index: int | None = None, plant_file: str = "",
                config_file: str = "") -> dict:
    """Set ``key`` (``plant.x``, ``controller.x``, ``devices.type.field``, ``faults.drop``)
    to ``value`` in a copy of ``over``; ``index`` sets one element of a list-valued key."""
    from ..plant.params import resolve_key
    from .spec import base_value

    out = copy.deepcopy(over) if over else empty()
    for s in SECTIONS:
        out.setdefault(s, {})
    ns, _, rest = key.partition(".")
    if ns == "plant":
        rest = resolve_key(rest)
    if index is not None:
        current = out[ns].get(rest)
        if current is None:
            current = base_value(key, plant_file, config_file)
        if not isinstance(current, (list, tuple)):
            raise TypeError(f"{key} is not a list: index {index} does not apply")
        if index >= len(current):
            raise IndexError(f"{key} has {len(current)} elements: index {index} is out of range")
        current = list(current)
        current[index] = value
        value = current
    out[ns][rest] = value
    return out


def build_inputs(over: dict, plant_file: str = "", config_file: str = ""):
    """(PlantParams, ControllerConfig, DeviceConfigs, [fault spec]) for an override mapping."""
    from ..plant.params import load_plant_params
    from ..rig.devices import DeviceConfigs
    from ..transports.direct import compiled_config

    plant = load_plant_params(plant_file or None, {f"plant.{k}": v for k, v in over.get("plant", {}).items()})
    # the compiled direct loop's bus profile unless the campaign names another (bus.profile)
    ctrl = compiled_config(config_file or None, dict(over.get("controller", {})))
    by_type: dict[str, dict[str, Any]] = {}
    for k, v in over.get("devices", {}).items():
        typ, _, fld = k.partition(".")
        by_type.setdefault(typ, {})[fld] = v
    base = DeviceConfigs()
    devices = DeviceConfigs(**{typ: dataclasses.replace(getattr(base, typ), **fields)
                               for typ, fields in by_type.items()}) if by_type else base
    faults = []
    drop = over.get("faults", {}).get("drop", 0.0)
    if not 0.0 <= drop <= 1.0:
        raise ValueError(f"faults.drop {drop!r} is not a probability")
    if drop > 0.0:
        faults.append(f"drop:{drop!r}")
    return plant, ctrl, devices, faults


def dumps(over: dict) -> str:
    """Canonical JSON text (sorted keys, repr floats: exact round trip)."""
    return json.dumps({s: dict(sorted(over.get(s, {}).items())) for s in SECTIONS}, sort_keys=True)


def loads(text: str) -> dict:
    over = json.loads(text)
    return {s: over.get(s, {}) for s in SECTIONS}
