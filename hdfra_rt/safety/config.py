"""Safety supervisor configuration: typed schema (types, bounds, units), loaded once.

``load_safety_config(path, overrides)`` returns a ``SafetyConfig`` (a read-only flat
mapping of dotted keys), loaded like ``hdfra_rt.config.controller``: every problem is one
``ConfigError`` naming the file (or ``--set``) and the key. The compiled supervisor
freezes it into its C parameter struct at construction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from ..config.schema import Field, Schema, ValidatedConfig, load_toml
from ..errors import ConfigError

DEFAULT_SAFETY_FILE = Path(__file__).with_name("safety.toml")


def _t(key, default, doc, lo=1e-4, hi=10.0):
    return Field(key, "float", default, "s", doc, lo=lo, hi=hi)


def _v(key, default, unit, doc, lo=None, hi=None):
    return Field(key, "floats", tuple(default), unit, doc, lo=lo, hi=hi, length=3)


FIELDS = [
    _t("timeouts.encoder_s", 0.025, "encoder frame timeout, clean bus"),
    _t("timeouts.encoder_lossy_s", 0.055, "encoder frame timeout while other inputs lose frames"),
    _t("timeouts.pressure_s", 0.015, "pressure frame timeout, clean bus"),
    _t("timeouts.pressure_lossy_s", 0.015, "pressure frame timeout, lossy bus"),
    _t("timeouts.strain_s", 0.015, "strain frame timeout, clean bus"),
    _t("timeouts.strain_lossy_s", 0.015, "strain frame timeout, lossy bus"),
    _t("timeouts.valve_status_s", 0.025, "valve status frame timeout, clean bus"),
    _t("timeouts.valve_status_lossy_s", 0.115, "valve status frame timeout, lossy bus"),
    _t("timeouts.heartbeat_s", 0.25, "heartbeat consumer timeout, clean bus", hi=60.0),
    _t("timeouts.heartbeat_lossy_s", 0.55, "heartbeat consumer timeout, lossy bus", hi=60.0),
    Field("loss.time_constant_s", "float", 1.0, "s", "decay of the miss counts", lo=0.01, hi=100.0),
    Field("loss.corroboration_misses", "float", 2.0, "1", "others' misses for lossy timeouts", lo=0.5, hi=1e6),
    Field("sync_window.substeps", "int", 2, "substeps", "latest accepted arrival after the SYNC", lo=0, hi=1000),
    Field("sync_window.max_late", "int", 2, "1", "late frames of one input within late_window_s that trip "
          "(1: the first one)", lo=1, hi=16),
    Field("sync_window.late_window_s", "float", 0.1, "s", "window of sync_window.max_late", lo=1e-3, hi=100.0),
    # a joint range beyond one turn either way means no limit at all
    _v("limits.position_min_rad", (-1.3, -1.1, -0.8), "rad", "lower joint limits", lo=-2 * math.pi, hi=2 * math.pi),
    _v("limits.position_max_rad", (1.3, 1.1, 0.8), "rad", "upper joint limits", lo=-2 * math.pi, hi=2 * math.pi),
    _v("limits.velocity_max_rad_s", (6.0, 4.5, 5.0), "rad/s", "joint speed limits", hi=100.0),
    Field("limits.pressure_max_pa", "float", 31.5e6, "Pa", "chamber pressure upper limit", lo=1e5, hi=1e8),
    Field("limits.pressure_min_pa", "float", 5e4, "Pa", "cavitation limit", lo=0.0, hi=1e7),
    Field("limits.pressure_min_persist_s", "float", 1.0, "s", "time below the cavitation limit that trips",
          lo=0.0, hi=100.0),
    Field("output.current_limit_a", "float", 0.025, "A", "|I| counted as saturated", lo=0.0, lo_open=True, hi=1.0),
    Field("output.saturation_max_s", "float", 0.2, "s", "saturated longer than this trips", lo=0.0, hi=100.0),
    Field("e2e.max_errors", "int", 2, "1", "integrity errors within the window that trip", lo=1, hi=16),
    Field("e2e.window_s", "float", 0.1, "s", "integrity error window", lo=1e-3, hi=100.0),
    Field("e2e.max_delta_counter", "int", 6, "1", "codec alive-counter tolerance for the monitored inputs",
          lo=1, hi=14),
    Field("bus.error_frames_max", "int", 5, "1", "CAN error frames within the window that trip", lo=1, hi=16),
    Field("bus.window_s", "float", 0.05, "s", "error-frame window", lo=1e-3, hi=100.0),
    Field("stuck.encoder_samples", "int", 2, "samples", "repeats that make an encoder stuck (0 = off)", lo=0, hi=1000),
    Field("stuck.encoder_activity_rad", "float", 1e-4, "rad", "mean |change| per sample before", lo=0.0, hi=1.0),
    Field("stuck.pressure_samples", "int", 6, "samples", "repeats that make a pressure stuck (0 = off)", lo=0, hi=1000),
    Field("stuck.pressure_activity_pa", "float", 750.0, "Pa", "mean |change| per sample before", lo=0.0, hi=1e7),
    Field("stuck.strain_samples", "int", 0, "samples", "repeats that make a strain stuck (0 = off)", lo=0, hi=1000),
    Field("stuck.strain_activity", "float", 2e-6, "1", "mean |change| per sample before", lo=0.0, hi=1.0),
    Field("valves.require_active", "bool", True, "", "valves must report DEVICE_MODE_ACTIVE while armed"),
    Field("valves.enable_grace_s", "float", 0.1, "s", "after arm/rearm, before require_active applies",
          lo=0.0, hi=10.0),
    Field("following_error.enabled", "bool", True, "", "trip when a joint stays beyond its window (CiA 402 0x6065/0x6066)"),
    Field("following_error.window_rad", "floats", (0.5, 0.5, 0.15), "rad",
          "|position demand - encoder| allowed per joint (0x6065)", lo=1e-5, hi=3.2, length=3),
    Field("following_error.time_s", "floats", (0.1, 0.1, 0.1), "s",
          "how long a joint may stay beyond its window (0x6066)", lo=1e-3, hi=10.0, length=3),
]


def _lossy_rule(name):
    def rule(v):
        if v[f"timeouts.{name}_lossy_s"] < v[f"timeouts.{name}_s"]:
            return f"must be >= timeouts.{name}_s ({v[f'timeouts.{name}_s']:g} s)"
        return None
    return (f"timeouts.{name}_lossy_s", rule)


def _limits_rule(v):
    lo, hi = v["limits.position_min_rad"], v["limits.position_max_rad"]
    for j in range(3):
        if not lo[j] < hi[j]:
            return f"J{j + 1}: position_min_rad {lo[j]:g} must be below position_max_rad {hi[j]:g}"
    return None


RULES = [
    *[_lossy_rule(n) for n in ("encoder", "pressure", "strain", "valve_status", "heartbeat")],
    ("limits.position_min_rad", _limits_rule),
    ("limits.velocity_max_rad_s",
     lambda v: None if all(x > 0 for x in v["limits.velocity_max_rad_s"]) else "every value must be > 0"),
    ("limits.pressure_min_pa",
     lambda v: None if v["limits.pressure_min_pa"] < v["limits.pressure_max_pa"]
     else "must be below limits.pressure_max_pa"),
]

SAFETY_SCHEMA = Schema("safety", FIELDS, RULES)


@dataclass(frozen=True)
class SafetyConfig(ValidatedConfig):
    """The supervisor's validated thresholds and limits (docs/safety.md)."""


def load_safety_config(path: str | Path | None = None,
                       overrides: Mapping[str, Any] | None = None) -> SafetyConfig:
    """Load a safety TOML (default: the packaged ``safety.toml``), validate, apply
    overrides (keys with or without the ``safety.`` prefix). Raises ``ConfigError``."""
    path = Path(path) if path else DEFAULT_SAFETY_FILE
    values = SAFETY_SCHEMA.validate(load_toml(str(path)), str(path))
    if overrides:
        extra = {}
        for key, val in overrides.items():
            if not isinstance(key, str):
                raise ConfigError("--set", repr(key), "keys must be strings")
            extra[key[len("safety."):] if key.startswith("safety.") else key] = val
        values = SAFETY_SCHEMA.validate({**values, **extra}, "--set")
        # errors found later (the supervisor checks its rules against the bus schedule) name both
        return SafetyConfig(MappingProxyType(dict(values)), f"{path} with --set safety.*")
    return SafetyConfig(MappingProxyType(dict(values)), str(path))
