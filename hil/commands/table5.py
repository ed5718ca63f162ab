"""`hdfra-hil table5`: the paper's comparison (3 controllers x 2 conditions).

Prints our metrics beside the paper's Table 5, checks the issue's bars (printed, never
hidden), writes plots like Figures 5-9 and the JSON {"runs": [...], "paper": {...}}.
Each case's result is saved as soon as it finishes (``case_<ctrl>_<scenario>.json`` and
its scenario's plots in the output folder, and the --json file with the runs so far,
``"complete": false``): a run stopped half-way keeps every finished case.
"""
from __future__ import annotations

import argparse
import os
import sys

from hdfra_rt.cli_common import write_json
from hdfra_rt.cli_outputs import check_outputs
from hdfra_rt.errors import UserError

from ..harness import run_case
from ..options import add_common, add_duration, check_capture, check_duration, load_configs
from ..progress import Progress
from ..report import check_bars, format_bars, format_table, paper_json, plot_results

CASES = [(s, c) for s in ("paper-nominal", "paper-disturbed") for c in ("cc", "adrc", "pid")]


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("table5", help="the paper's Table 5: CC vs ADRC vs PID, nominal and disturbed")
    p.add_argument("--json", metavar="PATH", help="write {'runs': [...], 'paper': {...}} ('-' = stdout)")
    add_duration(p)
    add_common(p)
    p.set_defaults(func=run, out=None)


def run(args: argparse.Namespace) -> int:
    plant, ctrl = load_configs(args)
    duration = check_duration(args.duration)
    out_dir = args.out or os.path.join("out", "table5")
    check_capture(args.capture)
    if args.capture and args.transport == "direct":
        raise UserError("--capture needs a bus transport (virtual or socketcan)")
    check_outputs({"--json": args.json, "--capture": args.capture}, {"--out": out_dir},
                  inputs={"--config": args.config, "--plant": args.plant})
    runs, results, plots_by_scenario = [], {}, {}
    bar = Progress("table5", total=len(CASES), enabled=not args.no_progress)
    on_bus = args.transport != "direct"
    if on_bus:
        os.makedirs(out_dir, exist_ok=True)
    for i, (scen, ctl) in enumerate(CASES):
        capture = timing_log = None
        if on_bus:
            # every frame of every case in candump format, and the loop's timing log
            root, ext = os.path.splitext(args.capture or os.path.join(out_dir, "capture.log"))
            capture = f"{root}_{ctl}_{scen}{ext or '.log'}"
            timing_log = os.path.join(out_dir, f"timing_{ctl}_{scen}.htl")
        result = run_case(ctl, scen, transport=args.transport, mode=args.mode, plant_params=plant,
                          ctrl_cfg=ctrl, duration_s=duration, seed=args.seed, channel=args.channel,
                          capture=capture, rt_priority=args.rt_priority, timing_log=timing_log,
                          progress=lambda f, i=i, s=scen, c=ctl: bar.update(i + f, f"{c} {s}"))
        if capture:
            result.summary["capture"] = capture
        runs.append(result.summary)
        results[(scen, ctl)] = result
        plots_by_scenario[scen] = _save_case(scen, ctl, result, results, runs, out_dir, args.json)
    bar.close()
    reports = _timing_reports(runs, out_dir) if on_bus else []
    plots = [p for paths in plots_by_scenario.values() for p in paths]
    bars = check_bars(runs)
    doc = {"runs": runs, "paper": paper_json(), "bars": [{"name": n, "pass": ok, "detail": d} for n, ok, d in bars],
           "plots": plots, "complete": True}
    write_json(args.json, doc)
    stream = sys.stderr if args.json == "-" else sys.stdout
    print(format_table(runs), file=stream)
    print(format_bars(bars), file=stream)
    print(f"plots: {', '.join(plots)}", file=stream)
    if on_bus:
        print(f"captures (candump .log, decode with `cantools decode can_dbc/hdfra.dbc`): "
              f"{os.path.join(out_dir, 'capture_*.log')}", file=stream)
        print(f"timing reports: {', '.join(reports)}", file=stream)
    return 0


def _save_case(scen: str, ctl: str, result, results: dict, runs: list[dict], out_dir: str,
               json_path: str | None) -> list[str]:
    """Keep a finished case: its JSON, its scenario's plots with every case finished so
    far, and the --json file with the runs so far. Returns the scenario's plots."""
    write_json(os.path.join(out_dir, f"case_{ctl}_{scen}.json"), result.summary, "--out")
    plots = plot_results({k: r for k, r in results.items() if k[0] == scen}, out_dir)
    if json_path and json_path != "-":
        write_json(json_path, {"runs": runs, "paper": paper_json(), "complete": False})
    return plots


def _timing_reports(runs: list[dict], out_dir: str) -> list[str]:
    """A timing report (text) next to each run's timing log."""
    from hdfra_rt.rt.report import format_text, load_and_analyze

    written = []
    for r in runs:
        log = r.get("timing", {}).get("log")
        if not log or not os.path.exists(log):
            continue
        header, _rec, analysis = load_and_analyze(log)
        path = os.path.splitext(log)[0] + ".txt"
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(format_text(header, analysis, log) + "\n")
        written.append(path)
    return written
