"""`hdfra-hil table5`: the paper's comparison (3 controllers x 2 conditions).

Prints our metrics beside the paper's Table 5, checks the issue's bars (printed, never
hidden), writes plots like Figures 5-9 and the JSON {"runs": [...], "paper": {...}}.
"""
from __future__ import annotations

import argparse
import os
import sys

from hdfra_rt.cli_common import write_json

from ..harness import run_case
from ..options import add_common, check_duration, load_configs
from ..progress import Progress
from ..report import check_bars, format_bars, format_table, paper_json, plot_results

CASES = [(s, c) for s in ("paper-nominal", "paper-disturbed") for c in ("cc", "adrc", "pid")]


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("table5", help="the paper's Table 5: CC vs ADRC vs PID, nominal and disturbed")
    p.add_argument("--json", metavar="PATH", help="write {'runs': [...], 'paper': {...}} ('-' = stdout)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default 10)")
    add_common(p)
    p.set_defaults(func=run, out=None)


def run(args: argparse.Namespace) -> int:
    plant, ctrl = load_configs(args)
    duration = check_duration(args.duration)
    out_dir = args.out or os.path.join("out", "table5")
    runs, results = [], {}
    bar = Progress("table5", total=len(CASES), enabled=not args.no_progress)
    for i, (scen, ctl) in enumerate(CASES):
        capture = None
        if args.capture:
            root, ext = os.path.splitext(args.capture)
            capture = f"{root}_{ctl}_{scen}{ext or '.log'}"
        result = run_case(ctl, scen, transport=args.transport, mode=args.mode, plant_params=plant,
                          ctrl_cfg=ctrl, duration_s=duration, seed=args.seed, channel=args.channel,
                          capture=capture, rt_priority=args.rt_priority,
                          progress=lambda f, i=i, s=scen, c=ctl: bar.update(i + f, f"{c} {s}"))
        runs.append(result.summary)
        results[(scen, ctl)] = result
    bar.close()
    plots = plot_results(results, out_dir)
    bars = check_bars(runs)
    doc = {"runs": runs, "paper": paper_json(), "bars": [{"name": n, "pass": ok, "detail": d} for n, ok, d in bars],
           "plots": plots}
    write_json(args.json, doc)
    stream = sys.stderr if args.json == "-" else sys.stdout
    print(format_table(runs), file=stream)
    print(format_bars(bars), file=stream)
    print(f"plots: {', '.join(plots)}", file=stream)
    return 0
