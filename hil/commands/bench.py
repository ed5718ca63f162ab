"""`hdfra-hil bench [--json PATH] [--section plant|hil ...] [--quick]`.

Aggregates the benchmark sections of hil/, each provided by a function imported
lazily: plant: hil.bench.plant.run_plant_bench(), hil: hil.bench.rig.run_hil_bench().
A missing or failing section is reported as {"error": "..."} without failing the
others. JSON: {"plant": {...realtime_factor, solve_ivp_ratio...}, "hil": {...}}.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Any

from hdfra_rt.bench import sections
from hdfra_rt.cli_common import write_json
from hdfra_rt.cli_outputs import check_outputs
from hdfra_rt.cli_types import number

SECTIONS = {
    "plant": ("hil.bench.plant", "run_plant_bench", "format_plant"),
    "hil": ("hil.bench.rig", "run_hil_bench", "format_hil"),
}


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bench", help="benchmarks: plant (fixed-step vs solve_ivp), HIL")
    p.add_argument("--json", metavar="PATH", help="write the nested results as JSON ('-' = stdout)")
    p.add_argument("--section", action="append", choices=list(SECTIONS),
                   help="run only this section (repeatable; default: all)")
    p.add_argument("--quick", action="store_true", help="short runs (smoke test, CI)")
    g = p.add_argument_group("plant section")
    g.add_argument("--duration", type=number(0.0, 3600.0, lo_open=True, unit="s"), default=10.0, metavar="S",
                   help="simulated seconds of the fixed-step run (default 10)")
    g.add_argument("--ivp-duration", type=number(0.0, 60.0, lo_open=True, unit="s"), default=0.5, metavar="S",
                   help="simulated seconds of the solve_ivp reference run (default 0.5; Radau is slow)")
    g.add_argument("--plant", metavar="FILE", help="plant parameter file (default: the packaged one)")
    g.add_argument("--set", dest="set_", metavar="KEY=VALUE", action="append", default=[],
                   help="override one plant parameter (repeatable)")
    p.set_defaults(func=run)


def _section_kwargs(name: str, args: argparse.Namespace) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"quick": args.quick}
    if name == "plant":
        kwargs.update(duration_s=args.duration, ivp_duration_s=args.ivp_duration, params=args.plant_params)
    return kwargs


def run_section(name: str, args: argparse.Namespace) -> dict:
    module_name, func_name, _ = SECTIONS[name]
    return sections.run_section(module_name, func_name, _section_kwargs(name, args),
                                debug=getattr(args, "debug", False))


def _print_section(name: str, res: dict) -> None:
    print(f"[{name}]")
    if sections.print_if_error(res):
        return
    module_name, _, fmt_name = SECTIONS[name]
    try:
        fmt = getattr(importlib.import_module(module_name), fmt_name)
    except Exception:  # noqa: BLE001 - no formatter: print the flat key list
        fmt = None
    if fmt is not None:
        print(fmt(res))
        return
    for key, val in sections.flatten(res):
        print(f"  {key} = {val}")


def run(args: argparse.Namespace) -> int:
    names = args.section or list(SECTIONS)
    args.plant_params = None
    if "plant" in names:
        # a bad --plant/--set is a user error (one line, exit 2), checked before any run
        from hil.commands.model_info import load_params

        args.plant_params = load_params(args)
    check_outputs({"--json": args.json}, inputs={"--plant": getattr(args, "plant", None)})
    results: dict[str, Any] = {}
    for name in dict.fromkeys(names):
        print(f"running {name} bench ...", file=sys.stderr, flush=True)
        results[name] = run_section(name, args)
        if args.json != "-":
            _print_section(name, results[name])
    write_json(args.json, results)
    return 0
