"""`hdfra-hil fair-baselines [--json PATH] [--write FILE]`: tune ADRC and PID by the
procedure of hil/paper/baselines.py (CC's budget, limits and search; nominal case only) and
print every trial. `--write hil/paper/tuned_baselines.toml` updates the gains `table5` uses.
"""
from __future__ import annotations

import argparse
import math
import sys

from hdfra_rt.cli_common import write_json
from hdfra_rt.config.controller import load_controller_config
from hdfra_rt.errors import UserError

from ..harness import run_case
from ..options import check_duration, safety_overrides, split_overrides
from ..paper.baselines import BUDGET, PROCEDURE, tune
from ..plant.params import load_plant_params
from ..progress import Progress


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("fair-baselines", help="tune ADRC and PID with CC's procedure and budget (nominal case)")
    p.add_argument("--json", metavar="PATH", help="write every trial and the best gains ('-' = stdout)")
    p.add_argument("--write", metavar="FILE", help="write the best gains as a tuned-baselines TOML")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds per trial (default 10)")
    p.add_argument("--controllers", default="adrc,pid", help="comma-separated (default adrc,pid)")
    p.add_argument("--config", metavar="FILE", help="controller configuration TOML (default: packaged)")
    p.add_argument("--set", dest="set_", metavar="KEY=VALUE", action="append", default=[],
                   help="override a controller parameter before tuning (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    duration = check_duration(args.duration)
    if safety_overrides(args.set_):
        raise UserError("--set safety.*: fair-baselines tunes on the direct transport, which has no supervisor")
    base = split_overrides(args.set_)[1]
    load_controller_config(args.config, base)             # input errors before the long run
    plant = load_plant_params()
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    for name in names:
        if name not in ("adrc", "pid"):
            raise UserError(f"--controllers: {name!r} has no tuning procedure (adrc, pid)")

    def one(controller, overrides):
        cfg = load_controller_config(args.config, {**base, **overrides})
        try:
            return run_case(controller, "paper-nominal", plant_params=plant, ctrl_cfg=cfg, duration_s=duration).summary
        except FloatingPointError:
            return None                                   # the plant diverged

    doc = {"procedure": PROCEDURE, "budget_runs": BUDGET, "scenario": "paper-nominal", "results": {}}
    for name in names:
        bar = Progress(f"tune {name}", enabled=not args.no_progress)
        doc["results"][name] = tune(name, one, progress=bar.update)
        bar.close()
    write_json(args.json, doc)
    stream = sys.stderr if args.json == "-" else sys.stdout
    for name, res in doc["results"].items():
        print(f"{name}: {len(res['trials'])} trials, best max-joint RMSE_ss {res['objective_rad']:.3e} rad", file=stream)
        for t in res["trials"]:
            rm = " ".join(f"{x:.2e}" for x in t["rmse_ss_rad"]) if t["rmse_ss_rad"] else "diverged"
            print(f"  {_fmt_over(t['overrides'])}: RMSE_ss {rm}", file=stream)
        print(f"  best: {_fmt_over(res['best'])}", file=stream)
    if args.write:
        _write_toml(args.write, doc)
        print(f"wrote {args.write}", file=stream)
    return 0


def _fmt_over(over: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" for k, v in over.items())


def _write_toml(path: str, doc: dict) -> None:
    lines = ["# Fair baselines: ADRC and PID gains from `hdfra-hil fair-baselines --write` (hil/paper/baselines.py):",
             f"# {doc['procedure']}. Read by `hdfra-hil table5` beside the paper-gain baselines.", "",
             "[procedure]", f'description = "{doc["procedure"]}"', f'scenario = "{doc["scenario"]}"']
    for name, res in doc["results"].items():
        lines.append(f"{name}_trials = {len(res['trials'])}")
        lines.append(f"{name}_objective_rad = {res['objective_rad']:.6e}" if math.isfinite(res["objective_rad"])
                     else f"{name}_objective_rad = inf")
    for name, res in doc["results"].items():
        lines += ["", f"[{name}]"]
        for key, value in res["best"].items():
            lines.append(f"{key.split('.', 1)[1]} = {float(value)!r}")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
