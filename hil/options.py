"""Command-line options shared by `hdfra-hil run` and `hdfra-hil table5`, and their
validation into (plant params, controller config)."""
from __future__ import annotations

import argparse
import os

from hdfra_rt.cli_outputs import check_input_file
from hdfra_rt.cli_types import number, seed
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.config.schema import parse_set_option
from hdfra_rt.errors import ConfigError, UserError

from .plant.paper_params import PAPER_PLANT_SCHEMA
from .plant.params import PLANT_SCHEMA, load_plant_params, resolve_key


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--transport", choices=("direct", "virtual", "socketcan", "process"), default="direct",
                   help="direct: in-process, no bus; virtual: python-can virtual bus (threads); "
                        "socketcan: a kernel CAN interface (separate processes); "
                        "process: the plant in its own process over a local unixcan pair (no kernel CAN)")
    p.add_argument("--channel", default=None, help="bus channel (virtual: any name; socketcan: vcan0, can0)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: the plant advances one substep per SYNC; realtime: wall clock")
    p.add_argument("--config", metavar="FILE",
                   help="controller configuration TOML, or 'paper' (the paper's scheme as printed) (default: packaged)")
    p.add_argument("--plant", metavar="FILE",
                   help="plant parameter TOML, or 'paper' (the paper's own model, eq. 15; direct only) "
                        "(default: packaged Table 3)")
    p.add_argument("--bus-profile", metavar="NAME", default=None,
                   help="bus profile of the controller and the simulated devices: cia (CiA 301/406/408, "
                        "the default), cia-shared (the valves' RPDOs in one 1 kHz frame) or hdfra-e2e "
                        "(CRC + alive counter); overrides [bus] profile")
    p.add_argument("--safety", metavar="FILE",
                   help="safety supervisor TOML (thresholds, limits; default: packaged safety.toml); "
                        "bus transports supervise with it, every transport checks the reference against "
                        "its limits")
    p.add_argument("--set", dest="set_", metavar="KEY=VALUE", action="append", default=[],
                   help="override a parameter: plant.<key> (e.g. plant.bulk_modulus=4.9e8), "
                        "controller.<key> (e.g. controller.srs.k1=0.4) or safety.<key> (e.g. "
                        "safety.sync_window.max_late=1); repeatable")
    p.add_argument("--seed", type=seed, default=0, help="seed of the disturbance and sensor noise (default 0)")
    p.add_argument("--out", metavar="DIR", help="write plots (PNG) and data (.npz) here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--capture", metavar="PATH", help="candump .log capture of every frame (bus transports)")
    p.add_argument("--rt-priority", type=number(0, 99, integer=True), default=None, metavar="N",
                   help="SCHED_FIFO priority of the controller loop (realtime mode; default: none, "
                        "80 on the two-process transports, whose plant runs at N - 10; 0 = none)")


def split_overrides(items: list[str]) -> tuple[dict, dict]:
    """--set items -> (plant overrides, controller overrides); safety.* ones are
    safety_overrides()'s."""
    plant, ctrl = {}, {}
    for text in items:
        key, value = parse_set_option(text)
        if key.startswith("safety."):
            continue
        if key.startswith("plant."):
            plant[key] = value
        elif key.startswith("controller."):
            ctrl[key] = value
        else:
            # a bare key: find which schema knows it
            if resolve_key(key) in PLANT_SCHEMA.by_key or resolve_key(key) in PAPER_PLANT_SCHEMA.by_key:
                plant[key] = value
            else:
                ctrl[key] = value
    return plant, ctrl


def safety_overrides(items: list[str]) -> dict:
    """The --set safety.<key>=<value> items (load_safety_config takes the prefix off)."""
    return dict(kv for kv in map(parse_set_option, items) if kv[0].startswith("safety."))


def load_safety(args: argparse.Namespace):
    """--safety FILE and --set safety.* -> the supervisor's SafetyConfig (ConfigError
    naming the file or --set and the key)."""
    from hdfra_rt.safety.config import load_safety_config

    path = getattr(args, "safety", None)
    check_input_file("--safety", path)
    return load_safety_config(path, safety_overrides(args.set_))


def load_configs(args: argparse.Namespace):
    plant_over, ctrl_over = split_overrides(args.set_)
    name = getattr(args, "bus_profile", None)
    if name is not None:
        from hdfra_rt.can.profile import list_profiles

        if name not in list_profiles():
            raise UserError(f"--bus-profile {name}: unknown bus profile; profiles: {', '.join(list_profiles())}")
        ctrl_over["controller.bus.profile"] = name
    plant = load_plant_params(args.plant, plant_over)
    ctrl = load_controller_config(args.config, ctrl_over)
    check_substep(plant, ctrl.substep_s, "schedule.major_period_s / schedule.substeps")
    return plant, ctrl


def check_substep(plant, substep_s: float, key: str, source: str = "--set") -> None:
    """The plant advances by whole integrator steps per substep (one SYNC)."""
    step = plant["integrator.step_s"]
    ratio = substep_s / step
    if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6:
        raise ConfigError(source, key, f"the controller's substep {substep_s * 1e3:.6g} ms is not a whole multiple "
                                        f"of the plant's integrator step (integrator.step_s = {step:g} s)")


def add_duration(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=number(1.0, 3600.0, lo_open=True, unit="s"), default=None, metavar="S",
                   help="simulated seconds, in (1, 3600] (default 10)")


def check_capture(path: str | None) -> None:
    """The capture format follows the suffix (python-can's writers); refuse others now."""
    if not path:
        return
    from can.io.logger import MESSAGE_WRITERS

    suffix = os.path.splitext(path)[1].lower()
    if suffix not in MESSAGE_WRITERS:
        raise UserError(f"--capture {path}: unknown capture format {suffix or '(no suffix)'!r}; "
                        f"use one of {', '.join(sorted(MESSAGE_WRITERS))}")


def check_duration(value: float | None) -> float | None:
    if value is None:
        return None
    if not (1.0 < value <= 3600.0):
        raise UserError(f"--duration {value}: must be in (1, 3600] seconds "
                        "(the settled metrics are taken from t = 1 s)")
    return value


__all__ = ["add_common", "add_duration", "load_configs", "load_safety", "split_overrides", "safety_overrides",
           "check_duration", "check_capture",
           "ConfigError"]
