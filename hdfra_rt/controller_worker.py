"""The deployed controller as a worker of the real-time loop (`hdfra-rt run`).

`make_controller_worker(bus, config, schedule)` validates the controller configuration,
builds the composite controller with its reference, the compiled codec of the configured
bus profile ([bus] table), the safety supervisor and the CAN node, commissions the
devices over SDO (boot wait, identity checks, heartbeats, PDO mappings and transmission
types, valve modes: hdfra_rt.commissioning), starts them (NMT START), hands the bus to the node's FrameIO (``open_io``) and returns
the node; the loop then calls its `io_and_step` every substep (SYNC, this SYNC's
process data, controller, safety chain, setpoints) and `safe_stop` at the end.

The reference is the paper's trajectory by default ([reference] of the controller file is
not part of Table 4; `HDFRA_TRAJECTORY` may hold three expressions of t separated by ';'),
tabulated for `HDFRA_REFERENCE_S` seconds (default one hour) and held at its last
point after that (status CTRL_NO_REFERENCE).
"""
from __future__ import annotations

import math
import os

from .errors import DeviceError, UserError


def _env_seconds(name: str, default: float, lo: float, hi: float) -> float:
    text = os.environ.get(name)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"{name}={text!r}: not a number of seconds") from None
    if not (math.isfinite(value) and lo <= value <= hi):
        raise UserError(f"{name}={text!r}: must be within [{lo:g}, {hi:g}] s")
    return value


def make_controller_worker(bus, config, schedule, *, boot_timeout_s=None, boot_status=None,
                           boot_status_every_s=10.0, safety=None):
    """boot_timeout_s: the boot wait of commissioning (None: HDFRA_BOOT_TIMEOUT_S, else
    bus.boot_timeout_s; 0: forever); boot_status(line) gets commissioning's status line (the
    nodes still missing) at most every boot_status_every_s meanwhile; safety: the
    supervisor's SafetyConfig or TOML path (None: the packaged safety.toml)."""
    from .can.bus import CanBus
    from .can.codec import ControllerCodec
    from .config.controller import load_controller_config
    from .core.controllers import make_controller
    from .node import ControllerNode
    from .reference import check_joint_limits, paper_reference_table
    from .safety.supervisor import Supervisor

    cfg = load_controller_config(config)
    if abs(schedule.major_period_ns * 1e-9 - cfg.major_period_s) > 1e-12 or schedule.substeps != cfg.substeps:
        raise UserError(f"{config}: schedule.major_period_s/substeps ({cfg.major_period_s:g} s x {cfg.substeps}) "
                        f"differ from the loop's (--major-period-ms/--substeps)")
    if not isinstance(bus, CanBus):
        raise DeviceError("the controller worker needs an hdfra_rt.can.bus.CanBus")
    profile = cfg.bus.profile()
    codec = ControllerCodec(profile, bus=cfg.bus)
    seconds = _env_seconds("HDFRA_REFERENCE_S", 3600.0, 1.0, 9000.0)
    safety = Supervisor(safety, codec=codec, major_period_s=cfg.major_period_s, substeps=cfg.substeps,
                        current_limit_a=cfg["limits.valve_current_max_a"])
    try:
        table = paper_reference_table(os.environ.get("HDFRA_TRAJECTORY"), seconds, cfg.substep_s)
        sc = safety.config
        check_joint_limits(table, cfg.substep_s, sc["limits.position_min_rad"], sc["limits.position_max_rad"],
                           sc["limits.velocity_max_rad_s"], f"limits.* of {sc.source}")
    except UserError as exc:
        # the reference of the deployed controller comes from the environment
        raise UserError(str(exc).replace("--trajectory", "HDFRA_TRAJECTORY", 1)) from None
    ctrl = make_controller("cc", cfg)
    ctrl.set_reference(table, cfg.substep_s)
    from .commissioning.sdo import commission

    bus_schedule = profile.schedule(cfg.major_period_s, cfg.substeps)
    node = ControllerNode(bus, ctrl, bus_schedule, codec)
    node.attach_supervisor(safety)
    # the boot wait: --boot-timeout, else HDFRA_BOOT_TIMEOUT_S, else bus.boot_timeout_s (0: forever)
    if boot_timeout_s is None:
        boot_timeout_s = _env_seconds("HDFRA_BOOT_TIMEOUT_S", cfg.bus["boot_timeout_s"], 0.0, 86400.0)
    # every device checked and configured over SDO, then NMT START (nothing is started if
    # any device fails, or a node never came: a one-line CommissioningError, exit 2)
    # (the boot wait's status line every boot_status_every_s)
    commission(bus, cfg, profile, schedule=bus_schedule, progress=boot_status,
               boot_timeout_s=math.inf if boot_timeout_s == 0 else boot_timeout_s,
               status_every_s=boot_status_every_s)
    # commissioning has handed the bus back: the loop's frames go through a FrameIO from
    # here on (raw on SocketCAN/unixcan: no GIL, no Python object per frame)
    node.open_io()
    # the heartbeat keeps going while the loop is set up (it stops at the first substep)
    from .heartbeat_bridge import start_heartbeat_bridge

    start_heartbeat_bridge(node)
    return node
