"""`hdfra-hil model-info [--json PATH] [--plant FILE] [--set KEY=VALUE ...]`.

Prints the plant's time scales: bending modes with the joints locked (with and without
the payload, against the Euler-Bernoulli values), the hydraulic natural frequency of
each actuator at home and at a second pose, the linearised plant's modes, the
time-scale separation the paper's singular perturbation relies on, the joint torque
capacity against the paper trajectory's demand, and the integrator step. JSON keys:
modes_hz, hydraulic_hz, integrator_step_s, rigid_hz, flexible_hz, timescale_note, ...
(hil.plant.info.model_info).
"""
from __future__ import annotations

import argparse

from hdfra_rt.cli_common import write_json


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("model-info", help="plant frequencies, time scales, torque capacity, integrator step")
    add_plant_options(p)
    p.add_argument("--json", metavar="PATH", help="write the figures as JSON ('-' = stdout)")
    p.set_defaults(func=run)


def add_plant_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", metavar="FILE", help="plant parameter file (default: hil/plant/default_plant.toml)")
    p.add_argument("--set", dest="set_", metavar="KEY=VALUE", action="append", default=[],
                   help="override one plant parameter, e.g. plant.payload_mass=0 or integrator.step_s=1e-4 (repeatable)")


def load_params(args: argparse.Namespace, allow_paper: bool = False):
    """PlantParams from --plant/--set; every problem is a one-line ConfigError. The paper's
    plant (eq. 15, no valves or chambers) only where the command can use it."""
    from hdfra_rt.config.schema import parse_set_option
    from hdfra_rt.errors import UserError
    from hil.plant.params import load_plant_params

    overrides = dict(parse_set_option(s) for s in args.set_)
    params = load_plant_params(args.plant, overrides or None)
    if getattr(params, "kind", "physical") == "paper" and not allow_paper:
        raise UserError("--plant paper: this command needs the physical plant's valves and chambers; the paper's "
                        "model runs with `run` / `table5` over --transport direct and with `model-info`")
    return params


def run(args: argparse.Namespace) -> int:
    from hdfra_rt.cli_outputs import check_outputs

    params = load_params(args, allow_paper=True)
    check_outputs({"--json": args.json}, inputs={"--plant": args.plant})
    from hil.plant.info import format_paper_text, format_text, model_info, paper_model_info

    if getattr(params, "kind", "physical") == "paper":
        info = paper_model_info(params)
        if args.json != "-":
            print(format_paper_text(info))
        write_json(args.json, info)
        return 0
    info = model_info(params)
    if args.json != "-":
        print(format_text(info))
    write_json(args.json, info)
    return 0
