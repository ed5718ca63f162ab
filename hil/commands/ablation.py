"""`hdfra-hil ablation [--json PATH]`: what each element of the shipped CC buys.

The shipped CC on the physical plant, with each paper element and each of our additions
switched off, or replaced by the paper's form, one at a time (docs/control.md says, element
by element, what is the paper's and what is ours). Per row: RMSE_ss and IATER_ss per joint
(t >= 1 s) and the ratio of RMSE_ss to the shipped CC's (the reference row), worst joint.
JSON: {"reference": "shipped", "scenarios": [...], "rows": [{"name", "element", "change",
"overrides", "scenario", "rmse_ss_rad", "iater_ss", "rmse_ss_ratio", "diverged"}]}.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field

from hdfra_rt.cli_common import write_json
from hdfra_rt.config.controller import load_controller_config

from ..harness import run_case
from ..options import add_common, check_duration, load_configs, load_safety, split_overrides
from ..progress import Progress


@dataclass(frozen=True)
class Row:
    name: str
    element: str          # which element of the scheme
    change: str           # what this row does to it
    overrides: dict = field(default_factory=dict)


ROWS = (
    Row("shipped", "-", "the shipped CC (reference row)"),
    Row("k_lin_off", "linear reaching term k_lin s (ours)", "off: k_lin = 0, eq. 47 as printed",
        {"srs.k_linear_1_s2": 0.0}),
    Row("measured_torque_off", "measured-torque deficit in the observer (ours)",
        "off: the torque reference drives the prediction on every joint", {"beso.measured_torque_weight": [0.0] * 3}),
    Row("dual_bandwidth_off", "dual bandwidth of the BESO (paper, joint 1 only here)",
        "off: fixed bandwidth on every joint", {"beso.gamma_max": [0.0] * 3}),
    Row("dual_bandwidth_all", "dual bandwidth of the BESO (paper, joint 1 only here)",
        "paper's form: adaptive on every joint (gamma_max 0.6)", {"beso.gamma_max": [0.6] * 3}),
    Row("reaching_law_off", "adaptive reaching law of eq. 41 (paper)",
        "off: k1 = k2 = k3 = 0, the linear term alone", {"srs.k1": 0.0, "srs.k2": 0.0, "srs.k3": 0.0}),
    Row("sfs_off", "SFS law (paper eq. 57; ours: a modal damping law, on)", "off: no SFS torque",
        {"sfs.enabled": False}),
    Row("sfs_paper_mode1", "SFS law (paper eq. 57; ours: a modal damping law, on)",
        "paper's form: eqs. 56-57 on the first mode", {"sfs.enabled": True, "sfs.form": "paper",
                                                        "sfs.mode_gain": [1.0, 0.0]}),
    Row("sfs_paper_both", "SFS law (paper eq. 57; ours: a modal damping law, on)",
        "paper's form: eqs. 56-57 on both modes", {"sfs.enabled": True, "sfs.form": "paper",
                                                    "sfs.mode_gain": [1.0, 1.0]}),
    Row("smo_feedforward_off", "SMO feed-forward of d1 (paper, eq. 64)", "off: d1 not fed to the ISMC",
        {"fhs.disturbance_feedforward": False}),
    Row("ismc_on_smo_state", "ISMC on the measured torque (ours)", "the SMO's torque estimate instead",
        {"fhs.use_observer_state": True}),
    Row("ismc_torque_predicted", "ISMC on the torque sample as it is (1 ms old every other substep)",
        "predicted over its age by the SMO's model (fhs.predict_sample_age)", {"fhs.predict_sample_age": True}),
    Row("sample_time_comp_off", "encoder samples moved back to the grid by their SYNC's lateness (ours)",
        "off: a late SYNC's sample taken for the grid time's (no effect on ideal timing: try --fault sync-jitter)",
        {"beso.sample_time_compensation": False}),
    Row("td_paper", "TD with the analytic v', v'' (ours)", "paper's form: eq. 35 on the reference position alone",
        {"td.form": "paper"}),
    Row("ismc_integral_off", "ISMC integral (paper, eq. 62)", "off: s1 = e1", {"fhs.integral": False}),
)


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("ablation", help="the shipped CC with each element switched off or in the paper's form")
    p.add_argument("--json", metavar="PATH", help="write the rows ('-' = stdout)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default 10)")
    p.add_argument("--scenario", action="append", choices=("paper-nominal", "paper-disturbed"), default=None,
                   help="scenario (repeatable; default paper-nominal)")
    p.add_argument("--rows", default=None, metavar="NAMES", help="comma-separated subset of rows (default all)")
    p.add_argument("--fault", action="append", default=None, metavar="SPEC",
                   help="inject into every row, e.g. sync-jitter:10us or a real-time run's offsets "
                        "(sync-jitter:RUN.npz): what each element buys under that timing; repeatable")
    add_common(p)
    p.set_defaults(func=run)


def select_rows(names: str | None) -> list[Row]:
    if not names:
        return list(ROWS)
    known = {r.name: r for r in ROWS}
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    bad = [n for n in wanted if n not in known]
    if bad:
        from hdfra_rt.errors import UserError

        raise UserError(f"--rows: unknown row {bad[0]!r}; choose from {', '.join(known)}")
    return [known["shipped"]] + [known[n] for n in wanted if n != "shipped"]


def run(args: argparse.Namespace) -> int:
    plant, _ctrl = load_configs(args)
    safety = load_safety(args)
    base = split_overrides(args.set_)[1]
    duration = check_duration(args.duration)
    scenarios = args.scenario or ["paper-nominal"]
    rows = select_rows(args.rows)
    cfgs = [load_controller_config(args.config, {**base, **r.overrides}) for r in rows]   # errors first
    bar = Progress("ablation", total=len(rows) * len(scenarios), enabled=not args.no_progress)
    out, ref = [], {}
    for si, scen in enumerate(scenarios):
        for ri, (row, cfg) in enumerate(zip(rows, cfgs)):
            i = si * len(rows) + ri
            try:
                res = run_case("cc", scen, transport=args.transport, mode=args.mode, plant_params=plant,
                               ctrl_cfg=cfg, duration_s=duration, seed=args.seed, channel=args.channel,
                               faults=args.fault, safety_cfg=safety, progress=lambda f, i=i, n=row.name: bar.update(i + f, f"{n} {scen}"))
                m = res.summary["metrics"]
                item = {"rmse_ss_rad": m["rmse_ss_rad"], "iater_ss": m["iater_ss"], "diverged": False}
            except FloatingPointError:
                item = {"rmse_ss_rad": None, "iater_ss": None, "diverged": True}
            if row.name == "shipped":
                ref[scen] = item
            if item["rmse_ss_rad"] and ref.get(scen, {}).get("rmse_ss_rad"):
                item["rmse_ss_ratio"] = max(a / b for a, b in zip(item["rmse_ss_rad"], ref[scen]["rmse_ss_rad"]))
            else:
                item["rmse_ss_ratio"] = None
            out.append({"name": row.name, "element": row.element, "change": row.change, "overrides": row.overrides,
                        "scenario": scen, **item})
    bar.close()
    doc = {"reference": "shipped", "scenarios": scenarios, "transport": args.transport,
           "duration_s": duration or 10.0, "faults": args.fault or [], "rows": out}
    write_json(args.json, doc)
    print(format_rows(out), file=sys.stderr if args.json == "-" else sys.stdout)
    return 0


def format_rows(rows: list[dict]) -> str:
    def f3(xs, s):
        return " ".join(f"{x * s:8.2f}" for x in xs) if xs else "diverged"

    head = f"{'row':<22}{'scenario':<17}{'RMSE_ss x1e-4 (J1 J2 J3)':<30}{'IATER_ss x1e-3':<30}{'RMSE ratio':<11}change"
    lines = [head, "-" * len(head)]
    for r in rows:
        ratio = f"{r['rmse_ss_ratio']:.2f}" if r["rmse_ss_ratio"] else "-"
        lines.append(f"{r['name']:<22}{r['scenario']:<17}{f3(r['rmse_ss_rad'], 1e4):<30}{f3(r['iater_ss'], 1e3):<30}"
                     f"{ratio:<11}{r['change']}")
    return "\n".join(lines)
