"""`hdfra-hil tune SPEC.toml --out DIR [--workers N] [--scheduler ADDRESS]`: gain tuning on
training cases drawn from a sweep spec, reported on held-out cases (hil.campaigns.tune;
docs/campaigns.md). Writes DIR/tuned_controller.toml for `hdfra-hil run --config`.
"""
from __future__ import annotations

import argparse

from hil.campaigns.cluster import add_cluster_arguments, require


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("tune", help="tune controller gains over a sweep's cases (Optuna), "
                                           "report on held-out cases, write a controller TOML")
    p.add_argument("spec", metavar="SPEC.toml", help="tune spec (docs/campaigns.md; example: examples/tune_cc.toml)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_cluster_arguments(p)
    p.add_argument("--json", metavar="PATH", help="also write the report here ('-' = stdout)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hdfra_rt.cli_common import write_json

    require(args, "distributed", "pandas", "pyarrow", "optuna")
    from hil.campaigns.spec import load_tune_spec
    from hil.campaigns.tune import format_report, run_tune

    report = run_tune(load_tune_spec(args.spec), args.out, workers=args.workers, scheduler=args.scheduler,
                      progress=not args.no_progress and args.json != "-")
    write_json(args.json, report)
    if args.json != "-":
        print(format_report(report))
    return 0
