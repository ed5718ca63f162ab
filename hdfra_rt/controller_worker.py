"""The deployed controller as a worker of the real-time loop (`hdfra-rt run`).

`make_controller_worker(bus, config, schedule)` validates the controller configuration,
builds the composite controller with its reference, the compiled codec of the configured
bus profile ([bus] table), the safety supervisor and the CAN node, commissions the
devices over SDO (boot wait, identity checks, heartbeats, PDO mappings and transmission
types, valve modes: hdfra_rt.commissioning), starts them (NMT START) and returns the node; the loop then calls its `io_and_step` every substep (SYNC, this SYNC's
process data, controller, safety chain, setpoints) and `safe_stop` at the end.

The reference is the paper's trajectory by default ([reference] of the controller file is
not part of Table 4; `HDFRA_TRAJECTORY` may hold three expressions of t separated by ';'),
tabulated for `HDFRA_REFERENCE_S` seconds (default one hour) and held at its last
point after that (status CTRL_NO_REFERENCE).
"""
from __future__ import annotations

import os

from .errors import DeviceError, UserError


def make_controller_worker(bus, config, schedule):
    from .can.bus import CanBus
    from .can.codec import ControllerCodec
    from .config.controller import load_controller_config
    from .core.controllers import make_controller
    from .node import ControllerNode
    from .reference import paper_reference_table
    from .safety.supervisor import Supervisor

    cfg = load_controller_config(config)
    if abs(schedule.major_period_ns * 1e-9 - cfg.major_period_s) > 1e-12 or schedule.substeps != cfg.substeps:
        raise UserError(f"{config}: schedule.major_period_s/substeps ({cfg.major_period_s:g} s x {cfg.substeps}) "
                        f"differ from the loop's (--major-period-ms/--substeps)")
    if not isinstance(bus, CanBus):
        raise DeviceError("the controller worker needs an hdfra_rt.can.bus.CanBus")
    seconds = float(os.environ.get("HDFRA_REFERENCE_S", "3600"))
    table = paper_reference_table(os.environ.get("HDFRA_TRAJECTORY"), seconds, cfg.substep_s)
    ctrl = make_controller("cc", cfg)
    ctrl.set_reference(table, cfg.substep_s)
    from .commissioning.sdo import commission

    profile = cfg.bus.profile()
    codec = ControllerCodec(profile, bus=cfg.bus)
    bus_schedule = profile.schedule(cfg.major_period_s, cfg.substeps)
    node = ControllerNode(bus, ctrl, bus_schedule, codec)
    node.attach_supervisor(Supervisor(codec=codec, major_period_s=cfg.major_period_s, substeps=cfg.substeps,
                                      current_limit_a=cfg["limits.valve_current_max_a"]))
    # every device checked and configured over SDO, then NMT START (nothing is started if
    # any device fails: a one-line CommissioningError, exit 2)
    commission(bus, cfg, profile, schedule=bus_schedule)
    node.send_heartbeat()
    return node
