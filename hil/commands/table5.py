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
    on_bus = args.transport != "direct"
    dbc = None
    if on_bus:
        os.makedirs(out_dir, exist_ok=True)
        # the bus profile's effective DBC (node ids, SYNC as configured): the captures' contract
        prof = ctrl.bus.profile()
        dbc = str(prof.write_dbc(os.path.join(out_dir, f"bus_{prof.name}.dbc")))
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
    bar.close()
    reports = _timing_reports(runs, out_dir) if on_bus else []
    plots = plot_results(results, out_dir)
    bars = check_bars(runs)
    doc = {"runs": runs, "paper": paper_json(), "bars": [{"name": n, "pass": ok, "detail": d} for n, ok, d in bars],
           "plots": plots}
    write_json(args.json, doc)
    stream = sys.stderr if args.json == "-" else sys.stdout
    print(format_table(runs), file=stream)
    print(format_bars(bars), file=stream)
    print(f"plots: {', '.join(plots)}", file=stream)
    note = _command_rate_note(ctrl)
    if note:
        print(note, file=stream)
    if on_bus:
        print(f"captures (candump .log, decode with `cantools decode {dbc}`): "
              f"{os.path.join(out_dir, 'capture_*.log')}", file=stream)
        print(f"timing reports: {', '.join(reports)}", file=stream)
    return 0


def _command_rate_note(ctrl) -> str | None:
    """A profile that sends the valve commands less often than every substep holds the
    baselines back (docs/can.md): say so beside the comparison."""
    prof = ctrl.bus.profile()
    sched = prof.schedule(ctrl.major_period_s, ctrl.substeps)
    msg = prof.require("valve.setpoint", joint=1).message
    every = sched.period_substeps(sched.entry(msg))
    if every <= 1:
        return None
    rate = 1.0 / (every * sched.substep_s)
    return (f"note: bus profile {prof.name} sends the valve commands at {rate:g} Hz, every {every} substeps "
            f"(bus load); CC does not notice, the ADRC baseline's torque loops do (docs/can.md): "
            f"compare controllers with --bus-profile cia-shared (1 kHz)")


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
