"""`hdfra-hil sweep SPEC.toml --out DIR [--workers N] [--scheduler ADDRESS]`: a Monte Carlo
campaign (hil.campaigns; docs/campaigns.md).

    hdfra-hil sweep examples/robustness.toml --out out/sweep --workers 2
"""
from __future__ import annotations

import argparse

from hil.campaigns.cluster import add_cluster_arguments, require


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="Monte Carlo sweep of closed-loop cases on a Dask cluster "
                                            "(Parquet table, summary, plots; resumable)")
    p.add_argument("spec", metavar="SPEC.toml", help="sweep spec (docs/campaigns.md; example: examples/robustness.toml)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder; an existing folder of the same spec is resumed (finished cases skipped)")
    add_cluster_arguments(p)
    p.add_argument("--json", metavar="PATH", help="also write the summary here ('-' = stdout)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hdfra_rt.cli_common import write_json

    require(args, "distributed", "pandas", "pyarrow")
    from hil.campaigns.report import format_summary
    from hil.campaigns.spec import load_sweep_spec
    from hil.campaigns.sweep import run_sweep

    spec = load_sweep_spec(args.spec)
    summary = run_sweep(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                        progress=not args.no_progress and args.json != "-", plots=not args.no_plots)
    write_json(args.json, summary)
    if args.json != "-":
        print(format_summary(summary))
        print(f"  table: {args.out}/results.parquet (pandas.read_parquet), summary: {args.out}/summary.json")
    return 0
