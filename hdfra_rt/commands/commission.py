"""`hdfra-rt commission --bus SPEC --config FILE [--bus-profile NAME] [--dry-run] [--json PATH]`:
check and configure every device of the bus over SDO, then start them (NMT START), as the
controller does before its loop (hdfra_rt.commissioning.sdo.commission; docs/deploy.md
"Commissioning real devices"). Prints every read, check and write as it happens."""
from __future__ import annotations

import argparse
import sys

from ..cli_common import write_json
from ..cli_types import number
from ..errors import UserError


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "commission", help="check and configure the bus's devices over SDO, then NMT START them",
        description="Wait for every configured node (boot-up, heartbeat or an SDO answer; "
                    "bus.boot_timeout_s), read and check device type, identity and the profile's "
                    "checks of every node, then write heartbeats, SYNC counter, PDO mappings and "
                    "transmission types and the valves' modes, and send NMT START to every "
                    "configured node. Any failure is one line 'error: ...' (exit 2) and nothing is "
                    "started. --dry-run reads and checks only and prints the writes it would make.")
    p.add_argument("--bus", required=True, metavar="SPEC",
                   help="python-can bus: INTERFACE:CHANNEL[,key=value...], e.g. socketcan:can0")
    p.add_argument("--config", required=True, metavar="FILE", help="controller configuration ([bus], [schedule])")
    p.add_argument("--bus-profile", metavar="NAME", help="bus profile (default: the configuration's bus.profile)")
    p.add_argument("--dry-run", action="store_true", help="read and check only: write nothing, start nothing")
    p.add_argument("--boot-timeout", type=number(0.0, 86400.0, unit="s"), default=None, metavar="S",
                   help="wait this long for the nodes (default: bus.boot_timeout_s; 0 = forever)")
    p.add_argument("--json", metavar="PATH", help="write the report as JSON ('-' = stdout), also on failure")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ..can.bus import open_bus
    from ..commissioning.sdo import CommissioningError, commission
    from ..config.bus import BusSettings
    from ..config.controller import load_controller_config

    cfg = load_controller_config(args.config)
    settings = BusSettings.of(cfg)
    if args.boot_timeout is not None:
        if not 0 <= args.boot_timeout <= 86400:
            raise UserError(f"--boot-timeout {args.boot_timeout:g}: expected 0..86400 s (0 = forever)")
        settings = replace(settings, values={**settings.values, "bus.boot_timeout_s": args.boot_timeout})
    profile = settings.profile(args.bus_profile)
    values = cfg.values
    schedule = profile.schedule(values["schedule.major_period_s"], values["schedule.substeps"])
    out = sys.stdout if args.json != "-" else sys.stderr
    bus = open_bus(args.bus)
    try:
        report = commission(bus, settings, profile, schedule=schedule, dry_run=args.dry_run,
                            on_result=lambda r: print(r.line(), file=out, flush=True))
    except CommissioningError as exc:
        if exc.report is not None:
            write_json(args.json, exc.report.as_dict())
        raise
    finally:
        bus.shutdown()
    print(report.summary(), file=out)
    write_json(args.json, report.as_dict())
    return 0
