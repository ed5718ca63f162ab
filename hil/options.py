"""Command-line options shared by `hdfra-hil run` and `hdfra-hil table5`, and their
validation into (plant params, controller config)."""
from __future__ import annotations

import argparse

from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.config.schema import parse_set_option
from hdfra_rt.errors import ConfigError, UserError

from .plant.params import PLANT_SCHEMA, load_plant_params, resolve_key


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--transport", choices=("direct", "virtual", "socketcan", "process"), default="direct",
                   help="direct: in-process, no bus; virtual: python-can virtual bus (threads); "
                        "socketcan: a kernel CAN interface (separate processes); "
                        "process: the plant in its own process over a local unixcan pair (no kernel CAN)")
    p.add_argument("--channel", default=None, help="bus channel (virtual: any name; socketcan: vcan0, can0)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: the plant advances one substep per SYNC; realtime: wall clock")
    p.add_argument("--config", metavar="FILE", help="controller configuration TOML (default: packaged)")
    p.add_argument("--plant", metavar="FILE", help="plant parameter TOML (default: packaged Table 3)")
    p.add_argument("--set", dest="set_", metavar="KEY=VALUE", action="append", default=[],
                   help="override a parameter: plant.<key> (e.g. plant.bulk_modulus=4.9e8) or "
                        "controller.<key> (e.g. controller.srs.k1=0.4); repeatable")
    p.add_argument("--seed", type=int, default=0, help="seed of the disturbance and sensor noise (default 0)")
    p.add_argument("--out", metavar="DIR", help="write plots (PNG) and data (.npz) here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--capture", metavar="PATH", help="candump .log capture of every frame (bus transports)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="SCHED_FIFO priority of the controller loop (realtime mode; default: none, "
                        "80 on the two-process transports, whose plant runs at N - 10; 0 = none)")


def split_overrides(items: list[str]) -> tuple[dict, dict]:
    plant, ctrl = {}, {}
    for text in items:
        key, value = parse_set_option(text)
        if key.startswith("plant."):
            plant[key] = value
        elif key.startswith("controller."):
            ctrl[key] = value
        else:
            # a bare key: find which schema knows it
            if resolve_key(key) in PLANT_SCHEMA.by_key:
                plant[key] = value
            else:
                ctrl[key] = value
    return plant, ctrl


def load_configs(args: argparse.Namespace):
    plant_over, ctrl_over = split_overrides(args.set_)
    plant = load_plant_params(args.plant, plant_over)
    ctrl = load_controller_config(args.config, ctrl_over)
    return plant, ctrl


def check_duration(value: float | None) -> float | None:
    if value is None:
        return None
    if not (1.0 < value <= 3600.0):
        raise UserError(f"--duration {value}: must be in (1, 3600] seconds "
                        "(the settled metrics are taken from t = 1 s)")
    return value


__all__ = ["add_common", "load_configs", "split_overrides", "check_duration", "ConfigError"]
