"""`hdfra-hil tune SPEC.toml --out DIR [--workers N] [--scheduler ADDRESS]`: gain tuning on
training cases drawn from a sweep spec, reported on held-out cases (hil.campaigns.tune;
docs/campaigns.md). Writes DIR/tuned_controller.toml for `hdfra-hil run --config`.
"""
from __future__ import annotations

import argparse


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("tune", help="tune controller gains over a sweep's cases (Optuna), "
                                           "report on held-out cases, write a controller TOML")
    p.add_argument("spec", metavar="SPEC.toml", help="tune spec (docs/campaigns.md; example: examples/tune_cc.toml)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local Dask cluster (default: one per core; 0: in-process)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask.distributed scheduler, e.g. tcp://HOST:8786")
    p.add_argument("--json", metavar="PATH", help="also write the report here ('-' = stdout)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hdfra_rt.cli_common import write_json
    from hdfra_rt.errors import UserError

    try:
        from hil.campaigns.spec import load_tune_spec
        from hil.campaigns.tune import format_report, run_tune
    except ImportError as exc:
        raise UserError(f"hdfra-hil tune needs the campaigns extra ({exc}): pip install 'hdfra[campaigns]'") from None
    if args.workers is not None and args.workers < 0:
        raise UserError(f"--workers {args.workers}: must be >= 0")
    spec = load_tune_spec(args.spec)
    report = run_tune(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                      progress=not args.no_progress and args.json != "-")
    write_json(args.json, report)
    if args.json != "-":
        print(format_report(report))
    return 0
