"""`hdfra-rt scan --bus SPEC [--timeout S] [--config FILE] [--bus-profile NAME] [--json PATH]`:
the CANopen nodes present on a bus, who they are, and (with --config) which configured device
each one is (hdfra_rt.commissioning.scan). Reads only: nothing is written or started."""
from __future__ import annotations

import argparse

from ..cli_common import write_json
from ..errors import UserError


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "scan", help="list the CANopen nodes on a bus: id, NMT state, device type, identity, profile",
        description="Probe node ids 1..127 (an SDO read of 0x1000, as canopen's NodeScanner does), "
                    "collect every node that answers or sends a heartbeat, TPDO or EMCY within "
                    "--timeout, then read each one's device type (0x1000), identity (0x1018: vendor, "
                    "product, revision, serial) and name (0x1008) by SDO. With --config, every node is "
                    "matched against the configured device at its id. Writes nothing, starts nothing.")
    p.add_argument("--bus", required=True, metavar="SPEC",
                   help="python-can bus: INTERFACE:CHANNEL[,key=value...], e.g. socketcan:can0")
    p.add_argument("--timeout", type=float, default=1.0, metavar="S",
                   help="listen this long for answers and heartbeats (default 1 s; heartbeats of "
                        "slower producers need a longer window)")
    p.add_argument("--config", metavar="FILE", help="controller configuration: match nodes against its [bus]")
    p.add_argument("--bus-profile", metavar="NAME", help="bus profile (default: the configuration's bus.profile)")
    p.add_argument("--sdo-timeout", type=float, default=None, metavar="S",
                   help="SDO answer timeout per object (default: bus.sdo_timeout_s, else 0.5 s)")
    p.add_argument("--json", metavar="PATH", help="write the scan as JSON ('-' = stdout)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..can.bus import open_bus
    from ..commissioning.scan import scan

    if not 0 < args.timeout <= 3600:
        raise UserError(f"--timeout {args.timeout:g}: expected 0 < S <= 3600")
    if args.sdo_timeout is not None and not 0.001 <= args.sdo_timeout <= 60:
        raise UserError(f"--sdo-timeout {args.sdo_timeout:g}: expected 0.001..60 s")
    settings = profile = None
    sdo_timeout = args.sdo_timeout
    if args.config:
        from ..config.bus import BusSettings
        from ..config.controller import load_controller_config

        settings = BusSettings.of(load_controller_config(args.config))
        profile = settings.profile(args.bus_profile)
        sdo_timeout = sdo_timeout or settings["sdo_timeout_s"]
    elif args.bus_profile:
        raise UserError("--bus-profile needs --config (the node ids and identities to match against)")
    bus = open_bus(args.bus)
    try:
        report = scan(bus, args.timeout, sdo_timeout_s=sdo_timeout or 0.5, settings=settings, profile=profile)
    finally:
        bus.shutdown()
    if args.json != "-":
        print(report.table())
    write_json(args.json, report.as_dict())
    return 0
