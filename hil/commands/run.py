"""`hdfra-hil run`: one closed-loop case, with the result contract as JSON.

    hdfra-hil run --transport direct --controller cc --scenario paper-nominal --json -
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from hdfra_rt.cli_common import write_json
from hdfra_rt.cli_outputs import check_outputs

from ..harness import run_case
from ..options import add_common, add_duration, check_capture, check_duration, load_configs, load_safety
from ..progress import Progress
from ..scenarios import SCENARIOS


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("run", help="run one controller on one scenario (direct, virtual or socketcan)")
    p.add_argument("--controller", choices=("cc", "adrc", "pid"), default="cc")
    p.add_argument("--scenario", choices=SCENARIOS, default="paper-nominal")
    add_duration(p)
    p.add_argument("--trajectory", metavar="EXPR|FILE",
                   help="three expressions of t separated by ';' (e.g. 'cos(2*t);0.8*sin(1.5*t);0') "
                        "or a CSV of t and three angles (rad)")
    p.add_argument("--json", metavar="PATH", help="write the result object ('-' = stdout)")
    p.add_argument("--timing-log", metavar="PATH",
                   help="keep the controller loop's timing log here (.htl; bus transports): hdfra-rt timing-report reads it")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="inject a fault, e.g. drop:0.05 or encoder-timeout:J2@2.0s; repeatable (direct: drop, as loss "
                        "of device TPDOs, and the device-level kinds; the bus transports: every kind)")
    add_common(p)
    p.set_defaults(func=run)


def input_files(args: argparse.Namespace) -> dict:
    """The files a HIL command reads (no output may overwrite one)."""
    traj = getattr(args, "trajectory", None)
    return {"--config": args.config, "--plant": args.plant, "--safety": args.safety,
            "--trajectory": traj if traj and traj.lower().endswith(".csv") else None}


def run(args: argparse.Namespace) -> int:
    plant, ctrl = load_configs(args)
    safety = load_safety(args)
    duration = check_duration(args.duration)
    check_capture(args.capture)
    check_outputs({"--json": args.json, "--capture": args.capture, "--timing-log": args.timing_log},
                  {"--out": args.out}, inputs=input_files(args))
    bar = Progress(f"{args.controller}/{args.scenario}", enabled=not args.no_progress and args.json != "-")
    result = run_case(args.controller, args.scenario, transport=args.transport, mode=args.mode,
                      plant_params=plant, ctrl_cfg=ctrl, trajectory=args.trajectory, duration_s=duration,
                      seed=args.seed, channel=args.channel, capture=args.capture,
                      rt_priority=args.rt_priority, faults=args.fault or None, progress=bar.update,
                      timing_log=args.timing_log, safety_cfg=safety)
    bar.close()
    summary = result.summary
    if args.json != "-":
        write_json(args.json, summary)      # the result first: nothing after it can lose it
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        # real time: each sample's SYNC offset from the grid too (a direct run replays them:
        # --fault sync-jitter:THIS.npz)
        timing = {} if result.sync_offsets is None else {"sync_k": result.sync_offsets[0],
                                                         "sync_offset_s": result.sync_offsets[1]}
        np.savez_compressed(os.path.join(args.out, f"{args.controller}_{args.scenario}.npz"), t=result.t,
                            gamma=result.gamma, gamma_d=result.gamma_d, current=result.current,
                            diag=result.diag, x3_true=result.x3_true, modal=result.modal, **timing)
        from ..paper.report import plot_results

        summary["plots"] = plot_results({(args.scenario, args.controller): result}, args.out)
    write_json(args.json, summary)
    if args.json != "-":
        m = summary["metrics"]
        print(f"{args.controller} on {args.scenario} over {args.transport} ({summary['duration_s']:g} s):")
        for key in ("rmse_ss_rad", "mae_ss_rad", "max_abs_error_ss_rad", "iater_ss", "iaocd_ss", "rmse_rad"):
            print(f"  {key:<22}" + "  ".join(f"{x:.3e}" for x in m[key]))
        if summary.get("observer"):
            print("  observer error ratio  " + "  ".join(f"{x:.3f}" for x in summary["observer"]["disturbance_error_ratio"]))
        first = (summary.get("safety") or {}).get("first")
        if first:
            print(f"  safety: tripped at t = {first['t_s']:.3f} s: {first['cause']} ({first.get('text')})")
        warnings = (summary.get("safety") or {}).get("warnings")
        if warnings:
            print("  safety warnings (below their trip thresholds): "
                  + ", ".join(f"{k} {v}" for k, v in sorted(warnings.items())))
        if args.timing_log:
            print(f"  timing log: {args.timing_log}")
    return 0
