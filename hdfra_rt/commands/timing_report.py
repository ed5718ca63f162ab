"""`hdfra-rt timing-report LOG [--json PATH] [--plot PNG]`: the cyclictest view of a
timing log (docs/timing_log.md) and more."""
from __future__ import annotations

import argparse
import os
import sys

from ..cli_common import write_json
from ..errors import UserError


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "timing-report",
        help="wake latency / compute / jitter percentiles, overruns and histogram of a timing log",
        description="Read a timing log written by `hdfra-rt run --timing-log` (or the loop bench) "
                    "and print wake latency, timer latency, bus-drain, compute and cycle times and "
                    "period jitter as min/avg/p50/p99/p99.9/max, the overruns and where they "
                    "happened, and a latency histogram.")
    p.add_argument("log", metavar="LOG", help="timing log file (.htl)")
    p.add_argument("--json", metavar="PATH", help="write the figures as JSON ('-' = stdout)")
    p.add_argument("--plot", metavar="PNG", help="write a histogram + time-series PNG")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..cli_outputs import check_outputs
    from ..rt.report import format_text, load_and_analyze, plot
    from ..rt.timing_log import TimingLogError

    if os.path.isdir(args.log):
        raise UserError(f"{args.log}: is a folder, expected a timing log file (.htl)")
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError as exc:
            raise UserError(f"--plot needs matplotlib ({exc})") from None
    check_outputs({"--json": args.json, "--plot": args.plot}, inputs={"LOG": args.log})
    try:
        header, rec, analysis = load_and_analyze(args.log)
    except FileNotFoundError:
        raise UserError(f"{args.log}: no such file") from None
    except TimingLogError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"{args.log}: cannot read ({exc.strerror or exc})") from None
    if args.json != "-":
        print(format_text(header, analysis, args.log))
    corrupt = analysis["corrupt_records"]["count"]
    if corrupt:
        print(f"warning: {args.log}: {corrupt} corrupt record(s) (checksum mismatch) left out of every figure",
              file=sys.stderr)
    out = {"log": args.log, "header": {k: v for k, v in header.items() if k != "footer"},
           "footer": header.get("footer"), **analysis}
    write_json(args.json, out)
    if args.plot:
        try:
            plot(header, rec, analysis, args.plot)
        except ImportError as exc:
            raise UserError(f"--plot needs matplotlib ({exc})") from None
        print(f"plot: {args.plot}")
    return 0
